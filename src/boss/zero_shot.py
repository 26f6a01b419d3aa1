"""Zero-shot evaluation on long-horizon tasks (``boss eval``).

Every method (No Bootstrap, BOSS-Rand, BOSS, ...) is scored by this one function: the policy
gets a task's high-level instruction only ("Put a heated mug on the table"), starts from the
task's fixed arrangement and pose (the Jaco kitchen: its held-out table arrangement), and has
``max_steps_per_primitive`` steps for each primitive the task needs, spent as it likes. The
environment's detectors track the task's primitives in order; the return is the number
completed, success is completing all of them.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from boss.config import TaskEvalConfig
from boss.envs.scene import Scene, scene_of
from boss.evaluation import LanguagePolicy, policy_actions
from boss.planners import ProgramPlanner, SkillPlanner, function_name
from boss.trajectory import FrameHistory, repeated


def evaluate_tasks(policy: LanguagePolicy, embed, config: TaskEvalConfig, history: int = 1,
                   observation: dict | None = None,
                   planner: SkillPlanner | ProgramPlanner | None = None,
                   scene: Scene | None = None) -> dict:
    """Return and success per evaluation task of ``config.floorplan``, batched over all
    episodes. ``embed(list[str]) -> [N, 384]``; ``observation`` holds the view settings the
    policy was trained with; ``scene``, where given, is the one the policy was trained in.

    Without a planner the policy is conditioned on the task's instruction throughout. With a
    SayCan-family one (``policy`` must then also answer ``values``), the planner picks a
    library skill at the start; the policy, conditioned on that skill with a fresh frame
    history, runs it until the skill's *own* success detector fires or its
    ``max_steps_per_primitive`` steps are spent, and then the planner picks again, given the
    skills executed so far (a failed one too), as the paper's SayCan does. The task's
    progress is scored, never shown to the planner. ProgPrompt's planner writes each task's
    program once; its calls run in order, each until the called skill's own detector fires
    or ``max_steps_per_primitive`` steps, and the episode ends with the program."""
    check_evaluation(config)
    given = "none" if planner is None else planner.name
    if given != config.planner:
        raise ValueError(f"the evaluation asks for planner {config.planner!r} but was given "
                         f"{given!r}")
    oracle = _load_oracle(config.oracle) if config.oracle else None
    started = time.perf_counter()
    if scene is not None and scene.name != scene_of(config.floorplan).name:
        raise ValueError(f"the policy was trained in the {scene.name} scene; "
                         f"{config.floorplan} is {scene_of(config.floorplan).name}'s")
    scene = scene_of(config.floorplan)
    entry = scene.task_suite(config.floorplan)
    tasks = [task for task in entry.tasks for _ in range(config.episodes_per_task)]
    n = len(tasks)
    world = scene.task_batch(config.floorplan, tasks, observation, config.seed, config.gif_dir)

    torch_rng = torch.Generator().manual_seed(config.seed)
    texts = [task.instruction for task in tasks]
    active = np.ones(n, bool)
    if isinstance(planner, ProgramPlanner):
        planning = _Programs(planner, tasks, config.plan_log,
                             scene.initial_library(config.floorplan))
        texts, ended = planning.advance(world, np.arange(n), texts)
        active[ended] = False
    elif planner is not None:
        planning = _Planning(planner, policy, embed, tasks, history, config.plan_log,
                             scene.initial_library(config.floorplan))
        texts = planning.choose(world, np.arange(n), texts)
    else:
        planning = None
    language = embed(texts).clone()
    steps_per_primitive = steps_per_primitive_of(config)
    budget = np.array([steps_per_primitive * task.length for task in tasks])
    steps = np.zeros(n, np.int64)
    call_steps = np.zeros(n, np.int64)  # on the current skill or program call (planners)
    frames = FrameHistory(world.obs, history)
    while active.any():
        actions = policy_actions(policy, scene, frames.stacked(), language, world.action_mask,
                                 config.greedy, torch_rng)
        outcome = world.step(actions, active)
        frames.push(world.obs)
        steps += active
        call_steps += active
        active &= ~(outcome.chain_completed | (steps >= budget))
        if isinstance(planning, _Programs):  # open loop: the next call, done or not
            replan = np.flatnonzero(active & (outcome.executing_completed
                                              | (call_steps >= steps_per_primitive)))
            texts, ended = planning.advance(world, replan, texts)
            active[ended] = False
            call_steps[replan] = 0
        elif planning is not None:
            planning.mark_done(np.flatnonzero(outcome.executing_completed))
            replan = np.flatnonzero(active & (outcome.executing_completed
                                              | (call_steps >= steps_per_primitive)))
            texts = planning.choose(world, replan, texts)
            call_steps[replan] = 0
        else:
            replan = np.zeros(0, np.int64)
        if planning is not None and len(replan):
            language[replan] = embed([texts[e] for e in replan])
            frames.restart(replan, world.obs)  # the new skill starts with a fresh history
    completed = np.array(world.chain_pos)
    films = world.write_films(completed, function_name) if config.gif_dir else []
    report = _report(entry, config, completed, steps, oracle, time.perf_counter() - started)
    report["planner"] = (planning.summary(completed) if planning is not None
                         else {"name": "none"})
    if films:
        report["gifs"] = [str(path) for path in films]
    return report


def check_evaluation(config: TaskEvalConfig) -> Scene:
    """``config``'s settings, and that its layout has evaluation tasks; returns its scene."""
    config.validate()
    scene = scene_of(config.floorplan)
    scene.task_suite(config.floorplan)  # raises for a layout without evaluation tasks
    return scene


