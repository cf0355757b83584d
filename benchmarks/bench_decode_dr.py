"""Decode + sync + DR-IMU of a long session as ``ns1002 run`` does them: samples per second.

    python benchmarks/bench_decode_dr.py [--hours 6] [--session SESSION.h5]

Simulates the shuttle route of ``bench_method3.py`` (IMU400CC at 134 Hz, compass, GPS,
odometer, inclinometer) for ``--hours``, then, with ``examples/improved.toml``, does what
``ns1002 run`` does for DR-IMU: opens the session read-only, reads the raw bytes of every
instrument DR-IMU reads (imu, inclinometer, compass), decodes them and puts them on the
session clock (:func:`ns1002_core.pipeline.decode_raw`: the clock fit included), and runs
the ``dr_imu`` source (exact attitude update on every packet). The calibrations it needs are
made between the two, untimed (they are not these steps; printed apart). Warm: one short
session first (numba and the imports loaded), then ``--repeat`` runs in this process. Prints
the CPU seconds of each step (the fastest run's) and the IMU samples per CPU second of the
whole (issue 16's target: >= 1.5 M samples/s on 6 h).
The HDF5 writes of a run (results) are not in it. ``--session`` times an existing session
(e.g. one ``bench_memory.py --keep DIR`` simulated; its ``deviation.h5`` beside it) instead of
simulating one (a 6 h session takes minutes to simulate on a loaded machine).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from importlib import resources  # noqa: E402
from pathlib import Path  # noqa: E402

import attrs  # noqa: E402
from bench_method3 import scenario_text  # noqa: E402

from ns1002_core.interfaces import StreamInput  # noqa: E402
from ns1002_core.pipeline import (  # noqa: E402
    RunResult,
    _calibrate_all,
    decode_raw,
    project_geodetic,
    site_latitude,
    site_of,
    step_context,
)
from ns1002_core.session import Session  # noqa: E402
from ns1002_core.sim import simulate_builtin  # noqa: E402
from ns1002_core.sim.record import simulate  # noqa: E402
from ns1002_core.sim.scenario import parse_scenario  # noqa: E402
from ns1002_core.spec import load_spec  # noqa: E402

INSTRUMENTS = ("imu", "inclinometer", "compass")  # what dr_imu reads in improved.toml


class _NoBar:
    def update(self) -> None:
        pass

    def write_calibration(self, name, cal) -> None:  # the run's results file: not timed
        pass


def decode(spec, session_path: Path, result: RunResult) -> None:
    """Read and decode the instruments DR-IMU needs, as pipeline._decode_all does."""
    with Session.open(session_path) as session:  # read-only
        reconnects = session.reconnects()
        for name in INSTRUMENTS:
            entry = spec.instruments[name]
            data, chunk_t, chunk_end, raw_attrs = session.raw(name, lazy=True)  # as `run`
            inst = entry.create()
            streams, _, _ = decode_raw(inst, data, chunk_t, chunk_end, raw_attrs,
                                       entry.serial.baudrate,
                                       reconnects_s=reconnects.get(name), name=name)
            for sspec in inst.streams:
                if sspec.name in streams:
                    ref = f"{name}.{sspec.name}"
                    result.streams[ref] = StreamInput(ref, sspec, streams[sspec.name],
                                                      entry.mounting_of(sspec.name),
                                                      entry.plugin, dict(sspec.attrs))
    project_geodetic(result.streams, spec.site)


def once(spec_path: Path, session_path: Path) -> tuple[int, float, float, float]:
    spec = load_spec(spec_path, session=session_path)
    with Session.open(session_path) as s:
        spec = attrs.evolve(spec, site=site_latitude(site_of(s)))
    result = RunResult(spec, session_path)
    c0 = time.process_time()
    decode(spec, session_path, result)
    c_decode = time.process_time() - c0
    c0 = time.process_time()
    _calibrate_all(spec, result, _NoBar(), _NoBar())
    c_cal = time.process_time() - c0
    entry = spec.sources["dr_imu"]
    ctx = step_context(spec, entry, result)
    c0 = time.process_time()
    entry.create().compute(ctx)
    c_dr = time.process_time() - c0
    return len(result.streams["imu.inertial"].records["t_s"]), c_decode, c_cal, c_dr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=6.0)
    ap.add_argument("--repeat", type=int, default=3, help="runs; the fastest is printed")
    ap.add_argument("--session", type=Path, help="an existing session to time (deviation.h5 "
                    "beside it) instead of simulating --hours")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.session.resolve().parent if args.session else Path(tmp)
        spec_path = Path(tmp) / "improved.toml"
        text = resources.files("ns1002_core").joinpath("examples/improved.toml").read_text()
        # the compass calibration's session is looked for beside the spec, then the session
        spec_path.write_text(text.split("[presenters.")[0])
        if not (folder / "deviation.h5").exists():
            simulate_builtin("DeviationSwing", None, folder / "deviation.h5")
        warm = Path(tmp) / "warm.h5"
        simulate(parse_scenario(scenario_text(0.05), "warm.toml"), warm, seed=1)
        if args.session is None:
            once(spec_path, warm)
        session = args.session or folder / "long.h5"
        if args.session is None:
            simulate(parse_scenario(scenario_text(args.hours), "long.toml"), session, seed=1)
        else:
            (Path(tmp) / "deviation.h5").symlink_to(folder / "deviation.h5")
            once(spec_path, warm)
        runs = [once(spec_path, session) for _ in range(args.repeat)]
    n = runs[0][0]
    c_decode, c_cal, c_dr = (min(r[i] for r in runs) for i in (1, 2, 3))
    total = min(r[1] + r[3] for r in runs)
    what = args.session.name if args.session else f"{args.hours:g} h"
    print(f"decode + sync + DR-IMU, examples/improved.toml, {what}: {n:,} IMU samples, "
          "CPU seconds on one core")
    print(f"  read raw bytes + decode + clock sync (imu, inclinometer, compass): {c_decode:6.2f} s")
    print(f"  DR-IMU (exact attitude, every packet):                              {c_dr:6.2f} s")
    print(f"  total {total:.2f} s = {n / total / 1e6:.2f} M samples/s  (target >= 1.5; fastest of "
          f"{len(runs)} runs, each: " + ", ".join(f"{r[1] + r[3]:.2f} s" for r in runs) + ")")
    print(f"  (calibrations between them, not counted: {c_cal:.2f} s; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
