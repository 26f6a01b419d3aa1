"""`boss report` end to end with tiny budgets and the real packaged LLM: cells, resume,
aggregation, artefacts; the --no-llm bootstrapping path; one-line errors."""

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import pytest
from tiny import HOUSEHOLD_PRETRAIN_UPDATES

TINY = ["--seeds", "0,1", "--num-env-steps", "240", "--warmup-episodes", "2",
        "--episodes-per-task", "1",
        "--num-workers", "1", "--envs-per-worker", "2", "--llm.model", "smollm2-135m",
        "--llm.num-samples", "2", "--bootstrap-reps", "200"]
ARTEFACTS = ("plan.json", "results.json", "table.md", "plan_cache.jsonl",
             "plots/returns_by_length.png", "plots/aggregate.png", "plots/library_growth.png",
             "plots/primitives_per_episode.png", "plots/planner_failures.png")


def _hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and "cells" in p.parts}


def _check_report(out: Path, methods: set[str], seeds=(0, 1)):
    import matplotlib.image

    for name in ARTEFACTS:
        assert (out / name).exists(), name
    for name in ARTEFACTS:
        if name.endswith(".png"):  # a drawn figure, not an empty canvas
            image = matplotlib.image.imread(out / name)
            assert min(image.shape[:2]) >= 200 and image[..., :3].std() > 0.05, name
    results = json.loads((out / "results.json").read_text())
    assert set(results["methods"]) == methods
    assert results["cells"] == len(methods) * len(seeds)
    for method in methods:
        for seed in seeds:
            cell = out / "cells" / method / "unseen-0" / f"seed-{seed}" / "eval.json"
            report = json.loads(cell.read_text())
            assert report["method"] == method and report["seed"] == seed
            assert report["episodes_per_task"] == 1 and len(report["tasks"]) == 10
        assert results["methods"][method]["raw"]["return"]["runs"] == len(seeds)
    table = (out / "table.md").read_text()
    assert "Oracle-normalised" in table and "IQM [95 % CI]" in table
    assert "The orderings" in table and "| BOSS |" in table
    assert "Intervals: IQM over" in table
    return results


