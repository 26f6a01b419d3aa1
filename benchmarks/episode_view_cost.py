"""What `boss episodes view` costs: time per logged step and page bytes per step, for runs
of either scene, with a picture drawn every step or every few (``--picture-every``), and for
the replay alone (no picture drawn).

The viewer replays every episode from its logged start state with its logged actions, and
compares each replayed observation with the logged one; drawing and encoding the pictures is
what ``--picture-every`` saves. Prints one JSON object.
Usage: python benchmarks/episode_view_cost.py RUN_DIR [RUN_DIR ...] [--every 1 4]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from boss.episode_log import read_episodes
from boss.episode_view import write_view

REPLAY_ONLY = 10**9  # a picture every this many steps: step 0's only


def measure(run_dir: Path, picture_every: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix="view-cost-"))
    try:
        start = time.perf_counter()
        pages = write_view(run_dir, out, picture_every=picture_every)
        seconds = time.perf_counter() - start
        episode_bytes = sum(p.stat().st_size for p in pages[1:])
    finally:
        shutil.rmtree(out)
    steps = sum(m["length"] for m in read_episodes(run_dir))
    return {"seconds": round(seconds, 2), "ms_per_step": round(1000 * seconds / steps, 2),
            "episode_page_bytes_per_step": round(episode_bytes / steps)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--every", nargs="+", type=int, default=[1, 4])
    args = parser.parse_args()
    report = {}
    for run in args.runs:
        metas = read_episodes(run)
        if not metas:
            raise SystemExit(f"{run} has no episode logs (episodes/*.mcap)")
        if not all(m.get("start_state") for m in metas):
            raise SystemExit(f"{run}'s logs predate start_state: the viewer cannot replay them")
        row = {"floorplan": metas[0]["floorplan"], "episodes": len(metas),
               "steps": sum(m["length"] for m in metas)}
        for every in args.every:
            row[f"picture_every_{every}"] = measure(run, every)
        row["replay_only"] = measure(run, REPLAY_ONLY)
        report[str(run)] = row
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
