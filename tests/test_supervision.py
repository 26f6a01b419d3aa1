"""The learner's ledger and the driver's budget, without a learner, workers or Ray."""

from __future__ import annotations

import threading

import pytest

from actors.supervisor import Budget, attempt_file, first_line, worker_seed
from actors.transport import WorkerFailed
from learner.ledger import EpisodeLedger


def test_a_claimed_episode_turns_away_a_resend_but_is_not_stored_until_committed():
    ledger = EpisodeLedger()
    assert ledger.claim("w0-i0-e0")
    assert not ledger.claim("w0-i0-e0")  # a concurrent re-send while it is being stored
    # what a checkpoint written now records: nothing, the rows are not in the replay yet
    assert ledger.entries() == [] and ledger.steps_by_worker() == {} and len(ledger) == 0
    ledger.commit("w0-i0-e0", 40)
    assert ledger.entries() == [["w0-i0-e0", 40]] and ledger.steps_by_worker() == {0: 40}
    assert not ledger.claim("w0-i0-e0") and ledger.duplicates_skipped == 2


def test_a_released_claim_can_be_stored_by_a_resend():
    ledger = EpisodeLedger()
    assert ledger.claim("w1-i0-e3")
    ledger.release("w1-i0-e3")  # storing it failed (the learner stopped)
    assert ledger.claim("w1-i0-e3") and ledger.duplicates_skipped == 0


def test_a_ledger_loaded_from_a_checkpoint_counts_steps_per_worker():
    ledger = EpisodeLedger([["w0-i0-e0", 10], ["w2-i1-e0", 7], ["w0-i0-e1", 5]])
    assert ledger.steps_by_worker() == {0: 15, 2: 7}
    assert ledger.ids() == {"w0-i0-e0", "w2-i1-e0", "w0-i0-e1"}
    assert [k for k, _ in ledger.entries()] == ["w0-i0-e0", "w2-i1-e0", "w0-i0-e1"]


