"""A learner from a checkpoint: its typed configuration, its networks, its policy evaluated.

The file format (atomic writes, ``torch.load(weights_only=True)``, RNG states) is
:mod:`boss.checkpoint`; this module puts an :class:`~learner.iql.IQLLearner` in it and takes
one out.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import torch

from boss.checkpoint import CheckpointError, load_checkpoint, trained_config
from boss.config import ImitateRows, TrainedConfig
from boss.envs.scene import get_scene
from boss.models.language import LanguageEmbedder, default_cache_dir
from learner.iql import IQLLearner


def new_learner(config: TrainedConfig, device: str = "cpu") -> IQLLearner:
    """Untrained networks of the checkpoint's scene, on ``device``."""
    return IQLLearner.of(config.scene, config.network, config.iql, config.gripper_weights,
                         device=device)


def load_learner(checkpoint: Path, imitate: ImitateRows | None = None,
                 advantage_steps: int | None = None, device: str = "cpu"
                 ) -> tuple[IQLLearner, TrainedConfig]:
    """The learner saved in ``checkpoint`` (with its configuration), ready to act, on
    ``device``; ``imitate`` and ``advantage_steps`` replace its IQL configuration's
    (practice chooses which rows to imitate and how far the actor's advantage looks)."""
    payload = load_checkpoint(checkpoint)
    config = trained_config(payload, checkpoint)
    if imitate is not None:
        config = replace(config, iql=replace(config.iql, imitate=imitate))
    if advantage_steps is not None:
        config = replace(config, iql=replace(config.iql, advantage_steps=advantage_steps))
    try:
        learner = new_learner(config, device)
        learner.load_state_dict(payload["learner"])
    except (KeyError, TypeError, RuntimeError) as err:
        first = str(err).strip().splitlines()[0]
        raise CheckpointError(f"checkpoint {checkpoint} does not fit this boss ({first})"
                              ) from None
    return learner, config


def evaluate_checkpoint(checkpoint: Path, evaluate, eval_config, embed=None, **extra) -> dict:
    """``evaluate(policy, embed, eval_config, scene=, history=, observation=, **extra)`` on a
    checkpoint's policy, in the scene it was trained in, with the view settings it was
    trained with; the report names the checkpoint. ``embed`` defaults to the packaged
    sentence model."""

    torch.set_num_threads(2)
    learner, config = load_learner(checkpoint)
    embed = embed or LanguageEmbedder(default_cache_dir()).embed
    report = evaluate(learner, embed, eval_config, scene=get_scene(config.scene),
                      history=config.network.history, observation=asdict(config.observation),
                      **extra)
    report["checkpoint"] = str(checkpoint)
    report["updates"] = learner.step
    return report
