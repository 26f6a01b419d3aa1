"""The household's in-context examples for the LLM's prompts, from the training floorplans.

The examples are household episodes posed and solved in ``train-*`` floorplans: the expert's
primitive skills, annotated from the states they started in, and the task's ALFRED-style goal.
They never come from the evaluation tasks. They are generated once, deterministically, one per
task family, so prompts are stable across runs (and the KV cache of their shared prefix stays
valid).
"""

from __future__ import annotations

import functools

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
    validation_suite,
)
from boss.envs.household.world import HouseholdWorld
from boss.envs.scene import PromptContext
from boss.envs.scene import PromptExample as Example

EXAMPLE_FAMILIES = ("pick_place", "pick_heat_place", "look_in_light", "pick_clean_place",
                    "slice_place", "pick_two_place", "pick_cool_place")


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
    lamp next to the coffee table"); such episodes are skipped so that no evaluation (or
    validation) sentence ever appears in a prompt."""
    evaluation_text = {text for entry in (*evaluation_suite(), *validation_suite())
                       for t in entry.tasks for text in (t.instruction, *t.primitives)}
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


@functools.cache
def prompt_context() -> PromptContext:
    return PromptContext("a household robot", "household", training_examples(),
                         summary_examples())
