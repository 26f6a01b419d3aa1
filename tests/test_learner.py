"""IQL learner: configuration wiring, TorchRL behaviour it relies on, both action-space paths,
checkpoints, replay mixing and history stacking."""

import pickle
import time

import numpy as np
import pytest
import torch
from support import TINY, household_batch
from tensordict import TensorDict
from tiny import TINY_NETWORK

from boss.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from boss.config import IQLConfig, NetworkConfig
from boss.envs.household.spec import DatasetConfig
from boss.envs.scene import get_scene
from learner.acting import ActingNetworks
from learner.iql import IQLLearner, NonFiniteLossError


def test_non_default_config_values_reach_the_loss_and_optimiser():
    iql = IQLConfig(expectile=0.65, beta=2.5, gamma=0.9, polyak=0.02, lr=3e-4,
                    weight_decay=0.05, q_loss="smooth_l1")
    network = NetworkConfig(hidden=24, channels=4, language_hidden=8, dropout=0.25, history=3)
    learner = IQLLearner.of("household", network, iql)
    loss = learner.loss
    assert loss.expectile == 0.65 and loss.temperature == 2.5
    assert loss.loss_function == "smooth_l1"
    assert float(loss.value_estimator.gamma) == pytest.approx(0.9)
    assert learner.target_updater.eps == pytest.approx(1 - 0.02)
    group = learner.optimizer.param_groups[0]
    assert group["lr"] == 3e-4 and group["weight_decay"] == 0.05
    dropouts = [m.p for m in [*learner.policy.modules(), *learner.critic_trunk.modules(),
                              *loss.value_network.modules()] if isinstance(m, torch.nn.Dropout)]
    assert dropouts and set(dropouts) == {0.25}
    assert learner.policy.encoder.history == 3 and learner.critic_trunk.output_dim == 24
    learner.update(household_batch(history=3))  # the history axis really feeds the nets


def test_torchrl_clips_the_advantage_weight_at_100():
    """The paper's advantage clipping [0, 100] is TorchRL's hard-coded clamp: pin it."""
    learner = IQLLearner.of("household", TINY, IQLConfig(beta=1000.0))
    learner.policy.eval()  # no dropout, so both log-likelihoods below are the same
    batch = household_batch()
    td = learner._with_features(batch)
    log_prob = learner.loss.actor_network.get_dist(td).log_prob(td["action"]).detach()
    with torch.no_grad():
        # make every advantage huge: the weight must saturate at exactly 100
        for params in (learner.loss.target_qvalue_network_params,):
            params.apply(lambda p: p.data.fill_(0.0))
            params["module", "4", "bias"].data.fill_(10.0)
    loss, _ = learner.loss.actor_loss(td)
    assert loss.item() == pytest.approx((-100.0 * log_prob).mean().item(), rel=1e-5)
    learner._mode(training=False)
    fused = learner.losses(batch)["loss_actor"]  # boss's own assembly clips the same way
    assert fused.item() == pytest.approx((-100.0 * log_prob).mean().item(), rel=1e-5)


@pytest.mark.parametrize("scene", ["household", "jaco", "household-shared-trunk"])
@pytest.mark.parametrize("imitate", ["all", "successful"])
def test_the_fused_losses_equal_torchrl_s_three_loss_calls(scene, imitate):
    """``losses`` computes the target Q heads and V(s) once for all three terms; without
    dropout (the one thing the shared evaluation changes) it must be TorchRL's loss, for
    both action spaces and for a household policy on the critic's trunk, after some training
    (so the heads are not at their initial values)."""
    torch.manual_seed(0)
    network = TINY
    if scene == "household-shared-trunk":
        scene, network = "household", NetworkConfig(**{**TINY_NETWORK, "shared_trunk": True})
    learner = IQLLearner.of(scene, network, IQLConfig(imitate=imitate))
    batch = household_batch(32) if scene == "household" else _jaco_batch(
        32, torch.Generator().manual_seed(0))
    batch["label_success"] = (torch.arange(32) % 3 > 0).float()
    for _ in range(5):
        learner.update(batch)
    learner._mode(training=False)
    fused, reference = learner.losses(batch), learner.torchrl_losses(batch)
    for key, value in reference.items():
        assert fused[key].item() == pytest.approx(value.item(), rel=1e-5, abs=1e-6), key
    # and so are the gradients (TorchRL's continuous value loss differentiates its
    # expectile target min Q_target(s, a) into the shared trunk; boss keeps that, see README)
    grads = []
    for terms in (fused, reference):
        learner.optimizer.zero_grad(set_to_none=True)
        sum(terms.values()).backward()
        grads.append({id(p): p.grad.clone() for p in learner._params if p.grad is not None})
    assert grads[0].keys() == grads[1].keys()
    for key, grad in grads[0].items():
        assert torch.allclose(grad, grads[1][key], rtol=1e-4, atol=1e-6)


