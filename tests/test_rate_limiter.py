"""The samples-per-insert rate limiter (Reverb's SampleToInsertRatio semantics)."""

import random
import threading
import time

import pytest

from learner.rate_limiter import SampleToInsertRatio


def test_a_fast_learner_and_bursty_inserts_keep_the_ratio_within_the_error_buffer():
    limiter = SampleToInsertRatio(samples_per_insert=4.0, error_buffer=256)
    rng = random.Random(0)
    sizes = [rng.randint(5, 60) for _ in range(200)]
    errors, stop = [], threading.Event()

    def learner():
        while limiter.sample(32, timeout_s=0.2) or not stop.is_set():
            errors.append(limiter.error)

    thread = threading.Thread(target=learner)
    thread.start()
    for size in sizes:
        assert limiter.insert(size, timeout_s=5)
        errors.append(limiter.error)
    deadline = time.monotonic() + 5
    while limiter.error >= 32 and time.monotonic() < deadline:  # let it take what it is owed
        time.sleep(0.01)
    stop.set()
    thread.join()
    assert limiter.inserts == sum(sizes)
    # inserts are admitted while the band holds, so error overshoots by at most one episode
    assert min(errors) >= -256 and max(errors) <= 256 + 4.0 * max(sizes)
    assert abs(limiter.samples - 4.0 * sum(sizes)) < 32 + 256  # the ratio held overall


def test_inserts_wait_while_the_learner_lags_and_resume_when_it_samples():
    limiter = SampleToInsertRatio(samples_per_insert=2.0, error_buffer=100)
    assert limiter.insert(40)  # error 80: inside the band
    assert limiter.insert(40)  # admitted (80 <= 100), error 160 now
    started = time.perf_counter()
    assert not limiter.insert(10, timeout_s=0.2)  # the learner lags: throttled
    assert time.perf_counter() - started >= 0.2 and limiter.inserts == 80
    assert limiter.insert_wait_s >= 0.2
    waiting = threading.Thread(target=limiter.insert, args=(10,))
    waiting.start()
    time.sleep(0.05)
    assert waiting.is_alive()
    assert limiter.sample(64)  # error 96: the waiting insert may go
    waiting.join(timeout=2)
    assert not waiting.is_alive() and limiter.inserts == 90


def test_sampling_waits_when_the_learner_is_ahead_and_close_wakes_everyone():
    limiter = SampleToInsertRatio(samples_per_insert=1.0, error_buffer=10)
    limiter.insert(20)
    assert limiter.sample(16) and limiter.sample(12)  # error -8: within the buffer
    assert not limiter.can_sample(4)  # would be -12
    assert not limiter.sample(4, timeout_s=0.1) and limiter.samples == 28
    results = []
    waiter = threading.Thread(target=lambda: results.append(limiter.sample(4)))
    waiter.start()
    limiter.close()
    waiter.join(timeout=2)
    assert results == [False] and limiter.closed and not limiter.insert(1)
    assert limiter.owed_samples() == 0


def test_counted_in_episodes_the_learner_takes_exactly_its_updates_and_never_runs_ahead():
    limiter = SampleToInsertRatio(samples_per_insert=15, error_buffer=30, unit="episodes")
    assert limiter.insert(1) and limiter.insert(1) and limiter.insert(1)  # error 45 > 30 now
    assert not limiter.insert(1, timeout_s=0.05)  # the learner lags by more than 30 updates
    for _ in range(45):
        assert limiter.sample(1, timeout_s=0.05)
    assert limiter.error == 0 and not limiter.can_sample(1)  # no update beyond the ratio
    assert not limiter.sample(1, timeout_s=0.05) and limiter.samples == 45 == 3 * 15
    with pytest.raises(ValueError, match="unit must be one of episodes, rows"):
        SampleToInsertRatio(15, 30, unit="updates")


def test_a_limiter_saved_before_units_counts_rows():
    limiter = SampleToInsertRatio(samples_per_insert=2.0, error_buffer=64, unit="episodes")
    state = {k: v for k, v in SampleToInsertRatio(2.0, 64).state_dict().items() if k != "unit"}
    limiter.load_state_dict(state)
    assert limiter.unit == "rows" and limiter.can_sample(32)  # rows may run ahead: -32 >= -64
    episodes = SampleToInsertRatio(1.0, 0.0)
    episodes.load_state_dict(SampleToInsertRatio(15, 30, unit="episodes").state_dict())
    assert episodes.unit == "episodes" and not episodes.can_sample(1)


def test_state_round_trip():
    limiter = SampleToInsertRatio(samples_per_insert=3.5, error_buffer=64)
    limiter.insert(30)
    limiter.sample(32)
    again = SampleToInsertRatio(1.0, 0.0)
    again.load_state_dict(limiter.state_dict())
    assert again.state_dict() == limiter.state_dict()
    assert again.error == limiter.error == 30 * 3.5 - 32
    assert again.can_insert() == limiter.can_insert() and again.owed_samples() == 73


@pytest.mark.parametrize("bad", [{"samples_per_insert": 0, "error_buffer": 1},
                                 {"samples_per_insert": float("nan"), "error_buffer": 1},
                                 {"samples_per_insert": 1, "error_buffer": -1}])
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError):
        SampleToInsertRatio(**bad)
