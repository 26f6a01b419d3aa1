"""The kitchen's physics and controller, on raw ``mujoco.MjModel``/``MjData``.

One control step (10 Hz) moves the pinch point between the fingers by a commanded
end-effector displacement (at most ``MAX_DELTA_M`` per axis, orientation held top-down) and
applies a gripper command. Inside it, 20 physics steps of 5 ms each run a differential-IK
controller at 50 Hz: from the site Jacobian (``mj_jacSite``), damped least squares maps the pose
error to joint velocities, which the arm's velocity servos track (the arm's links are gravity
compensated, as the real arm's firmware does). The gripper command is latched: "stay" keeps
closing (or opening) what the last command started, because a finger velocity of zero lets a
held bowl slip out.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from boss.envs.jaco import scene as S

CONTROL_HZ = 10
SUBSTEPS = round(1 / (CONTROL_HZ * S.TIMESTEP_S))
IK_EVERY = 4  # substeps per IK solve: the controller runs at 50 Hz
MAX_DELTA_M = 0.02
GRIPPER_OPEN, GRIPPER_STAY, GRIPPER_CLOSE = 0, 1, 2
FINGER_SPEED_RAD_S = 2.5
# where the pinch point may go (m): above the table, within the arm's comfortable reach
WORKSPACE_LOW_M = np.array([0.2, -0.45, 0.015])
WORKSPACE_HIGH_M = np.array([0.85, 0.45, 0.45])
HOME_PINCH_M = np.array([0.4, 0.0, 0.3])
# the pinch site's frame when the hand points straight down (columns: its x, y, z axes)
TOP_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
POSITION_GAIN_PER_S = 12.0
ROTATION_GAIN_PER_S = 8.0
MAX_SPEED_M_S = 0.35
DAMPING = 0.05


def _jittered_places(arrangement: S.Arrangement, rng: np.random.Generator,
                     jitter_m: float) -> dict[str, np.ndarray]:
    """The bowl's, the plate's, the sink's and the rack's table positions: the arrangement's,
    each moved by up to ``jitter_m`` in x and in y, drawn again while any two footprints
    overlap (the arrangements' own never do, so a small jitter never redraws and keeps the
    random stream of a draw without the check)."""
    names = ("plate", "sink", "rack", "bowl")  # the order the draws have always taken
    home = {"plate": arrangement.plate_xy, "sink": arrangement.sink_xy,
            "rack": arrangement.rack_xy, "bowl": arrangement.bowl_xy}
    for _ in range(1000):
        places = {n: np.asarray(home[n], float)
                  + (rng.uniform(-jitter_m, jitter_m, 2) if jitter_m else 0.0) for n in names}
        if not _footprints_overlap(places):
            return places
    raise ValueError(f"no placement without overlaps in 1000 draws at jitter {jitter_m} m")


def _footprints_overlap(places: dict[str, np.ndarray]) -> bool:
    """Whether the bowl's or the plate's disc touches another footprint (the sink and the
    rack stand on either side of the table, far apart)."""
    discs = {"bowl": S.BOWL_WALL_RADIUS_M, "plate": S.PLATE_RADIUS_M}
    boxes = {"sink": S.SINK_HALF_SIZE_M, "rack": S.RACK_HALF_SIZE_M}
    if np.linalg.norm(places["bowl"] - places["plate"]) < discs["bowl"] + discs["plate"]:
        return True
    for disc, radius in discs.items():
        for box, half in boxes.items():
            gap = np.maximum(np.abs(places[disc] - places[box]) - np.asarray(half), 0.0)
            if np.linalg.norm(gap) < radius:
                return True
    return False


@dataclass
class Ids:
    """Indices into the compiled model, looked up once."""

    pinch: int
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    finger_qpos: np.ndarray
    finger_dof: np.ndarray
    arm_act: np.ndarray
    finger_act: np.ndarray
    bowl_qpos: int
    bowl_dof: int
    bowl_body: int
    static_bodies: dict[str, int]

    @classmethod
    def of(cls, model: mujoco.MjModel) -> Ids:
        def joint(name):
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

        def actuator(name):
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

        def body(name):
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

        arm = [joint(n) for n in S.ARM_JOINTS]
        fingers = [joint(n) for n in S.FINGER_JOINTS]
        bowl = joint("bowl")
        return cls(
            pinch=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, S.PINCH_SITE),
            arm_qpos=model.jnt_qposadr[arm], arm_dof=model.jnt_dofadr[arm],
            finger_qpos=model.jnt_qposadr[fingers], finger_dof=model.jnt_dofadr[fingers],
            arm_act=np.array([actuator(f"v_{n.split('/')[-1]}") for n in S.ARM_JOINTS]),
            finger_act=np.array([actuator(f"v_{n.split('/')[-1]}") for n in S.FINGER_JOINTS]),
            bowl_qpos=int(model.jnt_qposadr[bowl]), bowl_dof=int(model.jnt_dofadr[bowl]),
            bowl_body=body("bowl"),
            static_bodies={name: body(name) for name in ("plate", "sink", "rack")})


def compile_model() -> mujoco.MjModel:
    model = S.build_model()
    for b in range(model.nbody):  # the arm's own weight is compensated, not the bowl's
        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b).startswith("jaco_arm/"):
            model.body_gravcomp[b] = 1.0
    return model


def rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Axis times sin(angle) of the rotation that turns frame ``current`` into ``target``
    (world coordinates): the skew part of ``target @ current.T``."""
    m = target @ current.T
    return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