def test_a_policy_on_the_shared_trunk_has_no_encoder_and_never_trains_the_trunk():
    """``shared_trunk``: the policy's one input is the critic trunk's features, detached, so
    the actor loss reaches the policy's own layers and nothing of the trunk; acting runs the
    trunk once under the policy; the acting state carries what a worker needs; the update has
    no halves to overlap."""
    torch.manual_seed(0)
    network = NetworkConfig(**{**TINY_NETWORK, "shared_trunk": True})
    learner = IQLLearner.of("household", network, IQLConfig())
    own = IQLLearner.of("household", TINY, IQLConfig())
    assert learner.policy.encoder is None and own.policy.encoder is not None
    assert learner.num_parameters() < own.num_parameters()
    assert not learner.has_halves and own.has_halves
    learner.run_halves_in_parallel(True)
    assert learner._halves is None  # nothing to overlap: the one-thread update
    batch = household_batch(16)
    learner._mode(training=False)
    terms = learner.losses(batch)
    learner.optimizer.zero_grad(set_to_none=True)
    terms["loss_actor"].backward()
    assert all(p.grad is None for p in learner.critic_trunk.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0
               for p in learner.loss.actor_network_params.values(True, True))
    obs = [batch[k] for k in learner.critic_in_keys]
    with torch.no_grad():
        expected = learner.policy(learner.critic_trunk(*obs))
    assert torch.allclose(learner.policy_outputs(*obs), expected)
    learner.update(batch)
    worker = ActingNetworks(get_scene("household"), network)
    worker.load_acting_state(learner.acting_state())
    assert torch.allclose(worker.policy_outputs(*obs), learner.policy_outputs(*obs))
    assert torch.allclose(worker.state_values({k: batch[k] for k in worker.obs_keys},
                                              batch["language"]), learner.values(batch))


def test_the_kitchen_refuses_a_shared_trunk():
    with pytest.raises(ValueError, match="household network"):
        IQLLearner.of("jaco", NetworkConfig(**{**TINY_NETWORK, "shared_trunk": True}),
                      IQLConfig())


def test_the_kitchens_relative_positions_are_the_objects_seen_from_the_hand_and_the_bowl():
    """``relative_positions``: the encoder sees no table position of an object, only where the
    bowl and the statics are from the hand and the statics from the bowl (moving the whole
    arrangement and the hand together changes none of it); the household refuses it."""
    from boss.envs.jaco.networks import RELATIVE_OBJECTS_DIM, encoder, relative_objects

    ee = torch.tensor([[0.5, 0.1, 0.2, 0, 0, 0, 1, 0, 0]])
    objects = torch.tensor([[0.4, 0.0, 0.05, 0.9, 0.01, 0.02, 0.03,
                             0.6, 0.0, 0.45, -0.3, 0.5, 0.3]])
    relative = relative_objects(ee, objects)
    assert relative.shape == (1, RELATIVE_OBJECTS_DIM)
    expected = [0.9, 0.01, 0.02, 0.03,  # uprightness, velocity
                -0.1, -0.1, -0.15,  # bowl - hand
                0.1, -0.1, -0.05, -0.4, 0.0, 0.2,  # plate, sink, rack - hand (x, y)
                0.2, 0.0, 0.05, -0.3, 0.1, 0.3]  # plate, sink, rack - bowl
    assert torch.allclose(relative, torch.tensor([expected]), atol=1e-6)
    shift = torch.tensor([0.07, -0.04])
    moved_ee, moved = ee.clone(), objects.clone()
    moved_ee[:, :2] += shift
    moved[:, :2] += shift
    moved[:, 7:] += shift.repeat(3)
    assert torch.allclose(relative_objects(moved_ee, moved), relative, atol=1e-6)
    net = encoder(NetworkConfig(**{**TINY_NETWORK, "relative_positions": True}))
    assert net.vector.inp.in_features == 9 + RELATIVE_OBJECTS_DIM + 6  # no table positions
    learner = IQLLearner.of("jaco", NetworkConfig(**{**TINY_NETWORK, "relative_positions": True}),
                            IQLConfig(lr=1e-3))
    learner.update(_jaco_batch(16, torch.Generator().manual_seed(0)))
    with pytest.raises(ValueError, match="kitchen network"):
        IQLLearner.of("household",
                      NetworkConfig(**{**TINY_NETWORK, "relative_positions": True}), IQLConfig())


