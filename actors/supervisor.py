"""The driver of a bootstrapping run: workers to the budget, faults handled, what happened kept.

Three parts, each about one thing:

* :class:`Budget`: how many env steps each worker owes this invocation, across its
  incarnations, and when a worker that keeps failing must stop the run;
* :class:`Recorder`: the progress bar, TensorBoard scalars and the library's history;
* :class:`Supervisor`: starts the workers through a transport (``actors.transport``: Ray
  actors or threads of one process), restarts one that dies, kills one that hangs, notices a
  learner Ray restarted, writes periodic checkpoints, and stops gracefully on a signal.
"""

from __future__ import annotations

import errno
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from actors.transport import WorkerFailed, worker_kwargs

# the run loop looks at its workers every ~2 s (its wait's timeout, then the learner's
# stats); a look this much later means the driver was not running at all
SUSPENDED_GAP_S = 60.0


class RunError(RuntimeError):
    """The run cannot go on (an actor died for good, a worker keeps failing); one line."""


def first_line(err: BaseException) -> str:
    cause = getattr(err, "cause", None)  # a RayTaskError / WorkerFailed: what was raised
    if isinstance(cause, BaseException) and cause is not err:
        return first_line(cause)
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return f"{type(err).__name__}: {lines[0] if lines else ''}".rstrip(": ")


def root_cause(err: BaseException) -> BaseException:
    cause = getattr(err, "cause", None)
    return root_cause(cause) if isinstance(cause, BaseException) and cause is not err else err


# a file system that cannot take more (full, over quota, or a file over its size limit):
# restarting the process that wrote cannot help, and writing a checkpoint would fail too
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})


def disk_full(err: BaseException, out: Path) -> RunError | None:
    """The one-line error that stops a run whose disk filled up, or None for another error."""
    cause = root_cause(err)
    if not (isinstance(cause, OSError) and cause.errno in DISK_FULL_ERRNOS):
        return None
    where = f" ({cause.filename})" if cause.filename else ""
    then = ("resume with --resume (its episode logs keep what the last checkpoint lacks)"
            if (Path(out) / "checkpoints" / "latest.pt").is_file() else "start it again")
    return RunError(f"the run stopped: no space to write under {out}{where}: "
                    f"{cause.strerror or cause}; free some space, then {then}")


def attempt_file(name: str, attempt: int) -> str:
    """The file an attempt of a run writes ``name``'s lines to: ``name`` itself for the first,
    ``stem-NN.suffix`` for resumed attempt NN, so no attempt changes an earlier one's file."""
    if attempt == 0:
        return name
    stem, dot, suffix = name.partition(".")
    return f"{stem}-{attempt:02d}{dot}{suffix}"


def worker_seed(seed: int, worker: int, incarnation: int) -> int:
    """A worker incarnation's seed: the first incarnation keeps the seed runs always had, a
    restarted one gets a fresh stream."""
    if incarnation == 0:
        return seed + 1000 * worker
    return int(np.random.SeedSequence([seed, worker, incarnation]).generate_state(1)[0])


@dataclass
class WorkerSlot:
    """One rollout worker index across its incarnations."""

    index: int
    target_steps: int  # steps this invocation owes, over all incarnations
    stored_at_start: int  # its stored env steps when this invocation began
    incarnation: int = -1
    failures_in_a_row: int = 0
    stored_at_restart: int = 0
    progress_steps: int = 0  # its stored steps when they last grew
    progress_at: float = 0.0  # time.monotonic() then (or at its start)


