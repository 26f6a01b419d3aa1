"""Success detectors of the seven primitive skill types: positive and negative cases."""

import numpy as np
import pytest
from household_helpers import act, scene, skill

from boss.envs.household import catalog as C
from boss.envs.household.skills import Skill, SkillKind

TO_MICROWAVE = ("rotate_left", "rotate_left", "move_ahead", "rotate_right")  # from (2, 2, N)
TO_FRIDGE = ("rotate_left", "move_ahead", "rotate_right")  # from (2, 2, N)
TO_SINK = ("rotate_right", "move_ahead", "rotate_left")  # from (3, 2, N)


def test_pickup_rewards_the_named_type_once():
    world = scene([("apple", 2, 1), ("mug", 2, 1)], skills=[skill("PickupObject(mug)")])
    assert act(world, "pickup apple") == [0.0]  # wrong type
    assert act(world, "put countertop", "pickup mug") == [0.0, 1.0]
    assert world.chain_pos[0] == 1


def test_pickup_not_from_excludes_the_source_receptacle():
    world = scene([("mug", 2, 1)], skills=[skill("PickupObject(mug, not_from=countertop)")])
    assert act(world, "pickup mug") == [0.0]


def test_navigation_never_rewards():
    world = scene([("mug", 2, 1)], skills=[skill("PickupObject(mug)")])
    assert act(world, "rotate_left", "move_ahead", "rotate_right", "rotate_right") == [0.0] * 4


def test_put_requires_the_object_to_pass_through_the_hand():
    world = scene([("mug", 2, 1)], skills=[skill("PickupObject(mug)"),
                                           skill("PutObject(mug, countertop)")])
    assert act(world, "pickup mug", "put countertop") == [1.0, 1.0]


def test_put_object_already_in_place_does_not_count():
    world = scene([("mug", 1, 4)], agent=(2, 4, 3), skills=[skill("PutObject(mug, cabinet)")])
    assert act(world, "open cabinet", "close cabinet", "open cabinet") == [0.0, 0.0, 0.0]
    # taking it out and putting it back does count: it was held in between
    assert act(world, "pickup mug", "put cabinet") == [0.0, 1.0]


def test_put_wrong_receptacle_or_wrong_object_does_not_count():
    world = scene([("mug", 2, 1), ("apple", 2, 1)],
                  skills=[skill("PutObject(mug, cabinet)")])
    assert act(world, "pickup mug", "put countertop") == [0.0, 0.0]
    assert act(world, "pickup apple", "put countertop") == [0.0, 0.0]


def test_heat_needs_heated_object_held_and_microwave_closed():
    world = scene([("mug", 2, 1)], skills=[skill("HeatObject(mug)")])
    rewards = act(world, "pickup mug", *TO_MICROWAVE, "open microwave", "put microwave")
    act(world, "toggle_on microwave", feasible=False)  # not while the door is open
    rewards += act(world, "close microwave", "toggle_on microwave", "toggle_off microwave",
                   "open microwave", "pickup mug")
    assert sum(rewards) == 0.0  # holding the hot mug, but the door is still open
    assert act(world, "close microwave") == [1.0]


def test_heat_without_holding_the_object_does_not_count():
    world = scene([("mug", 2, 1)], skills=[skill("HeatObject(mug)")])
    act(world, "pickup mug", *TO_MICROWAVE, "open microwave", "put microwave",
        "close microwave")
    assert act(world, "toggle_on microwave", "toggle_off microwave") == [0.0, 0.0]


def test_cool_needs_cooled_object_held_and_fridge_closed():
    world = scene([("tomato", 2, 1)], skills=[skill("CoolObject(tomato)")])
    rewards = act(world, "pickup tomato", *TO_FRIDGE, "open fridge", "put fridge",
                  "close fridge", "open fridge", "pickup tomato")
    assert sum(rewards) == 0.0
    assert act(world, "close fridge") == [1.0]


def test_putting_in_an_open_fridge_does_not_cool():
    world = scene([("tomato", 2, 1)], skills=[skill("CoolObject(tomato)")])
    act(world, "pickup tomato", *TO_FRIDGE, "open fridge", "put fridge", "pickup tomato")
    assert act(world, "close fridge") == [0.0]  # it was never inside with the door shut


