"""IQL update speed: boss's learner against TorchRL's IQL driven the plain way, same run.

The reference follows TorchRL's own IQL example (sota-implementations/iql): a DiscreteIQLLoss
over an actor, a Q network and a V network that each have their own observation encoder, one
optimiser per network grouped into one, the three loss terms summed, one backward pass, one
optimiser step, one soft update. Both sides use the same encoder and head sizes, the same
batch size and the same batches (real household transitions with precomputed language
embeddings). boss differs in what it was designed for: one critic trunk shared by both Q heads
and V (as in the paper), and one fused AdamW step.

Prints one JSON object with ``boss_updates_per_s``, ``torchrl_reference_updates_per_s`` and
their ratio (medians over interleaved rounds), and how far boss's update is from what this CPU
can do: ``flops_per_update`` (counted by ``torch.utils.flop_counter`` over one update, forward
and backward), ``attainable_gflops`` (every linear and convolution call of one update replayed
alone at its own shapes, forward and, where the update differentiates it, backward: the rate
this CPU reaches on exactly those shapes; they hold ``linear_conv_share`` of the counted
FLOPs), ``achieved_gflops`` (the counted FLOPs over the measured update time),
``fraction_of_attainable`` (the one over the other) and ``peak_matmul_gflops`` (one large
fp32 matmul: the machine's limit at a friendly shape); ``linear_conv_bound_updates_per_s``
is the update rate if nothing but those calls ran, each at its attainable rate (no version of
this update with these networks and batch gets past it here), beside ``goal_updates_per_s``
(4.5x the reference). The candidates that were tried to cheapen the update and dropped run in
the same rounds, each one change on its own learner (``candidates_over_boss``): TorchRL's
three loss calls one by one instead of boss's fused losses, bf16 autocast, one-hot-matmul
embeddings, channels-last convolutions; ``trunk_ms`` times the critic trunk on s and s' in
two passes (as the update runs it) against one stacked pass. ``--device cuda`` runs all of it on a
GPU (boss's batches start on the CPU and go through its pinned, non-blocking copy, as in a
run; the reference's are put on the GPU beforehand; every timing ends with a synchronize).
Usage: python benchmarks/learner_speed.py [--device cuda]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.utils.flop_counter import FlopCounterMode
from torchrl.modules import MaskedCategorical, ProbabilisticActor
from torchrl.objectives import DiscreteIQLLoss, SoftUpdate, group_optimizers

from boss.config import IQLConfig, NetworkConfig
from boss.data.dataset import SkillDataset
from boss.envs.household.dataset import generate_dataset
from boss.envs.household.networks import HouseholdEncoder, HouseholdPolicy, network_kwargs
from boss.envs.household.spec import OBS_KEYS, DatasetConfig
from boss.envs.household.world import NUM_ACTIONS
from boss.models.language import LanguageTable
from boss.models.networks import critic_head
from learner.iql import IQLLearner
from learner.replay import MixedReplay

POLICY_IN_KEYS = (*OBS_KEYS, "language")
CPU = torch.device("cpu")


class _HashEmbedder:
    """Fixed pseudo-embeddings: the benchmark measures updates, not the sentence model."""

    def embed(self, texts):
        vectors = [torch.randn(384, generator=torch.Generator().manual_seed(hash(t) % 2**31))
                   for t in texts]
        return torch.stack(vectors) if vectors else torch.zeros(0, 384)


class _EncoderHead(nn.Module):
    def __init__(self, network: NetworkConfig, out_dim: int):
        super().__init__()
        self.encoder = HouseholdEncoder(**network_kwargs(network))
        self.head = critic_head(self.encoder.output_dim, out_dim, network.hidden,
                                network.dropout)

    def forward(self, view, held, direction, language):
        return self.head(self.encoder(view, held, direction, language))


def torchrl_reference(network: NetworkConfig, iql: IQLConfig, device=CPU):
    """TorchRL's IQL the plain way (on ``device``); returns update(batch)."""
    kwargs = network_kwargs(network)
    actor = ProbabilisticActor(
        TensorDictModule(HouseholdPolicy(NUM_ACTIONS, **kwargs), in_keys=list(POLICY_IN_KEYS),
                         out_keys=["logits"]),
        in_keys={"logits": "logits", "mask": "action_mask"}, out_keys=["action"],
        distribution_class=MaskedCategorical)
    qvalue = TensorDictModule(_EncoderHead(network, NUM_ACTIONS), in_keys=list(POLICY_IN_KEYS),
                              out_keys=["state_action_value"])
    value = TensorDictModule(_EncoderHead(network, 1), in_keys=list(POLICY_IN_KEYS),
                             out_keys=["state_value"])
    loss = DiscreteIQLLoss(actor, qvalue, value, action_space="categorical", num_qvalue_nets=2,
                           loss_function=iql.q_loss, temperature=iql.beta,
                           expectile=iql.expectile)
    loss = loss.to(device)
    loss.make_value_estimator(gamma=iql.gamma)
    target_updater = SoftUpdate(loss, tau=iql.polyak)
    optimizer = group_optimizers(
        *(torch.optim.AdamW(params, lr=iql.lr, weight_decay=iql.weight_decay) for params in (
            loss.actor_network_params.flatten_keys().values(),
            loss.qvalue_network_params.flatten_keys().values(),
            loss.value_network_params.flatten_keys().values())))

    def update(batch):
        optimizer.zero_grad(set_to_none=True)
        actor_loss, _ = loss.actor_loss(batch)
        value_loss, _ = loss.value_loss(batch)
        q_loss, _ = loss.qvalue_loss(batch)
        (actor_loss + value_loss + q_loss).backward()
        optimizer.step()
        target_updater.step()

    return update


