"""A fixed, skill-independent encoding of a household observation: what CIC's discriminator
reads (``Scene.state_features``; ``learner/cic.py``).

It must not depend on the skill z, or the discriminator could read the skill off the "state"
(the networks' encoders are FiLM-conditioned on the language, so their features would carry
z). So it is no learned encoder: the latest frame's symbolic view, held object and facing,
each code scaled by its type's range (uint8 codes by 255) and the facing one-hot. The BOSS
authors' CIC feeds its image encoder's features instead; the grid has no image.
"""

from __future__ import annotations

import torch

from boss.envs.household.world import NUM_CHANNELS

NUM_DIRECTIONS = 4  # N E S W
UINT8_RANGE = 255.0


def state_feature_dim(view_size: int) -> int:
    """The width of :func:`state_features` for a ``view_size`` x ``view_size`` view."""
    return view_size * view_size * NUM_CHANNELS + 2 + NUM_DIRECTIONS


def state_features(obs: dict[str, torch.Tensor]) -> torch.Tensor:
    """obs: view [B, K, k, k, C] uint8, held [B, K, 2] uint8, direction [B, K] (K: the
    history; the latest frame is read) -> [B, k*k*C + 2 + 4] float32."""
    view, held, direction = obs["view"], obs["held"], obs["direction"]
    if view.dim() != 5 or held.dim() != 3 or direction.dim() != 2:
        raise ValueError(f"state_features takes view [B, K, k, k, C], held [B, K, 2] and "
                         f"direction [B, K], got {list(view.shape)}, {list(held.shape)} and "
                         f"{list(direction.shape)}")
    facing = torch.nn.functional.one_hot(direction[:, -1].long(), NUM_DIRECTIONS)
    return torch.cat([view[:, -1].flatten(1).float() / UINT8_RANGE,
                      held[:, -1].float() / UINT8_RANGE, facing.float()], dim=1)
