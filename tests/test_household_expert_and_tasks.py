"""The scripted expert, the task families, the evaluation suite and skill annotations."""

from collections import Counter

import numpy as np
import pytest

from boss.envs.household import floorplan as F
from boss.envs.household import tasks as T
from boss.envs.household.expert import Expert
from boss.envs.household.language import TEMPLATES, annotate
from boss.envs.household.skills import SkillKind
from boss.envs.household.state import HouseState
from boss.envs.household.world import NUM_ACTIONS, HouseholdWorld

SUITE = T.evaluation_suite()


def test_suite_has_ten_tasks_of_two_to_eight_skills_per_unseen_floorplan():
    assert [entry.id for entry in SUITE] == list(F.UNSEEN_IDS)
    lengths = Counter()
    for entry in SUITE:
        assert len(entry.tasks) == 10
        assert 15 <= len(entry.skill_library) <= 40
        for task in entry.tasks:
            assert 2 <= task.length <= 8
            assert len(task.primitives) == task.length
            assert set(task.primitives) <= set(entry.skill_library)
            lengths[task.length] += 1
    assert set(lengths) == set(range(2, 9))  # every length from 2 to 8 occurs


def test_the_validation_floorplan_has_ten_tasks_made_like_the_evaluation_ones():
    (entry,) = T.validation_suite()
    assert entry.id == "val-0" and len(entry.tasks) == 10
    assert 15 <= len(entry.skill_library) <= 40
    lengths = sorted(t.length for t in entry.tasks)
    assert lengths[0] == 2 and lengths[-1] == 8  # from two primitives to eight
    assert T.suite_floorplan("val-0") is entry
    with pytest.raises(ValueError, match="has no tasks; expected one of unseen-0, .*val-0"):
        T.suite_floorplan("train-3")


@pytest.mark.parametrize("entry", (*SUITE, *T.validation_suite()), ids=lambda e: e.id)
def test_expert_solves_every_evaluation_task_within_the_agent_budget(entry):
    plan = F.get_floorplan(entry.id)
    for task in entry.tasks:
        annotations, steps, ok = T.run_expert(plan, task.arrangement, task.start,
                                              list(task.skills), max_steps_per_skill=40)
        assert ok, task.instruction
        assert len(steps) == task.length and max(steps) <= 40
        assert tuple(annotations) == task.primitives  # the suite is a fixed function of files


def test_families_cover_alfred_task_types():
    assert {"pick_place", "look_in_light", "pick_clean_place", "pick_heat_place",
            "pick_cool_place", "pick_two_place", "slice_place", "slice_heat_place"} <= set(
        T.FAMILIES)
    with pytest.raises(ValueError, match="unknown task family"):
        T.family_skills("juggle", ())
    with pytest.raises(ValueError, match="takes object, receptacle"):
        T.family_skills("pick_place", ("mug",))


def test_expert_solves_sampled_training_tasks_from_random_starts():
    rng = np.random.default_rng(1)
    solved = 0
    for episode in range(120):
        plan = F.get_floorplan(f"train-{episode % len(F.floorplan_ids('train'))}")
        world = HouseholdWorld(1, max_steps_per_skill=60)
        arrangement = F.sample_arrangement(plan, rng)
        start = T.random_start(plan, rng)
        world.load(0, plan, arrangement, start)
        task = T.sample_family_task(HouseState.of(world, 0), rng)
        assert task is not None
        _, steps, ok = T.run_expert(plan, arrangement, start, T.family_skills(*task), 60)
        solved += ok
    assert solved == 120


def test_expert_recovers_after_random_actions():
    rng = np.random.default_rng(2)
    for trial in range(40):
        plan = F.get_floorplan(f"train-{trial}")
        world = HouseholdWorld(1, max_steps_per_skill=200)
        world.load(0, plan, F.sample_arrangement(plan, rng), T.random_start(plan, rng))
        skill = T.sample_primitive(HouseState.of(world, 0), rng)
        world.set_skills(0, [skill])
        for _ in range(15):  # knock the world about, as noisy demonstrations do
            world.step(np.array([rng.choice(np.flatnonzero(world.action_mask[0]))]))
            if world.chain_pos[0]:
                break
        expert = Expert(plan)
        for _ in range(150):
            if world.chain_pos[0]:
                break
            world.step(np.array([expert.act(HouseState.of(world, 0), skill)]))
        assert world.chain_pos[0] == 1, (plan.id, str(skill))