@contextlib.contextmanager
def one_hot_embeddings():
    """nn.Embedding as a one-hot matmul (its backward a matmul instead of an index-add)."""
    forward = nn.Embedding.forward
    nn.Embedding.forward = lambda self, x: (
        nn.functional.one_hot(x, self.num_embeddings).to(self.weight.dtype) @ self.weight)
    try:
        yield
    finally:
        nn.Embedding.forward = forward


def update_candidates(network: NetworkConfig, iql: IQLConfig, device) -> dict:
    """boss's update with one change each: what was tried to make it cheaper and dropped
    because this benchmark showed no gain (each on its own learner; the README quotes them)."""
    learners = {name: IQLLearner.of("household", network, iql, device=device)
                for name in ("torchrl_loss_calls", "bf16_autocast", "one_hot_embeddings",
                             "channels_last")}
    calls = learners["torchrl_loss_calls"]
    calls.losses = calls.torchrl_losses  # TorchRL's three loss calls, one by one
    for learner in (learners["channels_last"],):
        learner.policy.to(memory_format=torch.channels_last)
        learner.critic_trunk.to(memory_format=torch.channels_last)

    def bf16(batch):
        with torch.autocast(device.type, dtype=torch.bfloat16):
            return learners["bf16_autocast"].update(batch)

    def one_hot(batch):
        with one_hot_embeddings():
            return learners["one_hot_embeddings"].update(batch)

    return {"boss_torchrl_loss_calls": calls.update, "boss_bf16_autocast": bf16,
            "boss_one_hot_embeddings": one_hot,
            "boss_channels_last": learners["channels_last"].update}


def trunk_passes_ms(learner: IQLLearner, batch, repeats: int = 30) -> dict:
    """The critic trunk on s (with gradient, then backward) and s' (without) as the update
    runs it, against one pass over s and s' stacked (with gradient for both: autograd cannot
    leave half a batch out of the backward)."""
    keys = learner.critic_in_keys
    batch = batch.to(learner.device)  # the trunk's device (a CUDA trunk takes no CPU batch)
    now, later = ([batch[k] for k in keys], [batch["next"][k] for k in keys])
    stacked = [torch.cat([a, b]) for a, b in zip(now, later, strict=True)]
    synchronize = (torch.cuda.synchronize if learner.device.type == "cuda"
                   else lambda: None)

    def two_passes():
        learner.critic_trunk(*now).sum().backward()
        with torch.no_grad():
            learner.critic_trunk(*later)

    def one_pass():
        learner.critic_trunk(*stacked)[:len(batch)].sum().backward()

    times = {"two_passes": [], "one_pass": []}
    for i in range(repeats + 3):
        for name, fn in (("two_passes", two_passes), ("one_pass", one_pass)):
            synchronize()
            start = time.perf_counter()
            fn()
            synchronize()  # a GPU's kernels run after the call returns
            if i >= 3:
                times[name].append(1000 * (time.perf_counter() - start))
    learner.optimizer.zero_grad(set_to_none=True)
    return {k: round(float(np.median(v)), 2) for k, v in times.items()}


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (a GPU runs asynchronously)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def rate(update, batches, seconds: float, device=CPU) -> float:
    done, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        update(batches[done % len(batches)])
        done += 1
    synchronize(device)
    return done / (time.perf_counter() - start)


def _layer_calls(learner: IQLLearner, batch) -> list[tuple[nn.Module, tuple, bool]]:
    """(layer, input shape, differentiated) of every linear and convolution call of one
    update."""
    calls = []

    def record(module, inputs, _output):
        calls.append((module, tuple(inputs[0].shape), torch.is_grad_enabled()))

    networks = (learner.policy, learner.critic_trunk, learner.loss.qvalue_network,
                learner.loss.value_network)
    layers = {id(m): m for net in networks for m in net.modules()
              if isinstance(m, nn.Linear | nn.Conv2d)}
    handles = [m.register_forward_hook(record) for m in layers.values()]
    try:
        learner.update(batch)
    finally:
        for handle in handles:
            handle.remove()
    return calls


def _fresh(layer: nn.Module) -> nn.Module:
    """A layer of the same configuration with real weights (TorchRL keeps the loss's own
    parameters outside its modules)."""
    if isinstance(layer, nn.Linear):
        return nn.Linear(layer.in_features, layer.out_features, bias=layer.bias is not None)
    return nn.Conv2d(layer.in_channels, layer.out_channels, layer.kernel_size, layer.stride,
                     layer.padding, layer.dilation, layer.groups, layer.bias is not None)