def _after_updates(scene: str, network: NetworkConfig, halves: bool, n: int = 4,
                   seed: int = 0) -> tuple[list[dict], list[torch.Tensor]]:
    torch.manual_seed(seed)
    learner = IQLLearner.of(scene, network, IQLConfig(imitate="successful", lr=1e-3))
    learner.run_halves_in_parallel(halves)
    batch = household_batch(32) if scene == "household" else _jaco_batch(
        32, torch.Generator().manual_seed(0))
    batch["label_success"] = (torch.arange(32) % 3 > 0).float()
    losses = [learner.update(batch) for _ in range(n)]
    return losses, [p.detach().clone() for p in learner._params]


@pytest.mark.parametrize("scene", ["household", "jaco"])
def test_the_update_in_two_halves_on_two_threads_is_the_one_thread_update(scene):
    """The actor's half on a second thread computes the same losses and takes the same step
    (without dropout, whose masks come from other generators); with dropout a seeded run is
    reproducible."""
    plain = NetworkConfig(**{**TINY_NETWORK, "dropout": 0.0})
    one, two = _after_updates(scene, plain, False), _after_updates(scene, plain, True)
    for a, b in zip(one[0], two[0], strict=True):
        assert a == pytest.approx(b, rel=1e-5, abs=1e-7)
    for a, b in zip(one[1], two[1], strict=True):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-6)
    dropped = NetworkConfig(**{**TINY_NETWORK, "dropout": 0.3})
    first, again = _after_updates(scene, dropped, True), _after_updates(scene, dropped, True)
    assert all(torch.equal(a, b) for a, b in zip(first[1], again[1], strict=True))
    # dropout is on in the two halves (its masks change the step)
    assert not all(torch.allclose(a, b) for a, b in zip(first[1], two[1], strict=True))


def test_dropout_draws_from_the_threads_generator_when_one_is_set():
    from boss.models.networks import dropout, dropout_generator

    x = torch.ones(1000)
    with dropout_generator(torch.Generator().manual_seed(5)):
        a = dropout(x, 0.3, True)
    with dropout_generator(torch.Generator().manual_seed(5)):
        b = dropout(x, 0.3, True)
    assert torch.equal(a, b) and torch.allclose(a.unique(), torch.tensor([0.0, 1 / 0.7]))
    assert 0.2 < (a == 0).float().mean() < 0.4
    assert torch.equal(dropout(x, 0.3, False), x)
    torch.manual_seed(5)  # without one: torch's own dropout on the global generator
    c = dropout(x, 0.3, True)
    torch.manual_seed(5)
    assert torch.equal(c, torch.nn.functional.dropout(x, 0.3, True))


def test_a_non_finite_loss_in_two_halves_raises_before_any_step():
    learner = IQLLearner.of("household", TINY, IQLConfig())
    learner.run_halves_in_parallel()
    batch = household_batch()
    batch["next", "reward"][0] = float("nan")
    with pytest.raises(NonFiniteLossError, match="non-finite loss at update 1"):
        learner.update(batch)
    assert learner.step == 0


def test_discrete_updates_reduce_the_losses():
    torch.manual_seed(0)
    learner = IQLLearner.of("household", TINY, IQLConfig(lr=1e-3))
    batch = household_batch(n=32)
    first = learner.update(batch)
    for _ in range(60):
        last = learner.update(batch)
    assert last["loss_actor"] < first["loss_actor"] and last["loss_qvalue"] < first["loss_qvalue"]
    assert learner.step == 61
    assert learner.values(batch).shape == (32,)
    stats = learner.critic_stats(batch)
    assert set(stats) >= {"value_mean", "q_mean", "advantage_mean", "advantage_std"}


