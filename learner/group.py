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
                 timeout_s: float = 120.0):
        if world_size < 2:
            raise ValueError("a gradient group needs at least 2 ranks")
        self.rank, self.world_size = rank, world_size
        dist.init_process_group(backend, init_method=init_method, rank=rank,
                                world_size=world_size, timeout=timedelta(seconds=timeout_s))

    def all_reduce_sum(self, tensor: torch.Tensor) -> torch.Tensor:
        """``tensor`` summed over the ranks, in place; a lost rank raises GroupFailed."""
        try:
            dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
        except (RuntimeError, dist.DistBackendError) as err:
            raise GroupFailed(f"the gradient all-reduce failed: {err}") from err
        return tensor

    def close(self) -> None:
        if dist.is_initialized():
            dist.destroy_process_group()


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
