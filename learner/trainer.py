"""The learner's training half: the IQL learner, its replay, and when it updates.

The replay mixes the offline dataset with online data 50/50 per batch (TorchRL buffers,
:class:`~learner.replay.MixedReplay`). Two ways to train, after the first ``warmup_episodes``
episodes (the paper's 50 initial rollouts) have been stored:

* ``mode="sync"``: ``updates_per_episode`` updates (the paper's 15) inside every
  :meth:`Trainer.store`; the caller waits for them.
* ``mode="async"`` (default of a run): a training thread updates continuously, paced by a
  :class:`~learner.rate_limiter.SampleToInsertRatio` that counts trained episodes as inserts
  and updates as samples, ``updates_per_episode`` samples per insert: after :meth:`finish`
  every trained episode has had exactly its updates, however long the episodes grow. (With an
  explicit ``samples_per_insert`` the limiter counts online rows instead: that many online
  rows trained on per online row stored.) Storing never waits behind an update, only behind
  the limiter when the learner lags by more than its tolerance.

Either way a new policy version is published every ``updates_per_episode`` updates: the acting
weights go through ``publish`` once (``ray.put`` on Ray, a copy in one process) and workers
fetch them only when the version changed.

CIC practice (``settings.cic``, ``--next-skill cic``) changes what an update sees, not when it
runs: batches are online rows only, conditioned on the skill vectors they were collected with;
before every IQL update the CIC discriminator takes its contrastive step on the batch and the
batch's rewards are replaced by CIC's intrinsic ones (:meth:`Trainer.cic_batch`).
"""

from __future__ import annotations

import copy
import errno
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path

from tensordict import TensorDict

from boss.checkpoint import CheckpointError, first_sentence
from boss.config import LearnerSettings
from boss.data.dataset import SkillDataset
from boss.envs.scene import get_scene
from boss.episode import Episode
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
from boss.pretrained import dataset_for
from learner.checkpoint import load_learner
from learner.cic import CICObjective
from learner.group import GroupFailed
from learner.rate_limiter import SampleToInsertRatio
from learner.replay import MixedReplay, as_tensordicts, with_language_ids
from learner.rows import episode_rows


