"""Command-line spellings that the typed configs do not know about.

A config holds a tuple (``seeds: tuple[int, ...]``); the command line writes it as one
comma-separated word (``--seeds 0,1,2``, ``--methods boss,boss-rand``), parsed here, at the
edge, into that tuple, with a one-line error for an empty or malformed list.
"""

from __future__ import annotations

from typing import Annotated

import tyro


def comma_tuple(item: type, what: str) -> tyro.constructors.PrimitiveConstructorSpec:
    """``tuple[item, ...]`` written ``A,B,C`` on the command line."""

    def parse(args: list[str]) -> tuple:
        return parse_comma_list(args[0], item, what)

    return tyro.constructors.PrimitiveConstructorSpec(
        nargs=1, metavar=f"{item.__name__.upper()},...", instance_from_str=parse,
        is_instance=lambda value: isinstance(value, tuple)
        and all(isinstance(v, item) for v in value),
        str_from_instance=lambda value: [",".join(map(str, value))])


def parse_comma_list(text: str, item: type, what: str) -> tuple:
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise ValueError(f"{what} is empty")
    try:
        return tuple(item(s) for s in items)
    except ValueError:
        kind = {int: "integers", float: "numbers"}.get(item, "names")
        raise ValueError(f"{what} must be comma-separated {kind}, got {text!r}") from None


Seeds = Annotated[tuple[int, ...], comma_tuple(int, "seeds")]
Methods = Annotated[tuple[str, ...], comma_tuple(str, "methods")]
Layouts = Annotated[tuple[str, ...], comma_tuple(str, "floorplans")]
