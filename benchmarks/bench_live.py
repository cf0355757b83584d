"""Live latency: last byte of a packet received -> updated position, over many runs on ptys.

    python benchmarks/bench_live.py [--pipeline original seed_sensors] [--runs 10]
                                    [--duration 30] [--realtime]
    python benchmarks/bench_live.py --replay [--pipeline seed_sensors] [--runs 3] [--profile]

For each example pipeline that runs live (``examples/original.toml``: DR-IMU first order on
every third packet, DR-AK from GPS distances, Kalman; ``examples/seed_sensors.toml``: the
error-state INS ``ins``; ``bench``: this script's own original-like chain with a standstill
calibrated live), as a user meets it: a calibration session (60 s standstill) is simulated
for the calibrations over a fixed window longer than the run's standstill (the GPS noise
of seed_sensors, 5-55 s), handed over as ``ns1002 live --use-calibration`` does (the IMU
biases come from the run's own standstill, live; the compass from its deviation session),
then a run session (12 s standstill,
40 m with a turn at 1 m/s) is served by the IMU400CC, Azimuth 1000, GPS 500 and odometer
emulators on pseudo-terminals at speed 1 (bytes paced at each device's baud rate) in a
separate process (real devices are outside the recorder's), and recorded ``--runs`` times
with the live navigator (the example's text with the emulators' ports, a [site] and a
boundary polygon on the route; sources without a live form, the RTK reference, are left
out by the navigator). Prints each run's p50/p99/max
(host time when the position is updated minus the reception time of the chunk holding the
packet's last byte), then over the runs: the median p99 with its range and the p99 of all
updates pooled (target p99 < 2 ms), with the machine's load average (other users' jobs
delay any thread). Per run also the recorder's stages (ns1002_core/live/stages.py) for the
chunks that updated a position: wait (stamped, not yet processed), decode, process, total,
p50/p99; and the writer's flushes, the status line and the gc passes, with how many of the
slowest 1 % of updates each overlapped. Last, the last run's records replayed without
ptys or threads, one record per call: back to back (the processing alone, hot caches) and
paced at their reception times (the thread sleeping between records as the recorder's
does): the second is what the processing costs on this machine with nothing of the
recorder around it.

``--replay``: no emulators and no recorder, the processing alone, cheaply (about a minute a
run, under load too): the simulated run session itself (its records stamped with the
reception times a recorder would have given them) replayed through the live navigator one
record per call as above, ``--runs`` times back to back and paced, in one process, with
the slowest updates' times and epochs; ``--profile`` adds a cProfile of one back-to-back
replay (the functions by their own time).

The figures of docs/live.md (Latency): ``nice -n -10 python benchmarks/bench_live.py``
(10 runs of each pipeline, about 13 minutes) and the same with ``--realtime``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

import numpy as np

from ns1002_core.live.livenav import LiveNavigator, live_options, percentiles
from ns1002_core.live.record import Recorder, hold_wakeup_latency
from ns1002_core.pipeline import RunResult, _calibrate_all, decode_bytes, decode_raw
from ns1002_core.session import Session
from ns1002_core.sim import simulate_builtin
from ns1002_core.sim.record import simulate
from ns1002_core.sim.scenario import parse_scenario
from ns1002_core.spec import load_spec

E0, N0 = 559000.0, 6319500.0

SCENARIO = f"""
name = "BenchLive"
seed = 3
route = [{{go = 20.0, speed_mps = 1.0}}, {{turn = 90.0, rate_dps = 18.0}},
         {{go = 20.0, speed_mps = 1.0}}]
