"""What a rollout worker holds to ask the LLM: fallbacks that never fail a run, and a breaker.

On any failure (timeout, crashed replica, bad reply) a call logs a warning and answers with the
fallback: a uniform distribution over the library for proposals, the concatenated steps for
summaries, equal scores for SayCan, so a bootstrapping run does not die because the LLM
misbehaved once. But a run whose LLM is dead for good must not quietly turn BOSS into random
chaining: after ``max_consecutive_failures`` failed calls in a row the client raises
:class:`LLMUnavailable` (the circuit breaker), which stops a bootstrapping run with one line.

:class:`LLMClient` leaves *how* to ask to its subclasses: ``llm_service.actor.LLMPool`` asks
Ray actors, :class:`LocalLLM` asks services in this process (``boss bootstrap --transport
local``).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import replace

from boss.config import LLMConfig
from boss.envs.scene import PromptContext
from llm_service.service import Answer, LLMService, concatenation

log = logging.getLogger(__name__)


class LLMUnavailable(RuntimeError):
    """The LLM failed too many calls in a row; falling back any longer would change the
    method being run."""


def replica_config(config: LLMConfig, index: int) -> LLMConfig:
    """Replica ``index``'s settings: replicas answering the same request must not repeat each
    other's draws (replica 0 keeps the configured seed)."""
    return replace(config, seed=config.seed + 7919 * index)


class LLMClient:
    def __init__(self, max_consecutive_failures: int = 10):
        if max_consecutive_failures < 1:
            raise ValueError("max_consecutive_failures must be at least 1")
        self.max_consecutive_failures = max_consecutive_failures
        self.consecutive_failures = 0
        self.failures = 0

    def _ask(self, method: str, args: tuple) -> Answer:
        raise NotImplementedError

    def _cause(self, err: BaseException) -> BaseException:
        """The exception to report for ``err`` (a transport may wrap the real one)."""
        return err

    def _call(self, method: str, args: tuple, fallback: Callable[[str], Answer]) -> Answer:
        try:
            answer = self._ask(method, args)
        except Exception as err:  # a run must survive whatever the model does, for a while
            self.failures += 1
            self.consecutive_failures += 1
            cause = self._cause(err)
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


class LocalReplicas:
    """``num_replicas`` services in this process, each behind a lock (a llama context serves
    one request at a time, as a Ray actor does)."""

    def __init__(self, config: LLMConfig, prompts: PromptContext, num_replicas: int = 1,
                 skill_texts: list[str] | None = None):
        if num_replicas < 1:
            raise ValueError(f"num_replicas must be at least 1, got {num_replicas}")
        self.services = [(LLMService(replica_config(config, i), skill_texts=skill_texts,
                                     prompts=prompts), threading.Lock())
                         for i in range(num_replicas)]


class LocalLLM(LLMClient):
    """Round-robin over :class:`LocalReplicas`. There is no timeout: a call in this process
    cannot be abandoned, only waited for."""

    def __init__(self, replicas: LocalReplicas, max_consecutive_failures: int = 10):
        super().__init__(max_consecutive_failures)
        self.replicas = replicas
        self._next = 0

    def _ask(self, method: str, args: tuple) -> Answer:
        service, lock = self.replicas.services[self._next % len(self.replicas.services)]
        self._next += 1
        with lock:
            return getattr(service, method)(*args)
