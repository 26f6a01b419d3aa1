"""The shipped household policy (src/boss/pretrained): its bytes are the recorded ones, it
loads as a ready learner without optimiser state, it is small enough to commit, and the
dataset it was trained on can be regenerated bit for bit (what the main job relies on)."""

import hashlib

import pytest
from tiny import HOUSEHOLD_PRETRAIN_UPDATES

from boss.config import NetworkConfig
from boss.data.dataset import content_sha256, dataset_fingerprint
from boss.envs.household.dataset import generate_dataset
from boss.envs.household.spec import DatasetConfig
from boss.pretrained import SHIPPED
from learner.checkpoint import load_learner


def test_the_shipped_checkpoint_is_the_recorded_file_and_loads():
    path = SHIPPED.checkpoint
    record = SHIPPED.record
    assert path.stat().st_size <= 12 * 2**20 and record["bytes"] == path.stat().st_size
    assert hashlib.sha256(path.read_bytes()).hexdigest() == record["sha256"]
    learner, config = load_learner(path)
    assert learner.step == SHIPPED.updates == 60_000
    assert config.scene == "household" and config.network == SHIPPED.network
    assert SHIPPED.network != NetworkConfig()  # the cheaper sizes chosen on val-0
    assert learner.num_parameters() == record["parameters"]
    # the slim file names no path of the machine it was made on, only its data's content
    assert config.dataset.path == "" and config.dataset.content_sha256 == \
        record["dataset"]["content_sha256"]
    assert (config.dataset.num_trajectories, config.dataset.seed) == (
        SHIPPED.num_trajectories, SHIPPED.seed)
    state = learner.state_dict()
    assert all(len(v) == 0 for v in state["optimizer"]["state"].values()) or \
        not state["optimizer"]["state"]  # a fresh AdamW: no moments yet
    assert record["command"]  # how it was made, for the README


def test_the_main_job_refuses_data_the_shipped_policy_was_not_trained_on():
    SHIPPED.check_dataset_settings(SHIPPED.num_trajectories, SHIPPED.seed)
    with pytest.raises(ValueError, match="--pretrain"):
        SHIPPED.check_dataset_settings(80, SHIPPED.seed)
    with pytest.raises(ValueError, match="not the dataset the shipped policy"):
        SHIPPED.check_dataset("0" * 64, "somewhere")


def test_a_dataset_regenerated_with_the_same_settings_has_the_same_content(tmp_path):
    config = DatasetConfig(num_trajectories=120, seed=5, num_parallel_envs=16)
    generate_dataset(tmp_path / "a", config, progress=False)
    generate_dataset(tmp_path / "b", config, progress=False)
    generate_dataset(tmp_path / "c", DatasetConfig(num_trajectories=120, seed=6,
                                                   num_parallel_envs=16), progress=False)
    a = dataset_fingerprint(tmp_path / "a")
    assert a == content_sha256(tmp_path / "a")  # the manifest's record is the content's hash
    assert a == dataset_fingerprint(tmp_path / "b")
    assert a != dataset_fingerprint(tmp_path / "c")


def test_a_slim_checkpoint_drops_only_the_optimiser_and_training_continues_from_it(
        boss, household_checkpoint, tmp_path):
    import json

    import torch

    from boss.checkpoint import load_checkpoint, trained_config
    from boss.config import PretrainConfig
    from learner.pretrain import pretrain

    slim = tmp_path / "slim.pt"
    made = boss("checkpoint", "slim", str(household_checkpoint), str(slim))
    assert made.returncode == 0, made.stderr
    assert json.loads(made.stdout)["updates"] == HOUSEHOLD_PRETRAIN_UPDATES
    full, small = load_checkpoint(household_checkpoint), load_checkpoint(slim)
    assert "optimizer" in full["learner"] and "optimizer" not in small["learner"]
    assert small["optimizer_dropped"]
    # no path of this machine in what is shipped: the dataset is found by its content hash
    dataset = full["config"]["dataset"]
    assert dataset["content_sha256"] == dataset_fingerprint(dataset["path"])
    assert small["config"] == {**full["config"], "dataset": {**dataset, "path": ""}}
    for key, value in full["learner"]["loss"].items():
        assert torch.equal(value, small["learner"]["loss"][key])
    assert torch.equal(full["rng"]["torch"], small["rng"]["torch"])
    assert slim.stat().st_size < household_checkpoint.stat().st_size
    info = boss("checkpoint", "info", str(slim))
    assert info.returncode == 0 and json.loads(info.stdout)["optimizer"] is False
    # the matched control's way on: more offline updates from the slim weights, fresh AdamW
    saved = trained_config(small, slim)
    summary = pretrain(dataset["path"], tmp_path / "more", saved.network, saved.iql,
                       PretrainConfig(num_updates=25, checkpoint_every=10**9),
                       progress=False, init_from=slim)
    assert summary["updates_this_run"] == 5
    again = boss("checkpoint", "slim", str(slim), str(tmp_path / "again.pt"))
    assert again.returncode == 1 and "no optimiser state" in again.stderr
