"""Network pieces every scene's networks are built from: FiLM conditioning, the critics'
LayerNorm heads, an MLP encoder for vector observations and the policy head of a
displacement-plus-gripper action space.

Each scene builds its own policy network and critic trunk (``Scene.policy_network`` and
``Scene.critic_trunk``; the household's in ``boss/envs/household/networks.py``, the kitchen's in
``boss/envs/jaco/networks.py``); the learner puts the action space's heads and loss on top.
Critics follow the paper: one shared trunk, separate heads with LayerNorm, two for Q and one
for V.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn

from boss.models.language import EMBEDDING_DIM

_dropout_rng = threading.local()  # this thread's dropout generator, if one is set


@contextmanager
def dropout_generator(generator: torch.Generator) -> Iterator[None]:
    """Dropout in this thread draws its masks from ``generator`` instead of torch's global
    one, so that two halves of an update running on two threads stay reproducible (the global
    generator would hand out its numbers in whichever order the threads ask)."""
    previous = getattr(_dropout_rng, "generator", None)
    _dropout_rng.generator = generator
    try:
        yield
    finally:
        _dropout_rng.generator = previous


def dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """``nn.functional.dropout``, from this thread's :func:`dropout_generator` if one is set
    (the same arithmetic as torch's CPU dropout: a Bernoulli keep mask scaled by 1/(1-p))."""
    generator = getattr(_dropout_rng, "generator", None)
    if generator is None or not training or p == 0:
        return nn.functional.dropout(x, p, training)
    keep = torch.empty_like(x).bernoulli_(1 - p, generator=generator)
    return x * keep.div_(1 - p)


class Dropout(nn.Dropout):
    """``nn.Dropout`` that honours :func:`dropout_generator` (same module, same state)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dropout(x, self.p, self.training)


class FiLM(nn.Module):
    """Feature-wise affine modulation of a [B, C, H, W] map by a conditioning vector."""

    def __init__(self, condition_dim: int, channels: int):
        super().__init__()
        self.affine = nn.Linear(condition_dim, 2 * channels)
        nn.init.zeros_(self.affine.weight)  # starts as the identity
        nn.init.zeros_(self.affine.bias)

    def forward(self, x: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.affine(condition)[:, :, None, None].chunk(2, dim=1)
        return x * (1 + gamma) + beta


def critic_head(in_dim: int, out_dim: int, hidden: int, dropout: float) -> nn.Sequential:
    """An MLP head with LayerNorm, as the paper uses for its critic heads."""
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.LayerNorm(hidden), nn.ReLU(),
                         Dropout(dropout), nn.Linear(hidden, out_dim))


class VectorEncoder(nn.Module):
    """(observation vector, language) -> features, for continuous-control observations such as
    the Jaco kitchen's proprioception and image features. Language enters by FiLM on the hidden
    layer and by concatenation. Shapes: observation [B, D], language [B, 384] -> [B, hidden]."""

    def __init__(self, obs_dim: int, hidden: int = 256, language_hidden: int = 128,
                 dropout: float = 0.1):
        super().__init__()
        self.language = nn.Sequential(nn.Linear(EMBEDDING_DIM, language_hidden), nn.ReLU())
        self.inp = nn.Linear(obs_dim, hidden)
        self.film = nn.Linear(language_hidden, 2 * hidden)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)
        self.out = nn.Sequential(nn.Linear(hidden + language_hidden, hidden), nn.ReLU(),
                                 Dropout(dropout))
        self.output_dim = hidden

    def forward(self, observation, language) -> torch.Tensor:
        z = self.language(language)
        gamma, beta = self.film(z).chunk(2, dim=-1)
        x = torch.relu(self.inp(observation) * (1 + gamma) + beta)
        return self.out(torch.cat([x, z], dim=-1))


class DeltaGripperPolicy(nn.Module):
    """π(a|s,z) of a :class:`~boss.envs.actions.DeltaGripper` action space: a scene's encoder,
    then one linear layer to the displacement's mean and scale and the gripper's logits."""

    def __init__(self, encoder: nn.Module, num_commands: int, num_inputs: int):
        super().__init__()
        self.encoder = encoder
        self.num_commands = num_commands
        self.num_inputs = num_inputs  # what the encoder takes: observation keys, language
        self.head = nn.Linear(encoder.output_dim, 3 + 3 + num_commands)

    def forward(self, *inputs) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        # inputs: the scene's observation keys, the language and, in training, the critic's
        # features, which are ignored: they are an input key only because TorchRL's
        # continuous qvalue_loss keeps just the actor's input keys when it evaluates Q
        out = self.head(self.encoder(*inputs[:self.num_inputs]))
        loc, log_scale, gripper_logits = out.split([3, 3, self.num_commands], dim=-1)
        # the displacement lives in [-1, 1] and the expert often saturates it
        return torch.tanh(loc), log_scale.clamp(-5.0, 1.0).exp(), gripper_logits