def test_things_that_start_in_the_fridge_are_cold():
    world = scene([("tomato", 1, 1)], agent=(1, 2, 0), skills=[skill("CoolObject(tomato)")])
    assert act(world, "open fridge", "pickup tomato", "close fridge") == [0.0, 0.0, 1.0]


def test_clean_needs_cleaned_object_held_and_faucet_off():
    world = scene([("fork", 3, 1)], agent=(3, 2, 0), skills=[skill("CleanObject(fork)")])
    rewards = act(world, "pickup fork", *TO_SINK, "put sink_basin", "toggle_on faucet",
                  "pickup fork")
    assert sum(rewards) == 0.0  # water still running
    assert act(world, "toggle_off faucet") == [1.0]


def test_clean_without_running_water_does_not_count():
    world = scene([("fork", 3, 1)], agent=(3, 2, 0), skills=[skill("CleanObject(fork)")])
    assert act(world, "pickup fork", *TO_SINK, "put sink_basin", "pickup fork") == [0.0] * 6


def test_toggle_rewards_switching_the_named_type_on():
    world = scene([], agent=(2, 9, 3), skills=[skill("ToggleObject(lamp)")] * 2)
    assert act(world, "toggle_on lamp") == [1.0]
    assert act(world, "toggle_off lamp", "toggle_on lamp") == [0.0, 1.0]


def test_toggle_of_another_type_does_not_count():
    world = scene([], agent=(2, 3, 3), skills=[skill("ToggleObject(lamp)")])
    assert act(world, "toggle_on microwave") == [0.0]


def test_slice_needs_a_knife_and_the_named_type():
    world = scene([("knife", 2, 1), ("tomato", 3, 1), ("apple", 3, 1)], agent=(3, 2, 0),
                  skills=[skill("SliceObject(tomato)")])
    act(world, "slice tomato", feasible=False)  # no knife in hand
    act(world, "rotate_left", "move_ahead", "rotate_right", "pickup knife", "rotate_right",
        "move_ahead", "rotate_left")
    assert act(world, "slice apple") == [0.0]
    assert act(world, "slice tomato") == [1.0]
    types = set(world.obj_type[0].tolist())
    assert {C.type_id("tomato_slice"), C.type_id("apple_slice")} <= types


def test_chain_rewards_each_primitive_in_order():
    skills = [skill("PickupObject(mug)"), skill("PutObject(mug, countertop)")]
    world = scene([("mug", 2, 1), ("apple", 2, 1)], skills=list(reversed(skills)))
    # the chain starts with Put, so the first pickup is not rewarded; the second one is
    assert act(world, "pickup mug", "put countertop", "pickup mug") == [0.0, 1.0, 1.0]
    assert world.chain_pos[0] == 2


def test_timeout_after_max_steps_without_progress():
    world = scene([("mug", 2, 1)], skills=[skill("PickupObject(mug)")])
    for _ in range(world.max_steps_per_skill):
        outcome = world.step(np.array([1]))  # rotate forever
    assert outcome.timed_out[0] and not outcome.chain_completed[0]


@pytest.mark.parametrize("text", [
    "PickupObject(mug)", "PutObject(mug, dining_table)", "HeatObject(apple_slice)",
    "PickupObject(book, not_from=desk)", "ToggleObject(lamp)", "SliceObject(bread)",
])
def test_skill_string_round_trip(text):
    assert str(Skill.parse(text)) == text


@pytest.mark.parametrize("kind, args, message", [
    (SkillKind.HEAT, ("keys",), "cannot be the object"),
    (SkillKind.PUT, ("mug", "stove_burner"), "does not hold"),
    (SkillKind.PICKUP, ("fridge",), "movable"),
    (SkillKind.TOGGLE, ("mug",), "cannot be toggled"),
    (SkillKind.PICKUP, ("spaceship",), "unknown object"),
])
def test_invalid_skills_are_rejected_clearly(kind, args, message):
    with pytest.raises(ValueError, match=message):
        Skill(kind, *args)


def test_appliances_only_change_objects_they_apply_to():
    # a bowl cannot be heated (catalogue), a mug can; bread cannot be cleaned
    world = scene([("bowl", 1, 3), ("mug", 1, 3)], agent=(2, 3, 3))
    act(world, "toggle_on microwave")
    flags = {int(t): int(f) for t, f in zip(world.obj_type[0], world.obj_flags[0], strict=True)
             if t >= 0}
    assert flags[C.type_id("mug")] & C.HEATED and not flags[C.type_id("bowl")] & C.HEATED
