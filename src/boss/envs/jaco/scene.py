"""The table-top kitchen: dm_control's Kinova Jaco arm and 3-finger hand, a table, a black
bowl, a gray plate, a sink basin and a dish rack.

The scene is composed once with ``dm_control.mjcf`` (it attaches the hand to the arm's wrist
site and prefixes names), compiled to a raw ``mujoco.MjModel``; the environment steps
``MjData`` directly. Every object is built from convex primitives: MuJoCo collides a concave
mesh as its convex hull, which would fill a bowl or a sink. Arrangements place the bowl, plate,
sink and rack on the table; training arrangements are jittered per episode, the held-out one
is fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import dm_control
import mujoco
import numpy as np
from dm_control import mjcf

KINOVA_DIR = Path(dm_control.__file__).parent / "third_party" / "kinova"
TIMESTEP_S = 0.005
ARM_JOINTS = tuple(f"jaco_arm/joint_{i}" for i in range(1, 7))
FINGER_JOINTS = tuple(f"jaco_arm/jaco_hand/finger_{i}" for i in range(1, 4))
PINCH_SITE = "jaco_arm/jaco_hand/pinchsite"
HAND_BODY = "jaco_arm/jaco_hand/hand"
CAMERAS = {"front": "front", "wrist": "jaco_arm/jaco_hand/wrist"}  # short name: model name
# finger 1 opposes fingers 2 and 3: a grasp needs the bowl between the two groups
FINGER_GROUPS = ((1,), (2, 3))

BOWL_WALL_RADIUS_M = 0.062
BOWL_WALL_HALF_HEIGHT_M = 0.022
BOWL_BASE_RADIUS_M = 0.045
PLATE_RADIUS_M = 0.09
SINK_HALF_SIZE_M = (0.16, 0.16)  # room for the open fingers around a bowl
SINK_WALL_HEIGHT_M = 0.07
RACK_HALF_SIZE_M = (0.15, 0.15)
RACK_WALL_HEIGHT_M = 0.035

# the height of what a bowl is set down on, as _add_sink, _add_rack and build_mjcf build it
FLOOR_TOP_M = {"sink": 0.01, "rack": 0.014, "plate": 0.012}

BLACK = (0.04, 0.04, 0.05, 1)
GRAY = (0.55, 0.56, 0.58, 1)
STEEL = (0.72, 0.74, 0.78, 1)
WOOD = (0.55, 0.42, 0.3, 1)
RACK = (0.85, 0.86, 0.88, 1)


@dataclass(frozen=True)
class Arrangement:
    """Where things stand on the table (x forward from the arm's base, y to its left, in m)."""

    name: str
    bowl_xy: tuple[float, float]
    plate_xy: tuple[float, float]
    sink_xy: tuple[float, float]
    rack_xy: tuple[float, float]
    held_out: bool = False  # never in the dataset, never jittered


ARRANGEMENTS = (  # the sink and the rack on either side, the bowl and the plate between
    Arrangement("train-0", bowl_xy=(0.38, 0.0), plate_xy=(0.62, 0.0), sink_xy=(0.47, -0.3),
                rack_xy=(0.5, 0.3)),
    Arrangement("train-1", bowl_xy=(0.62, 0.0), plate_xy=(0.38, 0.0), sink_xy=(0.5, 0.3),
                rack_xy=(0.47, -0.3)),
    Arrangement("train-2", bowl_xy=(0.4, 0.02), plate_xy=(0.64, -0.02), sink_xy=(0.42, -0.31),
                rack_xy=(0.58, 0.3)),
    Arrangement("train-3", bowl_xy=(0.6, -0.02), plate_xy=(0.36, 0.02), sink_xy=(0.6, -0.31),
                rack_xy=(0.4, 0.31)),
    Arrangement("eval", bowl_xy=(0.56, 0.0), plate_xy=(0.33, 0.0), sink_xy=(0.4, 0.31),
                rack_xy=(0.58, -0.3), held_out=True),
    # where settings are chosen (the layout jaco-val): held out like eval, laid out unlike it
    # and unlike any training arrangement
    Arrangement("val", bowl_xy=(0.44, -0.02), plate_xy=(0.6, 0.03), sink_xy=(0.57, 0.3),
                rack_xy=(0.43, -0.31), held_out=True),
)


def arrangement(name: str) -> Arrangement:
    for a in ARRANGEMENTS:
        if a.name == name:
            return a
    raise ValueError(f"unknown arrangement {name!r}; expected one of "
                     f"{', '.join(a.name for a in ARRANGEMENTS)}")


def _box(body, name: str, pos, half_size, rgba, **kw):
    return body.add("geom", name=name, type="box", pos=pos, size=half_size, rgba=rgba, **kw)


def _axis_quat(axis, angle: float) -> np.ndarray:
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * np.asarray(axis, float))])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _add_bowl(world) -> None:
    bowl = world.add("body", name="bowl", pos=[0, 0, 0.1])
    bowl.add("freejoint", name="bowl")
    bowl.add("geom", name="bowl_base", type="cylinder", size=[BOWL_BASE_RADIUS_M, 0.004],
             pos=[0, 0, 0.004], rgba=BLACK, mass=0.06, friction=[1.2, 0.01, 0.001])
    walls = 16
    tilt = math.radians(18)  # the wall leans out: a bowl, not a cup
    for i in range(walls):
        angle = 2 * math.pi * i / walls
        radius = BOWL_WALL_RADIUS_M - BOWL_WALL_HALF_HEIGHT_M * math.sin(tilt)
        # lean outwards about the wall's own y axis (the tangent), then turn to its angle
        quat = _quat_mul(_axis_quat((0, 0, 1), angle), _axis_quat((0, 1, 0), tilt))
        bowl.add("geom", name=f"bowl_wall_{i:02d}", type="box",
                 size=[0.003, BOWL_WALL_RADIUS_M * math.pi / walls + 0.002,
                       BOWL_WALL_HALF_HEIGHT_M],
                 pos=[radius * math.cos(angle), radius * math.sin(angle),
                      0.006 + BOWL_WALL_HALF_HEIGHT_M * math.cos(tilt)],
                 quat=quat, rgba=BLACK, mass=0.008, friction=[1.2, 0.01, 0.001])
    bowl.add("site", name="bowl_center", pos=[0, 0, 0.02], size=[0.005])


