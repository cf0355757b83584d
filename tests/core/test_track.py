from __future__ import annotations

import h5py
import numpy as np
import pytest

from ns1002_core.track import FusedResult, Track


def make(n=5):
    t = np.arange(n, dtype=float)
    enu = np.column_stack([t, 2 * t, np.zeros(n)])
    cov = np.tile(np.diag([0.01, 0.04, 1.0]), (n, 1, 1))
    return Track(t, enu, cov, vel_enu_mps=np.tile([1.0, 2, 0], (n, 1)), producer="p",
                 plugin="dr_ak", options={"a": 1}, crs="EPSG:25832")


def test_shapes_are_checked():
    with pytest.raises(ValueError, match=r"Track\.enu_m must have shape \(3, 3\)"):
        Track([0, 1, 2], np.zeros((3, 2)), np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match="must increase strictly; epoch 2"):
        Track([0, 1, 1], np.zeros((3, 3)), np.zeros((3, 3, 3)))
    # a NaN time is named too (NaN <= 0 is False: it was reported as epoch 1)
    with pytest.raises(ValueError, match="must increase strictly; epoch 3 "):
        Track([0, 1, 2, np.nan, 4], np.zeros((5, 3)), np.zeros((5, 3, 3)))


def test_sigma_and_interpolation():
    tr = make()
    np.testing.assert_allclose(tr.sigma_enu_m[0], [0.1, 0.2, 1.0])
    np.testing.assert_allclose(tr.at([1.5]), [[1.5, 3.0, 0.0]])


def test_h5_round_trip(tmp_path):
    tr = make()
    fr = FusedResult(tr, make(), {"x_pred": (np.ones((5, 4)), "m, m/s")})
    with h5py.File(tmp_path / "t.h5", "w") as f:
        tr.to_h5(f.create_group("t"))
        fr.to_h5(f.create_group("f"))
        assert f["t/enu_m"].attrs["unit"] == "m"
    with h5py.File(tmp_path / "t.h5") as f:
        back = Track.from_h5(f["t"])
        fback = FusedResult.from_h5(f["f"])
    np.testing.assert_array_equal(back.enu_m, tr.enu_m)
    np.testing.assert_array_equal(back.vel_enu_mps, tr.vel_enu_mps)
    assert back.att_rpy_rad is None
    assert (back.crs, back.plugin, back.options) == ("EPSG:25832", "dr_ak", {"a": 1})
    assert fback.smoothed is not None and fback.extras["x_pred"][1] == "m, m/s"
