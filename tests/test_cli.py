"""The ``boss`` command through its real entry point: outputs, exit codes, one-line errors."""

import json

import pytest
from support import assert_no_ray_log_line


@pytest.mark.parametrize("args", [
    ["dataset", "household"],  # --out missing
    ["dataset", "household", "--out", "x", "--num-trajectories", "many"],
    ["dataset", "jaco-kitchen", "--out", "x"],
    ["tasks", "household", "--jsn"],
    ["launch-rockets"],
    [],
])
def test_malformed_arguments_exit_2_with_one_line(boss, args, tmp_path):
    result = boss(*args, cwd=tmp_path)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("boss: error: "), result.stderr
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("args, message", [
    (["tasks", "household", "--floorplan", "unseen-7"], "has no tasks"),
    (["floorplans", "household", "--show", "train-99"], "unknown floorplan id"),
    (["dataset", "household", "--out", "d", "--num-trajectories", "0"], "at least 1"),
    (["bootstrap", "household", "--checkpoint", "c.pt", "--out", "o", "--floorplan", "jaco"],
     "--floorplan jaco is a layout of the Jaco kitchen: run `boss bootstrap jaco`"),
    (["report", "jaco", "--floorplans", "unseen-0"],
     "--floorplans unseen-0 is a layout of the household: run `boss report household`"),
])
def test_wrong_values_exit_1_with_one_line(boss, args, message, tmp_path):
    result = boss(*args, cwd=tmp_path)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_tasks_json_lists_the_suite(boss):
    result = boss("tasks", "household", "--json")
    assert result.returncode == 0, result.stderr
    suite = json.loads(result.stdout)
    assert [f["id"] for f in suite["floorplans"]] == [*(f"unseen-{i}" for i in range(4)),
                                                      "val-0"]
    assert [f["split"] for f in suite["floorplans"]] == ["evaluation"] * 4 + ["validation"]
    for floorplan in suite["floorplans"]:
        assert 15 <= len(floorplan["skill_library"]) <= 40
        assert len(floorplan["tasks"]) == 10
        for task in floorplan["tasks"]:
            assert {"instruction", "primitives", "length"} <= set(task)
            assert task["length"] == len(task["primitives"]) and 2 <= task["length"] <= 8


def test_dataset_command_writes_and_refuses_to_overwrite(boss, tmp_path):
    out = tmp_path / "ds"
    args = ["dataset", "household", "--out", str(out), "--num-trajectories", "40", "--seed", "5",
            "--num-parallel-envs", "8"]
    result = boss(*args)
    assert result.returncode == 0, result.stderr
    assert "40 trajectories" in result.stdout and "PickupObject" in result.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["num_trajectories"] == 40 and manifest["config"]["seed"] == 5
    again = boss(*args)
    assert again.returncode == 1 and "--overwrite" in again.stderr
    assert json.loads((out / "manifest.json").read_text()) == manifest


def test_floorplans_command_lists_and_draws(boss):
    listing = boss("floorplans", "household")
    assert listing.returncode == 0 and len(listing.stdout.splitlines()) == 45
    drawing = boss("floorplans", "household", "--show", "unseen-2")
    assert drawing.returncode == 0 and "#FCCSCO" not in drawing.stdout
    from boss.envs.household import floorplan as F

    plan = F.get_floorplan("unseen-2")  # a row of the drawing per row of the grid, at least
    assert "fridge" in drawing.stdout and len(drawing.stdout.splitlines()) >= plan.height


def test_quickstart_refuses_data_the_shipped_policy_was_not_trained_on(boss, tmp_path):
    result = boss("quickstart", "--out", str(tmp_path / "run"), "--num-trajectories", "80")
    assert result.returncode != 0 and "--pretrain" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    result = boss("quickstart", "--out", str(tmp_path / "run"), "--hidden", "32")
    assert result.returncode != 0 and "shipped checkpoint" in result.stderr
    assert not (tmp_path / "run").exists()  # refused before anything ran


def test_quickstart_end_to_end(boss, tmp_path):
    """The README's first command on a tiny budget (--pretrain, so that a tiny policy can
    stand in for the shipped one): dataset, pretraining, then the report over two seeds
    (BOSS-Rand and BOSS bootstrapping on local Ray with a real LLM, the matched No Bootstrap
    control, zero-shot evaluation), printed with its CIs and orderings."""
    run = tmp_path / "run"
    result = boss("quickstart", "--pretrain", "--out", str(run), "--num-trajectories", "80",
                  "--num-updates", "20", "--num-env-steps", "160", "--num-workers", "1",
                  "--warmup-episodes", "1", "--seeds", "0,1",
                  "--episodes-per-task", "1", "--hidden", "32", "--channels", "8",
                  "--language-hidden", "8", "--llm.model", "smollm2-135m",
                  "--llm.num-samples", "2")
    assert result.returncode == 0, result.stderr[-2000:]
    assert_no_ray_log_line(result)  # Ray's own lines went to each run's ray.log
    rows = [line for line in result.stdout.splitlines() if line.startswith("| ")]
    for method in ("No Bootstrap", "No Bootstrap (matched)", "BOSS-Rand", "BOSS"):
        assert sum(line.startswith(f"| {method} |") for line in rows) == 2, method  # IQM, mean
    assert "- BOSS > BOSS-Rand: return:" in result.stdout  # an ordering verdict, 2 seeds
    assert "IQM over 2 seeds x 10 tasks (1 floorplan: unseen-0" in result.stdout
    report = json.loads((run / "results.json").read_text())["report"]
    assert set(report["methods"]) == {"no-bootstrap", "no-bootstrap-matched", "boss-rand",
                                      "boss"}
    assert all(len(m["seeds"]) == 2 for m in report["methods"].values())
    # past the one-episode warm-up both runs trained on what they collected, and the matched
    # control made as many updates as BOSS
    cells = run / "report" / "cells"
    for name in ("boss", "boss-rand"):
        for seed in (0, 1):
            summary = json.loads((cells / name / "unseen-0" / f"seed-{seed}" / "train"
                                  / "summary.json").read_text())
            assert summary["updates"] > 0 and summary["warmup_episodes"] == 1
            # the paper's ratio, exactly: 15 updates per episode after the warm-up
            assert summary["updates_per_trained_episode"] == 15.0, summary
            # every second of the run in one of its phases (each rounded to 0.1 s)
            phases = summary["seconds_by_phase"]
            assert all(v is not None and v >= 0 for v in phases.values()), phases
            assert abs(sum(phases.values()) - summary["seconds"]) <= 0.3, phases
            assert list((cells / name / "unseen-0" / f"seed-{seed}" / "train" / "episodes")
                        .glob("*.mcap"))
    # the household run's logs pass a strict third-party checker, and a browser shows them
    # (no /frame was logged: the pictures are re-rendered from the logged views)
    from viewer_check import assert_logs_pass_the_checker, assert_viewer_shows_the_run

    train = cells / "boss" / "unseen-0" / "seed-0" / "train"
    assert_logs_pass_the_checker(train)
    assert_viewer_shows_the_run(train, tmp_path / "view", boss)
