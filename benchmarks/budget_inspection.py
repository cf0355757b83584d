"""Error budget of the TVInspection run: which error source limits the smoothed INS track.

Each case simulates TVInspection with the same seed and one group of the simulator's sensor
errors switched off (the same random draws, so the cases are paired), processes it with
examples/inspection.toml (filters only, as benchmarks/study_ins.py does: start and end
manhole, and ``start_only``) and prints the max horizontal error of the smoothed track
against /truth (only here, never in processing), where it happens and how it splits into
along- and across-track, the 3-sigma coverage and the mean NEES.

    python benchmarks/budget_inspection.py --seeds 1 2 3 [--cases all no_odometer ...]
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

# case -> (instrument -> its `errors` overrides, extra scenario text replacements)
_ODO_ALL = {"scale_sigma": 0.0, "slip_sigma_m": 0.0, "stretch": 0.0}
CASES: dict[str, dict] = {
    "all": {},
    "no_odometer_scale": {"odometer": {"scale_sigma": 0.0}},
    "no_odometer_slip_stretch": {"odometer": {"slip_sigma_m": 0.0, "stretch": 0.0}},
    "no_odometer_errors": {"odometer": _ODO_ALL},
    "no_magnetic": {"magnetic": False},
    "no_compass_noise": {"compass": {"noise_sigma_deg": [0.01] * 8, "lag_tau_s": 0.0}},
    "no_accel_scale": {"imu": {"accel_scale_sigma": 0.0}},
    "no_gyro_scale": {"imu": {"gyro_scale_sigma": 0.0}},
    "no_misalignment": {"imu": {"misalignment_sigma_deg": 0.0}},
    "no_gyro_drift": {"imu": {"gyro_instability_dps": 1e-7, "gyro_temp_coeff_dps_per_C": 0.0}},
    "no_accel_drift": {"imu": {"accel_instability_mps2": 1e-9,
                               "accel_temp_coeff_mps2_per_C": 0.0}},
    "no_vibration": {"imu": {"vibration_accel_mps2": 0.0, "vibration_gyro_dps": 0.0}},
    "no_survey_error": {"site": {"survey_sigma_m": 0.0, "survey_sigma_u_m": 0.0}},
}
# the filter's floor: every error above off at once (the IMU's white noise stays: the
# noise model the filter is built on)
CASES["no_sensor_errors"] = {
    "imu": {k: v for c in ("no_accel_scale", "no_gyro_scale", "no_misalignment", "no_gyro_drift",
                           "no_accel_drift", "no_vibration") for k, v in CASES[c]["imu"].items()},
    "odometer": _ODO_ALL, "compass": CASES["no_compass_noise"]["compass"], "magnetic": False,
    "site": CASES["no_survey_error"]["site"]}
PLUGIN = {"imu": "imu400cc", "compass": "azimuth1000", "odometer": "odometer"}


def _inline(d: dict) -> str:
    from study_ins import _toml_value

    return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in d.items()) + "}"


def scenario_text(case: dict) -> str:
    from ns1002_core.sim.builtin import builtin_texts

    text = builtin_texts()["TVInspection"]
    for inst, plugin in PLUGIN.items():
        if inst in case:
            line = f'plugin = "{plugin}"\n'
            text = text.replace(line, line + f"errors = {_inline(case[inst])}\n", 1)
    if case.get("magnetic") is False:
        text = text.replace("manhole_rings = true", "manhole_rings = false").replace(
            "joints = true", "joints = false").replace(
            "cast_iron_from_m = 80.0\ncast_iron_to_m = 88.0\n", "")
    if "site" in case:
        site = "".join(f"{k} = {v}\n" for k, v in case["site"].items())
        text = text.replace("[site]\n", "[site]\n" + site, 1)
    return text


def errors_along_across(track, truth):
    """Horizontal error (n, 2) of the track split along and across the true direction of
    travel, and the epochs' true travelled distance."""
    t = track.t_s
    ref = np.stack([np.interp(t, truth.t_s, truth.enu_m[:, i]) for i in range(2)], 1)
    e = track.enu_m[:, :2] - ref
    d = np.stack([np.gradient(truth.enu_m[:, i], truth.t_s) for i in range(2)], 1)
    dv = np.stack([np.interp(t, truth.t_s, d[:, i]) for i in range(2)], 1)
    # direction of the pipe: the velocity where moving, else carried from the last move
    norm = np.hypot(dv[:, 0], dv[:, 1])
    u = np.full_like(dv, np.nan)
    u[norm > 0.02] = (dv[norm > 0.02] / norm[norm > 0.02, None])
    for i in range(1, len(u)):
        if not np.isfinite(u[i, 0]):
            u[i] = u[i - 1]
    u[~np.isfinite(u[:, 0])] = (1.0, 0.0)
    along = np.abs(e[:, 0] * u[:, 0] + e[:, 1] * u[:, 1])
    across = np.abs(-e[:, 0] * u[:, 1] + e[:, 1] * u[:, 0])
    return np.hypot(e[:, 0], e[:, 1]), along, across, np.interp(t, truth.t_s, truth.distance_m)


