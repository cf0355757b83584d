"""The simulated TV inspection, end to end (slow: 30 simulated minutes; run with -m slow):
examples/inspection.toml on TVInspection, the observations of examples/tv_observations.xml
against where the simulated camera was when its counter read each chainage."""

from __future__ import annotations

import shutil
from pathlib import Path

import attrs
import numpy as np
import pytest

from ns1002_core.interfaces import Context
from ns1002_core.pipeline import run
from ns1002_core.sim import simulate_builtin
from ns1002_core.sim.inspection_truth import evaluate
from ns1002_core.spec import load_spec
from ns1002_plugins.presenters._inspection import build

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tv")
    simulate_builtin("DeviationSwing", 1, tmp / "deviation.h5")
    session = simulate_builtin("TVInspection", 1, tmp / "tv.h5")
    spec = load_spec(EXAMPLES / "inspection.toml")
    result = run(spec, session, out_dir=tmp / "out", progress=False)
    yield spec, result, session
    shutil.rmtree(tmp, ignore_errors=True)


def _evaluate(processed, track=""):
    spec, result, session = processed
    ctx = Context(tracks=result.tracks, fused=result.fused, session_path=session,
                  results_path=result.results_path, spec_path=spec.path, name="report",
                  site=spec.site)
    opts = spec.presenters["report"].options
    _, _, insp = build(ctx, attrs.evolve(opts, track=track) if track else opts)
    return evaluate(result.results_path, insp)


def test_every_file_is_written(processed):
    _, result, _ = processed
    names = {p.name for p in result.files}
    assert {"report.html", "inspection.gpkg", "inspection.geojson", "inspection.kml",
            "inspection.dxf"} <= names


def test_the_forward_filter_alone_places_each_observation_inside_3_sigma(processed):
    # the causal pass (what `ns1002 live` shows) is looser than the smoothed one but honest:
    # seed 1 errors 0.01-1.02 m at Mahalanobis 0.6-1.7 (bench_inspection.py 1 ins.filtered)
    r = _evaluate(processed, "ins.filtered")
    placed = np.isfinite(r["mahalanobis"])
    assert placed.sum() >= len(placed) - 1
    assert np.all(r["mahalanobis"][placed] <= 3.0)


def test_the_goal_each_observation_inside_3_sigma_and_the_length_within_0_1_percent(processed):
    # the INS with the start manhole and M2 (the far manhole, a known point at its stop):
    # seeds 1-3 give Mahalanobis <= 1.5 and length errors <= 0.019 %
    # (python benchmarks/bench_inspection.py SEED)
    r = _evaluate(processed)
    placed = np.isfinite(r["mahalanobis"])
    assert placed.sum() >= len(placed) - 1  # the finish node may lie just beyond the reach
    assert np.all(r["mahalanobis"][placed] <= 3.0)
    assert abs(r["length_error_frac"]) <= 1e-3
