"""Where a bootstrapping run's components live: Ray actors, or threads of one process.

The supervisor (``actors.supervisor``) runs the same program either way (Acme's "same
program, different transport"): one :class:`~learner.online.OnlineLearner`, ``num_workers``
:class:`~actors.rollout.RolloutWorker`, the LLM's replicas. A transport starts them and carries
the calls:

* :class:`RayTransport`: the learner, each worker and each LLM replica are Ray actors; a worker
  or learner whose process dies can be killed and restarted; the learner is pinned to the
  driver's node (its replay lives in that node's memory, its checkpoint on that disk).
* :class:`LocalTransport` (``--transport local``): the learner is an object of this process, each
  worker a thread, the LLM's replicas services behind locks. No Ray is started. A worker that
  raises is restarted like a Ray worker; a hung one cannot be killed (a thread cannot), so the
  watchdog stops the run with a checkpoint instead.
"""

from __future__ import annotations

import concurrent.futures
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

from boss.config import LearnerSettings, LLMConfig


class WorkerFailed(RuntimeError):
    """A rollout worker's run() ended in an error: its process died, or it raised."""

    def __init__(self, cause: BaseException):
        super().__init__(str(cause))
        self.cause = cause


@dataclass(frozen=True)
class LearnerArgs:
    """What the learner is built from, whichever transport runs it: the run's learner settings
    and this attempt's inputs (Ray builds a restarted learner from them again)."""

    settings: LearnerSettings
    checkpoint: Path  # the pretrained policy
    dataset: Path
    floorplan: str  # its primitive skills are the initial library
    restart_from: Path  # where the run checkpoints
    resume_from: Path | None  # the checkpoint this attempt resumes, if any

    def positional(self) -> tuple:
        from boss.library import SkillLibrary

        return (self.checkpoint, self.dataset, SkillLibrary.initial(self.floorplan),
                self.settings)

    def keywords(self) -> dict:
        return {"resume_from": self.resume_from, "restart_from": self.restart_from}


@dataclass(frozen=True)
class LLMArgs:
    """The LLM's replicas: settings, the scene's prompts, the texts that cut the vocabulary
    (the layout's skill texts and the dataset's annotations)."""

    config: LLMConfig
    prompts: object
    num_replicas: int
    timeout_s: float
    max_consecutive_failures: int
    num_cpus_per_replica: float
    skill_texts: tuple[str, ...]
    # the same texts written into the run directory, which every node sees: Ray replicas
    # read them from there, so their constructor arguments stay small (inlined in the actor's
    # creation task rather than held in the object store, where a restart could lose them)
    skill_texts_file: Path | None = None
    max_restarts: int = 5

    @staticmethod
    def texts_of(floorplan: str, dataset: Path) -> tuple[str, ...]:
        from boss.library import SkillLibrary

        return (*SkillLibrary.initial(floorplan).texts,
                *json.loads((dataset / "strings.json").read_text())["annotations"])


class RayTransport:
    can_kill = True

    def __init__(self, learner: LearnerArgs, llm: LLMArgs | None, learner_cpus: float,
                 num_workers: int, max_learner_restarts: int):
        import ray
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        from actors.rollout import learner_concurrency
        from learner.online import OnlineLearner
        from llm_service.actor import LLMPool

        self._ray = ray
        settings = learner.settings
        self.mode = settings.mode
        self.workers: dict[int, object] = {}
        self._pending: dict = {}  # run() reference -> worker index
        self.pool = None
        # A learner whose process dies is restarted from the run's checkpoint and the calls in
        # flight are sent again (at least once: the ledger makes a repeated ingest a no-op).
        # Pinned to the driver's node (the head, under `ray submit` and `ray job submit`): the
        # replay lives in its memory and the checkpoint it restarts from on its disk.
        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(),
                                              soft=False)

        # more learner ranks: rank 0 (this actor) starts them, so they share its fate
        peers = None
        if settings.num_learners > 1:  # learner.group imports TensorDict: only when it is used
            from actors.learner_peers import RayLearnerPeers

            peers = RayLearnerPeers(learner_cpus, name=f"boss-learner-peers-{os.urandom(6).hex()}")
        actor = ray.remote(**learner_concurrency(num_workers, settings.mode))(OnlineLearner)
        self.learner_handle = actor.options(
            num_cpus=learner_cpus, num_gpus=settings.gpus_per_rank,
            max_restarts=max_learner_restarts, max_task_retries=-1,
            scheduling_strategy=here).remote(
                *learner.positional(), **learner.keywords(), publish=ray.put, peers=peers)
        self._llm = llm
        if llm is not None:
            try:
                self.pool = LLMPool(llm.config, llm.prompts, llm.num_replicas, llm.timeout_s,
                                    num_cpus_per_replica=llm.num_cpus_per_replica,
                                    skill_texts_file=llm.skill_texts_file,
                                    max_restarts=llm.max_restarts)
            except BaseException:  # the caller has no transport to shut down yet
                ray.kill(self.learner_handle)
                raise

    def call(self, method: str, *args):
        """Call the learner's ``method`` and wait for its answer."""
        return self._ray.get(getattr(self.learner_handle, method).remote(*args))

    def start_worker(self, index: int, worker_kwargs: dict, steps: int, cpus: float) -> None:
        from actors.rollout import INGEST_GROUP, RayLearnerClient, RolloutWorker
        from llm_service.actor import LLMPool

        ray = self._ray
        llm = (LLMPool.of_replicas(self.pool.replicas, self._llm.timeout_s,
                                   self._llm.max_consecutive_failures)
               if self.pool is not None else None)
        client = RayLearnerClient(self.learner_handle, ingest_group=(
            INGEST_GROUP if self.mode == "async" else None))
        handle = ray.remote(RolloutWorker).options(
            num_cpus=cpus, max_concurrency=2).remote(  # 2: stop() while run()
            learner=client, llm=llm, **worker_kwargs)
        self.workers[index] = handle
        self._pending[handle.run.remote(steps)] = index

    def wait(self, timeout_s: float) -> list[tuple[int, dict | None, WorkerFailed | None]]:
        """The workers whose run() ended within ``timeout_s``: (index, result, failure)."""
        from ray.exceptions import RayActorError, RayTaskError

        done, _ = self._ray.wait(list(self._pending), timeout=timeout_s)
        ended = []
        for ref in done:
            index = self._pending.pop(ref)
            try:
                ended.append((index, self._ray.get(ref), None))
            except (RayActorError, RayTaskError) as err:
                ended.append((index, None, WorkerFailed(err)))
        return ended

    def running(self) -> bool:
        return bool(self._pending)

    def forget(self, index: int) -> None:
        """Worker ``index`` ended; drop (and kill) its actor."""
        handle = self.workers.pop(index, None)
        if handle is not None:
            self._ray.kill(handle)

    def kill(self, index: int) -> None:
        """Kill a hung worker: its run() then fails and it is restarted like a dead one."""
        self._ray.kill(self.workers[index])

    def stop_workers(self) -> None:
        for worker in self.workers.values():
            worker.stop.remote()

    def shutdown(self) -> None:
        for worker in self.workers.values():
            self._ray.kill(worker)
        if self.pool is not None:
            self.pool.shutdown()
        self._ray.kill(self.learner_handle)


