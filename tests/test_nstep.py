"""The actor's n-step advantage (learner/nstep.py): the fields of a label's rows, the same
fields for the offline dataset's rows, and an actor that imitates what succeeded where the
one-step advantage cannot tell rows apart."""

import pytest
import torch
from support import TINY
from tensordict import TensorDict

from boss.config import IQLConfig
from boss.data.dataset import SkillDataset
from learner.iql import IQLLearner
from learner.nstep import label_nstep


def _reference(reward, terminated, i, steps, gamma):
    """The n-step terms of row ``i`` by the definition: the m rows from i within the label."""
    m = min(steps, len(reward) - i)
    total = sum(gamma ** k * float(reward[i + k]) for k in range(m))
    j = i + m - 1
    return total, gamma ** m * (1.0 - float(terminated[j])), j


@pytest.mark.parametrize("steps", [1, 3, 8])
def test_a_labels_rows_get_the_n_step_return_its_discount_and_the_bootstrap_observation(steps):
    g = torch.Generator().manual_seed(steps)
    n, gamma = 6, 0.9
    reward = (torch.rand(n, 1, generator=g) < 0.4).float()
    terminated = torch.zeros(n, 1, dtype=torch.bool)
    terminated[-1] = True
    rows = {"ee": torch.randn(n, 1, 3, generator=g),
            "next": {"ee": torch.randn(n, 1, 3, generator=g), "reward": reward,
                     "terminated": terminated}}  # a worker's plain rows (learner.rows)
    out = label_nstep(rows, steps, gamma, ("ee",))
    for i in range(n):
        ret, discount, j = _reference(reward[:, 0], terminated[:, 0], i, steps, gamma)
        assert out["nstep_return"][i].item() == pytest.approx(ret)
        assert out["nstep_discount"][i].item() == pytest.approx(discount)
        assert torch.equal(out["nstep"]["ee"][i], rows["next"]["ee"][j])
    assert out["nstep_discount"][-1] == 0  # the label's terminal row bootstraps nothing


@pytest.mark.parametrize("history", [1, 3])
def test_offline_rows_get_the_same_fields_within_their_trajectory(jaco_dataset, history):
    from boss.models.language import LanguageTable
    from learner.replay import MixedReplay

    class NoEmbedder:
        def embed(self, texts):
            return torch.zeros(len(texts), 384)

    dataset = SkillDataset.load(jaco_dataset)
    replay = MixedReplay(dataset, LanguageTable(NoEmbedder()), batch_size=64, history=history,
                         advantage_steps=5, gamma=0.97)
    torch.manual_seed(0)
    assert replay.sample()["nstep", "fingers"].shape == (64, history, 6)
    index = torch.randint(len(dataset.transitions), (64,))
    rows = replay.offline.storage[index]
    batch = replay._offline_rows(rows, index)
    replay._add_offline_nstep(batch, rows, index)
    start = dataset.trajectories["start"]
    for i, row in enumerate(index.tolist()):
        episode = int(dataset.transitions["episode"][row])
        trajectory = dataset.trajectory(episode)
        t = row - int(start[episode])
        ret, discount, j = _reference(trajectory["next", "reward"][:, 0],
                                      trajectory["next", "terminated"][:, 0], t, 5, 0.97)
        assert batch["nstep_return"][i].item() == pytest.approx(ret, abs=1e-6)
        assert batch["nstep_discount"][i].item() == pytest.approx(discount, abs=1e-6)
        assert torch.equal(batch["nstep", "ee"][i, -1], trajectory["next", "ee"][j])
        if history > 1:  # the frame before is the end row's own observation
            assert torch.equal(batch["nstep", "ee"][i, -2], trajectory["ee"][j])


def _two_outcome_batch(n: int) -> TensorDict:
    """Rows of one state: half took +0.8 on x and their label then succeeded (reward 1 within
    the n steps), half took -0.8 and failed; one-step rewards are all 0, so IQL's one-step
    advantage is the same for both."""
    good = torch.arange(n) % 2 == 0
    action = torch.zeros(n, 4)
    action[:, 0] = torch.where(good, 0.8, -0.8)
    action[:, 3] = 1.0  # stay
    obs = {"ee": torch.zeros(n, 1, 9), "objects": torch.zeros(n, 1, 13),
           "fingers": torch.zeros(n, 1, 6)}
    return TensorDict({**obs, "language": torch.zeros(n, 384), "action": action,
                       "nstep_return": good.float(), "nstep_discount": torch.zeros(n),
                       "nstep": obs,
                       "next": {**obs, "language": torch.zeros(n, 384),
                                "reward": torch.zeros(n, 1),
                                "done": torch.zeros(n, 1, dtype=torch.bool),
                                "terminated": torch.zeros(n, 1, dtype=torch.bool)}},
                      batch_size=[n])


@pytest.mark.parametrize("steps, expected", [(1, 0.0), (10, 0.8)])
def test_the_n_step_advantage_makes_the_actor_imitate_what_succeeded(steps, expected):
    torch.manual_seed(0)
    learner = IQLLearner.of("jaco", TINY, IQLConfig(lr=3e-3, weight_decay=0.0,
                                                    advantage_steps=steps))
    batch = _two_outcome_batch(128)
    for _ in range(200):
        learner.update(batch)
    terms = learner.actor_row_terms(batch)
    good = batch["nstep_return"] > 0
    if steps > 1:
        assert terms["weight"][good].mean() > 10 * terms["weight"][~good].mean()
    loc, _, _ = learner.policy_outputs(batch["ee"], batch["objects"], batch["fingers"],
                                       batch["language"])
    assert loc[:, 0].mean().item() == pytest.approx(expected, abs=0.15)
