"""`boss pretrain` and `boss eval-skills` through the real CLI, with the real sentence model."""

import json
from pathlib import Path

import pytest
import support
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tiny import TINY_NETWORK_FLAGS as TINY

from boss.pretrained import SHIPPED


def pretrain(household_dataset, run, *extra):
    return support.boss("pretrain", "--dataset", str(household_dataset), "--out", str(run),
                        *TINY, "--checkpoint-every", "20", "--log-every", "10", *extra)


@pytest.mark.slow  # ~1.5 min
def test_pretrain_resume_and_evaluate(boss, household_dataset, tmp_path):
    run = tmp_path / "run"
    first = pretrain(household_dataset, run, "--num-updates", "40", "--expectile", "0.7")
    assert first.returncode == 0, first.stderr
    summary = json.loads(first.stdout.strip().splitlines()[-1])
    assert summary["updates"] == 40 and summary["updates_per_s"] > 0
    config = json.loads((run / "config.json").read_text())
    assert config["iql"]["expectile"] == 0.7 and config["network"]["hidden"] == 32
    checkpoint = run / "checkpoints" / "latest.pt"
    assert checkpoint.is_file()
    events = EventAccumulator(str(run / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/loss_actor", "train/loss_qvalue", "train/loss_value", "train/value_mean",
            "train/q_mean", "train/advantage_mean", "train/lr", "perf/updates_per_s"} <= tags

    again = pretrain(household_dataset, run, "--num-updates", "60")
    assert again.returncode == 1 and "--resume" in again.stderr
    resumed = pretrain(household_dataset, run, "--num-updates", "60", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads(resumed.stdout.strip().splitlines()[-1])
    assert summary["updates"] == 60 and summary["updates_this_run"] == 20

    wrong = boss("pretrain", "--dataset", str(household_dataset), "--out", str(run), "--resume",
                 "--num-updates", "80", "--hidden", "64", "--channels", "8",
                 "--language-hidden", "8")
    assert wrong.returncode == 1 and "trained with hidden=32" in wrong.stderr

    good = checkpoint.read_bytes()
    broken = pretrain(household_dataset, run, "--num-updates", "100", "--resume", "--lr", "1e30")
    assert broken.returncode == 1
    errors = [line for line in broken.stderr.splitlines() if line.startswith("boss: error")]
    assert len(errors) == 1 and "non-finite loss" in errors[0]
    assert broken.stderr.strip().splitlines()[-1] == errors[0]  # after the progress bar
    assert checkpoint.read_bytes() == good  # the last good checkpoint survives

    report = boss("eval-skills", "--checkpoint", str(checkpoint), "--episodes", "2",
                  "--floorplans", "unseen", "--json")
    assert report.returncode == 0, report.stderr
    report = json.loads(report.stdout)
    assert report["floorplans"] == "unseen" and report["updates"] == 60
    assert len(report["skill_types"]) == 7
    assert all(row["episodes"] + report["setup_failures"] >= 2
               for row in report["skill_types"].values())
    table = boss("eval-skills", "--checkpoint", str(checkpoint), "--episodes", "1")
    assert table.returncode == 0 and "mean over skill types" in table.stdout
    validation = boss("eval-skills", "--checkpoint", str(checkpoint), "--floorplans",
                      "validation", "--episodes", "1", "--json")
    assert validation.returncode == 0, validation.stderr  # the household's val-0
    assert json.loads(validation.stdout)["floorplans"] == "validation"


@pytest.mark.parametrize("setup, args, message", [
    ("missing", ["pretrain", "--dataset", "nowhere", "--out", "r"], "not a boss dataset"),
    ("corrupt", ["eval-skills", "--checkpoint", "bad.pt"], "corrupt or not a checkpoint"),
    # text bytes reach the unpickler, whose memo lookup fails (once a 38-line KeyError)
    ("junk", ["bootstrap", "household", "--checkpoint", "junk.pt", "--out", "r"],
     "corrupt or not a checkpoint"),
    ("truncated", ["eval-skills", "--checkpoint", "cut.pt"], "corrupt or not a checkpoint"),
    ("directory", ["bootstrap", "household", "--checkpoint", ".", "--out", "r"],
     "is a directory, not a checkpoint file"),
    ("none", ["eval-skills", "--checkpoint", "absent.pt"], "does not exist"),
])
def test_bad_inputs_exit_1_with_one_line(boss, tmp_path, setup, args, message):
    (tmp_path / "bad.pt").write_bytes(b"\x00" * 100)
    (tmp_path / "junk.pt").write_bytes(b"junkjunkjunk" * 100)
    (tmp_path / "cut.pt").write_bytes(SHIPPED.verify().read_bytes()[:100_000])
    result = boss(*args, cwd=tmp_path)
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr


@pytest.mark.slow  # ~1 min; the kitchen's end-to-end test pretrains and evaluates in CI
def test_jaco_pretrain_resume_and_evaluate_skills(boss, jaco_dataset, household_dataset, tmp_path):
    """The hybrid-action path: the checkpoint records its scene and the gripper weights from
    the dataset's command counts, resumes, and `boss eval-skills` evaluates every primitive
    in the kitchen."""
    from learner.iql import inverse_frequency_weights

    run = tmp_path / "jaco"
    first = pretrain(jaco_dataset, run, "--num-updates", "30")
    assert first.returncode == 0, first.stderr
    config = json.loads((run / "config.json").read_text())
    counts = json.loads((jaco_dataset / "manifest.json").read_text())["action"]["gripper_counts"]
    assert config["scene"] == "jaco"
    # absolute, so that runs started elsewhere (a report in another directory) find the data
    assert Path(config["dataset"]["path"]) == jaco_dataset.resolve()
    assert tuple(config["gripper_weights"]) == inverse_frequency_weights(counts)
    assert config["gripper_weights"][2] > config["gripper_weights"][1]  # close is the rarest
    resumed = pretrain(jaco_dataset, run, "--num-updates", "40", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads(resumed.stdout.strip().splitlines()[-1])["updates_this_run"] == 10

    household_data = pretrain(household_dataset, run, "--num-updates", "50", "--resume")
    assert household_data.returncode == 1
    assert "holds a jaco policy but the dataset is the household's" in household_data.stderr

    checkpoint = str(run / "checkpoints" / "latest.pt")
    table = boss("eval-skills", "--checkpoint", checkpoint, "--episodes", "2",
                 "--max-steps-per-skill", "4")
    assert table.returncode == 0, table.stderr
    assert "Jaco kitchen's train-0, train-1, train-2, train-3 arrangements" in table.stdout
    report = boss("eval-skills", "--checkpoint", checkpoint, "--episodes", "2",
                  "--max-steps-per-skill", "4", "--floorplans", "unseen", "--greedy", "--json")
    assert report.returncode == 0, report.stderr
    report = json.loads(report.stdout)
    assert report["arrangements"] == ["eval"] and report["max_steps_per_skill"] == 4
    assert set(report["skill_types"]) == {"pick bowl", "put bowl in sink", "put bowl in rack",
                                          "put bowl on plate"}
    # the expert's setup (a pick before each put) succeeded, so every episode counts
    assert report["setup_failures"] == 0
    assert all(row["episodes"] == 2 for row in report["skill_types"].values())
    validation = boss("eval-skills", "--checkpoint", checkpoint, "--episodes", "1",
                      "--max-steps-per-skill", "4", "--floorplans", "validation", "--json")
    assert validation.returncode == 0, validation.stderr
    assert json.loads(validation.stdout)["arrangements"] == ["val"]


def test_the_seed_fixes_the_initial_weights_and_so_the_whole_run(household_dataset, tmp_path):
    """Two runs with one seed write the same weights; the seed used to be set only after the
    networks were built, so their initialisation (and every update after it) differed."""
    import torch
    from tiny import TINY_NETWORK

    from boss.config import IQLConfig, NetworkConfig, PretrainConfig
    from learner.pretrain import pretrain as train

    def weights(name: str, seed: int) -> dict:
        out = tmp_path / name
        train(household_dataset, out, NetworkConfig(**TINY_NETWORK), IQLConfig(batch_size=16),
              PretrainConfig(num_updates=3, checkpoint_every=3, num_threads=1, seed=seed),
              progress=False)
        return torch.load(out / "checkpoints" / "latest.pt", weights_only=False)["learner"]

    def equal(a, b) -> bool:
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
        return torch.equal(a, b) if torch.is_tensor(a) else a == b

    first = weights("a", 0)
    assert equal(first, weights("b", 0))
    assert not equal(first["critic_trunk"], weights("c", 1)["critic_trunk"])
