"""Data-parallel IQL: ``N`` learner ranks share every update.

Rank 0 is the run's learner (:class:`~learner.trainer.Trainer`, which owns the replay): it
samples the batch one learner would sample, keeps every ``N``-th row from row 0 and sends the
rows from row ``k`` (every ``N``-th) to rank ``k``. Each rank computes the IQL losses on its
rows and their gradients; one all-reduce over a ``torch.distributed`` process group (gloo on
CPU, NCCL on GPUs, the collective Ray Train and RLlib's learner group use) sums gradients that
are each rank's share of the whole batch's loss, so every rank takes the same optimiser step
and keeps the same weights (:meth:`learner.iql.IQLLearner.update` with a ``group``).

Why one shared replay on rank 0 rather than one per rank: the rows a group trains on are then
exactly the rows one learner would sample (what the equality test checks), the ledger and the
checkpoint stay one copy, and a row is sent once per update instead of every episode being
copied to every rank. Rank 0 publishes weights and library and writes checkpoints.

A rank that dies or hangs fails the whole group (:class:`GroupFailed`); the run's transport
decides what that means (on Ray: rank 0 leaves its process, Ray restarts it from the run's
checkpoint, and it starts a new group).

Ray stays out of this module: the ranks other than 0 are reached through a
:class:`PeerHandles` the transport provides (``actors.learner_peers`` on Ray).
"""

from __future__ import annotations

import contextlib
import functools
import socket
from collections.abc import Sequence
from datetime import timedelta
from typing import Protocol

import torch
import torch.distributed as dist
from tensordict import TensorDict


