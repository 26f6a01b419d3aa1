"""Aggregation of a ``boss report``: score matrices, intervals, the paper's table, orderings.

Each method gets one ``[seeds, floorplans]`` matrix per column of the paper's table: the
return on tasks of each length, the average return and the success rate. Oracle-normalised
matrices divide every entry by the oracle's mean (over its seeds) on the same floorplan and
column, as the paper's Table 1 does; a column where the oracle's mean is about zero on some
floorplan cannot be normalised and is shown raw, marked. Estimates are IQMs with 95 %
stratified-bootstrap CIs (``boss.stats``), next to mean ± sd.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from boss.methods import METHODS
from boss.stats import Interval, interval_estimate, separated

ORACLE = "oracle"
# an oracle mean below this (primitives completed, or success rate) normalises nothing
NEAR_ZERO = {"return": 0.05, "success": 0.02}
# the paper's orderings, as (better, worse): checked on the data, never assumed
CLAIMS = (("boss", "boss-rand"), ("boss", "no-bootstrap"), ("boss", "no-bootstrap-matched"),
          ("boss", "saycan"), ("boss", "saycan-p"), ("boss", "saycan-pf"),
          ("saycan-p", "saycan"), ("saycan-pf", "saycan-p"), ("saycan-boss", "saycan-pf"),
          ("boss", "boss-weak"), ("oracle", "boss"), ("boss", "progprompt"))


def load_cells(out: Path) -> list[dict]:
    """Every finished cell (its ``eval.json``) of the report in ``out``."""
    cells = []
    for path in sorted((Path(out) / "cells").glob("*/*/seed-*/eval.json")):
        cells.append(json.loads(path.read_text()))
    return cells


def _column_value(report: dict, column: str) -> float | None:
    if column == "return":
        return report["mean_return"]
    if column == "success":
        return report["success_rate"]
    if column.startswith("success-"):  # success rate on tasks of one length
        row = report["by_length"].get(column.removeprefix("success-"))
        return None if row is None else row.get("success_rate")
    row = report["by_length"].get(column)
    return None if row is None else row["mean_return"]


def _lengths(cells: list[dict]) -> list[str]:
    return sorted({n for c in cells for n in c["by_length"]}, key=int)


def columns_of(cells: list[dict]) -> list[str]:
    return [*_lengths(cells), "return", "success"]


def success_columns_of(cells: list[dict]) -> list[str]:
    """Success by task length, as the paper's real-robot table reports it."""
    return [f"success-{n}" for n in _lengths(cells)]


def score_matrix(cells: list[dict], method: str, column: str) -> tuple[np.ndarray, list, list]:
    """``[seeds, floorplans]`` of ``column`` for ``method``, over the seeds that have every
    floorplan; returns (matrix, seeds, floorplans)."""
    by_seed: dict[int, dict[str, float]] = {}
    for c in cells:
        value = _column_value(c, column) if c["method"] == method else None
        if value is not None:
            by_seed.setdefault(c["seed"], {})[c["floorplan"]] = value
    # floorplans without tasks of this length do not count (unseen-1 has no length 8)
    floorplans = sorted({f for row in by_seed.values() for f in row})
    seeds = sorted(s for s, row in by_seed.items() if set(row) == set(floorplans))
    matrix = np.array([[by_seed[s][f] for f in floorplans] for s in seeds], dtype=np.float64)
    return matrix.reshape(len(seeds), len(floorplans)), seeds, floorplans


def oracle_reference(cells: list[dict], column: str) -> dict[str, float]:
    """The oracle's mean of ``column`` per floorplan, over its seeds."""
    matrix, _, floorplans = score_matrix(cells, ORACLE, column)
    if matrix.size == 0:
        return {}
    return {f: float(matrix[:, j].mean()) for j, f in enumerate(floorplans)}


def _near_zero(column: str) -> float:
    return NEAR_ZERO["success" if column == "success" else "return"]


