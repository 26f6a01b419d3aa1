"""Zero-shot evaluation on long-horizon tasks (``boss eval``).

Every method (No Bootstrap, BOSS-Rand, BOSS, ...) is scored by this one function: the policy
gets a task's high-level instruction only ("Put a heated mug on the table"), starts from the
task's fixed arrangement and pose, and has ``max_steps_per_primitive`` steps for each primitive
the task needs, spent as it likes. The environment's detectors track the task's primitives in
order; the return is the number completed, success is completing all of them.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from boss.envs.household import floorplan as F
from boss.envs.household.tasks import suite_floorplan
from boss.envs.household.world import HouseholdWorld
from boss.evaluation import OBS_KEYS, LanguagePolicy, choose_actions, stack_frames


@dataclass(frozen=True)
class TaskEvalConfig:
    """How to evaluate zero-shot execution of a floorplan's evaluation tasks."""

    floorplan: str = "unseen-0"
    """Held-out floorplan whose 10 evaluation tasks are run (unseen-0 ... unseen-3)."""
    episodes_per_task: int = 5
    """Episodes per task (sampled actions differ between them)."""
    seed: int = 0
    """Seed of action sampling."""
    max_steps_per_primitive: int = 40
    """Step budget per primitive the task needs (the paper's 40)."""
    greedy: bool = False
    """Take the most likely action instead of sampling from the policy."""
    oracle: Path | None = None
    """A `boss eval --json` report of the oracle; returns are then also reported divided by
    the oracle's return on the same task."""

    def validate(self) -> None:
        if self.episodes_per_task < 1 or self.max_steps_per_primitive < 1:
            raise ValueError("episodes_per_task and max_steps_per_primitive must be positive")
        suite_floorplan(self.floorplan)  # raises for a floorplan without evaluation tasks


def evaluate_tasks(policy: LanguagePolicy, embed, config: TaskEvalConfig, history: int = 1,
                   observation: dict | None = None) -> dict:
    """Return and success per evaluation task of ``config.floorplan``, batched over all
    episodes. ``embed(list[str]) -> [N, 384]``; ``observation`` holds the view settings the
    policy was trained with."""
    config.validate()
    oracle = _load_oracle(config.oracle) if config.oracle else None
    started = time.perf_counter()
    entry = suite_floorplan(config.floorplan)
    plan = F.get_floorplan(config.floorplan)
    tasks = [task for task in entry.tasks for _ in range(config.episodes_per_task)]
    n = len(tasks)
    world = HouseholdWorld(n, max_steps_per_skill=10**9, **(observation or {}))
    for env, task in enumerate(tasks):
        world.load(env, plan, task.arrangement, task.start, skills=task.skills, refresh=False)
    world.refresh(np.arange(n))

    torch_rng = torch.Generator().manual_seed(config.seed)
    language = embed([task.instruction for task in tasks])
    budget = np.array([config.max_steps_per_primitive * task.length for task in tasks])
    steps = np.zeros(n, np.int64)
    active = np.ones(n, bool)
    frames = [{k: world.obs[k].copy() for k in OBS_KEYS}] * history
    while active.any():
        obs = stack_frames(frames)
        with torch.no_grad():
            logits = policy.action_logits(obs["view"], obs["held"], obs["direction"], language)
        actions = choose_actions(logits, world.action_mask, config.greedy, torch_rng)
        outcome = world.step(actions, active)
        frames = frames[1:] + [{k: world.obs[k].copy() for k in OBS_KEYS}]
        steps += active
        active &= ~(outcome.chain_completed | (steps >= budget))
    completed = world.chain_pos.copy()
    return _report(entry, config, completed, steps, oracle, time.perf_counter() - started)


def _load_oracle(path: Path) -> dict[str, float]:
    try:
        report = json.loads(Path(path).read_text())
        return {row["instruction"]: float(row["mean_return"]) for row in report["tasks"]}
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"cannot read an oracle report from {path}: {err}") from None


def _report(entry, config: TaskEvalConfig, completed, steps, oracle, seconds: float) -> dict:
    k = config.episodes_per_task
    rows = []
    for i, task in enumerate(entry.tasks):
        returns = completed[i * k:(i + 1) * k].astype(float)
        row = {"instruction": task.instruction, "length": task.length,
               "primitives": list(task.primitives),
               "mean_return": round(float(returns.mean()), 4),
               "success_rate": round(float((returns >= task.length).mean()), 4),
               "mean_steps": round(float(steps[i * k:(i + 1) * k].mean()), 1)}
        if oracle is not None:
            best = oracle.get(task.instruction)
            row["oracle_normalised_return"] = (round(row["mean_return"] / best, 4)
                                               if best else None)
        rows.append(row)
    by_length = {}
    for length in sorted({row["length"] for row in rows}):
        same = [row for row in rows if row["length"] == length]
        by_length[str(length)] = {
            "tasks": len(same),
            "mean_return": round(float(np.mean([r["mean_return"] for r in same])), 4),
            "success_rate": round(float(np.mean([r["success_rate"] for r in same])), 4)}
    report = {
        "floorplan": config.floorplan, "episodes_per_task": k, "seed": config.seed,
        "greedy": config.greedy, "max_steps_per_primitive": config.max_steps_per_primitive,
        "mean_return": round(float(np.mean([r["mean_return"] for r in rows])), 4),
        "success_rate": round(float(np.mean([r["success_rate"] for r in rows])), 4),
        "by_length": by_length, "tasks": rows, "seconds": round(seconds, 1),
    }
    if oracle is not None:
        normalised = [r["oracle_normalised_return"] for r in rows
                      if r["oracle_normalised_return"] is not None]
        report["oracle_normalised_return"] = (round(float(np.mean(normalised)), 4)
                                              if normalised else None)
    return report


def tasks_table(report: dict) -> str:
    lines = [f"{report['floorplan']}: zero-shot, {report['episodes_per_task']} episode(s) per "
             f"task, {report['max_steps_per_primitive']} steps per primitive",
             f"{'len':>3}  {'return':>6}  {'success':>7}  instruction"]
    for row in report["tasks"]:
        lines.append(f"{row['length']:>3}  {row['mean_return']:>6.2f}  "
                     f"{row['success_rate']:>7.0%}  {row['instruction']}")
    lines.append("by task length: " + ", ".join(
        f"{n}: return {v['mean_return']:.2f} success {v['success_rate']:.0%}"
        for n, v in report["by_length"].items()))
    summary = f"mean return {report['mean_return']:.3f}, success {report['success_rate']:.1%}"
    if "oracle_normalised_return" in report:
        summary += f", oracle-normalised return {report['oracle_normalised_return']}"
    lines.append(summary + f"  ({report['seconds']} s)")
    return "\n".join(lines)
