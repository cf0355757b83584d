"""gps_static: the point sigma of a static receiver."""

from __future__ import annotations

import numpy as np
import pytest

from ns1002_core.interfaces import Context, Mounting, StreamInput
from ns1002_core.streams import Column, StreamSpec
from ns1002_plugins.calibration.gps_static import GpsStatic, Options

GRID = StreamSpec("grid", "grid_position", (Column("e_m", "float64", "m"),
                                            Column("n_m", "float64", "m"),
                                            Column("u_m", "float64", "m"),
                                            Column("quality", "int8")))


def grid_input(rng, n, sigma=(0.007, 0.005, 0.015), quality=None) -> StreamInput:
    enu = np.array([550000.0, 6320000.0, 12.0]) + rng.normal(0, sigma, (n, 3))
    rec = {"t_s": np.arange(n, dtype=float), "e_m": enu[:, 0], "n_m": enu[:, 1],
           "u_m": enu[:, 2], "quality": np.full(n, 3, np.int8) if quality is None else quality}
    return StreamInput("gps500.grid", GRID, rec, Mounting(), "gps500")


def test_sigma_per_axis_within_its_own_uncertainty():
    rng = np.random.default_rng(7)
    res = GpsStatic().calibrate(Context(inputs={"gps": [grid_input(rng, 2000)]}))
    for axis, true in zip("enu", (0.007, 0.005, 0.015), strict=True):
        # sigma of a sigma from 2000 fixes: 1.6 %; 3 of them bound the estimate
        assert abs(res[f"sigma_{axis}_m"] - true) < 3 * res[f"sigma_sigma_{axis}_m"]
    assert res["n_fixes"] == 2000 and res["duration_s"] == 1999.0


def test_quality_filter_drops_float_fixes():
    rng = np.random.default_rng(8)
    q = np.full(500, 3, np.int8)
    q[::5] = 2
    inp = grid_input(rng, 500, quality=q)
    inp.records["e_m"][::5] += 0.5  # float fixes far off
    res = GpsStatic(Options(qualities=(3,))).calibrate(Context(inputs={"gps": [inp]}))
    assert res["n_fixes"] == 400 and res["sigma_e_m"] < 0.01


def test_too_few_fixes_is_explained():
    rng = np.random.default_rng(9)
    with pytest.raises(ValueError, match="min_fixes"):
        GpsStatic().calibrate(Context(inputs={"gps": [grid_input(rng, 5)]}))
    # the default: ten fixes (a sigma good to 1 / sqrt(2 * 9) = 24 %), not nine
    with pytest.raises(ValueError, match="has 9 usable fixes, fewer than min_fixes=10"):
        GpsStatic().calibrate(Context(inputs={"gps": [grid_input(rng, 9)]}))
    assert GpsStatic().calibrate(Context(inputs={"gps": [grid_input(rng, 10)]}))["n_fixes"] == 10


# --- found by mutation testing (tools/mutation.py, docs/testing.md) -----------------------

def test_sigma_of_sigma_is_the_normal_theory_value_and_min_fixes_is_at_least_3():
    # four fixes at E = 0, 1, 2, 3 (N, U: 0, 0, 0, 4): s_E = sqrt(5/3); the standard error
    # of a standard deviation from m normal samples is s / sqrt(2 (m - 1)) = s / sqrt(6)
    rec = {"t_s": np.arange(4.0), "e_m": np.array([0.0, 1.0, 2.0, 3.0]),
           "n_m": np.zeros(4), "u_m": np.array([0.0, 0.0, 0.0, 4.0]),
           "quality": np.full(4, 3, np.int8)}
    gps = StreamInput("gps500.grid", GRID, rec, Mounting(), "gps500")
    res = GpsStatic(Options(min_fixes=3)).calibrate(Context(inputs={"gps": [gps]}))
    assert res["sigma_e_m"] == pytest.approx(np.sqrt(5 / 3), rel=1e-12)
    assert res["sigma_sigma_e_m"] == pytest.approx(np.sqrt(5 / 3) / np.sqrt(6), rel=1e-12)
    assert res["sigma_sigma_u_m"] == pytest.approx(2.0 / np.sqrt(6), rel=1e-12)  # s_U = 2
    np.testing.assert_allclose(res["mean_enu_m"], [1.5, 0.0, 1.0], rtol=1e-15)
    with pytest.raises(ValueError, match="min_fixes"):  # 2 fixes give no spread to speak of
        Options(min_fixes=2)


def test_fixes_without_times_give_the_sigmas_and_no_duration():
    # a table of fixes typed without times: the spread is still the point sigma; there is
    # no duration to state
    gps = grid_input(np.random.default_rng(8), 50)
    del gps.records["t_s"]
    res = GpsStatic().calibrate(Context(inputs={"gps": [gps]}))
    assert res["n_fixes"] == 50 and "duration_s" not in res.values
    enu = np.stack([gps.records[k] for k in ("e_m", "n_m", "u_m")], axis=1)
    np.testing.assert_allclose([res[f"sigma_{a}_m"] for a in "enu"],
                               np.sqrt(((enu - enu.mean(0)) ** 2).sum(0) / 49), rtol=1e-12)


def test_the_duration_is_the_span_of_the_fixes_used():
    # (exhaustive run, 16 Dec 2026.) fixes from 100 s on, once a second, the first 10 float
    # (quality 2, dropped by qualities = [3]): the 190 kept span 110..299 s, 189 s
    rng = np.random.default_rng(8)
    quality = np.full(200, 3, np.int8)
    quality[:10] = 2
    gps = grid_input(rng, 200, quality=quality)
    gps.records["t_s"] = gps.records["t_s"] + 100.0
    res = GpsStatic(Options(qualities=(3,))).calibrate(Context(inputs={"gps": [gps]}))
    assert res["n_fixes"] == 190 and res["duration_s"] == 189.0
