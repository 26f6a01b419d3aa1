"""Prompts of the LLM service, with in-context examples from the training floorplans.

The examples are household episodes posed and solved in ``train-*`` floorplans: the expert's
primitive skills, annotated from the states they started in, and the task's ALFRED-style goal.
They never come from the evaluation tasks. They are generated once, deterministically, one per
task family, so prompts are stable across runs (and the KV cache of their shared prefix stays
valid).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from boss.envs.household import catalog as C
from boss.envs.household import floorplan as F
from boss.envs.household.state import HouseState
from boss.envs.household.tasks import (
    FAMILIES,
    PREFIX_SUMMARIES,
    evaluation_suite,
    family_instruction,
    family_skills,
    random_start,
    run_expert,
    sample_family_task,
)
from boss.envs.household.world import HouseholdWorld
from boss.planners import function_name

EXAMPLE_FAMILIES = ("pick_place", "pick_heat_place", "look_in_light", "pick_clean_place",
                    "slice_place", "pick_two_place", "pick_cool_place")


@dataclass(frozen=True)
class Example:
    steps: tuple[str, ...]
    task: str


def _prefix_example(example: Example, family: str, args: tuple[str, ...]) -> Example | None:
    if family not in PREFIX_SUMMARIES:
        return None
    named = dict(zip(FAMILIES[family].params, args, strict=True))
    noun = C.TYPES[C.type_id(named["object"])].noun
    return Example(example.steps[:2], PREFIX_SUMMARIES[family].format(obj=noun))


@functools.cache
def summary_examples() -> tuple[Example, ...]:
    """The training examples, each followed by its 2-step prefix where one is named."""
    examples = []
    for example, (family, args) in zip(training_examples(), _example_tasks(), strict=True):
        examples.append(example)
        prefix = _prefix_example(example, family, args)
        if prefix is not None:
            examples.append(prefix)
    return tuple(examples)


def training_examples(seed: int = 7) -> tuple[Example, ...]:
    """One solved episode per family in EXAMPLE_FAMILIES, from training floorplans."""
    return tuple(e for e, _ in _solved_examples(seed))


def _example_tasks(seed: int = 7) -> tuple[tuple[str, tuple[str, ...]], ...]:
    return tuple(t for _, t in _solved_examples(seed))


@functools.cache
def _solved_examples(seed: int = 7) -> tuple[tuple[Example, tuple], ...]:
    """(example, (family, args)) per family in EXAMPLE_FAMILIES.

    Template phrasings can coincide with an evaluation task's text by chance ("switch on the
    lamp next to the coffee table"); such episodes are skipped so that no evaluation sentence
    ever appears in a prompt."""
    evaluation_text = {text for entry in evaluation_suite() for t in entry.tasks
                       for text in (t.instruction, *t.primitives)}
    rng = np.random.default_rng(seed)
    plans = [F.get_floorplan(i) for i in F.floorplan_ids("train")]
    examples = []
    for family in EXAMPLE_FAMILIES:
        for _ in range(200):
            plan = plans[rng.integers(len(plans))]
            arrangement = F.sample_arrangement(plan, rng)
            start = random_start(plan, rng)
            world = HouseholdWorld(1)
            world.load(0, plan, arrangement, start)
            task = sample_family_task(HouseState.of(world, 0), rng)
            if task is None or task[0] != family:
                continue
            steps, _, ok = run_expert(plan, arrangement, start, family_skills(*task), 60)
            if ok and not evaluation_text & set(steps):
                instruction = family_instruction(*task, template=int(rng.integers(3)))
                if instruction not in evaluation_text:
                    examples.append((Example(tuple(steps), instruction), task))
                    break
    return tuple(examples)


def _numbered(steps) -> str:
    """"1. first\n2. second"; an empty last step leaves "N." open for the model to continue."""
    return "\n".join(f"{i}. {s}".rstrip() for i, s in enumerate(steps, start=1))


def _examples_block(examples, label: str) -> str:
    return "\n\n".join(f"Steps:\n{_numbered(e.steps)}\n{label}: {e.task}" for e in examples)


def proposal_prompt(library: list[str], chain: list[str], examples=None) -> str:
    """Ask for the step that comes after ``chain``, choosing among ``library``.

    The text ends with the number of the next step, so the continuation is that step.
    """
    examples = training_examples() if examples is None else examples
    skills = "\n".join(f"- {s}" for s in library)
    return (
        "A household robot carries out tasks one step at a time. Some finished tasks:\n\n"
        f"{_examples_block(examples, 'Task')}\n\n"
        f"The robot can do these steps:\n{skills}\n\n"
        "Continue the robot's task with one of those steps.\n"
        f"Steps:\n{_numbered([*chain, ''])}"
    )


def summary_prompt(chain: list[str], examples=None) -> str:
    """Ask for a short name of the task that ``chain`` accomplishes."""
    examples = summary_examples() if examples is None else examples
    return (
        "Each list of household steps below is followed by a short summary of the whole task.\n\n"
        f"{_examples_block(examples, 'Summary')}\n\n"
        f"Steps:\n{_numbered(chain)}\nSummary:"
    )


def saycan_prompt(instruction: str, executed: list[str], library: list[str],
                  examples=None) -> str:
    """SayCan's dialogue prompt: how would the robot do ``instruction``, given the steps it
    has already done; the skills it may choose from are listed before the question, as in
    the paper's SayCan prompt. The continuation to score is the next step."""
    examples = training_examples() if examples is None else examples
    dialogue = "\n\n".join(
        f"Human: How would you do this: {e.task}\nRobot:\n{_numbered(e.steps)}"
        for e in examples)
    skills = "\n".join(f"- {s}" for s in library)
    return (
        "Robot: I am a household robot. Ask me for a task and I will list the steps I would "
        "take.\n\n"
        f"{dialogue}\n\n"
        f"Robot: my next step is one of these skills:\n{skills}\n\n"
        f"Human: How would you do this: {instruction}\nRobot:\n"
        + (f"{_numbered(executed)}\n" if executed else "")
        + f"{len(executed) + 1}."
    )


def function_text(name: str) -> str:
    """Back from a function name to words (``pick_up_the_mug`` -> "pick up the mug")."""
    return name.replace("_", " ").strip()


PROGRAM_INDENT = "    "


def _program(task: str, steps) -> str:
    body = "\n".join(f"{PROGRAM_INDENT}{function_name(step)}()" for step in steps)
    return f"def {function_name(task)}():\n{body}"


def progprompt_prompt(instruction: str, library: list[str], objects: list[str],
                      examples=None) -> str:
    """ProgPrompt (Singh et al., 2022): the task as a Python function to complete, after
    example tasks written as functions that call their steps (from the training floorplans);
    the task's block imports the library's skills as actions and lists the objects at hand.
    The prompt ends with the body's first indentation, so the continuation starts with the
    first call."""
    examples = training_examples() if examples is None else examples
    blocks = "\n\n".join(_program(e.task, e.steps) for e in examples)
    actions = ", ".join(function_name(skill) for skill in library)
    return (
        "# a robot's tasks as Python programs: each calls the robot's actions in order\n\n"
        f"{blocks}\n\n\n"
        f"from actions import {actions}\n\n"
        f"objects = {list(objects)!r}\n\n"
        f"def {function_name(instruction)}():\n{PROGRAM_INDENT}"
    )


def prompt_texts(skills: list[str]) -> list[str]:
    """Proposal and summary prompts over ``skills``: every token the sampling prompts can
    hold, in the contexts they appear in (a cut vocabulary keeps these)."""
    return [proposal_prompt(skills, skills[:2]), summary_prompt(skills)]
