"""What logging V(s, z) per step (``boss bootstrap --log-values``, the default) costs a rollout
worker: env steps/s of the practice loop with and without it, same run.

One worker's loop as a run has it: the shipped household policy (or ``--checkpoint``), the
packaged sentence model, 4 households stepped together, one torch thread, BOSS-Rand (no LLM,
so the figure is the loop's own). The two variants alternate in rounds and each figure is the
median over rounds. Prints one JSON object.
Usage: python benchmarks/step_values_cost.py [--checkpoint CKPT] [--rounds 5] [--seconds 6]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from boss.bootstrap import Bootstrapper, learner_callables, no_llm_callables
from boss.config import BootstrapConfig
from boss.envs.scene import scene_of
from boss.library import SkillLibrary
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
from learner.checkpoint import load_learner

SHIPPED = Path(__file__).resolve().parents[1] / "src/boss/pretrained/household-60k.pt"


def loop(checkpoint: Path, table: LanguageTable, log_values: bool, num_envs: int):
    learner, config = load_learner(checkpoint)
    loop_config = BootstrapConfig(floorplan="unseen-0", next_skill="random")
    env = scene_of(loop_config.floorplan).skill_env(
        loop_config.floorplan, num_envs, loop_config.max_steps_per_primitive,
        asdict(config.observation), seed=0)
    policy, values = learner_callables(learner)
    propose, summarize = no_llm_callables()
    return Bootstrapper(loop_config, env, SkillLibrary.initial(loop_config.floorplan), policy,
                        values, table.lookup, propose, summarize,
                        history=config.network.history, log_values=log_values)


def env_steps_per_s(boss: Bootstrapper, seconds: float) -> float:
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        boss.step()
        steps += boss.env.num_envs
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=SHIPPED)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--num-envs", type=int, default=4)
    args = parser.parse_args()
    if not args.checkpoint.exists():
        parser.error(f"no checkpoint at {args.checkpoint}")
    torch.set_num_threads(1)  # a worker's budget
    table = LanguageTable(LanguageEmbedder(default_cache_dir()))
    loops = {flag: loop(args.checkpoint, table, flag, args.num_envs) for flag in (False, True)}
    for boss in loops.values():  # warm-up: embeddings cached, first episodes started
        env_steps_per_s(boss, 1.0)
    rounds = {False: [], True: []}
    for _ in range(args.rounds):
        for flag, boss in loops.items():
            rounds[flag].append(env_steps_per_s(boss, args.seconds))
    without, with_values = (float(np.median(rounds[flag])) for flag in (False, True))
    print(json.dumps({
        "env_steps_per_s_without_values": round(without, 1),
        "env_steps_per_s_with_values": round(with_values, 1),
        "with_over_without": round(with_values / without, 3),
        "rounds": {"without": [round(x, 1) for x in rounds[False]],
                   "with": [round(x, 1) for x in rounds[True]]},
        "num_envs": args.num_envs, "threads": 1, "checkpoint": str(args.checkpoint)}))


if __name__ == "__main__":
    main()
