"""``boss report``: every method × floorplan × seed, trained and evaluated, then aggregated.

One cell is one method on one floorplan with one seed, in its own folder
``OUT/cells/METHOD/FLOORPLAN/seed-S/``: ``train/`` (a `boss bootstrap` run or the matched
offline run, when the method trains), ``eval.json`` (the zero-shot evaluation, written last and
atomically) and ``plans.jsonl`` (a planner's decisions). A cell with ``eval.json`` is done and
skipped, a training run with its ``summary.json`` is reused, a bootstrapping run an interrupted
report left is resumed from its checkpoint and logs (``--resume-auto``), anything else is
removed and redone, so the same command resumes a report. ``plan.json``
records what the report was asked for (budgets, pretrained checkpoint, LLM, git commit); a
rerun with other budgets is refused. Cells run seed by seed, so an interrupted report has
complete seeds to aggregate (``--aggregate-only``).

Aggregation (``boss.app.results``) writes ``results.json``, ``table.md`` and ``plots/``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from boss.app.flags import Layouts, Methods, Seeds
from boss.config import ImitateRows, LLMConfig, PracticeBudget, PretrainConfig, flat_asdict
from boss.envs.scene import get_scene, prompt_fingerprint, scene_of
from boss.methods import DEFAULT_METHODS, Method, resolve_methods
from boss.pretrained import dataset_for, file_sha256

# what a resumed report must share with the one that started it (the checkpoint and dataset by
# content, so a report continues from another checkout or machine)
PLAN_MUST_MATCH = ("checkpoint_sha256", "dataset_sha256", "num_env_steps", "warmup_episodes",
                   "learner_mode", "episodes_per_task", "num_workers", "envs_per_worker", "llm",
                   "prompts_sha256")
# a training run's summary as its cell records it (LLM counters: `proposals`, failures)
TRAINING_KEYS = ("updates", "env_steps", "episodes", "seconds", "library_size",
                 "env_steps_per_s", "updates_this_run", "updates_per_s_learner",
                 "llm_ms_per_episode", "llm_failures", "proposals", "worker_restarts",
                 "learner_restarts")
# plans written before content hashes existed are matched by path
PLAN_MATCHED_BY_PATH = {"checkpoint_sha256": "checkpoint", "dataset_sha256": "dataset"}
# what plans written before a setting existed did
PLANNED_BEFORE_SETTING = {"learner_mode": "sync"}
LLM_PLANNED_BEFORE_SETTING = {"sample_vocab_frequent": -1}


@dataclass(frozen=True)
class ReportConfig:
    """A report over methods, floorplans and seeds."""

    out: Path = Path("runs/report")
    """Report directory (plan.json, cells/, results.json, table.md, plots/)."""
    checkpoint: Path | None = None
    """The pretrained checkpoint every method starts from (`boss pretrain`); not needed with
    --aggregate-only."""
    dataset: Path | None = None
    """Offline dataset (default: the one the checkpoint was trained on)."""
    methods: Methods = DEFAULT_METHODS
    """Comma-separated methods (see the README's table); methods they build on are added."""
    floorplans: Layouts = ("unseen-0",)
    """Comma-separated floorplans with tasks: unseen-0 … unseen-3 (reported), val-0 (where
    settings are chosen), or the kitchen's jaco / jaco-val."""
    seeds: Seeds = (0, 1, 2, 3, 4)
    """Comma-separated seeds (training and evaluation)."""
    budget: PracticeBudget = PracticeBudget()
    """Each bootstrapping run's steps, workers, warm-up and learner mode (--num-env-steps,
    --num-workers, ...)."""
    episodes_per_task: int = 10
    """Zero-shot episodes per evaluation task."""
    imitate: ImitateRows | None = None
    """Online rows every bootstrapping cell's policy imitates (default: the scene's; see
    `boss bootstrap --imitate`). Choose it on a validation layout (the kitchen's jaco-val)."""
    advantage_steps: int | None = None
    """Return steps of every bootstrapping cell's actor advantage (default: the scene's; see
    `boss bootstrap --advantage-steps`). Choose it on a validation layout."""
    frame_every: int = 0
    """Render a picture into the episode logs every this many steps (0: none, faster)."""
    aggregate_only: bool = False
    """Train and evaluate nothing; aggregate the cells that are done."""
    bootstrap_reps: int = 2000
    """Bootstrap replicates per confidence interval."""
    json: bool = False
    """Print results.json instead of the tables."""

    def method_list(self) -> list[Method]:
        return resolve_methods(_nonempty(self.methods, "methods"))

    def floorplan_list(self) -> list[str]:
        floorplans = _nonempty(self.floorplans, "floorplans")
        for floorplan in floorplans:
            scene_of(floorplan).task_suite(floorplan)  # raises for a layout without tasks
        return floorplans

    def seed_list(self) -> list[int]:
        return _nonempty(self.seeds, "seeds")

    def validate(self) -> None:
        self.method_list()
        self.floorplan_list()
        self.seed_list()
        self.budget.validate()
        if min(self.episodes_per_task, self.bootstrap_reps) < 1:
            raise ValueError("episodes_per_task and bootstrap_reps must be positive")
        if self.advantage_steps is not None and self.advantage_steps < 1:
            raise ValueError(f"advantage_steps must be at least 1, got {self.advantage_steps}")
        if not self.aggregate_only:
            if self.checkpoint is None:
                raise ValueError("--checkpoint is required (the pretrained policy every "
                                 "method starts from), unless --aggregate-only")
            from boss.checkpoint import check_checkpoint_file  # torch: lazily

            check_checkpoint_file(self.checkpoint)


def _nonempty(items: tuple, what: str) -> list:
    if isinstance(items, str):  # a config built in code with the command line's spelling
        raise TypeError(f"{what} is a tuple, got the string {items!r}")
    if not items:
        raise ValueError(f"{what} is empty")
    return list(items)


def cell_dir(out: Path, method: str, floorplan: str, seed: int) -> Path:
    return Path(out) / "cells" / method / floorplan / f"seed-{seed}"


def run_report(config: ReportConfig, llm: LLMConfig | None = None, progress: bool = True
               ) -> dict:
    """Run every missing cell, then aggregate; returns the results."""
    from boss.app.results import aggregate_report

    llm = llm or LLMConfig()
    config.validate()
    llm.validate()
    out = Path(config.out)
    started = time.perf_counter()
    if config.aggregate_only:
        if not (out / "plan.json").exists():
            raise FileNotFoundError(f"{out} holds no report (plan.json is missing)")
        if "stages" in json.loads((out / "plan.json").read_text()):  # a results folder
            results = reaggregate_published(out, config.bootstrap_reps)
            return {**results, "cells_this_invocation": {
                "run": 0, "skipped": 0, "seconds": round(time.perf_counter() - started, 1)}}
        counts = {"run": 0, "skipped": 0}
    else:
        _write_plan(config, llm)
        counts = _run_cells(config, llm, progress)
    results = aggregate_report(out, reps=config.bootstrap_reps)
    results["cells_this_invocation"] = {**counts,
                                        "seconds": round(time.perf_counter() - started, 1)}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


# --- the plan ----------------------------------------------------------------------------------


def git_state() -> dict:
    """The code a report ran: ``{"commit", "clean"}`` (clean: no tracked file differs from
    the commit; None where git is unavailable)."""
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "clean": None}
    return {"commit": commit, "clean": not dirty}


