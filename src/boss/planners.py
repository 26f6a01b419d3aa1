"""LLM planners over a fixed skill library, used at zero-shot time (the paper's baselines).

SayCan (Ahn et al., 2022) picks, at the start and after every completed step, the library
skill maximising ``p_LLM(z | instruction, executed) · clamp(V(s, z), 0, 1)``, and conditions
the policy on that skill's annotation. Two ways to get ``p_LLM``:

- ``saycan``: the LLM *scores* every library skill as the next line of a dialogue-style prompt
  (mean token log-probability by default, the sum as in the original SayCan);
- ``saycan-p``: BOSS's skill **p**roposal mechanism: the LLM *generates* N next steps, each is
  mapped to its nearest library skill (verb-prefixed embeddings), unmatched skills get 0.

ProgPrompt (Singh et al., 2022; the paper's real-robot baseline) writes the task once as a
program whose calls are mapped to library skills (:class:`ProgramPlanner`); the policy executes
them in order, open-loop: the next call starts when the environment reports the current
primitive done or the call's step budget runs out.

The LLM's answers depend only on (planner, instruction, executed steps, library), so they are
cached, in memory and optionally in a JSON-lines file shared by every evaluation of a report;
V is computed fresh from the current state each time.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from boss.config import PlannerName


@dataclass(frozen=True)
class Plan:
    """One planning decision."""

    index: int  # into the library
    skill: str
    p_llm: np.ndarray  # [num_skills], sums to 1
    value: np.ndarray  # [num_skills], V(s, z) before clamping
    cache_hit: bool
    fallback: str | None = None  # why p_LLM is not the LLM's own answer, if it is not

    def top(self, k: int = 5) -> list[dict]:
        product = self.p_llm * np.clip(self.value, 0.0, 1.0)
        order = np.argsort(-product, kind="stable")[:k]
        return [{"rank": r, "index": int(i), "p_llm": round(float(self.p_llm[i]), 5),
                 "value": round(float(self.value[i]), 5), "product": round(float(product[i]), 5)}
                for r, i in enumerate(order)]


class PlanCache:
    """p_LLM per (planner, instruction, executed, library), in memory and, with ``path``,
    appended to a JSON-lines file so later evaluations (other seeds, other checkpoints)
    reuse it. A torn last line (an interrupted writer) is ignored on load."""

    def __init__(self, path: Path | None = None):
        self.path = Path(path) if path else None
        self._entries: dict[str, dict] = {}
        if self.path and self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    entry = json.loads(line)
                    self._entries[entry["key"]] = entry
                except (ValueError, KeyError, TypeError):
                    continue

    @staticmethod
    def key(*parts) -> str:
        return hashlib.sha256(json.dumps(parts).encode()).hexdigest()[:24]

    def get(self, key: str) -> dict | None:
        return self._entries.get(key)

    def put(self, key: str, entry: dict) -> None:
        entry = {"key": key, **entry}
        self._entries[key] = entry
        if self.path:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a") as f:
                f.write(json.dumps(entry) + "\n")

    def __len__(self) -> int:
        return len(self._entries)


def saycan_probabilities(logliks: Sequence[float], tokens: Sequence[int],
                         score: Literal["mean", "sum"] = "mean") -> np.ndarray:
    """p_LLM over the library from per-skill log-likelihoods: softmax of the mean token
    log-probability (``mean``) or of the whole line's log-probability (``sum``)."""
    ll = np.asarray(logliks, dtype=np.float64)
    if score == "mean":
        ll = ll / np.maximum(np.asarray(tokens, dtype=np.float64), 1.0)
    elif score != "sum":
        raise ValueError(f"score must be mean or sum, got {score!r}")
    p = np.exp(ll - ll.max())
    return p / p.sum()