class GroupFailed(RuntimeError):
    """A learner rank died, hung or raised: the group cannot take this update."""


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (rank 0's rendezvous port)."""
    with socket.socket() as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def backend_for(device_type: str) -> str:
    """The collective of learners on ``device_type``: NCCL between GPUs, gloo on CPUs."""
    return "nccl" if device_type == "cuda" else "gloo"


class GradientGroup:
    """This process's rank in a ``torch.distributed`` process group of learner ranks."""

    def __init__(self, rank: int, world_size: int, init_method: str, backend: str = "gloo",
                 timeout_s: float = 120.0, bucket_bytes: int = 1 << 20):
        if world_size < 2:
            raise ValueError("a gradient group needs at least 2 ranks")
        if bucket_bytes < 1:
            raise ValueError(f"bucket_bytes must be positive, got {bucket_bytes}")
        self.rank, self.world_size = rank, world_size
        self.bucket_bytes = bucket_bytes  # of one overlapped all-reduce of gradients
        dist.init_process_group(backend, init_method=init_method, rank=rank,
                                world_size=world_size, timeout=timedelta(seconds=timeout_s))

    def all_reduce_sum(self, tensor: torch.Tensor) -> torch.Tensor:
        """``tensor`` summed over the ranks, in place; a lost rank raises GroupFailed."""
        return self.start_sum(tensor).wait()

    def start_sum(self, tensor: torch.Tensor) -> PendingSum:
        """Start summing ``tensor`` over the ranks in place; the sum is there after
        :meth:`PendingSum.wait`. Every rank must start its sums in the same order."""
        try:
            return PendingSum(tensor, dist.all_reduce(tensor, op=dist.ReduceOp.SUM,
                                                      async_op=True))
        except (RuntimeError, dist.DistBackendError) as err:
            raise GroupFailed(f"the gradient all-reduce failed: {err}") from err

    def broadcast(self, tensor: torch.Tensor) -> torch.Tensor:
        """``tensor`` as rank 0 has it, on every rank (in place)."""
        try:
            dist.broadcast(tensor, src=0)
        except (RuntimeError, dist.DistBackendError) as err:
            raise GroupFailed(f"a broadcast to the group failed: {err}") from err
        return tensor

    def close(self) -> None:
        if dist.is_initialized():
            dist.destroy_process_group()


class PendingSum:
    """An all-reduce under way."""

    def __init__(self, tensor: torch.Tensor, work):
        self.tensor, self.work = tensor, work

    def wait(self) -> torch.Tensor:
        try:
            self.work.wait()
        except (RuntimeError, dist.DistBackendError) as err:
            raise GroupFailed(f"the gradient all-reduce failed: {err}") from err
        return self.tensor


class OverlappedGradientSum:
    """Gradients summed over the group while the backward pass still runs (what DDP's
    reducer does, for a learner whose losses do not go through one module's forward).

    The parameters are packed into buckets of about ``bucket_bytes`` in the order their
    gradients become ready; as soon as a bucket's last gradient is accumulated (a
    post-accumulate-grad hook), its all-reduce starts, and the rest of the backward pass runs
    beside it. Buckets start strictly in order on every rank, so the ranks' collectives always
    match even when one rank's gradients arrive in another order (or not at all: a shard
    without actor rows leaves the actor's gradients out; they count as zeros). The order is
    recorded in the first backward pass and taken from rank 0, so every rank buckets alike.
    ``started_in_backward`` counts the buckets of the last pass that started before it ended."""

    def __init__(self, group: GradientGroup, params: Sequence[torch.Tensor]):
        self.group, self.params = group, list(params)
        self.buckets: list[list[int]] | None = None
        self._arrival: list[int] = []
        self._active = False
        self._hooks = [p.register_post_accumulate_grad_hook(functools.partial(self._ready, i))
                       for i, p in enumerate(self.params)]

    def backward(self, loss: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
        """``loss.backward()`` with every parameter's gradient summed over the group (in
        ``.grad``); returns ``values`` (a small tensor, e.g. the loss terms) summed too."""
        self._pending: list[tuple[list[int], PendingSum]] = []
        self._next = 0
        self.started_in_backward = 0
        if self.buckets is not None:
            self._missing = [len(bucket) for bucket in self.buckets]
        self._active = True
        try:
            loss.backward()
        finally:
            self._active = False
        if self.buckets is None:
            self._make_buckets()
        while self._next < len(self.buckets):  # what did not arrive counts as zeros
            self._start(self._next)
        summed = self.group.start_sum(values)
        for bucket, pending in self._pending:
            flat, offset = pending.wait(), 0
            for i in bucket:
                p = self.params[i]
                p.grad = flat[offset:offset + p.numel()].view_as(p)
                offset += p.numel()
        return summed.wait()

    def _ready(self, index: int, _param: torch.Tensor) -> None:
        if not self._active:
            return
        if self.buckets is None:  # the first pass: learn the order
            self._arrival.append(index)
            return
        self._missing[self._bucket_of[index]] -= 1
        while self._next < len(self.buckets) and self._missing[self._next] == 0:
            self._start(self._next)
            self.started_in_backward += 1

    def _start(self, k: int) -> None:
        bucket = self.buckets[k]
        grads = [self.params[i].grad for i in bucket]
        flat = torch.cat([(g if g is not None else torch.zeros_like(self.params[i])).reshape(-1)
                          for g, i in zip(grads, bucket, strict=True)])
        self._pending.append((bucket, self.group.start_sum(flat)))
        self._next = k + 1

    def _make_buckets(self) -> None:
        """Buckets from rank 0's arrival order (parameters that got no gradient go last)."""
        seen = set(self._arrival)
        order = torch.tensor(self._arrival + [i for i in range(len(self.params))
                                              if i not in seen], dtype=torch.int64)
        order = self.group.broadcast(order.to(self.params[0].device)).tolist()
        self.buckets, current, size = [], [], 0
        for i in order:
            current.append(i)
            size += self.params[i].numel() * self.params[i].element_size()
            if size >= self.group.bucket_bytes:
                self.buckets.append(current)
                current, size = [], 0
        if current:
            self.buckets.append(current)
        self._bucket_of = {i: k for k, bucket in enumerate(self.buckets) for i in bucket}

    def close(self) -> None:
        for hook in self._hooks:
            hook.remove()


def shard(batch: TensorDict, rank: int, world_size: int) -> TensorDict:
    """Rank ``rank``'s rows of ``batch``: every ``world_size``-th from row ``rank``, so each
    shard mixes offline and online rows as the batch does (the replay puts them in halves)."""
    return batch[rank::world_size]


class PeerHandles(Protocol):
    """Ranks 1 … N-1 as rank 0 reaches them."""

    def update(self, shards: Sequence[TensorDict]) -> object:
        """Start each peer's update on its shard; returns what :meth:`wait` takes."""

    def wait(self, pending: object) -> None:
        """Wait for the updates started by :meth:`update`; raise GroupFailed if one failed."""


class LearnerGroup:
    """Rank 0's side of a group: one update of the whole group per :meth:`update`."""

    def __init__(self, learner, gradients: GradientGroup, peers: PeerHandles):
        self.learner, self.gradients, self.peers = learner, gradients, peers
        self.world_size = gradients.world_size

    def update(self, batch: TensorDict) -> dict[str, float]:
        """The group's update on ``batch`` (the rows one learner would train on); the losses
        returned are the whole batch's."""
        pending = self.peers.update([shard(batch, rank, self.world_size)
                                     for rank in range(1, self.world_size)])
        try:
            metrics = self.learner.update(shard(batch, 0, self.world_size), self.gradients)
        except BaseException:  # the peers failed the same update (or died): rank 0's error
            with contextlib.suppress(GroupFailed):
                self.peers.wait(pending)
            raise
        self.peers.wait(pending)
        return metrics
