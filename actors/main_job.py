"""The main job (``boss quickstart``): the whole BOSS pipeline on one machine, small budget.

1. generate a household dataset of primitive skills;
2. pretrain the language-conditioned policy with IQL (the No Bootstrap agent);
3. bootstrap it on an unseen floorplan twice, with the recipes of ``boss.methods``: BOSS
   (LLM-guided chaining, on a local Ray with the packaged LLM) and BOSS-Rand (next skill at
   random, chains named by concatenation, no LLM);
4. evaluate No Bootstrap, BOSS-Rand and BOSS zero-shot on the floorplan's 10 tasks with the
   same function, and print the comparison.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from boss.config import DatasetConfig, IQLConfig, LLMConfig, NetworkConfig, PretrainConfig
from boss.methods import METHODS


@dataclass(frozen=True)
class MainJobConfig:
    """Budgets of the main job (defaults: about 20 minutes on 2 cores)."""

    out: Path = Path("runs/quickstart")
    """Run directory (dataset/, pretrain/, boss/, boss-rand/, results.json)."""
    num_trajectories: int = 10_000
    """Size of the primitive-skill dataset."""
    num_updates: int = 15_000
    """IQL pretraining updates (the full-size run in the README uses 60,000)."""
    floorplan: str = "unseen-0"
    """Unseen floorplan to bootstrap in and evaluate on."""
    num_env_steps: int = 3000
    """Bootstrapping budget per method, environment steps over all workers."""
    num_workers: int = 2
    """Rollout workers per bootstrapping run."""
    warmup_episodes: int = 50
    """Episodes a bootstrapping run stores before its first update (the paper's 50)."""
    episodes_per_task: int = 5
    """Zero-shot evaluation episodes per task."""
    seed: int = 0


def run_main_job(job: MainJobConfig, network: NetworkConfig | None = None,
                 llm: LLMConfig | None = None, progress: bool = True) -> dict:
    from actors.report import bootstrap_method
    from boss.config import TaskEvalConfig
    from boss.data.household_dataset import generate_dataset
    from boss.models.language import LanguageEmbedder, default_cache_dir
    from boss.zero_shot import evaluate_tasks
    from learner.pretrain import evaluate_checkpoint, pretrain

    started = time.perf_counter()
    out = Path(job.out)
    timings = {}

    # each stage is skipped when its output from an earlier run of the same job is there
    t = time.perf_counter()
    if not (out / "dataset" / "manifest.json").exists():
        generate_dataset(out / "dataset", DatasetConfig(num_trajectories=job.num_trajectories,
                                                        seed=job.seed))
    timings["dataset_s"] = round(time.perf_counter() - t, 1)

    t = time.perf_counter()
    pretrained = out / "pretrain" / "checkpoints" / "latest.pt"
    if not pretrained.exists():
        pretrain(out / "dataset", out / "pretrain", network or NetworkConfig(), IQLConfig(),
                 PretrainConfig(num_updates=job.num_updates, seed=job.seed), progress=progress)
    timings["pretrain_s"] = round(time.perf_counter() - t, 1)

    checkpoints = {"No Bootstrap": pretrained}
    runs = {}
    for method in (METHODS["boss-rand"], METHODS["boss"]):
        t = time.perf_counter()
        run_dir = out / method.name
        summary = _summary_of(run_dir, method)
        if summary is None:
            shutil.rmtree(run_dir, ignore_errors=True)  # an interrupted earlier attempt
            summary = bootstrap_method(method, pretrained, run_dir, job.floorplan, job.seed,
                                       llm or LLMConfig(), progress,
                                       num_workers=job.num_workers,
                                       num_env_steps=job.num_env_steps,
                                       warmup_episodes=job.warmup_episodes)
        runs[method.title] = summary
        checkpoints[method.title] = run_dir / "checkpoints" / "latest.pt"
        timings[f"{method.name}_s"] = round(time.perf_counter() - t, 1)

    t = time.perf_counter()
    eval_config = TaskEvalConfig(floorplan=job.floorplan, episodes_per_task=job.episodes_per_task,
                                 seed=job.seed)
    embed = LanguageEmbedder(default_cache_dir()).embed  # one sentence model for all three
    evaluation = {name: evaluate_checkpoint(checkpoint, evaluate_tasks, eval_config, embed)
                  for name, checkpoint in checkpoints.items()}
    timings["evaluation_s"] = round(time.perf_counter() - t, 1)
    timings["total_s"] = round(time.perf_counter() - started, 1)
    results = {"config": json.loads(json.dumps(asdict(job), default=str)),
               "evaluation": evaluation, "bootstrap": runs, "timings": timings}
    (out / "results.json").write_text(json.dumps(results, indent=2))
    return results


def _summary_of(run_dir: Path, method) -> dict | None:
    """The finished run an earlier main job left in ``run_dir``, if it followed ``method``'s
    recipe (runs from before BOSS-Rand stopped using the LLM do not)."""
    path = run_dir / "summary.json"
    if not path.exists():
        return None
    summary = json.loads(path.read_text())
    if "llm" not in summary or (summary["llm"] is None) != method.no_llm:
        return None
    return summary


def comparison_table(results: dict) -> str:
    evaluation = results["evaluation"]
    lengths = sorted({k for r in evaluation.values() for k in r["by_length"]}, key=int)
    first = next(iter(evaluation.values()))
    lines = [f"zero-shot on {first['floorplan']} ({first['episodes_per_task']} episodes per "
             "task; return = primitives completed in order)",
             f"{'method':<14}{'return':>8}{'success':>9}  " + "  ".join(
                 f"len{n:>2}" for n in lengths)]
    for name, r in evaluation.items():
        lines.append(f"{name:<14}{r['mean_return']:>8.3f}{r['success_rate']:>9.1%}  " + "  ".join(
            f"{r['by_length'][n]['mean_return']:>5.2f}" for n in lengths))
    for name, s in results["bootstrap"].items():
        lines.append(f"{name}: {s['episodes']} episodes, {s['env_steps']} steps, library "
                     f"{s['library_size']} skills, {s['env_steps_per_s']} steps/s; logs in "
                     f"{s['episode_logs']}")
    lines.append(f"timings: {results['timings']}")
    return "\n".join(lines)