def _add_sink(world) -> None:
    sink = world.add("body", name="sink")
    hx, hy = SINK_HALF_SIZE_M
    half_h = SINK_WALL_HEIGHT_M / 2
    _box(sink, "sink_floor", [0, 0, 0.005], [hx, hy, 0.005], STEEL)
    for name, pos, size in (("n", [hx, 0, half_h], [0.006, hy, half_h]),
                            ("s", [-hx, 0, half_h], [0.006, hy, half_h]),
                            ("e", [0, -hy, half_h], [hx, 0.006, half_h]),
                            ("w", [0, hy, half_h], [hx, 0.006, half_h])):
        _box(sink, f"sink_wall_{name}", pos, size, STEEL)


def _add_rack(world) -> None:
    rack = world.add("body", name="rack")
    hx, hy = RACK_HALF_SIZE_M
    half_h = RACK_WALL_HEIGHT_M / 2
    _box(rack, "rack_floor", [0, 0, 0.004], [hx, hy, 0.004], RACK)
    for i, y in enumerate(np.linspace(-hy + 0.03, hy - 0.03, 5)):  # slats under the dishes
        _box(rack, f"rack_floor_slat_{i}", [0, y, 0.01], [hx - 0.01, 0.004, 0.004], RACK)
    for name, pos, size in (("n", [hx, 0, half_h], [0.004, hy, half_h]),
                            ("s", [-hx, 0, half_h], [0.004, hy, half_h]),
                            ("e", [0, -hy, half_h], [hx, 0.004, half_h]),
                            ("w", [0, hy, half_h], [hx, 0.004, half_h])):
        _box(rack, f"rack_wall_{name}", pos, size, RACK)
    for i, x in enumerate(np.linspace(-hx + 0.02, hx - 0.02, 6)):  # tines along one side
        _box(rack, f"rack_tine_{i}", [x, hy - 0.02, 0.045], [0.002, 0.002, 0.035], RACK)


def build_mjcf() -> mjcf.RootElement:
    """The scene with every object at the origin; :func:`place` puts them where an
    arrangement says."""
    root = mjcf.RootElement(model="jaco_kitchen")
    root.option.timestep = TIMESTEP_S
    root.option.flag.nativeccd = "disable"
    root.visual.quality.offsamples = 0  # multisampling costs most of a CPU frame
    root.visual.headlight.ambient = [0.45, 0.45, 0.45]
    root.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    root.visual.headlight.specular = [0.1, 0.1, 0.1]
    getattr(root.visual, "global").offwidth = 640
    getattr(root.visual, "global").offheight = 480
    world = root.worldbody
    world.add("geom", name="floor", type="plane", size=[2, 2, 0.1], pos=[0, 0, -0.75],
              rgba=[0.3, 0.32, 0.35, 1])
    _box(world, "table", [0.45, 0, -0.02], [0.55, 0.6, 0.02], WOOD)
    mount = world.add("site", name="arm_mount", pos=[0, 0, 0])
    arm = mjcf.from_path(str(KINOVA_DIR / "jaco_arm.xml"))
    hand = mjcf.from_path(str(KINOVA_DIR / "jaco_hand.xml"))
    arm.find("site", "wristsite").attach(hand)
    mount.attach(arm)
    _add_bowl(world)
    plate = world.add("body", name="plate")
    plate.add("geom", name="plate_top", type="cylinder", size=[PLATE_RADIUS_M, 0.006],
              pos=[0, 0, 0.006], rgba=GRAY)
    _add_sink(world)
    _add_rack(world)
    for joint in ARM_JOINTS:
        name = joint.split("/")[-1]
        large = name in ("joint_1", "joint_2", "joint_3")
        root.actuator.add("velocity", name=f"v_{name}", joint=_find_joint(root, joint),
                          kv=150.0 if large else 60.0, ctrllimited=True,
                          ctrlrange=[-1.0, 1.0] if large else [-1.4, 1.4])
    for joint in FINGER_JOINTS:
        name = joint.split("/")[-1]
        root.actuator.add("velocity", name=f"v_{name}", joint=_find_joint(root, joint),
                          kv=2.0, ctrllimited=True, ctrlrange=[-3.0, 3.0])
    # third person, across the table from the arm, looking down at it
    world.add("camera", name="front", pos=[1.55, 0.0, 0.95], xyaxes=[0, 1, 0, -0.55, 0, 0.83],
              fovy=50)
    # on the hand's side, looking past the fingers at what they are about to grasp
    hand_body = root.find("body", HAND_BODY)
    hand_body.add("camera", name="wrist", pos=[0, -0.12, -0.08],
                  xyaxes=[1, 0, 0, 0, 0.707, 0.707], fovy=80)
    return root


def _find_joint(root: mjcf.RootElement, full_name: str):
    joint = root.find("joint", full_name)
    if joint is None:
        raise KeyError(full_name)
    return joint


def build_model() -> mujoco.MjModel:
    root = build_mjcf()
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
