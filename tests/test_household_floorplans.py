"""Floorplans: enough of them, reproducible, usable, and held-out ones really held out."""

import numpy as np
import pytest

from boss.envs.household import catalog as C
from boss.envs.household import floorplan as F

TRAIN = F.floorplan_ids("train")


def test_at_least_forty_training_four_unseen_and_one_validation_floorplan():
    assert len(TRAIN) >= 40
    assert F.floorplan_ids("unseen") == [f"unseen-{i}" for i in range(4)]
    assert F.floorplan_ids("validation") == ["val-0"]
    assert F.floorplan_ids() == [*TRAIN, *F.floorplan_ids("unseen"), "val-0"]
    with pytest.raises(ValueError, match="unknown floorplan split"):
        F.floorplan_ids("test")


def test_generation_is_reproducible_and_varied():
    a, b = F.generate_floorplan(11), F.generate_floorplan(11)
    assert np.array_equal(a.cells, b.cells) and a.arrangement == b.arrangement
    layouts = {F.get_floorplan(i).to_text() for i in TRAIN}
    assert len(layouts) == len(TRAIN)


@pytest.mark.parametrize("floorplan_id", F.floorplan_ids())
def test_every_floorplan_is_usable(floorplan_id):
    plan = F.get_floorplan(floorplan_id)
    F.validate_floorplan(plan)  # connected floor, every piece of furniture reachable
    assert len(plan.rooms) >= 3 and "kitchen" in plan.rooms
    types = {r.type.name for r in plan.receptacles}
    assert {"fridge", "microwave", "sink_basin", "countertop", "lamp"} <= types


def test_the_catalogue_covers_alfred_receptacles_and_objects():
    receptacles = {r.name for r in C.RECEPTACLES}
    assert {"countertop", "dining_table", "coffee_table", "fridge", "microwave", "sink_basin",
            "cabinet", "drawer", "shelf", "sofa", "bed", "desk", "garbage_can",
            "stove_burner", "dish_rack"} <= receptacles
    assert len(C.MOVABLES) >= 25
    used = {r.type.name for i in F.floorplan_ids() for r in F.get_floorplan(i).receptacles}
    assert receptacles <= used
    openable = {t.name for t in C.TYPES if t.openable}
    assert openable == {"fridge", "microwave", "cabinet", "drawer"}
    toggleable = {t.name for t in C.TYPES if t.toggle_as}
    assert {"lamp", "microwave", "stove_burner", "sink_basin"} <= toggleable


def test_unseen_layouts_and_arrangements_never_occur_in_training():
    for unseen_id in (*F.UNSEEN_IDS, *F.VALIDATION_IDS):
        unseen = F.get_floorplan(unseen_id)
        for train_id in TRAIN:
            train = F.get_floorplan(train_id)
            assert unseen.cells.shape != train.cells.shape or not np.array_equal(
                unseen.cells, train.cells), f"{unseen_id} repeats {train_id}"
        assert not unseen.randomize_objects and len(unseen.tasks) == 10


def test_training_arrangements_are_resampled_and_respect_capacity():
    plan = F.get_floorplan("train-3")
    rng = np.random.default_rng(0)
    first, second = F.sample_arrangement(plan, rng), F.sample_arrangement(plan, rng)
    assert first != second
    for arrangement in (first, second):
        load = np.bincount([p.receptacle for p in arrangement], minlength=len(plan.receptacles))
        capacity = C.CAPACITY[[r.type_id for r in plan.receptacles]]
        assert (load <= capacity).all()
        for p in arrangement:
            assert C.ACCEPTS[plan.receptacles[p.receptacle].type_id, p.type_id]


@pytest.mark.parametrize("text, message", [
    ("map:\n###\n#X#\n###\n", "unknown map character 'X'"),
    ("map:\n###\n#..\n###\nrooms:\na 1 1\n", "outer ring"),
    ("map:\n#####\n#.#.#\n#####\nrooms:\na 1 1\nb 3 1\n", "cut off"),
    ("map:\n####\n#.F#\n####\nrooms:\nk 1 1\nobjects:\napple @ fridge 2 1\nrocket @ fridge 2 1\n",
     "unknown object"),
    ("map:\n####\n#.F#\n####\nrooms:\nk 1 1\nobjects:\napple @ sofa 2 1\n", "no sofa at"),
])
def test_malformed_floorplan_text_is_rejected_clearly(text, message):
    with pytest.raises(ValueError, match=message):
        F.parse_floorplan("bad", text)


def test_unknown_floorplan_id_is_rejected_clearly():
    with pytest.raises(ValueError,
                       match="expected train-0 … train-39, unseen-0 … unseen-3 or val-0"):
        F.get_floorplan("train-40")


def test_the_validation_floorplan_is_none_of_the_unseen_ones():
    val = F.get_floorplan("val-0")
    for unseen_id in F.UNSEEN_IDS:
        unseen = F.get_floorplan(unseen_id)
        assert val.cells.shape != unseen.cells.shape or not np.array_equal(
            val.cells, unseen.cells), f"val-0 repeats {unseen_id}"
        assert {t.instruction for t in val.tasks}.isdisjoint(t.instruction
                                                             for t in unseen.tasks)
