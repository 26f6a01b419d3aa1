"""What one IQL update costs as a function of its batch: this commit against an older one.

The shipped household policy updates on real batches of its dataset (half offline, half online
rows being the same layout, all are offline here) at batch sizes 8 ... 512, one thread, each
size timed in repeated rounds that alternate between the two versions (each version a
subprocess on this Python's environment with its tree first on ``PYTHONPATH``, so only boss's
code differs). Per version: the median milliseconds per update at each size and the least-
squares fit ``t(batch) = a + b * batch`` over the sizes: ``a`` is the part of an update that
does not grow with the batch (kernel launches, Python and TensorDict bookkeeping, optimiser and
target updates over the weights, gradients of weight matrices at small batches), ``b`` the
per-row arithmetic. Also a profile of one update at batch 64 on this commit: the operators that
take the most time (torch.profiler, self CPU time); and smaller household networks, untrained,
their FLOPs and ms per update at batch 64 (``network_candidates_at_64``: what retraining the
shipped policy at another size would buy).

Each version times its own shipped policy (a version whose networks changed ships a policy
retrained on the same dataset) unless ``--checkpoint`` names one for all; ``--variant
NAME=THREADS`` adds this commit at another thread count (2 or more: the update's actor and
critic halves side by side, as a learner with that many threads runs them; a policy on the
critic's trunk has no halves, its threads are torch's intra-op threads). Each size reports the
median wall and CPU milliseconds (``cpu_ms_per_update``: every thread's). Prints one JSON
object; ``fixed_ms_ratio`` and ``ms_per_update_ratio_at_64`` are the base's over each other
version's.

Usage: python benchmarks/update_cost.py --dataset DATASET --base /path/to/worktree
       [--sizes 8,16,32,64,128,256,512] [--rounds 5] [--threads 1] [--out result.json]
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import sys
import time
from pathlib import Path

from side_by_side import SHIPPED, commit_of, interleaved, run_in_tree, write

ROOT = Path(__file__).resolve().parents[1]

# what a version's subprocess runs: time `repeats` updates per size after a warm-up
_TIMER = r"""
import json, sys, time, torch
threads = int(sys.argv[1])
from boss.data.dataset import SkillDataset
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
from learner.checkpoint import load_learner
from learner.replay import MixedReplay
learner, config = load_learner(sys.argv[2])
# as the online learner does: 2 threads or more run the update's halves side by side, if it
# has them (a policy on the critic's trunk has none: its threads are intra-op threads)
halves = threads >= 2 and getattr(learner, "has_halves",
                                  hasattr(learner, "run_halves_in_parallel"))
if halves:
    learner.run_halves_in_parallel()
