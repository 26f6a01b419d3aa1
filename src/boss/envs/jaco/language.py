"""How annotators phrase the kitchen's primitive skills (at least five ways each)."""

from __future__ import annotations

import numpy as np

from boss.envs.jaco.skills import JacoSkill

PHRASES: dict[str, tuple[str, ...]] = {
    "pick bowl": ("pick up the black bowl", "grab the black bowl", "lift the black bowl",
                  "pick the bowl up", "take the black bowl off the table",
                  "grasp the dark bowl and lift it"),
    "put bowl in sink": ("put the black bowl in the sink", "place the bowl in the sink",
                         "drop the black bowl into the sink", "set the bowl down in the sink",
                         "move the black bowl to the sink", "lower the bowl into the basin"),
    "put bowl in rack": ("put the black bowl in the dish rack", "place the bowl in the rack",
                         "set the black bowl down in the dish rack",
                         "move the bowl into the drying rack",
                         "put the bowl on the dish rack to dry",
                         "place the black bowl in the dish drainer"),
    "put bowl on plate": ("put the black bowl on the gray plate", "place the bowl on the plate",
                          "set the black bowl down on the gray plate",
                          "move the bowl onto the plate", "stack the bowl on the gray plate",
                          "put the bowl on top of the plate"),
}


def phrasings(skill: JacoSkill) -> tuple[str, ...]:
    return PHRASES[str(skill)]


def annotate(skill: JacoSkill, rng: np.random.Generator) -> str:
    options = phrasings(skill)
    return options[int(rng.integers(len(options)))]