def _jaco_batch(n: int, generator: torch.Generator) -> TensorDict:
    """Rows whose best action depends on the state: move towards -ee[:3], close the gripper
    exactly when the fingers read closed on the rim (a rare class, ~15 % of rows)."""
    ee = torch.randn(n, 1, 9, generator=generator)
    objects = torch.randn(n, 1, 13, generator=generator)
    closing = (torch.rand(n, 1, generator=generator) < 0.15).float()
    # angles (rad): ~1.2 closed on the rim, ~0.15 open; velocities ~0
    fingers = 0.02 * torch.randn(n, 1, 6, generator=generator)
    fingers[:, :, :3] += (0.15 + 1.05 * closing).unsqueeze(-1)
    action = torch.cat([torch.tanh(-ee[:, 0, :3]), 2.0 * closing], -1)
    obs = {"ee": ee, "objects": objects, "fingers": fingers}
    return TensorDict({**obs, "language": torch.zeros(n, 384), "action": action,
                       "next": {**obs, "language": torch.zeros(n, 384),
                                "reward": torch.zeros(n, 1),
                                "done": torch.zeros(n, 1, dtype=torch.bool),
                                "terminated": torch.zeros(n, 1, dtype=torch.bool)}},
                      batch_size=[n])


def test_jaco_hybrid_policy_learns_displacement_and_a_rare_gripper_command():
    from boss.envs.scene import get_scene
    from learner.iql import HybridAction, inverse_frequency_weights

    torch.manual_seed(0)
    weights = inverse_frequency_weights([85, 0, 15])
    assert weights[2] > weights[0] and abs((85 * weights[0] + 15 * weights[2]) / 100 - 1) < 1e-3
    learner = IQLLearner.of("jaco", TINY, IQLConfig(lr=3e-3, weight_decay=0.0), weights)
    generator = torch.Generator().manual_seed(0)
    batch = _jaco_batch(256, generator)
    first = learner.update(batch)
    for _ in range(300):
        last = learner.update(batch)
    assert all(np.isfinite(v) for v in last.values())
    assert last["loss_actor"] < first["loss_actor"]
    test = _jaco_batch(200, generator)
    inputs = [test[k] for k in ("ee", "objects", "fingers", "language")]
    actions = get_scene("jaco").actions
    greedy = actions.choose(learner.policy_outputs(*inputs), None, greedy=True)
    sampled = actions.choose(learner.policy_outputs(*inputs), None, False, generator)
    assert greedy.shape == sampled.shape == (200, 4)
    assert np.abs(sampled[:, :3]).max() <= 1.0 and set(np.unique(sampled[:, 3])) <= {0, 1, 2}
    target = test["action"].numpy()
    assert np.mean((greedy[:, :3] - target[:, :3]) ** 2) < 0.05
    assert (greedy[:, 3] == target[:, 3]).mean() > 0.95
    assert learner.values(test).shape == (200,)
    # the weights scale the gripper's log-likelihood per class
    loc, scale = torch.zeros(2, 3), torch.ones(2, 3)
    logits = torch.zeros(2, 3)
    action = torch.tensor([[0.0, 0, 0, 0], [0.0, 0, 0, 2]])
    plain = HybridAction(loc, scale, logits).log_prob(action)
    weighted = HybridAction(loc, scale, logits, torch.tensor([1.0, 1.0, 4.0])).log_prob(action)
    assert torch.allclose(weighted - plain, torch.tensor([0.0, 3 * np.log(1 / 3)]).float())


def test_non_finite_loss_raises_before_any_step():
    learner = IQLLearner.of("household", TINY, IQLConfig())
    batch = household_batch()
    batch["next", "reward"][0] = float("nan")
    before = [p.detach().clone() for p in learner.policy.parameters()]
    with pytest.raises(NonFiniteLossError, match="non-finite loss at update 1"):
        learner.update(batch)
    assert learner.step == 0
    assert all(torch.equal(a, b) for a, b in zip(before, learner.policy.parameters(),
                                                 strict=True))


