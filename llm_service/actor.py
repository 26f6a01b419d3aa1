"""The LLM service as Ray actors: replicas, request timeouts, fallbacks that never fail a run.

Each replica is a Ray actor owning one :class:`LLMService` (one llama context); Ray runs one
method of an actor at a time, which serialises access to the context. :class:`LLMPool` spreads
requests over the replicas round-robin and waits at most ``timeout_s`` for an answer. On any
failure (timeout, crashed replica, bad reply) it logs a warning and answers with the fallback:
a uniform distribution over the library for proposals, the concatenated steps for summaries,
equal scores for SayCan, so a bootstrapping run does not die because the LLM misbehaved once.
A replica that dies (its process killed, out of memory) is restarted by Ray; a call to it is
repeated until it answers or the timeout is spent (then it falls back). But a run whose LLM is
dead for good must not quietly turn BOSS into random chaining: after
``max_consecutive_failures`` failed calls in a row the pool raises :class:`LLMUnavailable`
(the circuit breaker), which stops a bootstrapping run with one line.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import replace

import ray

from boss.config import LLMConfig
from boss.envs.scene import PromptContext
from llm_service.service import Answer, LLMService, concatenation

log = logging.getLogger(__name__)


class LLMUnavailable(RuntimeError):
    """The LLM failed too many calls in a row; falling back any longer would change the
    method being run."""


@ray.remote(max_restarts=5, max_task_retries=0)  # restarts reload the model; calls fall back
class LLMReplica:
    """One language model. ``backend_factory`` (optional) builds the backend, for tests."""

    def __init__(self, config: LLMConfig, prompts: PromptContext,
                 backend_factory: Callable | None = None,
                 embedder_factory: Callable | None = None, skill_texts: list[str] | None = None):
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


class LLMPool:
    """Round-robin over ``num_replicas`` replicas with a per-request timeout; ``prompts`` are
    the scene's (``Scene.prompt_context``); ``skill_texts`` (the environment's skill
    descriptions) let replicas sample from a cut vocabulary."""

    def __init__(self, config: LLMConfig, prompts: PromptContext, num_replicas: int = 1,
                 timeout_s: float = 120.0,
                 backend_factory: Callable | None = None, num_cpus_per_replica: float = 1.0,
                 embedder_factory: Callable | None = None, skill_texts: list[str] | None = None,
                 max_consecutive_failures: int = 10):
        if num_replicas < 1:
            raise ValueError(f"num_replicas must be at least 1, got {num_replicas}")
        if max_consecutive_failures < 1:
            raise ValueError("max_consecutive_failures must be at least 1")
        self.timeout_s = timeout_s
        self.max_consecutive_failures = max_consecutive_failures
        self.consecutive_failures = 0
        self.retries = 0  # calls repeated because their replica was restarting
        # a seed per replica: replicas answering the same request must not repeat each
        # other's draws (replica 0 keeps the configured seed)
        self.replicas = [LLMReplica.options(num_cpus=num_cpus_per_replica).remote(
            replace(config, seed=config.seed + 7919 * i), prompts, backend_factory,
            embedder_factory, skill_texts)
            for i in range(num_replicas)]
        self._next = 0
        self.failures = 0

    def _call(self, method: str, args: tuple, fallback: Callable[[str], Answer]) -> Answer:
        replica = self.replicas[self._next % len(self.replicas)]
        self._next += 1
        deadline = time.monotonic() + self.timeout_s
        try:
            while True:
                try:
                    answer = ray.get(getattr(replica, method).remote(*args),
                                     timeout=max(deadline - time.monotonic(), 0.01))
                    break
                except ray.exceptions.ActorUnavailableError:  # restarting: ask again (the
                    if time.monotonic() + 0.5 >= deadline:  # calls are pure, a repeat is safe)
                        raise
                    self.retries += 1
                    time.sleep(0.5)
        except Exception as err:  # a run must survive whatever the model does, for a while
            self.failures += 1
            self.consecutive_failures += 1
            cause = err.cause if isinstance(err, ray.exceptions.RayTaskError) else err
            message = str(cause).strip().splitlines()[0] if str(cause).strip() else ""
            reason = f"{type(cause).__name__}: {message}"
            if self.consecutive_failures >= self.max_consecutive_failures:
                raise LLMUnavailable(f"the LLM failed {self.consecutive_failures} calls in a "
                                     f"row (the last: {reason})") from None
            log.warning("LLM %s failed (%s); using the fallback", method, reason)
            return fallback(reason)
        self.consecutive_failures = 0
        return answer

    def propose(self, library: list[str], chain: list[str], mode: str | None = None) -> Answer:
        def uniform(reason):
            p = 1.0 / len(library)
            return Answer([p] * len(library), {"operation": "propose", "chain": list(chain),
                                               "fallback": "uniform", "error": reason})
        return self._call("propose", (library, chain, mode), uniform)

    def summarize(self, chain: list[str]) -> Answer:
        def concatenated(reason):
            return Answer(concatenation(chain), {"operation": "summarize", "chain": list(chain),
                                                 "source": "fallback", "error": reason})
        return self._call("summarize", (chain,), concatenated)

    def score(self, instruction: str, executed: list[str], candidates: list[str]) -> Answer:
        def equal(reason):
            return Answer([0.0] * len(candidates), {"operation": "score", "fallback": "equal",
                                                    "error": reason})
        return self._call("score", (instruction, executed, candidates), equal)

    @classmethod
    def of_replicas(cls, replicas: list, timeout_s: float = 120.0,
                    max_consecutive_failures: int = 10) -> LLMPool:
        """A pool over replicas started elsewhere (how rollout workers share the driver's)."""
        pool = cls.__new__(cls)
        pool.replicas, pool.timeout_s, pool._next, pool.failures = list(replicas), timeout_s, 0, 0
        pool.max_consecutive_failures, pool.consecutive_failures = max_consecutive_failures, 0
        pool.retries = 0
        return pool

    def shutdown(self) -> None:
        for replica in self.replicas:
            ray.kill(replica)
