"""The seven primitive skill types and their success detectors.

A :class:`Skill` names *what* must happen at the level of types ("a mug ends up in a
microwave"), never a particular instance or a reference trajectory. A detector looks only at
world state: the state before a step and the state after it. Reward is 1 on the one transition
where the current skill's condition becomes true. Agents never see the kind of a skill, only its
language (see :mod:`language`).

Semantics follow the BOSS reference reward functions:

* Pickup: the agent now holds an object of the type that it did not hold before (optionally: one
  that did not come from a receptacle of type ``not_from``, so "pick up a second book" cannot be
  done by taking back the first).
* Put: an object of the type that was held is now in a receptacle of the type. Objects that were
  already in place do not count: the object must pass through the agent's hand.
* Heat / Cool / Clean: the agent holds an object of the type that is heated / cooled / cleaned,
  and every microwave is closed / every fridge is closed / every faucet is off.
* Toggle: a toggleable of the type (a lamp, by default) switches on.
* Slice: an object of the type becomes sliced (which needs a held knife).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from boss.envs.household import catalog as C


class SkillKind(IntEnum):
    PICKUP = 0
    PUT = 1
    HEAT = 2
    COOL = 3
    CLEAN = 4
    TOGGLE = 5
    SLICE = 6

    @property
    def alfred_name(self) -> str:
        return ALFRED_NAMES[self]


ALFRED_NAMES = {
    SkillKind.PICKUP: "PickupObject", SkillKind.PUT: "PutObject",
    SkillKind.HEAT: "HeatObject", SkillKind.COOL: "CoolObject",
    SkillKind.CLEAN: "CleanObject", SkillKind.TOGGLE: "ToggleObject",
    SkillKind.SLICE: "SliceObject",
}
NUM_SKILL_KINDS = len(SkillKind)
_REQUIRED = {SkillKind.HEAT: C.IS_HEATABLE, SkillKind.COOL: C.IS_COOLABLE,
             SkillKind.CLEAN: C.IS_CLEANABLE, SkillKind.SLICE: C.IS_SLICEABLE}


@dataclass(frozen=True)
class Skill:
    """A primitive skill: its kind and the types it is about."""

    kind: SkillKind
    object: str
    receptacle: str | None = None  # PutObject: where the object must end up
    not_from: str | None = None  # PickupObject: a receptacle type the object must not come from

    def __post_init__(self):
        object.__setattr__(self, "kind", SkillKind(self.kind))
        obj = C.type_id(self.object)
        if self.kind == SkillKind.TOGGLE:
            if C.TOGGLE_AS[obj] != obj and self.object != "faucet":
                raise ValueError(f"{self.object!r} cannot be toggled")
        elif not C.IS_MOVABLE[obj]:
            raise ValueError(f"{self.kind.alfred_name} needs a movable object, got "
                             f"{self.object!r}")
        required = _REQUIRED.get(self.kind)
        if required is not None and not required[obj]:
            raise ValueError(f"a {self.object} cannot be the object of {self.kind.alfred_name}")
        if (self.receptacle is not None) != (self.kind == SkillKind.PUT):
            raise ValueError("exactly PutObject skills name a receptacle")
        if self.receptacle is not None:
            rec = C.type_id(self.receptacle)
            if not C.ACCEPTS[rec, obj]:
                raise ValueError(f"a {self.receptacle} does not hold a {self.object}")
        if self.not_from is not None:
            if self.kind != SkillKind.PICKUP:
                raise ValueError("only PickupObject skills take not_from")
            C.type_id(self.not_from)

    @property
    def receptacle_parameter(self) -> str | None:
        """The skill's receptacle type: a Put's destination or a Pickup's excluded source."""
        return self.receptacle or self.not_from

    def __str__(self) -> str:
        args = [self.object]
        if self.receptacle is not None:
            args.append(self.receptacle)
        if self.not_from is not None:
            args.append(f"not_from={self.not_from}")
        return f"{self.kind.alfred_name}({', '.join(args)})"

    @classmethod
    def parse(cls, text: str) -> Skill:
        """Inverse of ``str``: ``"PutObject(mug, dining_table)"``."""
        name, _, rest = text.strip().partition("(")
        kinds = {v: k for k, v in ALFRED_NAMES.items()}
        if name not in kinds or not rest.endswith(")"):
            raise ValueError(f"cannot parse skill {text!r}; expected e.g. PickupObject(mug)")
        args = [a.strip() for a in rest[:-1].split(",")]
        named = dict(a.split("=", 1) for a in args if "=" in a)
        return cls(kinds[name], *[a for a in args if "=" not in a], **named)


