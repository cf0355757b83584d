"""Command-line front of live acquisition: ``ns1002 record`` and ``ns1002 emulate``."""

from __future__ import annotations

import inspect
import json
import logging
import signal
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

from ns1002_core.errors import UsageError
from ns1002_core.hookspecs import hookimpl

log = logging.getLogger(__name__)


# --- emulated instruments --------------------------------------------------------------------

def emulators_from_session(path: str | Path, instruments: list[str] | None = None,
                           registry=None) -> dict[str, tuple[Any, int]]:
    """An emulator per instrument of a session, replaying what it recorded.

    Each instrument's raw bytes are decoded with its driver and handed back to the driver's
    emulator, which answers commands like the device and re-encodes the records byte for
    byte at their times (seconds from the start of the recording). Returns
    ``name -> (emulator, device baud rate)``.
    """
    from ns1002_core.options import build_options
    from ns1002_core.pipeline import decode_bytes
    from ns1002_core.registry import default_registry
    from ns1002_core.session import Session

    registry = registry or default_registry()
    out = {}
    with Session.open(path) as s:
        names = s.raw_instruments()
        wanted = instruments or names
        for w in wanted:
            if w not in names and not any(s.raw(n)[3].get("plugin") == w for n in names):
                raise UsageError(f"{path}: no instrument {w!r}; it has "
                                 f"{', '.join(names) or 'none'}")
        firsts = [s.raw(n)[1][0] for n in names if len(s.raw(n)[1])]
        t0 = min(firsts) if firsts else 0.0
        # every instrument ends with the one that ends first: an IMU that stops while the
        # compass goes on would be an IMU dropout, and a GPS looping back a clock step
        lasts = [s.raw(n)[1][-1] for n in names if len(s.raw(n)[1])
                 and (n in wanted or s.raw(n)[3].get("plugin") in wanted)]
        t_end = min(lasts) - t0 if lasts else 0.0
        for name in names:
            data, t, end, attrs = s.raw(name)
            plugin = str(attrs.get("plugin", ""))
            if name not in wanted and plugin not in wanted:
                continue
            cls = registry.get("instruments", plugin)
            opts, problems = build_options(cls.Options, json.loads(attrs.get("options", "{}")))
            inst = cls(opts if not problems else None)
            baud = int(attrs.get("serial_baudrate", cls.serial.baudrate))
            streams, _, _ = decode_bytes(inst, data, t, end, baudrate=baud)
            records = {}
            for k, v in streams.items():
                keep = v["t_s"] - t0 <= t_end
                if keep.any():
                    records[k] = {c: x[keep] for c, x in v.items()}
                    records[k]["t_s"] = records[k]["t_s"] - t0
            loop = {"loop": False} if "loop" in inspect.signature(inst.emulator).parameters \
                else {}
            out[name] = (inst.emulator(records=records, **loop), baud)
    return out


def cmd_emulate(args) -> int:
    from ns1002_core.live.emulation import PtyServer, SharedClock

    source = Path(args.source)
    tmp = None
    if source.suffix == ".h5":
        session = source
    else:
        from ns1002_core.sim import simulate_builtin
        from ns1002_core.sim.record import simulate
        from ns1002_core.sim.scenario import load_scenario

        tmp = tempfile.TemporaryDirectory()
        session = Path(tmp.name) / "emulated.h5"
        if source.exists():
            simulate(load_scenario(source), session, seed=args.seed)
        else:
            simulate_builtin(args.source, args.seed, session)
    wanted = [s for s in (args.instruments or "").split(",") if s] or None
    clock = SharedClock()  # the instruments start together, when the first port is set
    servers = {n: PtyServer(em, speed=args.speed, baudrate=baud, clock=clock).start()
               for n, (em, baud) in emulators_from_session(session, wanted).items()}
    for name, srv in servers.items():
        print(f"[instruments.{name}]\nport = \"{srv.port}\"", flush=True)
    done = threading.Event()
    for name, (a, b) in _silences(args.silence or [], servers).items():
        threading.Thread(target=_silence, args=(servers[name], clock, a, b, done),
                         daemon=True).start()
    print("# emulating; Ctrl-C to stop", flush=True)
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        done.wait(args.duration) if args.duration else done.wait()
    except KeyboardInterrupt:
        pass
    finally:
        for srv in servers.values():
            srv.close()
        if tmp is not None:
            tmp.cleanup()
    return 0


