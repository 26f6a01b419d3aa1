"""Action spaces a :class:`~boss.envs.scene.Scene` declares, and how a policy acts in them.

The BOSS loop, the evaluators and the episode logs never look at an action's layout: they ask
the scene's action space to pick actions from the policy's outputs, to draw an exploratory
one, to name one for a log, and to rebuild a mask a log stored. Two kinds exist today:

* :class:`MaskedDiscrete` — ``num_actions`` ids, a per-step mask of the possible ones, policy
  outputs are logits [B, A] (the household);
* :class:`DeltaGripper` — rows of ``[dx, dy, dz, gripper]``: a displacement in [-1, 1]³ (units
  the scene fixes) and a gripper command; policy outputs are (loc, scale, gripper logits) (the
  Jaco kitchen).

torch is imported where actions are chosen, not at import, so the CLI stays light.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MaskedDiscrete:
    """Discrete actions with a mask of those possible now."""

    num_actions: int
    name_of: Callable[[int], str]  # an action id's name

    discrete = True
    describe = "action id"

    def choose(self, logits, mask: np.ndarray, greedy: bool, generator=None) -> np.ndarray:
        """One action per row among the unmasked ones: the most likely, or sampled."""
        import torch

        logits = logits.masked_fill(~torch.from_numpy(mask), float("-inf"))
        if greedy:
            return logits.argmax(-1).numpy()
        return torch.multinomial(torch.softmax(logits, -1), 1, generator=generator)[:, 0].numpy()

    def random(self, rng: np.random.Generator, mask_row: np.ndarray) -> int:
        """A uniformly random possible action (epsilon-greedy exploration)."""
        return rng.choice(np.flatnonzero(mask_row))

    def name(self, action) -> str:
        return self.name_of(int(action))

    def mask_of(self, allowed: Sequence[int]) -> np.ndarray:
        """The mask a log stored as the list of allowed action ids."""
        mask = np.zeros(self.num_actions, bool)
        mask[list(allowed)] = True
        return mask


@dataclass(frozen=True)
class DeltaGripper:
    """Rows of ``[dx, dy, dz, gripper]``: a displacement in [-1, 1]³ of ``delta_unit`` and
    one of ``commands`` for the gripper; no mask."""

    delta_unit: str  # what 1.0 of a displacement is, for the logs ("2 cm")
    commands: tuple[str, ...] = ("open", "stay", "close")

    discrete = False
    num_actions = None

    @property
    def describe(self) -> str:
        commands = " / ".join(f"{i} {c}" for i, c in enumerate(self.commands))
        return f"[dx, dy, dz] in units of {self.delta_unit}, gripper {commands}"

    def choose(self, outputs, mask: None, greedy: bool, generator=None) -> np.ndarray:
        """From the policy's (loc, scale, gripper logits): the mean and the most likely
        command, or a sample."""
        import torch

        loc, scale, gripper_logits = outputs
        if greedy:
            delta, command = loc, gripper_logits.argmax(-1)
        else:
            delta = loc + scale * torch.randn(loc.shape, generator=generator)
            command = torch.multinomial(torch.softmax(gripper_logits, -1), 1,
                                        generator=generator)[:, 0]
        return torch.cat([delta.clamp(-1, 1), command.unsqueeze(-1).to(delta.dtype)],
                         -1).numpy()

    def random(self, rng: np.random.Generator, mask_row: None) -> list:
        """A uniformly random displacement and command (epsilon-greedy exploration)."""
        return [*rng.uniform(-1, 1, 3), rng.integers(len(self.commands))]

    def name(self, action) -> str:
        dx, dy, dz, gripper = (float(v) for v in action)
        return (f"move ({dx:+.2f}, {dy:+.2f}, {dz:+.2f}) x {self.delta_unit}, gripper "
                f"{self.commands[int(round(gripper))]}")

    def mask_of(self, allowed) -> None:
        return None


ActionSpace = MaskedDiscrete | DeltaGripper
