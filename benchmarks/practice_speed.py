"""Practice speed, this commit against an older one, side by side: the same runs, interleaved.

Each round runs every (method, version) pair once through the real CLI (``boss bootstrap
household`` on a local Ray), one after the other on the same machine; the order of the versions
alternates between rounds so neither always runs first. A version is this checkout, an older
commit checked out as a git worktree (``--base``; every version runs on the environment of the
Python that runs this script, its tree first on ``PYTHONPATH``, so only boss's own code
differs; this script can run from a worktree too), or this checkout with extra
flags (``--variant NAME='--flag value'``, for settings chosen by measurement). Methods: BOSS-Rand
(no LLM) and BOSS (the packaged Gemma), both from each version's own shipped policy (a
version whose networks changed ships a policy retrained on the same dataset) or from one
``--checkpoint`` for all.

Per run, from its ``summary.json`` and TensorBoard scalars: ``env_steps_per_s`` (the whole run:
steps over the seconds from the workers' start to the last stored episode, as the summary
reports it), ``practice_env_steps_per_s`` (after the warm-up: steps per second between the
first record with a trained episode and the last one, the rate a long run settles at), the
learner's ``updates_per_trained_episode`` and ``learner_seconds``, LLM ms per episode, and
``seconds_by_phase`` (start-up, warm-up, practice, finish; its medians too).

Every run starts from the same sentence-embedding cache (``BOSS_CACHE_DIR``, a fresh copy per
run): the embeddings of the dataset's annotations and of the floorplan's initial library,
computed once at the start. So what a run embeds is only what it makes itself (its chains'
names), whatever ran before it; with the user's shared cache, each run would find the names
earlier runs of the same seed had embedded, and a version's cost of embedding would depend on
its place in the rounds. Prints one
JSON object: per method and version the medians over rounds, every round's values, and the
ratio of this commit's medians over the base's (``speedup``) and over every other version
(``speedup_over``: a ``--tree`` or a ``--variant``); ``hours_for_500k_steps`` projects
the paper's household budget from ``practice_env_steps_per_s``.

Usage: python benchmarks/practice_speed.py --dataset DATASET --base /path/to/worktree
       [--rounds 3] [--methods boss-rand,boss] [--num-env-steps 4000]
       [--variant one-learner-thread='--learner-threads 1'] [--tree before=/path/to/worktree]
       [--out result.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from side_by_side import SHIPPED, commit_of, round_order, tree_env, write

from boss.models.language import default_cache_dir

ROOT = Path(__file__).resolve().parents[1]
METHODS = {"boss-rand": ["--next-skill", "random", "--no-llm"], "boss": []}
SUMMARY_KEYS = ("seconds", "env_steps", "episodes", "updates", "env_steps_per_s",
                "updates_per_s_learner", "updates_per_trained_episode", "llm_ms_per_episode",
                "learner_seconds", "learner_threads", "limiter_wait_s", "policy_lag_mean",
                "seconds_by_phase")


def practice_rate(run: Path, warmup_episodes: int) -> float | None:
    """Env steps per second after the warm-up, from the run's TensorBoard records (episodes
    and env steps, stamped with wall time)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tensorboard"))
    events.Reload()
    episodes = events.Scalars("bootstrap/episodes")
    steps = events.Scalars("bootstrap/env_steps")
    trained = [(s.wall_time, s.value) for e, s in zip(episodes, steps, strict=True)
               if e.value > warmup_episodes]
    if len(trained) < 2 or trained[-1][0] <= trained[0][0]:
        return None
    (t0, s0), (t1, s1) = trained[0], trained[-1]
    return round((s1 - s0) / (t1 - t0), 1)


