"""A scripted, closed-loop expert for the kitchen's primitive skills (the demonstrator behind
the dataset).

Each skill is a small phase machine over targets recomputed from the current state every step:

* ``pick bowl``: above the bowl's rim (the hand's finger groups oppose along world x, so the
  pinch point goes to the rim's +x side and the fingers straddle the wall), down to the rim,
  close, lift; a hand already over the rim goes straight down. If the bowl is not held once
  lifted, open and go down again (at most ``MAX_RETRIES`` times).
* ``put bowl in/on X``: up to carrying height, above the region (keeping the grasp's offset
  from the bowl's centre, so the bowl's centre lands on the region's), down to just above its
  floor, open, back up. In the sink and the rack the bowl goes 4 cm off the centre, away from
  the wall the open fingers would hit when picking it up again. If the bowl leaves the hand
  before the release (it slips out of the rim grasp while carried) or comes to rest outside
  the region after it, the put picks it up again the way ``pick bowl`` does and starts over
  from carrying height (at most ``MAX_RECOVERIES`` times); a put that never held the bowl
  does not pick it up: it has nothing to put down, so the hand waits and the put fails (what
  ``completable`` and an open-loop program rely on). Without this the put kept aiming
  with the hand-to-bowl offset of a bowl lying on the table, a target that moves with the
  hand, and drove the empty hand into a corner of the workspace for the rest of the episode.

``noise`` adds teleoperation-like jitter: Gaussian noise on the commanded displacement, and now
and then a step with no motion.
"""

from __future__ import annotations

import numpy as np

from boss.envs.jaco import scene as S
from boss.envs.jaco.skills import AT_REST_M_S, JacoSkill, bowl_state, detect, grasped
from boss.envs.jaco.world import GRIPPER_CLOSE, GRIPPER_OPEN, GRIPPER_STAY, MAX_DELTA_M

CARRY_Z_M = 0.18
ABOVE_BOWL_M = 0.12
GRASP_ABOVE_BASE_M = 0.02  # the pinch point this far above the bowl's base
REACHED_M = 0.01
ALIGNED_M = 0.015  # over the rim closely enough to go straight down
CLOSE_STEPS = 6
OPEN_STEPS = 5
MAX_RETRIES = 2
MAX_RECOVERIES = 2  # a put picks a lost or misplaced bowl up again at most this often
PLACE_SHIFT_X_M = -0.04
SETTLED_M = 0.003  # lower a carried bowl only once it moves less than this per step in the hand
LIFTED_M = 0.05  # a bowl picked up again this high (its base above the table) is carried on


