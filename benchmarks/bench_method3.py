"""Kalman method 3 in linear time: the filter's CPU time on a long session against a short one.

    python benchmarks/bench_method3.py [--hours 1 6]

Simulates a trolley shuttling along a 100 m line (stops and on-the-spot turns at each end)
for each duration, processes it with ``examples/original.toml`` (method 3: DR-IMU and DR-AK
restarted from the fused point at every DR-AK epoch, about one a second), and prints the CPU
time of the filter step alone and of the whole run. Linear time means the filter's time per
hour stays flat: the ratio of the long session's time to the short one's should be about the
ratio of their lengths (the issue's bound: within 7x for 6 h against 1 h).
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

from ns1002_core.pipeline import run  # noqa: E402
from ns1002_core.sim import simulate_builtin  # noqa: E402
from ns1002_core.sim.builtin import _GPS, _INSTRUMENTS  # noqa: E402
from ns1002_core.sim.record import simulate  # noqa: E402
from ns1002_core.sim.scenario import parse_scenario  # noqa: E402
from ns1002_plugins.filters.kalman import Kalman  # noqa: E402

LEG = ("{go = 100.0, speed_mps = 0.5}, {stop = 5.0}, {turn = 180.0, rate_dps = 18.0}, "
       "{go = 100.0, speed_mps = 0.5}, {stop = 5.0}, {turn = 180.0, rate_dps = 18.0}")
LEG_S = 440.0  # about: 2 x (200 s + ramps + 5 s + 10 s turn)


def scenario_text(hours: float) -> str:
    reps = max(1, round(hours * 3600.0 / LEG_S))
    return (f'name = "Shuttle{hours:g}h"\nseed = 1\nroute = [{", ".join([LEG] * reps)}]\n'
            '[site]\ncrs = "EPSG:25832"\nstart_e_m = 559000.0\nstart_n_m = 6319500.0\n'
            'start_heading_deg = 180.0\n' + _INSTRUMENTS.format(gps=_GPS))


def spec_without_presenters(folder: Path) -> Path:
    text = resources.files("ns1002_core").joinpath("examples/original.toml").read_text()
    path = folder / "original.toml"
    path.write_text(text.split("[presenters.")[0])
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, nargs="+", default=[1.0, 6.0])
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each session; the fastest filter step counts (another job "
                    "on the machine only ever adds time)")
    args = ap.parse_args()
    filter_cpu: list[float] = []
    original_fuse = Kalman.fuse

    def timed_fuse(self, ctx):
        c0 = time.process_time()
        try:
            return original_fuse(self, ctx)
        finally:
            filter_cpu.append(time.process_time() - c0)

    Kalman.fuse = timed_fuse
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = spec_without_presenters(folder)
        simulate_builtin("DeviationSwing", None, folder / "deviation.h5")
        # warm: numba compiled and cached before anything is timed
        sc = parse_scenario(scenario_text(0.05), "warm.toml")
        simulate(sc, folder / "warm.h5", seed=1)
        run(spec, folder / "warm.h5", out_dir=folder / "out-warm")
        rows = []
        for hours in args.hours:
            session = folder / f"s{hours:g}.h5"
            simulate(parse_scenario(scenario_text(hours), f"{hours}.toml"), session, seed=1)
            filter_cpu.clear()
            totals = []
            for _ in range(args.repeat):
                c0 = time.process_time()
                run(spec, session, out_dir=folder / f"out{hours:g}")
                totals.append(time.process_time() - c0)
            rows.append((hours, min(filter_cpu), min(totals)))
            session.unlink()
    h0, f0, _ = rows[0]
    print(f"Kalman method 3 (examples/original.toml), CPU seconds on one core, fastest of "
          f"{args.repeat}")
    print(f"{'hours':>6} {'filter s':>9} {'filter s/h':>11} {'run s':>7} {'ratio':>7} "
          f"{'length ratio':>13}")
    for hours, f, total in rows:
        print(f"{hours:6g} {f:9.2f} {f / hours:11.2f} {total:7.1f} {f / f0:7.2f} "
              f"{hours / h0:13.2f}")


if __name__ == "__main__":
    main()
