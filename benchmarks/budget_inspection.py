"""Error budget of the TVInspection run: which error source limits the smoothed INS track.

Each case simulates TVInspection with the same seed and one group of the simulator's sensor
errors switched off (the same random draws, so the cases are paired), processes it with
examples/inspection.toml (filters only, as benchmarks/study_ins.py does: start and end
manhole, and ``start_only``) and prints the max horizontal error of the smoothed track
against /truth (only here, never in processing), where it happens and how it splits into
along- and across-track, the 3-sigma coverage and the mean NEES, the max error and the
coverage on the main line and inside the side pipes (from the start of a pushed leg of
/truth/legs to the end of the pull back: an evaluation-only split), and the compass
readings the gate rejected (of them, where the iron turned the compass by more than 2 deg:
study_ins's scoring).

    python benchmarks/budget_inspection.py --seeds 1 2 3 [--cases all no_odometer ...]
"""

from __future__ import annotations

import argparse
import json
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
    "no_odometer_stretch": {"odometer": {"stretch": 0.0}},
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


def in_side_pipe(session: Path, t_s: np.ndarray) -> np.ndarray:
    """Scoring only: True at the times the camera is inside a side pipe, from the start of
    a pushed leg (/truth/legs) to the end of the next one (the pull back), the stop at the
    far end included."""
    import h5py

    with h5py.File(session, "r") as f:
        t0, pushed = f["truth/legs/t0_s"][()], np.asarray(f["truth/legs/pushed"][()], bool)
    ends = np.append(t0[1:], np.inf)
    idx = np.flatnonzero(pushed)
    t_s = np.asarray(t_s, float)
    mask = np.zeros(len(t_s), bool)
    for a, b in zip(idx[0::2], idx[1::2], strict=False):
        mask |= (t_s >= t0[a]) & (t_s < ends[b])
    return mask


def one_case(name: str, seed: int, folder: Path) -> list[dict]:
    from study_ins import _disturbed, operator_session, study_spec

    from ns1002_core.nav.metrics import inside_3sigma_fraction, nees_2d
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
    disturbed = _disturbed(session)
    rows = []
    for fname, fused in result.fused.items():
        track = fused.smoothed
        m = evaluate_track(track, truth, name=fname, kind="smoothed")
        err, along, across, dist = errors_along_across(track, truth)
        k = int(np.nanargmax(err))
        side = in_side_pipe(session, track.t_s)
        ref = np.stack([np.interp(track.t_s, truth.t_s, truth.enu_m[:, i]) for i in range(2)], 1)
        d2 = nees_2d(track.enu_m[:, :2] - ref, track.cov_enu_m2[:, :2, :2])
        counts = {k[7:]: np.asarray(v[0]).tolist() for k, v in fused.extras.items()
                  if k.startswith("counts_")}
        t_rej = np.asarray(fused.extras.get("rejected_t_compass", [[]])[0], float)
        rows.append(dict(case=name, seed=seed, filter=fname, max_m=m.max_error_m,
                         inside=m.inside_3sigma_fraction, nees=m.mean_nees,
                         n=m.n_consistency, at_t=float(track.t_s[k]), at_dist=float(dist[k]),
                         max_along=float(np.nanmax(along)), max_across=float(np.nanmax(across)),
                         max_main=float(np.nanmax(err[~side])),
                         max_main_at_dist=float(dist[~side][np.nanargmax(err[~side])]),
                         max_side=float(np.nanmax(
                             err[side])) if side.any() else float("nan"),
                         inside_side=inside_3sigma_fraction(d2[side]),
                         compass=counts.get("compass"), rejected=len(t_rej),
                         rejected_disturbed=int(np.sum(disturbed(t_rej)))))
    session.unlink()
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    ap.add_argument("--json", type=Path, help="also write the rows to this file (JSON lines)")
    args = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    from ns1002_core.sim import simulate_builtin

    rows = []
    print(f"{'case':<26} {'seed':>4} {'filter':<10} {'max m':>6} {'along':>6} {'across':>6} "
          f"{'at t s':>7} {'at dist':>7} {'in3sig':>6} {'NEES':>5} {'main':>6} {'side':>6} "
          f"{'in3side':>7} {'rej(dist)':>9}", flush=True)
    for seed in args.seeds:
        folder = Path(tempfile.mkdtemp(prefix=f"budget{seed}_"))
        simulate_builtin("DeviationSwing", seed, folder / "deviation.h5")
        for name in args.cases:
            for r in one_case(name, seed, folder):
                rows.append(r)
                if args.json:
                    with args.json.open("a") as fh:
                        fh.write(json.dumps(r) + "\n")
                print(f"{r['case']:<26} {seed:>4} {r['filter']:<10} {r['max_m']:6.3f} "
                      f"{r['max_along']:6.3f} {r['max_across']:6.3f} {r['at_t']:7.0f} "
                      f"{r['at_dist']:7.1f} {r['inside']:6.3f} {r['nees']:5.2f} "
                      f"{r['max_main']:6.3f} {r['max_side']:6.3f} {r['inside_side']:7.3f} "
                      f"{r['rejected']:>4}({r['rejected_disturbed']}) {r['compass']}",
                      flush=True)
    print("\nmedian over seeds of the max horizontal error (m), filter ins / start_only")
    for name in args.cases:
        cells = [np.median([r["max_m"] for r in rows if r["case"] == name and
                            r["filter"] == f]) for f in ("ins", "start_only")]
        print(f"{name:<26} {cells[0]:6.3f} {cells[1]:6.3f}")
    print("\npooled over seeds (epochs weighted): in 3 sigma, NEES, in 3 sigma per run "
          "min, max error worst, main line / side pipes worst, compass rejected (disturbed)")
    for name in args.cases:
        for f in ("ins", "start_only"):
            rs = [r for r in rows if r["case"] == name and r["filter"] == f]
            if not rs:
                continue
            n = np.array([r["n"] for r in rs], float)
            print(f"{name:<26} {f:<10} {np.sum(n * [r['inside'] for r in rs]) / n.sum():6.3f} "
                  f"{np.sum(n * [r['nees'] for r in rs]) / n.sum():5.2f} "
                  f"{min(r['inside'] for r in rs):6.3f} {max(r['max_m'] for r in rs):6.3f} "
                  f"{max(r['max_main'] for r in rs):6.3f} / "
                  f"{max(r['max_side'] for r in rs):6.3f} "
                  f"{sum(r['rejected'] for r in rs)} ({sum(r['rejected_disturbed'] for r in rs)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
