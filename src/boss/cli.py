"""The ``boss`` command line: one console command, one subcommand per job.

Each subcommand is a frozen dataclass (its fields are the flags, their docstrings the help)
with a ``run()`` method; tyro turns them into the parser. User errors end in one line on stderr
and a non-zero exit status: 2 for malformed arguments, 1 for inputs that are well-formed but
wrong (a missing directory, an unknown floorplan). Set ``BOSS_DEBUG=1`` for the traceback.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from actors.launch import BootstrapRunConfig, RunError
from actors.main_job import MainJobConfig
from actors.report import ReportConfig
from boss.config import (
    BootstrapConfig,
    DatasetConfig,
    IQLConfig,
    JacoDatasetConfig,
    LLMConfig,
    NetworkConfig,
    PretrainConfig,
    SkillEvalConfig,
    TaskEvalConfig,
)
from boss.envs.household import floorplan as F
from boss.envs.household.catalog import TYPES
from boss.envs.household.tasks import evaluation_suite, suite_floorplan
from boss.envs.jaco.plugin import LAYOUT as JACO_SCENE

Env = Annotated[Literal["household"], tyro.conf.Positional]


class UserError(Exception):
    """A problem with what the user asked for; printed as one line, exit status 1."""


@dataclass(frozen=True)
class HouseholdDatasetCommand:
    """Generate the household's language-annotated primitive-skill dataset from the training
    floorplans."""

    out: Path
    """Directory to write; it must not exist or be empty (see --overwrite)."""
    config: Annotated[DatasetConfig, tyro.conf.OmitArgPrefixes] = DatasetConfig()
    overwrite: bool = False
    """Replace an existing dataset at --out (the old one stays until the new one is complete)."""

    def run_command(self) -> int:
        from boss.data.household_dataset import generate_dataset

        manifest = generate_dataset(self.out, self.config, overwrite=self.overwrite)
        print(dataset_summary(self.out, manifest))
        return 0


@dataclass(frozen=True)
class JacoDatasetCommand:
    """Generate the Jaco kitchen's primitive-skill dataset: the scripted expert with
    teleoperation-like noise plays chains in the training table arrangements."""

    out: Path
    """Directory to write; it must not exist or be empty (see --overwrite)."""
    config: Annotated[JacoDatasetConfig, tyro.conf.OmitArgPrefixes] = JacoDatasetConfig()
    overwrite: bool = False
    """Replace an existing dataset at --out (the old one stays until the new one is complete)."""

    def run_command(self) -> int:
        from boss.data.jaco_dataset import generate_jaco_dataset

        manifest = generate_jaco_dataset(self.out, self.config, overwrite=self.overwrite)
        print(jaco_dataset_summary(self.out, manifest))
        return 0


@dataclass(frozen=True)
class DatasetCommand:
    """Generate a language-annotated primitive-skill dataset (household or Jaco kitchen)."""

    command: (Annotated[HouseholdDatasetCommand, tyro.conf.subcommand("household")]
              | Annotated[JacoDatasetCommand, tyro.conf.subcommand("jaco")])

    def run_command(self) -> int:
        return self.command.run_command()


@dataclass(frozen=True)
class TasksCommand:
    """Print the evaluation suite: the unseen floorplans (or the Jaco kitchen's held-out
    arrangement), their tasks and skill libraries."""

    env: Annotated[Literal["household", "jaco"], tyro.conf.Positional]
    json: bool = False
    """Print JSON instead of a table."""
    floorplan: str | None = None
    """Only this unseen floorplan (e.g. unseen-0)."""

    def run_command(self) -> int:
        if self.env == "jaco":
            if self.floorplan is not None:
                raise UserError("--floorplan is for the household; the kitchen has one suite")
            from boss.envs.jaco.suite import suite_description, suite_text

            print(json.dumps(suite_description(), indent=2) if self.json else suite_text())
            return 0
        suite = evaluation_suite()
        if self.floorplan is not None:
            try:
                suite = (suite_floorplan(self.floorplan),)
            except ValueError as err:
                raise UserError(str(err)) from None
        print(json.dumps(suite_json(suite), indent=2) if self.json else suite_table(suite))
        return 0


@dataclass(frozen=True)
class FloorplansCommand:
    """List the floorplans, or draw one with its furniture and objects."""

    env: Env
    show: str | None = None
    """Draw this floorplan (e.g. train-3 or unseen-0) instead of listing them all."""

    def run_command(self) -> int:
        if self.show is None:
            for floorplan_id in F.floorplan_ids():
                plan = F.get_floorplan(floorplan_id)
                print(f"{plan.id:<10} {plan.width:>2}x{plan.height:<2} "
                      f"{len(plan.receptacles):>2} furniture  {', '.join(plan.rooms)}")
            return 0
        try:
            plan = F.get_floorplan(self.show)
        except ValueError as err:
            raise UserError(str(err)) from None
        print(floorplan_text(plan))
        return 0


@dataclass(frozen=True)
class QuickstartCommand:
    """The main job: dataset, IQL pretraining, BOSS and BOSS-Rand bootstrapping on an unseen
    floorplan (local Ray, packaged LLM), zero-shot comparison with No Bootstrap."""

    job: Annotated[MainJobConfig, tyro.conf.OmitArgPrefixes] = MainJobConfig()
    network: Annotated[NetworkConfig, tyro.conf.OmitArgPrefixes] = NetworkConfig()
    llm: LLMConfig = LLMConfig()

    def run_command(self) -> int:
        from actors.main_job import comparison_table, run_main_job

        results = run_main_job(self.job, self.network, self.llm)
        print(comparison_table(results))
        first_seed = self.job.seeds.split(",")[0].strip()
        logs = (self.job.out / "report" / "cells" / "boss" / self.job.floorplan
                / f"seed-{first_seed}" / "train")
        print(f"results: {self.job.out / 'results.json'}, report: "
              f"{self.job.out / 'report' / 'table.md'}; episode logs: boss episodes ls {logs}")
        return 0


@dataclass(frozen=True)
class PretrainCommand:
    """Offline IQL pretraining of the language-conditioned primitive-skill policy."""

    dataset: Path
    """Dataset directory written by `boss dataset household` or `boss dataset jaco`."""
    out: Path
    """Run directory: config.json, checkpoints/latest.pt, tensorboard/."""
    resume: bool = False
    """Continue the run in --out from its checkpoint (same network settings required)."""
    run: Annotated[PretrainConfig, tyro.conf.OmitArgPrefixes] = PretrainConfig()
    iql: Annotated[IQLConfig, tyro.conf.OmitArgPrefixes] = IQLConfig()
    network: Annotated[NetworkConfig, tyro.conf.OmitArgPrefixes] = NetworkConfig()

    def run_command(self) -> int:
        from learner.pretrain import pretrain

        summary = pretrain(self.dataset, self.out, self.network, self.iql, self.run,
                           resume=self.resume)
        print(json.dumps(summary))
        return 0


@dataclass(frozen=True)
class CheckpointSlimCommand:
    """Write a checkpoint without its optimiser state (networks, target networks, update
    count, configuration, RNG states): how the shipped policy was made small enough to
    commit. A learner loading it starts AdamW afresh."""

    source: Annotated[Path, tyro.conf.Positional]
    """A `boss pretrain` checkpoint (checkpoints/latest.pt)."""
    dest: Annotated[Path, tyro.conf.Positional]
    """Where to write the slim checkpoint."""

    def run_command(self) -> int:
        from boss.checkpoint import slim_checkpoint
        from boss.pretrained import file_sha256

        if Path(self.dest).resolve() == Path(self.source).resolve():
            raise UserError("write the slim checkpoint beside the source, not over it")
        written = slim_checkpoint(self.source, self.dest)
        print(json.dumps({"dest": str(self.dest), **written,
                          "sha256": file_sha256(self.dest)}))
        return 0


@dataclass(frozen=True)
class CheckpointInfoCommand:
    """What a checkpoint holds: scene, update count, whether the optimiser state is in it,
    its dataset, size and sha256."""

    path: Annotated[Path, tyro.conf.Positional]
    """A checkpoint (`boss pretrain`, `boss bootstrap`, or the shipped
    src/boss/pretrained/household-60k.pt)."""

    def run_command(self) -> int:
        from boss.checkpoint import load_checkpoint
        from boss.pretrained import file_sha256

        payload = load_checkpoint(self.path)
        config = payload["config"]
        print(json.dumps({
            "path": str(self.path), "scene": config.get("scene", "household"),
            "updates": int(payload["learner"]["step"]),
            "optimizer": "optimizer" in payload["learner"],
            "bootstrap": "bootstrap" in payload, "dataset": config.get("dataset"),
            "bytes": Path(self.path).stat().st_size, "sha256": file_sha256(self.path)},
            indent=2))
        return 0


@dataclass(frozen=True)
class CheckpointCommand:
    """Checkpoint tools: inspect one, or write it without its optimiser state."""

    command: (Annotated[CheckpointInfoCommand, tyro.conf.subcommand("info")]
              | Annotated[CheckpointSlimCommand, tyro.conf.subcommand("slim")])

    def run_command(self) -> int:
        return self.command.run_command()


@dataclass(frozen=True)
class EvalSkillsCommand:
    """Success rate of a checkpoint's policy on primitive skills, per skill type (household or
    Jaco kitchen, as the checkpoint was trained)."""

    checkpoint: Path
    """A checkpoint written by `boss pretrain` (RUN_DIR/checkpoints/latest.pt)."""
    eval: Annotated[SkillEvalConfig, tyro.conf.OmitArgPrefixes] = SkillEvalConfig()
    json: bool = False
    """Print the report as JSON."""

    def run_command(self) -> int:
        from boss.evaluation import evaluate_skills
        from learner.checkpoint import evaluate_checkpoint

        report = evaluate_checkpoint(self.checkpoint, evaluate_skills, self.eval)
        print(json.dumps(report, indent=2) if self.json else skills_table(report))
        return 0


@dataclass(frozen=True)
class EvalCommand:
    """Zero-shot evaluation: a floorplan's (or, with --floorplan jaco, the Jaco kitchen's)
    evaluation tasks from their instructions only."""

    checkpoint: Path
    """A checkpoint written by `boss pretrain` or `boss bootstrap`."""
    eval: Annotated[TaskEvalConfig, tyro.conf.OmitArgPrefixes] = TaskEvalConfig()
    llm: LLMConfig = LLMConfig()
    json: bool = False
    """Print the report as JSON."""

    def run_command(self) -> int:
        from boss.zero_shot import evaluate_tasks, tasks_table
        from learner.checkpoint import evaluate_checkpoint

        self.eval.validate()
        planner = None
        if self.eval.planner != "none":
            from llm_service.planner import make_planner

            planner = make_planner(self.eval, self.llm)
        report = evaluate_checkpoint(self.checkpoint, evaluate_tasks, self.eval,
                                     planner=planner)
        print(json.dumps(report, indent=2) if self.json else tasks_table(report))
        return 0



def _prompts(scene: str):
    from boss.envs.scene import get_scene

    try:
        return get_scene(scene).prompt_context()
    except ValueError as err:
        raise UserError(str(err)) from None


@dataclass(frozen=True)
class LLMProposeCommand:
    """Ask the LLM which library skill should follow a chain of executed skills."""

    skills: Path
    """Text file with the skill library, one skill per line."""
    chain: tuple[str, ...]
    """The executed skills, in order (one or more)."""
    scene: str = "household"
    """Whose prompts: the scene's robot and in-context examples (household or jaco)."""
    llm: Annotated[LLMConfig, tyro.conf.OmitArgPrefixes] = LLMConfig()
    json: bool = False
    """Print the distribution and the transcript as JSON."""

    def run_command(self) -> int:
        from llm_service.service import LLMService

        try:
            library = [s.strip() for s in self.skills.read_text().splitlines() if s.strip()]
        except OSError as err:
            raise UserError(f"cannot read the skill file {self.skills}: {err.strerror}"
                            ) from None
        if not library:
            raise UserError(f"{self.skills} lists no skills")
        answer = LLMService(self.llm, prompts=_prompts(self.scene)).propose(library,
                                                                           list(self.chain))
        ranked = sorted(zip(answer.value, library, strict=True), reverse=True)
        if self.json:
            print(json.dumps({"distribution": [{"skill": s, "p": round(p, 6)}
                                               for p, s in ranked],
                              "transcript": answer.transcript}, indent=2))
        else:
            t = answer.transcript
            print(f"next skill after {len(self.chain)} step(s), {t['mode']} mode, "
                  f"{t['latency_ms']:.0f} ms, model {t['model']}:")
            for p, s in ranked:
                if p > 0:
                    print(f"  {p:6.3f}  {s}")
            for sample in t.get("samples", []):
                mark = f"  (dropped: {sample['dropped']})" if sample.get("dropped") else ""
                print(f"  sample: {sample['sample']!r} p={sample['mean_token_prob']:.3f} -> "
                      f"{sample['skill']!r} sim={sample['similarity']:.2f}{mark}")
        return 0


