"""Every template that writes training text or prompt text, as patterns over the catalogue's
words: what keeps evaluation instructions out of anything the agent is trained or prompted on.

The generators are the family instructions (dataset metadata, the LLM's in-context examples),
the two-step summary examples of the LLM's summary prompt and the primitive annotations. A
sentence is generatable if one of their templates, filled with catalogue nouns, prepositions
and referring expressions, can produce it.
"""

from __future__ import annotations

import functools
import re

from boss.envs.household import catalog as C


def _alternatives(words) -> str:
    return "(?:" + "|".join(re.escape(w) for w in sorted(set(words), key=len, reverse=True)) + ")"


@functools.cache
def _slots() -> dict[str, str]:
    nouns = _alternatives(t.noun for t in C.TYPES)
    plurals = _alternatives(t.plural for t in C.TYPES)
    preps = _alternatives({t.preposition for t in C.TYPES} | {"in", "on"})
    referring = rf"the {nouns}(?: .+)?"  # "the mug on the counter next to the sink"
    return {"obj": nouns, "whole": nouns, "knife": nouns, "rec": nouns, "objs": plurals,
            "prep": preps, "the_obj": referring, "the_rec": referring,
            "the_container": referring, "where": ".*", "from_where": ".*"}


def _pattern(template: str) -> re.Pattern:
    slots = _slots()
    parts = re.split(r"(\{[a-z_]+\})", template)
    body = "".join(slots[p[1:-1]] if p.startswith("{") else re.escape(p) for p in parts)
    return re.compile(rf"^{body}$", re.IGNORECASE)


@functools.cache
def generator_templates() -> tuple[str, ...]:
    from boss.envs.household.language import TEMPLATES
    from boss.envs.household.tasks import FAMILIES, PREFIX_SUMMARIES

    return (*(t for family in FAMILIES.values() for t in family.instructions),
            *PREFIX_SUMMARIES.values(), *(t for kind in TEMPLATES.values() for t in kind))


@functools.cache
def _patterns() -> tuple[tuple[str, re.Pattern], ...]:
    return tuple((t, _pattern(t)) for t in generator_templates())


def generating_templates(sentence: str) -> list[str]:
    """The templates that can write ``sentence`` (empty if none can)."""
    return [t for t, p in _patterns() if p.match(sentence.strip())]
