"""The one trajectory layout: history stacking, replay rows.

A policy input holds the last ``history`` observations, oldest first (``view: [B, K, k, k,
C]``); at the start of a trajectory the first observation is repeated. Replay rows (offline
and online alike) carry the scene's observation keys (its ``Scene.obs_keys``), ``action``
(and ``action_mask`` where actions are discrete), ``language_id``, ``label_success`` (1
unless the row's online label failed) and ``("next", ·)`` with reward, done and terminated
(``learner.replay`` builds the list per dataset), the next observation's history being the
current one with its oldest frame dropped and s' appended. Acting (:class:`FrameHistory`),
offline sampling (``learner.replay``) and online rows (``boss.bootstrap.labelled_transitions``)
all stack through this module.
"""

from __future__ import annotations

import numpy as np
import torch


def history_index(index: torch.Tensor, step: torch.Tensor, history: int) -> torch.Tensor:
    """Rows of the last ``history`` observations up to row ``index``, which is step ``step``
    of its trajectory (the trajectory's first row repeats when it is shorter): [B] -> [B, K],
    oldest first."""
    back = torch.arange(history - 1, -1, -1)
    return index[:, None] - torch.minimum(back[None, :], step[:, None])


def next_history(past: torch.Tensor, following: torch.Tensor) -> torch.Tensor:
    """The next observation's history: ``past`` [B, K, ...] without its oldest frame, then
    ``following`` [B, ...]."""
    return torch.cat([past[:, 1:], following.unsqueeze(1)], dim=1)


def repeated(obs: dict[str, np.ndarray], copies: int, history: int) -> dict[str, torch.Tensor]:
    """Each observation of the batch ``obs`` [B, ...] as ``copies`` rows with a constant
    history (the start of a trajectory): [B * copies, K, ...]."""
    return {k: torch.from_numpy(np.repeat(v, copies, 0)).unsqueeze(1).expand(
        len(v) * copies, history, *v.shape[1:]) for k, v in obs.items()}


class FrameHistory:
    """The last ``history`` observations of a batch of environments, for acting."""

    def __init__(self, obs: dict[str, np.ndarray], history: int):
        self.frames = [{k: v.copy() for k, v in obs.items()} for _ in range(history)]

    def push(self, obs: dict[str, np.ndarray]) -> None:
        """Append the batch's new observation, dropping the oldest."""
        self.frames = [*self.frames[1:], {k: v.copy() for k, v in obs.items()}]

    def restart(self, envs: np.ndarray, obs: dict[str, np.ndarray]) -> None:
        """Start the history of ``envs`` afresh from the batch observation ``obs``."""
        for frame in self.frames:
            for k, v in obs.items():
                frame[k][envs] = v[envs]

    def stacked(self) -> dict[str, torch.Tensor]:
        """[B, K, ...] per key, oldest first."""
        return {k: torch.from_numpy(np.stack([f[k] for f in self.frames], axis=1))
                for k in self.frames[0]}


class LockstepEpisodes:
    """What a practice loop over ``env.num_envs`` environments stepped in lockstep keeps per
    environment (BOSS's :class:`~boss.bootstrap.Bootstrapper`, CIC's
    :class:`~boss.cic_practice.CICPractice`): the episode in progress (``_episodes``, None
    between episodes), the acting history (``_frames``), and the start of every step. The
    loop provides ``env``, ``history``, ``frame_every`` and ``_reset(env)``."""

    def unfinished_episodes(self) -> int:
        """Episodes begun and not finished (they are dropped when practice stops)."""
        return sum(e is not None and e.length > 0 for e in self._episodes)

    def _start_step(self) -> None:
        """Begin an episode in every environment without one, restart their histories, and
        take the pictures due at this step (every ``frame_every`` steps, 0: never)."""
        starting = [env for env in range(self.env.num_envs) if self._episodes[env] is None]
        for env in starting:
            self._reset(env)
        if self._frames is None:
            self._frames = FrameHistory(self.env.observations(), self.history)
        self._frames.restart(np.array(starting, np.int64), self.env.observations())
        for env in range(self.env.num_envs):
            episode = self._episodes[env]
            if self.frame_every and episode.length % self.frame_every == 0:
                episode.images.append((episode.length, self.env.render(env)))
