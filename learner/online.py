"""The learner during bootstrapping: consumes episodes as they stream in, keeps training.

:class:`OnlineLearner` is what rollout workers talk to (in one process, or as a Ray actor that
``actors/`` starts: the logic stays plain Python and is tested without Ray). It puts four parts
together, each in its own module:

* :class:`~learner.trainer.Trainer`: the IQL learner, the replay (offline data mixed with
  online data 50/50 per batch), sync or async training, published policy versions;
* :class:`~learner.library_store.LibraryStore`: the skill library, the one authoritative,
  versioned copy;
* :class:`~learner.ledger.EpisodeLedger`: which episodes are stored, so a re-sent episode is
  stored once and ``boss episodes verify`` can check the logs against the replay;
* :class:`~learner.run_stats.RunStats`: policy lag, LLM time, first-skill feasible mass, how
  the LLM's proposals were mapped.

and checkpoints them together (:meth:`OnlineLearner.save`; a CIC run's discriminator too): a
resumed or restarted learner continues where the checkpoint was written.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import torch

from boss.checkpoint import (
    CheckpointError,
    load_checkpoint,
    restore_rng_state,
    save_checkpoint,
)
from boss.config import LearnerSettings
from boss.episode import Episode
from boss.library import LibrarySkill, SkillLibrary
from learner.ledger import EpisodeLedger
from learner.library_store import LibraryStore
from learner.run_stats import RunStats

# learner.trainer (TensorDict, TorchRL) is imported where a learner is built or saved, not
# here: Ray loads an actor's class in every process that receives its handle, so each rollout
# worker and the driver import this module, and would otherwise pay seconds of start-up for
# libraries only the learner's process uses (tests/test_learner.py checks it)

__all__ = ["OnlineLearner"]


class OnlineLearner:
    def __init__(self, checkpoint: Path, dataset: Path | None, library: SkillLibrary,
                 settings: LearnerSettings, resume_from: Path | None = None,
                 restart_from: Path | None = None, publish=None, peers=None):
        from learner.trainer import Trainer

        self.settings = settings
        self.trainer = Trainer(checkpoint, dataset, settings, publish)
        # two threads or more on a CPU, alone: the update's actor and critic halves side by
        # side, each on half of them (IQLLearner.run_halves_in_parallel); a learner group
        # keeps one stream of kernels per rank, and so does a policy on the critic's trunk
        threads = settings.num_threads
        self.parallel_halves = (threads >= 2 and peers is None and settings.device == "cpu"
                                and self.trainer.learner.has_halves)
        torch.set_num_threads(threads // 2 if self.parallel_halves else threads)
        self.trainer.learner.run_halves_in_parallel(self.parallel_halves)
        # the replay's samplers and dropout draw from torch's global generator: seeded, the
        # same episodes train the same weights (a resume restores the generator's state)
        torch.manual_seed(settings.seed)
        self.library = LibraryStore(library)
        self.ledger = EpisodeLedger()
        self.run_stats = RunStats()
        self.attempt = 0  # 0 for a fresh run, +1 per resume
        self.budget_done = 0  # the env-step budget a finished invocation completed
        # restart_from: where the run checkpoints; a learner that Ray restarts after its
        # process died is constructed again with the same arguments and continues from there
        self.incarnation_token = os.urandom(8).hex()
        if resume_from is None and restart_from is not None and Path(restart_from).exists():
            resume_from = restart_from
        if resume_from is not None:
            self._resume(resume_from)
        if peers is not None:  # more learner ranks (actors.learner_peers on Ray)
            self.trainer.start_group(peers, checkpoint)
        self.trainer.publish_first()

    # --- what workers call ------------------------------------------------------------------

    def add_skill(self, skill: LibrarySkill) -> tuple[bool, SkillLibrary]:
        return self.library.add(skill)

    def library_snapshot(self) -> SkillLibrary:
        return self.library.snapshot()

    def library_if_newer(self, version: int) -> SkillLibrary | None:
        # newer only: a learner restarted from its checkpoint may be behind its workers
        return self.library.if_newer(version)

    def weights_if_newer(self, version: int) -> tuple[int, object] | None:
        return self.trainer.weights_if_newer(version)

    def ingest(self, episode: Episode) -> dict:
        """Store every relabelled trajectory of ``episode``; in sync mode also train on it. An
        episode whose id was stored (or is being stored) before is skipped (counted). A failed
        training thread is raised here (by ``store``, or ``stats`` for a skipped episode)."""
        key = episode.episode_id
        if key and not self.ledger.claim(key):
            return self.stats()
        try:
            if episode.added_skill and episode.added_primitives:  # again, after a restart
                self.library.add(LibrarySkill(episode.added_skill, episode.added_primitives,
                                              tuple(episode.executed)))

            def stored(lag_versions: int, lag_updates: int) -> None:
                if key:
                    self.ledger.commit(key, episode.length)
                self.run_stats.record(episode, lag_versions, lag_updates)

            self.trainer.store(episode, self.trainer.transitions(episode), stored)
        except BaseException:
            if key:
                self.ledger.release(key)
            raise
        return self.stats()

    # --- what the driver calls --------------------------------------------------------------

    @contextlib.contextmanager
    def exclusive(self) -> Iterator[None]:
        """No update and no batch is drawn inside (what shares this learner's process and
        draws from torch's generator, e.g. a worker building its networks, does it here)."""
        with self.trainer.networks, self.trainer.lock:
            yield

    def mark_budget_done(self, num_env_steps: int) -> None:
        """Record that the run's workers completed a budget of ``num_env_steps`` in all."""
        self.budget_done = num_env_steps

    def steps_by_worker(self) -> dict[int, int]:
        """Env steps of the stored episodes per worker id."""
        return self.ledger.steps_by_worker()

    def ledger_ids(self) -> set[str]:
        return self.ledger.ids()

    def finish(self) -> dict:
        """Async: train until the ratio's owed updates are done; see :meth:`Trainer.finish`."""
        self.trainer.finish()
        return self.stats()

    def stats(self) -> dict:
        library = self.library.snapshot()
        return {**self.trainer.stats(),
                "duplicates_skipped": self.ledger.duplicates_skipped, "attempt": self.attempt,
                "incarnation_token": self.incarnation_token,
                "steps_by_worker": self.ledger.steps_by_worker(),
                "library_version": library.version, "library_size": len(library.skills),
                "learner_threads": self.settings.num_threads,
                "learner_parallel_halves": self.parallel_halves,
                **self.run_stats.as_dict()}

    # --- checkpoints ------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """Networks, optimiser, RNG, counters, the rate limiter, the library, the ledger and the
        online replay, atomically: the replay goes to a new folder beside ``path``
        (TorchRL's ``dumps``), then ``path`` is replaced by a checkpoint naming it, then older
        replay folders are removed; a crash at any point leaves a complete checkpoint.
        ``torch.load``-able with ``weights_only=True`` (the library is plain lists). Waits for
        the update in progress, if any; an episode still waiting to be stored is in neither
        the replay nor the ledger."""
        from learner.trainer import remove_stale_replays, replay_files

        path = Path(path)
        trainer = self.trainer
        with trainer.networks, trainer.lock:
            replay = trainer.dump_replay(path)
            files = replay_files(path.parent / replay) if replay else None
            # CIC: the discriminator, its optimiser and step, beside the policy's learner
            cic = {"cic": trainer.cic.state_dict()} if trainer.cic is not None else {}
            save_checkpoint(path, trainer.learner.state_dict(), trainer.config.to_dict(), extra={
                "bootstrap": {**trainer.state(), "library": self.library.state(),
                              "attempt": self.attempt, "budget_done": self.budget_done,
                              "ledger": self.ledger.entries(), "replay": replay,
                              "replay_files": files}, **cic})
            remove_stale_replays(path, keep=replay)

    def _resume(self, path: Path) -> None:
        payload = load_checkpoint(path)
        self.trainer.learner.load_state_dict(payload["learner"])
        if "cic" in payload and self.trainer.cic is None:
            raise CheckpointError(f"checkpoint {path} was written by a CIC run (--next-skill "
                                  "cic); this learner does not practise CIC")
        if self.trainer.cic is not None and "cic" not in payload:
            raise CheckpointError(f"checkpoint {path} holds no CIC discriminator: it was not "
                                  "written by a CIC run (--next-skill cic)")
        if self.trainer.cic is not None:
            self.trainer.cic.load_state_dict(payload["cic"])
        state = payload["bootstrap"]
        self.library = LibraryStore.from_state(state["library"], self.trainer.config.scene)
        # checkpoints before the ledger kept no replay
        folder = Path(path).parent / state["replay"] if state.get("replay") else None
        self.trainer.load_state(state, folder, Path(path))
        self.ledger = EpisodeLedger(state.get("ledger", []))
        self.attempt = state.get("attempt", 0) + 1
        self.budget_done = state.get("budget_done", 0)
        restore_rng_state(payload["rng"])
