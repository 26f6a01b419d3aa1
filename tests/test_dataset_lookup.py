"""How a checkpoint finds its offline dataset on a machine it was not made on: by the path it
names, else by the content hash it records (the main job's dataset), and the shipped policy's
data is regenerated when it is nowhere."""

import json
from pathlib import Path

import pytest

import boss.pretrained as pretrained
from boss.config import DatasetRef
from boss.data.dataset import dataset_fingerprint
from boss.envs.household.dataset import generate_dataset
from boss.envs.household.spec import DatasetConfig
from boss.pretrained import MAIN_JOB_DATASET, dataset_for


def test_a_given_dataset_and_the_named_one_come_first(household_dataset, tmp_path):
    ref = DatasetRef(str(household_dataset), 80, 3, dataset_fingerprint(household_dataset))
    assert dataset_for(ref, tmp_path / "given") == tmp_path / "given"
    assert dataset_for(ref) == household_dataset


def test_a_dataset_that_is_gone_is_found_by_its_content_hash(household_dataset, tmp_path,
                                                            monkeypatch):
    monkeypatch.chdir(tmp_path)
    ref = DatasetRef("/machine/that/made/it", 80, 3, dataset_fingerprint(household_dataset))
    with pytest.raises(FileNotFoundError, match=r"/machine/that/made/it \(content "
                                                r"[0-9a-f]{12}\) is not on this machine; "
                                                r"pass --dataset"):
        dataset_for(ref)
    MAIN_JOB_DATASET.parent.mkdir(parents=True)
    MAIN_JOB_DATASET.symlink_to(household_dataset)
    assert dataset_for(ref) == MAIN_JOB_DATASET
    unknown = DatasetRef("", 80, 3, "")
    with pytest.raises(FileNotFoundError, match="not on this machine; pass --dataset"):
        dataset_for(unknown)


def test_the_shipped_policys_dataset_is_regenerated_when_it_is_nowhere(tmp_path, monkeypatch,
                                                                       capfd):
    config = DatasetConfig(num_trajectories=40, seed=7)
    generate_dataset(tmp_path / "made", config, progress=False)
    want = dataset_fingerprint(tmp_path / "made")
    record = {**pretrained.SHIPPED.record, "dataset": {"num_trajectories": 40, "seed": 7,
                                                       "content_sha256": want}}
    monkeypatch.setattr(type(pretrained.SHIPPED), "record", property(lambda self: record))
    monkeypatch.chdir(tmp_path / "made")  # not where it will be regenerated
    (Path("runs")).mkdir()
    found = dataset_for(DatasetRef("", 40, 7, want))
    assert found == MAIN_JOB_DATASET and dataset_fingerprint(found) == want
    said = [line for line in capfd.readouterr().err.splitlines()
            if line.startswith("boss:")]
    assert said == [f"boss: the shipped policy's dataset is not on this machine; generating "
                    f"it into {MAIN_JOB_DATASET} (about 30 s)"]
    # other data where the main job keeps its dataset is not overwritten
    json.loads((found / "manifest.json").read_text())  # still a dataset
    other = {**record, "dataset": {**record["dataset"], "content_sha256": "0" * 64}}
    monkeypatch.setattr(type(pretrained.SHIPPED), "record", property(lambda self: other))
    with pytest.raises(FileNotFoundError, match="holds other data than the shipped policy's"):
        dataset_for(DatasetRef("", 40, 7, "0" * 64))


def test_the_shipped_checkpoint_names_its_datasets_content():
    from learner.checkpoint import load_learner

    _, config = load_learner(pretrained.SHIPPED.checkpoint)
    assert config.dataset.content_sha256 == \
        pretrained.SHIPPED.record["dataset"]["content_sha256"]
