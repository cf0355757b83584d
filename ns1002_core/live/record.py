"""Recording from serial instruments: every port read as its data arrive, crash-safe storage.

One reading thread (:func:`_read_loop`) waits on every instrument's port at once (select),
reads and stamps each chunk on one monotonic host clock as soon as it is there, decodes it
and updates the live positions (the inertial ports' chunks first), and hands the chunk and
its records to the writer (the calling thread) through a deque. The ports were opened, and
their drivers' "open" and "start" command sequences run with their reply checks, before.
One thread, not one per port: chunks that arrive together are stamped together and processed
in priority order, and no reader waits for the GIL behind another's decoding (docs/live.md,
Latency, has what each change measured). The writer appends chunks to
``/raw/<instrument>`` and flushes at least once a second, off the latency path; the file is
in HDF5 SWMR mode, so a ``kill -9`` leaves everything up to the last flush readable (see
:func:`ns1002_core.session.recover`). SWMR was chosen over an append-only journal because the
file stays one self-describing session at all times and readers can follow it live. Every
chunk's stages (stamped, processing begun, decoded, positions updated) and the writer's
flushes are timed (:mod:`ns1002_core.live.stages`).

A cable pulled or a device that stops talking is a *gap*: it is recorded in ``/events/gaps``
as it ends (and in the running ``/events/log`` as it begins, so a killed recording keeps
both), reported, the other instruments go on, and the port is reopened and its start
sequence re-run (in a helper thread) until the device answers again. A dropout of a second
or more that the silence detector did not wait for (it waits for three of the device's
longest pauses) is reported and listed when the data resume. A driver whose live decoder
fails stops being decoded live, with a message; its bytes are still recorded.
"""

from __future__ import annotations

import collections
import gc
import logging
import os
import select
import shutil
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from ns1002_core.errors import DeviceError, SessionError, UsageError
from ns1002_core.live.serialio import open_port, run_commands
from ns1002_core.live.stages import ChunkTimes, Pauses
from ns1002_core.pipeline import LivePipeline
from ns1002_core.spec import InstrumentEntry, Spec

log = logging.getLogger(__name__)

MIN_FREE_BYTES = 200 * 1024 * 1024  # a day of all three instruments is about 60 MB


@attrs.define
class InstrumentStatus:
    """Live health of one instrument."""

    name: str
    port: str
    connected: bool = False
    bytes: int = 0
    records: int = 0
    bad_checksums: int = 0
    last_data_t: float | None = None
    last_record_t: float | None = None
    reconnects: int = 0
    gaps: list[tuple[float, float]] = attrs.field(factory=list)
    gap_start: float | None = None
    rate_bytes: float = 0.0
    rate_records: float = 0.0
    hint: str = ""             # the last problem seen (kept for the summary and the file)
    hint_active: bool = False  # the problem is going on now
    live_error: str = ""       # the live decoder failed; the bytes are still recorded


@attrs.define
class RecordReport:
    path: Path
    duration_s: float
    status: dict[str, InstrumentStatus]


def start_device(name: str, entry: InstrumentEntry, inst):
    """Open the port, run the "open" sequence, let the driver read the replies, run "start".

    Returns ``(port, configured driver)``; raises DeviceError naming the port and reply."""
    ser = open_port(entry.port, entry.serial)
    try:
        replies = run_commands(ser, inst.commands("open"), instrument=name)
        inst = inst.configured(replies)
        # bytes a talking device sent before now would all get the first read's time stamp
        ser.reset_input_buffer()
        run_commands(ser, inst.commands("start"), instrument=name)
    except DeviceError:
        ser.close()
        raise
    return ser, inst


