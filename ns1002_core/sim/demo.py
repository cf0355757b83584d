"""``ns1002 demo``: a simulated run through the original pipeline, the improved one and the
error-state INS.

No hardware, no network: the built-in scenario is simulated down to the bytes each device
would send (through the drivers' own encoders), then decoded and processed exactly as a real
recording would be, and the results are compared with the simulator's ground truth.
"""

from __future__ import annotations

import logging
import time
from importlib import resources
from pathlib import Path

from ns1002_core.hookspecs import hookimpl

log = logging.getLogger(__name__)

PIPELINES = {
    "original": "the 2009 chain: first-order DR-IMU, DR-AK from GPS distances, Kalman method 3",
    "improved": "odometer DR-AK, exact DR-IMU, inclinometer levelling, Kalman + RTS smoother",
    "seed_sensors": "the error-state INS + RTS on the original's instruments (IMU, compass, "
                    "GPS-derived distance; no GPS position enters)",
}


#: the network and observation files of a built-in run (examples/; docs/inspection.md)
NETWORKS = {"KloakStik22": ("kloakstik22_network.csv", "kloakstik22_observations.csv")}

#: presenters the improved pipeline adds in the demo: the report and the exports
INSPECTION_PRESENTERS = ("report", "gis", "kml", "dxf")


def example_spec(name: str) -> str:
    """The text of ``examples/<name>.toml`` as installed with ns1002."""
    return example_file(f"{name}.toml")


def example_file(name: str) -> str:
    return resources.files("ns1002_core").joinpath("examples", name).read_text()


def inspection_sections(run: str, out: Path) -> str:
    """Spec sections for the report and exports; with the run's network and observation
    files (copied beside the spec) where examples/ has them."""
    options = ""
    if run in NETWORKS:
        network, observations = NETWORKS[run]
        for name in NETWORKS[run]:
            (out / name).write_text(example_file(name))
        options = f'\noptions = {{ network = "{network}", observations = "{observations}" }}'
    return "".join(f'\n[presenters.{p}]\nplugin = "{p}"{options}\n'
                   for p in INSPECTION_PRESENTERS)


def run_demo(out_dir: str | Path, *, run: str = "KloakStik22", seed: int = 1,
             progress: bool | None = None) -> dict[str, list]:
    """Simulate ``run`` (and the compass calibration drive), process it with every pipeline
    of :data:`PIPELINES`, and return ``pipeline -> evaluation metrics``. Everything is written
    into ``out_dir``: the sessions, the specs used, each pipeline's results file
    (``<pipeline>/<run>.results.h5``), plots, summaries and ``demo.md``; the
    improved pipeline also writes the HTML report and the GIS/KML/DXF exports, with the
    run's pipes and observations where examples/ holds them (:data:`NETWORKS`)."""
    from ns1002_core.pipeline import run as run_pipeline
    from ns1002_core.sim import simulate_builtin
    from ns1002_core.sim.evaluate import evaluate_session, format_table

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    simulate_builtin("DeviationSwing", seed, out / "deviation.h5")
    recorded = simulate_builtin(run, seed, out / f"{run}.h5")
    results: dict[str, list] = {}
    report = [f"# ns1002 demo: {run}, seed {seed}", ""]
    for name, what in PIPELINES.items():
        spec = out / f"{name}.toml"
        text = example_spec(name)
        if name == "improved":
            text += inspection_sections(run, out)
        spec.write_text(text)
        # the recording is only read: each pipeline's results go to its own folder
        done = run_pipeline(spec, recorded, out_dir=out / name, progress=progress)
        results[name] = evaluate_session(done.results_path)
        report += [f"## {name}: {what}", "", "```",
                   format_table(results[name]), "```", "",
                   f"Plots: `{name}/plots/`, summary: `{name}/summary/summary.md`"
                   + (f", report: `{name}/report/report.html`, exports: `{name}/gis/`, "
                      f"`{name}/kml/`, `{name}/dxf/`" if name == "improved" else "") + ".", ""]
    (out / "demo.md").write_text("\n".join(report))
    return results


def cmd_demo(args) -> int:
    from ns1002_core.sim.evaluate import format_table

    t0 = time.perf_counter()
    results = run_demo(args.output, run=args.run, seed=args.seed)
    for name, metrics in results.items():
        print(f"\n{name}: {PIPELINES[name]}")
        print(format_table(metrics))
    print(f"\nwrote {Path(args.output) / 'demo.md'}, the plots, the report "
          f"({Path(args.output) / 'improved' / 'report' / 'report.html'}) and the exports under "
          f"{args.output}/ "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0


def add_commands(sub) -> None:
    q = sub.add_parser("demo", help="simulate a run and process it: no hardware needed")
    q.add_argument("-o", "--output", default="demo-out", help="folder for everything written")
    q.add_argument("--run", default="KloakStik22", help="built-in scenario (ns1002 simulate "
                   "--list)")
    q.add_argument("--seed", type=int, default=1)
    q.set_defaults(func=cmd_demo)


@hookimpl
def ns1002_add_commands(subparsers) -> None:
    """This room's commands, added through the project's own CLI hook (registered in
    pyproject.toml's ``ns1002.hooks`` entry points, as a third party's would be)."""
    add_commands(subparsers)
