"""The household encoder's fast lookups compute the direct form's function and gradients."""

import pytest
import torch

from boss.config import NetworkConfig
from boss.envs.household.catalog import MAX_CAPACITY, NUM_TYPES
from boss.envs.household.floorplan import FURNITURE_BASE
from boss.envs.household.networks import HouseholdEncoder, network_kwargs


def direct_embed_cells(encoder: HouseholdEncoder, view, queries):
    """The encoder's cells written out directly (embedding lookups, every object dotted with
    every query): the form the fast one must equal."""
    view = view.long()
    cap = MAX_CAPACITY
    kind = encoder.kind(view[..., 0])
    contents = encoder.content_type(view[..., 2:2 + cap])
    content_states = encoder.content_state(view[..., 2 + cap:2 + 2 * cap])
    kind_match = torch.einsum("bkyxe,bqe->bkyxq", kind, queries[:, 0])
    content_match = torch.einsum("bkyxce,bqe->bkyxcq", contents, queries[:, 1]).amax(-2)
    cells = torch.cat([kind, encoder.cell_state(view[..., 1]), contents.sum(-2),
                       content_states.sum(-2), kind_match, content_match], dim=-1)
    return cells.permute(0, 1, 4, 2, 3).reshape(len(cells), -1, encoder.view_size,
                                                 encoder.view_size)


def direct_agent(encoder: HouseholdEncoder, held, direction, queries):
    held = held.long()
    held_type = encoder.held_type(held[..., 0])
    held_match = torch.einsum("bke,bqe->bkq", held_type, queries[:, 1])
    return torch.cat([held_type, encoder.held_state(held[..., 1]),
                      encoder.direction(direction.long()), held_match], dim=-1).flatten(1)


def random_inputs(batch: int, history: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    cap = MAX_CAPACITY
    view = torch.zeros(batch, history, 7, 7, 2 + 2 * cap, dtype=torch.uint8)
    view[..., 0] = torch.randint(0, FURNITURE_BASE + NUM_TYPES, view.shape[:-1], generator=g)
    view[..., 1] = torch.randint(0, 4, view.shape[:-1], generator=g)
    occupied = torch.rand(*view.shape[:-1], cap, generator=g) < 0.3  # most slots empty (0)
    view[..., 2:2 + cap] = torch.randint(1, NUM_TYPES + 1, occupied.shape, generator=g) * occupied
    view[..., 2 + cap:] = torch.randint(0, 8, occupied.shape, generator=g)
    view[0, 0, 0, 0, 2:2 + cap] = 5  # a cell holding the same type in every slot (tied maxima)
    held = torch.stack([torch.randint(0, NUM_TYPES + 1, (batch, history), generator=g),
                        torch.randint(0, 8, (batch, history), generator=g)], -1).to(torch.uint8)
    direction = torch.randint(0, 4, (batch, history), generator=g)
    language = torch.randn(batch, 384, generator=g)
    return view, held, direction, language


def forward_direct(encoder: HouseholdEncoder, view, held, direction, language):
    """The encoder's forward with the direct cells and agent features."""
    z = encoder.language(language)
    queries = encoder.query(z).view(len(z), 2, encoder.queries, -1)
    x = torch.relu(encoder.film1(encoder.conv1(direct_embed_cells(encoder, view, queries)), z))
    x = torch.relu(encoder.film2(encoder.conv2(x), z))
    x = torch.relu(encoder.project(x.flatten(1)))
    return encoder.mix(torch.cat([x, direct_agent(encoder, held, direction, queries), z], -1))


@pytest.mark.parametrize("history,stride", [(1, 2), (2, 1)])
def test_fast_encoder_equals_the_direct_form_values_and_gradients(history, stride):
    torch.manual_seed(0)
    encoder = HouseholdEncoder(**network_kwargs(NetworkConfig(
        hidden=64, channels=16, stride=stride, history=history, dropout=0.0)))
    for layer in (encoder.film1, encoder.film2):  # FiLM starts as the identity: make it act
        torch.nn.init.normal_(layer.affine.weight, std=0.1)
    inputs = random_inputs(batch=12, history=history)
    names, params = zip(*encoder.named_parameters(), strict=True)
    fast = encoder(*inputs)
    direct = forward_direct(encoder, *inputs)
    torch.testing.assert_close(fast, direct, rtol=1e-5, atol=1e-5)
    weights = torch.randn_like(fast)
    fast_grads = torch.autograd.grad((fast * weights).sum(), params)
    direct_grads = torch.autograd.grad((direct * weights).sum(), params)
    for name, g_fast, g_direct in zip(names, fast_grads, direct_grads, strict=True):
        torch.testing.assert_close(g_fast, g_direct, rtol=1e-4, atol=1e-5,
                                   msg=lambda m, n=name: f"{n}: {m}")
    # the padding row of the contents' table stays untrained, as padding_idx=0 promises
    assert encoder.content_type.padding_idx == 0
    padding_grad = dict(zip(names, fast_grads, strict=True))["content_type.weight"][0]
    assert torch.count_nonzero(padding_grad) == 0