@dataclass(frozen=True)
class LLMSummarizeCommand:
    """Ask the LLM for a one-sentence name of a chain of skills (a new composite skill)."""

    steps: tuple[str, ...]
    """The chain's skills, in order."""
    scene: str = "household"
    """Whose prompts: the scene's robot and in-context examples (household or jaco)."""
    llm: Annotated[LLMConfig, tyro.conf.OmitArgPrefixes] = LLMConfig()
    json: bool = False
    """Print the summary and the transcript as JSON."""

    def run_command(self) -> int:
        from llm_service.service import LLMService

        answer = LLMService(self.llm, prompts=_prompts(self.scene)).summarize(list(self.steps))
        if self.json:
            print(json.dumps({"summary": answer.value, "transcript": answer.transcript},
                             indent=2))
        else:
            t = answer.transcript
            print(f"{answer.value}\n  ({t['source']}, {t['latency_ms']:.0f} ms, "
                  f"attempts: {[a['text'] for a in t['attempts']]})")
        return 0


@dataclass(frozen=True)
class LLMCommand:
    """The LLM proposal service from the command line."""

    command: (Annotated[LLMProposeCommand, tyro.conf.subcommand("propose")]
              | Annotated[LLMSummarizeCommand, tyro.conf.subcommand("summarize")])

    def run_command(self) -> int:
        return self.command.run_command()


