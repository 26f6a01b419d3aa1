"""The household's things: object and receptacle types and their ALFRED-style properties.

Every interactable thing has one *type id*, an index into :data:`TYPES`. Type ids index the
interaction actions (``pickup × type``), the observation channels and the skill parameters, so
this module is the single place that defines them. Movable objects come first, then their
sliced forms, then receptacles and fixtures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ThingType:
    name: str  # snake_case id, used in files, skills and actions
    noun: str  # what language calls it ("butter knife")
    plural: str
    movable: bool = False
    category: str = ""  # for movables: which receptacles accept it
    sliceable: bool = False
    heatable: bool = False
    coolable: bool = False
    cleanable: bool = False
    is_knife: bool = False
    # receptacles and fixtures
    openable: bool = False
    toggle_as: str | None = None  # the type a toggle action names when facing this cell
    capacity: int = 0
    preposition: str = "on"  # "in the fridge", "on the counter"
    accepts: tuple[str, ...] = ()


def _movable(name, category, noun=None, plural=None, **props) -> ThingType:
    noun = noun or name.replace("_", " ")
    return ThingType(name, noun, plural or noun + "s", movable=True, category=category, **props)


_HCC = dict(heatable=True, coolable=True, cleanable=True)  # heat, cool and clean all apply

MOVABLES: tuple[ThingType, ...] = (
    _movable("apple", "food", sliceable=True, **_HCC),
    _movable("tomato", "food", plural="tomatoes", sliceable=True, **_HCC),
    _movable("lettuce", "food", plural="heads of lettuce", sliceable=True, coolable=True,
             cleanable=True),
    _movable("bread", "food", noun="loaf of bread", plural="loaves of bread", sliceable=True,
             heatable=True, coolable=True),
    _movable("potato", "food", plural="potatoes", sliceable=True, **_HCC),
    _movable("egg", "food", **_HCC),
    _movable("mug", "dish", **_HCC),
    _movable("cup", "dish", **_HCC),
    _movable("bowl", "dish", coolable=True, cleanable=True),
    _movable("plate", "dish", **_HCC),
    _movable("pan", "cookware", coolable=True, cleanable=True),
    _movable("pot", "cookware", coolable=True, cleanable=True),
    _movable("knife", "utensil", plural="knives", is_knife=True, cleanable=True),
    _movable("butter_knife", "utensil", plural="butter knives", is_knife=True, cleanable=True),
    _movable("fork", "utensil", cleanable=True),
    _movable("spoon", "utensil", cleanable=True),
    _movable("spatula", "utensil", cleanable=True),
    _movable("ladle", "utensil", cleanable=True),
    _movable("soap_bar", "bath", noun="bar of soap", plural="bars of soap", cleanable=True),
    _movable("sponge", "bath", cleanable=True),
    _movable("keys", "small", noun="keys", plural="sets of keys"),
    _movable("book", "booklike"),
    _movable("box", "booklike", plural="boxes"),
    _movable("tissue_box", "booklike", noun="tissue box", plural="tissue boxes"),
    _movable("remote_control", "small"),
    _movable("cd", "small", noun="CD", plural="CDs"),
    _movable("pen", "small"),
    _movable("pencil", "small"),
    _movable("cell_phone", "small"),
    _movable("credit_card", "small"),
    _movable("watch", "small", plural="watches"),
    _movable("candle", "ornament"),
    _movable("vase", "ornament"),
)

SLICES: tuple[ThingType, ...] = tuple(
    _movable(f"{m.name}_slice", "food", noun=f"{m.noun.split(' of ')[-1]} slice",
             heatable=m.heatable, coolable=m.coolable, cleanable=m.cleanable)
    for m in MOVABLES if m.sliceable
)

_ALL_GOODS = ("food", "dish", "cookware", "utensil", "bath", "small", "booklike", "ornament")


def _receptacle(name, capacity, accepts, noun=None, preposition="on", **props) -> ThingType:
    noun = noun or name.replace("_", " ")
    return ThingType(name, noun, noun + "s", capacity=capacity, accepts=accepts,
                     preposition=preposition, **props)


RECEPTACLES: tuple[ThingType, ...] = (
    _receptacle("countertop", 4, _ALL_GOODS, noun="counter"),
    _receptacle("dining_table", 4, ("food", "dish", "cookware", "utensil", "small", "booklike",
                                    "ornament")),
    _receptacle("coffee_table", 4, ("dish", "small", "booklike", "ornament")),
    _receptacle("fridge", 4, ("food", "dish", "cookware"), preposition="in", openable=True),
    _receptacle("microwave", 2, ("food", "dish"), preposition="in", openable=True,
                toggle_as="microwave"),
    _receptacle("sink_basin", 3, ("food", "dish", "cookware", "utensil", "bath"), noun="sink",
                preposition="in", toggle_as="faucet"),
    _receptacle("cabinet", 4, ("dish", "cookware", "bath", "booklike", "ornament", "small"),
                preposition="in", openable=True),
    _receptacle("drawer", 3, ("utensil", "small", "bath"), preposition="in", openable=True),
    _receptacle("shelf", 3, ("dish", "bath", "small", "booklike", "ornament"), noun="shelf"),
    _receptacle("sofa", 3, ("small", "booklike")),
    _receptacle("bed", 3, ("small", "booklike")),
    _receptacle("desk", 4, ("dish", "small", "booklike", "ornament")),
    _receptacle("garbage_can", 3, ("food", "small", "bath", "booklike"), preposition="in"),
    _receptacle("stove_burner", 1, ("cookware",), noun="stove burner", toggle_as="stove_burner"),
    _receptacle("dish_rack", 3, ("dish", "utensil", "cookware"), noun="dish rack",
                preposition="in"),
    _receptacle("side_table", 3, ("dish", "small", "booklike", "ornament"), noun="side table"),
)

# Fixtures occupy a cell like receptacles but hold nothing. The faucet has no cell: it belongs to
# the sink basin it runs into, so "toggle_on faucet" is what an agent facing a sink does.
FIXTURES: tuple[ThingType, ...] = (
    ThingType("lamp", "lamp", "lamps", toggle_as="lamp"),
    ThingType("faucet", "faucet", "faucets"),
)

TYPES: tuple[ThingType, ...] = MOVABLES + SLICES + RECEPTACLES + FIXTURES
TYPE_ID: dict[str, int] = {t.name: i for i, t in enumerate(TYPES)}
NUM_TYPES = len(TYPES)

# Things that occupy a grid cell (receptacles and the lamp), in type-id order.
CELL_TYPES: tuple[ThingType, ...] = RECEPTACLES + FIXTURES[:1]
MOVABLE_IDS = np.array([TYPE_ID[t.name] for t in MOVABLES + SLICES])


def type_id(name: str) -> int:
    try:
        return TYPE_ID[name]
    except KeyError:
        raise ValueError(f"unknown object or receptacle type {name!r}") from None


def _column(values, fill) -> np.ndarray:
    """A per-type lookup table with one extra trailing entry, so that indexing with -1 (the
    world's "no type here") yields ``fill`` without masking."""
    return np.array(list(values) + [fill])


# Property lookups by type id, for the vectorised world and the detectors.
IS_MOVABLE = _column((t.movable for t in TYPES), False)
IS_SLICEABLE = _column((t.sliceable for t in TYPES), False)
IS_HEATABLE = _column((t.heatable for t in TYPES), False)
IS_COOLABLE = _column((t.coolable for t in TYPES), False)
IS_CLEANABLE = _column((t.cleanable for t in TYPES), False)
IS_KNIFE = _column((t.is_knife for t in TYPES), False)
IS_OPENABLE = _column((t.openable for t in TYPES), False)
CAPACITY = _column((t.capacity for t in TYPES), 0)
TOGGLE_AS = _column((TYPE_ID[t.toggle_as] if t.toggle_as else -1 for t in TYPES), -1)
SLICED_FORM = _column((TYPE_ID[f"{t.name}_slice"] if t.sliceable else -1 for t in TYPES), -1)
# ACCEPTS[receptacle type, object type]: may that object be put there
ACCEPTS = np.pad(np.array([[o.movable and o.category in r.accepts for o in TYPES]
                           for r in TYPES]), ((0, 1), (0, 1)))

MAX_CAPACITY = int(CAPACITY.max())
FRIDGE = TYPE_ID["fridge"]
MICROWAVE = TYPE_ID["microwave"]
SINK = TYPE_ID["sink_basin"]
LAMP = TYPE_ID["lamp"]
FAUCET = TYPE_ID["faucet"]

# Object state bits (obs channel and world state).
HEATED, COOLED, CLEANED = 1, 2, 4
# Receptacle state bits.
OPEN, ON = 1, 2
