"""Monte Carlo study of the error-state INS (plugins/filters/ins.py) on simulated sessions.

For every seed: the compass calibration drive (DeviationSwing) and each run are simulated;
the session's true start heading (`start_heading_deg`, written by the simulator until it
stops handing out the truth) is DELETED, so the filter aligns from its instruments as a user
would meet it; the start point is given a 5 mm survey sigma. Each original run is processed
with examples/seed_sensors.toml (IMU + compass + GPS-derived distance), TVInspection with
examples/inspection.toml (IMU + odometer + compass) with the end manhole (it reverses back to
the start manhole: its coordinates, 5 mm) as a known point "at the end". The smoothed track is
evaluated against /truth (only here, never in processing).

The ablation runs the same spec with extra filters, each with one aiding left out (ZUPT, NHC,
compass, distance/odometer, the end fix) on the first ``--ablation-seeds`` seeds.
TVInspection is also processed with the start manhole only (filter ``start_only``, every
seed), and its compass rejections are scored against the simulated iron (/truth).

    python benchmarks/study_ins.py --seeds 20 --workers 2 --out /tmp/study
    python benchmarks/study_ins.py --seeds 2 --runs KloakStik22 TVInspection   # quick look
    python benchmarks/study_ins.py --report /tmp/study/study.jsonl   # print a finished one
    python benchmarks/study_ins.py --calibrations /tmp/study   # its compass calibrations

Prints per-run max horizontal error (median and worst over seeds, seeds within 0.5 m),
3-sigma coverage and mean NEES (2 dof, expected 2) pooled over the seeds' epochs, the NIS
per aiding type and the rejection counts, then the ablation table; writes study.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ORIGINAL = ["KloakHoved1", "KloakHoved2", "KloakStik3", "KloakStik32", "KloakStik4",
            "KloakStik1", "KloakStik2", "KloakStik22", "KloakStikDrej1", "KloakStikDrej2",
            "Lukkesum1"]
ABLATIONS = {"no_zupt": {"zupt": False}, "no_nhc": {"nhc": False}, "no_compass": "heading",
             "no_distance": "distance", "no_end_fix": {"known_points": False}}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def study_spec(example: Path, folder: Path, ablations: bool) -> Path:
    """The example with the calibration session's path made absolute and, for the
    ablation, one extra [filters.*] per aiding left out."""
    text = example.read_text().replace('session = "deviation.h5"',
                                       f'session = "{folder / "deviation.h5"}"')
    doc = tomllib.loads(text)
    base = doc["filters"]["ins"]
    extra = []
    if ablations:
        for name, change in ABLATIONS.items():
            inputs = list(base["inputs"])
            options = dict(base.get("options", {}))
            if change == "heading":
                inputs = [i for i in inputs if not i.startswith("compass.")]
            elif change == "distance":
                inputs = [i for i in inputs if not (i.startswith("odometer.")
                                                    or i.startswith("gps."))]
            else:
                options.update(change)
            opts = ", ".join(f"{k} = {_toml_value(v)}" for k, v in options.items())
            extra.append(f"\n[filters.{name}]\nplugin = \"ins\"\ninputs = "
                         f"{_toml_value(inputs)}\ncalibration = "
                         f"{_toml_value(base.get('calibration', []))}\noptions = {{ {opts} }}\n")
    if example.stem == "inspection":  # and the start manhole only, always
        opts = ", ".join(f"{k} = {_toml_value(v)}" for k, v in
                         {**base.get("options", {}), "known_points": False}.items())
        extra.append(f"\n[filters.start_only]\nplugin = \"ins\"\ninputs = "
                     f"{_toml_value(base['inputs'])}\ncalibration = "
                     f"{_toml_value(base.get('calibration', []))}\noptions = {{ {opts} }}\n")
    text = text.split("\n[presenters.")[0] + "\n"  # the study needs the filters only
    out = folder / f"{example.stem}{'-ablation' if ablations else ''}.toml"
    out.write_text(text + "".join(extra))
    return out


def operator_session(path: Path, end_manhole: bool) -> None:
    """The simulator writes what an operator would type in (the start manhole surveyed to
    1 cm, no start heading, TVInspection's manholes as known points: docs/scenarios.md);
    without ``end_manhole`` the known points are removed (the start manhole only)."""
    import h5py

    with h5py.File(path, "a") as f:
        a = f["session"].attrs
        assert "start_heading_deg" not in a, "the simulator must not hand out the heading"
        if not end_manhole and "known_points" in a:
            del a["known_points"]


def one(job) -> list[dict]:
    run_name, seed, folder, ablation = job
    import logging

    logging.disable(logging.WARNING)
    from ns1002_core.pipeline import run
    from ns1002_core.session import Session
    from ns1002_core.sim import simulate_builtin
    from ns1002_core.sim.evaluate import Truth, evaluate_track

    folder = Path(folder)
    dev = folder / "deviation.h5"
    if not dev.exists():
        raise RuntimeError(f"{dev} missing")
    session = folder / f"{run_name}.h5"
    simulate_builtin(run_name, seed, session)
    tv = run_name == "TVInspection"
    operator_session(session, end_manhole=tv)
    example = ROOT / "examples" / ("inspection.toml" if tv else "seed_sensors.toml")
    spec = folder / f"{example.stem}{'-ablation' if ablation else ''}.toml"
    result = run(spec, session, out_dir=folder / "out", progress=False)
    rows = []
    with Session.open(session) as s:
        truth = Truth.from_session(s)
    disturbed = _disturbed(session) if tv else None
    for name, fused in result.fused.items():
        track = fused.smoothed if fused.smoothed is not None else fused.filtered
        m = evaluate_track(track, truth, name=name, kind="smoothed")
        nis = {k[4:]: (float(np.mean(v[0])), len(v[0])) for k, v in fused.extras.items()
               if k.startswith("nis_")}
        counts = {k[7:]: v[0].tolist() for k, v in fused.extras.items()
                  if k.startswith("counts_")}
        rows.append(dict(run=run_name, seed=seed, filter=name, max_m=m.max_error_m,
                         rms_m=m.rms_error_m, end_m=m.end_error_m,
                         inside=m.inside_3sigma_fraction, nees=m.mean_nees,
                         n=m.n_consistency, nis=nis, counts=counts))
        if disturbed is not None and "rejected_t_compass" in fused.extras:
            t_rej = np.asarray(fused.extras["rejected_t_compass"][0], float)
            rows[-1]["compass_rejected_disturbed"] = int(np.sum(disturbed(t_rej)))
    session.unlink()
    return rows


def _disturbed(session: Path):
    """Scoring only (the study may read /truth): a function telling, for compass update
    times, whether the iron turned the compass by more than 2 deg over the update's 1 s."""
    import h5py

    with h5py.File(session, "r") as f:
        g = f["truth/errors/compass"]
        if "disturbance_rad" not in g:
            return lambda t: np.zeros(len(t), bool)
        t_d, d = g["disturbance_t_s"][()], np.abs(g["disturbance_rad"][()])

    def disturbed(t):
        return np.array([np.mean(d[(t_d > x - 1.0) & (t_d <= x)] if np.any(
            (t_d > x - 1.0) & (t_d <= x)) else 0.0) > np.radians(2.0) for x in t], bool)
    return disturbed


def calibration_scores(folders: list[Path]) -> str:
    """Scoring only: each seed's compass calibration (its coefficients and covariance, from
    any results file of the seed) against the deviation, declination and convergence the
    simulator gave the compass (/truth of the calibration drive). Per seed the RMS over
    headings of the corrected bearing's error, and the mean of (error / the calibration's
    own sigma at that heading)^2: 1 where its covariance is honest."""
    import h5py

    from ns1002_core.nav.compass import deviation_rad

    h = np.radians(np.arange(0.0, 360.0, 1.0))
    basis = np.stack([np.ones_like(h), np.sin(h), np.cos(h), np.sin(2 * h), np.cos(2 * h)], 1)
    lines = [f"{'seed':<8} {'curve rms (deg)':>15} {'calib sigma (deg)':>17} "
             f"{'(err/sigma)^2':>13}"]
    rms, z2 = [], []
    for folder in folders:
        results = sorted((folder / "out").glob("*.results.h5"))
        if not results or not (folder / "deviation.h5").exists():
            continue
        with h5py.File(folder / "deviation.h5", "r") as f:
            g = f["truth"]
            true = (deviation_rad(h, g["errors/compass/deviation_coeffs_rad"][()])
                    + g.attrs["declination_rad"] - g.attrs["convergence_rad"])
        try:  # the newest may still be written by a running study
            with h5py.File(results[0], "r") as f:
                c = f["calibration/compass"]
                fit = (basis @ c["coeffs_rad"][()] + c["declination_rad"][()]
                       - c["convergence_rad"][()])
                sigma = np.sqrt(np.einsum("ni,ij,nj->n", basis, c["cov_coeffs_rad2"][()],
                                          basis))
        except OSError:
            continue
        err = np.remainder(fit - true + np.pi, 2 * np.pi) - np.pi
        rms.append(float(np.sqrt(np.mean(err ** 2))))
        z2.append(float(np.mean((err / sigma) ** 2)))
        lines.append(f"{folder.name:<8} {np.degrees(rms[-1]):15.3f} "
                     f"{np.degrees(np.mean(sigma)):17.3f} {z2[-1]:13.2f}")
    if rms:
        lines.append(f"{len(rms)} seeds: curve rms median {np.degrees(np.median(rms)):.3f} deg, "
                     f"worst {np.degrees(max(rms)):.3f} deg; mean (err/sigma)^2 "
                     f"{np.mean(z2):.2f}")
    return "\n".join(lines)


def prepare(seed: int, root: Path, ablation: bool) -> Path:
    from ns1002_core.sim import simulate_builtin

    folder = root / f"seed{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "deviation.h5").exists():
        simulate_builtin("DeviationSwing", seed, folder / "deviation.h5")
    for ex in ("seed_sensors.toml", "inspection.toml"):
        study_spec(ROOT / "examples" / ex, folder, ablations=False)
        study_spec(ROOT / "examples" / ex, folder, ablations=True)
    return folder


def pooled(rows: list[dict]) -> tuple[float, float]:
    n = sum(r["n"] for r in rows)
    inside = sum(r["inside"] * r["n"] for r in rows) / n
    nees = sum(r["nees"] * r["n"] for r in rows) / n
    return inside, nees


def report(rows: list[dict]) -> str:
    lines = []
    main = [r for r in rows if r["filter"] == "ins"]
    runs = list(dict.fromkeys(r["run"] for r in main))
    lines.append(f"{'run':<16} {'seeds':>5} {'<=0.5m':>6} {'<=0.1m':>6} {'max med':>8} "
                 f"{'max worst':>9} {'in 3sig':>7} {'NEES':>6}")
    start_only = [r for r in rows if r["filter"] == "start_only"]
    for name, rr in [*((n, [r for r in main if r["run"] == n]) for n in runs),
                     *([("TV start only", start_only)] if start_only else [])]:
        mx = np.array([r["max_m"] for r in rr])
        inside, nees = pooled(rr)
        lines.append(f"{name:<16} {len(rr):>5} {int(np.sum(mx <= 0.5)):>6} "
                     f"{int(np.sum(mx <= 0.1)):>6} {np.median(mx):8.3f} {mx.max():9.3f} "
                     f"{inside:7.3f} {nees:6.2f}")
    orig = [r for r in main if r["run"] != "TVInspection"]
    if orig:
        inside, nees = pooled(orig)
        mx = np.array([r["max_m"] for r in orig])
        lines.append(f"{'11 runs pooled':<16} {len(orig):>5} {int(np.sum(mx <= 0.5)):>6} "
                     f"{int(np.sum(mx <= 0.1)):>6} {np.median(mx):8.3f} {mx.max():9.3f} "
                     f"{inside:7.3f} {nees:6.2f}")
    tv = [r for r in main if r["run"] == "TVInspection" and "compass_rejected_disturbed" in r]
    if tv:
        c = np.sum([r["counts"].get("compass", [0, 0, 1])[:2] for r in tv], axis=0)
        dist = sum(r.get("compass_rejected_disturbed", 0) for r in tv)
        lines.append(f"TVInspection compass ({len(tv)} seeds): {int(c[0])} accepted, "
                     f"{int(c[1])} rejected by the gate, {dist} of them where the iron turned "
                     f"it > 2 deg")
    nis: dict[str, list] = {}
    counts: dict[str, np.ndarray] = {}
    for r in main:
        for k, (mean, n) in r["nis"].items():
            nis.setdefault(k, []).append((mean, n))
        for k, c in r["counts"].items():
            counts[k] = counts.get(k, np.zeros(3)) + np.array(c)
    lines.append("")
    lines.append(f"{'aiding':<14} {'dof':>3} {'mean NIS':>8} {'accepted':>9} {'rejected':>9}")
    for k in sorted(nis):
        tot = sum(n for _, n in nis[k])
        mean = sum(m * n for m, n in nis[k]) / max(tot, 1)
        c = counts.get(k, np.zeros(3))
        dof = int(c[2] / max(len(nis[k]), 1)) if c[2] else 0
        lines.append(f"{k:<14} {dof:>3} {mean:8.2f} {int(c[0]):>9} {int(c[1]):>9}")
    abl_rows = [r for r in rows if r["filter"] in ("ins", *ABLATIONS)]
    abl = [r for r in abl_rows if r["filter"] != "ins" or any(
        x["filter"] != "ins" and x["run"] == r["run"] and x["seed"] == r["seed"]
        for x in abl_rows)]
    if any(r["filter"] != "ins" for r in abl):
        names = ["ins", *ABLATIONS]
        lines.append("")
        lines.append("ablation: max horizontal error (m), median over the ablation seeds")
        lines.append(f"{'run':<16} " + " ".join(f"{n:>11}" for n in names))
        for name in runs:
            cells = []
            for f in names:
                mx = [r["max_m"] for r in abl if r["run"] == name and r["filter"] == f]
                cells.append(f"{np.median(mx):11.3f}" if mx else f"{'-':>11}")
            lines.append(f"{name:<16} " + " ".join(cells))
    return "\n".join(lines)


def _in_process(args, seeds, ablation_seeds) -> int:
    """One process: each seed's calibration drive just before its runs, and every run's
    rows appended to study.jsonl as it finishes, so a study stopped half-way keeps (and
    ``--report`` prints) what it has done."""
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    with (args.out / "study.jsonl").open("a") as log:
        for s in seeds:
            folder = prepare(s, args.out, True)
            for r in args.runs:
                out = one((r, s, str(folder), s in ablation_seeds))
                rows.extend(out)
                log.write("".join(json.dumps(x) + "\n" for x in out))
                log.flush()
                print(f"{r} seed {s}: " + ", ".join(f"{x['filter']} {x['max_m']:.3f} m"
                                                    for x in out), file=sys.stderr)
    print(report(rows))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--ablation-seeds", type=int, default=3)
    ap.add_argument("--runs", nargs="*", default=[*ORIGINAL, "TVInspection"])
    ap.add_argument("--workers", type=int, default=1,
                    help="processes of a local Dask cluster (1: in this process)")
    ap.add_argument("--scheduler", help="address of a running Dask scheduler (docs/batch.md)")
    ap.add_argument("--out", type=Path, default=Path("study-ins"))
    ap.add_argument("--report", type=Path, nargs="*",
                    help="only print the report of finished studies (their study.jsonl)")
    ap.add_argument("--calibrations", type=Path, nargs="*",
                    help="only score the compass calibrations of finished studies (their "
                    "--out folders) against the simulated deviation")
    args = ap.parse_args(argv)
    if args.calibrations:
        print(calibration_scores(sorted((f for d in args.calibrations
                                         for f in d.glob("seed*") if f.is_dir()),
                                        key=lambda f: int(f.name[4:]))))
        return 0
    if args.report:
        rows = [json.loads(line) for f in args.report for line in f.read_text().splitlines()]
        print(report(rows))
        return 0
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    ablation_seeds = set(list(seeds)[:args.ablation_seeds])
    # the fleet engine (docs/batch.md): in-process, a local cluster, or --scheduler ADDRESS;
    # each (run, seed) is deterministic, so 1 or N workers give the same figures
    from ns1002_core.batch.engine import map_tasks

    def mapped(fn, items, keys, label):
        outcomes = map_tasks(fn, items, keys, scheduler=args.scheduler, workers=args.workers,
                             label=label)
        failed = [o for o in outcomes if o.status == "failed"]
        if failed:
            raise SystemExit(f"{len(failed)} {label} failed, first {failed[0].key}: "
                             f"{failed[0].error}")
        return [o.value for o in outcomes]

    if args.workers == 1 and not args.scheduler:
        return _in_process(args, seeds, ablation_seeds)
    folders = dict(zip(seeds, mapped(prepare, [(s, args.out, True) for s in seeds],
                                     [f"seed {s}" for s in seeds], "calibration drives"),
                       strict=True))
    jobs = [(r, s, str(folders[s]), s in ablation_seeds) for s in seeds for r in args.runs]
    rows = []
    with (args.out / "study.jsonl").open("a") as log:
        results = mapped(one, [(job,) for job in jobs], [f"{r} seed {s}" for r, s, *_ in jobs],
                         "runs")
        for job, out in zip(jobs, results, strict=True):
            rows.extend(out)
            for r in out:
                log.write(json.dumps(r) + "\n")
            print(f"{job[0]} seed {job[1]}: " + ", ".join(
                f"{r['filter']} {r['max_m']:.3f} m" for r in out), file=sys.stderr)
    print(report(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
