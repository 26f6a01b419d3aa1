"""Typed configuration: one frozen dataclass per component, composed by the CLI.

Field docstrings are the command-line help. This module imports nothing heavy, so that parsing
arguments and printing ``--help`` stay fast; components import their config from here.
"""

from __future__ import annotations

from dataclasses import dataclass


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

    def validate(self) -> None:
        if self.num_trajectories < 1:
            raise ValueError(f"num_trajectories must be at least 1, got {self.num_trajectories}")
        if not 0.0 <= self.noisy_fraction <= 1.0:
            raise ValueError(f"noisy_fraction must be in [0, 1], got {self.noisy_fraction}")
        if not self.noise_epsilons or any(not 0.0 < e <= 1.0 for e in self.noise_epsilons):
            raise ValueError(f"noise_epsilons must be in (0, 1], got {self.noise_epsilons}")
        if self.num_parallel_envs < 1:
            raise ValueError(f"num_parallel_envs must be positive, got {self.num_parallel_envs}")