def _silences(items: list[str], servers: dict) -> dict[str, tuple[float, float]]:
    """``--silence imu=20+3`` -> {"imu": (20.0, 23.0)}: emulator seconds."""
    out = {}
    for item in items:
        name, _, span = item.partition("=")
        start, _, length = span.partition("+")
        try:
            a, d = float(start), float(length)
        except ValueError:
            raise UsageError(f"--silence {item}: expected NAME=START+LENGTH in seconds, "
                             f"e.g. imu=20+3") from None
        if name not in servers:
            raise UsageError(f"--silence {item}: no emulated instrument {name!r}; use one of "
                             f"{', '.join(servers)}")
        if not (a >= 0 and d > 0):
            raise UsageError(f"--silence {item}: START must be >= 0 and LENGTH > 0 s")
        out[name] = (a, a + d)
    return out


def _silence(server, clock, a: float, b: float, done: threading.Event) -> None:
    """The instrument falls silent (its cable pulled) from ``a`` to ``b`` s of emulator time,
    counted from when the instruments started (the first port set)."""
    import time

    while clock.t0 is None and not done.wait(0.01):
        pass
    for t, on in ((a, True), (b, False)):
        if done.wait(max(0.0, clock.t0 + t / server.speed - time.monotonic())):
            return
        (server.silent.set if on else server.silent.clear)()
        log.warning("emulate: %s %s at %.1f s", server.port, "silent" if on else "talks again",
                    t)


# --- recording -----------------------------------------------------------------------------

def cmd_record(args) -> int:
    from ns1002_core.live.record import Recorder, format_status
    from ns1002_core.spec import load_spec

    spec = load_spec(args.spec)
    tty = sys.stderr.isatty()
    nav = _navigator(spec, args) if getattr(args, "live", False) else None
    drawn = [False]
    shown: dict[str, bool] = {}  # the hints printed, per instrument

    def show(status, now):
        line = format_status(status, now)
        if nav is not None:
            view = nav.status_line() if not rec.navigator_error else \
                f"live stopped: {rec.navigator_error}"
            if tty:  # a two-line view, redrawn in place
                up = "\x1b[1A" if drawn[0] else ""
                print(f"{up}\r\x1b[2K{view[:200]}\n\x1b[2K{line[:200]}", end="",
                      file=sys.stderr, flush=True)
                drawn[0] = True
            else:
                print(f"{view} | {line}", file=sys.stderr, flush=True)
        elif tty:
            print("\r" + line[:200], end="", file=sys.stderr, flush=True)
        elif int(now) % 10 == 0:
            log.info("%s", line)
        for st in status.values():
            if st.hint_active != shown.get(st.name, False):  # once as it starts, once cleared
                print(f"\nns1002: warning: {st.name}: {st.hint}" if st.hint_active else
                      f"\nns1002: {st.name}: readable again", file=sys.stderr)
                shown[st.name] = st.hint_active
                drawn[0] = False  # the view starts again below the warning
            if st.live_error and not shown.get(f"{st.name} live"):
                print(f"\nns1002: warning: {st.name}: live decoding stopped ({st.live_error}); "
                      f"still recording its bytes", file=sys.stderr)
                shown[f"{st.name} live"] = True
                drawn[0] = False

    rec = Recorder(spec, args.output, overwrite=args.force, on_status=show, navigator=nav,
                   low_latency=args.low_latency)

    def stop(signum, _frame):
        # Ctrl-C (the README's way to stop) ends the recording as SIGTERM does: the same
        # summary, exit 0; a second Ctrl-C interrupts at once
        rec.stop()
        if signum == signal.SIGINT:
            signal.signal(signal.SIGINT, signal.default_int_handler)

    signal.signal(signal.SIGTERM, stop)
    previous_int = signal.signal(signal.SIGINT, stop)
    duration = args.duration
    if args.calibration and duration is None:
        duration = 60.0
    try:
        report = rec.record(duration)
    except KeyboardInterrupt:
        rec.stop()
        raise
    finally:
        signal.signal(signal.SIGINT, previous_int)
    if tty:
        print(file=sys.stderr)
    for st in report.status.values():
        gaps = ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in st.gaps)
        print(f"{st.name} ({st.port}): {st.bytes} bytes, {st.records} records, "
              f"{st.bad_checksums} bad checksums"
              + (f", gaps {gaps}, {st.reconnects} reconnects" if st.gaps else ""))
    print(f"{report.path}: recorded {report.duration_s:.1f} s")
    if nav is not None:
        _live_summary(nav, rec.navigator_error)
    if args.calibration:
        _calibrate(spec, report.path)
    return 0


