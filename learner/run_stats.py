"""What the stored episodes say about a run, besides their rows: policy lag, LLM time, the
first-skill distribution's mass on skills that can be done from the start state, and how the
LLM's next-skill proposals were mapped onto the library."""

from __future__ import annotations

import threading
from dataclasses import asdict, dataclass

from boss.episode import Episode


@dataclass
class ProposalCounts:
    """How the LLM's next-skill proposals of a run were built (from the episodes'
    transcripts): answers used, fresh LLM calls behind them, samples drawn, samples that
    mapped to no skill (empty, or below a match threshold), fresh draws that fell back to
    uniform because no sample mapped."""

    answers: int = 0
    fresh_calls: int = 0
    samples: int = 0
    samples_dropped_empty: int = 0
    samples_dropped_below_threshold: int = 0
    uniform_fallbacks: int = 0

    def add(self, transcripts: list[dict]) -> None:
        for t in transcripts:
            if t.get("operation") != "propose":
                continue
            self.answers += 1
            if t.get("cache_hit"):
                continue
            self.fresh_calls += 1
            self.uniform_fallbacks += (t.get("draw_fallback") or t.get("fallback")) == "uniform"
            samples = t.get("samples", [])
            self.samples += len(samples)
            self.samples_dropped_empty += sum(s.get("dropped") == "empty" for s in samples)
            self.samples_dropped_below_threshold += sum(
                s.get("dropped") == "below_threshold" for s in samples)


def _mean(values: list[float]) -> float:
    return round(sum(values) / len(values), 4) if values else 0.0


class RunStats:
    """Per-episode diagnostics of the episodes stored in this learner's lifetime (a resumed
    learner starts them afresh); lag and LLM time over the last ``window`` episodes."""

    def __init__(self, window: int = 100):
        self.window = window
        self.lags: list[int] = []  # in policy versions
        self.lags_updates: list[int] = []
        self.llm_ms: list[float] = []
        self.feasible_mass: list[float] = []
        self.feasible_mass_by_rule: dict[str, list[float]] = {}
        self.proposals = ProposalCounts()
        self._lock = threading.Lock()

    def record(self, episode: Episode, lag_versions: int, lag_updates: int) -> None:
        with self._lock:
            self.lags.append(lag_versions)
            self.lags_updates.append(lag_updates)
            self.llm_ms.append(episode.llm_ms)
            if episode.first_skill is not None:
                self.feasible_mass.append(episode.first_skill.feasible_mass)
                for rule, mass in episode.first_skill.feasible_mass_by_rule.items():
                    self.feasible_mass_by_rule.setdefault(rule, []).append(mass)
            self.proposals.add(episode.llm_transcripts)

    def as_dict(self) -> dict:
        with self._lock:
            recent_llm = self.llm_ms[-self.window:]
            return {
                "policy_lag_mean": _mean(self.lags[-self.window:]),
                "policy_lag_updates_mean": _mean(self.lags_updates[-self.window:]),
                "llm_ms_per_episode": round(sum(recent_llm) / len(recent_llm), 1)
                if recent_llm else 0.0,
                "first_skill/feasible_mass": _mean(self.feasible_mass),
                **{f"first_skill/feasible_mass_{rule}": _mean(masses)
                   for rule, masses in self.feasible_mass_by_rule.items()},
                **{f"proposals/{k}": v for k, v in asdict(self.proposals).items()}}
