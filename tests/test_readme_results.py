"""Every results table the README and the docs pages quote is rebuilt from the committed
files under docs/results/ (per-cell evaluations, plan) and must match, as must each folder's
table.md: no number in a quoted table is typed by hand.

A quoted table is marked by a comment line naming its folder and kind, e.g.
``<!-- results: docs/results/quickstart raw -->``, followed by the table (or bullet list)."""

import json
import re
from pathlib import Path

import pytest

from boss.app.results import (
    aggregate,
    failures_table,
    floorplan_table,
    load_cells,
    orderings_by_floorplan_text,
    orderings_text,
    practice_table,
    report_markdown,
    table,
)

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]  # the README and the site's pages
RESULTS = ROOT / "docs" / "results"
MARKER = re.compile(r"^<!-- results: (\S+) (\S+) -->$")

RENDER = {
    "raw": lambda r: table(r, "raw"),
    "normalised": lambda r: table(r, "normalised"),
    "mean": lambda r: table(r, "raw", "mean"),
    "success": lambda r: table(r, "raw", columns=r["success_columns"]),
    "success-mean": lambda r: table(r, "raw", "mean", columns=r["success_columns"]),
    "floorplans": lambda r: floorplan_table(r, "raw"),
    "orderings": orderings_text,
    "orderings-by-floorplan": orderings_by_floorplan_text,
    "failures": failures_table,
    "practice": practice_table,
    "interval": lambda r: r["interval_over"],
}


def quoted_tables() -> list[tuple[str, str, str]]:
    """(folder, kind, the quoted text) for every marker in the README and the docs pages."""
    return [q for page in PAGES for q in _quoted_in(page)]


def _quoted_in(page: Path) -> list[tuple[str, str, str]]:
    lines = page.read_text().splitlines()
    quoted = []
    for i, line in enumerate(lines):
        match = MARKER.match(line.strip())
        if not match:
            continue
        block = []
        for following in lines[i + 1:]:
            if not following.strip():
                break
            block.append(following)
        quoted.append((match.group(1), match.group(2), "\n".join(block)))
    return quoted


_AGGREGATED: dict[str, dict] = {}


def rebuilt(folder: str) -> dict:
    if folder not in _AGGREGATED:
        path = ROOT / folder
        committed = json.loads((path / "results.json").read_text())
        _AGGREGATED[folder] = aggregate(load_cells(path), reps=committed["reps"])
    return _AGGREGATED[folder]


def test_the_readme_quotes_tables_of_committed_results():
    assert _quoted_in(README), "the README marks no results table"
    quoted = quoted_tables()
    for folder, kind, text in quoted:
        assert kind in RENDER, f"unknown table kind {kind!r} for {folder}"
        assert (ROOT / folder / "plan.json").is_file(), f"{folder} has no plan.json"
        assert text.strip(), f"the marker for {folder} {kind} is followed by nothing"


@pytest.mark.parametrize("folder,kind,text", quoted_tables(),
                         ids=[f"{f.split('/')[-1]}-{k}-{i}"
                              for i, (f, k, _) in enumerate(quoted_tables())])
def test_each_quoted_table_is_rebuilt_from_the_cells(folder, kind, text):
    results = rebuilt(folder)
    assert RENDER[kind](results).strip() == text.strip(), \
        f"README's {kind} table of {folder} differs from what its cells give"


def test_no_quoted_table_holds_a_validation_layout():
    """Settings are chosen on the validation layouts (the household's val-0, the kitchen's
    jaco-val); a table the README reports never holds one."""
    from boss.envs.household.floorplan import VALIDATION_IDS
    from boss.envs.jaco.spec import VALIDATION_LAYOUT

    validation = {*VALIDATION_IDS, VALIDATION_LAYOUT}
    for folder in sorted({f for f, _, _ in quoted_tables()}):
        floorplans = set(json.loads((ROOT / folder / "results.json").read_text())["floorplans"])
        assert not floorplans & validation, f"{folder} reports {floorplans & validation}"


