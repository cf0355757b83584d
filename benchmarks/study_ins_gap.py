"""The INS across an IMU gap: the route of tests/filters/test_ins.py (20 s standstill, 15 m
at 1 m/s, a turn on the spot, 6 m, 3 m reversing) with the inertial records of a time window
removed (a dropout), processed by the `ins` filter; prints, for the filtered and the smoothed
track, the horizontal error and its reported 1-sigma (sqrt of the trace) just after the gap,
the largest squared Mahalanobis distance over the 10 s after it (3-sigma ellipse: 9), the max
error over the run and the odometer updates the gate rejected.

    python benchmarks/study_ins_gap.py [--cut 24 27] [--numpy] [--set gap_yaw_rate_sigma_radps=0.05]
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
from pathlib import Path

import attrs
import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cut", type=float, nargs=2, default=(24.0, 27.0))
    ap.add_argument("--numpy", action="store_true", help="the numpy reference loop")
    ap.add_argument("--set", nargs="*", default=[], help="ins options, name=value")
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' route
    from ns1002_plugins.filters.ins import Ins
    from tests.filters.test_ins import _errors
    from tests.filters.test_ins_gap import imu_gap_context

    a, b = args.cut
    options, cut_ctx, truth, t_after = imu_gap_context(
        Path(tempfile.mkdtemp(prefix="ins_gap_")), (a, b))
    options = attrs.evolve(options, **{k: float(v) for k, v in
                                       (s.split("=") for s in args.set)})
    fused = Ins(options).fuse(cut_ctx, compiled=not args.numpy)
    print(f"IMU records cut from {a} to {b} s; first sample after the gap {t_after:.3f} s")
    for name, track in (("filtered", fused.filtered), ("smoothed", fused.smoothed)):
        err, d2 = _errors(track, truth)
        i = int(np.searchsorted(track.t_s, t_after))
        sigma = np.sqrt(np.trace(track.cov_enu_m2[:, :2, :2], axis1=1, axis2=2))
        after = (track.t_s >= t_after) & (track.t_s <= t_after + 10.0)
        print(f"{name:9} before the gap {err[i - 1]:.3f} m (sigma {sigma[i - 1]:.3f}), after "
              f"{err[i]:.3f} m (sigma {sigma[i]:.3f}); max d^2 over the next 10 s "
              f"{d2[after].max():.1f}; max error of the run {err.max():.3f} m")
    print("odometer updates accepted, rejected:", fused.extras["counts_odometer"][0][:2].tolist())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