def test_only_one_of_many_concurrent_claims_of_an_episode_wins():
    ledger, wins = EpisodeLedger(), []
    barrier = threading.Barrier(8)

    def claim():
        barrier.wait()
        wins.append(ledger.claim("w0-i0-e9"))

    threads = [threading.Thread(target=claim) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(wins) == [False] * 7 + [True] and ledger.duplicates_skipped == 7


def test_the_budget_splits_what_is_left_and_a_restart_owes_what_was_not_stored():
    budget = Budget(num_env_steps=1000, num_workers=3, stored_before=100,
                    stored_by_worker={0: 60, 1: 40}, finished_before=False, max_restarts=2)
    assert [s.target_steps for s in budget.slots.values()] == [300, 300, 300]
    slot = budget.slots[1]
    assert budget.owed(slot, stored=40 + 120) == 180  # it stored 120 of its 300, then died


def test_a_finished_run_resumed_owes_nothing():
    budget = Budget(1000, 2, stored_before=990, stored_by_worker={0: 500, 1: 490},
                    finished_before=True, max_restarts=2)
    assert all(s.target_steps == 0 for s in budget.slots.values())


def test_a_worker_that_keeps_failing_without_storing_stops_the_run():
    budget = Budget(100, 1, 0, {}, False, max_restarts=2)
    slot = budget.slots[0]
    assert not budget.failed(slot, stored=0)
    assert not budget.failed(slot, stored=0)
    assert budget.failed(slot, stored=0)  # the third failure in a row, nothing stored
    budget = Budget(100, 1, 0, {}, False, max_restarts=2)
    slot = budget.slots[0]
    for stored in (10, 20, 30, 40):  # progress between failures resets the count
        assert not budget.failed(slot, stored=stored)
    assert slot.failures_in_a_row == 1


def test_worker_seeds_keep_the_first_incarnation_and_differ_after_a_restart():
    assert worker_seed(5, 2, 0) == 2005
    assert len({worker_seed(5, 2, i) for i in range(1, 6)} | {2005}) == 6


@pytest.mark.parametrize("err,line", [
    (WorkerFailed(ValueError("bad value\nmore")), "ValueError: bad value"),
    (RuntimeError(""), "RuntimeError"),
])
def test_a_failure_is_reported_by_the_exception_the_worker_raised(err, line):
    assert first_line(err) == line


class _FakeLearner:
    """What the supervisor asks of a learner; steps stored per worker are set by the test."""

    def __init__(self):
        self.stored: dict[int, int] = {}
        self.calls: list[str] = []

    def stats(self) -> dict:
        return {"env_steps": sum(self.stored.values()), "episodes": 0, "updates": 0,
                "incarnation_token": "t", "steps_by_worker": dict(self.stored),
                "samples_per_insert": None, "library_size": 1, "library_version": 0,
                "updates_per_s": 0.0, "policy_lag_mean": 0.0, "llm_ms_per_episode": 0.0}

    def steps_by_worker(self) -> dict:
        return dict(self.stored)

    def ledger_ids(self) -> set:
        return set()

    def library_snapshot(self):
        from boss.library import LibrarySkill, SkillLibrary

        return SkillLibrary([LibrarySkill("Pick up the mug.", (), ("Pick up the mug.",))], 0)

    def __getattr__(self, name):  # save, finish, mark_budget_done: recorded
        return lambda *args: self.calls.append(name)


class _FakeTransport:
    """Workers whose run() ends as scripted: ``outcomes[index]`` is a list of results or
    exceptions, one per incarnation."""

    def __init__(self, learner, outcomes, can_kill=True):
        self.learner, self.outcomes, self.can_kill = learner, outcomes, can_kill
        self.workers: dict[int, object] = {}
        self.started: list[tuple[int, dict, int]] = []
        self.killed: list[int] = []
        self.hang = False

    def call(self, method, *args):
        return getattr(self.learner, method)(*args)

    def start_worker(self, index, kwargs, steps, cpus):
        self.workers[index] = object()
        self.started.append((index, kwargs, steps))

    def wait(self, timeout_s):
        if self.hang:
            return []
        ended = []
        for index in list(self.workers):
            outcome = self.outcomes[index].pop(0)
            if isinstance(outcome, BaseException):
                self.learner.stored[index] = self.learner.stored.get(index, 0) + 10
                ended.append((index, None, WorkerFailed(outcome)))
            else:
                ended.append((index, outcome, None))
        return ended

    def running(self):
        return bool(self.workers)

    def forget(self, index):
        self.workers.pop(index, None)

    def kill(self, index):
        self.killed.append(index)

    def stop_workers(self):
        pass


def _supervisor(tmp_path, transport, num_workers=2, stall_s=600.0):
    from types import SimpleNamespace

    from actors.launch import BootstrapRunConfig
    from actors.supervisor import Supervisor
    from boss.config import BootstrapConfig, PracticeBudget

    checkpoint = tmp_path / "c.pt"
    checkpoint.touch()
    run = BootstrapRunConfig(checkpoint=checkpoint, out=tmp_path,
                             budget=PracticeBudget(num_env_steps=100, num_workers=num_workers,
                                                   envs_per_worker=3),
                             worker_stall_timeout_s=stall_s)
    return Supervisor(transport, run, BootstrapConfig(seed=7), 1.0, 1, tmp_path,
                      progress=False, stop=SimpleNamespace(requested=None), attempt=0)


def _result(index):
    return {"worker_id": index, "env_steps": 50, "episodes": 2, "unfinished_episodes": 0}


def test_a_failed_worker_is_restarted_as_a_new_incarnation_for_the_steps_it_owes(tmp_path):
    transport = _FakeTransport(_FakeLearner(), {0: [RuntimeError("boom"), _result(0)],
                                                1: [_result(1)]})
    supervisor = _supervisor(tmp_path, transport)
    supervisor.run(previous=None)
    assert [(i, kw["incarnation"], steps) for i, kw, steps in transport.started] == [
        (0, 0, 50), (1, 0, 50), (0, 1, 40)]  # it had stored 10 of its 50
    assert transport.started[2][1]["config"].seed == worker_seed(7, 0, 1)
    assert supervisor.worker_restarts == 1 and supervisor.episodes_lost_in_progress == 3
    assert supervisor.status == "complete" and len(supervisor.results) == 2
    assert transport.learner.calls[-3:] == ["finish", "mark_budget_done", "save"]
    assert (tmp_path / "library_history.jsonl").read_text().count("\n") == 1


def test_a_worker_failing_every_time_stops_the_run_with_a_checkpoint(tmp_path):
    from actors.supervisor import RunError

    learner = _FakeLearner()
    transport = _FakeTransport(learner, {0: [RuntimeError("boom")] * 10})
    transport.wait = lambda timeout_s, t=transport: [  # it never stores a step
        (i, None, WorkerFailed(t.outcomes[i].pop(0))) for i in list(t.workers)]
    with pytest.raises(RunError, match="failed 4 times in a row.*RuntimeError: boom"):
        _supervisor(tmp_path, transport, num_workers=1).run(previous=None)
    assert learner.calls == ["save"]


def test_a_worker_whose_disk_is_full_stops_the_run_at_once_without_a_restart(tmp_path):
    """A full disk is not a worker's fault: no restart, no checkpoint attempt (it would fail
    too), one line naming the folder and what to do."""
    import errno

    from actors.supervisor import RunError

    learner = _FakeLearner()
    full = OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "episodes" / "w"))
    transport = _FakeTransport(learner, {0: [full, _result(0)], 1: [_result(1)]})
    with pytest.raises(RunError) as stopped:
        _supervisor(tmp_path, transport).run(previous=None)
    assert str(stopped.value) == (
        f"the run stopped: no space to write under {tmp_path} ({tmp_path / 'episodes' / 'w'}): "
        "No space left on device; free some space, then start it again")
    assert len(transport.started) == 2 and "save" not in learner.calls
    # over quota, or over the file-size limit (a size-limited writer): the same; not others
    from actors.supervisor import disk_full

    assert disk_full(WorkerFailed(OSError(errno.EDQUOT, "quota")), tmp_path) is not None
    assert disk_full(WorkerFailed(OSError(errno.EFBIG, "too large")), tmp_path) is not None
    assert disk_full(WorkerFailed(OSError(errno.EIO, "I/O")), tmp_path) is None
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "latest.pt").touch()
    assert "resume with --resume" in str(disk_full(full, tmp_path))