def steps_per_primitive_of(config: TaskEvalConfig) -> int:
    """The step budget T per primitive: ``max_steps_per_primitive``, or the scene's."""
    return config.max_steps_per_primitive or scene_of(config.floorplan).steps_per_skill


class _Planning:
    """A SayCan-family planner's decisions in one batched evaluation: which skill each
    episode executes (detected by the world apart from the task, ``set_executing``), what
    became of each decision, the JSON-lines plan log, and the planning- vs execution-failure
    split."""

    def __init__(self, planner: SkillPlanner, policy, embed, tasks, history: int,
                 log_path: Path | None, primitives: list[tuple[str, object]]):
        from boss.bootstrap import learner_callables

        self.planner, self.tasks, self.history = planner, tasks, history
        self.library_language = embed(planner.library)  # [k, 384], the same at every decision
        _, self.values = learner_callables(policy)
        by_text = dict(primitives)
        missing = [t for t in planner.library if t not in by_text]
        if missing:
            raise ValueError(f"planner skill {missing[0]!r} is not a primitive of "
                             f"{tasks[0].floorplan}")
        self.skill_of = [by_text[t] for t in planner.library]
        self.executed: list[list[str]] = [[] for _ in tasks]  # what the planner is told
        self.decisions: list[list[dict]] = [[] for _ in tasks]
        self.log_path = Path(log_path) if log_path else None
        self.fallbacks = 0

    def mark_done(self, envs: np.ndarray) -> None:
        """The skill ``envs`` execute just fired its own success detector."""
        for env in envs:
            if self.decisions[env]:
                self.decisions[env][-1]["succeeded"] = True

    def choose(self, world, envs: np.ndarray, texts: list[str]) -> list[str]:
        """The next skill of each of ``envs`` (their previous one, if any, has ended)."""
        texts = list(texts)
        if not len(envs):
            return texts
        k = len(self.planner.library)
        obs = repeated({key: value[envs] for key, value in world.obs.items()}, k, self.history)
        language = self.library_language.repeat(len(envs), 1)
        values = self.values(obs, language).double().numpy().reshape(len(envs), k)
        for row, env in enumerate(envs):
            task = self.tasks[env]
            progress = int(world.chain_pos[env])
            if self.decisions[env]:  # the previous skill ended, done or out of steps
                self._close(env, progress)
                self.executed[env].append(self.decisions[env][-1]["chosen"])
            decision = self.planner.plan(task.instruction, self.executed[env], values[row])
            self.fallbacks += decision.fallback is not None
            self.decisions[env].append({
                "index": decision.index, "chosen": decision.skill, "progress": progress,
                "correct": self._correct(task, progress, decision.index),
                "executed": list(self.executed[env]), "succeeded": False,
                "cache_hit": decision.cache_hit, "fallback": decision.fallback,
                "top5": [{**t, "skill": self.planner.library[t["index"]]}
                         for t in decision.top(5)]})
            world.set_executing(env, self.skill_of[decision.index])
            texts[env] = decision.skill
        return texts

    def _close(self, env: int, progress: int) -> None:
        last = self.decisions[env][-1]
        last["progressed"] = progress > last["progress"]

    def _correct(self, task, progress: int, index: int) -> bool:
        """The chosen skill is the task's next primitive (same text, or the same skill under
        another annotation)."""
        if progress >= task.length:
            return False
        return (self.planner.library[index] == task.primitives[progress]
                or self.skill_of[index] == task.skills[progress])

    def summary(self, completed: np.ndarray) -> dict:
        """Counts of the evaluation's plans and the failure split of the paper's appendix: a
        failed episode's cause is its first decision that did not advance the task: a
        planning failure if that skill was not the task's next primitive, an execution
        failure if it was (the policy failed the right instruction)."""
        planning = execution = 0
        for env, task in enumerate(self.tasks):
            if self.decisions[env]:
                self._close(env, int(completed[env]))
            if completed[env] >= task.length:
                continue
            first_miss = next((d for d in self.decisions[env] if not d["progressed"]), None)
            if first_miss is None or first_miss["correct"]:  # None: every choice advanced it,
                execution += 1  # but the policy was too slow for the episode's budget
            else:
                planning += 1
        if self.log_path is not None:
            with self.log_path.open("a") as log:
                for env, task in enumerate(self.tasks):
                    for i, d in enumerate(self.decisions[env]):
                        log.write(json.dumps({
                            "episode": int(env), "instruction": task.instruction,
                            "primitives": list(task.primitives), "decision": i,
                            **{key: d[key] for key in (
                                "progress", "executed", "chosen", "correct", "succeeded",
                                "progressed", "cache_hit", "fallback", "top5")}}) + "\n")
        decisions = [d for ds in self.decisions for d in ds]
        return {**_failure_summary(self.planner, self.fallbacks, planning, execution),
                "decisions": len(decisions),
                "wrong_decisions": sum(not d["correct"] for d in decisions),
                "skills_succeeded": sum(d["succeeded"] for d in decisions)}


