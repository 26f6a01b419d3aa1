"""The MuJoCo Jaco kitchen: the scene, the end-effector controller, the latched gripper, the
skill detectors on hand-placed states (including a bowl resting on the sink's wall, which a
region-only check calls "in the sink"), and gymnasium's env checker."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import boss  # noqa: F401 (registers the envs)
from boss.envs.jaco import scene as S
from boss.envs.jaco.skills import (
    PRIMITIVES,
    BowlState,
    Contacts,
    JacoSkill,
    bowl_state,
    detect,
    region_contains,
)
from boss.envs.jaco.world import (
    GRIPPER_CLOSE,
    GRIPPER_OPEN,
    GRIPPER_STAY,
    MAX_DELTA_M,
    TOP_DOWN,
    JacoWorld,
    compile_model,
)


@pytest.fixture(scope="module")
def model():
    return compile_model()


@pytest.fixture
def world(model):
    w = JacoWorld(model)
    w.reset(S.arrangement("train-0"))
    return w


def test_the_scene_has_the_arm_the_hand_the_kitchen_and_both_cameras(model):
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(model.nu)}
    assert names == {f"v_joint_{i}" for i in range(1, 7)} | {f"v_finger_{i}" for i in (1, 2, 3)}
    cameras = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i)
               for i in range(model.ncam)}
    assert {"front", "jaco_arm/jaco_hand/wrist"} <= cameras
    meshes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    bodies = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
              for g in meshes}
    assert all(b.startswith("jaco_arm/") for b in bodies)  # the kitchen is convex primitives


def test_home_points_the_hand_down_above_the_table(world):
    assert np.allclose(world.pinch_m, [0.4, 0.0, 0.3], atol=0.01)
    assert np.allclose(world.pinch_frame, TOP_DOWN, atol=0.05)
    assert abs(world.bowl_pos_m[2]) < 0.005  # the bowl rests on the table


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_controller_tracks_end_effector_displacements(world, axis):
    start = world.pinch_m
    delta = np.zeros(3)
    delta[axis] = -MAX_DELTA_M if axis == 2 else MAX_DELTA_M
    for _ in range(5):
        world.step(delta, GRIPPER_STAY)
    for _ in range(3):  # settle
        world.step(np.zeros(3), GRIPPER_STAY)
    moved = world.pinch_m - start
    assert moved[axis] == pytest.approx(delta[axis] * 5, abs=0.006)
    assert np.linalg.norm(np.delete(moved, axis)) < 0.006
    assert np.allclose(world.pinch_frame, TOP_DOWN, atol=0.05)


def test_the_gripper_command_is_latched(world):
    fingers = world.ids.finger_qpos
    world.step(np.zeros(3), GRIPPER_CLOSE)
    closing = world.data.qpos[fingers].copy()
    for _ in range(5):
        world.step(np.zeros(3), GRIPPER_STAY)  # "stay" keeps closing
    assert np.all(world.data.qpos[fingers] > closing + 0.3)
    world.step(np.zeros(3), GRIPPER_OPEN)
    for _ in range(8):
        world.step(np.zeros(3), GRIPPER_STAY)
    assert np.all(world.data.qpos[fingers] < 0.3)


def _place_bowl(world, xyz, quat=(1, 0, 0, 0), velocity=None):
    adr = world.ids.bowl_qpos
    world.data.qpos[adr:adr + 3] = xyz
    world.data.qpos[adr + 3:adr + 7] = quat
    world.data.qvel[:] = 0
    if velocity is not None:
        world.data.qvel[world.ids.bowl_dof:world.ids.bowl_dof + 3] = velocity
    mujoco.mj_forward(world.model, world.data)  # positions and contacts


def _region_floor_z(world, region):
    return S.FLOOR_TOP_M[region] - 0.0005


@pytest.mark.parametrize("region", ["sink", "rack", "plate"])
def test_a_bowl_set_down_upright_in_a_region_counts_and_nowhere_else(world, region):
    contacts = Contacts(world.model)
    centre = world.data.xpos[world.ids.static_bodies[region]][:2]
    _place_bowl(world, [*centre, _region_floor_z(world, region)])
    state = bowl_state(world, contacts)
    put = JacoSkill("put", target=region)
    assert detect(put, world, state)
    others = [s for s in PRIMITIVES if s.verb == "put" and s != put]
    assert not any(detect(s, world, state) for s in others)
    assert not detect(JacoSkill("pick"), world, state)
    tilted = np.array([np.cos(0.5), np.sin(0.5), 0, 0])  # 57 degrees over
    _place_bowl(world, [*centre, _region_floor_z(world, region) + 0.02], tilted)
    assert not detect(put, world, bowl_state(world, contacts))
    _place_bowl(world, [*centre, _region_floor_z(world, region)], velocity=[0.2, 0, 0])
    assert not detect(put, world, bowl_state(world, contacts))  # still moving


def test_a_bowl_resting_on_the_sink_wall_is_not_in_the_sink(world):
    contacts = Contacts(world.model)
    centre = world.data.xpos[world.ids.static_bodies["sink"]][:2]
    on_wall = [centre[0] + S.SINK_HALF_SIZE_M[0] - 0.025, centre[1], S.SINK_WALL_HEIGHT_M - 0.0005]
    _place_bowl(world, on_wall)
    state = bowl_state(world, contacts)
    assert region_contains(world, "sink", state.pos_m[:2])  # a region-only check says "in"
    assert "other" in state.other_touches and "sink" not in state.other_touches
    assert not detect(JacoSkill("put", target="sink"), world, state)


def test_pick_needs_both_finger_groups_a_lift_and_nothing_else_touching(world):
    lifted = np.array([0.45, 0.0, 0.08])

    def state(fingers, z=0.08, others=frozenset()):
        return BowlState(pos_m=np.array([*lifted[:2], z]), up_cos=1.0, speed_m_s=0.0,
                         fingers=frozenset(fingers), hand_touches=bool(fingers),
                         other_touches=others)

    pick = JacoSkill("pick")
    assert detect(pick, world, state({1, 2}))
    assert detect(pick, world, state({1, 3}))
    assert not detect(pick, world, state({2, 3}))  # one side only: pushed, not held
    assert not detect(pick, world, state({1, 2}, z=0.03))  # not lifted 5 cm
    assert not detect(pick, world, state({1, 2}, others=frozenset({"other"})))  # dragged


def test_skills_round_trip_through_text_and_bad_ones_are_refused():
    assert [str(s) for s in PRIMITIVES] == ["pick bowl", "put bowl in sink", "put bowl in rack",
                                            "put bowl on plate"]
    assert all(JacoSkill.parse(str(s)) == s for s in PRIMITIVES)
    for bad in ("pick", "put bowl in oven", "wash bowl"):
        with pytest.raises(ValueError):
            JacoSkill.parse(bad)


def test_the_env_passes_gymnasiums_checker_and_rewards_a_chain():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("boss/JacoKitchen-v0", max_steps_per_primitive=5)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0, options={"skills": ["pick bowl", "put bowl in sink"]})
    assert info["skill"] == "pick bowl" and info["language"]
    assert env.observation_space.contains(obs)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(
            {"delta": np.zeros(3, np.float32), "gripper": 1})
    assert reward == 0 and truncated and not terminated  # standing still picks nothing
    with pytest.raises(ValueError):
        env.step({"delta": np.array([np.nan, 0, 0]), "gripper": 1})
    with pytest.raises(ValueError):
        env.unwrapped.reset(options={"arrangement": "nowhere"})
    env.close()


def test_both_cameras_render_the_scene_off_screen():
    env = gym.make("boss/JacoKitchen-v0", cameras=("front", "wrist"), image_size=48)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    for name in ("front_rgb", "wrist_rgb"):
        image = obs[name]
        assert image.shape == (48, 48, 3) and image.dtype == np.uint8
        assert image.std() > 10  # a scene, not a blank frame
    assert not np.array_equal(obs["front_rgb"], obs["wrist_rgb"])
    with pytest.raises(ValueError, match="unknown cameras"):
        gym.make("boss/JacoKitchen-v0", cameras=("top",))
    env.close()


@pytest.mark.parametrize("chain", [["pick bowl"], ["pick bowl", "put bowl in sink"],
                                   ["pick bowl", "put bowl in rack"],
                                   ["pick bowl", "put bowl on plate"],
                                   ["pick bowl", "put bowl in sink", "pick bowl",
                                    "put bowl on plate"],
                                   ["pick bowl", "put bowl in sink", "pick bowl",
                                    "put bowl in rack"]])
def test_the_scripted_expert_solves_each_skill_in_every_arrangement(chain):
    """2 jittered episodes in each of the 5 arrangements; at least 9 of 10 succeed."""
    solved = 0
    for name in [a.name for a in S.ARRANGEMENTS]:
        env = gym.make("boss/JacoKitchen-v0", arrangement=name, jitter_m=0.02).unwrapped
        for seed in range(2):
            env.reset(seed=seed, options={"skills": chain})
            terminated = truncated = False
            while not (terminated or truncated):
                _, _, terminated, truncated, _ = env.step(env.expert_action())
            solved += terminated
    assert solved >= 9, solved


def test_frozen_image_features_encode_each_camera():
    env = gym.make("boss/JacoKitchen-v0", cameras=("front", "wrist"), image_size=96,
                   image_features=True).unwrapped
    obs, _ = env.reset(seed=0)
    front, wrist = obs["front_features"], obs["wrist_features"]
    assert front.shape == wrist.shape == (1280,) and np.isfinite(front).all()
    assert not np.allclose(front, wrist)
    moved, *_ = env.step({"delta": np.array([0, 0, -1.0], np.float32), "gripper": 0})
    assert not np.allclose(moved["wrist_features"], wrist)  # the hand went down: a new view
    again, _ = env.reset(seed=0)
    np.testing.assert_allclose(again["front_features"], front, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="name cameras"):
        gym.make("boss/JacoKitchen-v0", image_features=True)
    env.close()


def _placed(world) -> dict[str, np.ndarray]:
    bodies = world.ids.static_bodies
    return {**{n: world.model.body_pos[bodies[n]][:2].copy() for n in ("plate", "sink", "rack")},
            "bowl": world.data.qpos[world.ids.bowl_qpos:world.ids.bowl_qpos + 2].copy()}


def test_a_reset_jitters_every_place_as_it_always_drew_and_keeps_footprints_apart(world):
    """At the dataset's default jitter (2 cm) the places are the arrangement's plus one
    uniform draw each, in the order the draws were always taken (so datasets written before
    the overlap check keep their content); at a wide jitter they spread over the range
    without any two footprints overlapping."""
    from boss.envs.jaco.world import _footprints_overlap

    arrangement = S.arrangement("train-0")
    world.reset(arrangement, np.random.default_rng(7), 0.02)
    rng = np.random.default_rng(7)
    drawn = {n: np.asarray(xy) + rng.uniform(-0.02, 0.02, 2) for n, xy in (
        ("plate", arrangement.plate_xy), ("sink", arrangement.sink_xy),
        ("rack", arrangement.rack_xy), ("bowl", arrangement.bowl_xy))}
    placed = _placed(world)
    assert all(np.allclose(placed[n], drawn[n], atol=1e-6) for n in drawn), (placed, drawn)
    rng = np.random.default_rng(0)
    offsets = []
    for _ in range(60):
        world.reset(arrangement, rng, 0.08)
        placed = _placed(world)
        assert not _footprints_overlap(placed)
        offsets.append(placed["bowl"] - np.asarray(arrangement.bowl_xy))
    assert np.abs(offsets).max() > 0.06 and np.abs(offsets).max() <= 0.08 + 1e-6
    for fixed in S.ARRANGEMENTS:  # every arrangement's own places, held-out ones included
        world.reset(fixed, np.random.default_rng(0), 0.0)
        assert not _footprints_overlap(_placed(world)), fixed.name
    assert _footprints_overlap({"bowl": np.array([0.5, 0.0]), "plate": np.array([0.6, 0.0]),
                                "sink": np.array([0.5, -0.3]), "rack": np.array([0.5, 0.3])})


def test_the_dataset_refuses_a_jitter_that_cannot_be_placed():
    from boss.envs.jaco.spec import JacoDatasetConfig

    with pytest.raises(ValueError, match="jitter_m must be in"):
        JacoDatasetConfig(jitter_m=0.2).validate()
