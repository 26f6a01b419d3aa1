"""Pages the docs site builds from files (run by mkdocs-gen-files at every build): the home page
(the README), one page per results folder under docs/results (what it holds, its protocol and
commands, its tables and plots, its files) and the CLI reference from the commands'
settings."""

from __future__ import annotations

import json
from pathlib import Path

import mkdocs_gen_files

from boss.app.cli_reference import reference_markdown

DOCS = Path(__file__).resolve().parent
RESULTS = DOCS / "results"


def home_page() -> str:
    """The README, its links made relative to the site (the README links into docs/)."""
    return (DOCS.parent / "README.md").read_text().replace("](docs/", "](")


def _json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {}


def _what(folder: Path) -> str:
    for name in ("plan.json", "commands.json"):
        what = _json(folder / name).get("what")
        if what:
            return str(what)
    for path in sorted(folder.glob("*.json")):
        what = _json(path).get("what")
        if what:
            return str(what)
    if (folder / "results.json").is_file():
        return "a `boss report`: methods × layouts × seeds, evaluated zero-shot"
    return "measurements (one JSON file each, with the command that made it)"


def _report_protocol(plan: dict, scene: str) -> list[str]:
    commits = sorted({i["commit"][:7] for i in plan.get("invocations", [])})
    llm = plan.get("llm", {})
    lines = [
        "| setting | value |", "|---|---|",
        f"| methods | {', '.join(plan.get('methods', []))} |",
        f"| layouts | {', '.join(plan.get('floorplans', []))} |",
        f"| seeds | {', '.join(map(str, plan.get('seeds', [])))} |",
        f"| practice steps per run | {plan.get('num_env_steps')} |",
        f"| rollout workers | {plan.get('num_workers')} |",
        f"| episodes per task | {plan.get('episodes_per_task')} |",
        f"| LLM | {llm.get('model')} |",
        f"| pretrained checkpoint | update {plan.get('checkpoint_updates')}, sha256 "
        f"`{str(plan.get('checkpoint_sha256', ''))[:12]}` |",
        f"| dataset content | sha256 `{str(plan.get('dataset_sha256', ''))[:12]}` |",
        f"| code | {', '.join(f'`{c}`' for c in commits) or 'not recorded'} |", ""]
    command = (f"boss report {scene} --checkpoint CHECKPOINT --out DIR "
               f"--methods {','.join(plan.get('methods', []))} "
               f"--floorplans {','.join(plan.get('floorplans', []))} "
               f"--seeds {','.join(map(str, plan.get('seeds', [])))} "
               f"--num-env-steps {plan.get('num_env_steps')} "
               f"--episodes-per-task {plan.get('episodes_per_task')}")
    return lines + ["The command these settings amount to (CHECKPOINT: the one whose sha256 is "
                    "above; `boss report publish DIR` then copies the small files here):", "",
                    "```bash", command, "```", ""]


def _commands(folder: Path) -> list[str]:
    found = []
    for path in sorted(folder.glob("*.json")):
        data = _json(path)
        commands = data.get("commands") or ({path.name: data["command"]}
                                            if isinstance(data.get("command"), str) else {})
        if isinstance(commands, list):
            commands = {path.name: " && ".join(commands)}
        for name, command in commands.items():
            found.append(f"- `{name}`: `{command}`")
    return (["## Commands", "", *found, ""]) if found else []


def folder_page(folder: Path) -> str:
    name = folder.name
    parts = [f"# {name}", "", _what(folder) + ".", ""]
    plan = _json(folder / "plan.json")
    if (folder / "results.json").is_file():
        scene = "jaco" if any(f.startswith("jaco") for f in plan.get("floorplans", [])) \
            else "household"
        parts += ["## Protocol", "", *_report_protocol(plan, scene)]
    parts += _commands(folder)
    if (folder / "NOTES.md").is_file():  # how it was run: commands, stages, what is left
        notes = (folder / "NOTES.md").read_text().split("\n", 1)[1]  # without its title
        parts += ["## How it was run", "", notes.replace("\n## ", "\n### "), ""]
    if (folder / "table.md").is_file():
        # the tables `boss report` wrote from the cells (tests/test_readme_results.py
        # rebuilds them from the cells and compares)
        parts += ["## Tables", "", (folder / "table.md").read_text(), ""]
    plots = sorted((folder / "plots").glob("*.png")) if (folder / "plots").is_dir() else []
    if plots:
        parts += ["## Plots", ""] + [f"![{p.stem}](plots/{p.name})" for p in plots] + [""]
    files = sorted(p for p in folder.glob("*") if p.is_file() and p.suffix == ".json")
    if files:
        parts += ["## Files", ""] + [f"- [{p.name}]({p.name})" for p in files]
        cells = folder / "cells"
        if cells.is_dir():
            count = sum(1 for _ in cells.rglob("eval.json"))
            parts.append(f"- `cells/`: {count} per-cell evaluations (`eval.json`, with the "
                         "training summary and the episode-log statistics)")
        parts.append("")
    return "\n".join(parts)


def index_page(folders: list[Path]) -> str:
    parts = ["# Results", "",
             "Every number the docs quote comes from a folder here; each page shows what the "
             "folder holds, how it was made and its tables, built from its files. Folders "
             "named `*-validation`, `*-val-*` and `household-network` hold the validation "
             "layouts' evidence, where settings are chosen; no reported table holds a "
             "validation layout.", "", "| folder | what |", "|---|---|"]
    parts += [f"| [{f.name}]({f.name}/index.md) | {_what(f)} |" for f in folders]
    return "\n".join(parts) + "\n"


def main() -> None:
    folders = sorted(p for p in RESULTS.iterdir() if p.is_dir())
    for folder in folders:
        with mkdocs_gen_files.open(f"results/{folder.name}/index.md", "w") as page:
            page.write(folder_page(folder))
    with mkdocs_gen_files.open("results/index.md", "w") as page:
        page.write(index_page(folders))
    with mkdocs_gen_files.open("index.md", "w") as page:
        page.write(home_page())
    with mkdocs_gen_files.open("reference/cli.md", "w") as page:
        page.write(reference_markdown())


main()
