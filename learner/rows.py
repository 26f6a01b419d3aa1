"""The replay rows of an episode, as its rollout worker builds them.

Plain dicts of tensors (a ``"next"`` dict inside, and ``"nstep"`` with the n-step fields):
they cross Ray as they are and the learner wraps them into TensorDicts when it stores them
(:func:`learner.replay.as_tensordicts`), so a worker imports neither TensorDict nor TorchRL.
"""

from __future__ import annotations

import torch

from boss.episode import Episode, labelled_transitions
from learner.nstep import label_nstep


def episode_rows(episode: Episode, history: int, advantage_steps: int = 1, gamma: float = 0.97,
                 obs_keys: tuple[str, ...] = ()) -> list[dict]:
    """The replay rows of each of ``episode``'s labels (``boss.trajectory``'s layout, the
    n-step fields with ``advantage_steps > 1``), ``language_id`` -1 until the learner looks
    the label up in its language table (:func:`learner.replay.with_language_ids`). A rollout
    worker builds them once per episode, so the learner's process only stores them."""
    parts = [labelled_transitions(episode, label, -1, history) for label in episode.labels]
    if episode.skill is not None:  # CIC: every row is conditioned on the episode's z
        skill = torch.as_tensor(episode.skill, dtype=torch.float32)
        for part, label in zip(parts, episode.labels, strict=True):
            part["skill"] = skill.expand(label.end - label.start, -1).clone()
    if advantage_steps > 1:
        parts = [label_nstep(part, advantage_steps, gamma, obs_keys) for part in parts]
    return parts
