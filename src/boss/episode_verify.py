"""``boss episodes verify``: a run's logs, checkpoint and summary agree.

Checks, each reported with what it found:

* ``ids_unique``: no episode id appears twice in the logs (ids carry worker and incarnation);
* ``ledger_logged``: every episode the learner stored (its checkpointed ledger) is logged exactly
  once, with the same length, and the ledger names no episode twice;
* ``counters``: the checkpoint's episodes and env steps are the ledger's; the summary's
  episodes, env steps and updates are the checkpoint's;
* ``nothing_lost_uncounted``: a run whose summary says it is complete stored every episode it
  logged (a crashed or interrupted one may hold logged episodes that a resume stores);
* ``versions_monotone``: within each worker incarnation, policy and library versions never go
  back in the order episodes started, nor does the library across the library history files.

Files cut short by a crash are reported (they read up to their last complete chunk).
"""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from boss.episode_log import iter_messages, log_files


def verify_run(run_dir: Path) -> dict:
    """The checks' results: ``{"ok": bool, "checks": [{name, ok, detail}], ...}``."""
    from boss.checkpoint import load_checkpoint

    run_dir = Path(run_dir)
    files = log_files(run_dir)
    checkpoint = run_dir / "checkpoints" / "latest.pt"
    if not checkpoint.is_file():
        if not files:
            raise FileNotFoundError(f"{run_dir} has no episode logs (episodes/*.mcap)")
        raise FileNotFoundError(f"{run_dir} has no checkpoint (checkpoints/latest.pt)")
    # a run that finished no episode has no log file: its checks hold when its checkpoint
    # stored none either
    state = load_checkpoint(checkpoint).get("bootstrap")
    if state is None:
        raise ValueError(f"{checkpoint} is not a bootstrapping checkpoint")
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    records, unreadable = [], {}
    for path in files:
        try:
            records += [{**payload, "file": path.name}
                        for _, payload in iter_messages(path, frozenset({"/episode"}))]
        except ValueError as err:  # not an MCAP file at all
            unreadable[path] = str(err)
    checks = [_check("logs_readable", list(unreadable.values()),
                     f"{len(files)} files are MCAP logs"),
              _ids_unique(records), _ledger_logged(state, records),
              _counters(state, summary), _nothing_lost(state, records, summary),
              _versions_monotone(records, run_dir)]
    return {"run_dir": str(run_dir), "ok": all(c["ok"] for c in checks), "checks": checks,
            "episodes_logged": len(records), "episodes_stored": len(state.get("ledger", [])),
            "files": len(files),
            "files_cut_short": [p.name for p in files if p not in unreadable and _cut_short(p)],
            "status": summary.get("status", "complete") if summary else "no summary"}


def _check(name: str, problems: list[str], detail: str) -> dict:
    return {"name": name, "ok": not problems,
            "detail": "; ".join(problems[:5]) + (f" (+{len(problems) - 5} more)"
                                                  if len(problems) > 5 else "")
            if problems else detail}


def _ids_unique(records: list[dict]) -> dict:
    seen: dict[str, str] = {}
    problems = []
    for r in records:
        if r["episode_id"] in seen:
            problems.append(f"{r['episode_id']} in {seen[r['episode_id']]} and {r['file']}")
        seen.setdefault(r["episode_id"], r["file"])
    return _check("ids_unique", problems, f"{len(records)} episode ids, all distinct")


def _ledger_logged(state: dict, records: list[dict]) -> dict:
    if "ledger" not in state:
        return _check("ledger_logged", ["the checkpoint has no ledger (written before boss kept "
                                        "one)"], "")
    logged: dict[str, list[int]] = {}
    for r in records:
        logged.setdefault(r["episode_id"], []).append(r["length"])
    problems, ids = [], [key for key, _ in state["ledger"]]
    if len(set(ids)) != len(ids):
        problems.append(f"{len(ids) - len(set(ids))} ledger entries repeat an episode")
    for key, length in state["ledger"]:
        lengths = logged.get(key, [])
        if len(lengths) != 1:
            problems.append(f"stored episode {key} is logged {len(lengths)} times")
        elif lengths[0] != length:
            problems.append(f"stored episode {key} has {length} steps, its log {lengths[0]}")
    return _check("ledger_logged", problems,
                  f"{len(ids)} stored episodes, each logged once with its length")


