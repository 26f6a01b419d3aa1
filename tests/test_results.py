"""Aggregation of report cells (boss.results) on hand-made evaluations: score matrices,
oracle normalisation, near-zero oracle columns, floorplans without a task length."""

import pytest

from boss.results import aggregate, score_matrix, table


def cell(method, floorplan, seed, by_length, success=0.1):
    rows = {n: {"mean_return": r} for n, r in by_length.items()}
    mean = sum(by_length.values()) / len(by_length)
    return {"method": method, "floorplan": floorplan, "seed": seed, "by_length": rows,
            "mean_return": mean, "success_rate": success}


def test_oracle_normalisation_per_floorplan_and_length_and_near_zero_columns():
    cells = []
    for seed in range(3):
        cells += [cell("oracle", "unseen-0", seed, {"2": 2.0, "8": 0.0}, success=0.5),
                  cell("oracle", "unseen-1", seed, {"2": 1.0, "7": 4.0}, success=0.25),
                  cell("boss", "unseen-0", seed, {"2": 1.0, "8": 0.5}, success=0.1),
                  cell("boss", "unseen-1", seed, {"2": 0.5, "7": 1.0}, success=0.1)]
    results = aggregate(cells, reps=200)
    boss = results["methods"]["boss"]
    assert results["columns"] == ["2", "7", "8", "return", "success"]
    # length 2: 1/2 on unseen-0 and 0.5/1 on unseen-1
    assert boss["normalised"]["2"]["estimate"] == pytest.approx(0.5)
    assert boss["normalised"]["7"]["estimate"] == pytest.approx(0.25)  # unseen-1 only
    assert boss["raw"]["7"]["estimate"] == pytest.approx(1.0)
    # the oracle scores 0 on length 8: shown raw, marked
    assert boss["normalised"]["8"] == {**boss["raw"]["8"], "normalised": False}
    assert "†" in table(results, "normalised") and "†" not in table(results, "raw")
    # 0.1 / 0.5 and 0.1 / 0.25 on three seeds each: IQM of [.2 .2 .2 .4 .4 .4] = 0.3
    assert boss["normalised"]["success"]["estimate"] == pytest.approx(0.3)
    matrix, seeds, floorplans = score_matrix(cells, "boss", "7")
    assert matrix.shape == (3, 1) and floorplans == ["unseen-1"] and seeds == [0, 1, 2]
    assert [r["claim"] for r in results["orderings"]] == ["Oracle > BOSS"]
    assert results["orderings"][0]["return"] == "holds"
