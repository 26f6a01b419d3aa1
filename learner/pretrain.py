"""Offline pretraining of the primitive-skill policy with IQL (``boss pretrain``).

Reads a dataset (household or Jaco kitchen), trains :class:`~learner.iql.IQLLearner` on it for
a number of updates, and writes into the run directory: ``config.json`` (the resolved
configuration), ``checkpoints/latest.pt`` (atomic, every ``checkpoint_every`` updates and at
the end) and ``tensorboard/`` (losses, V, Q, advantage statistics, learning rate, updates/s).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from boss.checkpoint import (
    CheckpointError,
    check_compatible,
    load_checkpoint,
    restore_rng_state,
    save_checkpoint,
    trained_config,
)
from boss.config import (
    DatasetRef,
    IQLConfig,
    NetworkConfig,
    PretrainConfig,
    TrainedConfig,
)
from boss.data.dataset import SkillDataset, dataset_fingerprint
from boss.envs.scene import get_scene
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
from learner.checkpoint import new_learner
from learner.iql import inverse_frequency_weights
from learner.replay import MixedReplay

CHECKPOINT = Path("checkpoints") / "latest.pt"
# settings a resumed run must share with its checkpoint (they shape the networks or the data)
RESUME_MUST_MATCH = ("view_size", "history", "hidden", "channels", "language_hidden", "stride")


def run_config(dataset: SkillDataset, network: NetworkConfig, iql: IQLConfig,
               pretrain: PretrainConfig) -> TrainedConfig:
    data = dataset.manifest["config"]
    # absolute: runs started from another directory (a report, a worktree) find it too
    ref = DatasetRef(str(Path(dataset.path).resolve()), dataset.manifest["num_trajectories"],
                     data["seed"], dataset_fingerprint(dataset.path))
    scene = get_scene(dataset.scene)
    observation = scene.observation_config(dataset.manifest, network)
    weights = ()
    if not scene.actions.discrete:  # a gripper command: weighted by its classes' frequency
        weights = inverse_frequency_weights(dataset.manifest["action"]["gripper_counts"])
    return TrainedConfig(network, iql, pretrain, ref, observation, scene=scene.name,
                         gripper_weights=weights)


def _check_scene(saved: TrainedConfig, wanted: TrainedConfig, checkpoint: Path) -> None:
    if saved.scene != wanted.scene:
        raise CheckpointError(f"checkpoint {checkpoint} holds a {saved.scene} policy but the "
                              f"dataset is the {wanted.scene}'s")


def pretrain(dataset_dir: Path, out: Path, network: NetworkConfig, iql: IQLConfig,
             config: PretrainConfig, resume: bool = False, progress: bool = True,
             init_from: Path | None = None) -> dict:
    """Train (or resume training) and return a summary of the run. ``init_from`` starts from
    another run's checkpoint (weights, targets, optimiser, update count) with this run's seed:
    how the matched No Bootstrap control keeps training a pretrained policy offline."""
    network.validate()
    iql.validate()
    config.validate()
    out = Path(out)
    checkpoint_path = out / CHECKPOINT
    if checkpoint_path.exists() and not resume:
        raise FileExistsError(f"{out} already holds a checkpoint; pass --resume to continue it "
                              "or choose another --out")
    if resume and not checkpoint_path.exists():
        raise FileNotFoundError(f"nothing to resume: {checkpoint_path} does not exist")
    if resume and init_from is not None:
        raise ValueError("resume continues this run's own checkpoint; init_from starts a new "
                         "run from another one: pass one of them")
    dataset = SkillDataset.load(dataset_dir)
    torch.set_num_threads(config.num_threads)
    resolved = run_config(dataset, network, iql, config)
    # seeded before the networks are built, so the seed fixes their initialisation too (a
    # resume restores the saved generator state below)
    torch.manual_seed(config.seed)
    np.random.seed(config.seed)
    learner = new_learner(resolved)
    if resume:
        payload = load_checkpoint(checkpoint_path)
        # through the dataclass, so settings added since the checkpoint take their defaults
        saved = trained_config(payload, checkpoint_path)
        _check_scene(saved, resolved, checkpoint_path)
        check_compatible(asdict(saved.network), asdict(network), RESUME_MUST_MATCH,
                         checkpoint_path)
        learner.load_state_dict(payload["learner"])
        restore_rng_state(payload["rng"])
    elif init_from is not None:
        payload = load_checkpoint(init_from)
        saved = trained_config(payload, Path(init_from))
        _check_scene(saved, resolved, Path(init_from))
        check_compatible(asdict(saved.network), asdict(network), RESUME_MUST_MATCH,
                         Path(init_from))
        learner.load_state_dict(payload["learner"])
    if learner.step >= config.num_updates:
        raise ValueError(f"the checkpoint is already at update {learner.step}; raise "
                         f"--num-updates above it to train further")

    table = LanguageTable(LanguageEmbedder(default_cache_dir()))
    replay = MixedReplay(dataset, table, iql.batch_size, network.history)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(resolved.to_dict(), indent=2))

    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out / "tensorboard"), purge_step=learner.step)
    bar = tqdm(total=config.num_updates, initial=learner.step, unit="upd", disable=not progress,
               desc="pretrain", dynamic_ncols=True)
    started, first_step = time.perf_counter(), learner.step
    window_start, window_step = started, learner.step
    metrics: dict[str, float] = {}
    try:
        while learner.step < config.num_updates:
            batch = replay.sample()
            metrics = learner.update(batch)
            bar.update(1)
            if learner.step % config.log_every == 0:
                now = time.perf_counter()
                rate = (learner.step - window_step) / (now - window_start)
                window_start, window_step = now, learner.step
                stats = learner.critic_stats(batch)
                for name, value in {**metrics, **stats}.items():
                    writer.add_scalar(f"train/{name}", value, learner.step)
                writer.add_scalar("train/lr", learner.optimizer.param_groups[0]["lr"],
                                  learner.step)
                writer.add_scalar("perf/updates_per_s", rate, learner.step)
                bar.set_postfix(q=f"{metrics['loss_qvalue']:.3f}",
                                v=f"{metrics['loss_value']:.4f}",
                                pi=f"{metrics['loss_actor']:.3f}", upd_s=f"{rate:.0f}")
            if (learner.step % config.checkpoint_every == 0
                    or learner.step == config.num_updates):
                save_checkpoint(checkpoint_path, learner.state_dict(), resolved.to_dict())
    finally:
        bar.close()
        writer.close()
    seconds = time.perf_counter() - started
    return {"run_dir": str(out), "checkpoint": str(checkpoint_path), "updates": learner.step,
            "updates_this_run": learner.step - first_step, "seconds": round(seconds, 1),
            "updates_per_s": round((learner.step - first_step) / seconds, 1),
            "final_losses": {k: round(v, 5) for k, v in metrics.items()},
            "parameters": learner.num_parameters()}