def method_settings(method: Method, config: ReportConfig, llm: LLMConfig, saved) -> dict:
    """Every setting that shapes ``method``'s cells: its recipe, and the bootstrapping run,
    loop and LLM configurations, the matched control's offline run, or the planner's
    evaluation, as the report passes them (paths and the seed, which vary per cell, left
    out)."""
    from actors.launch import with_scene_defaults
    from boss.config import PretrainConfig, TaskEvalConfig
    from boss.zero_shot import steps_per_primitive_of

    scene = config.floorplan_list()[0]
    settings = {"recipe": asdict(method)}
    if method.training == "bootstrap":
        run, loop, model = method_run_configs(
            method, Path("CHECKPOINT"), Path("RUN"), scene, 0, llm,
            **_bootstrap_budget(config))
        run = with_scene_defaults(run, scene)  # the practice rules as the run resolves them
        settings["run"] = _jsonable({k: v for k, v in flat_asdict(run).items()
                                     if k not in ("checkpoint", "out")})
        settings["loop"] = _jsonable({k: v for k, v in asdict(loop).items()
                                      if k not in ("seed", "floorplan")})
        settings["llm"] = None if method.no_llm else _jsonable(asdict(model))
    elif method.training == "offline-matched":  # as _offline_matched runs it
        settings["offline"] = _jsonable({
            "num_updates": f"the checkpoint's + the same seed's {method.matched_to} run's",
            "seed": "the cell's", "network": asdict(saved.network),
            # practice's settings: offline rows are all imitated, with IQL's one-step advantage
            "iql": {k: v for k, v in asdict(saved.iql).items()
                    if k not in ("imitate", "advantage_steps")},
            **{k: v for k, v in asdict(PretrainConfig(checkpoint_every=10**9)).items()
               if k not in ("num_updates", "seed")}})
    evaluation = TaskEvalConfig(floorplan=scene, episodes_per_task=config.episodes_per_task,
                                planner=method.planner)
    settings["evaluation"] = _jsonable({k: v for k, v in asdict(evaluation).items()
                                        if k not in ("floorplan", "seed", "plan_log",
                                                     "plan_cache", "gif_dir", "oracle")})
    settings["evaluation"]["steps_per_primitive"] = steps_per_primitive_of(evaluation)
    return settings


