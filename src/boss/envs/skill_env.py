"""What the BOSS loop needs from a simulator: :class:`SkillEnv`.

A scene builds one with :meth:`~boss.envs.scene.Scene.skill_env`. The loop
(``boss.bootstrap``) practises in one target scene (a household floorplan, a kitchen
table) with a batch of environments stepped together. It sees observations, action masks and
one reward per completed primitive skill; it never sees which primitive a sentence stands for,
only the opaque ``primitive`` objects the scene's library hands out, which it appends to an
environment's running chain so the scene's detectors can reward them.

``completable`` is privileged information (a scripted expert's verdict) used only to measure
the first-skill distribution; nothing the agent decides depends on it.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from boss.envs.actions import ActionSpace


@dataclass(frozen=True)
class PractiseTask:
    """One of the scene's evaluation tasks, as the oracle practises it."""

    instruction: str
    primitives: tuple[Hashable, ...]
    annotations: tuple[str, ...]
    start: int  # index of the start state the task is posed from


@dataclass(frozen=True)
class StepResult:
    reward: np.ndarray  # [B] float32: 1 on the step that completes the current primitive
    skill_completed: np.ndarray  # [B] bool
    timed_out: np.ndarray  # [B] bool: the current primitive ran out of steps


class SkillEnv(Protocol):
    num_envs: int
    actions: ActionSpace  # the scene's (``boss.envs.actions``)

    def initial_library(self) -> list[tuple[str, Hashable]]:
        """(annotation, primitive) of every primitive skill of the scene's library."""

    def tasks(self) -> Sequence[PractiseTask]:
        """The scene's evaluation tasks."""

    def reset(self, env: int, start: int) -> None:
        """Put ``env`` in start state ``start`` with an empty chain of skills."""

    def start_state(self, env: int) -> dict:
        """What put ``env`` where its current episode began, as JSON values: with the logged
        actions, :meth:`Scene.replay` plays the episode again from it."""

    def observation(self, env: int) -> dict[str, np.ndarray]:
        """A copy of ``env``'s current observation, one array per observation key."""

    def observations(self) -> dict[str, np.ndarray]:
        """The whole batch's current observations, [B, ...] per key (not copied)."""

    def action_mask(self) -> np.ndarray | None:
        """[B, A] bool: the actions that are possible now (None: continuous actions, rows of
        ``[dx, dy, dz, gripper]`` in the Jaco kitchen)."""

    def append_skill(self, env: int, primitive: Hashable) -> None:
        """Reward ``primitive`` after the ones already in ``env``'s chain."""

    def clear_skills(self, env: int) -> None:
        """Forget ``env``'s chain."""

    def step(self, actions: np.ndarray) -> StepResult:
        """One action per environment."""

    def render(self, env: int) -> np.ndarray:
        """An RGB picture of ``env`` for the episode logs."""

    def completable(self, start: int, primitives: Sequence[Hashable]) -> bool:
        """Whether the scripted expert completes ``primitives`` in order from start state
        ``start`` (privileged; for diagnostics only)."""
