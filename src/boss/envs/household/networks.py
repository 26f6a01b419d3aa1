"""The household's networks. Observations are symbolic: every view cell holds categorical
channels (what is there, its state, its contents). Each channel is embedded, the cell
embeddings pass through two 3×3 convolutions whose feature maps the language modulates with
FiLM (so z decides what the network looks for), then an MLP mixes in the held object, the
facing and z itself.

History is a short frame stack: the last ``history`` observations are stacked along the channel
axis (see the learner issue's note for why a frame stack rather than a recurrent net).
"""

from __future__ import annotations

import torch
from torch import nn

from boss.config import NetworkConfig
from boss.envs.household.catalog import MAX_CAPACITY, NUM_TYPES
from boss.envs.household.floorplan import FURNITURE_BASE
from boss.models.language import EMBEDDING_DIM
from boss.models.networks import Dropout, FiLM

_TYPE_EMBED = 16
_STATE_EMBED = 4
_NUM_NAV = 3  # move_ahead, rotate_left, rotate_right come before the interactions


def network_kwargs(network: NetworkConfig) -> dict:
    return dict(view_size=network.view_size, history=network.history, hidden=network.hidden,
                channels=network.channels, language_hidden=network.language_hidden,
                dropout=network.dropout, stride=network.stride)


class HouseholdEncoder(nn.Module):
    """(view, held, direction, language) -> features.

    Shapes: view [B, K, k, k, C] uint8, held [B, K, 2] uint8, direction [B, K] integer,
    language [B, 384] float; output [B, hidden]. K is the history length.

    Besides FiLM, the language forms a few queries that are matched against every cell's
    embedded furniture type and contents; the match scores are extra input channels, a map of
    where the things the instruction talks about are. This lets the network tie "the mug" to
    the cell holding a mug without having to learn it through FiLM alone.
    """

    def __init__(self, view_size: int = 7, history: int = 1, hidden: int = 256,
                 channels: int = 64, language_hidden: int = 128, dropout: float = 0.1,
                 queries: int = 4, stride: int = 1):
        super().__init__()
        self.view_size, self.history, self.queries = view_size, history, queries
        self.kind = nn.Embedding(FURNITURE_BASE + NUM_TYPES, _TYPE_EMBED)
        self.cell_state = nn.Embedding(4, _STATE_EMBED)
        self.content_type = nn.Embedding(NUM_TYPES + 1, _TYPE_EMBED, padding_idx=0)
        self.content_state = nn.Embedding(8, _STATE_EMBED)
        cell_dim = 2 * (_TYPE_EMBED + _STATE_EMBED) + 2 * queries
        self.held_type = nn.Embedding(NUM_TYPES + 1, _TYPE_EMBED)
        self.held_state = nn.Embedding(8, _STATE_EMBED)
        self.direction = nn.Embedding(4, _STATE_EMBED)
        self.language = nn.Sequential(nn.Linear(EMBEDDING_DIM, language_hidden), nn.ReLU())
        self.query = nn.Linear(language_hidden, 2 * queries * _TYPE_EMBED)
        self.conv1 = nn.Conv2d(history * cell_dim, channels, 3, padding=1)
        self.film1 = FiLM(language_hidden, channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1, stride=stride)
        self.film2 = FiLM(language_hidden, channels)
        side = (view_size - 1) // stride + 1
        self.project = nn.Linear(channels * side * side, hidden)
        extra = history * (_TYPE_EMBED + 2 * _STATE_EMBED + queries) + language_hidden
        self.mix = nn.Sequential(nn.Linear(hidden + extra, hidden), nn.ReLU(), Dropout(dropout))
        self.output_dim = hidden

    def embed_cells(self, view: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """[B, K, k, k, C] uint8 and queries [B, 2, Q, E] -> [B, K * cell_dim, k, k] float."""
        view = view.long()
        cap = MAX_CAPACITY
        kind = self.kind(view[..., 0])  # [B, K, k, k, E]
        contents = self.content_type(view[..., 2:2 + cap])  # [B, K, k, k, cap, E]
        content_states = self.content_state(view[..., 2 + cap:2 + 2 * cap])
        kind_match = torch.einsum("bkyxe,bqe->bkyxq", kind, queries[:, 0])
        content_match = torch.einsum("bkyxce,bqe->bkyxcq", contents, queries[:, 1])
        content_match = content_match.amax(-2)  # the best-matching object in the cell
        cells = torch.cat([kind, self.cell_state(view[..., 1]), contents.sum(-2),
                           content_states.sum(-2), kind_match, content_match], dim=-1)
        return cells.permute(0, 1, 4, 2, 3).reshape(len(cells), -1, self.view_size,
                                                     self.view_size)

    def forward(self, view, held, direction, language) -> torch.Tensor:
        z = self.language(language)
        queries = self.query(z).view(len(z), 2, self.queries, _TYPE_EMBED)
        x = torch.relu(self.film1(self.conv1(self.embed_cells(view, queries)), z))
        x = torch.relu(self.film2(self.conv2(x), z))
        x = torch.relu(self.project(x.flatten(1)))
        held = held.long()
        held_type = self.held_type(held[..., 0])  # [B, K, E]
        held_match = torch.einsum("bke,bqe->bkq", held_type, queries[:, 1])
        agent = torch.cat([held_type, self.held_state(held[..., 1]),
                           self.direction(direction.long()), held_match], dim=-1).flatten(1)
        return self.mix(torch.cat([x, agent, z], dim=-1))


class HouseholdPolicy(nn.Module):
    """π(a|s,z): logits over the discrete actions (masking happens in the distribution).

    Interaction logits are factorised: for each verb the network emits a query that is
    matched against a learned embedding of every type, so "pick up the X" shares what it
    learns across object types instead of learning one output unit per (verb, type) pair.

    With ``own_encoder=False`` (``NetworkConfig.shared_trunk``) the policy has no encoder: its
    one input is the critic trunk's features of (s, z), already conditioned on the language.
    """

    def __init__(self, num_actions: int, own_encoder: bool = True, **encoder_kwargs):
        super().__init__()
        self.encoder = HouseholdEncoder(**encoder_kwargs) if own_encoder else None
        h = encoder_kwargs.get("hidden", 256)
        dropout = encoder_kwargs.get("dropout", 0.1)
        self.num_verbs = (num_actions - _NUM_NAV) // NUM_TYPES
        self.trunk = nn.Sequential(nn.Linear(h, h), nn.ReLU(), Dropout(dropout))
        self.navigation = nn.Linear(h, _NUM_NAV)
        self.verb_queries = nn.Linear(h, self.num_verbs * _TYPE_EMBED)
        self.action_types = nn.Embedding(NUM_TYPES, _TYPE_EMBED)
        self.bias = nn.Parameter(torch.zeros(self.num_verbs, NUM_TYPES))

    def forward(self, *inputs) -> torch.Tensor:
        """``(view, held, direction, language)``, or the critic trunk's features alone."""
        features = self.encoder(*inputs) if self.encoder is not None else inputs[0]
        x = self.trunk(features)
        queries = self.verb_queries(x).view(len(x), self.num_verbs, _TYPE_EMBED)
        interact = queries @ self.action_types.weight.T + self.bias  # [B, verbs, types]
        return torch.cat([self.navigation(x), interact.flatten(1)], dim=-1)
