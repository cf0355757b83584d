"""The recorder's latency path: the reading loop's bookkeeping in O(1), every chunk's stages
timed, the inertial port processed first, the INS loop compiled before recording, logging
written by a thread of its own.

The figures themselves (p50/p99 over runs on ptys) are a benchmark, not a test:
benchmarks/bench_live.py, docs/live.md (Latency)."""

from __future__ import annotations

import logging
import os
import threading

import h5py
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ns1002_core.live.emulation import PtyServer
from ns1002_core.live.record import Recorder, _WindowMax, log_off_thread
from ns1002_core.live.stages import ChunkTimes
from ns1002_core.registry import default_registry
from ns1002_core.spec import load_spec


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 20.0), st.floats(0.0, 5.0)), max_size=60))
def test_window_max_is_the_longest_pause_of_the_last_span(steps):
    """Against the brute force the loop did before (max over 30 s of pauses each chunk)."""
    w, kept, t = _WindowMax(30.0), [], 0.0
    for dt, pause in steps:
        t += dt
        w.add(t, pause)
        kept.append((t, pause))
        w.forget(t)
        kept = [(a, p) for a, p in kept if a >= t - 30.0]
        assert w.max() == max((p for _, p in kept), default=0.0)
        assert w.n == len(kept)


def test_chunk_times_keep_the_last_rows_in_order():
    c = ChunkTimes(capacity=8)
    for k in range(13):
        c.add(k, k + 0.1, k + 0.2, k + 0.3, k % 2)
    table = c.table()
    assert c.n == 13 and table.shape == (8, 5)
    np.testing.assert_array_equal(table[:, 0], np.arange(5, 13))  # the last 8, oldest first
    np.testing.assert_array_equal(table[:, 4], np.arange(5, 13) % 2)


def _spec(tmp_path, ports: dict[str, tuple[str, str]]):
    text = 'version = 1\n[session]\nname = "lat"\n'
    for name, (plugin, port) in ports.items():
        text += f'[instruments.{name}]\nplugin = "{plugin}"\nport = "{port}"\n'
    path = tmp_path / "lat.toml"
    path.write_text(text)
    return load_spec(path)


def test_every_stored_chunk_has_its_stages_in_order_and_the_imu_comes_first(tmp_path):
    reg = default_registry()
    imu = PtyServer(reg.get("instruments", "imu400cc")().emulator(), baudrate=38400).start()
    hdg = PtyServer(reg.get("instruments", "azimuth1000")().emulator()).start()
    try:
        # the compass first in the spec: the loop still processes the IMU's chunks first
        spec = _spec(tmp_path, {"compass": ("azimuth1000", hdg.port),
                                "imu": ("imu400cc", imu.port)})
        rec = Recorder(spec, tmp_path / "s.h5")
        assert rec._by_priority() == ["imu", "compass"]
        rec.record(duration_s=1.5)
    finally:
        imu.close()
        hdg.close()
    with h5py.File(tmp_path / "s.h5") as f:
        for name in ("imu", "compass"):
            stored = f[f"raw/{name}/chunk_t_s"][()]
            rows = rec.chunk_times[name].table()
            assert len(rows) == len(stored) > 10, name  # one row per chunk read
            np.testing.assert_array_equal(rows[:, 0], stored)  # the stamp is the stored time
            stamp, start, decoded, done = rows[:, :4].T
            assert np.all(stamp <= start) and np.all(start <= decoded)
            assert np.all(decoded <= done)
            assert np.all(rows[:, 4] == 0)  # no navigator: no positions
    assert rec.pauses.items["flush"]  # the writer's flushes are timed beside them


def test_the_ins_warm_up_compiles_its_loop_before_recording():
    from ns1002_plugins.filters import _ins_loop
    from ns1002_plugins.filters.ins import Ins

    Ins.warm_up()
    if not os.environ.get("NS1002_NO_NUMBA"):
        # the compiled loop has its signature now (loaded from numba's cache or compiled):
        # the first live epoch does not pay for it (0.3-3.5 s, docs/live.md)
        assert _ins_loop.run_epochs.signatures


def test_while_recording_log_records_are_written_by_a_thread_of_their_own():
    """log_off_thread: a warning from the reading thread is only queued; the handlers see it
    in the listener's thread, all of it written by the time logging is restored, and the
    handlers are the root logger's again afterwards."""
    root = logging.getLogger()
    seen: list[tuple[str, str]] = []

    class Keep(logging.Handler):
        def emit(self, record):
            seen.append((threading.current_thread().name, record.getMessage()))

    keep = Keep(logging.WARNING)
    root.addHandler(keep)
    try:
        restore = log_off_thread()
        assert keep not in root.handlers
        logging.getLogger("ns1002_plugins.filters.ins").warning("ins: %d s of standstill", 3)
        logging.getLogger("ns1002_plugins.filters.ins").info("below the handler's level")
        restore()
        assert keep in root.handlers
        assert [m for _, m in seen] == ["ins: 3 s of standstill"]
        assert seen[0][0] != threading.current_thread().name
    finally:
        root.removeHandler(keep)
