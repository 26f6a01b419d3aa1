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
fp32 matmul: the machine's limit at a friendly shape). ``--device cuda`` runs all of it on a
GPU (boss's batches start on the CPU and go through its pinned, non-blocking copy, as in a
run; the reference's are put on the GPU beforehand; every timing ends with a synchronize).
Usage: python benchmarks/learner_speed.py [--device cuda]
"""

from __future__ import annotations

import argparse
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
    boss_bf16 = IQLLearner.of("household", network, iql, device=device)
    reference = torchrl_reference(network, iql, device)
    on_device = [b.to(device) for b in batches]  # the reference's, moved beforehand

    def bf16_update(batch):  # measured, not used: see the README
        with torch.autocast(device.type, dtype=torch.bfloat16):
            return boss_bf16.update(batch)

    for _ in range(3):  # warm-up
        boss.update(batches[0])
        bf16_update(batches[0])
        reference(on_device[0].clone())
    rounds = {"boss_updates_per_s": [], "boss_bf16_autocast_updates_per_s": [],
              "torchrl_reference_updates_per_s": []}
    seconds = args.seconds_per_round
    for _ in range(args.rounds):
        rounds["boss_updates_per_s"].append(rate(boss.update, batches, seconds, device))
        rounds["boss_bf16_autocast_updates_per_s"].append(
            rate(bf16_update, batches, seconds, device))
        rounds["torchrl_reference_updates_per_s"].append(
            rate(lambda b: reference(b.clone()), on_device, seconds, device))
    result = {k: round(float(np.median(v)), 1) for k, v in rounds.items()}
    result["ratio"] = round(result["boss_updates_per_s"]
                            / result["torchrl_reference_updates_per_s"], 2)
    result["bf16_over_fp32"] = round(result["boss_bf16_autocast_updates_per_s"]
                                     / result["boss_updates_per_s"], 2)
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
    result["peak_matmul_gflops"] = round(peak_matmul_gflops(device=device), 1)
    result["rounds"] = {k: [round(x, 1) for x in v] for k, v in rounds.items()}
    result["threads"] = args.threads
    result["device"] = (torch.cuda.get_device_name(device) if device.type == "cuda"
                        else "cpu")
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
