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


def _rows(weight: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``weight[index]`` as an embedding lookup ([*index.shape, E]) whose backward is an
    index_add rather than an embedding's sort: several times faster on a CPU at a batch's
    few thousand indices into a small table."""
    return torch.index_select(weight, 0, index.reshape(-1)).view(*index.shape, weight.shape[1])


def _per_sample_rows(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """[B, V, Q] table, [B, N] index -> [B, N, Q]: each sample's own rows."""
    return table.gather(1, index.unsqueeze(-1).expand(-1, -1, table.shape[-1]))


def _padding_row_frozen(embedding: nn.Embedding) -> torch.Tensor:
    """The table with its padding row cut off from the gradient, as ``padding_idx`` does for
    an embedding's own lookups."""
    weight, pad = embedding.weight, embedding.padding_idx
    if pad is None:
        return weight
    return torch.cat([weight[:pad], weight[pad:pad + 1].detach(), weight[pad + 1:]])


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
        """[B, K, k, k, C] uint8 and queries [B, 2, Q, E] -> [B, K * cell_dim, k, k] float.

        The lookups are row selections (backward: one index_add, where an embedding's backward
        sorts its indices), and a cell's query matches are read from each type's scores
        (types × queries per sample) instead of dotting every embedded object with every query:
        the same function and gradients, at about half the direct form's cost (forward and
        backward, batch 64, one thread; ``tests/test_household_networks.py`` holds the direct
        form to compare).
        """
        batch, k, cap, num_queries = len(view), self.view_size, MAX_CAPACITY, self.queries
        view = view.reshape(batch, -1, view.shape[-1]).long()  # [B, K·k·k, C]
        kind_index, contents_index = view[..., 0], view[..., 2:2 + cap]
        content_type = _padding_row_frozen(self.content_type)
        kind_scores = self.kind.weight @ queries[:, 0].transpose(1, 2)  # [B, kinds, Q]
        content_scores = content_type @ queries[:, 1].transpose(1, 2)  # [B, types, Q]
        # the best-matching object in the cell (an empty slot scores 0: its row is zero)
        content_match = _per_sample_rows(content_scores, contents_index.reshape(batch, -1))
        content_match = content_match.view(batch, -1, cap, num_queries).amax(2)
        cells = torch.cat([_rows(self.kind.weight, kind_index),
                           _rows(self.cell_state.weight, view[..., 1]),
                           _rows(content_type, contents_index).sum(-2),
                           _rows(self.content_state.weight, view[..., 2 + cap:]).sum(-2),
                           _per_sample_rows(kind_scores, kind_index), content_match], dim=-1)
        return cells.view(batch, -1, k, k, cells.shape[-1]).permute(0, 1, 4, 2, 3).reshape(
            batch, -1, k, k)

    def forward(self, view, held, direction, language) -> torch.Tensor:
        z = self.language(language)
        queries = self.query(z).view(len(z), 2, self.queries, _TYPE_EMBED)
        x = torch.relu(self.film1(self.conv1(self.embed_cells(view, queries)), z))
        x = torch.relu(self.film2(self.conv2(x), z))
        x = torch.relu(self.project(x.flatten(1)))
        held = held.long()
        held_type = _rows(self.held_type.weight, held[..., 0])  # [B, K, E]
        held_match = held_type @ queries[:, 1].transpose(1, 2)  # [B, K, Q]
        agent = torch.cat([held_type, _rows(self.held_state.weight, held[..., 1]),
                           _rows(self.direction.weight, direction.long()), held_match],
                          dim=-1).flatten(1)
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
