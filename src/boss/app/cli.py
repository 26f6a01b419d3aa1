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
from dataclasses import dataclass, field, make_dataclass
from pathlib import Path
from typing import Annotated, Literal, Union

import tyro

from actors.launch import BootstrapRunConfig, RunError
from boss.app.episodes_cli import EpisodesCommand
from boss.app.errors import UserError
from boss.app.main_job import MainJobConfig
from boss.app.report import ReportConfig
from boss.app.soak import SoakConfig
from boss.config import (
    BootstrapConfig,
    IQLConfig,
    LLMConfig,
    NetworkConfig,
    PretrainConfig,
    SkillEvalConfig,
    TaskEvalConfig,
)
from boss.envs.scene import Scene, get_scene, scene_names, scene_of
from boss.inputs import check_checkpoint_file, check_dataset_dir, refuse_to_overwrite
from boss.pretrained import SHIPPED

# a scene named on the command line (``boss tasks household``)
SceneName = Annotated[Literal[scene_names()], tyro.conf.Positional]  # type: ignore[valid-type]


def per_scene(make) -> object:
    """One tyro subcommand per registered scene: ``make(scene)`` builds each one's command
    class (a third scene gets its ``boss dataset|bootstrap|report NAME`` from the registry)."""
    return Union[tuple(Annotated[make(get_scene(name)), tyro.conf.subcommand(name)]  # noqa: UP007
                       for name in scene_names())]


def scene_command(scene: Scene, kind: str, fields: list, run_command) -> type:
    """A frozen dataclass command called e.g. ``JacoDatasetCommand``, its help the scene's."""
    return make_dataclass(f"{scene.name.title()}{kind.title()}Command", fields, frozen=True,
                          namespace={"run_command": run_command,
                                     "__doc__": scene.command_help[kind]})


def _dataset_command(scene: Scene) -> type:
    def run_command(self) -> int:
        refuse_to_overwrite(self.out, self.overwrite)  # before the generator's imports
        manifest = scene.generate_dataset(self.out, self.config, overwrite=self.overwrite)
        print(dataset_summary(self.out, manifest, scene.dataset_rows(manifest)))
        return 0

    return scene_command(scene, "dataset", [
        ("out", Annotated[Path, tyro.conf.arg(
            help="Directory to write; it must not exist or be empty (see --overwrite).")]),
        ("config", Annotated[scene.dataset_config, tyro.conf.OmitArgPrefixes],
         field(default=scene.dataset_config())),
        ("overwrite", Annotated[bool, tyro.conf.arg(
            help="Replace an existing dataset at --out (the old one stays until the new one "
                 "is complete).")], field(default=False))], run_command)


@dataclass(frozen=True)
class DatasetCommand:
    """Generate a scene's language-annotated primitive-skill dataset."""

    command: per_scene(_dataset_command)

    def run_command(self) -> int:
        return self.command.run_command()


@dataclass(frozen=True)
class TasksCommand:
    """Print a scene's evaluation suite: its layouts (the household's unseen floorplans, the
    Jaco kitchen's held-out arrangement), their tasks and skill libraries."""

    scene: SceneName
    json: bool = False
    """Print JSON instead of a table."""
    floorplan: str | None = None
    """Only this layout (e.g. unseen-0)."""

    def run_command(self) -> int:
        scene = get_scene(self.scene)
        try:
            text = (json.dumps(scene.suite_dict(self.floorplan), indent=2) if self.json
                    else scene.suite_text(self.floorplan))
        except ValueError as err:
            raise UserError(str(err)) from None
        print(text)
        return 0


@dataclass(frozen=True)
class FloorplansCommand:
    """List a scene's layouts (household floorplans, kitchen table arrangements), or draw one
    with its furniture and objects."""

    scene: SceneName
    show: str | None = None
    """Draw this layout (e.g. train-3 or unseen-0) instead of listing them all."""

    def run_command(self) -> int:
        try:
            print(get_scene(self.scene).layouts_text(self.show))
        except ValueError as err:
            raise UserError(str(err)) from None
        return 0