def test_checkpoint_round_trip_restores_weights_optimiser_and_rng(tmp_path):
    learner = IQLLearner.of("household", TINY, IQLConfig())
    for _ in range(3):
        learner.update(household_batch())
    path = tmp_path / "ckpt.pt"
    torch.manual_seed(123)
    save_checkpoint(path, learner.state_dict(), {"network": {"hidden": 32}})
    expected_draw = torch.rand(3)
    torch.manual_seed(999)
    payload = load_checkpoint(path)
    other = IQLLearner.of("household", TINY, IQLConfig())
    other.load_state_dict(payload["learner"])
    assert other.step == 3 and payload["config"] == {"network": {"hidden": 32}}
    batch = household_batch(seed=5)
    assert torch.allclose(other.values(batch), learner.values(batch))
    from boss.checkpoint import restore_rng_state
    restore_rng_state(payload["rng"])
    assert torch.equal(torch.rand(3), expected_draw)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_writer_killed_mid_write_leaves_the_last_complete_checkpoint(tmp_path):
    """SIGKILL at random moments of a process that writes checkpoints over one another: the
    path always loads, holding one of the versions written in full; the next write removes
    the killed writer's temporary file."""
    import random
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "latest.pt"
    writer = (
        "import sys, torch\n"
        "from boss.checkpoint import save_checkpoint\n"
        "big = torch.zeros(4_000_000)\n"
        "for version in range(10_000):\n"
        "    save_checkpoint(sys.argv[1], {'version': version, 'big': big}, {})\n"
        "    print(version, flush=True)\n")
    rng = random.Random(0)
    versions = []
    for _ in range(4):
        process = subprocess.Popen([sys.executable, "-c", writer, str(path)],
                                   stdout=subprocess.PIPE, text=True)
        assert process.stdout.readline()  # one checkpoint written in full
        time.sleep(rng.uniform(0.0, 0.3))
        process.send_signal(signal.SIGKILL)
        process.wait()
        versions.append(load_checkpoint(path)["learner"]["version"])
    assert all(v >= 0 for v in versions)
    save_checkpoint(path, {"version": -1}, {})
    assert load_checkpoint(path)["learner"]["version"] == -1
    assert [p.name for p in tmp_path.iterdir()] == ["latest.pt"]


def test_broken_checkpoints_are_reported_and_never_replace_good_ones(tmp_path):
    path = tmp_path / "ckpt.pt"
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(path)
    path.write_bytes(b"definitely not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt or not a checkpoint"):
        load_checkpoint(path)
    torch.save({"format": "something-else"}, path)
    with pytest.raises(CheckpointError, match="not a boss checkpoint"):
        load_checkpoint(path)
    learner = IQLLearner.of("household", TINY, IQLConfig())
    save_checkpoint(path, learner.state_dict(), {})
    good = path.read_bytes()

    with pytest.raises((TypeError, AttributeError, RuntimeError, pickle.PicklingError)):
        save_checkpoint(path, {"bad": lambda: None}, {})  # torch.save fails mid-way
    assert path.read_bytes() == good
    assert load_checkpoint(path)["learner"]["step"] == 0


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    from boss.data.dataset import SkillDataset
    from boss.envs.household.dataset import generate_dataset
    out = tmp_path_factory.mktemp("replay") / "ds"
    generate_dataset(out, DatasetConfig(num_trajectories=60, num_parallel_envs=8, seed=1),
                     progress=False)
    return SkillDataset.load(out)


class FakeEmbedder:
    """Deterministic stand-in for the sentence model (the real one runs in the CLI tests)."""

    def embed(self, texts):
        out = []
        for text in texts:
            g = torch.Generator().manual_seed(hash(text) % 2**31)
            out.append(torch.randn(384, generator=g))
        return torch.stack(out) if out else torch.zeros(0, 384)


def test_mixed_replay_is_half_online_once_online_data_exists(small_dataset):
    from boss.models.language import LanguageTable
    from learner.replay import MixedReplay
    table = LanguageTable(FakeEmbedder())
    replay = MixedReplay(small_dataset, table, batch_size=32)
    offline_only = replay.sample()
    assert offline_only.batch_size == torch.Size([32])
    assert offline_only["view"].shape == (32, 1, 7, 7, 10)
    online = replay.sample()[:20].clone()
    online["language_id"] = torch.tensor(table.add(["Put the mug in the sink."] * 20))
    replay.extend_online(online)
    batch = replay.sample()
    from_online = (batch["language_id"] == online["language_id"][0]).sum().item()
    assert from_online == 16
    expected = table.vectors[batch["language_id"]]
    assert torch.equal(batch["language"], expected)


