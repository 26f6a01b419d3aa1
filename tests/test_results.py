"""Aggregation of report cells (boss.app.results) on hand-made evaluations: runs x (floorplan,
task) score matrices, oracle normalisation, near-zero oracle columns, floorplans without a
task length, per-floorplan intervals and orderings."""

import numpy as np
import pytest

from boss.app.results import (
    aggregate,
    floorplan_table,
    orderings_by_floorplan_text,
    report_markdown,
    score_matrix,
    table,
)
from boss.stats import interval_estimate


def cell(method, floorplan, seed, tasks):
    """``tasks``: (length, mean_return, success_rate) per evaluation task, in suite order."""
    rows = [{"instruction": f"{floorplan} task {k}", "length": n, "mean_return": r,
             "success_rate": s} for k, (n, r, s) in enumerate(tasks)]
    by_length = {}
    for n in sorted({n for n, _, _ in tasks}):
        same = [r for r in rows if r["length"] == n]
        by_length[str(n)] = {"mean_return": float(np.mean([r["mean_return"] for r in same])),
                             "success_rate": float(np.mean([r["success_rate"] for r in same]))}
    return {"method": method, "floorplan": floorplan, "seed": seed, "tasks": rows,
            "by_length": by_length,
            "mean_return": float(np.mean([r["mean_return"] for r in rows])),
            "success_rate": float(np.mean([r["success_rate"] for r in rows]))}


def test_score_matrix_is_seeds_by_floorplan_tasks_and_the_ci_is_over_those_entries():
    cells = []
    for seed in range(3):
        cells += [cell("boss", "unseen-0", seed, [(2, 1.0 + seed, 0.0), (2, 0.5, 0.1),
                                                  (8, 2.0, 0.0)]),
                  cell("boss", "unseen-1", seed, [(2, 0.25, 0.2), (7, 3.0, 0.5)])]
    matrix, seeds, tasks = score_matrix(cells, "boss", "2")
    assert seeds == [0, 1, 2] and tasks == ["unseen-0/0", "unseen-0/1", "unseen-1/0"]
    assert matrix[:, 0].tolist() == [1.0, 2.0, 3.0] and matrix[0].tolist() == [1.0, 0.5, 0.25]
    ret, _, all_tasks = score_matrix(cells, "boss", "return")
    assert ret.shape == (3, 5) and len(all_tasks) == 5
    success, _, _ = score_matrix(cells, "boss", "success")
    assert success[0].tolist() == [0.0, 0.1, 0.0, 0.2, 0.5]
    seven, _, seven_tasks = score_matrix(cells, "boss", "7")  # unseen-0 has no length 7
    assert seven.shape == (3, 1) and seven_tasks == ["unseen-1/0"]
    results = aggregate(cells, reps=300)
    boss = results["methods"]["boss"]
    # the interval is the IQM of the [3 seeds x 5 tasks] matrix, not of per-floorplan means
    assert boss["raw"]["return"] == interval_estimate(ret, reps=300).to_json()
    assert boss["tasks"] == 5 and boss["seeds"] == [0, 1, 2]
    assert "3 seeds x 5 tasks (2 floorplans: unseen-0, unseen-1" in results["interval_over"]
    assert "Intervals: IQM over 3 seeds x 5 tasks" in report_markdown(results)
    # per floorplan: the same over that floorplan's tasks alone
    one = boss["by_floorplan"]["unseen-1"]["raw"]["return"]
    assert one == interval_estimate(ret[:, 3:], reps=300).to_json()
    assert "unseen-1 return" in floorplan_table(results)
    # a seed that only one floorplan has so far counts in none of the aggregate's columns,
    # not even in a length only that floorplan has: every column is over the same runs
    extra = [*cells, cell("boss", "unseen-1", 3, [(2, 9.0, 1.0), (7, 9.0, 1.0)])]
    later = aggregate(extra, reps=300)["methods"]["boss"]
    assert later["seeds"] == [0, 1, 2] and later["raw"]["7"] == boss["raw"]["7"]
    assert later["by_floorplan"]["unseen-1"]["seeds"] == [0, 1, 2, 3]


