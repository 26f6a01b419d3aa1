"""End-to-end bootstrapping speed: the sync learner against the async one, same run settings.

BOSS (real LLM) on Ray with ``--num-workers`` workers, one budget of environment steps, run
once per learner mode, one after the other on the same machine (optionally next to a competing
busy process). Per mode: env steps/s over the whole run, learner updates/s, updates per trained
episode and the samples-per-insert both modes achieved (online rows trained on per online row
stored; the async run is given the ratio the sync run achieved, so both train as much per
datum), LLM ms per episode and
policy lag in versions and in updates. Prints one JSON object; ``speedup_env_steps_per_s`` is
async over sync; ``cpu_busy_fraction`` is how busy the machine's cores were during a mode's
run (start-up included); ``llm_service_ms_per_episode`` is the LLM's own answering time
per episode from the episode logs (the workers' ``llm_ms_per_episode`` also counts waiting for
a busy or still-starting replica).

Modes: ``sync`` and ``async`` (today's LLM path: batched samples from the cut vocabulary);
``sync-whole-vocab`` (batched samples over Gemma's whole vocabulary, the path before the cut)
and ``sync-sequential-whole-vocab`` (samples one after another, whole vocabulary: the LLM
path before batching) measure what the LLM changes did to LLM ms per episode, same run.

Usage: python benchmarks/bootstrap_speed.py --checkpoint runs/rep/pretrain60k/checkpoints/latest.pt
       [--num-env-steps 1600] [--warmup-episodes 20] [--modes sync,async] [--competing-process]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import tempfile
import time
from pathlib import Path

KEYS = ("seconds", "env_steps", "episodes", "updates", "env_steps_per_s",
        "updates_per_s_learner", "updates_per_trained_episode", "samples_per_insert",
        "samples_per_insert_achieved", "llm_ms_per_episode", "policy_lag_mean",
        "policy_lag_updates_mean", "limiter_wait_s", "library_size", "llm_failures")


LLM_OF_MODE = {"sync": {}, "async": {},
               "sync-whole-vocab": {"sample_vocab_frequent": -1},
               "sync-sequential-whole-vocab": {"sample_vocab_frequent": -1,
                                               "parallel_samples": False}}


def projection(result: dict, cores: int, env_steps: int = 500_000) -> dict:
    """Wall time of a paper-sized run from a measured run's rates, here and on a node with
    ``cores`` cores. Collection scales with the cores it gets (workers and LLM replicas are
    independent) but one learner must keep the ratio's updates per step: its measured
    updates/s caps the steps/s at updates/s x env steps per update."""
    steps_per_s = result["env_steps_per_s"]
    steps_per_update = result["env_steps"] / max(result["updates"], 1)
    learner_cap = result["updates_per_s_learner"] * steps_per_update
    scaled = min(steps_per_s * cores / (os.cpu_count() or 2), learner_cap)
    return {"env_steps": env_steps, "hours_here": round(env_steps / steps_per_s / 3600, 1),
            f"hours_{cores}_cores": round(env_steps / scaled / 3600, 1),
            f"steps_per_s_{cores}_cores": round(scaled, 1),
            "learner_cap_steps_per_s": round(learner_cap, 1),
            "bound_on_big_node": "learner" if learner_cap < steps_per_s * cores / (
                os.cpu_count() or 2) else "collection"}


def _cpu_times() -> tuple[float, float]:
    """(busy, total) jiffies of the whole machine, from /proc/stat (Linux)."""
    fields = [float(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    idle = fields[3] + fields[4]  # idle + iowait
    return sum(fields) - idle, sum(fields)


def _spin(stop) -> None:
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--num-env-steps", type=int, default=1600)
    parser.add_argument("--warmup-episodes", type=int, default=20)
    parser.add_argument("--num-workers", type=int, default=2)
    parser.add_argument("--modes", default="sync,async")
    parser.add_argument("--next-skill", default="llm", choices=["llm", "random"])
    parser.add_argument("--competing-process", action="store_true",
                        help="run a busy single-threaded process next to the runs")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")

    from actors.launch import BootstrapRunConfig, bootstrap
    from boss.config import BootstrapConfig, LLMConfig, PracticeBudget
    from boss.episode_log import episode_stats

    stop = multiprocessing.Event()
    competitor = None
    if args.competing_process:
        competitor = multiprocessing.Process(target=_spin, args=(stop,), daemon=True)
        competitor.start()
    root = Path(args.out or tempfile.mkdtemp(prefix="boss-bootstrap-speed-"))
    results = {}
    try:
        for mode in args.modes.split(","):
            if mode not in LLM_OF_MODE:
                parser.error(f"unknown mode {mode!r}: expected one of {', '.join(LLM_OF_MODE)}")
            # the async run trains at the ratio the sync run achieved, when there was one
            ratio = (results["sync"]["samples_per_insert_achieved"]
                     if mode == "async" and "sync" in results else None)
            budget = PracticeBudget(num_env_steps=args.num_env_steps,
                                    num_workers=args.num_workers,
                                    warmup_episodes=args.warmup_episodes,
                                    learner_mode="async" if mode == "async" else "sync")
            run = BootstrapRunConfig(checkpoint=args.checkpoint, out=root / mode, budget=budget,
                                     samples_per_insert=ratio, frame_every=0)
            started, (busy0, total0) = time.perf_counter(), _cpu_times()
            summary = bootstrap(run, BootstrapConfig(floorplan="unseen-0",
                                                     next_skill=args.next_skill),
                                LLMConfig(**LLM_OF_MODE[mode]), progress=False)
            results[mode] = {k: summary.get(k) for k in KEYS}
            stats = episode_stats(root / mode)
            # the LLM's own answering time per episode, without waits for a starting replica
            results[mode]["llm_service_ms_per_episode"] = round(
                stats["llm_service_ms_total"] / max(stats["episodes"], 1), 1)
            results[mode]["llm_calls"] = (stats["proposals"]["fresh"]
                                          + stats["summaries"]["calls"])
            results[mode]["wall_s_with_startup"] = round(time.perf_counter() - started, 1)
            busy1, total1 = _cpu_times()
            # how busy all cores were (start-up included): idle cores are what an async
            # learner could fill, busy ones it cannot
            results[mode]["cpu_busy_fraction"] = round((busy1 - busy0) / (total1 - total0), 3)
    finally:
        stop.set()
        if competitor is not None:
            competitor.join(timeout=5)
    out = {"modes": results, "num_env_steps": args.num_env_steps,
           "num_workers": args.num_workers, "next_skill": args.next_skill,
           "warmup_episodes": args.warmup_episodes,
           "competing_process": args.competing_process, "cpus": os.cpu_count(),
           "run_dir": str(root)}
    if "async" in results:
        out["projection_500k"] = projection(results["async"], 16)
    if "sync" in results and "async" in results:
        out["speedup_env_steps_per_s"] = round(
            results["async"]["env_steps_per_s"] / results["sync"]["env_steps_per_s"], 2)
    for before in ("sync-whole-vocab", "sync-sequential-whole-vocab"):
        if "sync" in results and before in results:
            for key in ("llm_ms_per_episode", "llm_service_ms_per_episode"):
                out[f"{key}_{before}_over_sync"] = round(
                    results[before][key] / max(results["sync"][key], 1e-9), 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