def test_history_frames_come_from_the_same_trajectory(small_dataset):
    from boss.models.language import LanguageTable
    from learner.replay import MixedReplay
    replay = MixedReplay(small_dataset, LanguageTable(FakeEmbedder()), batch_size=64, history=3)
    torch.manual_seed(0)
    batch = replay.sample()
    assert batch["view"].shape == (64, 3, 7, 7, 10)
    # the newest frame's next observation equals next/view's newest frame, and history shifts
    assert torch.equal(batch["next", "view"][:, :-1], batch["view"][:, 1:])
    transitions = small_dataset.transitions
    start = small_dataset.trajectories["start"][0].item()
    index = torch.tensor([start, start + 1, start + 2])
    from boss.trajectory import history_index
    rows = history_index(index, transitions["step"][index].long(), 3)
    assert rows.tolist() == [[start] * 3, [start, start, start + 1],
                             [start, start + 1, start + 2]]


class _CountingModel:
    """Stands in for the sentence model: a fixed vector per string, calls counted."""

    def __init__(self):
        self.calls = 0

    def encode(self, texts, **kwargs):
        import numpy as np

        self.calls += 1
        return np.stack([np.full(384, float(len(t)), np.float32) for t in texts])


def test_the_language_table_grows_without_copying_and_the_disk_cache_is_written_lazily(
        tmp_path):
    """New strings (every chain's name) are embedded once; the table's rows stay where they
    were (a batch holding ``vectors`` from before keeps its view); the disk cache is rewritten
    at most every ``save_every_s`` and at the end, not once per string."""
    from boss.models.language import LanguageEmbedder, LanguageTable

    embedder = LanguageEmbedder(tmp_path, save_every_s=3600)
    embedder._model = model = _CountingModel()
    table = LanguageTable(embedder, ["a", "bb"])
    before = table.vectors
    ids = [table.add([f"text {i}"])[0] for i in range(40)]
    assert ids == list(range(2, 42)) and len(table) == 42
    assert torch.equal(table.vectors[:2], before) and table.vectors[5, 0] == len("text 3")
    assert table.add(["bb", "text 7"]) == [1, 9] and model.calls == 41  # no new embedding
    cache = tmp_path / "all-MiniLM-L6-v2.npz"
    assert not cache.exists()  # 41 new strings, no rewrite yet
    embedder._save_unsaved()  # what runs at exit
    again = LanguageEmbedder(tmp_path)
    assert len(again._cache) == 42 and again.embed(["text 39"])[0, 0] == len("text 39")


def test_a_batch_that_took_seconds_to_embed_is_written_at_once(tmp_path):
    """A learner embeds its dataset's thousands of annotations in one call and ends by
    ``ray.kill``, without atexit: such a call's strings reach the disk cache at once, so the
    next run on the machine does not embed them again; quick calls still wait. A save keeps
    what another process wrote to the file since this one read it."""
    from boss.models.language import LanguageEmbedder

    class _SlowModel(_CountingModel):
        def encode(self, texts, **kwargs):
            time.sleep(0.05)
            return super().encode(texts, **kwargs)

    cache = tmp_path / "all-MiniLM-L6-v2.npz"
    embedder = LanguageEmbedder(tmp_path, save_every_s=3600, save_after_encode_s=10.0)
    embedder._model = _SlowModel()
    embedder.embed(["a", "bb"])
    assert not cache.exists()  # 50 ms of encoding: not worth a rewrite
    slow = LanguageEmbedder(tmp_path, save_every_s=3600, save_after_encode_s=0.01)
    slow._model = _SlowModel()
    slow.embed(["a", "bb", "ccc"])
    assert cache.exists() and len(LanguageEmbedder(tmp_path)._cache) == 3
    # a process that read the cache before that write (a run's driver) keeps it when it saves
    embedder.embed(["dddd"])
    embedder._save_unsaved()
    assert set(LanguageEmbedder(tmp_path)._cache) == {"a", "bb", "ccc", "dddd"}