def _counters(state: dict, summary: dict | None) -> dict:
    ledger = state.get("ledger", [])
    problems = []
    if state["episodes"] != len(ledger):
        problems.append(f"checkpoint episodes {state['episodes']} != ledger {len(ledger)}")
    if state["env_steps"] != sum(length for _, length in ledger):
        problems.append(f"checkpoint env steps {state['env_steps']} != ledger "
                        f"{sum(length for _, length in ledger)}")
    if summary is not None:
        for key, saved in (("episodes", "episodes"), ("updates", "updates"),
                           ("env_steps_in_finished_episodes", "env_steps")):
            if summary.get(key) != state.get(saved):
                problems.append(f"summary {key} {summary.get(key)} != checkpoint "
                                f"{state.get(saved)}")
    return _check("counters", problems,
                  f"{state['episodes']} episodes, {state['env_steps']} env steps, "
                  f"{state.get('updates', 0)} updates agree")


def _nothing_lost(state: dict, records: list[dict], summary: dict | None) -> dict:
    stored = {key for key, _ in state.get("ledger", [])}
    unstored = sorted(r["episode_id"] for r in records if r["episode_id"] not in stored)
    complete = summary is not None and summary.get("status", "complete") == "complete"
    if complete and unstored:
        return _check("nothing_lost_uncounted", [
            f"the run is complete but {len(unstored)} logged episodes were never stored "
            f"({', '.join(unstored[:3])})"], "")
    detail = ("every logged episode was stored" if not unstored else
              f"{len(unstored)} logged episodes not stored yet (the run did not finish; "
              "--resume stores them)")
    return _check("nothing_lost_uncounted", [], detail)


def _versions_monotone(records: list[dict], run_dir: Path) -> dict:
    """Versions are stamped when an episode starts; a worker steps several households, so an
    episode that started earlier can finish later: compare in order of start."""
    problems = []
    config = run_dir / "config.json"
    run = json.loads(config.read_text())["bootstrap"] if config.exists() else {}
    # config.json nests the budget since it became its own piece; earlier ones held it flat
    households = run.get("budget", run).get("envs_per_worker", 1)

    def started(r: dict) -> tuple:
        if "worker_env_steps" not in r:  # written without the worker's step count
            return (0, r["episode_id"])
        return (r["worker_env_steps"] // households - r["length"], r["episode_id"])

    by_incarnation: dict[tuple, list[dict]] = {}
    for r in records:
        by_incarnation.setdefault((r["worker_id"], r.get("incarnation", 0)), []).append(r)
    for (worker, incarnation), rows in sorted(by_incarnation.items()):
        rows.sort(key=started)
        for key in ("policy_version", "library_version"):
            versions = [r.get(key, 0) for r in rows]
            if versions != sorted(versions):
                problems.append(f"worker {worker} incarnation {incarnation}: {key} goes back")
    history = [run_dir / "library_history.jsonl",
               *sorted(run_dir.glob("library_history-*.jsonl"))]
    versions = [json.loads(line)["library_version"] for path in history if path.exists()
                for line in path.read_text().splitlines() if line.strip()]
    if versions != sorted(versions):
        problems.append("the library history's versions go back")
    return _check("versions_monotone", problems,
                  f"{len(by_incarnation)} worker incarnations, {len(versions)} library "
                  "versions, none going back")


def _cut_short(path: Path) -> bool:
    with open(path, "rb") as stream:
        try:
            return make_reader(stream).get_summary() is None
        except Exception:  # noqa: BLE001 (any reader failure means no intact footer)
            return True
