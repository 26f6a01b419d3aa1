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
from pathlib import Path

import numpy as np
import torch

from boss.config import TaskEvalConfig
from boss.envs.household import floorplan as F
from boss.envs.household.tasks import suite_floorplan
from boss.envs.household.world import HouseholdWorld
from boss.evaluation import LanguagePolicy, choose_actions
from boss.planners import SkillPlanner
from boss.trajectory import OBS_KEYS, FrameHistory, repeated


def evaluate_tasks(policy: LanguagePolicy, embed, config: TaskEvalConfig, history: int = 1,
                   observation: dict | None = None, planner: SkillPlanner | None = None) -> dict:
    """Return and success per evaluation task of ``config.floorplan``, batched over all
    episodes. ``embed(list[str]) -> [N, 384]``; ``observation`` holds the view settings the
    policy was trained with.

    Without a planner the policy is conditioned on the task's instruction throughout. With
    one (``policy`` must then also answer ``values``), the planner picks a library skill at
    the start and after every completed primitive (the environment's progress signal), the
    policy is conditioned on that skill and its frame history restarts."""
    config.validate()
    given = "none" if planner is None else planner.name
    if given != config.planner:
        raise ValueError(f"the evaluation asks for planner {config.planner!r} but was given "
                         f"{given!r}")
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
    planning = _Planning(planner, policy, embed, tasks, history, config.plan_log) \
        if planner is not None else None
    texts = [task.instruction for task in tasks]
    if planning is not None:
        texts = planning.choose(world, np.arange(n), texts)
    language = embed(texts).clone()
    budget = np.array([config.max_steps_per_primitive * task.length for task in tasks])
    steps = np.zeros(n, np.int64)
    active = np.ones(n, bool)
    frames = FrameHistory(world.obs, history)
    while active.any():
        obs = frames.stacked()
        with torch.no_grad():
            logits = policy.action_logits(obs["view"], obs["held"], obs["direction"], language)
        actions = choose_actions(logits, world.action_mask, config.greedy, torch_rng)
        outcome = world.step(actions, active)
        frames.push(world.obs)
        steps += active
        active &= ~(outcome.chain_completed | (steps >= budget))
        replan = np.flatnonzero(active & outcome.skill_completed)
        if planning is not None and len(replan):
            texts = planning.choose(world, replan, texts)
            language[replan] = embed([texts[e] for e in replan])
            frames.restart(replan, world.obs)  # the new skill starts with a fresh history
    completed = world.chain_pos.copy()
    report = _report(entry, config, completed, steps, oracle, time.perf_counter() - started)
    report["planner"] = (planning.summary(completed) if planning is not None
                         else {"name": "none"})
    return report


class _Planning:
    """A planner's decisions in one batched evaluation: which skill each episode executes,
    the JSON-lines plan log, and the planning- vs execution-failure split."""

    def __init__(self, planner: SkillPlanner, policy, embed, tasks, history: int,
                 log_path: Path | None):
        from boss.bootstrap import SkillLibrary, learner_callables

        self.planner, self.tasks, self.history = planner, tasks, history
        self.library_language = embed(planner.library)  # [k, 384], the same at every decision
        _, self.values = learner_callables(policy)
        library = SkillLibrary.initial(tasks[0].floorplan)
        by_text = {s.text: s.primitives[0] for s in library.skills}
        missing = [t for t in planner.library if t not in by_text]
        if missing:
            raise ValueError(f"planner skill {missing[0]!r} is not a primitive of "
                             f"{tasks[0].floorplan}")
        self.skill_of = [by_text[t] for t in planner.library]
        self.executed: list[list[str]] = [[] for _ in tasks]
        self.chosen: list[list[int]] = [[] for _ in tasks]
        self.log = Path(log_path).open("a") if log_path else None
        self.fallbacks = 0

    def choose(self, world: HouseholdWorld, envs: np.ndarray, texts: list[str]) -> list[str]:
        texts = list(texts)
        k = len(self.planner.library)
        obs = repeated({key: world.obs[key][envs] for key in OBS_KEYS}, k, self.history)
        language = self.library_language.repeat(len(envs), 1)
        values = self.values(obs, language).double().numpy().reshape(len(envs), k)
        for row, env in enumerate(envs):
            task = self.tasks[env]
            if self.chosen[env]:  # the previous choice completed a primitive
                self.executed[env].append(self.planner.library[self.chosen[env][-1]])
            decision = self.planner.plan(task.instruction, self.executed[env], values[row])
            self.chosen[env].append(decision.index)
            self.fallbacks += decision.fallback is not None
            texts[env] = decision.skill
            if self.log is not None:
                position = len(self.chosen[env]) - 1
                self.log.write(json.dumps({
                    "episode": int(env), "instruction": task.instruction,
                    "primitives": list(task.primitives), "position": position,
                    "executed": self.executed[env][:position], "chosen": decision.skill,
                    "correct": self._correct(task, position, decision.index),
                    "cache_hit": decision.cache_hit, "fallback": decision.fallback,
                    "top5": [{**t, "skill": self.planner.library[t["index"]]}
                             for t in decision.top(5)]}) + "\n")
        return texts

    def _correct(self, task, position: int, index: int) -> bool:
        """The chosen skill is the task's primitive at ``position`` (same text, or the same
        skill under another annotation)."""
        return (self.planner.library[index] == task.primitives[position]
                or self.skill_of[index] == task.skills[position])

    def summary(self, completed: np.ndarray) -> dict:
        """Counts of the evaluation's plans; a failed episode is a planning failure when the
        skill chosen for the primitive it stopped at is not that primitive, else an execution
        failure (the paper's SayCan analysis)."""
        if self.log is not None:
            self.log.close()
        planning = execution = 0
        for env, task in enumerate(self.tasks):
            position = int(completed[env])
            if position >= task.length:
                continue
            last = self.chosen[env][position] if position < len(self.chosen[env]) else None
            if last is not None and self._correct(task, position, last):
                execution += 1
            else:
                planning += 1
        failures = planning + execution
        return {"name": self.planner.name, "plans": self.planner.plans,
                "llm_calls": self.planner.llm_calls, "fallbacks": self.fallbacks,
                "failures": failures, "planning_failures": planning,
                "execution_failures": execution,
                "planning_failure_rate": round(planning / failures, 4) if failures else None,
                "execution_failure_rate": round(execution / failures, 4) if failures else None}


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
    planner = report.get("planner", {})
    if planner.get("name", "none") != "none":
        lines.append(f"planner {planner['name']}: {planner['plans']} plans, "
                     f"{planner['llm_calls']} uncached LLM calls, {planner['fallbacks']} "
                     f"fallbacks; failed episodes: {planner['planning_failures']} planning, "
                     f"{planner['execution_failures']} execution")
    return "\n".join(lines)