def aggregate(cells: list[dict], reps: int = 2000, seed: int = 0) -> dict:
    """Intervals per method and column, raw and oracle-normalised; failure analysis of the
    planners; the paper's orderings."""
    present = [m for m in METHODS if any(c["method"] == m for c in cells)]
    columns = columns_of(cells)
    methods = {}
    for method in present:
        entry = {"title": METHODS[method].title, "recipe": METHODS[method].recipe,
                 "raw": {}, "normalised": {}}
        for column in columns:
            matrix, seeds, floorplans = score_matrix(cells, method, column)
            if matrix.size == 0:
                continue
            entry["seeds"], entry["floorplans"] = seeds, floorplans
            entry["raw"][column] = interval_estimate(matrix, reps=reps, seed=seed).to_json()
            reference = oracle_reference(cells, column)
            if reference and all(f in reference for f in floorplans):
                scale = np.array([reference[f] for f in floorplans])
                if (scale >= _near_zero(column)).all():
                    entry["normalised"][column] = {
                        **interval_estimate(matrix / scale, reps=reps, seed=seed).to_json(),
                        "normalised": True}
                else:
                    entry["normalised"][column] = {**entry["raw"][column], "normalised": False}
        for column in success_columns_of(cells):  # raw only: the paper normalises returns
            matrix, _, _ = score_matrix(cells, method, column)
            if matrix.size:
                entry["raw"][column] = interval_estimate(matrix, reps=reps, seed=seed).to_json()
        entry["planner"] = _failures(cells, method)
        entry["training"] = _training(cells, method)
        methods[method] = entry
    return {"columns": columns, "success_columns": success_columns_of(cells),
            "methods": methods, "orderings": orderings(methods),
            "reps": reps, "ci": 0.95, "estimator": "IQM, stratified bootstrap (percentile)"}


def _failures(cells: list[dict], method: str) -> dict | None:
    mine = [c["planner"] for c in cells if c["method"] == method
            and c.get("planner", {}).get("name", "none") != "none"]
    if not mine:
        return None
    total = {k: sum(p[k] for p in mine) for k in ("plans", "llm_calls", "fallbacks", "failures",
                                                 "planning_failures", "execution_failures")}
    failures = total["failures"]
    total["planning_failure_rate"] = (round(total["planning_failures"] / failures, 4)
                                      if failures else None)
    total["execution_failure_rate"] = (round(total["execution_failures"] / failures, 4)
                                       if failures else None)
    return total


def _training(cells: list[dict], method: str) -> dict | None:
    runs = [c.get("training", {}) for c in cells if c["method"] == method]
    runs = [r for r in runs if r.get("kind") in ("bootstrap", "offline-matched")]
    if not runs:
        return None
    out = {"runs": len(runs)}
    for key in ("updates", "env_steps", "episodes", "seconds", "library_size"):
        values = [r[key] for r in runs if r.get(key) is not None]
        out[f"{key}_mean"] = round(float(np.mean(values)), 1) if values else None
    return out


def orderings(methods: dict) -> list[dict]:
    """Each of the paper's orderings on average return and success: ``holds`` (CIs
    separated), ``higher, CIs overlap``, ``lower, CIs overlap``, ``reversed`` (separated the
    other way), or undecided when a method has fewer than 2 seeds."""
    out = []
    for better, worse in CLAIMS:
        if better not in methods or worse not in methods:
            continue
        row = {"claim": f"{METHODS[better].title} > {METHODS[worse].title}",
               "better": better, "worse": worse}
        for column in ("return", "success"):
            a = methods[better]["raw"].get(column)
            b = methods[worse]["raw"].get(column)
            if a is None or b is None:
                continue
            row[column] = verdict(_interval(a), _interval(b))
        out.append(row)
    return out


def _interval(d: dict) -> Interval:
    return Interval(d["estimate"], d["low"], d["high"], d["mean"], d["sd"], d["runs"])


def verdict(a: Interval, b: Interval) -> str:
    if min(a.runs, b.runs) < 2:  # one run's bootstrap interval is a point: nothing to test
        return "undecided (fewer than 2 seeds)"
    if separated(a, b):
        return "holds"
    if separated(b, a):
        return "reversed"
    if a.estimate > b.estimate:
        return "higher, CIs overlap"
    if a.estimate < b.estimate:
        return "lower, CIs overlap"
    return "equal"


# --- tables ------------------------------------------------------------------------------------


def _label(column: str) -> str:
    if column.startswith("success-"):
        return f"Success len {column.removeprefix('success-')}"
    return {"return": "Return", "success": "Success"}.get(column, f"Len {column}")


