"""Aggregation of a ``boss report``: score matrices, intervals, the paper's table, orderings.

Each method gets one score matrix per column of the paper's table, rliable's runs × tasks
design: one row per seed, one column per (floorplan, evaluation task) that the column covers
(the tasks of one length, or every task for the average return and the success rate), each
entry that task's mean over its evaluation episodes. Oracle-normalised matrices divide every
entry by the oracle's mean (over its seeds and the floorplan's tasks in the column) on the same
floorplan, as the paper's Table 1 does; a column where that mean is about zero on some
floorplan cannot be normalised and is shown raw, marked. Estimates are IQMs over all entries
with 95 % stratified-bootstrap CIs (seeds resampled within each task, ``boss.stats``), next to
mean ± sd over seeds. Per floorplan, the same over that floorplan's tasks alone.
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
# the orderings checked on the data, never assumed, as (better, worse): the paper's, the
# confound of BOSS-Rand (next skill vs naming), and the oracle above every method
CLAIMS = (("boss", "boss-rand"), ("boss", "boss-rand-llm-names"),
          ("boss-rand-llm-names", "boss-rand"), ("boss", "no-bootstrap"),
          ("boss", "no-bootstrap-matched"),
          ("boss", "saycan"), ("boss", "saycan-p"), ("boss", "saycan-pf"),
          ("saycan-p", "saycan"), ("saycan-pf", "saycan-p"), ("saycan-boss", "saycan-pf"),
          ("boss", "boss-weak"), ("boss", "progprompt"), ("boss", "cic"),
          *(("oracle", m) for m in METHODS if m != "oracle"))


def load_cells(out: Path) -> list[dict]:
    """Every finished cell (its ``eval.json``) of the report in ``out``."""
    cells = []
    for path in sorted((Path(out) / "cells").glob("*/*/seed-*/eval.json")):
        cells.append(json.loads(path.read_text()))
    return cells


def _task_values(report: dict, column: str) -> list[float]:
    """The per-task values of ``column`` in one cell's evaluation, in suite order."""
    rows = report["tasks"]
    if column == "return":
        return [r["mean_return"] for r in rows]
    if column == "success":
        return [r["success_rate"] for r in rows]
    if column.startswith("success-"):  # success rate on tasks of one length
        n = int(column.removeprefix("success-"))
        return [r["success_rate"] for r in rows if r["length"] == n]
    return [r["mean_return"] for r in rows if r["length"] == int(column)]


def _lengths(cells: list[dict]) -> list[str]:
    return sorted({n for c in cells for n in c["by_length"]}, key=int)


def columns_of(cells: list[dict]) -> list[str]:
    return [*_lengths(cells), "return", "success"]


def success_columns_of(cells: list[dict]) -> list[str]:
    """Success by task length, as the paper's real-robot table reports it."""
    return [f"success-{n}" for n in _lengths(cells)]


def score_matrix(cells: list[dict], method: str, column: str,
                 floorplans: list[str] | None = None, seeds: list[int] | None = None
                 ) -> tuple[np.ndarray, list, list]:
    """``[seeds, tasks]`` of ``column`` for ``method``: one column per (floorplan, evaluation
    task) the column covers, over the seeds that have every floorplan (of ``floorplans``, if
    given) and are among ``seeds``, if given; returns (matrix, seeds, task ids
    "FLOORPLAN/k")."""
    by_seed: dict[int, dict[str, list[float]]] = {}
    for c in cells:
        if c["method"] != method or (floorplans is not None and c["floorplan"] not in floorplans):
            continue
        values = _task_values(c, column)
        if values:  # floorplans without tasks of this length do not count
            by_seed.setdefault(c["seed"], {})[c["floorplan"]] = values
    present = sorted({f for row in by_seed.values() for f in row})
    seeds = sorted(s for s, row in by_seed.items()
                   if set(row) == set(present) and (seeds is None or s in seeds))
    tasks = [f"{f}/{k}" for f in present for k in range(len(by_seed[seeds[0]][f]))] \
        if seeds else []
    matrix = np.array([[v for f in present for v in by_seed[s][f]] for s in seeds],
                      dtype=np.float64)
    return matrix.reshape(len(seeds), len(tasks)), seeds, tasks


def _floorplan(task_id: str) -> str:
    return task_id.rsplit("/", 1)[0]


def oracle_reference(cells: list[dict], column: str) -> dict[str, float]:
    """The oracle's mean of ``column`` per floorplan, over its seeds and the tasks."""
    matrix, _, tasks = score_matrix(cells, ORACLE, column)
    if matrix.size == 0:
        return {}
    floorplans = [_floorplan(t) for t in tasks]
    return {f: float(matrix[:, [j for j, g in enumerate(floorplans) if g == f]].mean())
            for f in dict.fromkeys(floorplans)}


def _near_zero(column: str) -> float:
    return NEAR_ZERO["success" if column == "success" else "return"]


