"""Which episodes the learner's replay holds: the ledger that makes storing an episode idempotent.

Every stored episode's id goes into the ledger (checkpointed with the replay), so an episode
sent twice (a worker re-sending after a restart, a resumed run re-storing what its logs hold)
is stored once, and a run's logs can be checked against what was trained on (``boss episodes
verify``).

An id is *claimed* before its rows are inserted and *committed* after they are in the replay.
A claimed id already turns away a concurrent re-send, but only committed ids go into a
checkpoint and count as stored steps: a checkpoint written while an episode waits for the rate
limiter must not name an episode whose rows it does not hold (a resume would then never store
it again).
"""

from __future__ import annotations

import threading

from boss.episode_log import worker_of


class EpisodeLedger:
    def __init__(self, entries: list[list] | None = None):
        self._steps: dict[str, int] = {}  # committed id -> its env steps, in commit order
        self._claimed: set[str] = set()
        self._steps_by_worker: dict[int, int] = {}
        self.duplicates_skipped = 0
        self._lock = threading.Lock()
        for episode_id, length in entries or ():
            self._record(episode_id, int(length))

    def _record(self, episode_id: str, length: int) -> None:
        self._steps[episode_id] = length
        worker = worker_of(episode_id)
        self._steps_by_worker[worker] = self._steps_by_worker.get(worker, 0) + length

    def claim(self, episode_id: str) -> bool:
        """True when ``episode_id`` is neither stored nor being stored (it is now being
        stored); False counts a duplicate."""
        with self._lock:
            if episode_id in self._steps or episode_id in self._claimed:
                self.duplicates_skipped += 1
                return False
            self._claimed.add(episode_id)
            return True

    def commit(self, episode_id: str, length: int) -> None:
        """The claimed episode's rows are in the replay."""
        with self._lock:
            self._claimed.discard(episode_id)
            self._record(episode_id, length)

    def release(self, episode_id: str) -> None:
        """Storing the claimed episode failed: a re-send may store it (nothing happens to an id
        that was committed)."""
        with self._lock:
            self._claimed.discard(episode_id)

    def ids(self) -> set[str]:
        with self._lock:
            return set(self._steps)

    def entries(self) -> list[list]:
        """``[[id, env steps], ...]`` in the order stored: the checkpoint's form."""
        with self._lock:
            return [[k, v] for k, v in self._steps.items()]

    def steps_by_worker(self) -> dict[int, int]:
        """Env steps of the stored episodes per worker id."""
        with self._lock:
            return dict(self._steps_by_worker)

    def __len__(self) -> int:
        with self._lock:
            return len(self._steps)