def table(results: dict, kind: str = "normalised", style: str = "iqm",
          columns: list[str] | None = None) -> str:
    """A markdown table in the paper's layout: one row per method, returns by task length,
    then average return and success (or ``columns``). ``kind``: normalised or raw; ``style``:
    iqm (with CI) or mean (± sd). Normalised entries the oracle could not normalise carry a
    dagger."""
    columns = results["columns"] if columns is None else columns
    header = "| Method | " + " | ".join(_label(c) for c in columns) + " |"
    lines = [header, "|" + "---|" * (len(columns) + 1)]
    for entry in results["methods"].values():
        cells = []
        for column in columns:
            d = entry[kind].get(column)
            if d is None:
                cells.append("–")
                continue
            if style == "iqm":
                text = f"{d['estimate']:.2f} [{d['low']:.2f}, {d['high']:.2f}]"
            else:
                text = f"{d['mean']:.2f} ± {d['sd']:.2f}"
            if kind == "normalised" and not d.get("normalised", True):
                text += " †"
            cells.append(text)
        lines.append(f"| {entry['title']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def orderings_text(results: dict) -> str:
    lines = []
    for row in results["orderings"]:
        parts = [f"{column}: {row[column]}" for column in ("return", "success") if column in row]
        lines.append(f"- {row['claim']}: " + "; ".join(parts))
    return "\n".join(lines)


def failures_table(results: dict) -> str:
    rows = [(e["title"], e["planner"]) for e in results["methods"].values() if e["planner"]]
    if not rows:
        return ""
    lines = ["| Method | failed episodes | planning failures | execution failures | "
             "uncached LLM calls | fallbacks |", "|---|---|---|---|---|---|"]
    for title, p in rows:
        rate = lambda r: "–" if r is None else f"{100 * r:.1f} %"  # noqa: E731
        lines.append(f"| {title} | {p['failures']} | {rate(p['planning_failure_rate'])} | "
                     f"{rate(p['execution_failure_rate'])} | {p['llm_calls']} | "
                     f"{p['fallbacks']} |")
    return "\n".join(lines)


def report_markdown(results: dict, plan: dict | None = None) -> str:
    """Everything ``table.md`` holds."""
    parts = []
    if plan:
        parts.append(f"Pretrained checkpoint at update {plan.get('checkpoint_updates')}, "
                     f"{plan.get('num_env_steps')} environment steps per bootstrapping run, "
                     f"{plan.get('episodes_per_task')} episodes per task, floorplans "
                     f"{', '.join(plan.get('floorplans', []))}, seeds "
                     f"{', '.join(map(str, plan.get('seeds', [])))}, LLM "
                     f"{plan.get('llm', {}).get('model')}.")
    seeds = {e["title"]: len(e.get("seeds", [])) for e in results["methods"].values()}
    parts.append("Seeds per method: " + ", ".join(f"{t} {n}" for t, n in seeds.items()) + ".")
    parts += ["### Oracle-normalised (IQM [95 % CI])", table(results, "normalised"),
              "† the oracle's return is about 0 here: raw values, not normalised.",
              "### Raw: return = primitives completed in order (IQM [95 % CI])",
              table(results, "raw"),
              "### Raw, mean ± sd over seeds (as the paper prints)", table(results, "raw", "mean"),
              "### Success rate by task length (the paper's real-robot table; IQM [95 % CI], "
              "then mean ± sd)",
              table(results, "raw", columns=results.get("success_columns", [])),
              table(results, "raw", "mean", columns=results.get("success_columns", [])),
              "### The paper's orderings (average return and success, raw)",
              orderings_text(results) or "(no pair of compared methods present)"]
    failures = failures_table(results)
    if failures:
        parts += ["### SayCan family: why episodes failed", failures]
    return "\n\n".join(parts) + "\n"


def aggregate_report(out: Path, reps: int = 2000) -> dict:
    """Aggregate the finished cells of the report in ``out``; writes results.json's content
    (returned), table.md and the plots."""
    from boss.plots import write_plots

    out = Path(out)
    cells = load_cells(out)
    if not cells:
        raise FileNotFoundError(f"{out} has no finished cells (cells/*/*/seed-*/eval.json)")
    plan_path = out / "plan.json"
    plan = json.loads(plan_path.read_text()) if plan_path.exists() else None
    results = aggregate(cells, reps=reps)
    results["plan"] = plan
    results["cells"] = len(cells)
    (out / "table.md").write_text(report_markdown(results, plan))
    results["plots"] = [str(p) for p in write_plots(out, cells, results)]
    return results