@pytest.mark.slow  # ~5 min; in CI the quickstart runs the main job's comparison
def test_tiny_report_writes_every_artefact_and_a_rerun_skips_every_cell(
        boss, household_checkpoint, tmp_path):
    out = tmp_path / "report"
    args = ["report", "household", "--out", str(out), "--checkpoint", str(household_checkpoint),
            "--methods", "no-bootstrap-matched,saycan", *TINY]
    first = boss(*args, timeout=900)
    assert first.returncode == 0, first.stderr[-3000:]
    methods = {"boss", "no-bootstrap-matched", "saycan"}
    results = _check_report(out, methods)
    assert "cells: 6 run, 0 already done" in first.stdout
    cell = lambda m, s: json.loads(  # noqa: E731
        (out / "cells" / m / "unseen-0" / f"seed-{s}" / "eval.json").read_text())
    for seed in (0, 1):
        # the matched control got exactly as many IQL updates as the same seed's BOSS run
        boss_updates = cell("boss", seed)["training"]["updates"]
        assert boss_updates > 0
        assert cell("no-bootstrap-matched", seed)["training"]["updates"] == boss_updates
        saycan = cell("saycan", seed)
        assert saycan["planner"]["name"] == "saycan" and saycan["planner"]["plans"] >= 10
        plans = (out / "cells" / "saycan" / "unseen-0" / f"seed-{seed}" / "plans.jsonl")
        assert len(plans.read_text().splitlines()) == saycan["planner"]["plans"]
    plan = json.loads((out / "plan.json").read_text())
    assert plan["num_env_steps"] == 240 and plan["llm"]["model"] == "smollm2-135m"
    assert plan["invocations"][0]["commit"]
    assert plan["checkpoint_updates"] == HOUSEHOLD_PRETRAIN_UPDATES
    assert len(plan["checkpoint_sha256"]) == 64 and len(plan["dataset_sha256"]) == 64
    assert plan["method_settings"]["boss"]["run"]["num_env_steps"] == 240
    assert plan["method_settings"]["saycan"]["evaluation"]["planner"] == "saycan"
    boss_cell = cell("boss", 0)
    assert boss_cell["training"]["verify"] == {"ok": True, "failed": []}
    assert boss_cell["training"]["practice"]["episodes"] == boss_cell["training"]["episodes"]
    for seed in (0, 1):
        saycan = cell("saycan", seed)
        failed = sum(round((1 - t["success_rate"]) * saycan["episodes_per_task"])
                     for t in saycan["tasks"])
        p = saycan["planner"]
        assert p["failures"] == p["planning_failures"] + p["execution_failures"] == failed
    assert {r["claim"] for r in results["orderings"]} == {"BOSS > No Bootstrap (matched)",
                                                          "BOSS > SayCan"}

    before = _hashes(out)
    again = boss(*args, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "cells: 0 run, 6 already done" in again.stdout
    assert _hashes(out) == before  # nothing retrained, re-evaluated or rewritten

    # other budgets in the same directory are refused, with one line, and change nothing
    changed = boss(*[a if a != "240" else "480" for a in args], timeout=300)
    assert changed.returncode == 1
    lines = changed.stderr.strip().splitlines()
    assert len(lines) == 1 and "num_env_steps=240" in lines[0], changed.stderr
    assert _hashes(out) == before

    # a cell whose run was killed before it finished is redone, and only that cell
    killed = out / "cells" / "no-bootstrap-matched" / "unseen-0" / "seed-1"
    (killed / "eval.json").unlink()
    (killed / "train" / "summary.json").unlink()
    (killed / "train" / "stale-file").write_text("left by the killed attempt")
    redo = boss(*args, timeout=600)
    assert redo.returncode == 0, redo.stderr[-3000:]
    assert "cells: 1 run, 5 already done" in redo.stdout
    assert (killed / "eval.json").exists() and not (killed / "train" / "stale-file").exists()
    after = _hashes(out)
    assert {k for k in after if after[k] != before.get(k)} <= {
        k for k in after if k.startswith("cells/no-bootstrap-matched/unseen-0/seed-1/")}

    aggregated = boss("report", "household", "--out", str(out), "--aggregate-only", "--json")
    assert aggregated.returncode == 0, aggregated.stderr[-2000:]
    assert set(json.loads(aggregated.stdout)["methods"]) == methods

    for seed in (0, 1):  # every bootstrapping run's logs agree with what it trained on
        train = out / "cells" / "boss" / "unseen-0" / f"seed-{seed}" / "train"
        verified = boss("episodes", "verify", str(train))
        assert verified.returncode == 0, verified.stdout + verified.stderr

    # a bootstrapping cell whose run was interrupted is resumed, not redone: the run had
    # finished its budget, so nothing more is collected and its logs stay as they were
    resumed = out / "cells" / "boss" / "unseen-0" / "seed-1"
    logs = {p.name: p.read_bytes() for p in (resumed / "train" / "episodes").iterdir()}
    (resumed / "eval.json").unlink()
    summary_path = resumed / "train" / "summary.json"
    summary_path.write_text(json.dumps({**json.loads(summary_path.read_text()),
                                        "status": "interrupted"}))
    continued = boss(*args, timeout=600)
    assert continued.returncode == 0, continued.stderr[-3000:]
    assert "cells: 1 run, 5 already done" in continued.stdout
    assert {p.name: p.read_bytes() for p in (resumed / "train" / "episodes").iterdir()} == logs
    summary = json.loads(summary_path.read_text())
    assert summary["status"] == "complete" and summary["attempt"] == 1
    assert summary["env_steps"] == 0


@pytest.mark.parametrize("args, message", [
    (["--aggregate-only"], "holds no report"),
    (["--checkpoint", "missing.pt"], "does not exist"),
    (["--methods", "boss,alphago"], "unknown method 'alphago'"),
    (["--seeds", "0,one"], "comma-separated integers"),  # malformed: status 2
    (["--seeds", ","], "seeds is empty"),
    (["--floorplans", "unseen-9"], "unseen-9"),
    ([], "--checkpoint is required"),
])
def test_bad_report_input_is_one_line(boss, args, message, tmp_path):
    result = boss("report", "household", "--out", str(tmp_path / "r"), *args, cwd=tmp_path)
    assert result.returncode == (2 if args[:1] == ["--seeds"] else 1)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / "r").exists()


def test_no_llm_with_llm_proposals_is_refused(boss, household_checkpoint, tmp_path):
    result = boss("bootstrap", "household", "--checkpoint", str(household_checkpoint), "--out",
                  str(tmp_path / "run"), "--no-llm")
    assert result.returncode == 1 and "--no-llm needs --next-skill random or oracle" in \
        result.stderr.strip().splitlines()[0]
    assert not (tmp_path / "run").exists()


@pytest.mark.slow  # ~30 s of Ray start-up
def test_no_llm_starts_no_llm_actor(household_checkpoint, tmp_path, monkeypatch):
    import llm_service.actor
    from actors.launch import BootstrapRunConfig, bootstrap
    from boss.config import BootstrapConfig, PracticeBudget

    def refuse(*args, **kwargs):
        raise AssertionError("an LLM actor was started")

    monkeypatch.setattr(llm_service.actor.LLMPool, "__init__", refuse)
    try:
        summary = bootstrap(
            BootstrapRunConfig(checkpoint=household_checkpoint, out=tmp_path / "run",
                               budget=PracticeBudget(num_env_steps=160, num_workers=1,
                                                     envs_per_worker=2),
                               updates_per_episode=1, no_llm=True),
            BootstrapConfig(next_skill="random", max_chain_skills=1), progress=False)
    finally:
        import ray

        ray.shutdown()
    assert summary["llm"] is None and summary["episodes"] >= 1
    assert summary["max_chain_skills"] == 1 and summary["library_size"] == 35
    from boss.episode_log import read_episodes

    assert all(len(e["chain"]) == 1 for e in read_episodes(tmp_path / "run"))