class Trainer:
    def __init__(self, checkpoint: Path, dataset: Path | None, settings: LearnerSettings,
                 publish: Callable | None = None):
        self.settings = settings
        self.learner, self.config = load_learner(checkpoint, imitate=settings.imitate,
                                                 advantage_steps=settings.advantage_steps,
                                                 device=settings.device)
        self.history = self.config.network.history
        self.table = LanguageTable(LanguageEmbedder(default_cache_dir()))
        dataset = dataset_for(self.config.dataset, dataset)  # default: pretraining
        iql = self.config.iql
        self.replay = MixedReplay(SkillDataset.load(dataset), self.table, iql.batch_size,
                                  self.history, advantage_steps=iql.advantage_steps,
                                  gamma=iql.gamma, skill_rows=settings.cic is not None,
                                  online_capacity=settings.replay_capacity_rows)
        self.scene = get_scene(self.config.scene)
        # CIC: its discriminator reads the scene's skill-independent state features
        self.cic = (CICObjective(self.scene.state_feature_dim(self.config.observation),
                                 settings.cic, settings.device)
                    if settings.cic is not None else None)
        self.limiter: SampleToInsertRatio | None = None
        # in one process: a copy, so that later updates do not change a published version
        self._publish = publish or copy.deepcopy
        self.policy_version = 0
        self.episodes = 0
        self.env_steps = 0
        self.online_rows = 0
        self.trained_rows = 0  # rows of the episodes after the warm-up
        self.updates = 0
        self.update_seconds = 0.0
        # where the learner's time goes, in seconds (summary.json's learner_seconds): updates,
        # drawing batches, relabelling and embedding ingested episodes, publishing weights
        self.seconds = {"update": 0.0, "sample": 0.0, "relabel": 0.0, "publish": 0.0}
        # wall-clock times (time.time(), for the driver on the same node) at which this
        # process stored its first episode, its latest warm-up episode and its latest one:
        # where a run's seconds go (summary.json's seconds_by_phase); not checkpointed
        self.stored_at: dict[str, float] = {}
        self.metrics: dict[str, float] = {}
        self.lock = threading.RLock()  # replay and counters
        self.networks = threading.Lock()  # the learner's weights: one update or save at a time
        self._thread: threading.Thread | None = None
        self._finishing = False
        self._error: BaseException | None = None
        self._updates_at_version: dict[int, int] = {}
        self._published: tuple[int, object] | None = None
        self.group = None  # a learner group (learner.group), when the run has several ranks
        self._peers = None

    def start_group(self, peers, checkpoint: Path) -> None:
        """Share every update with ``settings.num_learners - 1`` more learner ranks (after any
        resume: they start from this learner's weights and optimiser state)."""
        self.group = peers.start(self.learner, checkpoint, self.settings)
        self._peers = peers

    def cic_batch(self, batch: TensorDict) -> tuple[TensorDict, dict[str, float]]:
        """CIC's step on ``batch``: the discriminator's contrastive update on (s, s', z),
        then ``batch`` with its rewards replaced by the intrinsic reward of each row
        (``learner.cic.CICObjective.train_and_reward``; the scene's rewards are ignored)."""
        keys = self.scene.obs_keys
        features = self.scene.state_features({k: batch[k] for k in keys})
        next_features = self.scene.state_features({k: batch["next", k] for k in keys})
        reward, metrics = self.cic.train_and_reward(features, next_features, batch["skill"])
        stored = batch["next", "reward"]
        batch["next", "reward"] = reward.reshape(stored.shape).to(stored.device, stored.dtype)
        return batch, metrics

    def _update(self, batch: TensorDict) -> dict[str, float]:
        if self.cic is not None:
            batch, cic_metrics = self.cic_batch(batch)
            return {**self.learner.update(batch), **cic_metrics}
        if self.group is None:
            return self.learner.update(batch)
        try:
            return self.group.update(batch)
        except GroupFailed as err:
            self._peers.failed(err)  # on Ray: leaves the process, to be restarted
            raise

    def publish_first(self) -> None:
        """Publish the weights as they are now (after a resume: the checkpoint's)."""
        self._updates_at_version = {self.policy_version: self.learner.step}
        self._published = (self.policy_version, self._publish(self.learner.acting_state()))

    # --- weights ----------------------------------------------------------------------------

    def weights_if_newer(self, version: int) -> tuple[int, object] | None:
        """``(version, acting state)`` if a version newer than ``version`` was published (the
        state is whatever ``publish`` made of it: an object reference on Ray)."""
        published_version, state = self._published
        return None if version >= published_version else (published_version, state)

    def _publish_version(self) -> None:
        started = time.perf_counter()
        self.policy_version += 1
        self._updates_at_version[self.policy_version] = self.learner.step
        self._published = (self.policy_version, self._publish(self.learner.acting_state()))
        self.seconds["publish"] += time.perf_counter() - started

    # --- storing and training ---------------------------------------------------------------

    def transitions(self, episode: Episode) -> list[TensorDict]:
        """The relabelled trajectories of ``episode`` as replay rows, one part per label: the
        rows its worker built (``episode.rows``, :func:`~learner.rows.episode_rows`) or,
        for an episode without them (read back from the logs), built here."""
        started = time.perf_counter()
        if self.cic is not None:
            return self._skill_transitions(episode, started)
        texts = [label.language for label in episode.labels]
        # new names (every chain's): embedded by the worker that sent the episode, else here,
        # outside the replay's lock, which every batch takes; the table then only grows
        # under it
        if episode.label_embeddings is not None:
            self.table.embedder.remember(texts, episode.label_embeddings)
        else:
            self.table.embedder.embed(texts)
        with self.lock:  # the language table grows here and is read by every batch
            ids = self.table.add(texts)
        iql = self.config.iql
        parts = episode.rows
        if parts is None or len(parts) != len(texts) or any(
                ("nstep_return" in p) != (iql.advantage_steps > 1) for p in parts):
            if not episode.frames:
                raise ValueError(f"episode {episode.episode_id or '?'} came without its "
                                 "frames and without rows this learner can store (built "
                                 "with another --advantage-steps?)")
            parts = episode_rows(episode, self.history, iql.advantage_steps, iql.gamma,
                                 self.replay.obs_keys)
        parts = with_language_ids(as_tensordicts(parts), ids)
        self.seconds["relabel"] += time.perf_counter() - started
        return parts

    def _skill_transitions(self, episode: Episode, started: float) -> list[TensorDict]:
        """A CIC episode's rows: conditioned on its skill vector, so no language is looked
        up."""
        if episode.skill is None:
            raise ValueError(f"episode {episode.episode_id or '?'} has no skill vector; a CIC "
                             "learner stores only CIC episodes (--next-skill cic)")
        iql = self.config.iql
        parts = episode.rows
        if parts is None or len(parts) != len(episode.labels):
            if not episode.frames:
                raise ValueError(f"episode {episode.episode_id or '?'} came without its "
                                 "frames and without rows")
            parts = episode_rows(episode, self.history, iql.advantage_steps, iql.gamma,
                                 self.replay.obs_keys)
        self.seconds["relabel"] += time.perf_counter() - started
        return as_tensordicts(parts)

    def store(self, episode: Episode, parts: list[TensorDict],
              on_stored: Callable[[int, int], None]) -> None:
        """Insert ``parts`` (may wait for the rate limiter), count the episode, and train on
        it in sync mode. ``on_stored(lag in versions, lag in updates)`` runs under the replay's
        lock right after the insert, so a checkpoint sees both or neither."""
        self.raise_error()
        rows = sum(len(p) for p in parts)
        if self.limiter is not None and self._thread is None and not self._finishing:
            self._start_thread()  # a resumed run: its limiter may already wait for samples
        counted = self.limiter is not None
        if counted and not self.limiter.insert(self._inserts_of(rows)):
            raise RuntimeError("the learner stopped while an episode waited to be stored")
        with self.lock:
            for part in parts:
                self.replay.extend_online(part)
            self.episodes += 1
            self.env_steps += episode.length
            now = time.time()
            self.stored_at.setdefault("first", now)
            if self.episodes <= self.settings.warmup_episodes:
                self.stored_at["warmup_last"] = now
            self.stored_at["last"] = now
            self.online_rows += rows
            on_stored(self.policy_version - episode.policy_version,
                      self.learner.step - self._updates_at_version.get(
                          episode.policy_version, self.learner.step))
            training = self.episodes > self.settings.warmup_episodes
            self.trained_rows += rows if training else 0
            started_training = training and self.settings.mode == "async" and self.limiter is None
            if started_training:
                self._start_training(rows)
        if training and self.settings.mode == "async" and not counted and not started_training:
            # stored while another episode created the limiter: count it now
            self.limiter.insert(self._inserts_of(rows))
        if training and self.settings.mode == "sync":
            self._train_sync()

    def _train_sync(self) -> None:
        with self.networks:
            started = time.perf_counter()
            for _ in range(self.settings.updates_per_episode):
                batch = self._sample()
                update_started = time.perf_counter()
                self.metrics = self._update(batch)
                self.seconds["update"] += time.perf_counter() - update_started
                self.updates += 1
            self.update_seconds += time.perf_counter() - started
            self._publish_version()

    def _sample(self) -> TensorDict:
        started = time.perf_counter()
        with self.lock:
            batch = self.replay.sample()
        self.seconds["sample"] += time.perf_counter() - started
        return batch

    def _online_rows_per_batch(self) -> int:
        batch_size = self.config.iql.batch_size
        return batch_size if self.cic is not None else batch_size // 2  # CIC: online only

    def _counts_rows(self) -> bool:
        """Whether the limiter counts online rows (an explicit ``samples_per_insert``, or a
        limiter resumed from a checkpoint written when it always did) rather than episodes
        and updates."""
        if self.limiter is not None:
            return self.limiter.unit == "rows"
        return self.settings.samples_per_insert is not None

    def _inserts_of(self, rows: int) -> int:
        """What one stored episode of ``rows`` online rows counts as in the limiter."""
        return rows if self._counts_rows() else 1

    def _samples_per_update(self) -> int:
        return self._online_rows_per_batch() if self._counts_rows() else 1

    def _start_training(self, first_rows: int) -> None:
        """Create the limiter and start the training thread; this episode is its first
        insert. By default it counts episodes and updates, ``updates_per_episode`` per
        episode; with ``samples_per_insert`` it counts online rows at that ratio."""
        settings = self.settings
        if self._counts_rows():
            per_batch = self._online_rows_per_batch()
            self.limiter = SampleToInsertRatio(settings.samples_per_insert,
                                               settings.rate_tolerance_updates * per_batch,
                                               unit="rows")
        else:
            self.limiter = SampleToInsertRatio(settings.updates_per_episode,
                                               settings.rate_tolerance_updates, unit="episodes")
        self.limiter.inserts = self._inserts_of(first_rows)  # the driver announces it (stats)
        self._start_thread()

    def _start_thread(self) -> None:
        self._thread = threading.Thread(target=self._train, name="learner", daemon=True)
        self._thread.start()

    def _train(self) -> None:
        per_update = self._samples_per_update()
        try:
            while not (self._finishing and self.limiter.error < per_update):
                if not self.limiter.sample(per_update, timeout_s=0.5):
                    if self.limiter.closed:
                        return
                    continue
                batch = self._sample()
                with self.networks:
                    started = time.perf_counter()
                    metrics = self._update(batch)
                    self.update_seconds += time.perf_counter() - started
                    self.seconds["update"] += time.perf_counter() - started
                    with self.lock:
                        self.metrics = metrics
                        self.updates += 1
                    if self.updates % self.settings.updates_per_episode == 0:
                        self._publish_version()
        except BaseException as err:  # surfaced on the next store/stats/finish
            self._error = err
            self.limiter.close()

    def finish(self) -> None:
        """Async: train until the ratio's owed updates are done, then stop the thread and
        publish the final weights. Sync: nothing to do."""
        if self._thread is not None:
            self._finishing = True
            self._thread.join()
            self._thread = None
            self.limiter.close()
            with self.networks:
                if self.learner.step != self._updates_at_version[self.policy_version]:
                    self._publish_version()
        self.raise_error()

    def raise_error(self) -> None:
        if self._error is not None:
            raise RuntimeError(f"the learner's training thread failed: "
                               f"{type(self._error).__name__}: {self._error}") from self._error

    # --- counters ---------------------------------------------------------------------------

    def stats(self) -> dict:
        self.raise_error()
        with self.lock:
            trained_episodes = max(self.episodes - self.settings.warmup_episodes, 0)
            limiter = self.limiter
            return {
                "episodes": self.episodes, "env_steps": self.env_steps,
                "updates": self.updates, "policy_version": self.policy_version,
                "online_transitions": len(self.replay.online),
                "learner_mode": self.settings.mode,
                "num_learners": self.group.world_size if self.group else 1,
                "learner_device": self.learner.device.type,
                "updates_per_s": round(self.updates / self.update_seconds, 2)
                if self.update_seconds else 0.0,
                "updates_per_trained_episode": round(self.updates / trained_episodes, 2)
                if trained_episodes else 0.0,
                "samples_per_insert": round(limiter.samples_per_insert, 3) if limiter else None,
                "limiter_unit": limiter.unit if limiter else None,
                # what either mode achieved: online rows trained on per online row stored
                "samples_per_insert_achieved": round(
                    self.updates * self._online_rows_per_batch() / self.trained_rows, 3)
                if self.trained_rows else 0.0,
                "learner_seconds": {k: round(v, 2) for k, v in self.seconds.items()},
                "stored_at": dict(self.stored_at),
                "limiter_insert_wait_s": round(limiter.insert_wait_s, 1) if limiter else 0.0,
                "limiter_sample_wait_s": round(limiter.sample_wait_s, 1) if limiter else 0.0,
                **{f"loss/{k}": round(v, 5) for k, v in self.metrics.items()}}

    # --- checkpoints: the caller holds ``networks`` and ``lock`` ------------------------------

    def dump_replay(self, path: Path) -> str | None:
        """The online replay into a new folder beside ``path`` (TorchRL's ``dumps``), named by
        the rows stored; returns its name (None while the buffer is empty: no storage yet)."""
        if not len(self.replay.online):
            return None
        replay = f"{path.stem}-replay-{self.online_rows:010d}"
        if not (path.parent / replay).exists():
            tmp = path.parent / f".{replay}.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir(parents=True)
            try:
                # the dump writes through memory maps, where a full disk is a SIGBUS that
                # kills the process instead of an error: refuse before writing
                check_free_space(tmp, self.replay.dump_bytes())
                self.replay.online.dumps(tmp)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
            tmp.rename(path.parent / replay)
        return replay

    def state(self) -> dict:
        return {"episodes": self.episodes, "env_steps": self.env_steps,
                "policy_version": self.policy_version, "updates": self.updates,
                "online_rows": self.online_rows, "trained_rows": self.trained_rows,
                "replay_capacity_rows": self.replay.online.storage.max_size,
                "language": list(self.table.texts),
                "limiter": self.limiter.state_dict() if self.limiter else None}

    def load_state(self, state: dict, folder: Path | None, path: Path) -> None:
        """Counters, limiter and (from ``folder``) the online replay of checkpoint ``path``."""
        if folder is not None:
            if not folder.is_dir():
                raise CheckpointError(f"checkpoint {path} names its replay {folder}, which is "
                                      "missing")
            check_replay_files(folder, state.get("replay_files"), path)
            # a dump loads only into a storage of its own capacity
            saved_rows = saved_replay_capacity(state)
            if saved_rows != self.replay.online.storage.max_size:
                raise CheckpointError(
                    f"checkpoint {path} holds a replay of {saved_rows:,} rows' capacity: resume "
                    f"it with --replay-capacity-rows {saved_rows} (this run asked for "
                    f"{self.replay.online.storage.max_size:,})")
            saved = state.get("language", [])  # the replay's language ids index this table
            self.table.add(saved)
            if self.table.texts[:len(saved)] != saved:
                raise CheckpointError(f"checkpoint {path} was written with another offline "
                                      "dataset (its language table differs)")
            try:
                self.replay.online.loads(folder)
            except Exception as err:  # a damaged dump fails in many ways
                raise CheckpointError(f"checkpoint {path} names its replay {folder}, which is "
                                      f"corrupt ({first_sentence(err)})") from None
            if len(self.replay.online):
                self.replay.stored_keys()  # refuses a replay without the n-step fields it needs
        self.episodes, self.env_steps = state["episodes"], state["env_steps"]
        self.policy_version = state["policy_version"]
        self.updates = state.get("updates", 0)
        self.online_rows = state.get("online_rows", 0)
        self.trained_rows = state.get("trained_rows", 0)
        if state.get("limiter") and self.settings.mode == "async":
            self.limiter = SampleToInsertRatio(1.0, 0.0)
            self.limiter.load_state_dict(state["limiter"])


