"""Zero-shot evaluation (`boss eval`'s function) and the `ray submit` entry script."""

import json

import pytest
import torch

from boss.envs.household.world import NUM_ACTIONS, ROTATE_LEFT
from boss.zero_shot import TaskEvalConfig, evaluate_tasks, tasks_table


class Spinner:
    """Turns on the spot: completes nothing."""

    def action_logits(self, view, held, direction, language):
        logits = torch.full((len(view), NUM_ACTIONS), -10.0)
        logits[:, ROTATE_LEFT] = 10.0
        return logits


def embed(texts):
    return torch.zeros(len(texts), 384)


def test_a_policy_that_does_nothing_scores_zero_within_the_budget(tmp_path):
    report = evaluate_tasks(Spinner(), embed, TaskEvalConfig(floorplan="unseen-1",
                                                             episodes_per_task=2, greedy=True))
    assert len(report["tasks"]) == 10 and report["mean_return"] == 0.0
    assert report["success_rate"] == 0.0
    for row in report["tasks"]:  # every episode ran its whole budget: 40 steps per primitive
        assert row["mean_steps"] == 40 * row["length"]
    assert sum(v["tasks"] for v in report["by_length"].values()) == 10
    assert "mean return 0.000" in tasks_table(report)


def test_oracle_normalisation_divides_by_the_oracle_return_per_task(tmp_path):
    base = evaluate_tasks(Spinner(), embed, TaskEvalConfig(episodes_per_task=1))
    oracle = {"tasks": [{"instruction": r["instruction"], "mean_return": r["length"]}
                        for r in base["tasks"]]}
    (tmp_path / "oracle.json").write_text(json.dumps(oracle))
    report = evaluate_tasks(Spinner(), embed, TaskEvalConfig(episodes_per_task=1,
                                                             oracle=tmp_path / "oracle.json"))
    assert report["oracle_normalised_return"] == 0.0
    assert all(r["oracle_normalised_return"] == 0.0 for r in report["tasks"])
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="cannot read an oracle report"):
        evaluate_tasks(Spinner(), embed, TaskEvalConfig(oracle=tmp_path / "bad.json"))
    with pytest.raises(ValueError, match="has no evaluation tasks"):
        TaskEvalConfig(floorplan="train-3").validate()


def test_ray_submit_entry_joins_the_cluster(monkeypatch):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "submit", Path(__file__).resolve().parents[1] / "deploy" / "submit.py")
    submit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(submit)
    seen = []
    monkeypatch.setattr("boss.cli.main", lambda argv: seen.append(argv) or 0)
    assert submit.main(["--checkpoint", "c.pt", "--out", "r"]) == 0
    assert seen[-1] == ["bootstrap", "household", "--checkpoint", "c.pt", "--out", "r",
                        "--ray-address", "auto"]
    submit.main(["household", "--out", "r", "--ray-address", "10.0.0.1:6379"])
    assert seen[-1] == ["bootstrap", "household", "--out", "r", "--ray-address", "10.0.0.1:6379"]