@pytest.mark.slow
def test_every_method_in_a_tiny_report(boss, household_checkpoint, tmp_path):
    from boss.methods import DEFAULT_METHODS

    out = tmp_path / "report"
    result = boss("report", "household", "--out", str(out), "--checkpoint",
                  str(household_checkpoint), *TINY, timeout=1800)
    assert result.returncode == 0, result.stderr[-3000:]
    _check_report(out, set(DEFAULT_METHODS))
    assert "| Oracle |" in (out / "table.md").read_text()
    oracle_summary = json.loads((out / "cells" / "oracle" / "unseen-0" / "seed-0" / "train"
                                 / "summary.json").read_text())
    assert oracle_summary["llm"] is None and oracle_summary["library_size"] == 35


def test_a_plan_from_before_the_cut_vocabulary_resumes_only_with_the_whole_vocabulary(
        household_checkpoint, tmp_path):
    """Runs planned before ``sample_vocab_frequent`` existed sampled from the whole vocabulary:
    resuming them with the new default would mix two proposal distributions in one report."""
    from boss.app.report import ReportConfig, _write_plan
    from boss.config import LLMConfig

    config = ReportConfig(out=tmp_path / "r", checkpoint=household_checkpoint)
    _write_plan(config, LLMConfig(sample_vocab_frequent=-1))
    path = tmp_path / "r" / "plan.json"
    old = json.loads(path.read_text())
    del old["llm"]["sample_vocab_frequent"]
    path.write_text(json.dumps(old))
    only_what_differs = (r"planned with llm=\{.sample_vocab_frequent.: -1\}, "
                         r"this run asks for llm=\{.sample_vocab_frequent.: 32768\}")
    with pytest.raises(ValueError, match=only_what_differs):
        _write_plan(config, LLMConfig())
    assert _write_plan(config, LLMConfig(sample_vocab_frequent=-1))["llm"][
        "sample_vocab_frequent"] == -1


def test_a_plan_records_the_practice_rules_its_runs_resolve_and_still_matches_older_plans(
        household_checkpoint, tmp_path):
    """Plans used to record a bootstrapping method's ``imitate`` as null (the scene's default,
    unsaid) and no ``advantage_steps``; they now record both, and an older plan still
    matches."""
    from boss.app.report import ReportConfig, _write_plan
    from boss.config import LLMConfig

    config = ReportConfig(out=tmp_path / "r", checkpoint=household_checkpoint,
                          methods=("boss", "boss-rand"))
    plan = _write_plan(config, LLMConfig())
    assert {m: s["run"]["imitate"] for m, s in plan["method_settings"].items()} == {
        "boss": "all", "boss-rand": "all"}  # the household's rule, the paper's
    assert plan["method_settings"]["boss"]["run"]["advantage_steps"] == 1
    path = tmp_path / "r" / "plan.json"
    old = json.loads(path.read_text())
    old["method_settings"]["boss"]["run"]["imitate"] = None
    for added in ("advantage_steps", "transport", "num_learners", "learner_device"):  # newer
        del old["method_settings"]["boss"]["run"][added]
    path.write_text(json.dumps(old))
    assert _write_plan(config, LLMConfig())["method_settings"]["boss"]["run"]["imitate"] == "all"
    old["method_settings"]["boss"]["run"]["imitate"] = "successful"  # another rule: refused
    path.write_text(json.dumps(old))
    with pytest.raises(ValueError, match="ran boss with other settings"):
        _write_plan(config, LLMConfig())
    # a report can set both for every bootstrapping cell (chosen on a validation layout)
    chosen = replace(config, out=tmp_path / "chosen", imitate="successful", advantage_steps=15)
    settings = _write_plan(chosen, LLMConfig())["method_settings"]
    assert {(s["run"]["imitate"], s["run"]["advantage_steps"]) for s in settings.values()} == {
        ("successful", 15)}


def test_bad_publish_input_is_one_line(boss, tmp_path):
    result = boss("report", "publish", str(tmp_path / "nothing"), str(tmp_path / "dest"))
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "holds no report" in lines[0], result.stderr
    assert not (tmp_path / "dest").exists()


def test_a_report_takes_the_validation_floorplan(tmp_path):
    """`boss report --floorplans val-0` runs where settings are chosen; a layout without
    tasks is still refused."""
    from boss.app.report import ReportConfig

    config = ReportConfig(out=tmp_path / "r", checkpoint=tmp_path / "c.pt",
                          floorplans=("val-0",))
    assert config.floorplan_list() == ["val-0"]
    with pytest.raises(ValueError, match="has no tasks"):
        ReportConfig(out=tmp_path / "r", checkpoint=tmp_path / "c.pt",
                     floorplans=("train-3",)).floorplan_list()