def saved_replay_capacity(state: dict) -> int:
    """The online replay's capacity in rows of a checkpoint's ``bootstrap`` state (checkpoints
    from before it was a setting held 200,000)."""
    return state.get("replay_capacity_rows", 200_000)


FREE_SPACE_MARGIN_BYTES = 64 * 2**20  # what the checkpoint beside a dump may take, and more


def check_free_space(folder: Path, needed_bytes: int) -> None:
    """OSError(ENOSPC) unless ``folder``'s file system has room for ``needed_bytes`` and a
    margin."""
    free = shutil.disk_usage(folder).free
    if free < needed_bytes + FREE_SPACE_MARGIN_BYTES:
        raise OSError(errno.ENOSPC, f"No space left on device: a replay dump of "
                      f"{needed_bytes / 2**20:.0f} MiB does not fit in the "
                      f"{free / 2**20:.0f} MiB free", str(folder))


def replay_files(folder: Path) -> dict[str, int]:
    """Every file of a replay dump and its size: what the checkpoint naming the dump records
    (TorchRL's ``loads`` reads a memory-mapped file cut short without complaint)."""
    return {str(f.relative_to(folder)): f.stat().st_size
            for f in sorted(folder.rglob("*")) if f.is_file()}


def check_replay_files(folder: Path, recorded: dict[str, int] | None, path: Path) -> None:
    """CheckpointError unless ``folder`` holds the files checkpoint ``path`` recorded, at their
    sizes (checkpoints written before the record are not checked)."""
    if recorded is None:
        return
    found = replay_files(folder)
    for name, size in recorded.items():
        if found.get(name) != size:
            what = "is missing" if name not in found else (
                f"has {found[name]:,} bytes of the {size:,} written")
            raise CheckpointError(f"checkpoint {path} names its replay {folder}, which is "
                                  f"corrupt ({name} {what})")


def remove_stale_replays(path: Path, keep: str | None) -> None:
    """Replay folders of older checkpoints at ``path`` (and dumps cut short), except ``keep``."""
    for old in [*path.parent.glob(f"{path.stem}-replay-*"),
                *path.parent.glob(f".{path.stem}-replay-*.tmp")]:
        if old.name != keep:
            shutil.rmtree(old, ignore_errors=True)
