"""The learner during bootstrapping: consumes episodes as they stream in, keeps training.

:class:`OnlineLearner` owns the IQL learner, the replay buffer (TorchRL buffers mixing the
offline dataset with online data 50/50 per batch) and the skill library, the one authoritative,
versioned copy. Rollout workers send finished episodes to :meth:`ingest` and ask for weights
newer than the ones they hold; ``actors/launch.py`` runs this class as a Ray actor, so the
logic stays plain Python (and is tested without Ray).

Updates run at ``updates_per_episode`` per ingested episode (the paper's 15 per rollout),
after the first ``warmup_episodes`` episodes (the paper's 50 initial rollouts) have been stored.
The learner also keeps the run's diagnostics: the first-skill distribution's mass on skills
that can be done from the start state, and how the LLM's proposals were mapped.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDict

from boss.bootstrap import Episode, LibrarySkill, SkillLibrary, labelled_transitions
from boss.data.household_dataset import HouseholdDataset
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
from learner.checkpoint import load_checkpoint, save_checkpoint
from learner.pretrain import load_learner
from learner.replay import MixedReplay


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


class OnlineLearner:
    def __init__(self, checkpoint: Path, dataset: Path | None, library: SkillLibrary,
                 updates_per_episode: int = 15, num_threads: int = 1,
                 resume_from: Path | None = None, warmup_episodes: int = 0):
        torch.set_num_threads(num_threads)
        self.learner, self.config = load_learner(checkpoint)
        self.library = library
        self.history = self.config.network.history
        self.table = LanguageTable(LanguageEmbedder(default_cache_dir()))
        dataset = dataset or self.config.dataset.path  # default: the pretraining data
        self.replay = MixedReplay(HouseholdDataset.load(dataset), self.table,
                                  self.config.iql.batch_size, self.history)
        self.updates_per_episode = updates_per_episode
        self.warmup_episodes = warmup_episodes
        self.feasible_mass: list[float] = []
        self.feasible_mass_by_rule: dict[str, list[float]] = {}
        self.proposals = ProposalCounts()
        self.policy_version = 0
        self.episodes = 0
        self.env_steps = 0
        self.updates = 0
        self.lags: list[int] = []
        self.llm_ms: list[float] = []
        self.update_seconds = 0.0
        self.metrics: dict[str, float] = {}
        if resume_from is not None:
            self._resume(resume_from)

    # --- the library: one authoritative copy ------------------------------------------------

    def add_skill(self, skill: LibrarySkill) -> tuple[bool, SkillLibrary]:
        added = self.library.add(skill)
        return added, self.library

    def library_snapshot(self) -> SkillLibrary:
        return self.library

    # --- weights ----------------------------------------------------------------------------

    def weights_if_newer(self, version: int) -> tuple[int, dict] | None:
        if version >= self.policy_version:
            return None
        return self.policy_version, self.learner.acting_state()

    # --- training ---------------------------------------------------------------------------

    def ingest(self, episode: Episode) -> dict:
        """Store every relabelled trajectory of ``episode`` and train on it."""
        for label in episode.labels:
            rows = labelled_transitions(episode, label, self.table.add([label.language])[0],
                                        self.history)
            self.replay.extend_online(TensorDict(rows, batch_size=[label.end - label.start]))
        self.episodes += 1
        self.env_steps += episode.length
        self.lags.append(self.policy_version - episode.policy_version)
        self.llm_ms.append(episode.llm_ms)
        self._record_diagnostics(episode)
        if self.episodes <= self.warmup_episodes:
            return self.stats()
        started = time.perf_counter()
        for _ in range(self.updates_per_episode):
            self.metrics = self.learner.update(self.replay.sample())
            self.updates += 1
        self.update_seconds += time.perf_counter() - started
        self.policy_version += 1
        return self.stats()

    def _record_diagnostics(self, episode: Episode) -> None:
        if episode.first_skill is not None:
            self.feasible_mass.append(episode.first_skill.feasible_mass)
            for rule, mass in episode.first_skill.feasible_mass_by_rule.items():
                self.feasible_mass_by_rule.setdefault(rule, []).append(mass)
        self.proposals.add(episode.llm_transcripts)

    def stats(self) -> dict:
        recent = self.lags[-100:]
        return {"episodes": self.episodes, "env_steps": self.env_steps, "updates": self.updates,
                "policy_version": self.policy_version, "library_version": self.library.version,
                "library_size": len(self.library.skills),
                "online_transitions": len(self.replay.online),
                "updates_per_s": round(self.updates / self.update_seconds, 2)
                if self.update_seconds else 0.0,
                "policy_lag_mean": round(sum(recent) / len(recent), 2) if recent else 0.0,
                "llm_ms_per_episode": round(sum(self.llm_ms[-100:]) / len(self.llm_ms[-100:]), 1)
                if self.llm_ms else 0.0,
                "first_skill/feasible_mass": _mean(self.feasible_mass),
                **{f"first_skill/feasible_mass_{rule}": _mean(masses)
                   for rule, masses in self.feasible_mass_by_rule.items()},
                **{f"proposals/{k}": v for k, v in asdict(self.proposals).items()},
                **{f"loss/{k}": round(v, 5) for k, v in self.metrics.items()}}

    # --- checkpoints ------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """Networks, optimiser, counters and the library, atomically (``torch.load``-able with
        ``weights_only=True``: the library is stored as plain lists)."""
        library = {"version": self.library.version,
                   "skills": [{"text": s.text, "annotations": list(s.annotations),
                               "primitives": [{**asdict(p), "kind": int(p.kind)}
                                              for p in s.primitives]}
                              for s in self.library.skills]}
        save_checkpoint(path, self.learner.state_dict(), self.config.to_dict(), extra={
            "bootstrap": {"library": library, "episodes": self.episodes,
                          "env_steps": self.env_steps, "policy_version": self.policy_version}})

    def _resume(self, path: Path) -> None:
        from boss.envs.household.skills import Skill, SkillKind

        payload = load_checkpoint(path)
        self.learner.load_state_dict(payload["learner"])
        state = payload["bootstrap"]
        self.library = SkillLibrary(
            [LibrarySkill(s["text"], tuple(Skill(**{**p, "kind": SkillKind(p["kind"])})
                                          for p in s["primitives"]),
                          tuple(s["annotations"])) for s in state["library"]["skills"]],
            state["library"]["version"])
        self.episodes, self.env_steps = state["episodes"], state["env_steps"]
        self.policy_version = state["policy_version"]