@dataclass
class SkillPlanner:
    """``name`` over ``library`` (annotations). ``llm_distribution(instruction, executed) ->
    (p_llm [num_skills], fallback or None)`` is the LLM part; see :func:`llm_distribution`."""

    name: PlannerName
    library: list[str]
    llm_distribution: Callable[[str, list[str]], tuple[np.ndarray, str | None]]
    cache: PlanCache = field(default_factory=PlanCache)
    cache_tag: str = ""  # what else shapes p_LLM (model, scoring, sampling), for the cache key
    llm_calls: int = 0  # uncached
    plans: int = 0

    def __post_init__(self):
        if self.name not in ("saycan", "saycan-p"):
            raise ValueError(f"a skill planner is saycan or saycan-p, got {self.name!r}")
        if not self.library:
            raise ValueError("the planner's skill library is empty")

    def plan(self, instruction: str, executed: list[str], values: np.ndarray) -> Plan:
        """The skill to execute next. ``values: [num_skills]``, V(s, z) in the current state."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (len(self.library),):
            raise ValueError(f"expected {len(self.library)} values, got shape {values.shape}")
        key = PlanCache.key(self.name, self.cache_tag, instruction, list(executed), self.library)
        hit = self.cache.get(key)
        if hit is None:
            p, fallback = self.llm_distribution(instruction, list(executed))
            p = np.asarray(p, dtype=np.float64)
            self.llm_calls += 1
            self.cache.put(key, {"planner": self.name, "instruction": instruction,
                                 "executed": list(executed), "p_llm": [float(x) for x in p],
                                 "fallback": fallback})
        else:
            p, fallback = np.asarray(hit["p_llm"], dtype=np.float64), hit.get("fallback")
        self.plans += 1
        product = p * np.clip(values, 0.0, 1.0)
        if product.max() <= 0:
            # no skill is both proposed and valued: follow the LLM, V breaking its ties
            index = int(np.lexsort((-values, -p))[0])
            fallback = fallback or "no skill with p_llm * V > 0"
        else:
            index = int(np.argmax(product))
        return Plan(index, self.library[index], p, values, hit is not None, fallback)


def llm_distribution(llm, name: PlannerName, library: list[str],
                     saycan_score: Literal["mean", "sum"] = "mean") -> Callable:
    """The LLM part of a planner on an ``LLMService`` (or anything with its ``score`` and
    ``propose_for_instruction``)."""

    def saycan(instruction: str, executed: list[str]):
        answer = llm.score(instruction, executed, library)
        scores = answer.transcript.get("scores")
        if not scores:  # a fallback answer carries no per-skill scores
            return np.full(len(library), 1 / len(library)), answer.transcript.get(
                "fallback", "no scores")
        return saycan_probabilities(answer.value, [s["tokens"] for s in scores],
                                    saycan_score), None

    def proposals(instruction: str, executed: list[str]):
        answer = llm.propose_for_instruction(instruction, executed, library)
        return np.asarray(answer.value, dtype=np.float64), answer.transcript.get("fallback")

    if name == "saycan":
        return saycan
    if name == "saycan-p":
        return proposals
    raise ValueError(f"no LLM distribution for planner {name!r}")


@dataclass
class ProgramPlanner:
    """ProgPrompt over ``library`` (annotations). ``write_program(instruction) -> (library
    indices in call order, fallback or None)`` is the LLM part, asked once per instruction."""

    library: list[str]
    write_program: Callable[[str], tuple[list[int], str | None]]
    cache: PlanCache = field(default_factory=PlanCache)
    cache_tag: str = ""
    name: PlannerName = "progprompt"
    llm_calls: int = 0  # uncached
    plans: int = 0

    def __post_init__(self):
        if not self.library:
            raise ValueError("the planner's skill library is empty")

    def program(self, instruction: str) -> tuple[list[int], bool, str | None]:
        """(library indices, cache hit, fallback) of ``instruction``'s program."""
        key = PlanCache.key(self.name, self.cache_tag, instruction, self.library)
        hit = self.cache.get(key)
        if hit is None:
            indices, fallback = self.write_program(instruction)
            indices = [int(i) for i in indices]
            self.llm_calls += 1
            self.cache.put(key, {"planner": self.name, "instruction": instruction,
                                 "program": indices, "fallback": fallback})
        else:
            indices, fallback = [int(i) for i in hit["program"]], hit.get("fallback")
        self.plans += 1
        return indices, hit is not None, fallback


def function_name(text: str) -> str:
    """A skill's annotation as a Python function name, as ProgPrompt writes actions ("Pick up
    the mug." -> ``pick_up_the_mug``)."""
    name = re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")
    return name if name and not name[0].isdigit() else f"do_{name}"


def program_writer(llm, library: list[str], objects: list[str]) -> Callable:
    """The LLM part of :class:`ProgramPlanner` on an ``LLMService`` (its ``program``)."""

    def write(instruction: str):
        answer = llm.program(instruction, library, objects)
        return list(answer.value), answer.transcript.get("fallback")

    return write