@dataclass(frozen=True)
class QuickstartCommand:
    """The main job: dataset, IQL pretraining, BOSS and BOSS-Rand bootstrapping on an unseen
    floorplan (local Ray, packaged LLM), zero-shot comparison with No Bootstrap."""

    job: Annotated[MainJobConfig, tyro.conf.OmitArgPrefixes] = MainJobConfig()
    # the shipped policy's sizes: without --pretrain no other is accepted, with it they are
    # what a policy like the shipped one is trained with
    network: Annotated[NetworkConfig, tyro.conf.OmitArgPrefixes] = SHIPPED.network
    llm: LLMConfig = LLMConfig()

    def run_command(self) -> int:
        from boss.app.main_job import comparison_table, run_main_job

        results = run_main_job(self.job, self.network, self.llm)
        print(comparison_table(results))
        first_seed = self.job.seeds[0]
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
        check_dataset_dir(self.dataset)  # before the learner's imports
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
        check_checkpoint_file(self.checkpoint)  # before the learner's imports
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
        check_checkpoint_file(self.checkpoint)  # before the learner's imports
        from boss.zero_shot import check_evaluation, evaluate_tasks, tasks_table
        from learner.checkpoint import evaluate_checkpoint

        check_evaluation(self.eval)  # before an LLM loads for a planner
        planner = None
        if self.eval.planner != "none":
            from llm_service.planner import make_planner

            planner = make_planner(self.eval, self.llm)
        report = evaluate_checkpoint(self.checkpoint, evaluate_tasks, self.eval,
                                     planner=planner)
        print(json.dumps(report, indent=2) if self.json else tasks_table(report))
        return 0



