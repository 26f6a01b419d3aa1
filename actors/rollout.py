"""Rollout workers: several households and a policy copy each, streaming episodes to the learner.

A :class:`RolloutWorker` runs the BOSS loop (:class:`boss.bootstrap.Practice`, the same code a
one-process run uses; with ``--next-skill cic`` around CIC's rollouts,
:class:`boss.cic_practice.CICPractice`) over ``num_envs`` environments with one batched forward
pass per step, logs every finished episode to its own MCAP files, and hands the episode to the
learner. Weights come back from the learner stamped with a ``policy_version`` (Ray's object store
carries them); every episode records the version it was collected with, so the learner can
measure policy lag. The skill library lives in the learner: new composites are sent there, and
the worker acts on the snapshot it returns.

The worker talks to the learner and the LLM through small clients (:class:`RayLearnerClient`,
``LLMPool``), so the same class runs in-process in tests.
"""

from __future__ import annotations

import functools
import os
import time
from dataclasses import asdict
from pathlib import Path

import ray
import torch

from boss.bootstrap import (
    BootstrapConfig,
    Bootstrapper,
    Practice,
    learner_callables,
    llm_callables,
    no_llm_callables,
)
from boss.cic_practice import CICPractice
from boss.envs.scene import scene_of
from boss.episode_log import EpisodeLogWriter, episode_id
from boss.models.language import LanguageEmbedder, LanguageTable, default_cache_dir
from learner.acting import ActingNetworks
from learner.rows import episode_rows

INGEST_GROUP = "ingest"
MAX_IN_FLIGHT = 2


def learner_concurrency(num_workers: int, mode: str) -> dict:
    """``ray.remote`` arguments for the learner actor. Async: every worker's ingests (up to
    ``MAX_IN_FLIGHT + 1`` at once, each possibly waiting for the rate limiter) get threads of
    their own group, so weights, library and stats calls never queue behind them; sync: one
    call at a time (a worker's ingest and its updates finish before the next call)."""
    if mode != "async":
        return {"max_concurrency": 1}
    return {"max_concurrency": 3,
            "concurrency_groups": {INGEST_GROUP: (MAX_IN_FLIGHT + 1) * num_workers}}


class RayLearnerClient:
    """The learner actor seen from a worker; ``ingest`` keeps at most ``max_in_flight``
    episodes unacknowledged, so collection overlaps training without running away from it.
    ``ingest_group``: the learner's concurrency group for ingests (see
    :func:`learner_concurrency`), if it has one."""

    def __init__(self, handle, max_in_flight: int = MAX_IN_FLIGHT,
                 ingest_group: str | None = None):
        self.handle = handle
        self.max_in_flight = max_in_flight
        self._ingest = (handle.ingest.options(concurrency_group=ingest_group)
                        if ingest_group else handle.ingest)
        self._in_flight: list = []
        self.last_stats: dict = {}

    def ingest(self, episode) -> dict:
        self._in_flight.append(self._ingest.remote(episode))
        while len(self._in_flight) > self.max_in_flight:
            self.last_stats = ray.get(self._in_flight.pop(0))
        return self.last_stats

    def drain(self) -> dict:
        for ref in self._in_flight:
            self.last_stats = ray.get(ref)
        self._in_flight = []
        return self.last_stats

    def weights_if_newer(self, version: int):
        newer = ray.get(self.handle.weights_if_newer.remote(version))
        if newer is None:
            return None
        version, state = newer  # the learner published the state once, with ray.put
        if not isinstance(state, ray.ObjectRef):
            return version, state
        try:
            return version, ray.get(state)
        except ray.exceptions.ObjectLostError:  # its owner, the learner, died: ask again later
            return None

    def add_skill(self, skill):
        return ray.get(self.handle.add_skill.remote(skill))

    def library_snapshot(self):
        return ray.get(self.handle.library_snapshot.remote())

    def library_if_newer(self, version: int):
        return ray.get(self.handle.library_if_newer.remote(version))