def _intervals(cells: list[dict], method: str, columns: list[str], reps: int, seed: int,
               floorplans: list[str] | None = None) -> dict:
    """Raw and oracle-normalised intervals of ``method`` per column (over ``floorplans``),
    every column over the same runs: the seeds that have all the floorplans (a column of a
    task length that only some floorplans have would otherwise use more)."""
    out = {"raw": {}, "normalised": {}, "seeds": [], "tasks": 0}
    runs = score_matrix(cells, method, "return", floorplans)[1]
    for column in columns:
        matrix, seeds, tasks = score_matrix(cells, method, column, floorplans, runs)
        if matrix.size == 0:
            continue
        if column in ("return", "success"):
            out["seeds"], out["tasks"] = seeds, len(tasks)
        out["raw"][column] = interval_estimate(matrix, reps=reps, seed=seed).to_json()
        if column.startswith("success-"):  # raw only: the paper normalises returns
            continue
        reference = oracle_reference(cells, column)
        where = [_floorplan(t) for t in tasks]
        if reference and all(f in reference for f in where):
            scale = np.array([reference[f] for f in where])
            if (scale >= _near_zero(column)).all():
                out["normalised"][column] = {
                    **interval_estimate(matrix / scale, reps=reps, seed=seed).to_json(),
                    "normalised": True}
            else:
                out["normalised"][column] = {**out["raw"][column], "normalised": False}
    return out


def aggregate(cells: list[dict], reps: int = 2000, seed: int = 0) -> dict:
    """Intervals per method and column, raw and oracle-normalised, over every floorplan and
    per floorplan; failure analysis of the planners; the orderings."""
    present = [m for m in METHODS if any(c["method"] == m for c in cells)]
    columns = columns_of(cells)
    floorplans = sorted({c["floorplan"] for c in cells})
    methods = {}
    for method in present:
        both = _intervals(cells, method, [*columns, *success_columns_of(cells)], reps, seed)
        entry = {"title": METHODS[method].title, "recipe": METHODS[method].recipe,
                 "raw": both["raw"], "normalised": both["normalised"],
                 "seeds": both["seeds"], "tasks": both["tasks"],
                 "floorplans": sorted({c["floorplan"] for c in cells if c["method"] == method})}
        entry["by_floorplan"] = {}
        for floorplan in floorplans:
            one = _intervals(cells, method, ["return", "success"], reps, seed, [floorplan])
            if one["raw"]:
                entry["by_floorplan"][floorplan] = one
        entry["planner"] = _failures(cells, method)
        entry["training"] = _training(cells, method)
        methods[method] = entry
    return {"columns": columns, "success_columns": success_columns_of(cells),
            "floorplans": floorplans, "methods": methods, "orderings": orderings(methods),
            "orderings_by_floorplan": {
                f: orderings({m: e["by_floorplan"][f] for m, e in methods.items()
                              if f in e["by_floorplan"]}) for f in floorplans},
            "reps": reps, "ci": 0.95,
            "estimator": "IQM over seeds x (floorplan, task) entries, stratified bootstrap "
                         "over seeds within each task (percentile)",
            "interval_over": interval_text({"methods": methods, "floorplans": floorplans})}


def interval_text(results: dict) -> str:
    """What every interval of ``results`` is over, in words (for tables and the README)."""
    seeds = sorted({len(e["seeds"]) for e in results["methods"].values()})
    tasks = sorted({e["tasks"] for e in results["methods"].values()})
    floorplans = results["floorplans"]
    return (f"IQM over {'/'.join(map(str, seeds))} seeds x {'/'.join(map(str, tasks))} "
            f"tasks ({len(floorplans)} floorplan{'s' if len(floorplans) != 1 else ''}: "
            f"{', '.join(floorplans)}; each entry one task's mean over its episodes), "
            "95 % CI by stratified bootstrap over seeds within each task")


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
    for key in ("updates", "env_steps", "episodes", "seconds", "library_size",
                "env_steps_per_s"):
        values = [r[key] for r in runs if r.get(key) is not None]
        out[f"{key}_mean"] = round(float(np.mean(values)), 1) if values else None
    logs = [r["practice"] for r in runs if r.get("practice")]
    if logs:  # what the episode logs say, mean over runs
        reached = [p["chains_reached"] / p["episodes"] for p in logs if p["episodes"]]
        completed = [p["chains_completed"] / p["chains_reached"] for p in logs
                     if p["chains_reached"]]
        out["practice"] = {
            "episodes": _mean_or_none([p["episodes"] for p in logs]),
            "chains_reached_share": _mean_or_none(reached),
            "chains_completed_share": _mean_or_none(completed),
            "first_skill_feasible_mass": _mean_or_none(
                [p["first_skill_feasible_mass_mean"] for p in logs
                 if p["first_skill_feasible_mass_mean"] is not None]),
            "return_mean": _mean_or_none([p["return_mean"] for p in logs
                                          if p["return_mean"] is not None]),
            "skills_added": _mean_or_none([p["skills_added"] for p in logs])}
    verdicts = [r["verify"]["ok"] for r in runs if r.get("verify")]
    if verdicts:
        out["verify_passed"] = f"{sum(verdicts)}/{len(verdicts)}"
    return out