def _check_scene(name: str, layouts: list[str], command: str, option: str) -> None:
    """Every layout a `boss COMMAND NAME` run is given must be that scene's; one another scene
    owns gets a line naming the right command (unknown ones are left to the config's check,
    which lists the valid ones)."""
    from boss.envs.scene import scene_of

    for layout in layouts:
        try:
            owner = scene_of(layout)
        except ValueError:
            continue
        if owner.name != name:
            raise UserError(f"{option} {layout} is a layout of the {owner.title}: run "
                            f"`boss {command} {owner.name}`")


def _bootstrap(run: BootstrapRunConfig, loop: BootstrapConfig, llm: LLMConfig) -> int:
    from actors.launch import bootstrap

    summary = bootstrap(run, loop, llm)
    print(json.dumps({k: v for k, v in summary.items() if k != "workers"}))
    print(f"episode logs: {summary['episode_logs']}  (boss episodes ls {summary['run_dir']})")
    if summary["status"] == "interrupted":
        print(f"boss: interrupted; a checkpoint was written, continue with --resume "
              f"(--out {summary['run_dir']})", file=sys.stderr)
        return 130
    return 0


@dataclass(frozen=True)
class HouseholdBootstrapCommand:
    """Skill bootstrapping in an unseen household floorplan."""

    run: Annotated[BootstrapRunConfig, tyro.conf.OmitArgPrefixes]
    loop: Annotated[BootstrapConfig, tyro.conf.OmitArgPrefixes] = BootstrapConfig()
    llm: LLMConfig = LLMConfig()

    def run_command(self) -> int:
        _check_scene("household", [self.loop.floorplan], "bootstrap", "--floorplan")
        return _bootstrap(self.run, self.loop, self.llm)


