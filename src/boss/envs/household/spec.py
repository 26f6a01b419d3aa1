"""The household's facts that need no simulator: its observation keys, action space and step
budgets. The scene's modules import these from here, and ``plugin.py`` (the top of the
package) collects them into the :class:`~boss.envs.scene.Scene`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from boss.envs.actions import MaskedDiscrete
from boss.envs.household.world import NUM_ACTIONS, action_name
from boss.envs.scene import ObsField

OBS_FIELDS = {"view": ObsField(np.uint8, "[k][k][channels] uint8 symbolic view"),
              "held": ObsField(np.uint8, "held object (type, state)"),
              "direction": ObsField(np.int64, "facing", scalar=True)}
OBS_KEYS = tuple(OBS_FIELDS)
ACTIONS = MaskedDiscrete(NUM_ACTIONS, action_name)
STEPS_PER_SKILL = 40  # the paper's T
SETUP_STEPS_PER_SKILL = 60  # the expert's budget per primitive it plays before a skill test


@dataclass(frozen=True)
class DatasetConfig:
    """How to generate the household dataset."""

    num_trajectories: int = 25_000
    """Primitive-skill trajectories to write (the paper's ALFRED set has 73k)."""
    seed: int = 0
    """Seed for floorplan choice, arrangements, tasks, annotations and noise."""
    noisy_fraction: float = 0.3
    """Share of household episodes whose actions are ε-random (sub-optimal data)."""
    noise_epsilons: tuple[float, ...] = (0.1, 0.3, 0.6)
    """ε values noisy episodes draw from: the probability of a random feasible action."""
    num_parallel_envs: int = 256
    """Households stepped together while generating."""
    max_steps_per_skill: int = 60
    """A primitive that takes longer is cut off and stored as a failure (above the paper's 40)."""
    view_size: int = 7
    """Side of the egocentric view, in cells."""
    view_centered: bool = False
    """Put the agent at the centre of its view (seeing behind it) instead of the bottom row."""
    see_through_walls: bool = False
    """Let the view show cells behind walls (MiniGrid's see_through_walls)."""

    def validate(self) -> None:
        if self.num_trajectories < 1:
            raise ValueError(f"num_trajectories must be at least 1, got {self.num_trajectories}")
        if not 0.0 <= self.noisy_fraction <= 1.0:
            raise ValueError(f"noisy_fraction must be in [0, 1], got {self.noisy_fraction}")
        if not self.noise_epsilons or any(not 0.0 < e <= 1.0 for e in self.noise_epsilons):
            raise ValueError(f"noise_epsilons must be in (0, 1], got {self.noise_epsilons}")
        if self.num_parallel_envs < 1:
            raise ValueError(f"num_parallel_envs must be positive, got {self.num_parallel_envs}")
