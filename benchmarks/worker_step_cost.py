"""What one step of a rollout worker costs: this commit against an older one, side by side.

A worker's loop (``boss.bootstrap.Bootstrapper.step``: the policy on 4 households, their
simulator step, V(s, z) of the step logged, a picture every ``--frame-every`` steps) with the
shipped policy, BOSS-Rand on ``unseen-0``, one thread, no learner and no episode log: the
work a worker does per step whatever transport carries its episodes. Each version runs in a
subprocess on this Python's environment with its tree first on ``PYTHONPATH`` (so only boss's
code differs), in rounds that alternate the order; after ``--warmup-steps`` steps (the
first-skill feasibility cache fills) ``--steps`` steps are timed.

Prints one JSON object: per version and setting the median ms per loop step (4 env steps)
over rounds, and the base's over this commit's (``speedup``).

Usage: python benchmarks/worker_step_cost.py --base /path/to/worktree [--rounds 3]
       [--out result.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {"frames_and_values": (4, True), "values_only": (0, True), "neither": (0, False)}

_TIMER = r"""
import json, sys, time, torch
from dataclasses import asdict
torch.set_num_threads(1)
from boss.bootstrap import Bootstrapper, SkillLibrary, learner_callables, no_llm_callables
from boss.config import BootstrapConfig
from boss.envs.scene import scene_of
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
from learner.checkpoint import load_learner
learner, cfg = load_learner(sys.argv[1])
table = LanguageTable(LanguageEmbedder(default_cache_dir()))
policy, values = learner_callables(learner)
propose, summarize = no_llm_callables()
config = BootstrapConfig(floorplan="unseen-0", next_skill="random")
out = {}
for name, (frame_every, log_values) in json.loads(sys.argv[4]).items():
    env = scene_of("unseen-0").skill_env("unseen-0", 4, config.max_steps_per_primitive,
                                         asdict(cfg.observation), seed=0)
    loop = Bootstrapper(config, env, SkillLibrary.of(env), policy, values, table.lookup,
                        propose, summarize, history=cfg.network.history,
                        frame_every=frame_every, log_values=log_values)
    for _ in range(int(sys.argv[2])):
        loop.step()
    start = time.perf_counter()
    for _ in range(int(sys.argv[3])):
        loop.step()
    out[name] = 1000 * (time.perf_counter() - start) / int(sys.argv[3])
print(json.dumps(out))
"""


def commit_of(tree: Path) -> str:
    return subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=True).stdout.strip()


def time_version(tree: Path, args) -> dict[str, float]:
    env = {**os.environ, "HF_HUB_OFFLINE": "1",
           "PYTHONPATH": os.pathsep.join([str(tree / "src"), str(tree)])}
    done = subprocess.run([sys.executable, "-c", _TIMER, str(args.checkpoint),
                           str(args.warmup_steps), str(args.steps), json.dumps(SETTINGS)],
                          cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"worker_step_cost: timing {tree} failed: "
                         f"{done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, required=True, help="a git worktree of the older "
                        "commit")
    parser.add_argument("--checkpoint", type=Path,
                        default=ROOT / "src" / "boss" / "pretrained" / "household-60k.pt")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--warmup-steps", type=int, default=400)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if not (args.base / "src" / "boss").is_dir():
        raise SystemExit(f"worker_step_cost: {args.base} is not a boss worktree")
    trees = {"this": ROOT, "base": args.base.resolve()}
    rounds: dict[str, list[dict]] = {v: [] for v in trees}
    for r in range(args.rounds):
        for name in (trees if r % 2 == 0 else reversed(list(trees))):
            rounds[name].append(time_version(trees[name], args))
    medians = {v: {s: round(statistics.median(run[s] for run in runs), 2) for s in SETTINGS}
               for v, runs in rounds.items()}
    result = {"command": "python benchmarks/worker_step_cost.py " + shlex.join(sys.argv[1:]),
              "commit": commit_of(ROOT), "base_commit": commit_of(args.base),
              "date": time.strftime("%Y-%m-%d"), "envs": 4,
              "settings": {k: {"frame_every": f, "log_values": v}
                           for k, (f, v) in SETTINGS.items()},
              "ms_per_loop_step": medians,
              "speedup": {s: round(medians["base"][s] / medians["this"][s], 2)
                          for s in SETTINGS},
              "rounds": rounds}
    text = json.dumps(result, indent=1)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