class _Port:
    """One instrument's port in the reading loop (:func:`_read_loop`): dropout and silence
    detection, polling, and reconnecting after a gap in a helper thread (a device's start
    sequence waits for replies; the loop reading the others must not)."""

    def __init__(self, name: str, entry: InstrumentEntry, inst, ser, *, status: InstrumentStatus,
                 clock: Callable[[], float], stop: threading.Event, silence_s: float,
                 reconnect_s: float, note: Callable[[float, str, str], None]):
        self.iname, self.entry, self.inst, self.ser = name, entry, inst, ser
        self.status, self.clock, self.stop_event, self.note = status, clock, stop, note
        self.silence_s, self.reconnect_s = silence_s, reconnect_s
        self.last = clock()
        # "silent" is relative to how often this device talks (a 1 Hz GPS is not silent
        # after 0.6 s): three times its longest pause of the last 30 s, at least silence_s;
        # until its rhythm is known (two pauses between bursts, or 5 s of talking, long
        # enough to see the pauses of any device faster than 0.2 Hz) a device gets 5 s
        self.pauses = _WindowMax(30.0)
        self.started = False
        self.bursts = 0
        self.first_t: float | None = None
        self.polling = inst.polling()
        self.next_poll = 0.0
        self._reopened = None  # a port the helper thread opened, for the loop to take
        self._helper: threading.Thread | None = None

    def fileno(self) -> int | None:
        try:
            return self.ser.fileno()
        except (AttributeError, NotImplementedError, OSError):  # e.g. pyserial's loop://
            return None

    def _close(self) -> None:
        if self.ser is not None:
            try:
                self.ser.close()
            except Exception:  # a vanished device may fail in many ways while closing
                log.debug("%s: close failed", self.iname, exc_info=True)
            self.ser = None

    def _reconnect(self) -> None:
        """In the helper thread: reopen and re-run the start sequence until the device
        answers (or recording stops)."""
        while not self.stop_event.is_set():
            try:
                self._reopened, _ = start_device(self.iname, self.entry, self.inst)
                return
            except DeviceError as exc:
                log.info("%s: not back yet: %s", self.iname, exc)
            self.stop_event.wait(self.reconnect_s)

    def adopt(self) -> None:
        """Take a reopened port (in the loop); start the helper for a closed one."""
        if self.ser is not None:
            return
        if self._reopened is not None:
            self.ser, self._reopened, self._helper = self._reopened, None, None
            self.last = self.clock()
        elif self._helper is None and not self.stop_event.is_set():
            self._helper = threading.Thread(target=self._reconnect, daemon=True,
                                            name=f"reconnect {self.iname}")
            self._helper.start()

    def _gap_begins(self, t: float, why: str) -> None:
        if self.status.gap_start is None:
            self.status.gap_start = self.status.last_data_t if self.status.last_data_t else t
            self.status.connected = False
            log.warning("%s (%s): %s at t=%.1f s; recording the others, reconnecting",
                        self.iname, self.entry.port, why, t)
            self.note(t, self.iname, f"gap begins: {why}")

    def _gap_ends(self, t: float) -> None:
        if self.status.gap_start is not None:
            self.status.gaps.append((self.status.gap_start, t))
            log.warning("%s: back after a %.1f s gap", self.iname, t - self.status.gap_start)
            self.note(t, self.iname, f"back after a {t - self.status.gap_start:.2f} s gap")
            self.status.gap_start = None
            self.status.reconnects += 1
        self.status.connected = True

    def poll(self) -> None:
        """A polled instrument's request, when due."""
        if self.polling is not None and self.ser is not None and self.clock() >= self.next_poll:
            try:
                self.ser.write(self.polling[0])
            except (serial_errors(), OSError) as exc:
                self._failed(exc)
                return
            self.next_poll = self.clock() + self.polling[1]

    def _failed(self, exc: Exception) -> None:
        self._gap_begins(self.clock(), f"port failed ({exc})")
        self._close()

    def read(self) -> tuple[float, bytes] | None:
        """What the port holds now, stamped at once (the start of the live latency). A
        device path pyserial opened (non-blocking) is read with one ``os.read``: pyserial's
        ``in_waiting`` + ``read`` cost ~0.1 ms a port, which the loop spends before it
        processes the first chunk of those ready together."""
        try:
            if self._raw_fd is not None:
                try:
                    data = os.read(self._raw_fd, 65536)
                except BlockingIOError:  # nothing after all
                    return self.clock(), b""
                if not data:  # readable yet empty: the device is gone (pyserial says so too)
                    raise OSError("device reports readiness to read but returned no data")
            else:
                data = self.ser.read(max(1, self.ser.in_waiting))
        except (serial_errors(), OSError, TypeError) as exc:
            self._failed(exc)
            return None
        return self.clock(), data

    @property
    def _raw_fd(self) -> int | None:
        import serial

        posix = getattr(serial, "serialposix", None)
        if posix is not None and type(self.ser) is posix.Serial:
            return self.ser.fd
        return None

    def received(self, t: float, data: bytes) -> None:
        """Bookkeeping of a chunk: a dropout the silence limit did not wait for, the gap's
        end, the device's rhythm."""
        if self.status.gap_start is None and self.started:
            pause, longest = t - self.last, self.pauses.max()
            if self.pauses.n >= 3 and pause >= 1.0 + longest:
                # shorter than the silence limit, yet a second of data lost
                self.status.gaps.append((self.last, t))
                log.warning("%s (%s): no data for %.1f s (t=%.1f-%.1f s)", self.iname,
                            self.entry.port, pause, self.last, t)
                self.note(t, self.iname, f"dropout of {pause:.2f} s from t={self.last:.2f} s")
            else:  # a dropout is not the device's rhythm
                self.pauses.add(t, pause)
                self.bursts += pause > 0.05
            self.pauses.forget(t)
        self.started = True
        self.first_t = t if self.first_t is None else self.first_t
        self._gap_ends(t)
        self.last = t

    def idle(self, t: float) -> None:
        """No data now: silent for longer than this device's limit is a gap."""
        known = self.bursts >= 2 or (self.first_t is not None and self.last - self.first_t >= 5.0)
        limit = max(self.silence_s if known else max(self.silence_s, 5.0),
                    3 * self.pauses.max())
        if self.ser is not None and t - self.last > limit:
            self._gap_begins(t, f"silent for {t - self.last:.1f} s")
            self._close()  # reopen and re-run the start sequence

    def finish(self) -> None:
        if self._helper is not None:
            self._helper.join(timeout=3)
        if self._reopened is not None:
            self.ser, self._reopened = self._reopened, None
        if self.ser is not None:
            try:
                run_commands(self.ser, self.inst.commands("stop"), instrument=self.iname)
            except (DeviceError, serial_errors(), OSError):
                log.warning("%s: stop sequence not acknowledged", self.iname)
            self._close()
        if self.status.gap_start is not None:
            self.status.gaps.append((self.status.gap_start, self.clock()))