@dataclass(frozen=True)
class Snapshot:
    """The parts of a batch's world state that detectors compare across a step."""

    held: np.ndarray
    held_type: np.ndarray
    held_flags: np.ndarray
    obj_type: np.ndarray
    obj_rec: np.ndarray
    rec_open: np.ndarray
    rec_on: np.ndarray

    @classmethod
    def of(cls, world) -> Snapshot:
        b = np.arange(world.num_envs)
        return cls(world.held.copy(), world.obj_type[b, world.held],
                   world.obj_flags[b, world.held], world.obj_type.copy(),
                   world.obj_rec.copy(), world.rec_open.copy(), world.rec_on.copy())


_PICKUP, _PUT, _HEAT, _COOL, _CLEAN, _TOGGLE, _SLICE = (int(k) for k in SkillKind)  # plain ints


def _none_of(world, states, rtype) -> np.ndarray:
    return ~(states & (world.rec_type == rtype)).any(1)


def detect_completion(prev: Snapshot, world, skills=None) -> np.ndarray:
    """[B] bool: did this step complete each env's current skill? (world is after the step.)
    ``skills``: (kind, object type, receptacle type) arrays of other skills to detect instead
    of the chains' current ones (kind -1: none)."""
    b = np.arange(world.num_envs)
    kind, obj, rec = world.current_skill_arrays() if skills is None else skills
    held = world.held
    held_type = world.obj_type[b, held]
    held_flags = world.obj_flags[b, held]

    def holding_with(flag, ok_now, ok_before):
        now = (held_type == obj) & (held_flags & flag > 0) & ok_now
        before = (prev.held_type == obj) & (prev.held_flags & flag > 0) & ok_before
        return now & ~before

    put_into = world.rec_type[b, world.obj_rec[b, prev.held]]
    done = np.zeros(world.num_envs, bool)
    for k in set(kind.tolist()) - {-1}:
        sel = kind == k
        if k == _PICKUP:
            came_from = world.rec_type[b, prev.obj_rec[b, held]]
            hit = (held_type == obj) & (held != prev.held) & (came_from != rec)
        elif k == _PUT:
            hit = (prev.held_type == obj) & (held != prev.held) & (put_into == rec)
        elif k == _HEAT:
            hit = holding_with(C.HEATED, _none_of(world, world.rec_open, C.MICROWAVE),
                               _none_of(world, prev.rec_open, C.MICROWAVE))
        elif k == _COOL:
            hit = holding_with(C.COOLED, _none_of(world, world.rec_open, C.FRIDGE),
                               _none_of(world, prev.rec_open, C.FRIDGE))
        elif k == _CLEAN:
            hit = holding_with(C.CLEANED, _none_of(world, world.rec_on, C.SINK),
                               _none_of(world, prev.rec_on, C.SINK))
        elif k == _TOGGLE:
            switched_on = world.rec_on & ~prev.rec_on
            hit = (switched_on & (C.TOGGLE_AS[world.rec_type] == obj[:, None])).any(1)
        else:  # SLICE
            hit = ((prev.obj_type == obj[:, None])
                   & (world.obj_type == C.SLICED_FORM[obj][:, None])).any(1)
        done |= sel & hit
    return done