class JacoWorld:
    """The arm, the hand and the kitchen: reset to an arrangement, step a control command."""

    def __init__(self, model: mujoco.MjModel | None = None):
        self.model = model or compile_model()
        self.data = mujoco.MjData(self.model)
        self.ids = Ids.of(self.model)
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))
        self._jac = np.zeros((6, 6))
        first = int(self.ids.arm_dof[0])
        if not np.array_equal(self.ids.arm_dof, np.arange(first, first + 6)):
            raise ValueError("the arm's degrees of freedom must be contiguous")
        self._arm = slice(first, first + 6)
        self.gripper_command = GRIPPER_OPEN
        self.target_m = HOME_PINCH_M.copy()
        self.home_qpos = self._solve_home()

    # --- state ---------------------------------------------------------------------------

    @property
    def pinch_m(self) -> np.ndarray:
        return self.data.site_xpos[self.ids.pinch].copy()

    @property
    def pinch_frame(self) -> np.ndarray:
        return self.data.site_xmat[self.ids.pinch].reshape(3, 3).copy()

    @property
    def bowl_pos_m(self) -> np.ndarray:
        return self.data.xpos[self.ids.bowl_body].copy()

    @property
    def bowl_frame(self) -> np.ndarray:
        return self.data.xmat[self.ids.bowl_body].reshape(3, 3).copy()

    def finger_angles_rad(self) -> np.ndarray:
        """The three finger joints' angles, as the hand's encoders read them."""
        return self.data.qpos[self.ids.finger_qpos].copy()

    def finger_velocities_rad_s(self) -> np.ndarray:
        return self.data.qvel[self.ids.finger_dof].copy()

    def bowl_velocity_m_s(self) -> np.ndarray:
        return self.data.qvel[self.ids.bowl_dof:self.ids.bowl_dof + 3].copy()

    # --- reset ---------------------------------------------------------------------------

    def reset(self, arrangement: S.Arrangement, rng: np.random.Generator | None = None,
              jitter_m: float = 0.0) -> None:
        mujoco.mj_resetData(self.model, self.data)
        rng = rng or np.random.default_rng(0)

        places = _jittered_places(arrangement, rng, jitter_m)
        for name in ("plate", "sink", "rack"):
            self.model.body_pos[self.ids.static_bodies[name]][:2] = places[name]
        bowl = self.ids.bowl_qpos
        self.data.qpos[bowl:bowl + 3] = [*places["bowl"], 0.001]
        self.data.qpos[bowl + 3:bowl + 7] = [1, 0, 0, 0]
        self.data.qpos[self.ids.arm_qpos] = self.home_qpos
        self.data.qpos[self.ids.finger_qpos] = 0.2
        self.gripper_command = GRIPPER_OPEN
        mujoco.mj_forward(self.model, self.data)
        self.target_m = self.pinch_m
        for _ in range(5):  # let the bowl settle on the table, the fingers open
            self.step(np.zeros(3), GRIPPER_OPEN)

    def _solve_home(self) -> np.ndarray:
        """Joint angles that put the pinch point at ``HOME_PINCH_M`` pointing down (kinematics
        only, from a bent-elbow guess)."""
        data = mujoco.MjData(self.model)
        data.qpos[self.ids.arm_qpos] = [0.0, 3.0, 5.0, 4.2, 1.4, 0.0]  # elbow up, hand down
        for _ in range(500):
            mujoco.mj_kinematics(self.model, data)
            mujoco.mj_comPos(self.model, data)
            twist = np.concatenate([
                HOME_PINCH_M - data.site_xpos[self.ids.pinch],
                rotation_error(data.site_xmat[self.ids.pinch].reshape(3, 3), TOP_DOWN)])
            step = self._joint_velocities(data, twist)
            norm = np.linalg.norm(step)
            data.qpos[self.ids.arm_qpos] += step * min(1.0, 0.2 / max(norm, 1e-12))
        if np.linalg.norm(twist) > 1e-4:
            raise RuntimeError(f"no home pose found (pose error {np.linalg.norm(twist):.3g})")
        return data.qpos[self.ids.arm_qpos].copy()

    # --- control -------------------------------------------------------------------------

    def _joint_velocities(self, data: mujoco.MjData, twist: np.ndarray) -> np.ndarray:
        """Damped least squares: J^T (J J^T + damping^2 I)^-1 twist."""
        mujoco.mj_jacSite(self.model, data, self._jacp, self._jacr, self.ids.pinch)
        jac = self._jac
        jac[:3] = self._jacp[:, self._arm]
        jac[3:] = self._jacr[:, self._arm]
        gram = jac @ jac.T
        gram.flat[::7] += DAMPING**2
        return jac.T @ np.linalg.solve(gram, twist)

    def step(self, delta_m: np.ndarray, gripper: int) -> None:
        """One 100 ms control step: move the target by ``delta_m`` (clipped to
        ``MAX_DELTA_M`` per axis and to the workspace), apply ``gripper``."""
        delta = np.clip(np.asarray(delta_m, dtype=float), -MAX_DELTA_M, MAX_DELTA_M)
        self.target_m = np.clip(self.target_m + delta, WORKSPACE_LOW_M, WORKSPACE_HIGH_M)
        if gripper != GRIPPER_STAY:
            self.gripper_command = gripper
        finger_speed = FINGER_SPEED_RAD_S * (1 if self.gripper_command == GRIPPER_CLOSE else -1)
        self.data.ctrl[self.ids.finger_act] = finger_speed
        twist = np.zeros(6)
        for substep in range(SUBSTEPS):
            if substep % IK_EVERY == 0:
                velocity = POSITION_GAIN_PER_S * (self.target_m
                                                  - self.data.site_xpos[self.ids.pinch])
                speed = np.linalg.norm(velocity)
                if speed > MAX_SPEED_M_S:
                    velocity *= MAX_SPEED_M_S / speed
                twist[:3] = velocity
                twist[3:] = ROTATION_GAIN_PER_S * rotation_error(
                    self.data.site_xmat[self.ids.pinch].reshape(3, 3), TOP_DOWN)
                self.data.ctrl[self.ids.arm_act] = self._joint_velocities(self.data, twist)
            mujoco.mj_step(self.model, self.data)
