"""DR-IMU speed on one core: samples per second of the full compute() (target >= 1e6/s).

Run: ``python benchmarks/bench_dr_imu.py [hours]``. Prints the samples/s of a 6-hour,
134 Hz recording (2.9 M samples) dead-reckoned with the exact and the first-order attitude
update, including bias removal, mounting, covariance and building the Track.
"""

from __future__ import annotations

import math
import os
import sys
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")  # one core, as the target says

import numpy as np  # noqa: E402

from ns1002_core.interfaces import (  # noqa: E402
    CalibrationResult,
    Context,
    Mounting,
    Site,
    StreamInput,
)
from ns1002_core.streams import Column, StreamSpec  # noqa: E402
from ns1002_plugins.positioning.dr_imu import DrImu, Options  # noqa: E402

RATE_HZ = 134.0


def session(hours: float, rng: np.random.Generator) -> Context:
    t = np.arange(0.0, hours * 3600.0, 1 / RATE_HZ)
    n = len(t)
    gyro = rng.normal(0, 0.0076, (n, 3)) + np.array([0.0, 0.0, 0.05])
    accel = rng.normal(0, 0.019, (n, 3)) + np.array([0.0, 0.0, -9.815])
    spec = StreamSpec("inertial", "inertial", (Column("gyro_radps", "float64", shape=(3,)),
                                               Column("accel_mps2", "float64", shape=(3,))))
    imu = StreamInput("imu400cc.inertial", spec, {"t_s": t, "gyro_radps": gyro,
                                                  "accel_mps2": accel},
                      Mounting((0.0, 0.0, math.pi)), "imu400cc")
    cal = CalibrationResult({"gyro_bias_radps": (np.array([-4e-4, -4e-4, 9e-4]), "rad/s"),
                             "accel_bias_mps2": (np.array([0.0, 1.5e-3, 2e-3]), "m/s^2"),
                             "bank_rad": (0.01, "rad"), "elevation_rad": (-0.02, "rad")})
    return Context(inputs={"imu": [imu]}, calibration={"imu_static": cal},
                   site=Site(latitude_rad=math.radians(57.0), start_heading_rad=0.0))


def main() -> None:
    hours = float(sys.argv[1]) if len(sys.argv) > 1 else 6.0
    ctx = session(hours, np.random.default_rng(0))
    n = len(ctx.inputs["imu"][0].records["t_s"])
    print(f"DR-IMU benchmark: {hours:g} h at {RATE_HZ:g} Hz = {n:,} samples, one core")
    for label, opts in (("exact (quaternion)", Options()),
                        ("first_order C(I+A)", Options(attitude_update="first_order")),
                        ("exact, decimate=3", Options(decimate=3))):
        plugin = DrImu(opts)
        wall = cpu = math.inf
        for _ in range(3):
            t0, c0 = time.perf_counter(), time.process_time()
            track = plugin.compute(ctx)
            wall = min(wall, time.perf_counter() - t0)
            cpu = min(cpu, time.process_time() - c0)
        used = math.ceil(n / opts.decimate)
        print(f"  {label:20s} wall {wall:5.2f} s  cpu {cpu:5.2f} s  "
              f"{used / cpu / 1e6:5.2f} M samples/s of CPU ({len(track):,} epochs)")
    print(f"  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; on a busy machine "
          "the CPU-time figure is the fair one)")


if __name__ == "__main__":
    main()