def test_expert_actions_are_always_feasible():
    plan = F.get_floorplan("unseen-3")
    expert = Expert(plan)
    for task in SUITE[3].tasks:
        world = HouseholdWorld(1)
        world.load(0, plan, task.arrangement, task.start, list(task.skills))
        while world.chain_pos[0] < task.length:
            action = expert.act(HouseState.of(world, 0), task.skills[world.chain_pos[0]])
            assert 0 <= action < NUM_ACTIONS and world.action_mask[0, action]
            world.step(np.array([action]))


def test_every_skill_kind_has_at_least_five_phrasings():
    assert set(TEMPLATES) == set(SkillKind)
    assert all(len(set(t)) >= 5 for t in TEMPLATES.values())


def test_annotations_use_location_and_vary_with_the_rng():
    plan = F.get_floorplan("unseen-0")
    world = HouseholdWorld(1)
    world.load(0, plan, plan.arrangement, (6, 3, 0))
    state, expert = HouseState.of(world, 0), Expert(plan)
    pick_mug = T.family_skills("pick_place", ("mug", "desk"))[0]
    fixed = annotate(pick_mug, state, expert)
    assert fixed == annotate(pick_mug, state, expert)  # no rng: a fixed function of the state
    assert "mug" in fixed and ("counter" in fixed or "cabinet" in fixed)
    rng = np.random.default_rng(0)
    varied = {annotate(pick_mug, state, expert, rng) for _ in range(40)}
    assert len(varied) >= 5
    assert any("next to the" in text for text in varied)  # landmark referring expressions
    lamp = annotate(T.family_skills("look_in_light", ("book",))[1], state, expert)
    assert "lamp" in lamp


def test_primitive_sampling_covers_all_seven_kinds():
    rng = np.random.default_rng(0)
    plan = F.get_floorplan("train-0")
    world = HouseholdWorld(1)
    kinds = Counter()
    for _ in range(300):
        world.load(0, plan, F.sample_arrangement(plan, rng), T.random_start(plan, rng))
        kinds[T.sample_primitive(HouseState.of(world, 0), rng).kind] += 1
    assert set(kinds) == set(SkillKind)


def _solve(plan, arrangement, start, skills, limit=200):
    world = HouseholdWorld(1, max_steps_per_skill=limit)
    world.load(0, plan, arrangement, start, skills)
    expert = Expert(plan)
    for _ in range(limit * len(skills)):
        if world.chain_pos[0] == len(skills):
            return True
        state = HouseState.of(world, 0)
        action = expert.act(state, skills[world.chain_pos[0]])
        assert world.action_mask[0, action], "the expert chose a masked action"
        world.step(np.array([action]))
    return world.chain_pos[0] == len(skills)


@pytest.mark.parametrize("chain", [
    ["HeatObject(potato)", "HeatObject(potato)"],  # the second starts already satisfied
    ["CleanObject(knife)", "CleanObject(knife)"],
    ["CoolObject(tomato)", "CoolObject(tomato)"],
    ["PickupObject(mug)", "PickupObject(mug)"],
])
def test_expert_completes_a_skill_whose_condition_already_holds(chain):
    from household_helpers import placements, skill
    plan = F.get_floorplan("unseen-0")
    items = [("potato", 5, 1), ("knife", 2, 1), ("tomato", 3, 1), ("mug", 3, 1)]
    assert _solve(plan, placements(plan, items), (4, 3, 0), [skill(c) for c in chain])


def test_expert_toggles_an_open_microwave_and_empties_a_full_one():
    from household_helpers import act, placements, scene, skill
    plan = F.get_floorplan("unseen-0")
    world = scene([], agent=(2, 3, 3))
    act(world, "open microwave")
    expert = Expert(plan)
    toggle = skill("ToggleObject(microwave)")
    for _ in range(2):  # close the door, then switch on
        world.step(np.array([expert.act(HouseState.of(world, 0), toggle)]))
    assert world.rec_on[0].any() and not world.rec_open[0].any()
    full = [("cup", 1, 3), ("plate", 1, 3), ("potato", 5, 1)]
    assert _solve(plan, placements(plan, full), (4, 3, 0), [skill("HeatObject(potato)")])


def test_line_of_sight_is_mirror_symmetric():
    from boss.envs.household.world import _line_of_sight, view_offsets
    plan = F.get_floorplan("unseen-1")
    mirrored = type("Mirrored", (), {"cells": plan.cells[:, ::-1], "height": plan.height,
                                     "width": plan.width})()
    offsets = view_offsets(7)
    seen, seen_mirrored = _line_of_sight(plan, offsets), _line_of_sight(mirrored, offsets)
    for y in range(plan.height):
        for x in range(plan.width):
            north = seen[y, x, 0]
            assert np.array_equal(north, seen_mirrored[y, plan.width - 1 - x, 0][:, ::-1])
