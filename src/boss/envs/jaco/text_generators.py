"""Every text the kitchen trains or prompts on, as fixed sentences: what keeps its evaluation
instructions out of them.

The kitchen's generators write no slot-filled templates: the primitive annotations are its
annotators' phrasings (``language.PHRASES``, the dataset's labels and the library's texts)
and the LLM's in-context examples are named chores (``prompt_examples.CHORES``). A sentence
is generatable if it is one of those, up to case, spacing and a final full stop. Practice
adds one more writer, the concatenation of a chain's annotations (``concatenate_annotations``,
a chain's plain name): its sentences are those phrasings in a row, so a sentence it writes
is a run of generatable sentences.
"""

from __future__ import annotations

import functools
import re


def _normalised(sentence: str) -> str:
    return re.sub(r"\s+", " ", sentence.strip().rstrip(".")).strip().lower()


@functools.cache
def generator_templates() -> tuple[str, ...]:
    from boss.envs.jaco.language import PHRASES
    from boss.envs.jaco.prompt_examples import CHORES

    chores = (text for _, name, prefix in CHORES for text in (name, prefix) if text)
    return (*(p for phrasings in PHRASES.values() for p in phrasings), *chores)


@functools.cache
def _by_text() -> dict[str, tuple[str, ...]]:
    out: dict[str, list[str]] = {}
    for template in generator_templates():
        out.setdefault(_normalised(template), []).append(template)
    return {text: tuple(templates) for text, templates in out.items()}


def generating_templates(sentence: str) -> list[str]:
    """The generator texts that write ``sentence`` (empty if none can); a run of sentences
    (a concatenated chain name) is written if each of its sentences is."""
    parts = [p for p in re.split(r"(?<=\.)\s+", sentence.strip()) if p.strip()]
    found = [_by_text().get(_normalised(p), ()) for p in parts]
    return [t for templates in found for t in templates] if parts and all(found) else []
