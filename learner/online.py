"""The learner during bootstrapping: consumes episodes as they stream in, keeps training.

:class:`OnlineLearner` owns the IQL learner, the replay buffer (TorchRL buffers mixing the
offline dataset with online data 50/50 per batch) and the skill library, the one authoritative,
versioned copy. Rollout workers send finished episodes to :meth:`ingest` and ask for weights
newer than the ones they hold; ``actors/launch.py`` runs this class as a Ray actor, so the
logic stays plain Python (and is tested without Ray).

Two ways to train, after the first ``warmup_episodes`` episodes (the paper's 50 initial
rollouts) have been stored:

* ``mode="sync"``: ``updates_per_episode`` updates (the paper's 15) inside every
  :meth:`ingest`; the worker that sent the episode waits for them.
* ``mode="async"`` (default): a training thread updates continuously, paced by a
  :class:`~learner.rate_limiter.SampleToInsertRatio` counted in online rows. Its ratio defaults
  to ``updates_per_episode * online rows per batch / mean rows per episode`` over the warm-up
  episodes, i.e. the same updates per episode on average; ingestion never waits behind an
  update, only behind the limiter when the learner lags by more than its tolerance.

Every stored episode's id goes into a ledger (checkpointed with the replay), so an episode sent
twice (a worker re-sending after a restart, a resumed run re-storing what its logs hold) is
stored once, and a run's logs can be checked against what was trained on
(``boss episodes verify``).

Either way a new policy version is published every ``updates_per_episode`` updates: the acting
weights go through ``publish`` once (``ray.put`` on Ray) and workers fetch them only when the
version changed. Policy lag is measured in versions and in updates.
The learner also keeps the run's diagnostics: the first-skill distribution's mass on skills
that can be done from the start state, and how the LLM's proposals were mapped.
"""

from __future__ import annotations

import copy
import os
import shutil
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import torch
from tensordict import TensorDict

from boss.bootstrap import Episode, LibrarySkill, SkillLibrary, labelled_transitions
from boss.checkpoint import CheckpointError, load_checkpoint, restore_rng_state, save_checkpoint
from boss.config import ImitateRows
from boss.data.dataset import SkillDataset
from boss.envs.scene import get_scene
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
from learner.checkpoint import load_learner
from learner.rate_limiter import SampleToInsertRatio
from learner.replay import MixedReplay