def _mean_or_none(values: list) -> float | None:
    return round(float(np.mean(values)), 4) if values else None


def practice_table(results: dict) -> str:
    """What the bootstrapping runs' episode logs say, mean over each method's runs."""
    rows = [(e["title"], e["training"]) for e in results["methods"].values()
            if (e.get("training") or {}).get("practice")]
    if not rows:
        return ""
    pct = lambda v: "–" if v is None else f"{100 * v:.0f} %"  # noqa: E731
    num = lambda v, d=1: "–" if v is None else f"{v:.{d}f}"  # noqa: E731
    lines = ["| Method | episodes | first skill succeeded (a second chosen) | of those, chain "
             "completed | first-skill mass on feasible skills | practice return | skills added "
             "| library at the end | env steps/s | runs passing verify |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for title, t in rows:
        p = t["practice"]
        lines.append(f"| {title} | {num(p['episodes'], 0)} | {pct(p['chains_reached_share'])} | "
                     f"{pct(p['chains_completed_share'])} | "
                     f"{num(p['first_skill_feasible_mass'], 3)} | {num(p['return_mean'], 2)} | "
                     f"{num(p['skills_added'])} | {num(t['library_size_mean'])} | "
                     f"{num(t['env_steps_per_s_mean'])} | {t.get('verify_passed', '–')} |")
    return "\n".join(lines)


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


def floorplan_table(results: dict, kind: str = "raw",
                    columns: tuple[str, ...] = ("return", "success")) -> str:
    """One row per method, one column per floorplan and measure: IQM [95 % CI] over the
    seeds x that floorplan's tasks."""
    floorplans = results.get("floorplans", [])
    header = [f"{f} {_label(c).lower()}" for f in floorplans for c in columns]
    lines = ["| Method | " + " | ".join(header) + " |", "|" + "---|" * (len(header) + 1)]
    for entry in results["methods"].values():
        cells = []
        for f in floorplans:
            for c in columns:
                d = entry.get("by_floorplan", {}).get(f, {}).get(kind, {}).get(c)
                cells.append("–" if d is None else
                             f"{d['estimate']:.2f} [{d['low']:.2f}, {d['high']:.2f}]"
                             + (" †" if kind == "normalised" and not d.get("normalised", True)
                                else ""))
        lines.append(f"| {entry['title']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def orderings_by_floorplan_text(results: dict) -> str:
    """Each ordering's verdict on every floorplan alone, and whether it holds on all."""
    per = results.get("orderings_by_floorplan", {})
    if len(per) < 2:
        return ""
    lines = []
    for row in results["orderings"]:
        parts = []
        for column in ("return", "success"):
            verdicts = {f: next((r.get(column) for r in rows if r["claim"] == row["claim"]),
                                None) for f, rows in per.items()}
            held = sum(v == "holds" for v in verdicts.values())
            parts.append(f"{column} holds on {held}/{len(verdicts)} ("
                         + ", ".join(f"{f}: {v or '–'}" for f, v in verdicts.items()) + ")")
        lines.append(f"- {row['claim']}: " + "; ".join(parts))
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
    parts.append(f"Intervals: {results.get('interval_over') or interval_text(results)}.")
    parts += ["### Oracle-normalised (IQM [95 % CI])", table(results, "normalised"),
              "† the oracle's return is about 0 here: raw values, not normalised.",
              "### Raw: return = primitives completed in order (IQM [95 % CI])",
              table(results, "raw"),
              "### Raw, mean ± sd over seeds (as the paper prints)", table(results, "raw", "mean"),
              "### Success rate by task length (the paper's real-robot table; IQM [95 % CI], "
              "then mean ± sd)",
              table(results, "raw", columns=results.get("success_columns", [])),
              table(results, "raw", "mean", columns=results.get("success_columns", [])),
              "### Per floorplan (raw; IQM [95 % CI] over the seeds x that floorplan's tasks)",
              floorplan_table(results, "raw"),
              "### The orderings (average return and success, raw)",
              orderings_text(results) or "(no pair of compared methods present)"]
    by_floorplan = orderings_by_floorplan_text(results)
    if by_floorplan:
        parts += ["### The orderings on each floorplan alone", by_floorplan]
    practice = practice_table(results)
    if practice:
        parts += ["### What the practice runs' episode logs say (mean over runs)", practice]
    failures = failures_table(results)
    if failures:
        parts += ["### SayCan family: why episodes failed (cause: the first decision that did "
                  "not advance the task)", failures]
    return "\n\n".join(parts) + "\n"


def aggregate_report(out: Path, reps: int = 2000, logs: bool = True) -> dict:
    """Aggregate the finished cells of the report in ``out``; writes results.json's content
    (returned), table.md and the plots (``logs=False``: only those the results alone draw)."""
    from boss.app.plots import write_plots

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
    results["plots"] = [str(Path(p).relative_to(out)) for p in
                        write_plots(out, cells, results, logs=logs)]
    return results