def _navigator(spec, args):
    """The live runner for ``record --live`` / ``live``, with the CLI's overrides."""
    from ns1002_core.live.livenav import LiveNavigator, live_options

    calibration = {}
    if args.use_calibration:
        from ns1002_core.session import Session
        from ns1002_core.sim.evaluate import find_results

        # a recording's calibrations are in the results file `record --calibration` wrote
        with Session.open(find_results(args.use_calibration)) as s:
            names = s.calibrations()
            missing = [n for n in spec.calibration if n not in names]
            if missing:
                raise UsageError(f"{args.use_calibration}: holds no calibration "
                                 f"{', '.join(missing)} (it has {', '.join(names) or 'none'}); "
                                 f"record one with `ns1002 record SPEC --calibration`")
            calibration = {n: s.read_calibration(n) for n in spec.calibration}
    options = live_options(spec, boundaries=args.boundaries and str(Path(args.boundaries)
                                                                     .resolve()))

    def alert(ev):
        print(f"\nalert: {ev.describe()}", file=sys.stderr, flush=True)

    return LiveNavigator(spec, calibration=calibration, options=options, on_event=alert)


def _live_summary(nav, error: str) -> None:
    lat = nav.latency()
    pos = nav.positions()
    print(f"live: {len(pos['t_s'])} positions of {nav.output}, {nav.distance_m:.1f} m, latency "
          f"p50 {lat['p50_s'] * 1e3:.2f} ms p99 {lat['p99_s'] * 1e3:.2f} ms "
          f"(max {lat['max_s'] * 1e3:.2f} ms, {lat['n']} updates)")
    for ev in nav.events:
        print(f"alert: {ev.describe()}")
    if error:
        print(f"live: stopped early: {error}")


def cmd_live(args) -> int:
    args.live = True
    args.calibration = False
    return cmd_record(args)


def _calibrate(spec, path: Path) -> None:
    import attrs

    from ns1002_core.pipeline import run

    if not spec.calibration:
        raise UsageError(f"{spec.path}: --calibration needs [calibration.*] entries")
    only = attrs.evolve(spec, sources={}, filters={}, presenters={}, order=())
    result = run(only, path, progress=False)
    for name, cal in result.calibration.items():
        values = ", ".join(f"{k}={_short(v)} {u}" for k, (v, u) in cal.values.items()
                           if _is_small(v))
        print(f"calibration {name}: {values}")


def _is_small(v) -> bool:
    import numpy as np

    return np.size(v) <= 3


def _short(v) -> str:
    import numpy as np

    a = np.atleast_1d(np.asarray(v, dtype=float))
    return "[" + ", ".join(f"{x:.6g}" for x in a) + "]" if a.size > 1 else f"{a[0]:.6g}"


def _live_arguments(q) -> None:
    q.add_argument("--low-latency", action="store_true",
                   help="keep the cores out of deep idle while recording (Linux PM QoS, "
                   "root; costs power): the live positions' latency on a machine of its own")
    q.add_argument("--use-calibration", metavar="SESSION",
                   help="live: take the spec's calibrations from SESSION (recorded with "
                   "--calibration) instead of the standstill at the start")
    q.add_argument("--boundaries", metavar="GEOJSON",
                   help="live: polygons to watch (overrides [live] boundaries)")


def add_commands(sub) -> None:
    q = sub.add_parser("record", help="record from the spec's serial instruments")
    q.add_argument("spec")
    q.add_argument("-o", "--output", required=True, help="session file to create")
    q.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    q.add_argument("--calibration", action="store_true",
                   help="static calibration: record 60 s (or --duration) and compute it")
    q.add_argument("--force", action="store_true", help="overwrite an existing session")
    _live_arguments(q)
    q.add_argument("--live", action="store_true",
                   help="also compute positions live (as `ns1002 live`)")
    q.set_defaults(func=cmd_record)

    q = sub.add_parser("live", help="record and compute positions live, with boundary alerts")
    q.add_argument("spec")
    q.add_argument("-o", "--output", required=True, help="session file to create")
    q.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    q.add_argument("--force", action="store_true", help="overwrite an existing session")
    _live_arguments(q)
    q.set_defaults(func=cmd_live)

    q = sub.add_parser("emulate", help="emulated instruments on pseudo-terminals")
    q.add_argument("source", help="a scenario file, a built-in scenario name or a session .h5")
    q.add_argument("--instruments", help="comma-separated instrument or plugin names")
    q.add_argument("--speed", type=float, default=1.0, help="time factor (2 = twice as fast)")
    q.add_argument("--seed", type=int, default=1)
    q.add_argument("--duration", type=float, help="stop after S seconds")
    q.add_argument("--silence", action="append", metavar="NAME=START+LENGTH",
                   help="the instrument falls silent (a pulled cable) for LENGTH s from "
                   "START s of the emulation; repeatable")
    q.set_defaults(func=cmd_emulate)


@hookimpl
def ns1002_spec_sections() -> dict[str, type]:
    from ns1002_core.live.livenav import LiveSection

    return {"live": LiveSection}


@hookimpl
def ns1002_add_commands(subparsers) -> None:
    """This room's commands, added through the project's own CLI hook (registered in
    pyproject.toml's ``ns1002.hooks`` entry points, as a third party's would be)."""
    add_commands(subparsers)
