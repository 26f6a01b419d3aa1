"""The Jaco kitchen's encoder: its low-dimensional state through a vector MLP."""

from __future__ import annotations

import torch
from torch import nn

from boss.config import NetworkConfig
from boss.models.networks import VectorEncoder

# the observation's "objects" (boss.envs.jaco.spec): bowl position (3), uprightness (1),
# velocity (3), then the plate's, sink's and rack's table positions (x, y each)
BOWL_POS, BOWL_REST, STATICS = slice(0, 3), slice(3, 7), slice(7, 13)
# relative_positions: bowl - hand (3), each static - hand (2 x 3), each static - bowl (2 x 3)
RELATIVE_OBJECTS_DIM = 4 + 3 + 6 + 6


def relative_objects(ee: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
    """[..., 13] table positions -> [..., 19]: the bowl's uprightness and velocity, then where
    the bowl and the plate, sink and rack are from the hand's pinch point, and where the three
    are from the bowl (x, y for the statics, which rest on the table)."""
    hand, bowl = ee[..., :3], objects[..., BOWL_POS]
    statics = objects[..., STATICS].unflatten(-1, (3, 2))  # [..., 3, 2]
    return torch.cat([objects[..., BOWL_REST], bowl - hand,
                      (statics - hand[..., None, :2]).flatten(-2),
                      (statics - bowl[..., None, :2]).flatten(-2)], dim=-1)


class JacoEncoder(nn.Module):
    """(ee, objects, fingers, language) -> features for the Jaco kitchen: the frames of the
    history are flattened into one proprioception-and-objects vector for :class:`VectorEncoder`;
    with ``relative_positions`` the objects enter as :func:`relative_objects`.
    Shapes: ee [B, K, 9], objects [B, K, 13], fingers [B, K, 6] -> [B, hidden]."""

    def __init__(self, history: int = 1, hidden: int = 256, language_hidden: int = 128,
                 dropout: float = 0.1, ee_dim: int = 9, objects_dim: int = 13,
                 fingers_dim: int = 6, relative_positions: bool = False):
        super().__init__()
        self.relative_positions = relative_positions
        objects_dim = RELATIVE_OBJECTS_DIM if relative_positions else objects_dim
        self.vector = VectorEncoder(history * (ee_dim + objects_dim + fingers_dim), hidden,
                                    language_hidden, dropout)
        self.output_dim = self.vector.output_dim

    def forward(self, ee, objects, fingers, language) -> torch.Tensor:
        if self.relative_positions:
            objects = relative_objects(ee, objects)
        frames = torch.cat([ee, objects, fingers], dim=-1)
        return self.vector(frames.flatten(1), language)


def encoder(network: NetworkConfig) -> JacoEncoder:
    return JacoEncoder(network.history, network.hidden, network.language_hidden,
                       network.dropout, relative_positions=network.relative_positions)
