"""Where the live latency goes: host times of each chunk's stages, and of the pauses around.

The recorder stamps every chunk it reads (``stamp``: the reader's time stamp, the start of
the latency), then ``start`` (its processing begins: the reading thread stamps every port
that has data before it processes any), ``decoded`` (the driver's records out) and ``done``
(the positions updated, or nothing to update). Beside the chunks: the
writer's flushes and the garbage collector's passes (``gc.callbacks``), each as a start and
a duration, so a late update can be put next to what the process did meanwhile
(benchmarks/bench_live.py prints the stages' percentiles and what overlapped the tail).

Rows go into a preallocated numpy ring, one :class:`ChunkTimes` per instrument (no object per
chunk): the last 65536 chunks (about two minutes of a byte-paced port, 2.6 MB).
"""

from __future__ import annotations

import gc
import threading
from collections.abc import Callable

import numpy as np

#: the columns of a chunk's row, all session seconds except ``positions`` (a count)
CHUNK_COLUMNS = ("stamp", "start", "decoded", "done", "positions")


class ChunkTimes:
    """The stage times of one instrument's last ``capacity`` chunks (module docstring)."""

    def __init__(self, capacity: int = 1 << 16):
        # np.empty: filling the array here (np.full) took over a second on a loaded machine
        self.rows = np.empty((capacity, len(CHUNK_COLUMNS)))
        self.n = 0  # chunks seen; the last len(rows) are kept

    def add(self, stamp: float, start: float, decoded: float, done: float,
            positions: int) -> None:
        self.rows[self.n % len(self.rows)] = (stamp, start, decoded, done, positions)
        self.n += 1

    def table(self) -> np.ndarray:
        """shape (m, 5), the columns of ``CHUNK_COLUMNS``: the last m <= capacity chunks."""
        cap = len(self.rows)
        if self.n <= cap:
            return self.rows[:self.n]
        return np.roll(self.rows, -(self.n % cap), axis=0)


class Pauses:
    """Intervals in which the process did something else: ``kind`` -> [(start, duration)]
    in session seconds. The garbage collector's are timed through ``gc.callbacks`` while
    :meth:`watch_gc` is in effect (one callback per collection: cheap)."""

    def __init__(self, clock: Callable[[], float]):
        self.clock = clock
        self.items: dict[str, list[tuple[float, float]]] = {}
        self._gc_start = 0.0
        self._lock = threading.Lock()

    def add(self, kind: str, start: float, duration: float) -> None:
        with self._lock:
            self.items.setdefault(kind, []).append((start, duration))

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_start = self.clock()
        else:
            self.add(f"gc{info['generation']}", self._gc_start, self.clock() - self._gc_start)

    def watch_gc(self) -> Callable[[], None]:
        """Time every collection from now on; returns the function that stops it."""
        gc.callbacks.append(self._on_gc)
        return lambda: gc.callbacks.remove(self._on_gc)

    def timed(self, kind: str, fn: Callable[[], None]) -> None:
        a = self.clock()
        fn()
        self.add(kind, a, self.clock() - a)

