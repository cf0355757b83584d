"""Summary presenter: evaluation figures against hand-computed values, and the table."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

from ns1002_core.track import Track
from ns1002_plugins.presenters.summary import Summary, markdown_table, track_metrics


def _straight_truth():
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)  # 1 m/s north for 10 s
    enu = np.column_stack([0 * t, t, 0 * t])
    return Track(t, enu, np.zeros((len(t), 3, 3)))


def test_metrics_of_a_track_with_a_known_error():
    truth = _straight_truth()
    t = np.arange(0.0, 10.0 + 1e-9, 1.0)
    err = 0.1 * t  # east error growing 0.1 m/s: 0, 0.1, ..., 1.0 m
    cov = np.zeros((len(t), 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = cov[:, 2, 2] = 0.2 ** 2
    track = Track(t, np.column_stack([err, t, 0 * t]), cov)
    m = track_metrics(track, truth, threshold_m=0.5)
    assert m["end_error_m"] == pytest.approx(1.0)
    assert m["max_error_m"] == pytest.approx(1.0)
    assert m["rms_error_m"] == pytest.approx(math.sqrt(np.mean(err ** 2)))  # sqrt(0.35)
    assert m["first_exceed_s"] == pytest.approx(6.0)  # 0.6 m is the first above 0.5 m
    assert m["distance_m"] == pytest.approx(10.0)     # the truth's path over the span
    assert m["end_error_pct"] == pytest.approx(10.0)
    assert m["duration_s"] == 10.0 and m["epochs"] == 11
    assert m["final_sigma_e_m"] == pytest.approx(0.2)
    # inside the 3-sigma ellipse: d^2 = (err / 0.2)^2 <= 9  <=>  err <= 0.6 m -> 7 of 11
    assert m["inside_3sigma"] == pytest.approx(7 / 11)


def test_inside_3sigma_uses_the_full_covariance():
    truth = _straight_truth()
    rng = np.random.default_rng(3)
    n = 200
    t = np.linspace(0.0, 10.0, n)
    a = rng.normal(size=(n, 2, 2))
    cov2 = a @ a.transpose(0, 2, 1) + 0.01 * np.eye(2)  # random SPD, correlated
    e = rng.normal(scale=2.0, size=(n, 2))
    cov = np.zeros((n, 3, 3))
    cov[:, :2, :2] = cov2
    track = Track(t, np.column_stack([e[:, 0], t + e[:, 1], 0 * t]), cov)
    d2 = np.einsum("ni,ni->n", e, np.linalg.solve(cov2, e[..., None])[..., 0])
    assert track_metrics(track, truth)["inside_3sigma"] == pytest.approx(np.mean(d2 <= 9.0))


def test_without_reference_duration_distance_and_sigma_remain():
    t = np.arange(4.0)
    track = Track(t, np.column_stack([3 * t, 4 * t, 0 * t]), np.tile(np.eye(3) * 0.25, (4, 1, 1)))
    m = track_metrics(track, None)
    assert m["distance_m"] == pytest.approx(15.0)  # 3 steps of 5 m (3-4-5)
    assert m["duration_s"] == 3.0 and m["final_sigma_n_m"] == pytest.approx(0.5)
    assert math.isnan(m["end_error_m"]) and math.isnan(m["inside_3sigma"])
    table = markdown_table({"t": m})
    assert "| t | 4 | 3.0 | 15.00 | – |" in table


def test_present_writes_a_markdown_table(scene):
    files = Summary().present(scene)
    assert [f.name for f in files] == ["summary.md"]
    text = files[0].read_text(encoding="utf-8")
    assert "Reference: truth" in text
    rows = [ln for ln in text.splitlines() if ln.startswith("| ")]
    header, body = rows[0], rows[1:]
    assert "end error m" in header and "final σE m" in header
    assert [r.split(" | ")[0][2:] for r in body] == ["gps_reference", "dr_imu", "dr_ak",
                                                     "kalman.filtered", "kalman.smoothed"]
    assert len({r.count("|") for r in rows}) == 1  # every row has every column
    # dr_ak is the route turned by 1 deg about the start (conftest): its end point, r =
    # hypot(20, 30) m from the start, is off by the chord 2 r sin(0.5 deg); the table has mm
    dr_ak = next(r for r in body if r.startswith("| dr_ak "))
    end_error = float(dr_ak.split(" | ")[4])
    assert end_error == pytest.approx(2 * math.hypot(20, 30) * math.sin(math.radians(0.5)),
                                      abs=1e-3)
    assert "## Calibration" in text and "- imu_static.duration_s = 60 s\n" in text
    assert "- imu_static.bank_rad = 0.001 rad = 0.0573 deg\n" in text  # degrees at the edge
    assert "allan_tau_s" not in text  # curves are for the plots, not the table


def test_reference_falls_back_to_rtk_and_inputs_select(scene, tmp_path):
    ctx = attrs.evolve(scene, session_path=None, calibration={},
                       inputs={"results": [scene.tracks["dr_imu"]]}, out_dir=tmp_path / "s")
    text = Summary(Summary.Options(threshold_m=1.0)).present(ctx)[0].read_text()
    assert "Reference: gps_reference" in text and "> 1 m after s" in text
    assert [ln.split(" | ")[0] for ln in text.splitlines() if ln.startswith("| d")] == ["| dr_imu"]


def test_own_metrics_agree_with_ns1002_evaluate(scene):
    evaluate = pytest.importorskip("ns1002_core.sim.evaluate")
    from ns1002_core.session import Session
    from ns1002_plugins.presenters._common import read_truth, select_tracks

    with Session.open(scene.session_path) as s:
        truth = evaluate.Truth.from_session(s)
    ref = read_truth(scene.session_path)
    for name, track in select_tracks(scene).items():
        mine = track_metrics(track, ref, 0.5, t_start_s=0.0)
        theirs = evaluate.evaluate_track(track, truth, name=name)
        for key, other in (("end_error_m", theirs.end_error_m),
                           ("max_error_m", theirs.max_error_m),
                           ("rms_error_m", theirs.rms_error_m),
                           ("inside_3sigma", theirs.inside_3sigma_fraction),
                           ("nees", theirs.mean_nees), ("distance_m", theirs.distance_m)):
            # same formulas on the same numbers: agreement to rounding
            assert mine[key] == pytest.approx(other, rel=1e-9, abs=1e-9), (name, key)
        assert mine["first_exceed_s"] == pytest.approx(
            math.nan if theirs.first_exceed_after_start_s is None
            else theirs.first_exceed_after_start_s, nan_ok=True)


PIPELINE_SPEC = """
version = 1
[site]
crs = "EPSG:25832"
start_e_m = {e}
start_n_m = {n}
start_u_m = {u}
latitude_deg = 57.0
[instruments.compass]
plugin = "azimuth1000"
[instruments.gps]
plugin = "gps500"
[sources.dr_ak]
plugin = "dr_ak"
inputs = ["compass.heading", "gps.grid"]
[sources.rtk]
plugin = "gps_reference"
inputs = ["gps.grid"]
[presenters.plots]
plugin = "plots"
options = {{ formats = ["png"], dpi = 60 }}
[presenters.csv]
plugin = "csv"
[presenters.geojson]
plugin = "geojson"
[presenters.summary]
plugin = "summary"
inputs = ["dr_ak"]
"""


def test_every_presenter_through_the_pipeline_on_a_simulated_run(tmp_path):
    """End to end: a simulated KloakStik22 (compass + RTK), DR-AK, and the four presenters
    as a spec wires them (each in its own subfolder of the output)."""
    sim = pytest.importorskip("ns1002_core.sim")
    pytest.importorskip("pyproj")
    import h5py

    from ns1002_core.pipeline import run

    session = sim.simulate_builtin("KloakStik22", 1, tmp_path / "stik22.h5")
    with h5py.File(session) as f:
        e, n, u = f["session"].attrs["start_enu_m"]
    spec = tmp_path / "spec.toml"
    spec.write_text(PIPELINE_SPEC.format(e=e, n=n, u=u))
    result = run(spec, session, out_dir=tmp_path / "out")
    names = {p.relative_to(tmp_path / "out").as_posix() for p in result.files}
    assert {"plots/route.png", "plots/deviation.png", "plots/sigma.png",
            "csv/track_dr_ak.csv", "csv/track_rtk.csv", "geojson/track_dr_ak.geojson",
            "summary/summary.md"} <= names
    text = (tmp_path / "out" / "summary" / "summary.md").read_text(encoding="utf-8")
    row = next(ln for ln in text.splitlines() if ln.startswith("| dr_ak "))
    end_error_m = float(row.split(" | ")[4])
    # DR-AK from RTK distances and a 1.6 deg compass over a 30 m run: metres at worst
    # (spec section 10: the original ended 1.03 m off on KloakStik1); a broken chain
    # (wrong grid, unrotated heading) would be off by tens of metres
    assert 0 < end_error_m < 5.0
    assert "Reference: truth" in text and "| rtk " not in text  # inputs = ["dr_ak"]


def test_local_tracks_are_compared_with_the_truth_as_offsets(scene, tmp_path):
    """A session processed with crs = "local" holds offsets from the start; the truth (in
    the grid) is shifted by its start_enu_m, so the errors are those of the grid track."""
    import h5py

    with h5py.File(scene.session_path) as f:
        start = f["truth"].attrs["start_enu_m"]
    grid = scene.tracks["dr_ak"]
    local = attrs.evolve(grid, enu_m=grid.enu_m - start, crs="local", producer="dr_ak_local")
    rows = {}
    for name, track in (("grid", grid), ("local", local)):
        ctx = attrs.evolve(scene, inputs={"results": [track]}, calibration={},
                           out_dir=tmp_path / name)
        text = Summary().present(ctx)[0].read_text(encoding="utf-8")
        rows[name] = next(ln for ln in text.splitlines() if ln.startswith("| dr_ak"))
    assert rows["grid"].split(" | ")[1:] == rows["local"].split(" | ")[1:]


def test_a_long_truth_is_read_every_kth_epoch_with_its_end(tmp_path, monkeypatch):
    # a day at 200 Hz is 17 M epochs: the presenters hold at most MAX_TRUTH_EPOCHS of it; a
    # circle at 1 m/s of radius 10 m (centripetal 0.1 m/s^2) sampled 30 ms apart is off a
    # chord by at most a dt^2 / 8 = 0.1 * 0.03^2 / 8 = 11 um between samples
    import h5py

    import ns1002_plugins.presenters._common as common

    t = np.arange(0.0, 20.0, 0.005)  # 4000 epochs
    enu = np.c_[10 * np.cos(t / 10), 10 * np.sin(t / 10), np.zeros_like(t)]
    path = tmp_path / "s.h5"
    with h5py.File(path, "w") as f:
        f["truth/t_s"], f["truth/enu_m"] = t, enu
    monkeypatch.setattr(common, "MAX_TRUTH_EPOCHS", 700)  # -> every 6th epoch, 30 ms
    truth = common.read_truth(path)
    assert len(truth) == 4000 // 6 + 2 and truth.t_s[-1] == t[-1] and truth.t_s[1] == t[6]
    ref = np.interp(t, truth.t_s, truth.enu_m[:, 0])
    assert np.max(np.abs(ref - enu[:, 0])) < 1.2e-5