def test_a_hung_worker_is_killed_on_ray_and_stops_a_local_run(tmp_path):
    from actors.supervisor import RunError

    for can_kill in (True, False):
        transport = _FakeTransport(_FakeLearner(), {0: [_result(0)]}, can_kill=can_kill)
        (tmp_path / str(can_kill)).mkdir()
        supervisor = _supervisor(tmp_path / str(can_kill), transport, num_workers=1,
                                 stall_s=1e-9)
        supervisor.budget = Budget(100, 1, 0, {}, False, 3)
        transport.start_worker(0, {}, 100, 1.0)
        if can_kill:
            supervisor._watchdog({})
            assert transport.killed == [0] and supervisor.workers_hung == 1
        else:
            with pytest.raises(RunError, match="cannot kill a hung worker thread"):
                supervisor._watchdog({})


def test_time_the_driver_was_suspended_is_no_workers_stall(tmp_path, monkeypatch):
    """A job stopped and continued (SIGSTOP, ^Z) stops its workers too: on waking, the
    watchdog must not take the pause for a hang; a real stall after it still counts."""
    import actors.supervisor as supervision

    clock = [1000.0]
    monkeypatch.setattr(supervision.time, "monotonic", lambda: clock[0])
    transport = _FakeTransport(_FakeLearner(), {0: [_result(0)]})
    supervisor = _supervisor(tmp_path, transport, num_workers=1, stall_s=100.0)
    supervisor.budget = Budget(100, 1, 0, {}, False, 3)
    transport.start_worker(0, {}, 100, 1.0)
    supervisor.budget.slots[0].progress_at = clock[0]
    supervisor._watchdog({})
    clock[0] += 900.0  # the whole job was stopped for 15 minutes
    supervisor._watchdog({})
    assert transport.killed == [] and supervisor.suspended_s == 900.0
    for _ in range(60):  # then running, looking every 2 s, the worker storing nothing
        clock[0] += 2.0
        supervisor._watchdog({})
    assert transport.killed == [0] and supervisor.workers_hung == 1


def test_each_resumed_attempt_writes_files_of_its_own():
    assert attempt_file("ray.log", 0) == "ray.log"
    assert attempt_file("ray.log", 1) == "ray-01.log"
    assert attempt_file("library_history.jsonl", 12) == "library_history-12.jsonl"


def test_a_runs_seconds_are_split_at_its_first_warmup_and_last_stored_episodes():
    from actors.launch import seconds_by_phase

    stored = {"first": 105.0, "warmup_last": 111.0, "last": 127.5}
    assert seconds_by_phase(stored, 100.0, 29.0) == {
        "start": 5.0, "warmup": 6.0, "practice": 16.5, "finish": 1.5}
    # resumed after its warm-up: no warm-up episode stored this time
    assert seconds_by_phase({"first": 104.0, "last": 120.0}, 100.0, 21.0) == {
        "start": 4.0, "warmup": None, "practice": 16.0, "finish": 1.0}
    # stopped inside the warm-up: nothing practised
    assert seconds_by_phase({"first": 104.0, "warmup_last": 109.0, "last": 109.0}, 100.0,
                            10.0) == {"start": 4.0, "warmup": 5.0, "practice": 0.0,
                                      "finish": 1.0}
    assert seconds_by_phase({}, 100.0, 3.0) == {"start": None, "warmup": None,
                                                "practice": None, "finish": None}