class RolloutWorker:
    """A Ray-free :class:`~boss.bootstrap.Practice` over ``num_envs`` environments, with its
    own policy copy (from ``checkpoint``) and MCAP episode log."""

    def __init__(self, worker_id: int, config: BootstrapConfig, checkpoint: Path, learner,
                 llm, run_dir: Path, num_envs: int = 4, frame_every: int = 4,
                 episodes_per_file: int = 25, num_threads: int = 1, incarnation: int = 0,
                 log_values: bool = True, advantage_steps: int | None = None):
        torch.set_num_threads(num_threads)
        self.worker_id = worker_id
        self.incarnation = incarnation
        self.learner = learner
        self.llm = llm
        # π and V only, as plain modules: a worker never trains (learner.acting)
        self.policy, checkpoint_config = ActingNetworks.from_checkpoint(checkpoint)
        table = LanguageTable(LanguageEmbedder(default_cache_dir()))
        self._embedder = table.embedder
        policy, values = learner_callables(self.policy)
        # no LLM: BOSS-Rand as the paper states it, single-skill practice, the oracle
        propose, summarize = llm_callables(llm) if llm is not None else no_llm_callables()
        env = scene_of(config.floorplan).skill_env(
            config.floorplan, num_envs, config.max_steps_per_primitive,
            asdict(checkpoint_config.observation), seed=config.seed)
        if config.next_skill == "cic":  # skills are vectors z the loop samples, no texts
            loop = CICPractice(config, env, learner.library_snapshot(), policy,
                               history=checkpoint_config.network.history,
                               frame_every=frame_every)
        else:
            loop = Bootstrapper(config, env, learner.library_snapshot(), policy, values,
                                table.lookup, propose, summarize,
                                history=checkpoint_config.network.history,
                                frame_every=frame_every, log_values=log_values)
        self.practice = Practice(loop, learner, load_weights=self.policy.load_acting_state,
                                 on_episode=self._log)
        self.log = EpisodeLogWriter(Path(run_dir) / "episodes", worker_id, episodes_per_file,
                                    incarnation)
        self.seed = config.seed
        self.llm_ms = 0.0
        # what the learner's replay rows need (learner.rows.episode_rows): built here, once,
        # so the learner's process only stores them
        self._rows_of = functools.partial(
            episode_rows, history=checkpoint_config.network.history,
            # None: the checkpoint's, as the learner's load_learner resolves it
            advantage_steps=advantage_steps or checkpoint_config.iql.advantage_steps,
            gamma=checkpoint_config.iql.gamma,
            obs_keys=tuple(scene_of(config.floorplan).obs_keys))

    def _log(self, episode, index: int, env_steps: int) -> None:
        episode.episode_id = episode_id(self.worker_id, self.incarnation, index)
        self.log.write(episode, episode.episode_id, {
            "seed": self.seed, "policy_version": episode.policy_version,
            "library_version": episode.library_version, "worker_env_steps": env_steps})
        episode.images = []  # the log has them; the learner does not need them
        episode.rows = self._rows_of(episode)
        if episode.skill is None:  # a CIC episode's rows are conditioned on its z, not text
            texts = [label.language for label in episode.labels]
            episode.label_embeddings = self._embedder.embed(texts)  # the learner runs no model
        episode.frames = []  # in the rows now
        self.llm_ms += episode.llm_ms

    def pid(self) -> int:
        return os.getpid()

    def stop(self) -> None:
        """Finish the current step, then return from :meth:`run` (called from another
        thread: the actor runs two calls at a time)."""
        self.practice.stopping = True

    def run(self, num_env_steps: int) -> dict:
        """Collect until this worker has taken ``num_env_steps`` steps (or :meth:`stop`);
        returns its counters."""
        started = time.perf_counter()
        try:
            counters = self.practice.run(num_env_steps)
            if hasattr(self.learner, "drain"):
                self.learner.drain()
        finally:
            self.log.close()
        seconds = time.perf_counter() - started
        return {"worker_id": self.worker_id, "incarnation": self.incarnation,
                "env_steps": counters["env_steps"], "episodes": counters["episodes"],
                "unfinished_episodes": counters["unfinished_episodes"],
                "stopped": self.practice.stopping, "seconds": round(seconds, 1),
                "env_steps_per_s": round(counters["env_steps"] / seconds, 1),
                "llm_ms_per_episode": round(self.llm_ms / max(counters["episodes"], 1), 1),
                "llm_failures": getattr(self.llm, "failures", 0),
                "log_files": [str(p) for p in self.log.files]}
