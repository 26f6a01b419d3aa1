"""``boss/JacoKitchen-v0``: the kitchen as a gymnasium env.

Action: a dict of ``delta`` (3 floats in [-1, 1]: the pinch point's displacement in units of
``MAX_DELTA_M`` = 2 cm) and ``gripper`` (0 open, 1 stay, 2 close; latched). Observation
(low-dimensional): ``ee`` (pinch position and velocity, gripper command one-hot), ``objects``
(bowl position, how upright it is, its velocity; plate, sink and rack positions) and
``fingers`` (the three finger joints' angles and velocities, what the hand's encoders read;
the success detectors' contact test is not observed); with ``cameras`` also ``front_rgb`` /
``wrist_rgb`` (uint8, rendered off-screen) and, with ``image_features``, ``front_features`` /
``wrist_features`` (frozen EfficientNet-lite0, 1280-d).
The env rewards a chain of primitive skills (``options={"skills": [...]}`` at reset, default
``pick bowl``): 1 when the current one's detector fires, then the next one is current; the
episode ends when the chain is done, or is truncated when one primitive takes more than
``max_steps_per_primitive`` steps. ``info["language"]`` is the current skill's annotation.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from boss.envs.jaco import scene as S
from boss.envs.jaco.expert import JacoExpert
from boss.envs.jaco.language import annotate
from boss.envs.jaco.skills import BowlState, Contacts, JacoSkill, bowl_state, detect, grasped
from boss.envs.jaco.world import MAX_DELTA_M, JacoWorld
from boss.models.image_features import FEATURE_DIM, shared_image_features

CAMERAS = tuple(S.CAMERAS)
FINGER_DIM = 6  # three angles, three velocities


def _skill(skill: JacoSkill | str) -> JacoSkill:
    return skill if isinstance(skill, JacoSkill) else JacoSkill.parse(skill)


class JacoKitchenEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, arrangement: str = "train-0", jitter_m: float | None = None,
                 max_steps_per_primitive: int = 80, cameras: Sequence[str] = (),
                 image_size: int = 128, render_mode: str | None = None,
                 image_features: bool = False):
        unknown = set(cameras) - set(CAMERAS)
        if unknown:
            raise ValueError(f"unknown cameras {sorted(unknown)}; expected {CAMERAS}")
        if image_features and not cameras:
            raise ValueError("image_features encodes the cameras' frames: name cameras too")
        self.image_features = image_features
        self.arrangement = S.arrangement(arrangement)
        # training arrangements move by up to 2 cm each episode; the held-out one stays put
        self.jitter_m = (0.0 if self.arrangement.held_out else 0.02) if jitter_m is None \
            else jitter_m
        self.max_steps_per_primitive = max_steps_per_primitive
        self.cameras = tuple(cameras)
        self.image_size = image_size
        self.render_mode = render_mode
        self.world = JacoWorld()
        self.contacts = Contacts(self.world.model)
        self._renderer: mujoco.Renderer | None = None
        obs = {"ee": spaces.Box(-10.0, 10.0, (9,), np.float32),
               "objects": spaces.Box(-10.0, 10.0, (13,), np.float32),
               "fingers": spaces.Box(-10.0, 10.0, (FINGER_DIM,), np.float32)}
        for camera in self.cameras:
            obs[f"{camera}_rgb"] = spaces.Box(0, 255, (image_size, image_size, 3), np.uint8)
            if image_features:
                obs[f"{camera}_features"] = spaces.Box(-np.inf, np.inf, (FEATURE_DIM,),
                                                       np.float32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Dict({"delta": spaces.Box(-1.0, 1.0, (3,), np.float32),
                                         "gripper": spaces.Discrete(3)})
        self.skills: list[JacoSkill] = []
        self.executing: JacoSkill | None = None  # a planner's chosen skill, detected apart
        self.completed = 0
        self.steps_on_skill = 0
        self._language = ""
        self.expert_noise = 0.0
        self.expert_pause_prob = 0.05  # with noise on: now and then a step without motion
        self._expert: JacoExpert | None = None

    # --- gymnasium -----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "arrangement" in options:
            self.arrangement = S.arrangement(options["arrangement"])
        self.world.reset(self.arrangement, self.np_random, self.jitter_m)
        self.clear_skills()
        self.executing = None
        for skill in options.get("skills", ["pick bowl"]):  # [] : append_skill adds them
            self.append_skill(skill)
        state = bowl_state(self.world, self.contacts)
        return self._obs(state), self._info(state, False)

    def step(self, action):
        if self.completed >= len(self.skills):
            raise RuntimeError("no skill to practise: the chain is done (append_skill adds one)")
        obs, state = self.move(action)
        self.steps_on_skill += 1
        done_skill = detect(self.skills[self.completed], self.world, state)
        if done_skill:
            self.completed += 1
            self.steps_on_skill = 0
            self._expert = None
            if self.completed < len(self.skills):
                self._language = annotate(self.skills[self.completed], self.np_random)
        terminated = self.completed == len(self.skills)
        truncated = not terminated and self.steps_on_skill >= self.max_steps_per_primitive
        info = self._info(state, done_skill)
        info["executing_completed"] = (self.executing is not None
                                       and detect(self.executing, self.world, state))
        return obs, float(done_skill), terminated, truncated, info

    def move(self, action) -> tuple[dict, BowlState]:
        """A step's physics alone, without the chain's bookkeeping (what replaying logged
        actions needs): the observation after it and the bowl's state."""
        delta = np.asarray(action["delta"], dtype=float)
        gripper = int(action["gripper"])
        if delta.shape != (3,) or not np.all(np.isfinite(delta)) or gripper not in (0, 1, 2):
            raise ValueError(f"bad action {action!r}: delta is 3 finite floats, gripper 0-2")
        self.world.step(np.clip(delta, -1, 1) * MAX_DELTA_M, gripper)
        state = bowl_state(self.world, self.contacts)
        return self._obs(state), state

    def append_skill(self, skill: JacoSkill | str) -> None:
        """Reward ``skill`` after the ones already in the chain."""
        self.skills.append(_skill(skill))
        if len(self.skills) == self.completed + 1:  # it is the current one now
            self._language = annotate(self.skills[-1], self.np_random)
            self.steps_on_skill = 0
            self._expert = None

    def set_executing(self, skill: JacoSkill | str | None) -> None:
        """Detect ``skill`` from now on apart from the rewarded chain
        (``info["executing_completed"]``): the skill a planner chose, which need not be the
        chain's next one; None stops."""
        self.executing = None if skill is None else _skill(skill)

    def clear_skills(self) -> None:
        self.skills, self.completed, self.steps_on_skill = [], 0, 0
        self._language, self._expert = "", None

    def render(self):
        return self.render_camera("front")

    def expert_action(self) -> dict:
        """The scripted expert's action for the current skill (``expert_noise``: its
        teleoperation-like jitter, with pauses of probability ``expert_pause_prob``)."""
        if self._expert is None:
            self._expert = JacoExpert(self.skills[min(self.completed, len(self.skills) - 1)],
                                      self.np_random, noise=self.expert_noise,
                                      pause_prob=self.expert_pause_prob if self.expert_noise
                                      else 0.0)
        return self._expert.act(self.world, self.contacts)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- helpers -------------------------------------------------------------------------

    def render_camera(self, camera: str, size: int | None = None) -> np.ndarray:
        size = size or self.image_size
        if self._renderer is None or self._renderer.height != size:
            self.close()
            try:
                self._renderer = mujoco.Renderer(self.world.model, size, size)
            except mujoco.FatalError as err:
                raise RuntimeError(
                    f"off-screen rendering failed ({err}); set MUJOCO_GL=egl (or osmesa) "
                    "before mujoco is first imported") from None
        self._renderer.update_scene(self.world.data, camera=S.CAMERAS[camera])
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX):  # most of a CPU frame's cost
            self._renderer.scene.flags[flag] = False
        return self._renderer.render()

    def _obs(self, state) -> dict:
        world = self.world
        one_hot = np.eye(3)[world.gripper_command]
        pinch_velocity = np.zeros(6)
        mujoco.mj_objectVelocity(world.model, world.data, mujoco.mjtObj.mjOBJ_SITE,
                                 world.ids.pinch, pinch_velocity, 0)
        statics = [world.data.xpos[world.ids.static_bodies[n]][:2]
                   for n in ("plate", "sink", "rack")]
        obs = {"ee": np.concatenate([world.pinch_m, pinch_velocity[3:], one_hot]).astype(
                   np.float32),
               "objects": np.concatenate([state.pos_m, [state.up_cos],
                                          world.bowl_velocity_m_s(), *statics]).astype(
                   np.float32),
               "fingers": np.concatenate([world.finger_angles_rad(),
                                          world.finger_velocities_rad_s()]).astype(np.float32)}
        for camera in self.cameras:
            obs[f"{camera}_rgb"] = self.render_camera(camera)
        if self.image_features:  # both cameras in one pass of the encoder
            features = shared_image_features()(np.stack([obs[f"{c}_rgb"] for c in self.cameras]))
            for camera, row in zip(self.cameras, features, strict=True):
                obs[f"{camera}_features"] = row
        return obs

    def _info(self, state, skill_completed: bool) -> dict:
        current = self.skills[min(self.completed, len(self.skills) - 1)] if self.skills else None
        return {"skill": str(current) if current else None, "language": self._language,
                "skills_completed": self.completed, "skill_completed": skill_completed,
                "grasped": grasped(state), "arrangement": self.arrangement.name}