class LocalTransport:
    can_kill = False

    def __init__(self, learner: LearnerArgs, llm: LLMArgs | None, num_workers: int):
        import torch

        from learner.online import OnlineLearner
        from llm_service.client import LocalReplicas

        # publishes copies: later updates leave a published version alone
        self.learner = OnlineLearner(*learner.positional(), **learner.keywords())
        # what else is built in this process must leave torch's generator where the learner
        # seeded it: on Ray those parts are other processes, and the learner's batches and
        # dropout come out the same here as there
        with torch.random.fork_rng(devices=[]):
            self.replicas = (LocalReplicas(llm.config, llm.prompts, llm.num_replicas,
                                           skill_texts=list(llm.skill_texts))
                             if llm is not None else None)
        self._llm = llm
        self._threads = concurrent.futures.ThreadPoolExecutor(
            max_workers=num_workers, thread_name_prefix="rollout")
        self.workers: dict[int, object] = {}
        self._pending: dict = {}  # future -> worker index
        self._stopping = False

    def call(self, method: str, *args):
        return getattr(self.learner, method)(*args)

    def start_worker(self, index: int, worker_kwargs: dict, steps: int, cpus: float) -> None:
        from llm_service.client import LocalLLM

        llm = (LocalLLM(self.replicas, self._llm.max_consecutive_failures)
               if self.replicas is not None else None)

        def run():
            import torch

            from actors.rollout import RolloutWorker

            with self.learner.exclusive(), torch.random.fork_rng(devices=[]):  # see __init__
                worker = RolloutWorker(learner=self.learner, llm=llm, **worker_kwargs)
            self.workers[index] = worker
            if self._stopping:  # asked while it was being built
                worker.stop()
            return worker.run(steps)

        self._pending[self._threads.submit(run)] = index

    def wait(self, timeout_s: float) -> list[tuple[int, dict | None, WorkerFailed | None]]:
        done, _ = concurrent.futures.wait(list(self._pending), timeout=timeout_s,
                                          return_when=concurrent.futures.FIRST_COMPLETED)
        ended = []
        for future in done:
            index = self._pending.pop(future)
            err = future.exception()
            ended.append((index, None if err else future.result(),
                          WorkerFailed(err) if err else None))
        return ended

    def running(self) -> bool:
        return bool(self._pending)

    def forget(self, index: int) -> None:
        self.workers.pop(index, None)

    def kill(self, index: int) -> None:
        raise NotImplementedError("a local run cannot kill a worker thread")

    def stop_workers(self) -> None:
        self._stopping = True
        for worker in list(self.workers.values()):
            worker.stop()

    def shutdown(self) -> None:
        self.stop_workers()
        self._threads.shutdown(wait=True, cancel_futures=True)


def worker_kwargs(index: int, loop, seed: int, incarnation: int, run, num_threads: int) -> dict:
    """A rollout worker's constructor arguments, whichever transport runs it (the learner and
    LLM clients are the transport's)."""
    return {"worker_id": index, "config": replace(loop, seed=seed),
            "checkpoint": run.checkpoint, "run_dir": run.out,
            "num_envs": run.budget.envs_per_worker, "frame_every": run.frame_every,
            "log_values": run.log_values, "advantage_steps": run.advantage_steps,
            "episodes_per_file": run.episodes_per_file, "num_threads": num_threads,
            "incarnation": incarnation}
