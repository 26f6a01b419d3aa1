"""The LLM service as Ray actors: replicas, request timeouts, restarts.

Each replica is a Ray actor owning one :class:`LLMService` (one llama context); Ray runs one
method of an actor at a time, which serialises access to the context. :class:`LLMPool` spreads
requests over the replicas round-robin and waits at most ``timeout_s`` for an answer; its
fallbacks and circuit breaker are :class:`~llm_service.client.LLMClient`'s. A replica that
dies (its process killed, out of memory) is restarted by Ray; a call to it is repeated until
it answers or the timeout is spent (then it falls back).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path

import ray

from boss.config import LLMConfig
from boss.envs.scene import PromptContext
from llm_service.client import LLMClient, LLMUnavailable, replica_config
from llm_service.service import Answer, LLMService

__all__ = ["LLMPool", "LLMReplica", "LLMUnavailable"]


@ray.remote(max_restarts=5, max_task_retries=0)  # restarts reload the model; calls fall back
class LLMReplica:
    """One language model. ``backend_factory`` (optional) builds the backend, for tests."""

    def __init__(self, config: LLMConfig, prompts: PromptContext,
                 backend_factory: Callable | None = None,
                 embedder_factory: Callable | None = None, skill_texts: list[str] | None = None,
                 skill_texts_file: str | None = None):
        if skill_texts_file is not None:  # read here, so a restarted replica reads it again
            skill_texts = json.loads(Path(skill_texts_file).read_text())
        backend = backend_factory() if backend_factory is not None else None
        embedder = embedder_factory() if embedder_factory is not None else None
        self.service = LLMService(config, backend=backend, embedder=embedder,
                                  skill_texts=skill_texts, prompts=prompts)

    def pid(self) -> int:
        return os.getpid()

    def propose(self, library, chain, mode=None) -> Answer:
        return self.service.propose(library, chain, mode)

    def summarize(self, chain) -> Answer:
        return self.service.summarize(chain)

    def score(self, instruction, executed, candidates) -> Answer:
        return self.service.score(instruction, executed, candidates)


class LLMPool(LLMClient):
    """Round-robin over ``num_replicas`` replicas with a per-request timeout; ``prompts`` are
    the scene's (``Scene.prompt_context``); ``skill_texts`` (the environment's skill
    descriptions) let replicas sample from a cut vocabulary."""

    def __init__(self, config: LLMConfig, prompts: PromptContext, num_replicas: int = 1,
                 timeout_s: float = 120.0,
                 backend_factory: Callable | None = None, num_cpus_per_replica: float = 1.0,
                 embedder_factory: Callable | None = None, skill_texts: list[str] | None = None,
                 max_consecutive_failures: int = 10, skill_texts_file: Path | None = None,
                 max_restarts: int = 5):
        if num_replicas < 1:
            raise ValueError(f"num_replicas must be at least 1, got {num_replicas}")
        super().__init__(max_consecutive_failures)
        self.timeout_s = timeout_s
        self.retries = 0  # calls repeated because their replica was restarting
        # large arguments would live in the object store, which a replica's restart cannot
        # count on: many texts travel as a file path (``skill_texts_file``) instead
        file = str(skill_texts_file) if skill_texts_file is not None else None
        self.replicas = [LLMReplica.options(num_cpus=num_cpus_per_replica,
                                            max_restarts=max_restarts).remote(
            replica_config(config, i), prompts, backend_factory, embedder_factory, skill_texts,
            file) for i in range(num_replicas)]
        self._next = 0

    def _ask(self, method: str, args: tuple) -> Answer:
        replica = self.replicas[self._next % len(self.replicas)]
        self._next += 1
        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                return ray.get(getattr(replica, method).remote(*args),
                               timeout=max(deadline - time.monotonic(), 0.01))
            except ray.exceptions.ActorUnavailableError:  # restarting: ask again (the
                if time.monotonic() + 0.5 >= deadline:  # calls are pure, a repeat is safe)
                    raise
                self.retries += 1
                time.sleep(0.5)

    def _cause(self, err: BaseException) -> BaseException:
        return err.cause if isinstance(err, ray.exceptions.RayTaskError) else err

    @classmethod
    def of_replicas(cls, replicas: list, timeout_s: float = 120.0,
                    max_consecutive_failures: int = 10) -> LLMPool:
        """A pool over replicas started elsewhere (how rollout workers share the driver's)."""
        pool = cls.__new__(cls)
        LLMClient.__init__(pool, max_consecutive_failures)
        pool.replicas, pool.timeout_s, pool._next, pool.retries = list(replicas), timeout_s, 0, 0
        return pool

    def shutdown(self) -> None:
        for replica in self.replicas:
            ray.kill(replica)