def test_embeddings_a_worker_sent_are_taken_without_running_the_model(tmp_path):
    """A rollout worker embeds its episode's label texts with its own copy of the model and
    sends them: the learner's process keeps them (known texts keep theirs) and runs no model."""
    from boss.models.language import EMBEDDING_DIM, LanguageEmbedder, LanguageTable

    embedder = LanguageEmbedder(tmp_path, save_every_s=3600)
    embedder._model = model = _CountingModel()
    table = LanguageTable(embedder, ["known"])
    sent = torch.rand(2, EMBEDDING_DIM)
    embedder.remember(["known", "Pick up the mug. Heat the mug."], sent)
    assert model.calls == 1  # only "known", when the table was made
    assert table.add(["Pick up the mug. Heat the mug."]) == [1]
    assert torch.equal(table.vectors[1], sent[1]) and not torch.equal(table.vectors[0], sent[0])
    with pytest.raises(ValueError, match=r"need \[1, 384\] embeddings"):
        embedder.remember(["x"], torch.rand(2, EMBEDDING_DIM))


@pytest.mark.parametrize("scene", ["household", "jaco", "household-shared-trunk"])
def test_a_workers_acting_networks_act_and_value_as_the_learner_does(scene):
    """What the learner publishes (:meth:`IQLLearner.acting_state`) loads into a worker's
    plain :class:`ActingNetworks`, which give the learner's policy outputs to the last bit and
    its V(s, z) to float rounding (the learner runs its heads as stacked tensor ops), for both
    action spaces and a policy on the critic's trunk."""
    torch.manual_seed(0)
    network = TINY
    if scene == "household-shared-trunk":
        scene, network = "household", NetworkConfig(**{**TINY_NETWORK, "shared_trunk": True})
    learner = IQLLearner.of(scene, network, IQLConfig())
    batch = household_batch(16) if scene == "household" else _jaco_batch(
        16, torch.Generator().manual_seed(0))
    for _ in range(3):
        learner.update(batch)
    worker = ActingNetworks(get_scene(scene), network)
    worker.load_acting_state(learner.acting_state())
    assert worker.step == learner.step == 3
    obs = {k: batch[k] for k in worker.obs_keys}
    ours = worker.policy_outputs(*obs.values(), batch["language"])
    theirs = learner.policy_outputs(*obs.values(), batch["language"])
    for a, b in zip(*((x,) if torch.is_tensor(x) else x for x in (ours, theirs)), strict=True):
        assert torch.equal(a, b)
    assert torch.allclose(worker.state_values(obs, batch["language"]), learner.values(batch),
                          rtol=1e-5, atol=1e-6)
    with pytest.raises(RuntimeError, match="Missing key"):  # strict: a head left out
        worker.load_acting_state({**learner.acting_state(), "value_head": {}})


def test_a_checkpoints_acting_networks_are_its_learners(household_checkpoint, jaco_checkpoint):
    """A worker starts from its checkpoint's acting networks: the same outputs as the
    learner :func:`load_learner` builds from it."""
    from learner.checkpoint import load_learner

    for checkpoint, batch in ((household_checkpoint, household_batch(8)),
                              (jaco_checkpoint, _jaco_batch(8, torch.Generator().manual_seed(1)))):
        learner, config = load_learner(checkpoint)
        worker, worker_config = ActingNetworks.from_checkpoint(checkpoint)
        assert worker_config == config and worker.step == learner.step
        obs = {k: batch[k] for k in worker.obs_keys}
        assert torch.allclose(worker.state_values(obs, batch["language"]),
                              learner.values(batch), rtol=1e-5, atol=1e-6)
        ours = worker.policy_outputs(*obs.values(), batch["language"])
        theirs = learner.policy_outputs(*obs.values(), batch["language"])
        assert all(torch.equal(a, b) for a, b in zip(
            *((x,) if torch.is_tensor(x) else x for x in (ours, theirs)), strict=True))


def test_a_rollout_worker_imports_neither_tensordict_nor_torchrl(household_checkpoint):
    """A worker acts and builds its replay rows with plain torch: importing TensorDict and
    TorchRL would cost every worker process two to six seconds at its start. Ray loads the
    class of every actor whose handle a process receives (the learner's, the LLM replicas'),
    so their modules are imported here too, as a worker's Ray process does."""
    import subprocess
    import sys

    code = ("import sys; import actors.rollout; from learner.acting import ActingNetworks; "
            "from learner.online import OnlineLearner; from llm_service.actor import LLMReplica; "
            f"ActingNetworks.from_checkpoint({str(household_checkpoint)!r}); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'tensordict', 'torchrl'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "[]"