class Budget:
    """``num_env_steps`` in all (every attempt of a resumed run): what is left is split
    evenly over the workers; a restarted worker owes what its predecessors did not store."""

    def __init__(self, num_env_steps: int, num_workers: int, stored_before: int,
                 stored_by_worker: dict[int, int], finished_before: bool,
                 max_restarts: int):
        owed = 0 if finished_before else max(num_env_steps - stored_before, 0)
        per_worker = -(-owed // num_workers)
        self.max_restarts = max_restarts
        self.slots = {}
        for i in range(num_workers):
            slot = WorkerSlot(i, per_worker, stored_by_worker.get(i, 0))
            slot.stored_at_restart = slot.progress_steps = slot.stored_at_start
            self.slots[i] = slot

    def owed(self, slot: WorkerSlot, stored: int) -> int:
        """Steps ``slot`` still owes, given its stored steps now."""
        return slot.target_steps - (stored - slot.stored_at_start)

    def failed(self, slot: WorkerSlot, stored: int) -> bool:
        """Count a failure of ``slot`` (``stored``: its stored steps now); True when it failed
        more than ``max_restarts`` times in a row without storing an episode."""
        progressed = stored > slot.stored_at_restart
        slot.failures_in_a_row = 1 if progressed else slot.failures_in_a_row + 1
        slot.stored_at_restart = stored
        return slot.failures_in_a_row > self.max_restarts


def _library_line(library, stats: dict, elapsed_s: float) -> dict:
    lengths: dict[str, int] = {}
    for skill in library.skills:
        key = str(len(skill.primitives))
        lengths[key] = lengths.get(key, 0) + 1
    return {"library_version": library.version, "size": len(library.skills),
            "skills_by_length": lengths, "episodes": stats["episodes"],
            "env_steps": stats["env_steps"], "elapsed_s": round(elapsed_s, 1),
            "newest": library.skills[-1].text}


class Recorder:
    """What a user sees and keeps of a run while it goes: the progress bar (and one-line
    messages above it), TensorBoard scalars per stored episode, and one line of
    ``library_history*.jsonl`` per library version seen."""

    def __init__(self, out: Path, attempt: int, num_env_steps: int, stored_before: int,
                 progress: bool, updates_per_episode: int, rate_tolerance_updates: float):
        self.out, self.attempt, self.num_env_steps = out, attempt, num_env_steps
        self.stored_before, self.progress = stored_before, progress
        self.updates_per_episode = updates_per_episode
        self.rate_tolerance_updates = rate_tolerance_updates
        self.bar = None
        self._seen_version = -1
        self._announced = False

    def __enter__(self) -> Recorder:
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        self.writer = SummaryWriter(str(self.out / "tensorboard"))
        self.history = (self.out / attempt_file("library_history.jsonl", self.attempt)).open("a")
        self.bar = tqdm(total=self.num_env_steps,
                        initial=min(self.stored_before, self.num_env_steps), unit="step",
                        disable=not self.progress, desc="bootstrap", dynamic_ncols=True)
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()
        self.history.close()
        self.writer.close()

    def message(self, text: str) -> None:
        self.bar.write(text, file=sys.stderr)

    def record(self, stats: dict, elapsed_s: float, library_snapshot) -> None:
        """One look at the learner's ``stats``; ``library_snapshot()`` is called only when
        the library's version changed."""
        bar = self.bar
        bar.n = min(stats["env_steps"], self.num_env_steps)
        if stats["samples_per_insert"] is not None and not self._announced:
            self._announced = True
            ratio = (f"{stats['samples_per_insert']:g} updates per episode"
                     if stats.get("limiter_unit") == "episodes" else
                     f"{stats['samples_per_insert']} samples per insert (online rows)")
            self.message(f"learner: async from episode {stats['episodes']}, {ratio}, "
                         f"tolerance {self.rate_tolerance_updates:g} updates")
        bar.set_postfix(episodes=stats["episodes"], skills=stats["library_size"],
                        upd_s=stats["updates_per_s"], lag=stats["policy_lag_mean"],
                        llm_ms=stats["llm_ms_per_episode"])
        bar.refresh()
        for name, value in stats.items():
            if not isinstance(value, (int, float)):  # the mode; no ratio before training
                continue
            self.writer.add_scalar(name if "/" in name else f"bootstrap/{name}", value,
                                   stats["episodes"])
        self.writer.add_scalar("perf/env_steps_per_s",
                               (stats["env_steps"] - self.stored_before) / elapsed_s,
                               stats["episodes"])
        if stats["library_version"] != self._seen_version:
            self._seen_version = stats["library_version"]
            line = _library_line(library_snapshot(), stats, elapsed_s)
            self.history.write(json.dumps(line) + "\n")
            self.history.flush()


def recover_logged_episodes(call, run_dir: Path, worker: int | None = None) -> int:
    """Store the episodes the logs hold (of ``worker``, or of all) that the learner's ledger
    lacks (and the skills they added); ``call(method, *args)`` reaches the learner. Returns
    how many."""
    from boss.episode_log import iter_logged_episodes, log_files, worker_of_file

    known = call("ledger_ids")
    count = 0
    for path in log_files(run_dir):
        if worker is not None and worker_of_file(path) != worker:
            continue
        for episode in iter_logged_episodes(path):
            if episode.episode_id in known:
                continue
            call("ingest", episode)  # with the skill it added, if lost
            count += 1
    return count


class Supervisor:
    """Runs the workers to the budget over ``transport``; counts what faults cost."""

    def __init__(self, transport, run, loop, worker_cpus: float, worker_threads: int,
                 out: Path, progress: bool, stop, attempt: int):
        self.transport, self.run_config, self.loop = transport, run, loop
        self.worker_cpus, self.worker_threads = worker_cpus, worker_threads
        self.out, self.progress, self.stop, self.attempt = out, progress, stop, attempt
        self.checkpoint_path = out / "checkpoints" / "latest.pt"
        self.results: list[dict] = []
        self.worker_restarts = 0
        self.episodes_lost_in_progress = 0  # begun by workers that died
        self.episodes_recovered = 0  # logged, not stored, then stored from the logs
        self.stored_before = 0  # env steps in stored episodes when this invocation began
        self.learner_restarts = 0
        self.workers_hung = 0  # killed by the watchdog (then restarted)
        self.suspended_s = 0.0  # time the driver did not run (the job stopped and continued)
        self._watched_at: float | None = None  # the watchdog's last look
        self.updates_lost = 0  # trained since the checkpoint a restarted learner came back from
        self.status = "complete"
        self._learner_token: str | None = None
        self._last_updates = 0
        self.budget: Budget | None = None
        self.recorder: Recorder | None = None

    def _say(self, line: str) -> None:
        if self.recorder is not None:
            self.recorder.message(line)
        else:
            print(line, file=sys.stderr)

    # --- workers ----------------------------------------------------------------------------

    def _start_worker(self, slot: WorkerSlot, steps: int) -> None:
        from boss.episode_log import next_incarnation

        slot.incarnation = max(slot.incarnation + 1,
                               next_incarnation(self.out / "episodes", slot.index))
        seed = worker_seed(self.loop.seed, slot.index, slot.incarnation)
        kwargs = worker_kwargs(slot.index, self.loop, seed, slot.incarnation, self.run_config,
                               self.worker_threads)
        slot.progress_at = time.monotonic()
        self.transport.start_worker(slot.index, kwargs, steps, self.worker_cpus)

    def _watchdog(self, stored: dict[int, int]) -> None:
        """A worker whose stored steps (the learner's ``steps_by_worker``) did not grow for the
        stall timeout is hung: on Ray it is killed (its run() then fails and it is restarted
        like a worker that died); a thread cannot be killed, so a local run stops.

        A gap between two looks longer than :data:`SUSPENDED_GAP_S` means the driver itself
        did not run (the job was stopped and continued: SIGSTOP, ^Z, a scheduler's suspend):
        its workers were stopped too, so that time is nobody's stall and every worker's
        clock moves on by it."""
        now = time.monotonic()
        gap = 0.0 if self._watched_at is None else now - self._watched_at
        self._watched_at = now
        if gap > SUSPENDED_GAP_S:
            self.suspended_s += gap
            for slot in self.budget.slots.values():
                slot.progress_at += gap
        for index in list(self.transport.workers):
            slot = self.budget.slots[index]
            if stored.get(index, 0) > slot.progress_steps:
                slot.progress_steps, slot.progress_at = stored.get(index, 0), now
            elif now - slot.progress_at > self.run_config.worker_stall_timeout_s:
                line = (f"rollout worker {index} stored nothing for "
                        f"{now - slot.progress_at:.0f} s")
                if not self.transport.can_kill:
                    self._abort(f"{line}; a local run cannot kill a hung worker thread")
                self._say(f"boss: {line}; killing it as hung")
                self.workers_hung += 1
                slot.progress_at = now  # once per stall
                self.transport.kill(index)

    def _abort(self, message: str) -> None:
        self.transport.call("save", self.checkpoint_path)
        raise RunError(f"{message}; a checkpoint was written, resume with --resume")

    def _restart(self, index: int, err: WorkerFailed) -> None:
        """A worker died or raised: store what its logs hold that the learner lacks, count
        what was lost, and start a new incarnation for the steps it still owes (or abort after
        too many failures in a row)."""
        from llm_service.client import LLMUnavailable

        slot = self.budget.slots[index]
        self.transport.forget(index)
        if isinstance(root_cause(err), LLMUnavailable):  # a restart cannot help
            self._abort(str(root_cause(err)))
        if (full := disk_full(err, self.out)) is not None:  # nor here, nor a checkpoint
            raise full
        self.episodes_lost_in_progress += self.run_config.budget.envs_per_worker
        self.episodes_recovered += recover_logged_episodes(self.transport.call, self.out, index)
        stored = self.transport.call("steps_by_worker").get(index, 0)
        if self.budget.failed(slot, stored):
            self._abort(f"rollout worker {index} failed {slot.failures_in_a_row} times in a "
                        f"row without storing an episode ({first_line(err)})")
        self.worker_restarts += 1
        owed = self.budget.owed(slot, stored)
        if owed > 0:
            self._start_worker(slot, owed)

    def _learner_stats(self) -> dict:
        """The learner's counters; a learner Ray restarted since the last call (a new token)
        came back from the checkpoint, so the episodes logged since are stored again."""
        stats = self.transport.call("stats")
        if self._learner_token is not None and stats["incarnation_token"] != self._learner_token:
            self.learner_restarts += 1
            self.updates_lost += max(self._last_updates - stats["updates"], 0)
            recovered = recover_logged_episodes(self.transport.call, self.out)
            self.episodes_recovered += recovered
            self._say(f"boss: the learner was restarted from its checkpoint; {recovered} "
                      "logged episodes stored again")
            stats = self.transport.call("stats")
        self._learner_token, self._last_updates = stats["incarnation_token"], stats["updates"]
        return stats

    # --- the loop ---------------------------------------------------------------------------

    def run(self, previous: dict | None) -> None:
        run, call = self.run_config, self.transport.call
        if previous is None:
            # a fresh run has stored nothing, so its workers need not wait for the learner's
            # counters: they start while the learner and the LLM replicas are still starting,
            # and the imports and model loads of all of them share the cores
            stored, by_worker = 0, {}
        else:
            self.episodes_recovered += recover_logged_episodes(call, self.out)
            stats = self._learner_stats()
            stored, by_worker = stats["env_steps"], stats["steps_by_worker"]
        self.stored_before = stored
        finished_before = (previous is not None
                           and previous.get("budget_done", 0) >= run.budget.num_env_steps)
        self.budget = Budget(run.budget.num_env_steps, run.budget.num_workers, stored,
                             by_worker, finished_before, run.max_worker_restarts)
        for slot in self.budget.slots.values():
            if slot.target_steps > 0:  # a finished run: resuming it again changes nothing
                self._start_worker(slot, slot.target_steps)
        if previous is None:
            self._learner_stats()  # the learner is up before the loop runs
        started = time.perf_counter()
        last_checkpoint, stopping = time.perf_counter(), False
        with Recorder(self.out, self.attempt, run.budget.num_env_steps, self.stored_before,
                      self.progress, run.updates_per_episode,
                      run.rate_tolerance_updates) as self.recorder:
            while self.transport.running():
                if self.stop.requested and not stopping:
                    stopping, self.status = True, "interrupted"
                    self.recorder.message(f"boss: {self.stop.requested}: stopping the workers "
                                          "and writing a checkpoint")
                    self.transport.stop_workers()
                for index, result, failure in self.transport.wait(timeout_s=2.0):
                    if failure is None:
                        self.results.append(result)
                        self.transport.forget(index)
                    elif stopping:
                        self.transport.forget(index)
                        self.episodes_lost_in_progress += run.budget.envs_per_worker
                    else:
                        self.recorder.message(f"boss: rollout worker {index} failed "
                                              f"({first_line(failure)}); restarting it")
                        self._restart(index, failure)
                stats = self._learner_stats()
                if not stopping:
                    self._watchdog(stats["steps_by_worker"])
                self.recorder.record(stats, time.perf_counter() - started,
                                     lambda: call("library_snapshot"))
                if time.perf_counter() - last_checkpoint > run.checkpoint_every_s:
                    call("save", self.checkpoint_path)
                    last_checkpoint = time.perf_counter()
            call("finish")  # async: the updates the ratio still owes
            if self.status == "complete":
                call("mark_budget_done", run.budget.num_env_steps)
            call("save", self.checkpoint_path)
