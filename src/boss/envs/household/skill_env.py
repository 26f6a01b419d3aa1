"""The household simulator behind the BOSS loop's :class:`~boss.envs.skill_env.SkillEnv`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from boss.envs.household import floorplan as F
from boss.envs.household.expert import Expert
from boss.envs.household.render import render_world
from boss.envs.household.skills import Skill
from boss.envs.household.spec import ACTIONS, OBS_KEYS
from boss.envs.household.tasks import expert_completes_current, library_of, suite_floorplan
from boss.envs.household.world import HouseholdWorld
from boss.envs.skill_env import PractiseTask, StepResult


class HouseholdSkillEnv:
    """``num_envs`` households of one unseen floorplan; episodes start where its evaluation
    tasks start (their arrangement and the agent's pose)."""

    actions = ACTIONS

    def __init__(self, floorplan: str, num_envs: int, max_steps_per_primitive: int = 40,
                 **observation):
        self.entry = suite_floorplan(floorplan)
        self.plan = F.get_floorplan(floorplan)
        self.max_steps_per_primitive = max_steps_per_primitive
        self.world = HouseholdWorld(num_envs, max_steps_per_skill=max_steps_per_primitive,
                                    **observation)
        self.num_envs = num_envs
        self.observation_settings = observation
        self._starts = [0] * num_envs
        self._expert_world = HouseholdWorld(1, max_steps_per_skill=max_steps_per_primitive)
        self._expert = Expert(self.plan)
        # (start, primitives) -> the expert's world state once it completed them from that
        # start (None: it cannot): a chain is judged from its prefix's state, so a library of
        # chains that share prefixes costs one primitive's expert run per new chain
        self._after: dict[tuple, dict | None] = {}

    def initial_library(self) -> list[tuple[str, Skill]]:
        return library_of(self.entry)

    def tasks(self) -> list[PractiseTask]:
        return [PractiseTask(t.instruction, t.skills, t.primitives, i)
                for i, t in enumerate(self.entry.tasks)]

    def reset(self, env: int, start: int) -> None:
        task = self.entry.tasks[start]
        self.world.load(env, self.plan, task.arrangement, task.start, skills=())
        self._starts[env] = start

    def start_state(self, env: int) -> dict:
        # the start task's arrangement and pose, and how the agent sees
        return {"start": self._starts[env], "observation": self.observation_settings}

    def observation(self, env: int) -> dict[str, np.ndarray]:
        return {k: self.world.obs[k][env].copy() for k in OBS_KEYS}

    def observations(self) -> dict[str, np.ndarray]:
        return self.world.obs

    def action_mask(self) -> np.ndarray:
        return self.world.action_mask.copy()

    def append_skill(self, env: int, primitive: Skill) -> None:
        self.world.append_skill(env, primitive)

    def clear_skills(self, env: int) -> None:
        self.world.set_skills(env, [])

    def step(self, actions: np.ndarray) -> StepResult:
        outcome = self.world.step(actions)
        return StepResult(outcome.reward, outcome.skill_completed, outcome.timed_out)

    def render(self, env: int) -> np.ndarray:
        return render_world(self.world, env)

    def completable(self, start: int, primitives: Sequence[Skill]) -> bool:
        """Whether the expert completes ``primitives`` in order from evaluation task
        ``start``'s start state (what :func:`~boss.envs.household.tasks.run_expert` says)."""
        return self._expert_after(start, tuple(primitives)) is not None

    def _expert_after(self, start: int, primitives: tuple[Skill, ...]) -> dict | None:
        key = (start, primitives)
        if key not in self._after:
            world = self._expert_world
            if not primitives:
                task = self.entry.tasks[start]
                world.load(0, self.plan, task.arrangement, task.start, skills=())
                self._after[key] = world.state_of(0)
            else:
                before = self._expert_after(start, primitives[:-1])
                self._after[key] = (None if before is None
                                    else self._expert_completes(before, primitives[-1]))
        return self._after[key]

    def _expert_completes(self, before: dict, primitive: Skill) -> dict | None:
        """The expert world's state after the expert completed ``primitive`` from state
        ``before`` (None: infeasible, or out of steps), as run_expert steps a chain."""
        world = self._expert_world
        world.restore(0, before)
        world.append_skill(0, primitive)
        if expert_completes_current(world, self._expert, primitive) is None:
            return None
        return world.state_of(0)
