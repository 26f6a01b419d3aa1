"""What the policy learns from during practice: a bootstrapping run's batches split into
offline rows and online rows of labels that succeeded or failed.

Prints one JSON object, per group: rows (over all batches), the mean advantage A = min Q - V,
the mean weight exp(beta * A) (clipped at 100, as TorchRL does), the share of weights at the
clip, V, the policy's mean log-likelihood of the row's action, and the group's share of the
advantage-weighted actor loss as the paper's rule (every row imitated) computes it.
The advantage is the one the run's actor used (its ``config.json``: ``advantage_steps``,
IQL's one step for runs from before the setting; ``--advantage-steps`` measures another).
Usage: python benchmarks/actor_loss_anatomy.py PRETRAINED.pt RUN/checkpoints/latest.pt
       [--batches N] [--advantage-steps N]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from boss.checkpoint import load_checkpoint
from boss.config import LearnerSettings
from boss.library import SkillLibrary
from learner.online import OnlineLearner
from learner.trainer import saved_replay_capacity


def run_advantage_steps(run_checkpoint: Path) -> int:
    """The actor's advantage steps of the run that wrote ``run_checkpoint``."""
    config = run_checkpoint.parent.parent / "config.json"
    if not config.is_file():
        return 1
    return json.loads(config.read_text()).get("bootstrap", {}).get("advantage_steps") or 1


def anatomy(pretrained: Path, run_checkpoint: Path, batches: int,
            advantage_steps: int | None = None) -> dict:
    steps = advantage_steps or run_advantage_steps(run_checkpoint)
    # every row imitated (the paper's rule), no training: the learner only draws batches
    settings = LearnerSettings(
        updates_per_episode=15, warmup_episodes=0, mode="sync", samples_per_insert=None,
        rate_tolerance_updates=30.0, imitate="all", advantage_steps=steps, seed=0,
        num_threads=2, num_learners=1, device="cpu",
        replay_capacity_rows=saved_replay_capacity(load_checkpoint(run_checkpoint)["bootstrap"]))
    online = OnlineLearner(pretrained, None, SkillLibrary([], 0), settings,
                           resume_from=run_checkpoint)
    if not len(online.trainer.replay.online):
        raise SystemExit(f"{run_checkpoint} holds no online rows")
    torch.manual_seed(0)
    sums: dict[str, dict[str, float]] = {}
    for _ in range(batches):
        batch = online.trainer.replay.sample()
        rows = online.trainer.learner.actor_row_terms(batch)
        n = batch.batch_size[0]
        is_online = torch.arange(n) >= n - n // 2  # MixedReplay: offline rows first
        succeeded = batch["label_success"] > 0.5
        loss_terms = -(rows["weight"] * rows["log_prob"])
        for group, mask in (("offline", ~is_online), ("online_successful", is_online & succeeded),
                            ("online_failed", is_online & ~succeeded)):
            s = sums.setdefault(group, dict.fromkeys(
                ("rows", "advantage", "weight", "clipped", "value", "log_prob", "loss_share"), 0.0))
            s["rows"] += int(mask.sum())
            for key in ("advantage", "weight", "value", "log_prob"):
                s[key] += rows[key][mask].sum().item()
            s["clipped"] += (rows["weight"][mask] >= 100).sum().item()
            s["loss_share"] += (loss_terms[mask].sum() / loss_terms.sum()).item() / batches
    out = {}
    for group, s in sums.items():
        n = max(s["rows"], 1)
        out[group] = {"rows": int(s["rows"]), "advantage_mean": round(s["advantage"] / n, 4),
                      "weight_mean": round(s["weight"] / n, 3),
                      "weight_clipped_share": round(s["clipped"] / n, 3),
                      "value_mean": round(s["value"] / n, 3),
                      "log_prob_mean": round(s["log_prob"] / n, 3),
                      "actor_loss_share": round(s["loss_share"], 3)}
    return {"online_rows_stored": len(online.trainer.replay.online), "batches": batches,
            "advantage_steps": steps,
            "batch_size": online.trainer.config.iql.batch_size, "groups": out}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pretrained", type=Path)
    parser.add_argument("run_checkpoint", type=Path)
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--advantage-steps", type=int, default=None)
    args = parser.parse_args()
    print(json.dumps(anatomy(args.pretrained, args.run_checkpoint, args.batches,
                             args.advantage_steps), indent=2))


if __name__ == "__main__":
    main()
