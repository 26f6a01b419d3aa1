"""Dataset generation: write/read round trip, consistency of every trajectory, bad input."""

import json

import pytest
import torch

from boss.data.dataset import SkillDataset
from boss.envs.household.dataset import generate_dataset
from boss.envs.household.spec import DatasetConfig

SMALL = DatasetConfig(num_trajectories=150, seed=3, num_parallel_envs=24, noisy_fraction=0.4)


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "household"
    generate_dataset(out, SMALL, progress=False)
    return out


def test_round_trip_matches_the_manifest(dataset_dir):
    ds = SkillDataset.load(dataset_dir)
    m = ds.manifest
    assert m["num_trajectories"] == len(ds.trajectories) == SMALL.num_trajectories
    assert m["num_transitions"] == len(ds.transitions) == int(ds.trajectories["length"].sum())
    assert sum(row["trajectories"] for row in m["skill_types"].values()) == 150
    assert m["num_expert_trajectories"] + m["num_noisy_trajectories"] == 150
    assert m["config"]["seed"] == 3 and m["versions"]["torch"].startswith("2.13")
    assert ds.transitions["view"].shape[1:] == (7, 7, 10)
    assert ds.transitions["action_mask"].dtype == torch.bool
    assert len(ds.annotations) == m["num_annotations"]


def test_every_trajectory_is_contiguous_and_consistent(dataset_dir):
    ds = SkillDataset.load(dataset_dir)
    for i in range(len(ds.trajectories)):
        tr = ds.trajectory(i)
        n = len(tr)
        assert (tr["episode"] == i).all()
        assert torch.equal(tr["step"], torch.arange(n, dtype=torch.int32))
        assert (tr["annotation_id"] == tr["annotation_id"][0]).all()
        reward = tr["next", "reward"].squeeze(-1)
        done = tr["next", "done"].squeeze(-1)
        assert done[-1] and not done[:-1].any()
        success = bool(ds.trajectories["success"][i])
        assert reward.sum().item() == float(success) and reward[-1].item() == float(success)
        assert bool(tr["next", "terminated"][-1]) == success
        # the next observation of a step is the observation of the following step
        assert torch.equal(tr["next", "view"][:-1], tr["view"][1:])
        # the actions taken were feasible in the recorded mask
        assert tr["action_mask"][torch.arange(n), tr["action"]].all()


def test_expert_trajectories_succeed_and_noisy_ones_are_marked(dataset_dir):
    ds = SkillDataset.load(dataset_dir)
    eps = ds.trajectories["epsilon"]
    success = ds.trajectories["success"]
    assert success[eps == 0].all()
    noisy = eps[eps > 0]
    levels = torch.tensor(SMALL.noise_epsilons)
    assert len(noisy) and torch.isclose(noisy[:, None], levels).any(1).all()


def test_torchrl_replay_buffer_samples_the_dataset(dataset_dir):
    ds = SkillDataset.load(dataset_dir)
    batch = ds.replay_buffer(batch_size=32).sample()
    assert batch.batch_size == torch.Size([32])
    assert set(batch.keys()) >= {"view", "action", "action_mask", "annotation_id"}
    assert batch["next", "reward"].shape == (32, 1)


def test_same_seed_same_data(tmp_path, dataset_dir):
    again = tmp_path / "again"
    generate_dataset(again, SMALL, progress=False)
    a, b = SkillDataset.load(dataset_dir), SkillDataset.load(again)
    assert torch.equal(a.transitions["view"], b.transitions["view"])
    assert torch.equal(a.transitions["action"], b.transitions["action"])
    assert a.annotations == b.annotations


def test_existing_dataset_is_never_clobbered(tmp_path):
    out = tmp_path / "ds"
    small = DatasetConfig(num_trajectories=10, num_parallel_envs=4)
    generate_dataset(out, small, progress=False)
    before = (out / "manifest.json").read_text()
    with pytest.raises(FileExistsError, match="--overwrite"):
        generate_dataset(out, small, progress=False)
    assert (out / "manifest.json").read_text() == before
    generate_dataset(out, DatasetConfig(num_trajectories=12, num_parallel_envs=4),
                     overwrite=True, progress=False)
    assert json.loads((out / "manifest.json").read_text())["num_trajectories"] == 12
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


@pytest.mark.parametrize("change, message", [
    (dict(num_trajectories=0), "num_trajectories must be at least 1"),
    (dict(noisy_fraction=1.5), "noisy_fraction"),
    (dict(noise_epsilons=()), "noise_epsilons"),
])
def test_bad_config_is_rejected_before_writing(tmp_path, change, message):
    with pytest.raises(ValueError, match=message):
        generate_dataset(tmp_path / "x", DatasetConfig(**change), progress=False)
    assert not (tmp_path / "x").exists()


def test_missing_or_corrupt_dataset_is_reported_clearly(tmp_path, dataset_dir):
    with pytest.raises(FileNotFoundError, match="not a boss dataset"):
        SkillDataset.load(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "manifest.json").write_text("{not json")
    (broken / "strings.json").write_text("{}")
    with pytest.raises(ValueError, match="not a readable boss dataset"):
        SkillDataset.load(broken)
    manifest = json.loads((dataset_dir / "manifest.json").read_text())
    manifest["format_version"] = 99
    old = tmp_path / "old"
    old.mkdir()
    (old / "manifest.json").write_text(json.dumps(manifest))
    (old / "strings.json").write_text((dataset_dir / "strings.json").read_text())
    with pytest.raises(ValueError, match="regenerate it"):
        SkillDataset.load(old)
    assert manifest["steps_per_second"] > 0
