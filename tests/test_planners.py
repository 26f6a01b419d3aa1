"""SayCan-family planners (boss.planners) and planner-driven zero-shot evaluation, with a
scripted LLM, scripted values and the expert standing in for the policy."""

import json

import numpy as np
import pytest
import torch

import boss.envs.household.plugin as household_plugin
from boss.config import TaskEvalConfig
from boss.envs.household.expert import Expert, SkillInfeasible
from boss.envs.household.state import HouseState
from boss.envs.household.tasks import suite_floorplan
from boss.envs.household.world import NUM_ACTIONS, ROTATE_LEFT, HouseholdWorld
from boss.library import SkillLibrary
from boss.planners import PlanCache, SkillPlanner, saycan_probabilities
from boss.zero_shot import evaluate_tasks


def planner_with(p_llm, calls=None, cache=None):
    library = [f"skill {i}" for i in range(len(p_llm))]

    def distribution(instruction, executed):
        if calls is not None:
            calls.append((instruction, list(executed)))
        return np.asarray(p_llm, dtype=float), None

    return SkillPlanner("saycan", library, distribution,
                        cache if cache is not None else PlanCache())


def test_choice_is_the_argmax_of_p_llm_times_clamped_value():
    planner = planner_with([0.5, 0.3, 0.2])
    assert planner.plan("task", [], np.array([0.1, 0.9, 0.9])).index == 1  # 0.05 .27 .18
    # V is clamped to [0, 1]: an overestimated V of 5 counts as 1
    assert planner_with([0.4, 0.6]).plan("t", [], np.array([5.0, 0.9])).index == 1
    # a skill with V <= 0 is never chosen while another has p_llm * V > 0
    for p in ([0.9, 0.1], [0.99, 0.01]):
        assert planner_with(p).plan("t", [], np.array([-0.5, 0.3])).index == 1
        assert planner_with(p).plan("t", [], np.array([0.0, 0.3])).index == 1
    choice = planner_with([0.7, 0.3]).plan("t", [], np.array([-1.0, -2.0]))
    assert choice.index == 0 and choice.fallback  # nothing valued: the LLM's choice, flagged
    with pytest.raises(ValueError):
        planner_with([0.5, 0.5]).plan("t", [], np.array([0.1, 0.2, 0.3]))


def test_saycan_scores_mean_or_sum_of_token_log_probs():
    # a long skill with a high total likelihood per token vs a short one
    logliks, tokens = [-6.0, -2.0], [12, 2]
    mean = saycan_probabilities(logliks, tokens, "mean")  # -0.5 vs -1.0 per token
    total = saycan_probabilities(logliks, tokens, "sum")  # -6 vs -2
    assert mean.argmax() == 0 and total.argmax() == 1
    assert mean.sum() == pytest.approx(1) and total[1] == pytest.approx(1 / (1 + np.exp(-4)))


def test_answers_are_cached_per_instruction_executed_and_library_and_persisted(tmp_path):
    path = tmp_path / "cache.jsonl"
    calls = []
    planner = planner_with([0.2, 0.8], calls, PlanCache(path))
    v = np.array([0.5, 0.5])
    first = planner.plan("task", ["a"], v)
    again = planner.plan("task", ["a"], v)
    planner.plan("task", ["a", "b"], v)
    assert len(calls) == 2 and not first.cache_hit and again.cache_hit
    assert planner.llm_calls == 2 and planner.plans == 3
    with path.open("a") as f:
        f.write('{"key": "torn')  # an interrupted writer
    reloaded_calls = []
    reloaded = planner_with([0.9, 0.1], reloaded_calls, PlanCache(path))
    assert reloaded.plan("task", ["a"], v).index == 1  # the cached 0.2 / 0.8, not 0.9 / 0.1
    assert reloaded_calls == [] and len(PlanCache(path)) == 2


class _Harness:
    """An expert policy that executes whatever skill it is conditioned on, with one-hot
    language so the policy and the values can read the text back."""

    def __init__(self, floorplan: str, act: bool = True):
        self.act = act
        self.texts: list[str] = []
        self.skill_of = {s.text: s.primitives[0] for s in SkillLibrary.initial(floorplan).skills}
        self.world: HouseholdWorld | None = None
        self.expert = None

    def embed(self, texts):
        rows = torch.zeros(len(texts), 256)
        for i, t in enumerate(texts):
            if t not in self.texts:
                self.texts.append(t)
            rows[i, self.texts.index(t)] = 1.0
        return rows

    def _text(self, row) -> str:
        return self.texts[int(row.argmax())]

    def policy_outputs(self, view, held, direction, language):
        logits = torch.full((len(language), NUM_ACTIONS), -10.0)
        self.expert = self.expert or Expert(self.world.plans[0])
        for env, row in enumerate(language):
            action = ROTATE_LEFT
            skill = self.skill_of.get(self._text(row))
            if skill is not None and self.act:
                try:
                    action = self.expert.act(HouseState.of(self.world, env), skill)
                except SkillInfeasible:
                    pass
            logits[env, action] = 10.0
        return logits

    obs_keys = ("view", "held", "direction")

    def state_values(self, obs, language):
        """Depends on the text and on the household (its facing), so that a misaligned
        batch of (household, skill) rows would show in the plan log."""
        text = language.argmax(-1).double()
        facing = obs["direction"][:, -1].double()
        return 0.2 + 0.005 * text + 0.1 * facing


