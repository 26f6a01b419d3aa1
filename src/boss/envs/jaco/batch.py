"""A batch of kitchen envs stepped together, with actions as rows of ``[dx, dy, dz,
gripper]`` (the dataset's ACTION_LAYOUT), for batched policies (evaluation, practice)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from boss.envs.jaco.env import JacoKitchenEnv
from boss.envs.jaco.spec import OBS_KEYS


def action_dict(row: np.ndarray) -> dict:
    """One ``[dx, dy, dz, gripper]`` row as the env's dict action."""
    return {"delta": np.asarray(row[:3], np.float32), "gripper": int(round(float(row[3])))}


@dataclass
class BatchStep:
    reward: np.ndarray  # [B] float32
    skill_completed: np.ndarray  # [B] bool
    chain_completed: np.ndarray  # [B] bool
    timed_out: np.ndarray  # [B] bool
    executing_completed: np.ndarray  # [B] bool: the skill set by set_executing is done


class JacoBatch:
    """``num_envs`` kitchens; ``obs`` holds the latest observation of each, [B, ...] per key."""

    def __init__(self, num_envs: int, arrangement: str = "train-0",
                 max_steps_per_primitive: int = 100, jitter_m: float | None = None):
        self.envs = [JacoKitchenEnv(arrangement, jitter_m, max_steps_per_primitive)
                     for _ in range(num_envs)]
        self.num_envs = num_envs
        spaces = self.envs[0].observation_space
        self.obs = {key: np.zeros((num_envs, *spaces[key].shape), spaces[key].dtype)
                    for key in OBS_KEYS}
        self.info: list[dict] = [{} for _ in range(num_envs)]

    def reset(self, env: int, skills, arrangement: str, seed: int) -> None:
        obs, info = self.envs[env].reset(seed=seed, options={"skills": list(skills),
                                                             "arrangement": arrangement})
        self._store(env, obs, info)

    def _store(self, env: int, obs: dict, info: dict) -> None:
        for key in OBS_KEYS:
            self.obs[key][env] = obs[key]
        self.info[env] = info

    def step(self, actions: np.ndarray, active: np.ndarray | None = None) -> BatchStep:
        """Step the ``active`` envs (all by default) with one action row each."""
        n = self.num_envs
        active = np.ones(n, bool) if active is None else active
        out = BatchStep(reward=np.zeros(n, np.float32), skill_completed=np.zeros(n, bool),
                        chain_completed=np.zeros(n, bool), timed_out=np.zeros(n, bool),
                        executing_completed=np.zeros(n, bool))
        for env in np.flatnonzero(active):
            obs, reward, terminated, truncated, info = self.envs[env].step(
                action_dict(actions[env]))
            self._store(env, obs, info)
            out.reward[env] = reward
            out.skill_completed[env] = info["skill_completed"]
            out.chain_completed[env] = terminated
            out.timed_out[env] = truncated
            out.executing_completed[env] = info["executing_completed"]
        return out

    def expert_actions(self, envs) -> np.ndarray:
        """The scripted expert's action rows for ``envs`` (zeros elsewhere)."""
        actions = np.zeros((self.num_envs, 4), np.float32)
        for env in envs:
            action = self.envs[env].expert_action()
            actions[env] = [*action["delta"], action["gripper"]]
        return actions

    def close(self) -> None:
        for env in self.envs:
            env.close()
