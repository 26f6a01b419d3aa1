"""ProgPrompt: parsing a generated program, mapping its calls to library skills, and running
programs open-loop in the Jaco kitchen, with the scripted expert standing in for the policy
(the real LLM writes programs in test_llm_integration.py)."""

import json
import math

import numpy as np
import pytest
import torch
from support import ExactMatchEmbedder, ScriptedLLM

import boss.envs.jaco.plugin as plugin
from boss.config import LLMConfig, TaskEvalConfig
from boss.envs.jaco.expert import JacoExpert
from boss.envs.jaco.tasks import TASKS, skill_library
from boss.envs.scene import get_scene
from boss.planners import PlanCache, ProgramPlanner, function_name
from boss.zero_shot import evaluate_tasks
from llm_service.backends import Sample
from llm_service.prompts import progprompt_prompt, program_grammar
from llm_service.service import LLMService, call_commands, program_calls

PROMPTS = get_scene("jaco").prompt_context()

LIBRARY = [text for text, _ in skill_library()]
PICK, SINK, RACK, PLATE = LIBRARY


def test_a_program_body_is_read_call_by_call_and_run_on_calls_split_into_commands():
    body = ("    pick_up_the_black_bowl()\n    # then\n    put_the_black_bowl_in_the_sink()\n"
            "\ndef next_task():\n    pick_up_the_mug()")
    assert program_calls(body) == ["pick_up_the_black_bowl", "put_the_black_bowl_in_the_sink"]
    assert program_calls("    grab_the_bowl()\n    put_it_in_the_si") == [
        "grab_the_bowl", "put_it_in_the_si"]  # the token limit cut the last call
    assert call_commands("grab_the_bowl_and_put_it_in_the_sink") == [
        "grab the bowl", "put it in the sink"]
    assert function_name("Pick up the mug.") == "pick_up_the_mug"
    prompt = progprompt_prompt("clean the black bowl", LIBRARY, ["black bowl", "sink"], PROMPTS)
    assert prompt.endswith("def clean_the_black_bowl():\n    ")
    assert "from actions import pick_up_the_black_bowl, put_the_black_bowl_in_the_sink" in prompt
    assert "clean the black bowl" not in prompt.split("from actions import")[0]  # no leak


def test_the_service_maps_each_command_of_the_program_to_a_library_skill():
    llm = ScriptedLLM([("pick_up_the_black_bowl()\n    put_the_black_bowl_in_the_sink()\n\n"
                        "def x():", 0.9)])
    service = LLMService(prompts=PROMPTS,
                         config=LLMConfig(), backend=llm, embedder=ExactMatchEmbedder())
    answer = service.program("clean the black bowl", LIBRARY, ["black bowl"])
    assert [LIBRARY[i] for i in answer.value] == [PICK, SINK]
    assert answer.transcript["operation"] == "program" and answer.transcript["fallback"] is None
    assert [c["command"] for c in answer.transcript["calls"]] == [
        "pick up the black bowl", "put the black bowl in the sink"]
    again = service.program("clean the black bowl", LIBRARY, ["black bowl"])
    assert again.transcript["cache_hit"] and llm.sample_calls == 1
    empty = LLMService(prompts=PROMPTS, config=LLMConfig(), backend=ScriptedLLM([("\n", 0.5)]),
                       embedder=ExactMatchEmbedder()).program("clean", LIBRARY, [])
    assert empty.value == [] and empty.transcript["fallback"]


class _GrammarLLM(ScriptedLLM):
    """A backend that decodes programs under a grammar: it answers a scripted program and
    keeps the grammar it was given."""

    def __init__(self, program_text):
        super().__init__([("unused", 0.5)])
        self.program_text, self.grammars = program_text, []

    def program(self, prompt, grammar, max_tokens):
        self.grammars.append(grammar)
        return Sample(self.program_text, [math.log(0.9)] * 4)