class _WindowMax:
    """The longest of the pauses of the last ``span_s`` and how many there were, in O(1)
    a chunk (a byte-paced port delivers ~500 chunks/s: taking the max of 30 s of them at
    every chunk cost ~0.3 ms before each was processed). The deque holds only the pauses
    no later one is longer than (the sliding-window maximum)."""

    def __init__(self, span_s: float):
        self.span_s = span_s
        self._longest: collections.deque[tuple[float, float]] = collections.deque()
        self._times: collections.deque[float] = collections.deque()

    @property
    def n(self) -> int:
        return len(self._times)

    def add(self, t: float, pause: float) -> None:
        while self._longest and self._longest[-1][1] <= pause:
            self._longest.pop()
        self._longest.append((t, pause))
        self._times.append(t)

    def forget(self, t: float) -> None:
        """Drop the pauses older than ``span_s`` before ``t``."""
        while self._times and self._times[0] < t - self.span_s:
            self._times.popleft()
        while self._longest and self._longest[0][0] < t - self.span_s:
            self._longest.popleft()

    def max(self) -> float:
        return self._longest[0][1] if self._longest else 0.0


def serial_errors() -> type[Exception]:
    import serial

    return serial.SerialException


def _read_loop(ports: list[_Port], clock: Callable[[], float], stop: threading.Event,
               deliver: Callable[[_Port, float, bytes], None]) -> None:
    """Every port in one thread: wait for any of them (select), read and stamp all that
    have data, then hand each chunk on (decode, live positions) in arrival order. One
    thread, not one per port (module docstring)."""
    while not stop.is_set():
        for p in ports:
            p.adopt()
            p.poll()
        fds = {fd: p for p in ports if p.ser is not None and (fd := p.fileno()) is not None}
        # a port without a file descriptor (pyserial's loop://) is looked at every 2 ms
        other = [p for p in ports if p.ser is not None and p.fileno() is None]
        if fds:
            ready = [fds[fd] for fd in select.select(list(fds), [], [],
                                                     0.002 if other else 0.05)[0]]
        else:
            stop.wait(0.002 if other else 0.05)
            ready = []
        ready += [p for p in other if p.ser is not None and p.ser.in_waiting]
        chunks = [(p, got) for p in ready if (got := p.read()) is not None]
        for p, (t, data) in chunks:
            if data:
                p.received(t, data)
                deliver(p, t, data)
        now = clock()
        for p in ports:
            if p not in ready:
                p.idle(now)
    for p in ports:
        p.finish()