@dataclass(frozen=True)
class JacoBootstrapCommand:
    """Skill bootstrapping in the Jaco kitchen's held-out table arrangement (the paper: 15,000
    steps)."""

    run: Annotated[BootstrapRunConfig, tyro.conf.OmitArgPrefixes]
    loop: Annotated[BootstrapConfig, tyro.conf.OmitArgPrefixes] = BootstrapConfig(
        floorplan=JACO_SCENE, max_steps_per_primitive=100)
    llm: LLMConfig = LLMConfig()

    def run_command(self) -> int:
        _check_scene("jaco", [self.loop.floorplan], "bootstrap", "--floorplan")
        return _bootstrap(self.run, self.loop, self.llm)


@dataclass(frozen=True)
class BootstrapCommand:
    """Skill bootstrapping on Ray: rollout workers, the IQL learner and the LLM actor."""

    command: (Annotated[HouseholdBootstrapCommand, tyro.conf.subcommand("household")]
              | Annotated[JacoBootstrapCommand, tyro.conf.subcommand("jaco")])

    def run_command(self) -> int:
        return self.command.run_command()


def _report(report: ReportConfig, llm: LLMConfig) -> int:
    from actors.report import run_report
    from boss.results import report_markdown

    results = run_report(report, llm)
    if report.json:
        print(json.dumps(results, indent=2))
    else:
        print(report_markdown(results, results.get("plan")))
        counts = results["cells_this_invocation"]
        print(f"cells: {counts['run']} run, {counts['skipped']} already done "
              f"({counts['seconds']} s); {report.out / 'results.json'}, "
              f"{report.out / 'table.md'}, plots in {report.out / 'plots'}")
    return 0