LearnerMode = Literal["async", "sync"]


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
                 resume_from: Path | None = None, warmup_episodes: int = 0,
                 mode: LearnerMode = "sync", samples_per_insert: float | None = None,
                 rate_tolerance_updates: float = 30.0, publish=None,
                 restart_from: Path | None = None, imitate: ImitateRows = "all",
                 seed: int = 0):
        if mode not in ("async", "sync"):
            raise ValueError(f"learner mode must be async or sync, not {mode!r}")
        if rate_tolerance_updates < 1:  # below half a batch, neither side could ever proceed
            raise ValueError("rate_tolerance_updates must be at least 1")
        torch.set_num_threads(num_threads)
        self.learner, self.config = load_learner(checkpoint, imitate=imitate)
        # the replay's samplers and dropout draw from torch's global generator: seeded, the
        # same episodes train the same weights (a resume restores the generator's state)
        torch.manual_seed(seed)
        self.library = library
        self.history = self.config.network.history
        self.table = LanguageTable(LanguageEmbedder(default_cache_dir()))
        dataset = dataset or self.config.dataset.path  # default: the pretraining data
        self.replay = MixedReplay(SkillDataset.load(dataset), self.table,
                                  self.config.iql.batch_size, self.history)
        self.mode = mode
        self.updates_per_episode = updates_per_episode
        self.warmup_episodes = warmup_episodes
        self.requested_samples_per_insert = samples_per_insert
        self.rate_tolerance_updates = rate_tolerance_updates
        self.limiter: SampleToInsertRatio | None = None
        # in one process: a copy, so that later updates do not change a published version
        self._publish = publish or copy.deepcopy
        self.feasible_mass: list[float] = []
        self.feasible_mass_by_rule: dict[str, list[float]] = {}
        self.proposals = ProposalCounts()
        self.policy_version = 0
        self.episodes = 0
        self.env_steps = 0
        self.online_rows = 0
        self.trained_rows = 0  # rows of the episodes after the warm-up
        self.updates = 0
        self.lags: list[int] = []
        self.lags_updates: list[int] = []
        self.llm_ms: list[float] = []
        self.ledger: dict[str, int] = {}  # stored episode id -> its env steps, in order
        self._steps_by_worker: dict[int, int] = {}  # the ledger's steps, summed per worker
        self.duplicates_skipped = 0
        self.attempt = 0  # 0 for a fresh run, +1 per resume
        self.budget_done = 0  # the env-step budget a finished invocation completed
        self.update_seconds = 0.0
        self.metrics: dict[str, float] = {}
        self._lock = threading.RLock()  # replay, counters, library
        self._networks = threading.Lock()  # the learner's weights: one update or save at a time
        self._trainer: threading.Thread | None = None
        self._finishing = False
        self._trainer_error: BaseException | None = None
        # restart_from: where the run checkpoints; a learner that Ray restarts after its
        # process died is constructed again with the same arguments and continues from there
        self.incarnation_token = os.urandom(8).hex()
        if resume_from is None and restart_from is not None and Path(restart_from).exists():
            resume_from = restart_from
        if resume_from is not None:
            self._resume(resume_from)
        self._updates_at_version = {self.policy_version: self.learner.step}
        self._published = (self.policy_version, self._publish(self.learner.acting_state()))

    # --- the library: one authoritative copy ------------------------------------------------

    def add_skill(self, skill: LibrarySkill) -> tuple[bool, SkillLibrary]:
        with self._lock:
            added = self.library.add(skill)
            return added, self.library

    def library_snapshot(self) -> SkillLibrary:
        with self._lock:
            return self.library

    def library_if_newer(self, version: int) -> SkillLibrary | None:
        # newer only: a learner restarted from its checkpoint may be behind its workers
        with self._lock:
            return self.library if self.library.version > version else None

    # --- weights ----------------------------------------------------------------------------

    def weights_if_newer(self, version: int) -> tuple[int, object] | None:
        """``(version, acting state)`` if a version newer than ``version`` was published (the
        state is whatever ``publish`` made of it: an object reference on Ray)."""
        published_version, state = self._published
        return None if version >= published_version else (published_version, state)

    def _publish_version(self) -> None:
        self.policy_version += 1
        self._updates_at_version[self.policy_version] = self.learner.step
        self._published = (self.policy_version, self._publish(self.learner.acting_state()))

    # --- training ---------------------------------------------------------------------------

    def ingest(self, episode: Episode) -> dict:
        """Store every relabelled trajectory of ``episode``; in sync mode also train on it. An
        episode whose id was stored before is skipped (counted)."""
        self._raise_trainer_error()
        with self._lock:
            if episode.episode_id and episode.episode_id in self.ledger:
                self.duplicates_skipped += 1
                return self.stats()
            if episode.episode_id:  # claimed now: a concurrent re-send waits for nothing
                self.ledger[episode.episode_id] = episode.length
                self._count_for_worker(episode.episode_id, episode.length)
            if episode.added_skill and episode.added_primitives:  # again, after a restart
                self.library.add(LibrarySkill(episode.added_skill, episode.added_primitives,
                                              tuple(episode.executed)))
        with self._lock:  # the language table grows here and is read by every batch
            ids = [self.table.add([label.language])[0] for label in episode.labels]
        parts = [TensorDict(labelled_transitions(episode, label, language_id, self.history),
                            batch_size=[label.end - label.start])
                 for label, language_id in zip(episode.labels, ids, strict=True)]
        rows = sum(len(p) for p in parts)
        if self.limiter is not None and self._trainer is None and not self._finishing:
            self._start_thread()  # a resumed run: its limiter may already wait for samples
        counted = self.limiter is not None
        if counted and not self.limiter.insert(rows):
            raise RuntimeError("the learner stopped while an episode waited to be stored")
        with self._lock:
            for part in parts:
                self.replay.extend_online(part)
            self.episodes += 1
            self.env_steps += episode.length
            self.online_rows += rows
            self.lags.append(self.policy_version - episode.policy_version)
            self.lags_updates.append(self.learner.step - self._updates_at_version.get(
                episode.policy_version, self.learner.step))
            self.llm_ms.append(episode.llm_ms)
            self._record_diagnostics(episode)
            training = self.episodes > self.warmup_episodes
            self.trained_rows += rows if training else 0
            started_training = (training and self.mode == "async"
                                and self.limiter is None)
            if started_training:
                self._start_training(rows)
        if training and self.mode == "async" and not counted and not started_training:
            # stored while another episode created the limiter: count its rows now
            self.limiter.insert(rows)
        if training and self.mode == "sync":
            with self._networks:
                started = time.perf_counter()
                for _ in range(self.updates_per_episode):
                    with self._lock:
                        batch = self.replay.sample()
                    self.metrics = self.learner.update(batch)
                    self.updates += 1
                self.update_seconds += time.perf_counter() - started
                self._publish_version()
        return self.stats()

    def mark_budget_done(self, num_env_steps: int) -> None:
        """Record that the run's workers completed a budget of ``num_env_steps`` in all."""
        self.budget_done = num_env_steps

    def steps_by_worker(self) -> dict[int, int]:
        """Env steps of the stored episodes per worker id."""
        with self._lock:
            return dict(self._steps_by_worker)

    def _count_for_worker(self, episode_id: str, length: int) -> None:
        from boss.episode_log import worker_of

        worker = worker_of(episode_id)
        self._steps_by_worker[worker] = self._steps_by_worker.get(worker, 0) + length

    def ledger_ids(self) -> set[str]:
        with self._lock:
            return set(self.ledger)

    def _online_rows_per_batch(self) -> int:
        return self.config.iql.batch_size // 2

    def _start_training(self, first_rows: int) -> None:
        """Create the limiter (ratio derived from the episodes so far unless given; this
        episode's rows are its first inserts) and start the training thread."""
        per_batch = self._online_rows_per_batch()
        ratio = self.requested_samples_per_insert or (
            self.updates_per_episode * per_batch / (self.online_rows / self.episodes))
        self.limiter = SampleToInsertRatio(ratio, self.rate_tolerance_updates * per_batch)
        self.limiter.inserts = first_rows  # the driver announces the ratio (stats)
        self._start_thread()

    def _start_thread(self) -> None:
        self._trainer = threading.Thread(target=self._train, name="learner", daemon=True)
        self._trainer.start()

    def _train(self) -> None:
        per_batch = self._online_rows_per_batch()
        try:
            while not (self._finishing and self.limiter.error < per_batch):
                if not self.limiter.sample(per_batch, timeout_s=0.5):
                    if self.limiter.closed:
                        return
                    continue
                with self._lock:
                    batch = self.replay.sample()
                with self._networks:
                    started = time.perf_counter()
                    metrics = self.learner.update(batch)
                    self.update_seconds += time.perf_counter() - started
                    with self._lock:
                        self.metrics = metrics
                        self.updates += 1
                    if self.updates % self.updates_per_episode == 0:
                        self._publish_version()
        except BaseException as err:  # surfaced on the next ingest/stats/finish
            self._trainer_error = err
            self.limiter.close()

    def finish(self) -> dict:
        """Async: train until the ratio's owed updates are done, then stop the thread and
        publish the final weights. Sync: nothing to do."""
        if self._trainer is not None:
            self._finishing = True
            self._trainer.join()
            self._trainer = None
            self.limiter.close()
            with self._networks:
                if self.learner.step != self._updates_at_version[self.policy_version]:
                    self._publish_version()
        self._raise_trainer_error()
        return self.stats()

    def _raise_trainer_error(self) -> None:
        if self._trainer_error is not None:
            raise RuntimeError(f"the learner's training thread failed: "
                               f"{type(self._trainer_error).__name__}: {self._trainer_error}"
                               ) from self._trainer_error

    def _record_diagnostics(self, episode: Episode) -> None:
        if episode.first_skill is not None:
            self.feasible_mass.append(episode.first_skill.feasible_mass)
            for rule, mass in episode.first_skill.feasible_mass_by_rule.items():
                self.feasible_mass_by_rule.setdefault(rule, []).append(mass)
        self.proposals.add(episode.llm_transcripts)

    def stats(self) -> dict:
        self._raise_trainer_error()
        with self._lock:
            recent, recent_updates = self.lags[-100:], self.lags_updates[-100:]
            trained_episodes = max(self.episodes - self.warmup_episodes, 0)
            limiter = self.limiter
            return {
                "episodes": self.episodes, "env_steps": self.env_steps,
                "updates": self.updates, "policy_version": self.policy_version,
                "duplicates_skipped": self.duplicates_skipped, "attempt": self.attempt,
                "incarnation_token": self.incarnation_token,
                "steps_by_worker": dict(self._steps_by_worker),
                "library_version": self.library.version,
                "library_size": len(self.library.skills),
                "online_transitions": len(self.replay.online),
                "learner_mode": self.mode,
                "updates_per_s": round(self.updates / self.update_seconds, 2)
                if self.update_seconds else 0.0,
                "updates_per_trained_episode": round(self.updates / trained_episodes, 2)
                if trained_episodes else 0.0,
                "samples_per_insert": round(limiter.samples_per_insert, 3) if limiter else None,
                # what either mode achieved: online rows trained on per online row stored
                "samples_per_insert_achieved": round(
                    self.updates * self._online_rows_per_batch() / self.trained_rows, 3)
                if self.trained_rows else 0.0,
                "limiter_insert_wait_s": round(limiter.insert_wait_s, 1) if limiter else 0.0,
                "limiter_sample_wait_s": round(limiter.sample_wait_s, 1) if limiter else 0.0,
                "policy_lag_mean": _mean(recent),
                "policy_lag_updates_mean": _mean(recent_updates),
                "llm_ms_per_episode": round(sum(self.llm_ms[-100:]) / len(self.llm_ms[-100:]),
                                            1) if self.llm_ms else 0.0,
                "first_skill/feasible_mass": _mean(self.feasible_mass),
                **{f"first_skill/feasible_mass_{rule}": _mean(masses)
                   for rule, masses in self.feasible_mass_by_rule.items()},
                **{f"proposals/{k}": v for k, v in asdict(self.proposals).items()},
                **{f"loss/{k}": round(v, 5) for k, v in self.metrics.items()}}

    # --- checkpoints ------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """Networks, optimiser, RNG, counters, the rate limiter, the library, the ledger and the
        online replay, atomically: the replay goes to a new folder beside ``path``
        (TorchRL's ``dumps``), then ``path`` is replaced by a checkpoint naming it, then older
        replay folders are removed; a crash at any point leaves a complete checkpoint.
        ``torch.load``-able with ``weights_only=True`` (the library is plain lists). Waits for
        the update in progress, if any."""
        path = Path(path)
        with self._networks, self._lock:
            library = {"version": self.library.version,
                       "skills": [{"text": s.text, "annotations": list(s.annotations),
                                   "primitives": [str(p) for p in s.primitives]}
                                  for s in self.library.skills]}
            # named by the rows stored; an empty buffer has no storage to dump yet
            replay = f"{path.stem}-replay-{self.online_rows:010d}" if len(self.replay.online) \
                else None
            if replay and not (path.parent / replay).exists():
                tmp = path.parent / f".{replay}.tmp"
                shutil.rmtree(tmp, ignore_errors=True)
                tmp.mkdir(parents=True)
                self.replay.online.dumps(tmp)
                tmp.rename(path.parent / replay)
            save_checkpoint(path, self.learner.state_dict(), self.config.to_dict(), extra={
                "bootstrap": {"library": library, "episodes": self.episodes,
                              "env_steps": self.env_steps, "policy_version": self.policy_version,
                              "updates": self.updates, "online_rows": self.online_rows,
                              "trained_rows": self.trained_rows, "attempt": self.attempt,
                              "budget_done": self.budget_done,
                              "ledger": [[k, v] for k, v in self.ledger.items()],
                              "replay": replay,
                              "language": list(self.table.texts),
                              "limiter": self.limiter.state_dict() if self.limiter else None}})
            stale = [*path.parent.glob(f"{path.stem}-replay-*"),
                     *path.parent.glob(f".{path.stem}-replay-*.tmp")]  # a dump cut short
            for old in stale:
                if old.name != replay:
                    shutil.rmtree(old, ignore_errors=True)

    def _resume(self, path: Path) -> None:
        payload = load_checkpoint(path)
        self.learner.load_state_dict(payload["learner"])
        state = payload["bootstrap"]
        scene = get_scene(self.config.scene)
        self.library = SkillLibrary(
            [LibrarySkill(s["text"], tuple(scene.parse_primitive(p)
                                            for p in s["primitives"]),
                          tuple(s["annotations"])) for s in state["library"]["skills"]],
            state["library"]["version"])
        if state.get("replay"):  # checkpoints before the ledger kept no replay
            folder = Path(path).parent / state["replay"]
            if not folder.is_dir():
                raise CheckpointError(f"checkpoint {path} names its replay {folder}, which is "
                                      "missing")
            saved = state.get("language", [])  # the replay's language ids index this table
            self.table.add(saved)
            if self.table.texts[:len(saved)] != saved:
                raise CheckpointError(f"checkpoint {path} was written with another offline "
                                      "dataset (its language table differs)")
            self.replay.online.loads(folder)
        self.ledger = dict(state.get("ledger", []))
        for key, length in self.ledger.items():
            self._count_for_worker(key, length)
        self.attempt = state.get("attempt", 0) + 1
        self.budget_done = state.get("budget_done", 0)
        restore_rng_state(payload["rng"])
        self.episodes, self.env_steps = state["episodes"], state["env_steps"]
        self.policy_version = state["policy_version"]
        self.updates = state.get("updates", 0)
        self.online_rows = state.get("online_rows", 0)
        self.trained_rows = state.get("trained_rows", 0)
        if state.get("limiter") and self.mode == "async":
            self.limiter = SampleToInsertRatio(1.0, 0.0)
            self.limiter.load_state_dict(state["limiter"])