class _Batched:
    """Chunks kept in memory and written at each flush, all at once: an HDF5 append costs
    ~0.2 ms per dataset (resize + write), which at a thousand chunks a second would take
    half a core and delay the live positions. What is on disk is unchanged: everything up
    to the last flush (at least once a second)."""

    def __init__(self, writer):
        self.writer = writer
        self._data: list[bytes] = []
        self._t: list[float] = []

    def append(self, data: bytes, t_s: float) -> None:
        if data:
            self._data.append(data)
            self._t.append(t_s)

    def flush(self) -> None:
        if self._data:
            ends = np.cumsum([len(d) for d in self._data])
            self.writer.append_many(b"".join(self._data), np.asarray(self._t), ends)
            self._data, self._t = [], []
        self.writer.flush()


class _EventLog:
    """``/events/gaps`` and ``/events/log`` appended as things happen, flushed with the raw
    data (SWMR allows no new datasets once started, so they are made before, resizable)."""

    def __init__(self, h5):
        g = h5.require_group("events")
        gg, lg = g.require_group("gaps"), g.require_group("log")

        def ds(group, name, dtype, unit=""):
            d = group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                     chunks=(64,))
            if unit:
                d.attrs["unit"] = unit
            return d

        self.gaps = (ds(gg, "instrument", "S32"), ds(gg, "t_start_s", float, "s"),
                     ds(gg, "t_end_s", float, "s"))
        self.log = (ds(lg, "t_s", float, "s"), ds(lg, "instrument", "S32"),
                    ds(lg, "message", "S240"))
        self._written: dict[str, int] = {}
        self.pending: list[tuple[float, str, str]] = []  # list.append is thread-safe

    def note(self, t_s: float, instrument: str, message: str) -> None:
        self.pending.append((t_s, instrument, message))

    @staticmethod
    def _append(cols, rows) -> None:
        n = cols[0].shape[0]
        for k, d in enumerate(cols):
            d.resize((n + len(rows),))
            d[n:] = [r[k] for r in rows]

    def sync(self, status: dict[str, InstrumentStatus]) -> None:
        rows = []
        for name, st in status.items():
            done = self._written.get(name, 0)
            rows += [(name.encode()[:32], a, b) for a, b in st.gaps[done:]]
            self._written[name] = len(st.gaps)
        if rows:
            self._append(self.gaps, rows)
        if self.pending:
            got = self.pending[:]
            del self.pending[:len(got)]  # what a reader adds meanwhile stays for next time
            self._append(self.log, [(t, n.encode()[:32], m.encode("utf-8", "replace")[:240])
                                    for t, n, m in got])
        for d in (*self.gaps, *self.log):
            d.flush()


WAKEUP_LATENCY_DEVICE = "/dev/cpu_dma_latency"


def hold_wakeup_latency(path: str = WAKEUP_LATENCY_DEVICE) -> int | None:
    """Ask Linux to keep the cores out of deep idle states while the returned file is open
    (PM QoS: a 0 us wake-up latency written to /dev/cpu_dma_latency, as cyclictest and
    tuned's latency-performance profile do). A packet that wakes an idle core then meets warm
    caches and clocks: the INS's update, paced at the packets, took 0.65 ms at p50 instead
    of 1.02 (docs/live.md). It costs power; it needs root. None, with a warning, when the
    request cannot be made."""
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        log.warning("%s: %s; recording without the low-latency request (run as root, or "
                    "leave out --low-latency)", path, exc.strerror)
        return None
    os.write(fd, (0).to_bytes(4, sys.byteorder, signed=True))
    return fd


def log_off_thread() -> Callable[[], None]:
    """Route the root logger's handlers through a queue and a thread of their own
    (logging.handlers.QueueListener, the logging cookbook's answer to handlers that block)
    until the returned function is called: a warning from a live form then costs the reading
    thread a record put on a queue, where formatting and writing it to the console cost
    0.2 ms (the INS logs two at its alignment, on the first live epoch). The returned call
    stops the listener (every queued record written first) and puts the handlers back."""
    import logging.handlers
    import queue

    root = logging.getLogger()
    handlers = list(root.handlers)
    if not handlers:
        return lambda: None
    q: queue.SimpleQueue = queue.SimpleQueue()
    listener = logging.handlers.QueueListener(q, *handlers, respect_handler_level=True)
    via = logging.handlers.QueueHandler(q)
    for h in handlers:
        root.removeHandler(h)
    root.addHandler(via)
    listener.start()

    def restore() -> None:
        root.removeHandler(via)
        listener.stop()
        for h in handlers:
            root.addHandler(h)

    return restore