class _Programs:
    """ProgPrompt's programs in one batched evaluation: each episode runs its task's program,
    one call after another; the JSON-lines plan log gets each program once."""

    def __init__(self, planner: ProgramPlanner, tasks, log_path: Path | None,
                 primitives: list[tuple[str, object]]):
        self.planner, self.tasks = planner, tasks
        by_text = dict(primitives)
        self.skill_of = [by_text.get(t) for t in planner.library]
        self.programs: dict[str, list[int]] = {}
        self.fallbacks = 0
        for task in tasks:
            if task.instruction not in self.programs:
                indices, hit, fallback = planner.program(task.instruction)
                self.programs[task.instruction] = indices
                self.fallbacks += fallback is not None
                if log_path:
                    with Path(log_path).open("a") as log:
                        log.write(json.dumps({
                            "instruction": task.instruction, "primitives": list(task.primitives),
                            "program": [planner.library[i] for i in indices],
                            "correct": self.correct(task, indices), "cache_hit": hit,
                            "fallback": fallback}) + "\n")
        self.position = np.full(len(tasks), -1)

    def correct(self, task, indices: list[int]) -> bool:
        """The program is the task's primitives in order (by text or by skill)."""
        return len(indices) == task.length and all(
            self.planner.library[i] == text or self.skill_of[i] == skill
            for i, text, skill in zip(indices, task.primitives, task.skills, strict=True))

    def advance(self, world, envs: np.ndarray, texts: list[str]
                ) -> tuple[list[str], np.ndarray]:
        """Start the next call of each of ``envs`` (the world detects the called skill, not
        the task's next primitive); returns the texts and the envs whose program has
        ended."""
        texts = list(texts)
        ended = []
        for env in envs:
            self.position[env] += 1
            program = self.programs[self.tasks[env].instruction]
            if self.position[env] >= len(program):
                ended.append(env)
                world.set_executing(env, None)
            else:
                call = program[self.position[env]]
                texts[env] = self.planner.library[call]
                world.set_executing(env, self.skill_of[call])
        return texts, np.array(ended, np.int64)

    def summary(self, completed: np.ndarray) -> dict:
        """A failed episode is a planning failure when its program is not the task's
        primitives in order, else an execution failure."""
        planning = execution = 0
        for env, task in enumerate(self.tasks):
            if completed[env] >= task.length:
                continue
            if self.correct(task, self.programs[task.instruction]):
                execution += 1
            else:
                planning += 1
        programs = {k: [self.planner.library[i] for i in v] for k, v in self.programs.items()}
        return {**_failure_summary(self.planner, self.fallbacks, planning, execution),
                "programs": programs}


def _failure_summary(planner, fallbacks: int, planning: int, execution: int) -> dict:
    """A planner's counters and its failed episodes split into planning and execution."""
    failures = planning + execution
    return {"name": planner.name, "plans": planner.plans, "llm_calls": planner.llm_calls,
            "fallbacks": fallbacks, "failures": failures, "planning_failures": planning,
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
               "mean_steps": round(float(steps[i * k:(i + 1) * k].mean()), 1),
               # where the chain stopped: episodes that completed exactly j primitives
               "episodes_by_primitives_completed": [int((returns == j).sum())
                                                    for j in range(task.length + 1)]}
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
        "greedy": config.greedy, "max_steps_per_primitive": steps_per_primitive_of(config),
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