def test_a_constrained_program_is_its_calls_each_the_library_skill_of_that_name():
    llm = _GrammarLLM("pick_up_the_black_bowl()\n    put_the_black_bowl_in_the_sink()\n"
                      "    pick_up_the_black_bowl()")
    service = LLMService(prompts=PROMPTS, config=LLMConfig(), backend=llm,
                         embedder=ExactMatchEmbedder())
    answer = service.program("clean the black bowl", LIBRARY, ["black bowl"])
    assert [LIBRARY[i] for i in answer.value] == [PICK, SINK, PICK]
    assert answer.transcript["grammar"] is True and answer.transcript["fallback"] is None
    assert llm.sample_calls == 0  # no free line was sampled
    grammar = llm.grammars[0]
    for skill in LIBRARY:  # the grammar names exactly the library's functions
        assert f'"{function_name(skill)}"' in grammar
    assert grammar.count(" | ") == len(LIBRARY) - 1
    # a server that ignored the grammar answers a call that is no skill: it is dropped
    stray = LLMService(prompts=PROMPTS, config=LLMConfig(), backend=_GrammarLLM(
        "wash_the_bowl()\n    put_the_black_bowl_in_the_sink()"), embedder=ExactMatchEmbedder())
    answer = stray.program("clean the black bowl", LIBRARY, ["black bowl"])
    assert [LIBRARY[i] for i in answer.value] == [SINK]
    assert [c["dropped"] for c in answer.transcript["calls"]] == [True, False]
    # with the grammar off the same backend writes one free line
    free = LLMService(prompts=PROMPTS, config=LLMConfig(program_grammar=False),
                      backend=_GrammarLLM("unused"), embedder=ExactMatchEmbedder())
    assert free.program("clean", LIBRARY, []).transcript["grammar"] is False


def test_the_program_grammar_is_llama_cpps_and_refuses_what_is_no_function_name():
    from llama_cpp import LlamaGrammar

    grammar = program_grammar(["pick_up_the_mug", "heat_it", "pick_up_the_mug"], max_calls=3)
    assert grammar == ('root ::= call ("\\n    " call){0,2} "\\n\\n"\n'
                       'call ::= name "()"\nname ::= "pick_up_the_mug" | "heat_it"\n')
    LlamaGrammar.from_string(grammar, verbose=False)  # llama.cpp parses it
    for bad in (["put it down"], ['x"y'], ["9lives"]):
        with pytest.raises(ValueError, match="not a Python function name"):
            program_grammar(bad)
    with pytest.raises(ValueError):
        program_grammar([])


class _KitchenHarness:
    """The scripted expert as a policy: each kitchen executes whatever skill its language
    names (one-hot language, so the text can be read back)."""

    def __init__(self):
        self.texts: list[str] = []
        self.skill_of = dict(skill_library())
        self.world = None
        self.experts: dict[int, tuple[str, JacoExpert]] = {}

    def embed(self, texts):
        rows = torch.zeros(len(texts), 64)
        for i, t in enumerate(texts):
            if t not in self.texts:
                self.texts.append(t)
            rows[i, self.texts.index(t)] = 1.0
        return rows

    def policy_outputs(self, ee, objects, fingers, language):
        n = len(language)
        loc, logits = torch.zeros(n, 3), torch.full((n, 3), -30.0)
        for env, row in enumerate(language):
            text = self.texts[int(row.argmax())]
            if text not in self.skill_of:  # an episode that is over still gets a row
                continue
            kitchen = self.world.batch.envs[env]
            if self.experts.get(env, ("",))[0] != text:
                self.experts[env] = (text, JacoExpert(self.skill_of[text]))
            action = self.experts[env][1].act(kitchen.world, kitchen.contacts)
            loc[env] = torch.from_numpy(action["delta"])
            logits[env, action["gripper"]] = 30.0
        return loc, torch.full_like(loc, 1e-4), logits


@pytest.fixture
def kitchen(monkeypatch):
    harness = _KitchenHarness()

    class Captured(plugin._KitchenTasks):
        def __init__(self, *args):
            super().__init__(*args)
            harness.world = self

    monkeypatch.setattr(plugin, "_KitchenTasks", Captured)
    return harness


