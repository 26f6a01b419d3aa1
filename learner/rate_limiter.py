"""How fast the learner samples relative to how fast workers insert: Reverb's SampleToInsertRatio.

The learner counts in one of two units (``unit``): ``episodes`` (every stored episode is one
insert, every update one sample: ``samples_per_insert`` is updates per episode, the paper's
15) or ``rows`` (every stored online transition is one insert, every online row of a training
batch one sample). The limiter keeps

    error = inserts * samples_per_insert - samples

inside ``[-error_buffer, +error_buffer]``: the learner waits when it has sampled its share
(error would drop below the band) and inserts wait when the learner lags (error above it).
Counted in episodes the band is one-sided below: the learner never runs ahead of the ratio
(error stays >= 0), so a finished run has had exactly ``samples_per_insert`` updates per
episode, not up to ``error_buffer`` more.
Unlike Reverb there is no ``min_size_to_sample`` stage: the warm-up is counted in episodes by
the learner, which only starts the limiter once it is over, so the skipped updates are not
caught up. An insert is admitted when the band holds *before* it (an episode is inserted
whole, and one larger than the band must not wait forever), so ``error`` can overshoot the
band by at most one episode's rows.

TorchRL's ``RateLimitedReplayBuffer`` caps samples per insert but never holds an insert back,
which is the half that keeps collection from running away from a slow learner.
"""

from __future__ import annotations

import math
import threading
import time

UNITS = ("episodes", "rows")


class SampleToInsertRatio:
    def __init__(self, samples_per_insert: float, error_buffer: float, unit: str = "rows"):
        if not (math.isfinite(samples_per_insert) and samples_per_insert > 0):
            raise ValueError(f"samples_per_insert must be positive, not {samples_per_insert}")
        if not (math.isfinite(error_buffer) and error_buffer >= 0):
            raise ValueError(f"error_buffer must be >= 0, not {error_buffer}")
        if unit not in UNITS:
            raise ValueError(f"unit must be one of {', '.join(UNITS)}, not {unit!r}")
        self.unit = unit
        self.samples_per_insert = float(samples_per_insert)
        self.error_buffer = float(error_buffer)
        self.inserts = 0
        self.samples = 0
        self.insert_wait_s = 0.0
        self.sample_wait_s = 0.0
        self._closed = False
        self._condition = threading.Condition()

    # --- the band ---------------------------------------------------------------------------

    @property
    def error(self) -> float:
        return self.inserts * self.samples_per_insert - self.samples

    @property
    def ahead_buffer(self) -> float:
        """How far the learner may run ahead of the ratio (see the module's docstring)."""
        return 0.0 if self.unit == "episodes" else self.error_buffer

    def can_insert(self) -> bool:
        return self.error <= self.error_buffer

    def can_sample(self, num_samples: int) -> bool:
        return self.error - num_samples >= -self.ahead_buffer

    def owed_samples(self) -> int:
        """Samples the ratio asks for that have not been taken yet."""
        return max(0, math.floor(self.error))

    # --- blocking calls ---------------------------------------------------------------------

    def insert(self, num_inserts: int, timeout_s: float | None = None) -> bool:
        """Wait until an insert is admitted, then count ``num_inserts``; False on timeout or
        after :meth:`close` (nothing is counted then)."""
        return self._await(self.can_insert, timeout_s, "insert_wait_s",
                           lambda: setattr(self, "inserts", self.inserts + num_inserts))

    def sample(self, num_samples: int, timeout_s: float | None = None) -> bool:
        """Wait until ``num_samples`` may be taken, then count them; False on timeout or after
        :meth:`close`."""
        return self._await(lambda: self.can_sample(num_samples), timeout_s, "sample_wait_s",
                           lambda: setattr(self, "samples", self.samples + num_samples))

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Wake every waiter; later calls return False at once."""
        with self._condition:
            self._closed = True
            self._condition.notify_all()

    def _await(self, allowed, timeout_s, wait_counter: str, count) -> bool:
        with self._condition:
            started = time.perf_counter()
            ok = self._condition.wait_for(lambda: self._closed or allowed(), timeout_s)
            setattr(self, wait_counter, getattr(self, wait_counter)
                    + time.perf_counter() - started)
            if not ok or self._closed:
                return False
            count()
            self._condition.notify_all()
            return True

    # --- state ------------------------------------------------------------------------------

    def state_dict(self) -> dict:
        return {"samples_per_insert": self.samples_per_insert, "unit": self.unit,
                "error_buffer": self.error_buffer, "inserts": self.inserts,
                "samples": self.samples}

    def load_state_dict(self, state: dict) -> None:
        with self._condition:
            self.samples_per_insert = float(state["samples_per_insert"])
            self.error_buffer = float(state["error_buffer"])
            self.unit = state.get("unit", "rows")  # checkpoints before units counted rows
            self.inserts, self.samples = int(state["inserts"]), int(state["samples"])
            self._condition.notify_all()

    def __repr__(self) -> str:
        return (f"SampleToInsertRatio(samples_per_insert={self.samples_per_insert:.3f}, "
                f"unit={self.unit!r}, "
                f"error_buffer={self.error_buffer:.0f}, inserts={self.inserts}, "
                f"samples={self.samples})")