@pytest.fixture
def harness(monkeypatch):
    h = _Harness("unseen-0")

    class CapturedWorld(HouseholdWorld):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            h.world = self

    monkeypatch.setattr(household_plugin, "HouseholdWorld", CapturedWorld)
    return h


def _ground_truth_llm(library):
    tasks = {t.instruction: t for t in suite_floorplan("unseen-0").tasks}

    def distribution(instruction, executed):
        wanted = tasks[instruction].primitives[len(executed)]
        return np.array([float(s == wanted) for s in library]), None

    return distribution


def test_planner_with_a_perfect_llm_solves_every_task_one_plan_per_primitive(harness, tmp_path):
    library = SkillLibrary.initial("unseen-0").texts
    planner = SkillPlanner("saycan-p", library, _ground_truth_llm(library))
    config = TaskEvalConfig(floorplan="unseen-0", episodes_per_task=2, greedy=True,
                            planner="saycan-p", plan_log=tmp_path / "plans.jsonl")
    report = evaluate_tasks(harness, harness.embed, config, planner=planner)
    tasks = suite_floorplan("unseen-0").tasks
    assert report["success_rate"] == 1.0
    assert all(row["mean_return"] == row["length"] for row in report["tasks"])
    total = sum(t.length for t in tasks)
    # called at the start and after each skill but the last: once per primitive
    assert planner.plans == 2 * total and planner.llm_calls == total  # episode 2: cached
    assert report["planner"]["failures"] == 0 and report["planner"]["fallbacks"] == 0
    assert report["planner"]["skills_succeeded"] == 2 * total
    plans = [json.loads(line) for line in (tmp_path / "plans.jsonl").read_text().splitlines()]
    assert len(plans) == 2 * total
    assert all(p["correct"] and p["succeeded"] and p["progressed"] for p in plans)
    for episode in range(len(tasks) * 2):
        progress = [p["progress"] for p in plans if p["episode"] == episode]
        assert progress == list(range(tasks[episode // 2].length))
    first = plans[0]
    assert first["chosen"] == first["primitives"][0] and len(first["top5"]) == 5
    for plan in (p for p in plans if p["decision"] == 0):  # V at each task's start pose
        facing = tasks[plan["episode"] // 2].start[2]
        for entry in plan["top5"]:
            assert entry["value"] == pytest.approx(
                0.2 + 0.005 * harness.texts.index(entry["skill"]) + 0.1 * facing, abs=1e-4)
        assert plan["top5"][0]["p_llm"] == 1.0 and plan["top5"][0]["skill"] == plan["chosen"]


def _executed_llm(library, script):
    """An LLM that answers from the executed steps alone (all a planner is told): the
    ``script(instruction, executed)`` names the skill it puts all its mass on."""
    calls = []

    def distribution(instruction, executed):
        calls.append((instruction, list(executed)))
        wanted = script(instruction, list(executed))
        return np.array([float(s == wanted) for s in library]), None

    return distribution, calls


def _harmless_detour(task, library, skill_of):
    """A library skill the expert can do from the task's start that neither touches the
    task's objects and receptacles nor is one of its primitives: switching on a lamp."""
    touched = {s.object for s in task.skills} | {s.receptacle_parameter for s in task.skills}
    return next((t for t in library if skill_of[t].kind.name == "TOGGLE"
                 and skill_of[t] not in task.skills and skill_of[t].object not in touched),
                None)


def test_a_wrong_feasible_first_choice_is_executed_and_then_the_task_completed(harness,
                                                                             tmp_path):
    """The planner chooses again once its own skill is done (not when the task progresses):
    a detour first, then the task's primitives, completes the task; the planner is told the
    detour as executed, never the task's chain."""
    lib = SkillLibrary.initial("unseen-0")
    library, skill_of = lib.texts, {s.text: s.primitives[0] for s in lib.skills}
    tasks = [t for t in suite_floorplan("unseen-0").tasks
             if _harmless_detour(t, library, skill_of) and t.length <= 3]
    assert tasks, "unseen-0 has a task a lamp detour does not disturb"
    by_instruction = {t.instruction: t for t in tasks}

    def script(instruction, executed):
        task = by_instruction.get(instruction)
        if task is None:  # a task this test does not drive: a wrong skill, forever
            return library[0]
        if not executed:
            return _harmless_detour(task, library, skill_of)
        return task.primitives[len(executed) - 1]

    distribution, calls = _executed_llm(library, script)
    planner = SkillPlanner("saycan-p", library, distribution)
    config = TaskEvalConfig(floorplan="unseen-0", episodes_per_task=1, greedy=True,
                            planner="saycan-p", plan_log=tmp_path / "plans.jsonl")
    report = evaluate_tasks(harness, harness.embed, config, planner=planner)
    rows = {row["instruction"]: row for row in report["tasks"]}
    for task in tasks:
        assert rows[task.instruction]["success_rate"] == 1.0, task.instruction
    plans = [json.loads(line) for line in (tmp_path / "plans.jsonl").read_text().splitlines()]
    for task in tasks:
        mine = [p for p in plans if p["instruction"] == task.instruction]
        assert [p["chosen"] for p in mine] == [_harmless_detour(task, library, skill_of),
                                               *task.primitives]
        assert not mine[0]["correct"] and mine[0]["succeeded"] and not mine[0]["progressed"]
        assert all(p["correct"] and p["progressed"] for p in mine[1:])
    # what the LLM was told is the executed skills, the detour first, never the task's chain
    for instruction, executed in calls:
        if instruction in by_instruction and executed:
            task = by_instruction[instruction]
            assert executed[0] == _harmless_detour(task, library, skill_of)
            assert executed[1:] == list(task.primitives[:len(executed) - 1])


def test_a_right_plan_badly_executed_is_an_execution_failure(harness):
    harness.act = False  # the policy ignores its instruction
    library = SkillLibrary.initial("unseen-0").texts
    tasks = {t.instruction: t for t in suite_floorplan("unseen-0").tasks}
    # the right first step, then (told it was executed) whatever follows it
    distribution, calls = _executed_llm(
        library, lambda i, executed: tasks[i].primitives[min(len(executed),
                                                             tasks[i].length - 1)])
    planner = SkillPlanner("saycan-p", library, distribution)
    config = TaskEvalConfig(floorplan="unseen-0", episodes_per_task=1, planner="saycan-p")
    report = evaluate_tasks(harness, harness.embed, config, planner=planner)
    n = len(tasks)
    assert report["mean_return"] == 0
    # each skill runs out its 40 steps, then the planner chooses again: one decision per
    # primitive's worth of the episode's budget
    assert planner.plans == sum(t.length for t in tasks.values())
    assert report["planner"]["skills_succeeded"] == 0
    # the first decision that did not advance the task named the right primitive
    assert report["planner"]["execution_failures"] == n
    assert report["planner"]["planning_failures"] == 0


def test_the_planner_must_match_the_configuration(harness):
    library = SkillLibrary.initial("unseen-0").texts
    planner = SkillPlanner("saycan", library, _ground_truth_llm(library))
    with pytest.raises(ValueError, match="planner"):
        evaluate_tasks(harness, harness.embed, TaskEvalConfig(planner="saycan-p"),
                       planner=planner)
    with pytest.raises(ValueError, match="planner"):
        evaluate_tasks(harness, harness.embed, TaskEvalConfig(planner="saycan"))


def test_a_wrong_plan_never_progresses_and_counts_as_a_planning_failure(harness):
    library = SkillLibrary.initial("unseen-0").texts
    tasks = suite_floorplan("unseen-0").tasks
    skill_of = {s.text: s.primitives[0] for s in SkillLibrary.initial("unseen-0").skills}
    firsts = {t.skills[0] for t in tasks}
    objects = {t.skills[0].object for t in tasks}
    wrong = next(s for s in library if skill_of[s] not in firsts
                 and skill_of[s].object not in objects)
    calls = []

    def always_wrong(instruction, executed):
        calls.append(list(executed))
        return np.array([float(s == wrong) for s in library]), None

    planner = SkillPlanner("saycan", library, always_wrong)
    config = TaskEvalConfig(floorplan="unseen-0", episodes_per_task=1, greedy=True,
                            planner="saycan")
    report = evaluate_tasks(harness, harness.embed, config, planner=planner)
    assert report["mean_return"] == 0
    # the planner chooses again whenever its skill ends (done, or 40 steps spent), and is
    # told the wrong skill as executed each time
    # (each decision lasts at most 40 steps of the episode's 40 per primitive)
    assert planner.plans >= sum(t.length for t in tasks)
    assert any(len(executed) >= 1 and set(executed) == {wrong} for executed in calls)
    assert report["planner"]["planning_failures"] == len(tasks)
    assert report["planner"]["execution_failures"] == 0
    assert report["planner"]["planning_failure_rate"] == 1.0