def one_case(name: str, seed: int, folder: Path) -> list[dict]:
    from study_ins import operator_session, study_spec

    from ns1002_core.pipeline import run
    from ns1002_core.session import Session
    from ns1002_core.sim.evaluate import Truth, evaluate_track
    from ns1002_core.sim.record import simulate
    from ns1002_core.sim.scenario import parse_scenario

    session = folder / f"tv-{name}.h5"
    simulate(parse_scenario(scenario_text(CASES[name])), session, seed=seed, overwrite=True)
    operator_session(session, end_manhole=True)
    spec = study_spec(ROOT / "examples" / "inspection.toml", folder, ablations=False)
    result = run(spec, session, out_dir=folder / f"out-{name}", progress=False)
    with Session.open(session) as s:
        truth = Truth.from_session(s)
    rows = []
    for fname, fused in result.fused.items():
        track = fused.smoothed
        m = evaluate_track(track, truth, name=fname, kind="smoothed")
        err, along, across, dist = errors_along_across(track, truth)
        k = int(np.nanargmax(err))
        rows.append(dict(case=name, seed=seed, filter=fname, max_m=m.max_error_m,
                         inside=m.inside_3sigma_fraction, nees=m.mean_nees,
                         at_t=float(track.t_s[k]), at_dist=float(dist[k]),
                         max_along=float(np.nanmax(along)), max_across=float(np.nanmax(across))))
    session.unlink()
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    from ns1002_core.sim import simulate_builtin

    rows = []
    print(f"{'case':<26} {'seed':>4} {'filter':<10} {'max m':>6} {'along':>6} {'across':>6} "
          f"{'at t s':>7} {'at dist':>7} {'in3sig':>6} {'NEES':>5}", flush=True)
    for seed in args.seeds:
        folder = Path(tempfile.mkdtemp(prefix=f"budget{seed}_"))
        simulate_builtin("DeviationSwing", seed, folder / "deviation.h5")
        for name in args.cases:
            for r in one_case(name, seed, folder):
                rows.append(r)
                print(f"{r['case']:<26} {seed:>4} {r['filter']:<10} {r['max_m']:6.3f} "
                      f"{r['max_along']:6.3f} {r['max_across']:6.3f} {r['at_t']:7.0f} "
                      f"{r['at_dist']:7.1f} {r['inside']:6.3f} {r['nees']:5.2f}", flush=True)
    print("\nmedian over seeds of the max horizontal error (m), filter ins / start_only")
    for name in args.cases:
        cells = [np.median([r["max_m"] for r in rows if r["case"] == name and
                            r["filter"] == f]) for f in ("ins", "start_only")]
        print(f"{name:<26} {cells[0]:6.3f} {cells[1]:6.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
