"""What one step of a rollout worker costs: this commit against an older one, side by side.

A worker's loop (``boss.bootstrap.Bootstrapper.step``: the policy on 4 households, their
simulator step, V(s, z) of the step logged, a picture every ``--frame-every`` steps) with the
shipped policy in what the version's worker acts with (``learner.acting.ActingNetworks``, or
the whole learner before them), BOSS-Rand on ``unseen-0``, one thread, no learner and no
episode log: the work a worker does per step whatever transport carries its episodes. Each
version runs in a subprocess on this Python's environment with its tree first on
``PYTHONPATH`` (so only boss's code differs), in rounds that alternate the order; after
``--warmup-steps`` steps (the first-skill feasibility cache fills) ``--steps`` steps are
timed.

Prints one JSON object: per version and setting the median ms per loop step (4 env steps)
over rounds, and the base's over this commit's (``speedup``).

Usage: python benchmarks/worker_step_cost.py --base /path/to/worktree [--rounds 3]
       [--out result.json]
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import sys
import time
from pathlib import Path

from side_by_side import commit_of, interleaved, run_in_tree, write

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {"frames_and_values": (4, True), "values_only": (0, True), "neither": (0, False)}

_TIMER = r"""
import json, sys, time, torch
from dataclasses import asdict
torch.set_num_threads(1)
from boss.bootstrap import Bootstrapper, learner_callables, no_llm_callables
from boss.library import SkillLibrary
from boss.config import BootstrapConfig
from boss.envs.scene import scene_of
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
import learner
from pathlib import Path
# what the version's rollout worker acts with (this tree's: the editable install's finder
# would find this checkout's module for a tree without one)
if (Path(learner.__file__).parent / "acting.py").is_file():
    from learner.acting import ActingNetworks
    model, cfg = ActingNetworks.from_checkpoint(sys.argv[1])
else:  # a version from before the acting networks: the whole learner
    from learner.checkpoint import load_learner
    model, cfg = load_learner(sys.argv[1])
table = LanguageTable(LanguageEmbedder(default_cache_dir()))
policy, values = learner_callables(model)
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


def time_version(tree: Path, args) -> dict[str, float]:
    return run_in_tree(tree, ["-c", _TIMER, str(args.checkpoint), str(args.warmup_steps),
                              str(args.steps), json.dumps(SETTINGS)], "worker_step_cost")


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
    for _, name in interleaved(list(trees), args.rounds):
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
    write(result, args.out)


if __name__ == "__main__":
    main()