class Recorder:
    """Record every instrument of ``spec`` into a new session file.

    >>> Recorder(spec, "run.h5").record(duration_s=60)     # doctest: +SKIP
    """

    def __init__(self, spec: Spec, path: str | Path, *, overwrite: bool = False,
                 flush_s: float = 1.0, silence_s: float = 2.0, reconnect_s: float = 0.5,
                 on_status: Callable[[dict[str, InstrumentStatus], float], None] | None = None,
                 navigator=None, low_latency: bool = False):
        if not spec.instruments:
            raise UsageError(f"{spec.path}: no [instruments.*] to record from")
        for name, e in spec.instruments.items():
            if not e.port:
                raise UsageError(f"{spec.path}: instruments.{name}: no port; add `port = "
                                 f"\"/dev/ttyUSB0\"` (or a pyserial URL)")
        self.spec, self.path, self.overwrite = spec, Path(path), overwrite
        self.flush_s, self.silence_s, self.reconnect_s = flush_s, silence_s, reconnect_s
        self.on_status = on_status
        self.navigator = navigator  # a livenav.LiveNavigator: live positions while recording
        self.low_latency = low_latency  # hold the cores out of deep idle (hold_wakeup_latency)
        self.navigator_error = ""
        self._failed_navigator = None
        self.stop_event = threading.Event()
        self.status = {n: InstrumentStatus(n, e.port) for n, e in spec.instruments.items()}

    def preflight(self) -> None:
        """Fail now, not after an hour (nor after the devices were started: the ports would
        stay open): the folder must exist, be writable and have room, and the session must
        not exist unless it may be overwritten."""
        folder = self.path.resolve().parent
        if not folder.is_dir():
            raise SessionError(f"{self.path}: the folder {folder} does not exist; create it")
        if self.path.exists() and not self.overwrite:
            raise SessionError(f"{self.path}: exists already; choose another name or pass "
                               f"overwrite (CLI: --force)")
        free = shutil.disk_usage(folder).free
        if free < MIN_FREE_BYTES:
            raise SessionError(f"{self.path}: only {free / 1e6:.0f} MB free on {folder}; a "
                               f"recording needs at least {MIN_FREE_BYTES / 1e6:.0f} MB")

    def stop(self) -> None:
        self.stop_event.set()

    def record(self, duration_s: float | None = None) -> RecordReport:
        """Record until ``duration_s`` or :meth:`stop`: the ports are read, stamped, decoded
        and the live positions updated in one thread (:func:`_read_loop`); this thread
        writes the chunks and events and flushes them (at least once a second), off the
        latency path; each stage is timed (``chunk_times``, ``pauses``: live/stages.py)."""
        from ns1002_core.session import Session

        self.preflight()
        # what exists now lives as long as the recording: out of the collector's sight, so
        # a full collection does not walk numpy's, scipy's and numba's objects mid-drive
        # (frozen uncollected: a collection first took up to a second in a test runner,
        # and what garbage there is now is freed after the recording)
        gc.freeze()
        qos = hold_wakeup_latency() if self.low_latency else None
        insts = {n: e.create() for n, e in self.spec.instruments.items()}
        # open every port and run its start sequence first: a device that does not answer
        # is an error before anything is recorded
        sers = {}
        try:
            for name, entry in self.spec.instruments.items():
                sers[name], insts[name] = start_device(name, entry, insts[name])
        except DeviceError:
            for ser in sers.values():
                ser.close()
            gc.unfreeze()
            if qos is not None:
                os.close(qos)
            raise
        session = Session.create(self.path, name=self.spec.session.name or self.path.stem,
                                 operator=self.spec.session.operator, site=self.spec.site,
                                 spec_text=self.spec.text, overwrite=self.overwrite,
                                 extra={"clock": "host monotonic, s since recording start"})
        writers = {n: _Batched(session.add_raw(n, plugin=e.plugin, serial=e.serial,
                                               mounting=e.mounting, options=insts[n].options,
                                               port=e.port))
                   for n, e in self.spec.instruments.items()}
        self.events = events = _EventLog(session.h5)
        session.start_swmr()
        live = LivePipeline(self.spec)
        # the reading thread stamps reception times and updates live positions: while this
        # thread holds the GIL it would wait up to the switch interval (5 ms by default),
        # timing error and latency; 0.5 ms costs a little throughput
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, 0.0005))
        self.t0_monotonic = t0 = time.monotonic()  # session time 0 on the host clock

        def clock() -> float:
            return time.monotonic() - t0

        self.chunk_times = {n: ChunkTimes() for n in self.status}
        self.pauses = Pauses(clock)
        unwatch_gc = self.pauses.watch_gc()
        restore_logging = log_off_thread()  # from here on the finally below restores it
        delivered: collections.deque = collections.deque()  # append/popleft: thread-safe

        def deliver(port: _Port, t: float, data: bytes) -> None:
            delivered.append((port.iname, t, data, self._process(live, port.iname, t, data,
                                                                 clock)))

        ports = [_Port(n, self.spec.instruments[n], insts[n], sers[n], status=self.status[n],
                       clock=clock, stop=self.stop_event, silence_s=self.silence_s,
                       reconnect_s=self.reconnect_s, note=events.note)
                 for n in self._by_priority()]
        for n in self.status:
            self.status[n].connected = True
        reading = threading.Thread(target=_read_loop, args=(ports, clock, self.stop_event,
                                                            deliver), name="read ports",
                                   daemon=True)
        reading.start()
        window: dict[str, list[tuple[float, int, int]]] = {n: [] for n in self.status}

        def take() -> None:
            while delivered:
                name, t, data, out = delivered.popleft()
                writers[name].append(data, t)
                self._account(name, t, data, out, live, window)

        def flush() -> None:
            for w in writers.values():
                w.flush()
            events.sync(self.status)
            session.flush()

        try:
            last_flush = last_status = 0.0
            while not self.stop_event.is_set():
                now = clock()
                if duration_s is not None and now >= duration_s:
                    break
                self.stop_event.wait(0.02)
                take()
                if now - last_flush >= self.flush_s:
                    self.pauses.timed("flush", flush)
                    last_flush = now
                if now - last_status >= 1.0:
                    self.pauses.timed("status", lambda now=now: self._show(live, window, now))
                    last_status = now
        finally:
            self.stop_event.set()
            reading.join(timeout=5)
            take()  # what the loop delivered while stopping
            flush()
            duration = clock()
            sys.setswitchinterval(switch)
            unwatch_gc()
            gc.unfreeze()
            restore_logging()
            if qos is not None:
                os.close(qos)  # the request ends with its file
            session.close()
            self._store_events()
            if self.navigator is not None:
                self.navigator.finish()
            if (self.navigator or self._failed_navigator) is not None:
                (self.navigator or self._failed_navigator).store(self.path)
        return RecordReport(self.path, duration, self.status)

    def _by_priority(self) -> list[str]:
        """The instruments, inertial ones first: of the chunks read at once, the loop
        processes theirs first (the built-in filters emit their epochs on IMU samples; a
        heading or a distance is held until then), so ports ready together do not delay it."""
        inertial = {ref.split(".", 1)[0] for ref, kind in self.spec.kinds.items()
                    if kind == "inertial"}
        return sorted(self.spec.instruments, key=lambda n: n not in inertial)

    def _show(self, live, window, now) -> None:
        self._rates(window, now)
        self._health(live, now)
        if self.on_status is not None:
            self.on_status(self.status, now)

    def _process(self, live, name: str, t: float, data: bytes, clock) -> dict:
        """In the reading thread, on arrival: records, then live positions (before storing:
        storage adds latency); each stage timed (live/stages.py)."""
        start = clock()
        out = self._decode_live(live, name, data, t)
        decoded = clock()
        n = self._navigate(name, out, t, clock) if self.navigator is not None else 0
        self.chunk_times[name].add(t, start, decoded, clock(), n)
        return out

    def _decode_live(self, live, name, data, t) -> dict:
        """The live records of a chunk; a driver that fails is no longer decoded live (its
        bytes are still stored, and `ns1002 run` decodes them later)."""
        st = self.status[name]
        if st.live_error:
            live._bytes[name] += len(data)
            return {}
        try:
            return live.feed(name, data, t)
        except Exception as exc:  # any driver bug: the raw data matter more
            st.live_error = f"{type(exc).__name__}: {exc}"
            log.error("%s: the live decoder failed (%s); recording its bytes on, not "
                      "decoding them live", name, st.live_error,
                      exc_info=log.isEnabledFor(logging.DEBUG))
            self.events.note(t, name, f"live decode stopped: {st.live_error}")
            return {}

    def _navigate(self, name, out, t, clock) -> int:
        """Live positions (how many); a failure there stops the live view, never the
        recording."""
        try:
            track = self.navigator.feed(name, out, t, clock)
            return 0 if track is None else len(track)
        except Exception as exc:  # any plugin error: the raw data matter more
            log.error("live processing stopped, recording goes on: %s", exc,
                      exc_info=log.isEnabledFor(logging.DEBUG))
            self.navigator_error = str(exc)
            self.navigator, self._failed_navigator = None, self.navigator
            return 0

    def _account(self, name, t, data, out, live, window) -> None:
        st = self.status[name]
        st.bytes += len(data)
        st.last_data_t = t
        n = sum(len(r["byte_end"]) for r in out.values())
        if n:
            st.last_record_t = t
        st.records += n
        st.bad_checksums = live.counters[name]["bad_checksums"]
        window[name].append((t, len(data), n))

    def _health(self, live, now) -> None:
        """The unreadable-bytes hint, on the last second's counters: set once when the
        problem starts, cleared once when the bytes read well again."""
        prev = getattr(self, "_prev_counters", {})
        self._prev_counters = cur = {n: dict(c) for n, c in live.counters.items()}
        for name, c in cur.items():
            st, p = self.status[name], prev.get(name, {})
            d = {k: c[k] - p.get(k, 0) for k in ("bytes_in", "bytes_skipped", "bad_checksums",
                                                  "records")}
            if d["bytes_in"] < 200 or st.live_error:
                continue  # too little to judge
            bad = (d["bytes_skipped"] > 0.5 * d["bytes_in"]
                   or d["bad_checksums"] > 0.2 * (d["records"] + d["bad_checksums"]))
            if bad and not st.hint_active:
                baud = self.spec.instruments[name].serial.baudrate
                st.hint = (f"{d['bad_checksums']} bad checksums, {d['bytes_skipped']} of "
                           f"{d['bytes_in']} bytes unreadable, {d['records']} records in the "
                           f"last second: check the baud rate (set {baud}) and the instrument "
                           f"type")
                st.hint_active = True
                self.events.note(now, name, st.hint)
            elif not bad and st.hint_active:
                st.hint_active = False
                self.events.note(now, name, "readable again")

    def _rates(self, window, now) -> None:
        for name, items in window.items():
            items[:] = [x for x in items if x[0] > now - 5.0]
            span = min(5.0, max(now, 1e-9))
            self.status[name].rate_bytes = sum(x[1] for x in items) / span
            self.status[name].rate_records = sum(x[2] for x in items) / span

    def _store_events(self) -> None:
        from ns1002_core.session import Session

        rows = [(n, a, b) for n, st in self.status.items() for a, b in st.gaps]
        with Session.open(self.path, "a") as s:
            g = s.h5.require_group("events")
            if "gaps" in g:
                del g["gaps"]
            gg = g.create_group("gaps")
            gg.create_dataset("instrument", data=np.array([r[0] for r in rows], dtype="S"))
            gg.create_dataset("t_start_s", data=np.array([r[1] for r in rows], float)
                              ).attrs["unit"] = "s"
            gg.create_dataset("t_end_s", data=np.array([r[2] for r in rows], float)
                              ).attrs["unit"] = "s"
            for n, st in self.status.items():
                if st.hint:
                    g.attrs[f"hint_{n}"] = st.hint


def format_status(status: dict[str, InstrumentStatus], now: float) -> str:
    """One line: per instrument bytes/s, records/s, checksum failures, last record age."""
    parts = []
    for st in status.values():
        age = "-" if st.last_record_t is None else f"{now - st.last_record_t:.1f}s"
        state = "" if st.connected else " GAP"
        parts.append(f"{st.name}: {st.rate_bytes:.0f} B/s {st.rate_records:.0f} rec/s "
                     f"{st.bad_checksums} bad, last {age}{state}")
    return f"t={now:6.1f}s | " + " | ".join(parts)


def status_dict(status: dict[str, InstrumentStatus]) -> dict[str, Any]:
    return {n: attrs.asdict(s) for n, s in status.items()}