def _layer_once(layer: nn.Module, x: torch.Tensor, differentiated: bool) -> None:
    out = layer(x)
    if differentiated:
        out.sum().backward()


def attainable(calls, repeats: int = 20, device=CPU) -> dict:
    """Replay each call alone at its shapes: FLOPs, seconds, and their rate."""
    flops = seconds = 0.0
    for layer, shape, differentiated in calls:
        args = (_fresh(layer).to(device),
                torch.randn(shape, requires_grad=differentiated, device=device), differentiated)
        with FlopCounterMode(display=False) as counter:
            _layer_once(*args)
        times = []
        for _ in range(repeats):
            synchronize(device)
            start = time.perf_counter()
            _layer_once(*args)
            synchronize(device)
            times.append(time.perf_counter() - start)
        flops += counter.get_total_flops()
        seconds += float(np.median(times))
    return {"flops": flops, "seconds": seconds, "gflops": flops / seconds / 1e9}


def peak_matmul_gflops(size: int = 1024, repeats: int = 10,
                       device=CPU) -> float:
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    a @ b
    synchronize(device)
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    synchronize(device)
    return 2 * size ** 3 * repeats / (time.perf_counter() - start) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--seconds-per-round", type=float, default=4.0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    args = parser.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        parser.exit(1, "learner_speed: --device cuda: no CUDA GPU is visible\n")
    started = time.perf_counter()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    network, iql = NetworkConfig(), IQLConfig()

    with tempfile.TemporaryDirectory() as tmp:
        generate_dataset(Path(tmp) / "ds", DatasetConfig(num_trajectories=400, seed=0),
                         progress=False)
        dataset = SkillDataset.load(Path(tmp) / "ds")
        replay = MixedReplay(dataset, LanguageTable(_HashEmbedder()), iql.batch_size)
        batches = [replay.sample() for _ in range(64)]
        sampling = rate(lambda _: replay.sample(), batches, 1.0)

    boss = IQLLearner.of("household", network, iql, device=device)
    reference = torchrl_reference(network, iql, device)
    on_device = [b.to(device) for b in batches]  # the reference's, moved beforehand
    candidates = update_candidates(network, iql, device)
    for _ in range(3):  # warm-up
        boss.update(batches[0])
        reference(on_device[0].clone())
        for update in candidates.values():
            update(batches[0])
    rounds = {"boss_updates_per_s": [], "torchrl_reference_updates_per_s": [],
              **{f"{name}_updates_per_s": [] for name in candidates}}
    seconds = args.seconds_per_round
    for _ in range(args.rounds):  # interleaved, so a slow spell of the machine hits all
        rounds["boss_updates_per_s"].append(rate(boss.update, batches, seconds, device))
        rounds["torchrl_reference_updates_per_s"].append(
            rate(lambda b: reference(b.clone()), on_device, seconds, device))
        for name, update in candidates.items():
            rounds[f"{name}_updates_per_s"].append(rate(update, batches, seconds, device))
    result = {k: round(float(np.median(v)), 1) for k, v in rounds.items()}
    result["ratio"] = round(result["boss_updates_per_s"]
                            / result["torchrl_reference_updates_per_s"], 2)
    result["candidates_over_boss"] = {
        name: round(result[f"{name}_updates_per_s"] / result["boss_updates_per_s"], 2)
        for name in candidates}
    result["trunk_ms"] = trunk_passes_ms(boss, batches[0])
    result["batch_size"] = iql.batch_size
    result["cpu"] = platform.processor() or platform.machine()
    result["replay_samples_per_s"] = round(sampling, 1)
    result["parameters"] = {"boss": boss.num_parameters()}
    with FlopCounterMode(display=False) as counter:
        boss.update(batches[0])
    flops = counter.get_total_flops()
    layers = attainable(_layer_calls(boss, batches[0]), device=device)
    achieved = flops * result["boss_updates_per_s"] / 1e9
    result["flops_per_update"] = int(flops)
    result["linear_conv_share"] = round(layers["flops"] / flops, 3)
    result["achieved_gflops"] = round(achieved, 2)
    result["attainable_gflops"] = round(layers["gflops"], 2)
    result["fraction_of_attainable"] = round(achieved / layers["gflops"], 3)
    # the update's linear and convolution calls alone, each at this CPU's rate on its shapes:
    # no update with these networks and this batch runs faster than this here
    result["linear_conv_bound_updates_per_s"] = round(1 / layers["seconds"], 1)
    result["goal_updates_per_s"] = round(4.5 * result["torchrl_reference_updates_per_s"], 1)
    result["peak_matmul_gflops"] = round(peak_matmul_gflops(device=device), 1)
    result["rounds"] = {k: [round(x, 1) for x in v] for k, v in rounds.items()}
    result["threads"] = args.threads
    result["device"] = (torch.cuda.get_device_name(device) if device.type == "cuda"
                        else "cpu")
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
