"""The main job (``boss quickstart``): the whole BOSS pipeline on one machine, small budget.

1. generate the household dataset of primitive skills the shipped policy was pretrained on
   (its content hash is checked against the shipped record);
2. take the shipped 60,000-update IQL policy (``boss.pretrained``; the No Bootstrap agent),
   or with ``--pretrain`` train one on the dataset;
3. with the results instrument (``boss report``), for each of ``seeds``: bootstrap it on an
   unseen floorplan with BOSS (LLM-guided chaining, the packaged LLM) and BOSS-Rand (next
   skill at random, chains named by concatenation, no LLM) on a local Ray, train the matched
   No Bootstrap control offline for as many updates as BOSS made, and evaluate all four
   zero-shot on the floorplan's 10 tasks;
4. print the report's table: IQM with 95 % bootstrap CIs over seeds x tasks, mean ± sd, and
   whether each of the paper's orderings holds (CIs separated) or not.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from boss.app.flags import Seeds
from boss.config import IQLConfig, LLMConfig, NetworkConfig, PracticeBudget, PretrainConfig
from boss.envs.household.spec import DatasetConfig
from boss.pretrained import MAIN_JOB_DATASET, SHIPPED

METHODS = ("no-bootstrap", "no-bootstrap-matched", "boss-rand", "boss")


@dataclass(frozen=True)
class MainJobConfig:
    """Budgets of the main job (defaults: under 30 minutes on 2 cores)."""

    out: Path = MAIN_JOB_DATASET.parent
    """Run directory (dataset/, pretrain/ with --pretrain, report/, results.json)."""
    pretrain: bool = False
    """Pretrain the policy on the dataset (--num-updates, --seed, --num-trajectories) instead
    of starting from the shipped 60,000-update checkpoint (about 18 minutes more on 2 cores
    at the shipped sizes)."""
    num_trajectories: int = SHIPPED.num_trajectories
    """Size of the primitive-skill dataset (without --pretrain: the shipped policy's)."""
    num_updates: int = SHIPPED.updates
    """IQL pretraining updates, with --pretrain."""
    floorplan: str = "unseen-0"
    """Unseen floorplan to bootstrap in and evaluate on."""
    budget: PracticeBudget = PracticeBudget(num_env_steps=8000)
    """Each bootstrapping run's steps over all workers, workers, warm-up and learner mode
    (--num-env-steps, --num-workers, ...)."""
    episodes_per_task: int = 10
    """Zero-shot evaluation episodes per task."""
    seeds: Seeds = (0, 1, 2)
    """Comma-separated seeds of the bootstrapping runs and evaluations (the CIs are over
    these x the floorplan's tasks)."""
    seed: int = SHIPPED.seed
    """Seed of the dataset and, with --pretrain, of the pretraining (without --pretrain: the
    shipped policy's)."""


def run_main_job(job: MainJobConfig, network: NetworkConfig | None = None,
                 llm: LLMConfig | None = None, progress: bool = True) -> dict:
    if not job.pretrain:  # refused in a second: before torch and the learner import
        SHIPPED.check_dataset_settings(job.num_trajectories, job.seed)
        if network is not None and network != SHIPPED.network:
            raise ValueError("network sizes are the shipped checkpoint's; pass --pretrain to "
                             "train other networks")
    from boss.app.report import ReportConfig, run_report
    from boss.data.dataset import dataset_fingerprint
    from boss.envs.household.dataset import generate_dataset
    from learner.pretrain import pretrain

    started = time.perf_counter()
    out = Path(job.out)
    timings = {}
    checkpoint = (out / "pretrain" / "checkpoints" / "latest.pt" if job.pretrain
                  else SHIPPED.verify())
    report_config = ReportConfig(
        out=out / "report", checkpoint=checkpoint, dataset=(out / "dataset").resolve(),
        methods=METHODS, floorplans=(job.floorplan,), seeds=job.seeds, budget=job.budget,
        episodes_per_task=job.episodes_per_task)
    report_config.seed_list()  # an empty --seeds fails before anything runs

    # each stage is skipped when its output from an earlier run of the same job is there
    t = time.perf_counter()
    if not (out / "dataset" / "manifest.json").exists():
        generate_dataset(out / "dataset", DatasetConfig(num_trajectories=job.num_trajectories,
                                                        seed=job.seed))
    if not job.pretrain:  # the shipped policy's offline data, or a clear refusal
        SHIPPED.check_dataset(dataset_fingerprint(out / "dataset"), out / "dataset")
    timings["dataset_s"] = round(time.perf_counter() - t, 1)

    t = time.perf_counter()
    if job.pretrain and not checkpoint.exists():
        pretrain(out / "dataset", out / "pretrain", network or SHIPPED.network, IQLConfig(),
                 PretrainConfig(num_updates=job.num_updates, seed=job.seed), progress=progress)
    timings["pretrain_s"] = round(time.perf_counter() - t, 1)

    t = time.perf_counter()
    report = run_report(report_config, llm or LLMConfig(), progress)
    timings["report_s"] = round(time.perf_counter() - t, 1)
    timings["total_s"] = round(time.perf_counter() - started, 1)
    results = {"config": json.loads(json.dumps(asdict(job), default=str)), "report": report,
               "checkpoint": str(checkpoint), "timings": timings}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


def comparison_table(results: dict) -> str:
    from boss.app.results import orderings_text, table

    report = results["report"]
    plan = report.get("plan", {})
    seeds = sorted({s for e in report["methods"].values() for s in e.get("seeds", [])})
    lines = [f"zero-shot on {', '.join(plan.get('floorplans', []))}: "
             f"{plan.get('episodes_per_task')} episodes per task, seeds "
             f"{', '.join(map(str, seeds))}, {plan.get('num_env_steps')} steps of practice per "
             f"run from the policy at update {plan.get('checkpoint_updates')} "
             f"({results.get('checkpoint')}); return = primitives completed in order",
             f"{report['interval_over']}:",
             table(report, "raw"), "mean ± sd over seeds (each seed's mean over the tasks):",
             table(report, "raw", "mean"),
             "the paper's orderings (holds = CIs separated):",
             orderings_text(report) or "(none)"]
    for entry in report["methods"].values():
        training = entry.get("training") or {}
        if training.get("env_steps_mean"):
            lines.append(f"{entry['title']}: per run {training['episodes_mean']:.0f} episodes, "
                         f"{training['updates_mean']:.0f} updates, library "
                         f"{training['library_size_mean']:.1f} skills, "
                         f"{training['env_steps_mean'] / training['seconds_mean']:.1f} steps/s")
    lines.append(f"timings: {results['timings']}")
    return "\n".join(lines)