def check_plan_matches(old: dict, plan: dict, where: Path) -> None:
    """Raise ValueError naming the first setting ``plan`` does not share with ``old``."""
    old, plan = _with_settings_added_since(old), _with_settings_added_since(plan)
    for key in PLAN_MUST_MATCH:
        if key in PLAN_MATCHED_BY_PATH and (key not in old or key not in plan):
            key = PLAN_MATCHED_BY_PATH[key]
        planned = old.get(key, PLANNED_BEFORE_SETTING.get(key))
        asked = plan.get(key, PLANNED_BEFORE_SETTING.get(key))
        if planned != asked:
            if isinstance(planned, dict) and isinstance(asked, dict):  # name what differs
                differ = sorted(k for k in {*planned, *asked} if planned.get(k) != asked.get(k))
                planned = {k: planned.get(k) for k in differ}
                asked = {k: asked.get(k) for k in differ}
            raise ValueError(f"{where} was planned with {key}={planned}, this run asks for "
                             f"{key}={asked}; use another --out")
    # a method run again must be the same method (code that changed a default changes it)
    for name, settings in plan.get("method_settings", {}).items():
        before = old.get("method_settings", {}).get(name)
        if before is not None and before != settings:
            differ = sorted(k for k in {*before, *settings} if before.get(k) != settings.get(k))
            raise ValueError(f"{where} ran {name} with other settings ({', '.join(differ)} "
                             "differ); use another --out")


# bootstrapping run settings added after plans were first written, as those runs behaved
RUN_PLANNED_BEFORE_SETTING = {"transport": "ray", "advantage_steps": 1, "num_learners": 1,
                              "learner_device": "auto"}


def _with_settings_added_since(plan: dict) -> dict:
    """``plan`` with what plans written before a setting existed did."""
    if isinstance(plan.get("llm"), dict):
        plan = {**plan, "llm": {**LLM_PLANNED_BEFORE_SETTING, **plan["llm"]}}
    # before plans resolved it, a bootstrapping method's imitate was null (the scene's
    # default); settings a run gained since take the value that behaved as the run did
    if plan.get("method_settings") and plan.get("floorplans"):
        scene = scene_of(plan["floorplans"][0])
        plan = {**plan, "method_settings": {
            name: {**settings, "run": {
                **RUN_PLANNED_BEFORE_SETTING, **settings["run"],
                "imitate": settings["run"].get("imitate") or scene.imitate}}
            if settings.get("run") else settings
            for name, settings in plan["method_settings"].items()}}
    # before a scene had its own prompts, every scene was prompted as the household
    return {"prompts_sha256": prompt_fingerprint(get_scene("household")), **plan}


def _invocations_of(plan: dict) -> list[dict]:
    """Every invocation a plan records, also from plans that kept only ``commits``."""
    legacy = [{"commit": c.removesuffix("-dirty") if c else None,
               "clean": None if c is None else not c.endswith("-dirty")}
              for c in plan.get("commits", [])]
    return [*legacy, *plan.get("invocations", [])]


def _jsonable(d: dict) -> dict:
    return json.loads(json.dumps(d, default=str))


