"""The kitchen's primitive skills and the state-based detectors that reward them.

* ``pick bowl``: fingers of both opposing groups (finger 1 against fingers 2/3) touch the bowl,
  it is at least ``LIFT_M`` above the table, and nothing but the hand touches it.
* ``put bowl in sink`` / ``put bowl in rack``: the bowl's centre is inside the region, it
  touches the region's floor, the hand has let go, it is upright and at rest. The floor contact
  matters: checking the region alone counts a bowl resting on the sink's wall as in the sink.
* ``put bowl on plate``: the same with the plate's top.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from boss.envs.jaco import scene as S

LIFT_M = 0.05
UPRIGHT_COS = 0.9
AT_REST_M_S = 0.05
REGION_MARGIN_M = 0.02

REGIONS = ("sink", "rack", "plate")


@dataclass(frozen=True)
class JacoSkill:
    """``verb`` is pick or put; ``target`` (put only) is sink, rack or plate."""

    verb: str
    obj: str = "bowl"
    target: str | None = None

    def __post_init__(self):
        if self.verb not in ("pick", "put") or self.obj != "bowl":
            raise ValueError(f"unknown skill {self}")
        if (self.verb == "put") != (self.target in REGIONS):
            raise ValueError(f"a put needs one of {REGIONS} as its target, a pick none: {self}")

    def __str__(self) -> str:
        if self.verb == "pick":
            return f"pick {self.obj}"
        return f"put {self.obj} {'on' if self.target == 'plate' else 'in'} {self.target}"

    @classmethod
    def parse(cls, text: str) -> JacoSkill:
        words = text.split()
        if words[:1] == ["pick"] and len(words) == 2:
            return cls("pick", words[1])
        if words[:1] == ["put"] and len(words) == 4 and words[2] in ("in", "on"):
            return cls("put", words[1], words[3])
        raise ValueError(f"not a kitchen skill: {text!r}")


PRIMITIVES = (JacoSkill("pick"), JacoSkill("put", target="sink"),
              JacoSkill("put", target="rack"), JacoSkill("put", target="plate"))


class Contacts:
    """Which parts touch the bowl this step, from ``MjData.contact``."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        name = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
                for g in range(model.ngeom)]
        body = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or ""
                for b in model.geom_bodyid]
        self.bowl = np.array([b == "bowl" for b in body])
        self.finger = np.zeros(model.ngeom, dtype=int)  # 0: not a finger, else its number
        for g, b in enumerate(body):
            for i in (1, 2, 3):
                if b.endswith((f"b_finger_{i}", f"b_finger_tip_{i}")):
                    self.finger[g] = i
        self.hand = np.array([b.startswith("jaco_arm/") for b in body])
        self.floor = {"sink": np.array([n == "sink_floor" for n in name]),
                      "rack": np.array([n.startswith("rack_floor") for n in name]),
                      "plate": np.array([n == "plate_top" for n in name])}

    def of_bowl(self, data: mujoco.MjData) -> list[int]:
        """The geoms touching the bowl."""
        pairs = data.contact.geom[:data.ncon]
        first, second = self.bowl[pairs[:, 0]], self.bowl[pairs[:, 1]]
        mixed = first != second
        return np.where(first[mixed], pairs[mixed, 1], pairs[mixed, 0]).tolist()


@dataclass(frozen=True)
class BowlState:
    """What the detectors look at, gathered once per step."""

    pos_m: np.ndarray
    up_cos: float
    speed_m_s: float
    fingers: frozenset[int]
    hand_touches: bool
    other_touches: frozenset[str]  # non-hand things touching: floors by region, or "other"


def bowl_state(world, contacts: Contacts) -> BowlState:
    touching = contacts.of_bowl(world.data)
    fingers = frozenset(int(contacts.finger[g]) for g in touching if contacts.finger[g])
    others = set()
    for g in touching:
        if contacts.hand[g]:
            continue
        region = next((r for r in REGIONS if contacts.floor[r][g]), None)
        others.add(region or "other")
    return BowlState(pos_m=world.bowl_pos_m, up_cos=float(world.bowl_frame[2, 2]),
                     speed_m_s=float(np.linalg.norm(world.bowl_velocity_m_s())),
                     fingers=fingers, hand_touches=any(contacts.hand[g] for g in touching),
                     other_touches=frozenset(others))


def region_contains(world, region: str, xy: np.ndarray) -> bool:
    centre = world.data.xpos[world.ids.static_bodies[region]][:2]
    offset = np.abs(np.asarray(xy) - centre)
    if region == "plate":
        return float(np.hypot(*offset)) < S.PLATE_RADIUS_M - REGION_MARGIN_M
    half = np.array(S.SINK_HALF_SIZE_M if region == "sink" else S.RACK_HALF_SIZE_M)
    return bool(np.all(offset < half - REGION_MARGIN_M))


def grasped(state: BowlState) -> bool:
    return 1 in state.fingers and bool(state.fingers & {2, 3})


def detect(skill: JacoSkill, world, state: BowlState) -> bool:
    if skill.verb == "pick":
        lifted = state.pos_m[2] >= LIFT_M
        return grasped(state) and lifted and not state.other_touches
    return (region_contains(world, skill.target, state.pos_m[:2])
            and skill.target in state.other_touches and not state.hand_touches
            and state.up_cos >= UPRIGHT_COS and state.speed_m_s <= AT_REST_M_S)