[site]
crs = "EPSG:25832"
start_e_m = {E0}
start_n_m = {N0}
start_heading_deg = 90.0
[motion]
static_s = {{static}}
end_s = 1.0
[instruments.imu]
plugin = "imu400cc"
[instruments.compass]
plugin = "azimuth1000"
[instruments.gps]
plugin = "gps500"
[instruments.odometer]
plugin = "odometer"
options = {{format = "line", counts_per_m = 100.0}}
"""

SITE = f"""
[site]
crs = "EPSG:25832"
start_e_m = {E0}
start_n_m = {N0}
start_u_m = 5.0
latitude_deg = 57.015
height_m = 45.0
start_heading_deg = 90.0
"""

BENCH_PIPELINE = """
[calibration.imu_bias]
plugin = "imu_static"
inputs = ["imu.inertial"]
options = { min_duration_s = 2.0 }
[sources.dr_imu]
plugin = "dr_imu"
inputs = ["imu.inertial"]
calibration = ["imu_bias"]
options = { attitude_update = "first_order", decimate = 3 }
[sources.dr_ak]
plugin = "dr_ak"
inputs = ["compass.heading", "gps.grid"]
calibration = ["imu_bias"]
[filters.kalman]
plugin = "kalman"
inputs = ["dr_imu", "dr_ak"]
"""

LIVE = """
[live]
boundaries = "parcel.geojson"
standstill_s = 11.5
"""

INSTRUMENTS = {"imu": "imu400cc", "compass": "azimuth1000", "gps": "gps500",
               "odometer": "odometer"}


LOW_LATENCY = False  # --low-latency: the recorder holds the PM QoS request
EMULATOR_CPUS: set[int] = set()  # --pin: the cores the emulators run on


def spec_text(pipeline: str, ports: dict[str, str]) -> str:
    """The pipeline's spec with the emulators' ports, every instrument recorded."""
    if pipeline == "bench":
        text = "version = 1\n[session]\nname = \"bench\"\n" + BENCH_PIPELINE
    else:
        text = resources.files("ns1002_core").joinpath(f"examples/{pipeline}.toml").read_text()
        text = text.split("[presenters.")[0]
    for name in list(INSTRUMENTS):
        text, n = re.subn(rf'(\[instruments\.{name}\][^\[]*?port = )"[^"]*"',
                          rf'\g<1>"{ports[name]}"', text)
        if not n:  # an instrument the pipeline does not read is recorded all the same
            text += (f'\n[instruments.{name}]\nplugin = "{INSTRUMENTS[name]}"\n'
                     f'port = "{ports[name]}"\n')
            if name == "odometer":
                text += 'options = { format = "line", counts_per_m = 100.0 }\n'
    has_site = re.search(r"^\[site\]", text, re.MULTILINE)
    return text + ("" if has_site else SITE) + LIVE


def calibrations(spec, session: Path) -> dict:
    """What ``ns1002 record --calibration`` stores: every calibration of the spec made from
    a standstill session (and, for the compass, its own deviation session)."""
    result = RunResult(spec, session)
    with Session.open(session) as s:
        for name, entry in spec.instruments.items():
            if name not in s.raw_instruments():
                continue
            inst = entry.create()
            streams, _, _ = decode_raw(inst, *s.raw(name), entry.serial.baudrate, name=name)
            for sspec in inst.streams:
                if sspec.name in streams:
                    from ns1002_core.interfaces import StreamInput

                    ref = f"{name}.{sspec.name}"
                    result.streams[ref] = StreamInput(ref, sspec, streams[sspec.name],
                                                      entry.mounting_of(sspec.name),
                                                      entry.plugin, dict(sspec.attrs))
    from ns1002_core.pipeline import project_geodetic

    project_geodetic(result.streams, spec.site)

    class _Discard:  # neither a progress bar nor a results file is wanted here
        def update(self) -> None:
            pass

        def write_calibration(self, name, cal) -> None:
            pass

    _calibrate_all(spec, result, _Discard(), _Discard())
    return result.calibration


def record_once(pipeline: str, folder: Path, sim: Path, cal_session: Path,
                duration_s: float):
    # `ns1002 emulate` as a user runs it: its own process, its own GIL
    exe = shutil.which("ns1002", path=str(Path(sys.executable).parent))
    cmd = [exe] if exe else [sys.executable, "-c", "from ns1002_core.cli import main; "
                             "raise SystemExit(main())"]
    pin = (lambda: os.sched_setaffinity(0, EMULATOR_CPUS)) if EMULATOR_CPUS else None
    proc = subprocess.Popen([*cmd, "emulate", str(sim)], stdout=subprocess.PIPE, text=True,
                            preexec_fn=pin)
    try:
        lines = []
        while not lines or not lines[-1].startswith("#"):
            lines.append(proc.stdout.readline())
        ports = dict(re.findall(r'\[instruments\.(\w+)\]\nport = "([^"]+)"', "".join(lines)))
        path = folder / f"{pipeline}.toml"
        path.write_text(spec_text(pipeline, ports))
        spec = load_spec(path)
        # a calibration over a fixed window longer than the run's 12 s standstill (the
        # GPS noise over 5-55 s) comes from the calibration session (`--use-calibration`);
        # the IMU biases from this run's standstill, live; the compass from its session
        windowed = [n for n, e in spec.calibration.items() if e.window_s is not None]
        cal = ({n: c for n, c in calibrations(spec, cal_session).items() if n in windowed}
               if windowed else None)
        nav = LiveNavigator(spec, calibration=cal, options=live_options(spec))
        rec = folder / "rec.h5"
        cpu0 = time.process_time()
        recorder = Recorder(spec, rec, navigator=nav, overwrite=True, low_latency=LOW_LATENCY)
        recorder.record(duration_s)
        cpu = time.process_time() - cpu0
    finally:
        proc.terminate()
        proc.wait()
    return spec, nav, cal, cpu, recorder


def replay(spec, rec: Path, cal, paced: bool = False, slowest: list | None = None,
           cpu: list | None = None) -> dict:
    """The processing alone: the recorded records replayed without ptys, one at a time,
    back to back or (``paced``) each at its reception time, the thread sleeping between
    them as the recorder's does (its caches then go cold, as they do while recording on a
    loaded machine). ``slowest``: filled with (cost s, reception time s, epochs) of the
    five slowest updates; ``cpu``: with the percentiles of the updates' thread CPU time
    (the wall time less the time the thread waited for a core behind other jobs)."""
    items = records(spec, rec)
    nav = LiveNavigator(spec, calibration=cal, options=live_options(spec))
    cost, where, used = [], [], []
    t0 = time.monotonic() - items[0][0] if items else 0.0
    for t, name, sname, recs in items:
        if paced and (wait := t0 + t - time.monotonic()) > 0:
            time.sleep(wait)
        a, c = time.perf_counter(), time.thread_time()
        out = nav.feed(name, {sname: recs}, t)
        if out is not None:
            cost.append(time.perf_counter() - a)
            used.append(time.thread_time() - c)
            where.append((t, len(out)))
    if slowest is not None:
        slowest[:] = [(cost[k], *where[k]) for k in np.argsort(cost)[::-1][:5]]
    if cpu is not None:
        cpu[:] = [percentiles(np.array(used))]
    return percentiles(np.array(cost))


def records(spec, rec: Path) -> list[tuple[float, str, str, dict]]:
    """A session's records one by one, (reception time, instrument, stream, columns), in
    the order of reception."""
    items = []
    with Session.open(rec) as s:
        for name in s.raw_instruments():
            data, t, end, _ = s.raw(name)
            entry = spec.instruments[name]
            streams, _, _ = decode_bytes(entry.create(), data, t, end,
                                         baudrate=entry.serial.baudrate)
            for sname, r in streams.items():
                for k in range(len(r["t_s"])):
                    items.append((float(r["t_rx_s"][k]), name, sname,
                                  {c: v[k:k + 1] for c, v in r.items()}))
    items.sort(key=lambda x: x[0])
    return items


def stages(recorder: Recorder) -> str:
    """Per stage of the chunks that updated positions (live/stages.py): p50/p99 in ms, and
    what the slowest 1 % overlapped (the writer's flushes, the status line, gc passes)."""
    if not hasattr(recorder, "chunk_times"):  # a recorder from before live/stages.py
        return "    stages: not timed by this recorder"
    rows = np.concatenate([c.table() for c in recorder.chunk_times.values()])
    rows = rows[rows[:, 4] > 0]
    if not len(rows):
        return "    stages: no updates"
    stamp, start, decoded, done = rows[:, :4].T
    parts = []
    for name, d in (("wait", start - stamp), ("decode", decoded - start),
                    ("process", done - decoded), ("total", done - stamp)):
        p50, p99 = np.percentile(d, [50, 99]) * 1e3
        parts.append(f"{name} {p50:.2f}/{p99:.2f}")
    total = done - stamp
    slow = total >= np.percentile(total, 99)
    over = []
    for kind, items in sorted(recorder.pauses.items.items()):
        iv = np.array(items).reshape(-1, 2)
        hit = sum(bool(np.any((iv[:, 0] < e) & (iv[:, 0] + iv[:, 1] > a)))
                  for a, e in zip(stamp[slow], done[slow], strict=True))
        over.append(f"{kind} {len(iv)}x p50 {np.median(iv[:, 1]) * 1e3:.2f} max "
                    f"{iv[:, 1].max() * 1e3:.2f} ms, overlaps {hit}/{int(slow.sum())} slowest")
    return ("    stages p50/p99 ms: " + ", ".join(parts) + "\n    pauses: "
            + "; ".join(over))


def ms(d: dict) -> str:
    return (f"p50 {d['p50_s'] * 1e3:.3f} ms, p99 {d['p99_s'] * 1e3:.3f} ms, "
            f"max {d['max_s'] * 1e3:.3f} ms over {d['n']} updates")


def bench(pipeline: str, runs: int, duration_s: float, folder: Path) -> None:
    sim, cal_session = folder / f"run-{pipeline}.h5", folder / f"calibration-{pipeline}.h5"
    simulate(parse_scenario(SCENARIO.replace("{static}", "12.0")), sim, seed=3)
    simulate(parse_scenario(SCENARIO.replace("{static}", "60.0")), cal_session, seed=4)
    print(f"{pipeline}: {runs} runs of {duration_s:.0f} s, 4 emulated instruments on ptys")
    p99, pooled = [], []
    for k in range(runs):
        load = os.getloadavg()[0]
        spec, nav, cal, cpu, recorder = record_once(pipeline, folder, sim, cal_session, duration_s)
        lat = nav.latency()
        p99.append(lat["p99_s"])
        pooled.append(np.concatenate(nav._latency) if nav._latency else np.empty(0))
        print(f"  run {k + 1:2d}: {ms(lat)}; output {nav.output}, {nav.distance_m:.1f} m, "
              f"{len(nav.events)} boundary events, CPU {100 * cpu / duration_s:.0f} % of a "
              f"core, load {load:.1f}")
        pos = nav.positions()
        if len(pos["t_s"]) and np.isfinite(pos["latency_s"]).any():
            k = int(np.nanargmax(pos["latency_s"]))
            print(f"    the slowest update: epoch {k} of {len(pos['t_s'])} (t = "
                  f"{pos['t_s'][k]:.2f} s; the first at {pos['t_s'][0]:.2f} s)")
        print(stages(recorder))
    allp = percentiles(np.concatenate(pooled))
    q = np.array(p99) * 1e3
    if np.isnan(q).any():
        print(f"  {int(np.isnan(q).sum())} of {runs} runs gave no live position (above); left "
              "out of the p99 median")
        q = q[~np.isnan(q)] if (~np.isnan(q)).any() else np.array([np.nan])
    print(f"  {pipeline}: p99 median {np.median(q):.2f} ms (runs {q.min():.2f}-{q.max():.2f}), "
          f"all {allp['n']} updates pooled: p50 {allp['p50_s'] * 1e3:.2f} ms, p99 "
          f"{allp['p99_s'] * 1e3:.2f} ms  (target p99 < 2 ms: "
          f"{'met' if allp['p99_s'] < 0.002 else 'NOT met'})")
    print(f"  processing per update alone (replay of the last run, one record per call): "
          f"back to back {ms(replay(spec, folder / 'rec.h5', cal))}; paced at the reception "
          f"times {ms(replay(spec, folder / 'rec.h5', cal, paced=True))}")


def bench_replay(pipeline: str, runs: int, folder: Path, profile: bool) -> None:
    """``--replay``: the simulated run session itself through the live navigator, ``runs``
    times back to back and paced, no emulators and no recorder."""
    sim, cal_session = folder / f"run-{pipeline}.h5", folder / f"calibration-{pipeline}.h5"
    simulate(parse_scenario(SCENARIO.replace("{static}", "12.0")), sim, seed=3)
    simulate(parse_scenario(SCENARIO.replace("{static}", "60.0")), cal_session, seed=4)
    path = folder / f"{pipeline}.toml"
    path.write_text(spec_text(pipeline, {name: f"/dev/null-{name}" for name in INSTRUMENTS}))
    spec = load_spec(path)
    windowed = [n for n, e in spec.calibration.items() if e.window_s is not None]
    cal = ({n: c for n, c in calibrations(spec, cal_session).items() if n in windowed}
           if windowed else None)
    print(f"{pipeline}: the simulated run session replayed {runs} times, one record per call "
          f"(load {os.getloadavg()[0]:.1f})")
    replay(spec, sim, cal)  # numba's caches and the imports loaded
    for kind, paced in (("back to back", False), ("paced", True)):
        for k in range(runs):
            slow: list = []
            cpu: list = []
            d = replay(spec, sim, cal, paced=paced, slowest=slow, cpu=cpu)
            print(f"  {kind:12s} {k + 1}: {ms(d)}; thread CPU p50 {cpu[0]['p50_s'] * 1e3:.3f}"
                  f" / p99 {cpu[0]['p99_s'] * 1e3:.3f} ms; slowest " + ", ".join(
                      f"{c * 1e3:.2f} ms (t_rx {t:.2f} s, {n} epochs)" for c, t, n in slow[:3]))
    if profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.runcall(replay, spec, sim, cal)
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pipeline", nargs="+", default=None,
                    choices=["original", "seed_sensors", "bench"],
                    help="default: original and seed_sensors (--replay: seed_sensors)")
    ap.add_argument("--runs", type=int, default=None, help="default 10 (--replay: 3)")
    ap.add_argument("--duration", type=float, default=30.0, help="seconds to record per run")
    ap.add_argument("--realtime", action="store_true",
                    help="run the recorder (and the emulators) at SCHED_FIFO priority 10, as "
                    "`chrt -f 10` would: stands for a recording machine not shared with other "
                    "jobs (needs root or CAP_SYS_NICE)")
    ap.add_argument("--low-latency", action="store_true",
                    help="the recorder's --low-latency (the cores held out of deep idle, "
                    "Linux PM QoS; root), and for --replay the same request held")
    ap.add_argument("--pin", action="store_true",
                    help="the recorder on the last core, the emulators on the others (as "
                    "`taskset` would): the emulators stand for devices outside the "
                    "recording machine, whose work would otherwise share the recorder's "
                    "core and its caches")
    ap.add_argument("--replay", action="store_true",
                    help="no emulators, no recorder: the simulated run session replayed "
                    "through the live navigator, back to back and paced (the processing "
                    "alone; default pipeline seed_sensors, 3 runs)")
    ap.add_argument("--profile", action="store_true",
                    help="with --replay: a cProfile of one back-to-back replay")
    args = ap.parse_args()
    global LOW_LATENCY, EMULATOR_CPUS
    LOW_LATENCY = args.low_latency
    if args.pin and args.realtime:
        # measured: the recorder's threads at SCHED_FIFO on one core starved one another
        # (one ran, one never did; not investigated further)
        raise SystemExit("--pin with --realtime locks up on one core; use one of them")
    if args.pin:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) < 2:
            raise SystemExit("--pin needs two cores or more")
        EMULATOR_CPUS = set(cpus[:-1])
        os.sched_setaffinity(0, {cpus[-1]})  # before any thread: they all inherit it
    _qos = hold_wakeup_latency() if args.low_latency and args.replay else None  # held to exit
    if args.realtime:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    print(f"scheduling: {'SCHED_FIFO 10' if args.realtime else 'normal'}"
          f"{', low-latency (PM QoS 0 us)' if args.low_latency else ''}"
          f"{f', recorder on CPU {sorted(os.sched_getaffinity(0))}' if args.pin else ''}"
          f"; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        simulate_builtin("DeviationSwing", None, folder / "deviation.h5")
        ring = [[E0 + 10, N0 - 30], [E0 + 40, N0 - 30], [E0 + 40, N0 + 5], [E0 + 10, N0 + 5],
                [E0 + 10, N0 - 30]]
        (folder / "parcel.geojson").write_text(json.dumps({"type": "Feature", "geometry": {
            "type": "Polygon", "coordinates": [ring]}, "properties": {"name": "parcel"}}))
        for pipeline in args.pipeline or (["seed_sensors"] if args.replay else
                                          ["original", "seed_sensors"]):
            if args.replay:
                bench_replay(pipeline, args.runs or 3, folder, args.profile)
            else:
                bench(pipeline, args.runs or 10, args.duration, folder)


if __name__ == "__main__":
    main()
