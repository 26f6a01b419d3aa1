"""The Jaco kitchen's dataset: round trip, play chains cut at detector successes, the expert's
success per skill, determinism, the CLI."""

import json

import pytest
import torch

from boss.data.dataset import SkillDataset
from boss.envs.jaco.dataset import ACTION_LAYOUT, SKILL_NAMES, generate_dataset
from boss.envs.jaco.spec import JacoDatasetConfig

SMALL = JacoDatasetConfig(num_trajectories=120, seed=5)


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "jaco"
    generate_dataset(out, SMALL, progress=False)
    return out


def test_round_trip_matches_the_manifest(dataset_dir):
    ds = SkillDataset.load(dataset_dir)
    m = ds.manifest
    assert ds.scene == "jaco" and not ds.discrete_actions
    assert ds.observation_keys == ("ee", "objects", "fingers")
    assert m["num_trajectories"] == len(ds.trajectories) == 120
    assert m["num_transitions"] == len(ds.transitions) == int(ds.trajectories["length"].sum())
    assert ds.transitions["ee"].shape[1:] == (9,) and ds.transitions["objects"].shape[1:] == (13,)
    assert ds.transitions["fingers"].shape[1:] == (6,)
    assert ds.transitions["action"].shape[1:] == (len(ACTION_LAYOUT),)
    assert sum(row["trajectories"] for row in m["skill_types"].values()) == 120
    assert sum(m["action"]["gripper_counts"]) == len(ds.transitions)
    assert ds.scenes == ["train-0", "train-1", "train-2", "train-3"]  # never the held-out one
    assert len(ds.annotations) == m["num_annotations"] >= 12


def test_every_trajectory_is_one_primitive_with_consistent_rows(dataset_dir):
    ds = SkillDataset.load(dataset_dir)
    action = ds.transitions["action"]
    assert action[:, :3].abs().max() <= 1.0
    assert set(action[:, 3].unique().tolist()) <= {0.0, 1.0, 2.0}
    for i in range(len(ds.trajectories)):
        tr = ds.trajectory(i)
        n = len(tr)
        assert (tr["episode"] == i).all()
        assert torch.equal(tr["step"], torch.arange(n, dtype=torch.int32))
        assert (tr["annotation_id"] == tr["annotation_id"][0]).all()
        done = tr["next", "done"].squeeze(-1)
        assert done[-1] and not done[:-1].any()
        success = bool(ds.trajectories["success"][i])
        reward = tr["next", "reward"].squeeze(-1)
        assert reward.sum().item() == float(success) and reward[-1].item() == float(success)
        assert bool(tr["next", "terminated"][-1]) == success
        assert bool(tr["next", "truncated"][-1]) == (not success)
        assert torch.equal(tr["next", "objects"][:-1], tr["objects"][1:])
        # a successful pick ends with the hand closed on the rim: the encoders see the first
        # finger stopped short of the fully closed angle (1.35 rad) that an empty hand reaches
        if success and SKILL_NAMES[int(ds.trajectories["skill_kind"][i])] == "pick bowl":
            assert 0.5 < tr["next", "fingers"][-1][0] < 1.33


def test_play_chains_are_cut_at_successes_and_continue_from_there(dataset_dir):
    ds = SkillDataset.load(dataset_dir)
    t = ds.trajectories
    for i in range(1, len(t)):
        if int(t["chain_episode"][i]) != int(t["chain_episode"][i - 1]):
            assert int(t["position"][i]) == 0 and SKILL_NAMES[int(t["skill_kind"][i])] == \
                "pick bowl"
            continue
        assert bool(t["success"][i - 1]) and int(t["position"][i]) == int(t["position"][i - 1]) + 1
        previous, current = ds.trajectory(i - 1), ds.trajectory(i)
        assert torch.equal(previous["next", "ee"][-1], current["ee"][0])
        # picks and puts alternate
        assert (SKILL_NAMES[int(t["skill_kind"][i])] == "pick bowl") == (int(t["position"][i]) % 2
                                                                        == 0)


def test_the_noisy_expert_still_solves_most_of_every_skill(dataset_dir):
    manifest = json.loads((dataset_dir / "manifest.json").read_text())
    for name, row in manifest["skill_types"].items():
        assert row["trajectories"] >= 10, name
        assert row["expert_success_rate"] >= 0.85, (name, row)


def test_same_seed_same_data(tmp_path):
    small = JacoDatasetConfig(num_trajectories=8, seed=2)
    generate_dataset(tmp_path / "a", small, progress=False)
    generate_dataset(tmp_path / "b", small, progress=False)
    a, b = SkillDataset.load(tmp_path / "a"), SkillDataset.load(tmp_path / "b")
    assert torch.equal(a.transitions["action"], b.transitions["action"])
    assert torch.equal(a.transitions["objects"], b.transitions["objects"])
    assert a.annotations == b.annotations


def test_the_cli_writes_a_dataset_and_refuses_bad_input(tmp_path, capsys):
    from boss.app.cli import main

    out = tmp_path / "ds"
    assert main(["dataset", "jaco", "--out", str(out), "--num-trajectories", "6"]) == 0
    printed = capsys.readouterr().out
    assert "6 trajectories" in printed and "pick bowl" in printed and "gripper commands" in printed
    before = (out / "manifest.json").read_text()
    assert main(["dataset", "jaco", "--out", str(out), "--num-trajectories", "6"]) == 1
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "manifest.json").read_text() == before
    assert main(["dataset", "jaco", "--out", str(tmp_path / "x"), "--noise-levels", "2"]) == 1
    assert "noise_levels" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert json.loads(before)["steps_per_second"] > 0