@pytest.mark.parametrize("folder", sorted({f for f, _, _ in quoted_tables()}))
def test_each_results_folder_is_complete_and_its_table_md_rebuilt(folder):
    path = ROOT / folder
    plan = json.loads((path / "plan.json").read_text())
    results = rebuilt(folder)
    assert (path / "table.md").read_text() == report_markdown(results, plan)
    if "legacy" in plan:  # a report from before plans recorded hashes: it says so, and what
        assert plan["legacy"] and plan.get("commits")  # it lacks; its tables still rebuild
        return
    # what the plan must say for anyone to check the run
    for key in ("checkpoint_sha256", "checkpoint_config", "dataset_sha256", "method_settings",
                "num_env_steps", "episodes_per_task", "llm", "invocations"):
        assert key in plan, f"{folder}/plan.json lacks {key}"
    assert all({"commit", "clean"} <= set(i) for i in plan["invocations"])
    for cell in load_cells(path):
        training = cell["training"]
        if training["kind"] == "bootstrap":
            assert training["verify"]["ok"], f"{cell['method']} seed {cell['seed']}: verify"
            assert training["practice"]["episodes"] == training["episodes"]
        assert "code" in cell and cell["code"]["commit"]


def test_every_results_folder_is_small_and_holds_no_checkpoint_or_log():
    for path in RESULTS.rglob("*"):
        if path.is_file():
            assert path.suffix in (".json", ".md", ".png"), path
            assert path.stat().st_size < 1_000_000, path


def write_quoted_tables() -> list[str]:
    """Replace every quoted block in the README and the docs pages by what its folder's cells
    give now (after a `boss report publish`); returns the markers whose block changed. The
    prose around them is for a person to rewrite."""
    return [m for page in PAGES for m in _write_quoted_in(page)]


def _write_quoted_in(page: Path) -> list[str]:
    lines = page.read_text().splitlines()
    out, changed, i = [], [], 0
    while i < len(lines):
        out.append(lines[i])
        match = MARKER.match(lines[i].strip())
        i += 1
        if not match:
            continue
        end = i
        while end < len(lines) and lines[end].strip():
            end += 1
        fresh = RENDER[match.group(2)](rebuilt(match.group(1))).strip().splitlines()
        if fresh != lines[i:end]:
            changed.append(lines[i - 1].strip())
        out.extend(fresh)
        i = end
    page.write_text("\n".join(out) + "\n")
    return changed


if __name__ == "__main__":  # python tests/test_readme_results.py: refresh the quoted blocks
    for marker in write_quoted_tables():
        print("rewrote", marker)


# a number in prose that names where it comes from: 194.6<!-- v: FILE KEY.PATH --> (a key
# may hold spaces: a skill's name)
VALUE = re.compile(r"(-?[\d,]*\.?\d+)<!-- v: (\S+) ([^>]+?) -->")


def marked_values() -> list[tuple[str, str, str, str]]:
    """(page, the number as written, file, key path) for every marked number in the pages."""
    return [(page.name, *m.groups()) for page in PAGES for m in VALUE.finditer(page.read_text())]


def test_every_value_marker_is_read():
    """A marker the pattern cannot read (no number before it, a malformed key) would leave
    its number unchecked."""
    for page in PAGES:
        text = page.read_text()
        assert text.count("<!-- v:") == len(VALUE.findall(text)), (
            f"{page.name}: a '<!-- v:' marker that is not NUMBER<!-- v: FILE KEY -->")


def test_every_marked_number_in_prose_is_the_one_its_file_holds():
    marked = marked_values()
    assert marked, "no page marks a number with the file it comes from"
    for page, written, file, key in marked:
        value = json.loads((ROOT / file).read_text())
        for part in key.split("."):
            assert isinstance(value, dict) and part in value, f"{page}: {file} has no {key}"
            value = value[part]
        digits = written.replace(",", "")
        decimals = len(digits.split(".")[1]) if "." in digits else 0
        assert f"{float(value):,.{decimals}f}".replace(",", "") == digits, \
            f"{page}: {written} where {file} {key} is {value}"
