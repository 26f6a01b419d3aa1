"""The methods ``boss report`` compares: each one's recipe, defined once.

A recipe says how a method's policy is trained from the shared pretrained checkpoint
(nothing, bootstrapping with some settings, or more offline IQL updates) and how it is
evaluated zero-shot (the policy on the instruction, or a SayCan-family planner over the
floorplan's primitive skills). "P" is BOSS's skill **p**roposal mechanism (the LLM generates
next steps, mapped to library skills), "F" a policy **f**ine-tuned in the target floorplan by
practising single skills drawn by value, as in the paper's baselines.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class Method:
    name: str
    title: str
    """As the paper's tables name it."""
    training: Literal["none", "bootstrap", "offline-matched", "reuse"]
    """none: the pretrained policy; bootstrap: `boss bootstrap` with the settings below;
    offline-matched: more offline IQL updates, as many as ``matched_to``'s run did; reuse:
    ``checkpoint_of``'s trained policy."""
    recipe: str
    """One line for the README and the report."""
    next_skill: str = "llm"
    no_llm: bool = False
    max_chain_skills: int = 2
    llm_model: str | None = None
    """Bootstrapping LLM, if not the report's."""
    planner: str = "none"
    matched_to: str | None = None
    checkpoint_of: str | None = None

    @property
    def depends_on(self) -> str | None:
        return self.matched_to or self.checkpoint_of


METHODS: dict[str, Method] = {m.name: m for m in (
    Method("no-bootstrap", "No Bootstrap", "none",
           "the pretrained policy, conditioned on the instruction"),
    Method("no-bootstrap-matched", "No Bootstrap (matched)", "offline-matched",
           "the pretrained policy trained further on the offline data for exactly as many IQL "
           "updates as the same seed's BOSS run did", matched_to="boss"),
    Method("boss", "BOSS", "bootstrap",
           "bootstrapping: first skill by V, next skill proposed by the LLM, chains named by "
           "the LLM and added to the library"),
    Method("boss-rand", "BOSS-Rand", "bootstrap",
           "bootstrapping with the next skill drawn uniformly and chains named by concatenating "
           "their annotations; no LLM (the paper's ablation)", next_skill="random", no_llm=True),
    Method("boss-rand-llm-names", "BOSS-Rand (LLM names)", "bootstrap",
           "as BOSS-Rand, but the LLM names the random chains (this project's earlier "
           "BOSS-Rand)", next_skill="random"),
    Method("boss-weak", "BOSS (SmolLM2-135M)", "bootstrap",
           "BOSS with the weaker LLM (the paper's BOSS-OPT1 ablation)",
           llm_model="smollm2-135m"),
    Method("saycan", "SayCan", "none",
           "SayCan over the floorplan's primitives: argmax p_LLM(skill) * clamp(V, 0, 1), "
           "p_LLM from the LLM scoring each skill, on the pretrained policy", planner="saycan"),
    Method("saycan-p", "SayCan+P", "none",
           "SayCan with BOSS's proposal mechanism: the LLM generates next steps, mapped to "
           "skills; on the pretrained policy", planner="saycan-p"),
    Method("saycan-pf", "SayCan+PF", "bootstrap",
           "SayCan+P on a policy fine-tuned in the floorplan by practising single skills drawn "
           "by V (no chaining, no LLM) for the same budget", next_skill="random", no_llm=True,
           max_chain_skills=1, planner="saycan-p"),
    Method("saycan-boss", "SayCan+BOSS", "reuse",
           "SayCan+P on the same seed's BOSS checkpoint", planner="saycan-p",
           checkpoint_of="boss"),
    Method("progprompt", "ProgPrompt", "none",
           "ProgPrompt: the LLM writes each task once as a program over the library's skills "
           "(example tasks as functions), its calls mapped to skills and executed in order, "
           "open-loop, on the pretrained policy (the paper's real-robot baseline)",
           planner="progprompt"),
    Method("cic", "CIC", "bootstrap",
           "CIC (unsupervised RL): the pretrained policy fine-tuned by IQL on CIC's intrinsic "
           "reward, each episode following a random skill vector in the sentence-embedding "
           "space for 200 steps; online rows only; no library, no LLM",
           next_skill="cic", no_llm=True, max_chain_skills=1),
    Method("oracle", "Oracle", "bootstrap",
           "bootstrapping on the floorplan's evaluation tasks themselves (true primitive "
           "order, also labelled with the instruction; no LLM): the upper bound and the "
           "normaliser", next_skill="oracle", no_llm=True),
)}

DEFAULT_METHODS = ("no-bootstrap", "no-bootstrap-matched", "boss", "boss-rand", "boss-weak",
                   "saycan", "saycan-p", "saycan-pf", "saycan-boss", "oracle")


def resolve_methods(names: tuple[str, ...] | list[str]) -> list[Method]:
    """The named methods plus those they depend on, each once, dependencies first."""
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        raise ValueError(f"unknown method {unknown[0]!r}; known: {', '.join(METHODS)}")
    ordered: list[Method] = []

    def visit(name: str) -> None:
        method = METHODS[name]
        if method.depends_on:
            visit(method.depends_on)
        if method not in ordered:
            ordered.append(method)

    for name in names:
        visit(name)
    return ordered
