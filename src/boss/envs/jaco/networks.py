"""The Jaco kitchen's encoder: its low-dimensional state through a vector MLP."""

from __future__ import annotations

import torch
from torch import nn

from boss.config import NetworkConfig
from boss.models.networks import VectorEncoder


class JacoEncoder(nn.Module):
    """(ee, objects, fingers, language) -> features for the Jaco kitchen: the frames of the
    history are flattened into one proprioception-and-objects vector for :class:`VectorEncoder`.
    Shapes: ee [B, K, 9], objects [B, K, 13], fingers [B, K, 6] -> [B, hidden]."""

    def __init__(self, history: int = 1, hidden: int = 256, language_hidden: int = 128,
                 dropout: float = 0.1, ee_dim: int = 9, objects_dim: int = 13,
                 fingers_dim: int = 6):
        super().__init__()
        self.vector = VectorEncoder(history * (ee_dim + objects_dim + fingers_dim), hidden,
                                    language_hidden, dropout)
        self.output_dim = self.vector.output_dim

    def forward(self, ee, objects, fingers, language) -> torch.Tensor:
        frames = torch.cat([ee, objects, fingers], dim=-1)
        return self.vector(frames.flatten(1), language)


def encoder(network: NetworkConfig) -> JacoEncoder:
    return JacoEncoder(network.history, network.hidden, network.language_hidden,
                       network.dropout)
