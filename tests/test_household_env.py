"""The gymnasium interface, determinism, masks, observations and batched stepping."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from household_helpers import act, scene, skill

import boss  # noqa: F401  (registers the ids)
from boss.envs.household import floorplan as F
from boss.envs.household.env import HouseholdEnv
from boss.envs.household.world import NUM_ACTIONS, HouseholdWorld, action_id


def test_registered_id_and_env_checker():
    env = gym.make("boss/Household-v0")
    assert env.unwrapped.plan.id == "train-0"
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert info["language"] and info["skill"]
    assert info["action_mask"].shape == (NUM_ACTIONS,) and info["action_mask"].any()


def test_seeded_reset_and_steps_are_deterministic():
    def rollout(seed):
        env = HouseholdEnv("train-5")
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(7)
        trace = [(obs["view"].tobytes(), info["language"])]
        for _ in range(60):
            action = int(rng.choice(np.flatnonzero(env.action_mask())))
            obs, reward, term, trunc, info = env.step(action)
            trace.append((obs["view"].tobytes(), reward, info["language"]))
            if term or trunc:
                obs, info = env.reset()
        return trace

    assert rollout(3) == rollout(3)
    assert rollout(3) != rollout(4)


def test_out_of_range_and_malformed_actions_are_rejected():
    env = HouseholdEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"out of range \[0, \d+\)"):
        env.step(NUM_ACTIONS)
    with pytest.raises(ValueError, match="out of range"):
        env.step(-1)
    with pytest.raises(ValueError, match="integer"):
        env.step(1.5)


def test_unknown_floorplan_and_bad_options_are_rejected():
    with pytest.raises(ValueError, match="unknown floorplan id 'kitchen-9'"):
        gym.make("boss/Household-v0", floorplan="kitchen-9")
    env = HouseholdEnv()
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"skils": []})
    with pytest.raises(ValueError, match="not a walkable cell"):
        env.reset(options={"agent": (0, 0, 0)})


def test_masked_actions_are_no_ops_and_unmasked_ones_act():
    env = HouseholdEnv("train-2")
    rng = np.random.default_rng(0)
    env.reset(seed=1)
    for _ in range(200):
        mask = env.action_mask()
        before = env.world.obs["view"].copy(), env.world.agent_xy.copy()
        masked = np.flatnonzero(~mask)
        env.step(int(rng.choice(masked)))
        assert np.array_equal(env.world.obs["view"], before[0])
        assert np.array_equal(env.world.agent_xy, before[1])
        interactions = np.flatnonzero(mask[3:]) + 3
        if len(interactions):
            _, _, term, trunc, info = env.step(int(rng.choice(interactions)))
            assert info["action_feasible"]
        else:
            _, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(mask))))
        if term or trunc:
            env.reset()


def test_closed_fridge_hides_its_contents():
    world = scene([("apple", 1, 1)], agent=(1, 2, 0))
    k = world.view_size
    fridge_cell = world.obs["view"][0, k - 2, k // 2]  # one cell ahead of the agent
    assert fridge_cell[0] == F.FURNITURE_BASE + boss.envs.household.catalog.FRIDGE
    assert not fridge_cell[2:].any()
    act(world, "open fridge")
    fridge_cell = world.obs["view"][0, k - 2, k // 2]
    assert fridge_cell[1] & 1 and fridge_cell[2] == boss.envs.household.catalog.type_id("apple") + 1


def test_walls_block_the_view():
    # in unseen-0, from (5, 3) facing east the kitchen wall is 4 cells ahead at x=9
    world = scene([], agent=(5, 3, 1))
    view, k = world.obs["view"][0], world.view_size
    assert view[k - 1 - 4, k // 2, 0] == F.WALL
    assert view[k - 1 - 5, k // 2, 0] == 0  # the living room floor behind it is not seen
    assert view[k - 1 - 3, k // 2, 0] == F.FLOOR


def test_render_draws_map_and_view():
    env = HouseholdEnv("unseen-1", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    plan = env.plan
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[1] > plan.width * 12 and frame.shape[0] >= plan.height * 12
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10


def test_open_chain_can_be_extended_after_success():
    env = HouseholdEnv("unseen-0", terminate_on_chain_end=False)
    env.reset(seed=0, options={"skills": ["PickupObject(mug)"], "agent": (2, 2, 0)})
    total, steps = 0.0, 0
    while env.skills_completed < 1:
        _, r, term, trunc, info = env.step(env.expert_action())
        total += r
        steps += 1
    assert total == 1.0 and not term and info["success"]
    env.append_skill("PutObject(mug, dining_table)")
    assert env.step(env.expert_action())[4]["language"]  # a fresh annotation for the new skill
    while env.skills_completed < 2:
        _, r, term, trunc, info = env.step(env.expert_action())
        total += r
        assert not trunc
    assert total == 2.0


def test_batched_world_matches_one_env_at_a_time():
    """B households stepped together behave exactly like B separate single households."""
    rng = np.random.default_rng(0)
    plans = [F.get_floorplan(f"train-{i}") for i in range(6)] + [F.get_floorplan("unseen-2")]
    setups = []
    for plan in plans:
        ys, xs = np.nonzero(plan.cells == F.FLOOR)
        i = int(rng.integers(len(xs)))
        setups.append((plan, F.sample_arrangement(plan, rng), (int(xs[i]), int(ys[i]), 1),
                       [skill("PickupObject(apple)"), skill("ToggleObject(lamp)")]))
    batch = HouseholdWorld(len(setups))
    singles = [HouseholdWorld(1) for _ in setups]
    for env, (plan, arrangement, agent, skills) in enumerate(setups):
        batch.load(env, plan, arrangement, agent, skills)
        singles[env].load(0, plan, arrangement, agent, skills)
    for _ in range(300):
        actions = np.array([rng.choice(np.flatnonzero(m)) if rng.random() < 0.9
                            else rng.integers(NUM_ACTIONS) for m in batch.action_mask])
        out = batch.step(actions)
        for env, world in enumerate(singles):
            single = world.step(actions[env:env + 1])
            assert single.reward[0] == out.reward[env]
            assert np.array_equal(world.obs["view"][0], batch.obs["view"][env])
            assert np.array_equal(world.obs["held"][0], batch.obs["held"][env])
            assert np.array_equal(world.action_mask[0], batch.action_mask[env])


def test_vector_env_autoresets_on_the_next_step():
    envs = gym.make_vec("boss/Household-v0", num_envs=4, vectorization_mode="vector_entry_point",
                        max_steps_per_skill=5)
    obs, infos = envs.reset(seed=0)
    assert obs["view"].shape == (4, 7, 7, 10) and len(infos["language"]) == 4
    for _ in range(5):
        obs, reward, term, trunc, infos = envs.step(np.ones(4, np.int64))  # rotate
    assert trunc.all() and not term.any()  # 5 rotations time every skill out
    obs, reward, term, trunc, infos = envs.step(np.zeros(4, np.int64))  # this step resets
    assert not (term | trunc).any() and (reward == 0).all()
    assert all(infos["language"])
    with pytest.raises(ValueError, match="integer actions"):
        envs.step(np.zeros(3, np.int64))


def test_action_id_names_the_action():
    from boss.envs.household.world import action_name
    assert action_name(action_id("toggle_on", "faucet")) == "toggle_on faucet"
    with pytest.raises(ValueError, match="out of range"):
        action_name(NUM_ACTIONS)


def test_bad_facing_and_finished_chain_are_reported_clearly():
    with pytest.raises(ValueError, match="facing must be 0-3"):
        scene([], agent=(2, 2, 4))
    env = HouseholdEnv("unseen-0")
    env.reset(seed=0, options={"skills": ["PickupObject(mug)"], "agent": (3, 2, 0)})
    while not env.step(env.expert_action())[2]:
        pass
    with pytest.raises(RuntimeError, match="chain is complete"):
        env.expert_action()


def test_make_vec_accepts_the_single_env_floorplan_keyword():
    envs = gym.make_vec("boss/Household-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        floorplan="unseen-2")
    assert {p.id for p in envs.unwrapped.plans} == {"unseen-2"}
    with pytest.raises(ValueError, match="grow chains"):
        gym.make_vec("boss/Household-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     terminate_on_chain_end=False)


def test_centered_view_and_see_through_walls():
    plan = F.get_floorplan("unseen-0")
    walls = HouseholdWorld(1, view_size=11, view_centered=True)
    xray = HouseholdWorld(1, view_size=11, view_centered=True, see_through_walls=True)
    for world in (walls, xray):
        world.load(0, plan, plan.arrangement, (5, 3, 1))  # kitchen, facing east
    k = 11
    centre = walls.obs["view"][0, k // 2, k // 2]
    assert centre[0] == F.FLOOR  # the agent's own cell is in the middle
    # 5 cells ahead lies the living room behind the wall at x=9: hidden, unless x-ray
    assert walls.obs["view"][0, k // 2 - 5, k // 2, 0] == 0
    assert xray.obs["view"][0, k // 2 - 5, k // 2, 0] == F.FLOOR
    # behind the agent (west) is visible in a centred view: the microwave wall at x=0
    assert walls.obs["view"][0, k // 2 + 5, k // 2, 0] == F.WALL


def test_a_worlds_state_restored_steps_as_the_world_it_was_copied_from():
    """``state_of`` copies every array with a row per env (a new one left out of
    ``_PER_ENV`` would fail here) and ``restore`` puts it back into another slot: both then
    step alike."""
    from boss.envs.household.tasks import suite_floorplan

    world = HouseholdWorld(3)  # 3 rows: no other array has 3 in its first axis
    per_env = {name for name, value in vars(world).items()
               if isinstance(value, np.ndarray) and value.shape[:1] == (3,) and name != "_b"}
    assert per_env == set(HouseholdWorld._PER_ENV)
    plan = F.get_floorplan("unseen-0")
    task = suite_floorplan("unseen-0").tasks[0]
    world.load(0, plan, task.arrangement, task.start, list(task.skills))
    rng = np.random.default_rng(0)
    only_0 = np.array([True, False, False])  # slots 1 and 2 hold no household yet
    for _ in range(25):
        world.step(np.array([int(rng.choice(np.flatnonzero(world.action_mask[0]))), 0, 0]),
                   only_0)
    world.restore(2, world.state_of(0))
    for _ in range(25):
        a = int(rng.choice(np.flatnonzero(world.action_mask[0])))
        world.step(np.array([a, 0, a]), np.array([True, False, True]))
        for name in (*HouseholdWorld._PER_ENV, "obs"):
            ours, theirs = getattr(world, name), getattr(world, name)
            if name == "obs":
                assert all(np.array_equal(v[0], v[2]) for v in ours.values())
            else:
                assert np.array_equal(ours[0], theirs[2]), name


def test_a_chain_judged_from_its_prefixs_state_is_what_the_expert_finds_from_the_start():
    """The skill env judges a chain's feasibility from the expert's state after the chain's
    prefix (kept from judging the prefix); it must say what ``run_expert`` says running the
    whole chain from the start, for chains that succeed and that fail."""
    import random

    from boss.envs.household.skill_env import HouseholdSkillEnv
    from boss.envs.household.tasks import run_expert

    env = HouseholdSkillEnv("unseen-0", 1)
    primitives = [s for _, s in env.initial_library()]
    tasks = env.entry.tasks
    rng = random.Random(0)
    chains = [(p,) for p in primitives]
    chains += [tuple(t.skills[:k]) for t in tasks for k in range(2, len(t.skills) + 1)]
    chains += [tuple(rng.sample(primitives, k)) for k in (2, 3, 4) for _ in range(5)]
    outcomes = []
    for start in range(min(2, len(tasks))):
        task = tasks[start]
        for chain in chains:
            expected = run_expert(env.plan, task.arrangement, task.start, list(chain),
                                  env.max_steps_per_primitive)[2]
            assert env.completable(start, chain) == expected, (start, chain)
            outcomes.append(expected)
    assert sum(outcomes) > len(chains) // 4 and not all(outcomes)
