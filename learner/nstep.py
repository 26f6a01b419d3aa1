"""The n-step return that the actor's advantage can be measured over.

IQL weighs each row's action by exp(β·A) with the one-step advantage A = Q(s, a) − V(s). At
10 Hz one step of a grasp that fails and one of a grasp that succeeds have nearly the same
one-step advantage (the value hardly changes in 0.1 s), so the weights cannot tell the rows
apart and practice imitates its failures too. The paper's robot policy side-steps this by
acting in chunks of 15 steps; AWR (Peng et al., 2019), the update IQL's actor is, measures
its advantage with a multi-step return. With ``advantage_steps = n`` the actor's advantage is

    A_n(s_t) = Σ_{k<m} γ^k r_{t+k} + γ^m (1 − terminal) V(s_{t+m}) − V(s_t),
    m = min(n, steps left in the row's label),

from rows that carry ``nstep_return`` (the discounted reward sum), ``nstep_discount``
(γ^m, 0 when the label's last row within the m steps is terminal) and ``("nstep", key)``
(the observation V is bootstrapped from: the next observation of the m-th row). The critics
still learn one-step TD, as IQL does. With n = 1 the fields are not built and A is IQL's.
"""

from __future__ import annotations

import torch

NSTEP_KEYS = ("nstep_return", "nstep_discount")


def _within(first: torch.Tensor, last: torch.Tensor, steps: int
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per row, the indices first, first+1, ... (``steps`` of them, clipped at ``last``) and
    which of them are real: [N, steps] each."""
    idx = first.unsqueeze(1) + torch.arange(steps)
    valid = idx <= last.unsqueeze(1)
    return torch.minimum(idx, last.unsqueeze(1)), valid


def nstep_terms(reward: torch.Tensor, terminated: torch.Tensor, first: torch.Tensor,
                last: torch.Tensor, steps: int, gamma: float
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(nstep_return, nstep_discount, bootstrap index)`` of rows starting at ``first`` whose
    label ends at ``last`` (indices into the flat ``reward`` [M] and ``terminated`` [M]):
    the m = min(steps, last - first + 1) rows from ``first`` on."""
    idx, valid = _within(first, last, steps)
    powers = gamma ** torch.arange(steps, dtype=torch.float32)
    ret = (reward[idx].float() * valid * powers).sum(1)
    end = idx[:, -1]  # the m-th row: where V bootstraps from
    m = valid.sum(1)
    discount = (gamma ** m.float()) * (1.0 - terminated[end].float())
    return ret, discount, end


def label_nstep(rows: dict, steps: int, gamma: float, obs_keys) -> dict:
    """``rows`` of one label (consecutive steps, its last row the label's end; a dict of
    tensors with a ``"next"`` dict, as :func:`boss.episode.labelled_transitions` builds
    them) with the n-step fields added."""
    nxt = rows["next"]
    n = len(nxt["reward"])
    first = torch.arange(n)
    last = torch.full((n,), n - 1)
    ret, discount, end = nstep_terms(nxt["reward"].reshape(n), nxt["terminated"].reshape(n),
                                     first, last, steps, gamma)
    rows["nstep_return"], rows["nstep_discount"] = ret, discount
    rows["nstep"] = {k: nxt[k][end] for k in obs_keys}
    return rows
