"""What the benchmarks that time this checkout beside an older commit share.

An older commit is a ``git worktree``; every version runs in a subprocess on the environment
of the Python running the benchmark, its own tree first on ``PYTHONPATH``, so that only boss's
code differs between them. Rounds alternate the versions' order so that neither always runs
first.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

# a version's shipped policy, in its own tree (a version whose networks changed ships a policy
# retrained on the same dataset, so each version runs its own)
SHIPPED = Path("src") / "boss" / "pretrained" / "household-60k.pt"


def commit_of(tree: Path) -> str:
    return subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=True).stdout.strip()


def tree_env(tree: Path) -> dict[str, str]:
    """The environment that runs ``tree``'s code (its editable install may point elsewhere)."""
    return {**os.environ, "HF_HUB_OFFLINE": "1",
            "PYTHONPATH": os.pathsep.join([str(tree / "src"), str(tree)])}


def run_in_tree(tree: Path, args: list[str], what: str) -> dict:
    """``python ARGS`` with ``tree``'s code; its last stdout line, as JSON."""
    done = subprocess.run([sys.executable, *args], cwd=tree, env=tree_env(tree),
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{what}: timing {tree} failed: "
                         f"{done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def round_order(names: list[str], r: int) -> list[str]:
    """The versions' order in round ``r``: reversed every other round."""
    return list(names) if r % 2 == 0 else list(reversed(names))


def interleaved(names: list[str], rounds: int):
    """(round, name) of every version in every round, in :func:`round_order`."""
    for r in range(rounds):
        for name in round_order(names, r):
            yield r, name


def write(result: dict, out: Path | None) -> None:
    """Print ``result`` as JSON, and write it to ``out`` too."""
    text = json.dumps(result, indent=1)
    if out:
        out.write_text(text + "\n")
    print(text)