# what the starting cache holds: every text a run embeds before it makes a chain of its own
_SEED_CACHE = r"""
import sys
from boss.data.dataset import SkillDataset
from boss.library import SkillLibrary
from boss.models.language import LanguageEmbedder, LanguageTable
embedder = LanguageEmbedder(sys.argv[1])  # BOSS_CACHE_DIR/embeddings
texts = [*SkillDataset.load(sys.argv[2]).annotations, *SkillLibrary.initial(sys.argv[3]).texts]
LanguageTable(embedder, texts)
embedder.save()
print(len(set(texts)))
"""


def seed_cache(args, cache: Path) -> int:
    """Write the starting embedding cache into ``cache`` (this checkout's code); the number
    of texts it holds."""
    done = subprocess.run([sys.executable, "-c", _SEED_CACHE, str(cache / "embeddings"),
                           str(args.dataset.resolve()), args.floorplan], cwd=ROOT,
                          env=tree_env(ROOT), capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit("practice_speed: building the starting embedding cache failed: "
                         f"{done.stderr.strip().splitlines()[-1:]}")
    return int(done.stdout.strip().splitlines()[-1])


def run_once(tree: Path, flags: list[str], args, out: Path, cache: Path | None = None) -> dict:
    checkpoint = args.checkpoint.resolve() if args.checkpoint else tree / SHIPPED
    command = [str(Path(sys.executable).parent / "boss"), "bootstrap", "household",
               "--checkpoint", str(checkpoint), "--dataset", str(args.dataset.resolve()),
               "--out", str(out), "--floorplan", args.floorplan,
               "--num-env-steps", str(args.num_env_steps),
               "--num-workers", str(args.num_workers), "--seed", str(args.seed), *flags]
    started = time.perf_counter()
    env = tree_env(tree)
    if cache is not None:  # a copy of the starting embeddings, this run's own
        run_cache = out.parent / f"{out.name}-cache"
        shutil.copytree(cache / "embeddings", run_cache / "embeddings")
        # the LLM's files (the assembled GGUF, its cut vocabularies) are the user's, shared
        models = default_cache_dir().parent / "models"  # BOSS_CACHE_DIR/models
        models.mkdir(parents=True, exist_ok=True)
        (run_cache / "models").symlink_to(models, target_is_directory=True)
        env["BOSS_CACHE_DIR"] = str(run_cache)
    done = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"practice_speed: a run failed ({shlex.join(command)}): "
                         f"{(done.stderr or done.stdout).strip().splitlines()[-1:]}")
    summary = json.loads((out / "summary.json").read_text())
    result = {k: summary.get(k) for k in SUMMARY_KEYS}
    result["wall_s"] = round(wall, 1)
    result["practice_env_steps_per_s"] = practice_rate(out, summary["warmup_episodes"])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, required=True,
                        help="the shipped policy's dataset (boss dataset household --out ...)")
    parser.add_argument("--base", type=Path, required=True,
                        help="a git worktree of the older commit")
    parser.add_argument("--checkpoint", type=Path,
                        help="one checkpoint for every version (default: each version's own "
                             f"shipped policy, {SHIPPED})")
    parser.add_argument("--floorplan", default="unseen-0")
    parser.add_argument("--num-env-steps", type=int, default=4000)
    parser.add_argument("--num-workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--methods", default="boss-rand,boss")
    parser.add_argument("--variant", action="append", default=[],
                        help="NAME='--flag value ...': this commit with these flags")
    parser.add_argument("--tree", action="append", default=[],
                        help="NAME=PATH: one more version, another git worktree (e.g. the "
                             "commit before a change, beside the base)")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args()
    methods = args.methods.split(",")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise SystemExit(f"practice_speed: unknown method {unknown[0]!r} "
                         f"(choose from {', '.join(METHODS)})")
    if not (args.base / "src" / "boss").is_dir():
        raise SystemExit(f"practice_speed: {args.base} is not a boss worktree")
    if not (args.dataset / "manifest.json").is_file():
        raise SystemExit(f"practice_speed: {args.dataset} is not a boss dataset")
    versions = {"this": (ROOT, []), "base": (args.base.resolve(), [])}
    for variant in args.variant:
        name, _, flags = variant.partition("=")
        if not name or not flags:
            raise SystemExit(f"practice_speed: --variant wants NAME='--flags', not {variant!r}")
        versions[name] = (ROOT, shlex.split(flags))
    for extra in args.tree:
        name, _, path = extra.partition("=")
        if not name or not (Path(path) / "src" / "boss").is_dir() or name in versions:
            raise SystemExit(f"practice_speed: --tree wants NAME=WORKTREE, not {extra!r}")
        versions[name] = (Path(path).resolve(), [])
    rounds: dict = {m: {v: [] for v in versions} for m in methods}
    with tempfile.TemporaryDirectory() as scratch:
        cache = Path(scratch) / "seed-cache"
        cached_texts = seed_cache(args, cache)
        for r in range(args.rounds):
            for method in methods:
                for name in round_order(list(versions), r):
                    tree, flags = versions[name]
                    out = Path(scratch) / f"{method}-{name}-{r}"
                    result = run_once(tree, [*METHODS[method], *flags], args, out, cache)
                    rounds[method][name].append(result)
                    print(json.dumps({"round": r, "method": method, "version": name,
                                      **result}), flush=True)

    def median(method, name, key):
        values = [x[key] for x in rounds[method][name] if x[key] is not None]
        return round(statistics.median(values), 2) if values else None

    medians = {m: {v: {k: median(m, v, k) for k in ("env_steps_per_s",
                                                     "practice_env_steps_per_s", "wall_s",
                                                     "updates_per_trained_episode",
                                                     "updates_per_s_learner",
                                                     "llm_ms_per_episode")}
                   for v in versions} for m in methods}
    # where the runs' seconds went (summary.json's seconds_by_phase; older versions have none)
    for m in methods:
        for v in versions:
            phases = [x["seconds_by_phase"] for x in rounds[m][v] if x.get("seconds_by_phase")]
            medians[m][v]["seconds_by_phase"] = {
                k: round(statistics.median(p[k] for p in phases if p[k] is not None), 1)
                for k in phases[0] if any(p[k] is not None for p in phases)} if phases else None

    def ratios(method, other):
        """This commit's medians over ``other``'s."""
        return {k: round(medians[method]["this"][k] / medians[method][other][k], 2)
                for k in ("env_steps_per_s", "practice_env_steps_per_s")
                if medians[method]["this"][k] and medians[method][other][k]}

    speedup = {m: ratios(m, "base") for m in methods}
    speedup_over = {m: {v: ratios(m, v) for v in versions if v not in ("this", "base")}
                    for m in methods}
    rate = {m: medians[m]["this"]["practice_env_steps_per_s"] for m in methods}
    result = {
        "command": "python benchmarks/practice_speed.py " + shlex.join(sys.argv[1:]),
        "commit": commit_of(ROOT), "base_commit": commit_of(args.base),
        "date": time.strftime("%Y-%m-%d"), "cores": os.cpu_count(),
        "settings": {"floorplan": args.floorplan, "num_env_steps": args.num_env_steps,
                     "num_workers": args.num_workers, "seed": args.seed,
                     "rounds": args.rounds,
                     "starting_embedding_cache": f"{cached_texts} texts: the dataset's "
                                                 "annotations and the floorplan's initial "
                                                 "library, copied afresh for every run",
                     "checkpoint": (f"each version's own {SHIPPED}" if args.checkpoint is None
                                    else str(args.checkpoint)),
                     "variants": {k: v[1] for k, v in versions.items()},
                     "trees": {k: commit_of(v[0]) for k, v in versions.items()}},
        "medians": medians, "speedup": speedup, "speedup_over": speedup_over,
        "hours_for_500k_steps": {m: round(500_000 / v / 3600, 2) if v else None
                                 for m, v in rate.items()},
        "rounds": rounds}
    write(result, args.out)


if __name__ == "__main__":
    main()
