"""The kitchen's in-context examples for the LLM's prompts.

The kitchen has no task generator (its tasks are the paper's four), so its examples are chores
a robot does at the training tables, each a chain of the kitchen's primitives with a name.
Their steps are annotated by the kitchen's own phrasings (never a primitive's first phrasing,
which is its text in the skill library, so an example never shows a library entry verbatim),
drawn once with a fixed seed. The length-4 examples avoid the evaluation tasks' chains: with
one bowl and four primitives such an example would be an evaluation task under another name.
Tests check that no example text is an evaluation instruction.
"""

from __future__ import annotations

import functools

import numpy as np

from boss.envs.jaco.language import phrasings
from boss.envs.jaco.tasks import PICK, TASKS, TO_PLATE, TO_RACK, TO_SINK
from boss.envs.scene import PromptContext, PromptExample

# (chain, its name, the name of its first two steps where the chain is longer)
CHORES = (
    ((PICK, TO_SINK), "rinse the bowl in the sink", None),
    ((PICK, TO_RACK), "leave the bowl in the rack to dry", None),
    ((PICK, TO_PLATE), "serve the bowl on the plate", None),
    ((PICK, TO_PLATE, PICK, TO_SINK), "serve the bowl on the plate, then rinse it",
     "serve the bowl on the plate"),
    ((PICK, TO_RACK, PICK, TO_PLATE), "dry the bowl in the rack, then serve it on the plate",
     "leave the bowl in the rack to dry"),
)


@functools.cache
def _examples(seed: int = 7) -> tuple[tuple[PromptExample, PromptExample | None], ...]:
    rng = np.random.default_rng(seed)
    evaluation_chains = {task.skills for task in TASKS if task.length > 2}
    out = []
    for chain, name, prefix_name in CHORES:
        assert chain not in evaluation_chains, name
        steps = tuple(phrasings(skill)[1 + int(rng.integers(len(phrasings(skill)) - 1))]
                      for skill in chain)
        prefix = PromptExample(steps[:2], prefix_name) if prefix_name else None
        out.append((PromptExample(steps, name), prefix))
    return tuple(out)


def training_examples() -> tuple[PromptExample, ...]:
    return tuple(example for example, _ in _examples())


def summary_examples() -> tuple[PromptExample, ...]:
    """The examples, each followed by its 2-step prefix where one is named."""
    return tuple(e for example, prefix in _examples() for e in (example, prefix) if e)


@functools.cache
def prompt_context() -> PromptContext:
    return PromptContext("a robot arm at a kitchen table", "kitchen", training_examples(),
                         summary_examples())
