"""Zero-shot evaluation (`boss eval`'s function) and the `ray submit` entry script."""

import json

import pytest
import torch

from boss.config import TaskEvalConfig
from boss.envs.household.world import NUM_ACTIONS, ROTATE_LEFT
from boss.zero_shot import check_evaluation, evaluate_tasks, tasks_table


class Spinner:
    """Turns on the spot: completes nothing."""

    def policy_outputs(self, view, held, direction, language):
        logits = torch.full((len(view), NUM_ACTIONS), -10.0)
        logits[:, ROTATE_LEFT] = 10.0
        return logits


def embed(texts):
    return torch.zeros(len(texts), 384)


class Expert:
    """The scripted expert on the world the evaluation builds (captured by patching
    ``HouseholdWorld``), for the first ``primitives`` primitives of every task; it spins
    after that."""

    def __init__(self, monkeypatch, config: TaskEvalConfig, primitives: int = 99):
        from boss.envs.household import plugin
        from boss.envs.household.tasks import suite_floorplan

        self.tasks = [t for t in suite_floorplan(config.floorplan).tasks
                      for _ in range(config.episodes_per_task)]
        self.primitives = primitives
        self.world = None
        expert = self

        class CapturedWorld(plugin.HouseholdWorld):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **kwargs)
                expert.world = self

        monkeypatch.setattr(plugin, "HouseholdWorld", CapturedWorld)

    def policy_outputs(self, view, held, direction, language):
        from boss.envs.household.expert import Expert as Scripted
        from boss.envs.household.expert import SkillInfeasible
        from boss.envs.household.state import HouseState

        logits = torch.full((len(view), NUM_ACTIONS), -10.0)
        for b, task in enumerate(self.tasks):
            position = int(self.world.chain_pos[b])
            action = ROTATE_LEFT
            if position < min(self.primitives, task.length):
                try:
                    action = Scripted(self.world.plans[b]).act(HouseState.of(self.world, b),
                                                               task.skills[position])
                except SkillInfeasible:
                    pass
            logits[b, action] = 10.0
        return logits


def test_the_expert_solves_every_task_and_stops_early(monkeypatch):
    config = TaskEvalConfig(floorplan="unseen-0", episodes_per_task=1, greedy=True)
    report = evaluate_tasks(Expert(monkeypatch, config), embed, config)
    assert report["success_rate"] == 1.0
    for row in report["tasks"]:
        assert row["mean_return"] == row["length"] and row["success_rate"] == 1.0
        assert row["mean_steps"] < 40 * row["length"]  # stopped when the task was done


def test_a_policy_that_does_nothing_scores_zero_within_the_budget(tmp_path):
    report = evaluate_tasks(Spinner(), embed, TaskEvalConfig(floorplan="unseen-1",
                                                             episodes_per_task=2, greedy=True))
    assert len(report["tasks"]) == 10 and report["mean_return"] == 0.0
    assert report["success_rate"] == 0.0
    for row in report["tasks"]:  # every episode ran its whole budget: 40 steps per primitive
        assert row["mean_steps"] == 40 * row["length"]
    assert sum(v["tasks"] for v in report["by_length"].values()) == 10
    assert "mean return 0.000" in tasks_table(report)


def test_oracle_normalisation_divides_by_the_oracle_return_per_task(tmp_path, monkeypatch):
    config = TaskEvalConfig(episodes_per_task=1, greedy=True)
    oracle = {"tasks": [{"instruction": t.instruction, "mean_return": 2.0 * t.length}
                        for t in Expert(monkeypatch, config).tasks]}
    (tmp_path / "oracle.json").write_text(json.dumps(oracle))
    config = TaskEvalConfig(episodes_per_task=1, greedy=True, oracle=tmp_path / "oracle.json")
    report = evaluate_tasks(Expert(monkeypatch, config, primitives=1), embed, config)
    for row in report["tasks"]:  # one primitive done of each task; the oracle did 2 x length
        assert row["mean_return"] == 1.0
        assert row["oracle_normalised_return"] == pytest.approx(1 / (2 * row["length"]),
                                                                abs=1e-4)  # reports round
    assert report["oracle_normalised_return"] == pytest.approx(
        sum(1 / (2 * r["length"]) for r in report["tasks"]) / 10, abs=1e-3)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="cannot read an oracle report"):
        evaluate_tasks(Spinner(), embed, TaskEvalConfig(oracle=tmp_path / "bad.json"))
    with pytest.raises(ValueError, match="has no tasks"):
        check_evaluation(TaskEvalConfig(floorplan="train-3"))


def test_ray_submit_entry_joins_the_cluster(monkeypatch):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "submit", Path(__file__).resolve().parents[1] / "deploy" / "submit.py")
    submit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(submit)
    seen = []
    monkeypatch.setattr("boss.app.cli.main", lambda argv: seen.append(argv) or 0)
    assert submit.main(["--checkpoint", "c.pt", "--out", "r"]) == 0
    assert seen[-1] == ["bootstrap", "household", "--checkpoint", "c.pt", "--out", "r",
                        "--ray-address", "auto"]
    submit.main(["household", "--out", "r", "--ray-address", "10.0.0.1:6379"])
    assert seen[-1] == ["bootstrap", "household", "--out", "r", "--ray-address", "10.0.0.1:6379"]