def test_right_programs_solve_every_task_and_each_is_written_once(kitchen, tmp_path):
    truth = {t.instruction: [LIBRARY.index(p) for p in t.primitives] for t in TASKS}
    asked = []

    def write(instruction):
        asked.append(instruction)
        return truth[instruction], None

    planner = ProgramPlanner(LIBRARY, write, PlanCache(tmp_path / "cache.jsonl"))
    config = TaskEvalConfig(floorplan="jaco", episodes_per_task=2, greedy=True,
                            planner="progprompt", plan_log=tmp_path / "plans.jsonl",
                            gif_dir=tmp_path / "gifs")
    report = evaluate_tasks(kitchen, kitchen.embed, config, planner=planner)
    gifs = sorted(p.name for p in (tmp_path / "gifs").iterdir())
    assert gifs == sorted(report["gifs"][i].rsplit("/", 1)[1] for i in range(4))
    assert "clean_the_black_bowl-2of2.gif" in gifs  # one per task: its first episode
    assert report["success_rate"] == 1.0 and report["by_length"]["4"]["success_rate"] == 1.0
    assert sorted(asked) == sorted(truth) and planner.llm_calls == 4
    assert report["planner"]["name"] == "progprompt" and report["planner"]["failures"] == 0
    plans = [json.loads(line) for line in (tmp_path / "plans.jsonl").read_text().splitlines()]
    assert len(plans) == 4 and all(p["correct"] for p in plans)
    again = ProgramPlanner(LIBRARY, write, PlanCache(tmp_path / "cache.jsonl"))
    assert again.program(TASKS[0].instruction)[:2] == (truth[TASKS[0].instruction], True)


def test_programs_run_open_loop_and_end_with_their_last_call(kitchen):
    """A wrong first call burns its whole step budget before the right ones run; a program
    shorter than the task ends the episode when it runs out."""
    programs = {TASKS[0].instruction: [LIBRARY.index(RACK), LIBRARY.index(PICK),
                                       LIBRARY.index(SINK)],
                TASKS[1].instruction: [LIBRARY.index(PICK)],
                TASKS[2].instruction: [LIBRARY.index(PLATE)],
                TASKS[3].instruction: []}
    planner = ProgramPlanner(LIBRARY, lambda instruction: (programs[instruction], None))
    config = TaskEvalConfig(floorplan="jaco", episodes_per_task=1, greedy=True,
                            planner="progprompt", max_steps_per_primitive=60)
    rows = {r["instruction"]: r for r in evaluate_tasks(kitchen, kitchen.embed, config,
                                                        planner=planner)["tasks"]}
    clean = rows[TASKS[0].instruction]  # 60 steps on the rack, then 60 left for the task
    assert 60 + 30 < clean["mean_steps"] <= 120 and clean["mean_return"] >= 1
    rack = rows[TASKS[1].instruction]
    assert rack["mean_return"] == 1 and rack["mean_steps"] < 60  # the pick, then nothing
    assert rack["episodes_by_primitives_completed"] == [0, 1, 0]  # stopped after the pick
    assert rows[TASKS[2].instruction]["mean_steps"] == 60
    assert rows[TASKS[2].instruction]["mean_return"] == 0
    assert rows[TASKS[3].instruction]["mean_steps"] == 0  # an empty program does nothing
    assert np.isfinite(clean["mean_return"])


def test_a_call_ends_when_its_own_skill_is_detected_not_the_tasks_next_primitive(kitchen):
    """A program with a detour (pick, rack, pick, sink for "clean the black bowl"): the rack
    call ends when the bowl is in the rack, so the program finishes the task inside its
    2 x 100 steps (the expert takes ~150). Were a call to end only at the task's next
    primitive, the rack and the second pick would each burn 100 steps, and the task would run
    out of steps."""
    detour = [LIBRARY.index(s) for s in (PICK, RACK, PICK, SINK)]
    planner = ProgramPlanner(LIBRARY, lambda instruction: (detour, None))
    config = TaskEvalConfig(floorplan="jaco", episodes_per_task=1, greedy=True,
                            planner="progprompt", max_steps_per_primitive=100)
    clean = evaluate_tasks(kitchen, kitchen.embed, config, planner=planner)["tasks"][0]
    assert clean["instruction"] == TASKS[0].instruction
    assert clean["success_rate"] == 1.0 and 100 < clean["mean_steps"] < 200
