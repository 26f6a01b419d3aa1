import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")  # off-screen rendering; read when mujoco is imported
sys.path.insert(0, str(Path(__file__).parent))  # the shared helpers next to the tests

import pytest  # noqa: E402
from tiny import HOUSEHOLD_PRETRAIN_UPDATES, TINY_NETWORK  # noqa: E402

# One tiny dataset and one tiny pretrained policy per scene, built once per test session and
# shared by every module that needs them.


def _tiny_pretrain(dataset: Path, out: Path, num_updates: int) -> Path:
    from boss.config import IQLConfig, NetworkConfig, PretrainConfig
    from learner.pretrain import pretrain

    pretrain(dataset, out, NetworkConfig(**TINY_NETWORK), IQLConfig(batch_size=16),
             PretrainConfig(num_updates=num_updates, checkpoint_every=num_updates,
                            num_threads=1), progress=False)
    return out / "checkpoints" / "latest.pt"


@pytest.fixture(scope="session")
def household_dataset(tmp_path_factory) -> Path:
    """80 expert trajectories from the training floorplans."""
    from boss.envs.household.dataset import generate_dataset
    from boss.envs.household.spec import DatasetConfig

    out = tmp_path_factory.mktemp("household") / "ds"
    generate_dataset(out, DatasetConfig(num_trajectories=80, num_parallel_envs=16, seed=3),
                     progress=False)
    return out


@pytest.fixture(scope="session")
def household_checkpoint(household_dataset) -> Path:
    """A policy pretrained for a few updates on ``household_dataset`` (untrained in effect:
    tests of the machinery, not of skill)."""
    return _tiny_pretrain(household_dataset, household_dataset.parent / "pre",
                          HOUSEHOLD_PRETRAIN_UPDATES)


@pytest.fixture(scope="session")
def jaco_dataset(tmp_path_factory) -> Path:
    """30 noisy-expert trajectories from the kitchen's training arrangements."""
    from boss.envs.jaco.dataset import generate_dataset
    from boss.envs.jaco.spec import JacoDatasetConfig

    out = tmp_path_factory.mktemp("jaco") / "ds"
    generate_dataset(out, JacoDatasetConfig(num_trajectories=30, seed=4), progress=False)
    return out


@pytest.fixture(scope="session")
def jaco_checkpoint(jaco_dataset) -> Path:
    return _tiny_pretrain(jaco_dataset, jaco_dataset.parent / "pre", 2)


# Fixtures that several test modules share (their helpers are in support.py: no test module
# imports another).


@pytest.fixture(scope="session")
def boss():
    """The ``boss`` command's runner (``support.boss``): ``boss(*args, cwd=None, timeout=600)``
    runs the virtualenv's ``boss`` in a subprocess and returns the finished process, its output
    captured as text."""
    from support import boss as run

    return run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """3 household episodes of the scripted BOSS loop (values, a frame every 4 steps) logged by
    worker 1 in files of 2 episodes: the run directory, and the episodes."""
    from support import HEAT_MUG, PICK_MUG, Scripted, bootstrapper, run_episodes

    from boss.episode_log import EpisodeLogWriter

    script = Scripted(PICK_MUG, {PICK_MUG: HEAT_MUG}, {(PICK_MUG, HEAT_MUG): "Heat the mug."})
    loop = bootstrapper(script)
    loop.frame_every = 4
    loop.log_values = True
    episodes = run_episodes(loop, 3)
    out = tmp_path_factory.mktemp("run")
    writer = EpisodeLogWriter(out / "episodes", worker_id=1, episodes_per_file=2)
    for i, episode in enumerate(episodes):
        writer.write(episode, f"w1-{i:05d}", {"seed": 0, "policy_version": 3 + i,
                                              "library_version": 1})
    writer.close()
    return out, episodes


def pytest_collection_modifyitems(config, items):
    """`-m gpu` tests skip on a machine without CUDA (this one): they are written to run on a
    GPU machine as they are."""
    import torch

    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs a CUDA GPU")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)
