"""The Jaco kitchen behind the BOSS loop's :class:`~boss.envs.skill_env.SkillEnv`: a batch of
kitchens in a held-out arrangement (the layout's), where the paper bootstraps and evaluates.
Actions are rows of ``[dx, dy, dz, gripper]``; there is no action mask (``action_mask`` is
None)."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from boss.envs.jaco.batch import JacoBatch
from boss.envs.jaco.skills import JacoSkill
from boss.envs.jaco.spec import ACTIONS, LAYOUT, OBS_KEYS
from boss.envs.jaco.tasks import arrangement_of, skill_library, tasks_in
from boss.envs.skill_env import PractiseTask, StepResult


def camera_pair(kitchen, size: int) -> np.ndarray:
    """A kitchen's front and wrist cameras side by side (the episode logs' picture)."""
    return np.concatenate([kitchen.render_camera("front", size),
                           kitchen.render_camera("wrist", size)], axis=1)


class JacoSkillEnv:
    actions = ACTIONS

    def __init__(self, num_envs: int, max_steps_per_primitive: int = 100, seed: int = 0,
                 image_size: int = 96, layout: str = LAYOUT):
        self.num_envs = num_envs
        self.max_steps_per_primitive = max_steps_per_primitive
        self.layout, self.arrangement = layout, arrangement_of(layout)
        self.batch = JacoBatch(num_envs, self.arrangement, max_steps_per_primitive)
        self.rng = np.random.default_rng(seed)
        self.image_size = image_size
        self._seeds = [0] * num_envs
        self._completable = functools.lru_cache(maxsize=None)(self._expert_completes)

    def initial_library(self) -> list[tuple[str, JacoSkill]]:
        return skill_library()

    def tasks(self) -> list[PractiseTask]:
        return [PractiseTask(t.instruction, t.skills, t.primitives, 0)
                for t in tasks_in(self.layout)]

    def reset(self, env: int, start: int) -> None:
        self._seeds[env] = int(self.rng.integers(2**31))
        self.batch.reset(env, [], self.arrangement, seed=self._seeds[env])

    def start_state(self, env: int) -> dict:
        # the reset's seed draws the jitter (none in a held-out arrangement) and the language
        return {"seed": self._seeds[env], "image_size": self.image_size}

    def observation(self, env: int) -> dict[str, np.ndarray]:
        return {k: self.batch.obs[k][env].copy() for k in OBS_KEYS}

    def observations(self) -> dict[str, np.ndarray]:
        return self.batch.obs

    def action_mask(self) -> None:
        return None

    def append_skill(self, env: int, primitive: JacoSkill) -> None:
        self.batch.envs[env].append_skill(primitive)

    def clear_skills(self, env: int) -> None:
        self.batch.envs[env].clear_skills()

    def step(self, actions: np.ndarray) -> StepResult:
        outcome = self.batch.step(actions)
        return StepResult(outcome.reward, outcome.skill_completed, outcome.timed_out)

    def render(self, env: int) -> np.ndarray:
        """The front and the wrist camera side by side."""
        return camera_pair(self.batch.envs[env], self.image_size)

    def completable(self, start: int, primitives: Sequence[JacoSkill]) -> bool:
        return self._completable(tuple(primitives))

    def _expert_completes(self, primitives: tuple[JacoSkill, ...]) -> bool:
        from boss.envs.jaco.suite import expert_run

        return expert_run(primitives, self.max_steps_per_primitive, self.arrangement)[1]