def _write_plan(config: ReportConfig, llm: LLMConfig) -> dict:
    from boss.checkpoint import load_checkpoint, trained_config
    from boss.data.dataset import dataset_fingerprint

    out = Path(config.out)
    pretrained = load_checkpoint(config.checkpoint)
    saved = trained_config(pretrained, config.checkpoint)
    dataset = dataset_for(saved.dataset, config.dataset).resolve()
    if not (dataset / "manifest.json").is_file():
        raise FileNotFoundError(f"{dataset} holds no dataset (no manifest.json)")
    methods = config.method_list()
    budget = config.budget
    plan = {"checkpoint": str(Path(config.checkpoint).resolve()),
            "checkpoint_sha256": file_sha256(config.checkpoint),
            "checkpoint_updates": int(pretrained["learner"]["step"]),
            "checkpoint_config": pretrained["config"],
            "dataset": str(dataset), "dataset_sha256": dataset_fingerprint(dataset),
            "num_env_steps": budget.num_env_steps,
            "warmup_episodes": budget.warmup_episodes, "learner_mode": budget.learner_mode,
            "episodes_per_task": config.episodes_per_task, "num_workers": budget.num_workers,
            "envs_per_worker": budget.envs_per_worker,
            # every setting but threads and batching shapes BOSS's proposals (the cache and pool
            # too: pooled draws vs a fresh draw per call)
            "llm": {k: v for k, v in asdict(llm).items()
                    if k not in ("n_threads", "parallel_samples")},  # same draws either way
            "prompts_sha256": prompt_fingerprint(scene_of(config.floorplan_list()[0])),
            "methods": [m.name for m in methods],
            "method_settings": {m.name: method_settings(m, config, llm, saved)
                                for m in methods},
            "floorplans": config.floorplan_list(), "seeds": config.seed_list()}
    path = out / "plan.json"
    git = {**git_state(), "at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            raise ValueError(f"{path} is not a report plan (invalid JSON)") from None
        check_plan_matches(old, plan, out)
        for key in ("methods", "floorplans", "seeds"):  # a report may grow
            plan[key] = list(dict.fromkeys([*old.get(key, []), *plan[key]]))
        plan["method_settings"] = {**old.get("method_settings", {}), **plan["method_settings"]}
        # every invocation's code, in order; a cell names the one that ran it
        plan["invocations"] = [*_invocations_of(old), git]
        plan["created"] = old.get("created")
    else:
        plan["invocations"] = [git]
        plan["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    out.mkdir(parents=True, exist_ok=True)
    _write_json(path, plan)
    return plan


def _write_json(path: Path, payload: dict) -> None:
    tmp = path.with_suffix(f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(payload, indent=2))
    tmp.replace(path)


# --- published results -------------------------------------------------------------------------


PATH_KEYS = frozenset({"checkpoint", "run_dir", "dataset", "report", "path", "dir", "gifs"})


def repository_of(path: Path) -> Path | None:
    """The checkout (a directory holding ``.git``, a worktree's file too) ``path`` is in."""
    for parent in [path, *path.parents]:
        if (parent / ".git").exists():
            return parent
    return None


def portable_path(text: str, roots: tuple[Path, ...]) -> str:
    """An absolute path made relative to the first of ``roots`` that holds it (a checkout,
    where ``runs/...`` is), else reduced to its last part; a relative one as it is."""
    path = Path(text)
    if not path.is_absolute():
        return text
    for root in roots:
        if path.is_relative_to(root):
            return str(path.relative_to(root))
    return path.name


def portable(value, roots: tuple[Path, ...]):
    """``value`` (JSON) with the machine's absolute paths under the keys that hold paths made
    portable (:func:`portable_path`): committed results name no machine's directories."""
    def walk(item, key=None):
        if isinstance(item, dict):
            return {k: walk(v, k) for k, v in item.items()}
        if isinstance(item, list):
            return [walk(v, key) for v in item]
        if key in PATH_KEYS and isinstance(item, str):
            return portable_path(item, roots)
        return item

    return walk(value)


def publish_report(out: Path, dest: Path, reps: int = 2000) -> dict:
    """Copy a report's small files into ``dest`` (results to commit): its plan, every
    finished cell's ``eval.json`` (evaluation, training summary, episode-log statistics,
    verify verdict) and the figures drawn from its logs (named after its floorplans); no
    checkpoint, no log. A ``dest`` that holds earlier stages (other floorplans or seeds of
    the same plan: checkpoint, dataset, budgets, LLM) is merged into; then every cell in
    ``dest`` is aggregated there (results.json, table.md, the results' figures). Paths of
    this machine in them become relative to the report's checkout (:func:`portable`)."""

    out, dest = Path(out), Path(dest)
    if not (out / "plan.json").exists():
        raise FileNotFoundError(f"{out} holds no report (plan.json is missing)")
    roots = tuple(r for r in (repository_of(out.resolve()), Path.cwd().resolve()) if r)
    plan = portable(json.loads((out / "plan.json").read_text()), roots)
    report_name = portable({"report": str(out.resolve())}, roots)["report"]
    sources = sorted((out / "cells").glob("*/*/seed-*/eval.json"))
    if not sources:
        raise FileNotFoundError(f"{out} has no finished cells (cells/*/*/seed-*/eval.json)")
    merged = dict(plan)
    mine = [str(s.relative_to(out)) for s in sources]
    if (dest / "plan.json").exists():
        old = json.loads((dest / "plan.json").read_text())
        if "legacy" in old:
            raise ValueError(f"{dest} holds a report from before plans recorded hashes; "
                             "publish into another folder")
        check_plan_matches(old, plan, dest)
        for key in ("methods", "floorplans", "seeds"):
            merged[key] = list(dict.fromkeys([*old.get(key, []), *plan.get(key, [])]))
        merged["method_settings"] = {**old.get("method_settings", {}),
                                     **plan.get("method_settings", {})}
        merged["invocations"] = [*old.get("invocations", []),
                                 *(i for i in plan.get("invocations", [])
                                   if i not in old.get("invocations", []))]
        merged["created"] = old.get("created")
        stages = [s for s in old.get("stages", []) if s["report"] != report_name]
    else:
        stages = []
    # a cell another stage published may be replaced only by the same bytes
    others = {c for s in stages for c in s.get("cells", [])}
    copies = []
    for source, name in zip(sources, mine, strict=True):
        target = dest / name
        cell = portable(json.loads(source.read_text()), roots)
        if name in others and json.loads(target.read_text()) != cell:
            raise FileExistsError(f"{target} holds another report's cell; publish into "
                                  "another folder")
        copies.append((cell, target))
    for cell, target in copies:
        target.parent.mkdir(parents=True, exist_ok=True)
        _write_json(target, cell)
    floorplans = sorted({p.parts[-3] for p in (s.relative_to(out) for s in sources)})
    tag = "-".join(floorplans)
    for name in ("library_growth", "primitives_per_episode"):
        figure = out / "plots" / f"{name}.png"
        if figure.exists():
            (dest / "plots").mkdir(parents=True, exist_ok=True)
            shutil.copyfile(figure, dest / "plots" / f"{name}-{tag}.png")
    stages.append({"report": report_name, "floorplans": floorplans, "cells": mine,
                   "invocations": plan.get("invocations", [])})
    merged["stages"] = stages
    _write_json(dest / "plan.json", merged)
    return reaggregate_published(dest, reps)


def reaggregate_published(dest: Path, reps: int = 2000) -> dict:
    """Aggregate a results folder's cells again (after the statistics changed): results.json,
    table.md and the figures the results alone draw (a published folder has no logs)."""
    from boss.app.results import aggregate_report

    results = aggregate_report(dest, reps=reps, logs=False)
    _write_json(dest / "results.json", results)
    return results


# --- cells -------------------------------------------------------------------------------------


class _Cells:
    """What the cells of one invocation share: the sentence model, the planner's LLM."""

    def __init__(self, config: ReportConfig, llm: LLMConfig, progress: bool):
        from boss.models.language import LanguageEmbedder, default_cache_dir

        self.config, self.llm, self.progress = config, llm, progress
        self.out = Path(config.out)
        self.embed = LanguageEmbedder(default_cache_dir()).embed
        self._service = None

    def service(self):
        if self._service is None:
            from boss.envs.scene import scene_of
            from llm_service.service import LLMService

            # a report is of one scene: its prompts are that scene's
            scene = scene_of(self.config.floorplan_list()[0])
            self._service = LLMService(self.llm, prompts=scene.prompt_context())
        return self._service

    def run(self, method: Method, floorplan: str, seed: int) -> bool:
        """Train and evaluate one cell unless it is done; True if it ran."""
        cell = cell_dir(self.out, method.name, floorplan, seed)
        if (cell / "eval.json").exists():
            return False
        started = time.perf_counter()
        cell.mkdir(parents=True, exist_ok=True)
        checkpoint, training = self._train(method, floorplan, seed, cell)
        report = self._evaluate(method, floorplan, seed, cell, checkpoint)
        report.update({"method": method.name, "floorplan": floorplan, "seed": seed,
                       "training": training, "code": git_state(),
                       "cell_seconds": round(time.perf_counter() - started, 1)})
        _write_json(cell / "eval.json", report)
        return True

    def _train(self, method: Method, floorplan: str, seed: int, cell: Path
               ) -> tuple[Path, dict]:
        pretrained = Path(self.config.checkpoint)
        if method.training == "none":
            return pretrained, {"kind": "none"}
        if method.training == "reuse":
            source = cell_dir(self.out, method.checkpoint_of, floorplan, seed) / "train"
            source = source.resolve()
            summary = _finished_training(source)
            if summary is None:
                raise FileNotFoundError(f"{method.name} evaluates {method.checkpoint_of}'s "
                                        f"checkpoint, but {source} has no finished run")
            return source / "checkpoints" / "latest.pt", {"kind": "reuse",
                                                          "run_dir": str(source)}
        run_dir = (cell / "train").resolve()
        summary = _finished_training(run_dir)
        if summary is None and method.training == "bootstrap":
            # resumes what an interrupted or crashed attempt left (its checkpoint and logs)
            summary = self._bootstrap(method, floorplan, seed, run_dir)
            if summary["status"] == "interrupted":
                raise KeyboardInterrupt  # the report stops; the same command continues it
        elif summary is None:
            shutil.rmtree(run_dir, ignore_errors=True)  # an interrupted earlier attempt
            summary = self._offline_matched(method, floorplan, seed, run_dir)
        training = {"kind": method.training, "run_dir": str(run_dir),
                    **{k: summary.get(k) for k in TRAINING_KEYS}}
        if method.training == "bootstrap":
            training.update(practice_record(run_dir))
        return run_dir / "checkpoints" / "latest.pt", training

    def _bootstrap(self, method: Method, floorplan: str, seed: int, run_dir: Path) -> dict:
        return bootstrap_method(method, Path(self.config.checkpoint), run_dir, floorplan, seed,
                                self.llm, self.progress, **_bootstrap_budget(self.config))

    def _offline_matched(self, method: Method, floorplan: str, seed: int, run_dir: Path
                         ) -> dict:
        from boss.checkpoint import load_checkpoint, trained_config
        from learner.pretrain import pretrain

        source = cell_dir(self.out, method.matched_to, floorplan, seed) / "train"
        reference = _finished_training(source)
        if reference is None:
            raise FileNotFoundError(f"{method.name} matches {method.matched_to}'s updates, but "
                                    f"{source} has no finished run")
        payload = load_checkpoint(self.config.checkpoint)
        saved = trained_config(payload, self.config.checkpoint)
        dataset = dataset_for(saved.dataset, self.config.dataset)
        start = int(payload["learner"]["step"])
        if reference["updates"] == 0:  # the bootstrapping run trained nothing: neither do we
            (run_dir / "checkpoints").mkdir(parents=True)
            shutil.copyfile(self.config.checkpoint, run_dir / "checkpoints" / "latest.pt")
            summary = {"updates": 0, "updates_this_run": 0, "matched_to": str(source)}
            _write_json(run_dir / "summary.json", summary)
            return summary
        summary = pretrain(dataset, run_dir, saved.network, saved.iql,
                           PretrainConfig(num_updates=start + reference["updates"], seed=seed,
                                          checkpoint_every=10**9),
                           progress=self.progress, init_from=Path(self.config.checkpoint))
        summary["updates"] = summary["updates_this_run"]  # beyond pretraining, as bootstrapping
        summary["matched_to"] = str(source)
        _write_json(run_dir / "summary.json", summary)
        return summary

    def _evaluate(self, method: Method, floorplan: str, seed: int, cell: Path,
                  checkpoint: Path) -> dict:
        from boss.config import TaskEvalConfig
        from boss.zero_shot import evaluate_tasks
        from learner.checkpoint import evaluate_checkpoint
        from llm_service.planner import make_planner

        plan_log = cell / "plans.jsonl"
        plan_log.unlink(missing_ok=True)  # an interrupted evaluation's decisions
        eval_config = TaskEvalConfig(
            floorplan=floorplan, episodes_per_task=self.config.episodes_per_task, seed=seed,
            planner=method.planner,
            plan_log=plan_log if method.planner != "none" else None,
            plan_cache=self.out / "plan_cache.jsonl",
            gif_dir=cell / "gifs" if scene_of(floorplan).films_tasks else None)
        planner = (make_planner(eval_config, self.llm, self.service())
                   if method.planner != "none" else None)
        return evaluate_checkpoint(checkpoint, evaluate_tasks, eval_config, self.embed,
                                   planner=planner)


def method_run_configs(method: Method, checkpoint: Path, run_dir: Path, floorplan: str,
                       seed: int, llm: LLMConfig, **run):
    """(BootstrapRunConfig, BootstrapConfig, LLMConfig) of `boss bootstrap` with ``method``'s
    recipe; ``run``: further `BootstrapRunConfig` fields (budget, workers, ...)."""
    from actors.launch import BootstrapRunConfig
    from boss.config import BootstrapConfig

    if method.training != "bootstrap":
        raise ValueError(f"{method.name} is not trained by bootstrapping")
    return (BootstrapRunConfig(checkpoint=checkpoint, out=run_dir, no_llm=method.no_llm, **run),
            BootstrapConfig(floorplan=floorplan, next_skill=method.next_skill,
                            max_chain_skills=method.max_chain_skills, seed=seed,
                            max_steps_per_primitive=scene_of(floorplan).steps_per_skill),
            replace(llm, model=method.llm_model or llm.model))


def bootstrap_method(method: Method, checkpoint: Path, run_dir: Path, floorplan: str, seed: int,
                     llm: LLMConfig, progress: bool = True, **run) -> dict:
    """`boss bootstrap` with ``method``'s recipe; ``run``: further `BootstrapRunConfig`
    fields (budget, workers, ...)."""
    from actors.launch import bootstrap

    if method.llm_model and llm.server_url:
        raise ValueError(f"{method.name} runs {method.llm_model} in-process; it cannot use "
                         f"the LLM server at {llm.server_url}")
    return bootstrap(*method_run_configs(method, checkpoint, run_dir, floorplan, seed, llm,
                                         **run), progress=progress)


def _bootstrap_budget(config: ReportConfig) -> dict:
    """The `BootstrapRunConfig` fields a report sets for every bootstrapping cell."""
    return {"dataset": config.dataset, "budget": config.budget,
            "frame_every": config.frame_every, "resume_auto": True,
            "imitate": config.imitate, "advantage_steps": config.advantage_steps}


def practice_record(run_dir: Path) -> dict:
    """What a finished bootstrapping run's episode logs say (`boss episodes stats`) and
    whether they agree with its checkpoint and summary (`boss episodes verify`)."""
    from boss.episode_log import episode_stats
    from boss.episode_verify import verify_run

    verdict = verify_run(run_dir)
    return {"practice": episode_stats(run_dir),
            "verify": {"ok": verdict["ok"],
                       "failed": [c["name"] for c in verdict["checks"] if not c["ok"]]}}


def _finished_training(run_dir: Path) -> dict | None:
    summary = run_dir / "summary.json"
    if not summary.exists() or not (run_dir / "checkpoints" / "latest.pt").exists():
        return None
    summary = json.loads(summary.read_text())
    return None if summary.get("status") == "interrupted" else summary


def _run_cells(config: ReportConfig, llm: LLMConfig, progress: bool) -> dict:
    cells = _Cells(config, llm, progress)
    methods = config.method_list()
    counts = {"run": 0, "skipped": 0}
    total = len(methods) * len(config.floorplan_list()) * len(config.seed_list())
    done = 0
    for seed in config.seed_list():
        for floorplan in config.floorplan_list():
            for method in methods:
                done += 1
                ran = cells.run(method, floorplan, seed)
                counts["run" if ran else "skipped"] += 1
                if progress:
                    print(f"report: cell {done}/{total} {method.name} {floorplan} seed {seed}: "
                          f"{'done' if ran else 'already done'}", flush=True)
    return counts
