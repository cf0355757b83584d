"""CSV presenter: one file per track, CRS in the header, values read back to their precision."""

from __future__ import annotations

import attrs
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ns1002_core.track import Track
from ns1002_plugins.presenters.csv import CSV, track_table, write_track_csv


def _read(path):
    lines = path.read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    names = header[-1].lstrip("# ").split(",")
    return header, names, np.loadtxt(path, delimiter=",", ndmin=2)


def test_one_file_per_track_with_crs_header(scene):
    files = CSV().present(scene)
    assert sorted(f.name for f in files) == [
        "track_dr_ak.csv", "track_dr_imu.csv", "track_gps_reference.csv",
        "track_kalman.filtered.csv", "track_kalman.smoothed.csv"]
    header, names, table = _read(scene.out_dir / "track_dr_ak.csv")
    assert any("crs: EPSG:25832" in h for h in header)
    assert names[:10] == ["t_s", "e_m", "n_m", "u_m", "sigma_e_m", "sigma_n_m", "sigma_u_m",
                          "cov_en_m2", "cov_eu_m2", "cov_nu_m2"]
    track = scene.tracks["dr_ak"]
    assert table.shape == (len(track), 10)
    # positions written to 0.1 mm: read back within half of that
    np.testing.assert_allclose(table[:, 1:4], track.enu_m, atol=5e-5, rtol=0)
    # sigma and covariances keep 8 significant digits
    np.testing.assert_allclose(table[:, 4:7], track.sigma_enu_m, rtol=1e-7)
    np.testing.assert_allclose(table[:, 7], track.cov_enu_m2[:, 0, 1], rtol=1e-7)


def test_velocity_and_attitude_columns_when_present(tmp_path):
    n = 4
    t = Track(np.arange(n, dtype=float), np.ones((n, 3)), np.tile(np.eye(3), (n, 1, 1)),
              vel_enu_mps=np.full((n, 3), 0.5), att_rpy_rad=np.full((n, 3), 0.1))
    names, _ = track_table(t)
    assert names[-6:] == ["ve_mps", "vn_mps", "vu_mps", "roll_rad", "pitch_rad", "yaw_rad"]
    header, names, table = _read(write_track_csv(tmp_path / "t.csv", "t", t))
    assert any("crs: local" in h and "offsets" in h for h in header)
    np.testing.assert_allclose(table[:, -6:-3], 0.5)
    np.testing.assert_allclose(table[:, -3:], 0.1)


def test_inputs_choose_the_tracks_and_delimiter_option(scene, tmp_path):
    ctx = attrs.evolve(scene, inputs={"results": [scene.fused["kalman"].smoothed]},
                       out_dir=tmp_path / "x")
    files = CSV(CSV.Options(delimiter=";", prefix="")).present(ctx)
    assert [f.name for f in files] == ["kalman.smoothed.csv"]
    assert "t_s;e_m;n_m" in files[0].read_text()
    table = np.loadtxt(files[0], delimiter=";")
    assert table.shape == (len(scene.fused["kalman"].smoothed), 10)


finite = st.floats(-1e7, 1e7, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(enu=hnp.arrays(np.float64, st.tuples(st.integers(1, 6), st.just(3)), elements=finite),
       sig=hnp.arrays(np.float64, 3, elements=st.floats(1e-6, 1e3)))
def test_round_trip_any_track(tmp_path_factory, enu, sig):
    n = len(enu)
    cov = np.tile(np.diag(sig ** 2), (n, 1, 1))
    track = Track(np.arange(n) * 0.01 + 1000.0, enu, cov, crs="EPSG:25832")
    path = write_track_csv(tmp_path_factory.mktemp("rt") / "t.csv", "t", track)
    table = np.loadtxt(path, delimiter=",", ndmin=2)
    np.testing.assert_allclose(table[:, 0], track.t_s, atol=5e-5, rtol=0)
    np.testing.assert_allclose(table[:, 1:4], enu, atol=5e-5, rtol=0)
    np.testing.assert_allclose(table[:, 4:7], np.tile(sig, (n, 1)), rtol=1e-7)