torch.set_num_threads(threads // 2 if halves else threads)
table = LanguageTable(LanguageEmbedder(default_cache_dir()))
dataset = SkillDataset.load(sys.argv[3])
torch.manual_seed(0)
out = {}
for size in map(int, sys.argv[4].split(",")):
    replay = MixedReplay(dataset, table, size, config.network.history)
    batches = [replay.sample() for _ in range(int(sys.argv[5]) + 3)]
    for batch in batches[:3]:
        learner.update(batch)
    times, cpu = [], []
    for batch in batches[3:]:
        start, cpu_start = time.perf_counter(), time.process_time()
        learner.update(batch)
        times.append(1000 * (time.perf_counter() - start))
        cpu.append(1000 * (time.process_time() - cpu_start))
    out[size] = [sorted(times)[len(times) // 2], sorted(cpu)[len(cpu) // 2]]
print(json.dumps(out))
"""


def time_version(tree: Path, threads: int, args) -> dict[int, list[float]]:
    """Per batch size [median wall ms, median CPU ms (all threads)] per update."""
    checkpoint = args.checkpoint.resolve() if args.checkpoint else tree / SHIPPED
    times = run_in_tree(tree, ["-c", _TIMER, str(threads), str(checkpoint),
                               str(args.dataset.resolve()), args.sizes, str(args.repeats)],
                        "update_cost")
    return {int(k): v if isinstance(v, list) else [v, None] for k, v in times.items()}


def fit(times: dict[int, float]) -> tuple[float, float]:
    """Least squares t = a + b * batch: (a ms, b ms per row)."""
    xs, ys = list(times), list(times.values())
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum(
        (x - mx) ** 2 for x in xs)
    return my - b * mx, b


def profile(args) -> list[dict]:
    """The operators of one update at batch 64 on this commit that take the most time."""
    import torch
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    from boss.data.dataset import SkillDataset
    from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
    from learner.checkpoint import load_learner
    from learner.replay import MixedReplay

    torch.set_num_threads(args.threads)
    learner, config = load_learner(args.checkpoint or ROOT / SHIPPED)
    table = LanguageTable(LanguageEmbedder(default_cache_dir()))
    replay = MixedReplay(SkillDataset.load(args.dataset), table, 64, config.network.history)
    batches = [replay.sample() for _ in range(25)]
    for batch in batches[:5]:
        learner.update(batch)
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for batch in batches[5:]:
            learner.update(batch)
    events = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)
    total = sum(e.self_cpu_time_total for e in events)
    return [{"op": e.key, "self_ms_per_update": round(e.self_cpu_time_total / 20 / 1000, 3),
             "share": round(e.self_cpu_time_total / total, 3), "calls_per_update": e.count // 20}
            for e in events[:15]]


CANDIDATES = ({}, {"stride": 2}, {"channels": 16}, {"hidden": 128},
              {"channels": 16, "stride": 2}, {"hidden": 128, "channels": 16, "stride": 2},
              {"hidden": 128, "channels": 16, "stride": 2, "shared_trunk": True})


def network_candidates(args) -> list[dict]:
    """Smaller household networks (untrained; what a retrained shipped policy could be): their
    FLOPs per update at batch 64 (torch.utils.flop_counter, forward and backward), parameters
    and median ms per update on this commit, beside the shipped network's sizes ({})."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from boss.config import IQLConfig, NetworkConfig
    from boss.data.dataset import SkillDataset
    from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
    from learner.iql import IQLLearner
    from learner.replay import MixedReplay

    torch.set_num_threads(args.threads)
    table = LanguageTable(LanguageEmbedder(default_cache_dir()))
    replay = MixedReplay(SkillDataset.load(args.dataset), table, 64, 1)
    batches = [replay.sample() for _ in range(5 + args.repeats)]
    rows = []
    for sizes in CANDIDATES:
        torch.manual_seed(0)
        learner = IQLLearner.of("household", NetworkConfig(**sizes), IQLConfig())
        with FlopCounterMode(display=False) as counter:
            learner.update(batches[0])
        for batch in batches[1:5]:
            learner.update(batch)
        times = []
        for batch in batches[5:]:
            start = time.perf_counter()
            learner.update(batch)
            times.append(1000 * (time.perf_counter() - start))
        rows.append({"network": sizes, "gflop_per_update": round(counter.get_total_flops() / 1e9,
                                                                 3),
                     "parameters": learner.num_parameters(),
                     "ms_per_update": round(statistics.median(times), 2)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--base", type=Path, required=True, help="a git worktree of the older "
                        "commit")
    parser.add_argument("--checkpoint", type=Path,
                        help="one checkpoint for every version (default: each version's own "
                             f"shipped policy, {SHIPPED})")
    parser.add_argument("--sizes", default="8,16,32,64,128,256,512")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=15, help="timed updates per size")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--variant", action="append", default=[],
                        help="NAME=THREADS: this commit at another thread count (2 or more: "
                             "the update's halves side by side)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if not (args.base / "src" / "boss").is_dir():
        raise SystemExit(f"update_cost: {args.base} is not a boss worktree")
    if not (args.dataset / "manifest.json").is_file():
        raise SystemExit(f"update_cost: {args.dataset} is not a boss dataset")
    trees = {"this": (ROOT, args.threads), "base": (args.base.resolve(), args.threads)}
    for variant in args.variant:
        name, _, threads = variant.partition("=")
        if not name or not threads.isdigit() or int(threads) < 1:
            raise SystemExit(f"update_cost: --variant wants NAME=THREADS, not {variant!r}")
        trees[name] = (ROOT, int(threads))
    rounds: dict[str, list[dict[int, float]]] = {v: [] for v in trees}
    for _, name in interleaved(list(trees), args.rounds):
        rounds[name].append(time_version(*trees[name], args))
    result = {"command": "python benchmarks/update_cost.py " + shlex.join(sys.argv[1:]),
              "commit": commit_of(ROOT), "base_commit": commit_of(args.base),
              "date": time.strftime("%Y-%m-%d"), "threads": args.threads,
              "variants": {name: threads for name, (_, threads) in trees.items()},
              "checkpoint": (f"each version's own {SHIPPED}" if args.checkpoint is None
                             else str(args.checkpoint)),
              "cores": os.cpu_count()}
    for name, runs in rounds.items():
        medians = {size: round(statistics.median(run[size][0] for run in runs), 2)
                   for size in runs[0]}
        cpu = [run[size][1] for run in runs for size in run]
        a, b = fit(medians)
        result[name] = {"ms_per_update": medians, "fixed_ms": round(a, 2),
                        "ms_per_row": round(b, 4),
                        "cpu_ms_per_update": None if None in cpu else {
                            size: round(statistics.median(run[size][1] for run in runs), 2)
                            for size in runs[0]}}
    result["fixed_ms_ratio"] = {
        name: round(result["base"]["fixed_ms"] / result[name]["fixed_ms"], 2)
        for name in trees if name != "base"}
    result["ms_per_update_ratio_at_64"] = {
        name: round(result["base"]["ms_per_update"][64] / result[name]["ms_per_update"][64], 2)
        for name in trees if name != "base"}
    result["profile_at_64"] = profile(args)
    result["network_candidates_at_64"] = network_candidates(args)
    result["rounds"] = rounds
    write(result, args.out)


if __name__ == "__main__":
    main()