def test_oracle_normalisation_per_floorplan_and_length_and_near_zero_columns():
    cells = []
    for seed in range(3):
        cells += [cell("oracle", "unseen-0", seed, [(2, 2.0, 0.5), (8, 0.0, 0.5)]),
                  cell("oracle", "unseen-1", seed, [(2, 1.0, 0.25), (7, 4.0, 0.25)]),
                  cell("boss", "unseen-0", seed, [(2, 1.0, 0.1), (8, 0.5, 0.1)]),
                  cell("boss", "unseen-1", seed, [(2, 0.5, 0.1), (7, 1.0, 0.1)])]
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
    # 0.1 / 0.5 and 0.1 / 0.25 on three seeds x two tasks each: IQM of 6x.2, 6x.4 = 0.3
    assert boss["normalised"]["success"]["estimate"] == pytest.approx(0.3)
    # the return is normalised by the oracle's mean return on the floorplan (1.0 and 2.5)
    assert boss["normalised"]["return"]["mean"] == pytest.approx(
        np.mean([1.0 / 1.0, 0.5 / 1.0, 0.5 / 2.5, 1.0 / 2.5]))
    assert [r["claim"] for r in results["orderings"]] == ["Oracle > BOSS"]
    assert results["orderings"][0]["return"] == "holds"


def test_orderings_include_the_confound_and_the_oracle_above_each_method_per_floorplan():
    cells = []
    for seed in range(4):
        for floorplan, gap in (("unseen-0", 1.0), ("unseen-1", 0.0)):
            noise = 0.01 * seed
            cells += [cell("boss", floorplan, seed, [(2, 1.0 + gap + noise, 0.5)] * 2),
                      cell("boss-rand-llm-names", floorplan, seed, [(2, 1.0 + noise, 0.2)] * 2),
                      cell("boss-rand", floorplan, seed, [(2, 0.5 + noise, 0.1)] * 2),
                      cell("oracle", floorplan, seed, [(2, 2.5 + noise, 1.0)] * 2)]
    results = aggregate(cells, reps=200)
    claims = {r["claim"]: r for r in results["orderings"]}
    assert {"BOSS > BOSS-Rand (LLM names)", "BOSS-Rand (LLM names) > BOSS-Rand",
            "Oracle > BOSS", "Oracle > BOSS-Rand", "Oracle > BOSS-Rand (LLM names)"} <= set(claims)
    per = results["orderings_by_floorplan"]
    by = {f: {r["claim"]: r for r in rows} for f, rows in per.items()}
    assert by["unseen-0"]["BOSS > BOSS-Rand (LLM names)"]["return"] == "holds"
    assert by["unseen-1"]["BOSS > BOSS-Rand (LLM names)"]["return"] != "holds"
    text = orderings_by_floorplan_text(results)
    assert "- BOSS > BOSS-Rand (LLM names): return holds on 1/2" in text
    assert "- Oracle > BOSS: return holds on 2/2" in text


def _hand_made_report(out, floorplans, seeds=(0, 1), checkpoint_sha="a" * 64):
    import json as _json

    plan = {"checkpoint_sha256": checkpoint_sha, "dataset_sha256": "b" * 64,
            "num_env_steps": 100, "warmup_episodes": 1, "learner_mode": "async",
            "episodes_per_task": 2, "num_workers": 1, "envs_per_worker": 1,
            "llm": {"model": "gemma3-270m"}, "methods": ["boss", "oracle"],
            "method_settings": {"boss": {}, "oracle": {}}, "floorplans": list(floorplans),
            "seeds": list(seeds), "invocations": [{"commit": "c0ffee", "clean": True}],
            "created": "then", "checkpoint_config": {}}
    out.mkdir(parents=True)
    (out / "plan.json").write_text(_json.dumps(plan))
    for floorplan in floorplans:
        for seed in seeds:
            for method, value in (("boss", 1.0 + 0.1 * seed), ("oracle", 2.0 + 0.1 * seed)):
                c = cell(method, floorplan, seed, [(2, value, 0.5), (3, value, 0.0)])
                c["training"] = {"kind": "bootstrap", "run_dir": str(out / method / str(seed))}
                path = out / "cells" / method / floorplan / f"seed-{seed}" / "eval.json"
                path.parent.mkdir(parents=True)
                path.write_text(_json.dumps(c))
    return out