@dataclass(frozen=True)
class HouseholdReportCommand:
    """The household's methods x unseen floorplans x seeds."""

    report: Annotated[ReportConfig, tyro.conf.OmitArgPrefixes] = ReportConfig()
    llm: LLMConfig = LLMConfig()

    def run_command(self) -> int:
        _check_scene("household", self.report.floorplan_list(), "report", "--floorplans")
        return _report(self.report, self.llm)


@dataclass(frozen=True)
class JacoReportCommand:
    """The paper's real-robot comparison in the Jaco kitchen: BOSS, No Bootstrap and
    ProgPrompt x seeds, 15,000 bootstrapping steps in the held-out arrangement, the four tasks
    (success by task length beside the returns)."""

    report: Annotated[ReportConfig, tyro.conf.OmitArgPrefixes] = ReportConfig(
        out=Path("runs/report-jaco"), methods="no-bootstrap,boss,progprompt",
        floorplans=JACO_SCENE, num_env_steps=15_000, episodes_per_task=20)
    llm: LLMConfig = LLMConfig()

    def run_command(self) -> int:
        _check_scene("jaco", self.report.floorplan_list(), "report", "--floorplans")
        return _report(self.report, self.llm)


@dataclass(frozen=True)
class PublishReportCommand:
    """Copy a report's small files (plan, per-cell evaluations with training summaries,
    episode-log statistics and verify verdicts, figures; no checkpoint, no log) into a results
    folder to commit, merging with the stages it already holds, and aggregate them there."""

    report_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss report` output directory."""
    dest: Annotated[Path, tyro.conf.Positional]
    """The results folder, e.g. docs/results/household-10k."""
    bootstrap_reps: int = 2000
    """Bootstrap replicates per confidence interval."""

    def run_command(self) -> int:
        from actors.report import publish_report
        from boss.results import report_markdown

        results = publish_report(self.report_dir, self.dest, reps=self.bootstrap_reps)
        print(report_markdown(results, results.get("plan")))
        print(f"published {results['cells']} cells into {self.dest} (results.json, table.md, "
              "plan.json, cells/, plots/)")
        return 0


@dataclass(frozen=True)
class ReportCommand:
    """Every method x floorplan x seed trained and evaluated zero-shot, then the paper's table
    with IQMs and 95 % CIs, the orderings and plots. Resumable: finished cells are skipped.
    `publish` copies a report's small files into a results folder to commit."""

    command: (Annotated[HouseholdReportCommand, tyro.conf.subcommand("household")]
              | Annotated[JacoReportCommand, tyro.conf.subcommand("jaco")]
              | Annotated[PublishReportCommand, tyro.conf.subcommand("publish")])

    def run_command(self) -> int:
        return self.command.run_command()


@dataclass(frozen=True)
class EpisodesLsCommand:
    """One line per logged episode: id, worker, chain, return, length, outcome."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory (its episodes/ holds the MCAP logs)."""

    def run_command(self) -> int:
        from boss.episode_log import log_files, read_episodes

        if not log_files(self.run_dir):
            raise UserError(f"{self.run_dir} has no episode logs (episodes/*.mcap)")
        print(f"{'episode':<16}{'worker':>7}{'return':>8}{'length':>8}  {'outcome':<8} chain")
        for e in read_episodes(self.run_dir):
            print(f"{e['episode_id']:<16}{e['worker_id']:>7}{e['return']:>8.0f}{e['length']:>8}"
                  f"  {e['outcome']:<8} {' -> '.join(e['chain'])}")
        return 0


@dataclass(frozen=True)
class EpisodesStatsCommand:
    """What a run's logs say about its practice: chains reached and completed, the first
    skill's feasible mass, proposals (fresh, dropped samples, fallbacks), summaries, skills
    added."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    json: bool = False
    """Print the statistics as one JSON object."""

    def run_command(self) -> int:
        from boss.episode_log import episode_stats, log_files

        if not log_files(self.run_dir):
            raise UserError(f"{self.run_dir} has no episode logs (episodes/*.mcap)")
        stats = episode_stats(self.run_dir)
        if self.json:
            print(json.dumps(stats))
            return 0
        for key, value in stats.items():
            print(f"{key}: {value}")
        return 0


@dataclass(frozen=True)
class EpisodesVerifyCommand:
    """Check that a run's logs, checkpoint and summary agree: ids unique, every stored episode
    logged once, counters consistent, nothing lost that was not counted, versions monotone.
    Exit status 1 when a check fails."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    json: bool = False
    """Print the checks as one JSON object."""

    def run_command(self) -> int:
        from boss.episode_verify import verify_run

        result = verify_run(self.run_dir)
        if self.json:
            print(json.dumps(result))
        else:
            for check in result["checks"]:
                print(f"{'ok  ' if check['ok'] else 'FAIL'} {check['name']:<24} {check['detail']}")
            cut = result["files_cut_short"]
            print(f"{result['files']} log files ({len(cut)} cut short by a crash"
                  + (f": {', '.join(cut)}" if cut else "") + f"); run status: {result['status']}")
        if not result["ok"]:
            failed = [c["name"] for c in result["checks"] if not c["ok"]]
            print(f"boss: error: {self.run_dir} fails {', '.join(failed)}", file=sys.stderr)
            return 1
        return 0


@dataclass(frozen=True)
class EpisodesShowCommand:
    """An episode's metadata, skill events, LLM transcripts and step table."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    episode_id: Annotated[str, tyro.conf.Positional]
    """An id from `boss episodes ls`."""
    json: bool = False
    """Print everything logged for the episode as JSON (frames left out)."""

    def run_command(self) -> int:
        episode = _read_episode(self.run_dir, self.episode_id)
        if self.json:
            print(json.dumps({k: v for k, v in episode.items() if k != "frames"}, indent=2))
            return 0
        print(episode_text(episode))
        return 0


@dataclass(frozen=True)
class EpisodesExportCommand:
    """Write an episode's rendered frames as an animated GIF."""

    run_dir: Annotated[Path, tyro.conf.Positional]
    """A `boss bootstrap` run directory."""
    episode_id: Annotated[str, tyro.conf.Positional]
    """An id from `boss episodes ls`."""
    gif: Path
    """Where to write the GIF."""
    frame_ms: int = 120
    """Milliseconds per frame."""

    def run_command(self) -> int:
        from boss.episode_log import export_gif

        episode = _read_episode(self.run_dir, self.episode_id)
        try:
            n = export_gif(episode, self.gif, self.frame_ms)
        except ValueError as err:
            raise UserError(str(err)) from None
        print(f"wrote {self.gif} ({n} frames)")
        return 0


def _read_episode(run_dir: Path, episode_id: str) -> dict:
    from boss.episode_log import log_files, read_episode

    if not log_files(run_dir):
        raise UserError(f"{run_dir} has no episode logs (episodes/*.mcap)")
    try:
        return read_episode(run_dir, episode_id)
    except KeyError as err:
        raise UserError(err.args[0]) from None


@dataclass(frozen=True)
class EpisodesCommand:
    """Inspect the MCAP episode logs of a run."""

    command: (Annotated[EpisodesLsCommand, tyro.conf.subcommand("ls")]
              | Annotated[EpisodesShowCommand, tyro.conf.subcommand("show")]
              | Annotated[EpisodesStatsCommand, tyro.conf.subcommand("stats")]
              | Annotated[EpisodesVerifyCommand, tyro.conf.subcommand("verify")]
              | Annotated[EpisodesExportCommand, tyro.conf.subcommand("export")])

    def run_command(self) -> int:
        return self.command.run_command()


Command = (
    Annotated[QuickstartCommand, tyro.conf.subcommand("quickstart")]
    | Annotated[DatasetCommand, tyro.conf.subcommand("dataset")]
    | Annotated[TasksCommand, tyro.conf.subcommand("tasks")]
    | Annotated[FloorplansCommand, tyro.conf.subcommand("floorplans")]
    | Annotated[PretrainCommand, tyro.conf.subcommand("pretrain")]
    | Annotated[CheckpointCommand, tyro.conf.subcommand("checkpoint")]
    | Annotated[EvalSkillsCommand, tyro.conf.subcommand("eval-skills")]
    | Annotated[EvalCommand, tyro.conf.subcommand("eval")]
    | Annotated[BootstrapCommand, tyro.conf.subcommand("bootstrap")]
    | Annotated[ReportCommand, tyro.conf.subcommand("report")]
    | Annotated[LLMCommand, tyro.conf.subcommand("llm")]
    | Annotated[EpisodesCommand, tyro.conf.subcommand("episodes")]
)


# ----------------------------------------------------------------------------------------------
# output


def dataset_summary(path: Path, manifest: dict) -> str:
    lines = [*_dataset_header(path, manifest),
             f"{'skill type':<14}{'trajs':>7}{'expert':>8}{'noisy':>7}"
             f"{'expert ok':>11}{'noisy ok':>10}{'mean len':>10}"]
    for name, row in manifest["skill_types"].items():
        pct = lambda r: "-" if r is None else f"{100 * r:.1f}%"  # noqa: E731
        mean = "-" if row["mean_length"] is None else f"{row['mean_length']:.1f}"
        lines.append(f"{name:<14}{row['trajectories']:>7}{row['expert']:>8}{row['noisy']:>7}"
                     f"{pct(row['expert_success_rate']):>11}{pct(row['noisy_success_rate']):>10}"
                     f"{mean:>10}")
    return "\n".join(lines)


def jaco_dataset_summary(path: Path, manifest: dict) -> str:
    lines = _dataset_header(path, manifest)
    lines.append(f"{'skill':<20}{'trajs':>7}{'expert ok':>11}{'mean len':>10}   ok by noise")
    for name, row in manifest["skill_types"].items():
        pct = lambda r: "-" if r is None else f"{100 * r:.1f}%"  # noqa: E731
        mean = "-" if row["mean_length"] is None else f"{row['mean_length']:.1f}"
        noise = "  ".join(f"{n}: {pct(r)}" for n, r in row["success_rate_by_noise"].items())
        lines.append(f"{name:<20}{row['trajectories']:>7}{pct(row['expert_success_rate']):>11}"
                     f"{mean:>10}   {noise}")
    counts = manifest["action"]["gripper_counts"]
    lines.append("gripper commands: " + ", ".join(
        f"{n} {c}" for n, c in zip(manifest["action"]["gripper"], counts, strict=True)))
    return "\n".join(lines)


def _dataset_header(path: Path, manifest: dict) -> list[str]:
    return [f"dataset: {path}  ({manifest['num_trajectories']} trajectories, "
            f"{manifest['num_transitions']} transitions, "
            f"{manifest['bytes_on_disk'] / 2**20:.1f} MiB, "
            f"{manifest['num_annotations']} distinct annotations)",
            f"generated in {manifest['generation_seconds']:.1f} s: "
            f"{manifest['steps_per_second']:.0f} steps/s, "
            f"{manifest['trajectories_per_second']:.0f} trajectories/s"]


def skills_table(report: dict) -> str:
    where = (f"the {report['scene']}'s {', '.join(report['arrangements'])} arrangements"
             if "arrangements" in report else f"{report['floorplans']} floorplans")
    width = max(14, *(len(name) + 2 for name in report["skill_types"]))
    lines = [f"primitive skills in {where}, checkpoint at update "
             f"{report['updates']} ({'greedy' if report['greedy'] else 'sampled'} actions, "
             f"{report['episodes_per_type']} episodes per type):",
             f"{'skill type':<{width}}{'success':>9}{'episodes':>10}{'mean steps':>12}"]
    for name, row in report["skill_types"].items():
        rate = "-" if row["success_rate"] is None else f"{100 * row['success_rate']:.1f}%"
        steps = row["mean_steps_when_successful"]
        lines.append(f"{name:<{width}}{rate:>9}{row['episodes']:>10}"
                     f"{'-' if steps is None else steps:>12}")
    mean = report["success_rate_mean_over_types"]
    lines.append(f"mean over skill types: {'-' if mean is None else f'{100 * mean:.1f}%'}  "
                 f"(all episodes: {100 * report['success_rate_overall']:.1f}%)")
    return "\n".join(lines)


def episode_text(episode: dict) -> str:
    meta = episode["meta"]
    lines = [f"episode {meta['episode_id']}: worker {meta['worker_id']}, {meta['floorplan']}, "
             f"policy version {meta.get('policy_version')}, {meta['outcome']}, return "
             f"{meta['return']:.0f} in {meta['length']} steps",
             f"chain: {' -> '.join(meta['chain'])}",
             f"summary: {meta['summary']}   added to the library: {meta['added_skill']}",
             "skill events:"]
    lines += [f"  t={e['t']:<4} {e['event']:<8} {e['annotation']}" for e in episode["skills"]]
    for transcript in (t["transcript"] for t in episode["llm"]):
        if transcript.get("operation") == "propose":
            top = sorted(transcript.get("distribution", {}).items(), key=lambda kv: -kv[1])[:3]
            lines.append(f"LLM proposal after {transcript.get('chain')}: "
                         + "; ".join(f"{p:.2f} {s}" for s, p in top))
        elif transcript.get("operation") == "summarize":
            lines.append(f"LLM summary ({transcript.get('source')}): {transcript.get('summary')}")
    width = max([28, *(len(s["action_name"]) + 2 for s in episode["steps"])])
    lines.append(f"{'t':>4}  {'action':<{width}}{'reward':>7}  language")
    lines += [f"{s['t']:>4}  {s['action_name']:<{width}}{s['reward']:>7.0f}  {s['language']}"
              for s in episode["steps"]]
    return "\n".join(lines)


def suite_json(suite) -> dict:
    out = []
    for entry in suite:
        plan = F.get_floorplan(entry.id)
        objects = []
        for p in plan.arrangement:
            rec = plan.receptacles[p.receptacle]
            objects.append({"type": TYPES[p.type_id].name, "receptacle": rec.type.name,
                            "x": rec.x, "y": rec.y})
        out.append({
            "id": entry.id,
            "rooms": list(plan.rooms),
            "skill_library": list(entry.skill_library),
            "objects": objects,
            "tasks": [{"instruction": t.instruction, "primitives": list(t.primitives),
                       "length": t.length, "skills": [str(s) for s in t.skills],
                       "start": {"x": t.start[0], "y": t.start[1],
                                 "facing": F.DIRECTIONS[t.start[2]]},
                       "expert_steps": list(t.expert_steps)}
                      for t in entry.tasks],
        })
    return {"floorplans": out}


def suite_table(suite) -> str:
    lines = []
    lengths = Counter()
    for entry in suite:
        plan = F.get_floorplan(entry.id)
        lines.append(f"{entry.id}  ({', '.join(r.replace('_', ' ') for r in plan.rooms)}): "
                     f"{len(entry.tasks)} tasks, {len(entry.skill_library)} primitive skills "
                     "in its initial library")
        for t in entry.tasks:
            lengths[t.length] += 1
            lines.append(f"  [{t.length}] {t.instruction}  (expert: {sum(t.expert_steps)} steps)")
    total = sum(lengths.values())
    lines.append(f"task lengths over {total} tasks: " + ", ".join(
        f"{n} skills x{lengths[n]}" for n in sorted(lengths)))
    return "\n".join(lines)


def floorplan_text(plan: F.Floorplan) -> str:
    legend = ", ".join(f"{c}={t.replace('_', ' ')}" for c, t in F.CHAR_TO_TYPE.items())
    lines = [f"{plan.id}: {plan.width}x{plan.height}, rooms: {', '.join(plan.rooms)}",
             plan.to_text(), f"legend: #=wall, .=floor, +=door, {legend}", "objects:"]
    for p in plan.arrangement:
        r = plan.receptacles[p.receptacle]
        lines.append(f"  {TYPES[p.type_id].name} @ {r.type.name} ({r.x}, {r.y}) in {r.room}")
    if plan.randomize_objects:
        lines.append("  (a training floorplan: objects are re-arranged at every reset)")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# entry point

_BOX = re.compile(r"[\u2500-\u257f]+")


def _one_line(tyro_error: str) -> str:
    """Condense tyro's boxed error message into its title and first paragraph."""
    lines = [_BOX.sub(" ", line).strip() for line in tyro_error.splitlines()]
    title, body = (lines[0], lines[1:]) if lines else ("invalid arguments", [])
    paragraph = []
    for line in body:
        if not line:
            if paragraph:
                break
            continue
        if line.startswith("For full helptext"):
            break
        paragraph.append(line)
    text = " ".join(" ".join(paragraph).split())
    if title and not text.startswith(title):
        text = f"{title}: {text}" if text else title
    return text + " (see boss --help)"


def parse(argv: list[str] | None) -> object:
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(Command, args=argv, prog="boss",
                            config=(tyro.conf.OmitSubcommandPrefixes,))
    except SystemExit as exit_:
        if exit_.code not in (0, None):
            print(f"boss: error: {_one_line(captured.getvalue())}", file=sys.stderr)
        raise


def main(argv: list[str] | None = None) -> int:
    command = parse(argv)
    try:
        return command.run_command()
    except (UserError, ValueError, FileExistsError, FileNotFoundError, NotADirectoryError,
            IsADirectoryError, PermissionError, FloatingPointError, ConnectionError,
            RunError) as err:
        if os.environ.get("BOSS_DEBUG"):
            raise
        print(f"boss: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("boss: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