class JacoExpert:
    def __init__(self, skill: JacoSkill, rng: np.random.Generator | None = None,
                 noise: float = 0.0, pause_prob: float = 0.0):
        self.skill = skill
        self.rng = rng or np.random.default_rng(0)
        self.noise = noise
        self.pause_prob = pause_prob
        self.phase = "above" if skill.verb == "pick" else "carry"
        self.count = 0
        self.retries = 0
        self.offset: np.ndarray | None = None
        self.recoveries = 0
        self.recovering = False  # a put picking up the bowl it lost
        # only a put that held the bowl can lose it: one that starts with the bowl on the
        # table has nothing to put down and fails, as the skill's definition says
        self.held_bowl = False

    def act(self, world, contacts) -> dict:
        if self.skill.verb == "put":
            self._check_put(world, contacts)
            if not self.held_bowl:  # nothing to put down: wait, do not chase a target
                return {"delta": np.zeros(3, np.float32), "gripper": GRIPPER_STAY}
        picking = self.skill.verb == "pick" or self.recovering
        delta_m, gripper = (self._pick if picking else self._put)(world, contacts)
        delta = np.clip(delta_m / MAX_DELTA_M, -1.0, 1.0)
        if self.noise:
            delta = np.clip(delta + self.rng.normal(0.0, self.noise, 3), -1.0, 1.0)
        if self.pause_prob and self.rng.random() < self.pause_prob:
            delta = np.zeros(3)
        return {"delta": delta.astype(np.float32), "gripper": gripper}

    # --- phases --------------------------------------------------------------------------

    def _toward(self, world, target: np.ndarray) -> tuple[np.ndarray, bool]:
        """The displacement toward ``target`` and whether the hand is there."""
        return target - world.target_m, bool(np.linalg.norm(world.pinch_m - target) < REACHED_M)

    @staticmethod
    def _over(world, rim: np.ndarray) -> bool:
        """The hand is above the rim (within ``ALIGNED_M`` horizontally), higher than the grasp."""
        return bool(np.linalg.norm((world.pinch_m - rim)[:2]) < ALIGNED_M
                    and world.pinch_m[2] > rim[2] + GRASP_ABOVE_BASE_M)

    def _pick(self, world, contacts) -> tuple[np.ndarray, int]:
        rim = world.bowl_pos_m + np.array([S.BOWL_WALL_RADIUS_M, 0.0, 0.0])
        if self.phase == "above" and self._over(world, rim):
            # already over the rim (a put just let go here, or a grasp is retried): straight
            # down. Rising to the approach height first would make the data bimodal: the
            # same state, open hand low over the rim, would go up here and down elsewhere.
            self.phase = "down"
        if self.phase == "above":
            delta, there = self._toward(world, rim + [0, 0, ABOVE_BOWL_M])
            if there:
                self.phase = "down"
            return delta, GRIPPER_OPEN
        if self.phase == "down":
            delta, there = self._toward(world, rim + [0, 0, GRASP_ABOVE_BASE_M])
            if there:
                self.phase, self.count = "close", 0
            return delta, GRIPPER_OPEN
        if self.phase == "close":
            self.count += 1
            if self.count >= CLOSE_STEPS:
                self.phase = "lift"
            return np.zeros(3), GRIPPER_CLOSE
        # lift; start over if the bowl did not come along
        state = bowl_state(world, contacts)
        if world.pinch_m[2] > world.bowl_pos_m[2] + GRASP_ABOVE_BASE_M + 0.06 \
                and not grasped(state) \
                and self.retries < MAX_RETRIES:
            self.retries += 1
            self.phase = "above"
            return np.zeros(3), GRIPPER_OPEN
        lift = np.array([world.target_m[0], world.target_m[1], CARRY_Z_M])
        return lift - world.target_m, GRIPPER_STAY

    def _check_put(self, world, contacts) -> None:
        """Switch a put to picking the bowl up again when it is lost (resting on something
        with no finger pair holding it before the release, other than on the region's floor
        while lowering: that is a set-down) or misplaced (at rest and let go, after the
        release, but not counted as put); back to the put once it is lifted again."""
        state = bowl_state(world, contacts)
        self.held_bowl = self.held_bowl or grasped(state)
        if not self.held_bowl:
            return
        if self.recovering:
            if grasped(state) and state.pos_m[2] >= LIFTED_M and not state.other_touches:
                self.recovering, self.phase, self.offset = False, "carry", None
            return
        if self.recoveries >= MAX_RECOVERIES:
            return
        resting = bool(state.other_touches) and not grasped(state)
        lost = resting and (self.phase in ("carry", "over") or (
            self.phase == "lower" and self.skill.target not in state.other_touches))
        misplaced = (self.phase == "retreat" and not state.hand_touches
                     and state.speed_m_s <= AT_REST_M_S
                     and not detect(self.skill, world, state))
        if lost or misplaced:
            self.recoveries += 1
            self.recovering, self.phase, self.retries, self.offset = True, "above", 0, None

    def _put(self, world, contacts) -> tuple[np.ndarray, int]:
        # the bowl hangs from a rim grasp and can swing or slip while carried: the hand aims
        # with the grasp offset of now, not of when the put began
        previous, self.offset = self.offset, world.pinch_m - world.bowl_pos_m
        swinging = previous is not None and np.linalg.norm(self.offset - previous) > SETTLED_M
        region = self.skill.target
        centre = world.data.xpos[world.ids.static_bodies[region]]
        # set down towards the region's -x side: the open fingers reach past the bowl's +x
        # rim, and a bowl against the +x wall could not be picked up again
        shift = PLACE_SHIFT_X_M if region in ("sink", "rack") else 0.0
        above = np.array([centre[0] + shift + self.offset[0], centre[1] + self.offset[1],
                          CARRY_Z_M])
        if self.phase == "carry":
            delta, there = self._toward(world, np.array([*world.pinch_m[:2], CARRY_Z_M]))
            if there or world.pinch_m[2] >= CARRY_Z_M - REACHED_M:
                self.phase = "over"
            return delta, GRIPPER_STAY
        if self.phase == "over":
            delta, there = self._toward(world, above)
            # the far side of the table is at the edge of the arm's reach: close enough is fine
            close = there or np.linalg.norm((world.pinch_m - above)[:2]) < 2 * REACHED_M
            if close and not swinging:
                self.phase = "lower"
            return delta, GRIPPER_STAY
        if self.phase == "lower":
            floor = S.FLOOR_TOP_M[region] + self.offset[2] + 0.01
            delta, there = self._toward(world, np.array([above[0], above[1], floor]))
            if there or world.pinch_m[2] < floor + REACHED_M:
                self.phase, self.count = "release", 0
            return delta, GRIPPER_STAY
        if self.phase == "release":
            self.count += 1
            if self.count >= OPEN_STEPS:
                self.phase = "retreat"
            return np.zeros(3), GRIPPER_OPEN
        return np.array([0.0, 0.0, MAX_DELTA_M]), GRIPPER_OPEN