def _prompts(scene: str):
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
    owns gets a line naming the right command (an unknown one fails later, where the run
    looks its scene up, with a line listing the valid ones)."""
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


def _bootstrap_command(scene: Scene) -> type:
    def run_command(self) -> int:
        _check_scene(scene.name, [self.loop.floorplan], "bootstrap", "--floorplan")
        return _bootstrap(self.run, self.loop, self.llm)

    return scene_command(scene, "bootstrap", [
        ("run", Annotated[BootstrapRunConfig, tyro.conf.OmitArgPrefixes]),
        ("loop", Annotated[BootstrapConfig, tyro.conf.OmitArgPrefixes],
         field(default=BootstrapConfig(floorplan=scene.practice_layout,
                                       max_steps_per_primitive=scene.steps_per_skill))),
        ("llm", LLMConfig, field(default=LLMConfig()))], run_command)


@dataclass(frozen=True)
class BootstrapCommand:
    """Skill bootstrapping on Ray: rollout workers, the IQL learner and the LLM actor."""

    command: per_scene(_bootstrap_command)

    def run_command(self) -> int:
        return self.command.run_command()


def _report(report: ReportConfig, llm: LLMConfig) -> int:
    from boss.app.report import run_report
    from boss.app.results import report_markdown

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


def _report_command(scene: Scene) -> type:
    def run_command(self) -> int:
        _check_scene(scene.name, self.report.floorplan_list(), "report", "--floorplans")
        return _report(self.report, self.llm)

    return scene_command(scene, "report", [
        ("report", Annotated[ReportConfig, tyro.conf.OmitArgPrefixes],
         field(default=ReportConfig(**scene.report_defaults))),
        ("llm", LLMConfig, field(default=LLMConfig()))], run_command)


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
        from boss.app.report import publish_report
        from boss.app.results import report_markdown

        results = publish_report(self.report_dir, self.dest, reps=self.bootstrap_reps)
        print(report_markdown(results, results.get("plan")))
        print(f"published {results['cells']} cells into {self.dest} (results.json, table.md, "
              "plan.json, cells/, plots/)")
        return 0


@dataclass(frozen=True)
class CurveReportCommand:
    """Reports of the same methods at several practice budgets as one curve: return and
    whole-task success (IQM, 95 % CI) against the budget and the libraries' chain lengths over
    practice, into OUT/curve.json and OUT/curve.png."""

    report_dirs: Annotated[tuple[Path, ...], tyro.conf.Positional]
    """`boss report` output directories, one per budget (their run directories hold the
    libraries' histories)."""
    out: Path
    """Where curve.json and curve.png go, e.g. a results folder."""

    def run_command(self) -> int:
        from boss.app.curve import budget_curve

        curve = budget_curve(list(self.report_dirs), self.out)
        for entry in curve["methods"].values():
            points = ", ".join(
                f"{b}: return {v['estimate']:.2f} [{v['low']:.2f}, {v['high']:.2f}], success "
                f"{entry['success'].get(b, {}).get('estimate', float('nan')):.2f}"
                for b, v in sorted(entry["return"].items(), key=lambda kv: int(kv[0])))
            print(f"{entry['title']}: {points}")
        print(f"curve over {len(curve['budgets'])} budgets: {self.out / 'curve.json'}, "
              f"{self.out / 'curve.png'}")
        return 0


@dataclass(frozen=True)
class ReportCommand:
    """Every method x floorplan x seed trained and evaluated zero-shot, then the paper's table
    with IQMs and 95 % CIs, the orderings and plots. Resumable: finished cells are skipped.
    `publish` copies a report's small files into a results folder to commit; `curve` sets
    reports at several budgets side by side."""

    command: (per_scene(_report_command)
              | Annotated[PublishReportCommand, tyro.conf.subcommand("publish")]
              | Annotated[CurveReportCommand, tyro.conf.subcommand("curve")])

    def run_command(self) -> int:
        return self.command.run_command()


@dataclass(frozen=True)
class SoakCommand:
    """A chaos soak: a BOSS run (packaged LLM, its workers, LLM replicas and learner ranks on
    Ray) whose processes are SIGKILLed at random for --minutes (a killed driver is resumed),
    then checked: verify, the ledger against the logs, the checkpoint and its replay
    (DIR/soak.json). Exit status 1 when a check fails or an episode was lost."""

    soak: Annotated[SoakConfig, tyro.conf.OmitArgPrefixes] = SoakConfig()

    def run_command(self) -> int:
        from boss.app.soak import run_soak

        report = run_soak(self.soak)
        kills = ", ".join(f"{kind} {n}" for kind, n in report["kills"].items()) or "none"
        print(f"soak: {report['seconds']:.0f} s, {report['kills_total']} kills ({kills}; "
              f"{report['kills_during_checkpoint_write']} during a checkpoint write); "
              f"episodes logged {report['episodes_logged']}, lost {report['episodes_lost']}, "
              f"lost in progress (counted) {report['episodes_lost_in_progress']}; verify "
              f"{'ok' if report['verify']['ok'] else 'FAILED'}; "
              f"{self.soak.out / 'soak.json'}")
        for failure in report["verify"]["failures"]:
            print(f"  {failure}", file=sys.stderr)
        return 0 if report["verify"]["ok"] and report["episodes_lost"] == 0 else 1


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
    | Annotated[SoakCommand, tyro.conf.subcommand("soak")]
)


# ----------------------------------------------------------------------------------------------
# output


def dataset_summary(path: Path, manifest: dict, rows: list[str]) -> str:
    """What `boss dataset SCENE` wrote: the counts and speed, then the scene's own ``rows``."""
    return "\n".join([*_dataset_header(path, manifest), *rows])


def _dataset_header(path: Path, manifest: dict) -> list[str]:
    return [f"dataset: {path}  ({manifest['num_trajectories']} trajectories, "
            f"{manifest['num_transitions']} transitions, "
            f"{manifest['bytes_on_disk'] / 2**20:.1f} MiB, "
            f"{manifest['num_annotations']} distinct annotations)",
            f"generated in {manifest['generation_seconds']:.1f} s: "
            f"{manifest['steps_per_second']:.0f} steps/s, "
            f"{manifest['trajectories_per_second']:.0f} trajectories/s"]


def skills_table(report: dict) -> str:
    where = (f"the {get_scene(report['scene']).title}'s {', '.join(report['arrangements'])} "
             "arrangements"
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