def test_machine_paths_become_relative_to_the_checkout_or_lose_their_directories(tmp_path):
    from boss.app.report import portable, repository_of

    checkout = tmp_path / "repo"
    (checkout / "runs" / "r").mkdir(parents=True)
    (checkout / ".git").write_text("gitdir: elsewhere")  # a worktree's .git is a file
    assert repository_of(checkout / "runs" / "r") == checkout
    value = {"checkpoint": str(checkout / "runs" / "r" / "latest.pt"),
             "gifs": [str(checkout / "runs" / "a.gif"), "/tmp/x/b.gif"],
             "training": {"run_dir": "/elsewhere/run", "kind": "bootstrap"},
             "topic": "/episode/step", "dataset": "runs/rep/dataset"}
    assert portable(value, (checkout,)) == {
        "checkpoint": "runs/r/latest.pt", "gifs": ["runs/a.gif", "b.gif"],
        "training": {"run_dir": "run", "kind": "bootstrap"}, "topic": "/episode/step",
        "dataset": "runs/rep/dataset"}


def test_no_committed_result_names_a_directory_of_the_machine_it_was_made_on():
    import json as _json
    import re
    from pathlib import Path

    absolute = re.compile(r'"/(?:[^"/\s]+/)+[^"/\s]*"')  # "/a/b...": two parts or more
    # a path inside a longer string: a command's `--base /tmp/base`, `PY=/work/x/python`
    embedded = re.compile(r"(?:^|[\s=:(,'\"])(/(?:tmp|work|root|home|mnt|Users|private|var|opt|"
                          r"srv|data|scratch)/[^\s\"']*)")
    results = Path(__file__).resolve().parents[1] / "docs" / "results"
    for path in results.rglob("*"):
        if not path.is_file() or path.suffix not in (".json", ".md", ".txt", ".sh", ".jsonl"):
            continue
        text = path.read_text()
        found = [*absolute.findall(text), *embedded.findall(text)]
        assert not found, f"{path.relative_to(results)}: {found[:2]}"
        if path.suffix == ".json":
            _json.loads(text)


def test_publish_copies_small_files_merges_stages_and_refuses_another_plan(tmp_path):
    import json as _json

    from boss.app.report import publish_report

    dest = tmp_path / "docs" / "results" / "x"
    first = _hand_made_report(tmp_path / "stage0", ["unseen-0"])
    (first / "cells" / "boss" / "unseen-0" / "seed-0" / "train").mkdir()
    (first / "cells" / "boss" / "unseen-0" / "seed-0" / "train" / "big.mcap").write_bytes(b"x")
    results = publish_report(first, dest, reps=100)
    assert results["cells"] == 4 and results["floorplans"] == ["unseen-0"]
    assert not list(dest.rglob("*.mcap")) and (dest / "table.md").exists()
    second = _hand_made_report(tmp_path / "stage1", ["unseen-1"])
    results = publish_report(second, dest, reps=100)
    assert results["cells"] == 8 and results["floorplans"] == ["unseen-0", "unseen-1"]
    plan = _json.loads((dest / "plan.json").read_text())
    assert plan["floorplans"] == ["unseen-0", "unseen-1"]
    assert [s["floorplans"] for s in plan["stages"]] == [["unseen-0"], ["unseen-1"]]
    assert results["methods"]["boss"]["tasks"] == 4  # 2 floorplans x 2 tasks
    assert _json.loads((dest / "results.json").read_text())["cells"] == 8
    # no path of this machine in what is published (the report's directory is outside any
    # checkout here, so its paths keep their last part; under one they are relative to it)
    text = "".join(p.read_text() for p in dest.rglob("*.json"))
    assert str(tmp_path) not in text
    assert plan["stages"][0]["report"] == "stage0"
    # republishing a stage replaces it, not duplicates it
    assert publish_report(first, dest, reps=100)["cells"] == 8
    assert len(_json.loads((dest / "plan.json").read_text())["stages"]) == 2
    other = _hand_made_report(tmp_path / "other", ["unseen-2"], checkpoint_sha="c" * 64)
    with pytest.raises(ValueError, match="checkpoint_sha256"):
        publish_report(other, dest, reps=100)
