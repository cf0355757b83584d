"""gps_reference: RTK fixes as the reference track."""

from __future__ import annotations

import numpy as np
import pytest

from ns1002_core.interfaces import CalibrationResult, Context, Mounting, Site, StreamInput
from ns1002_core.streams import Column, StreamSpec
from ns1002_plugins.positioning.gps_reference import GpsReference, Options

GRID = StreamSpec("grid", "grid_position", (Column("e_m", "float64", "m"),
                                            Column("n_m", "float64", "m"),
                                            Column("u_m", "float64", "m"),
                                            Column("quality", "int8")))
SITE = Site(crs="EPSG:25832", start_enu_m=(550000.0, 6320000.0, 10.0))


def straight(n=101, speed=1.2):
    t = np.arange(n, dtype=float)
    rec = {"t_s": t, "e_m": 550000.0 + np.zeros(n), "n_m": 6320000.0 - speed * t,
           "u_m": np.full(n, 10.0), "quality": np.full(n, 3, np.int8)}
    return StreamInput("gps500.grid", GRID, rec, Mounting(), "gps500")


def test_fixes_become_an_absolute_track_with_option_sigma():
    tr = GpsReference().compute(Context(inputs={"gps": [straight()]}, site=SITE, name="rtk"))
    assert len(tr) == 101 and tr.crs == "EPSG:25832" and tr.producer == "rtk"
    np.testing.assert_allclose(tr.enu_m[-1], [550000.0, 6320000.0 - 120.0, 10.0])
    np.testing.assert_allclose(tr.sigma_enu_m[0], [0.007, 0.007, 0.015])
    np.testing.assert_allclose(tr.vel_enu_mps[50], [0.0, -1.2, 0.0], atol=1e-9)


def test_sigma_from_gps_static_and_quality_filter_and_repeated_times():
    inp = straight()
    inp.records["quality"][10] = 2
    inp.records["t_s"][20] = inp.records["t_s"][19]  # a repeated epoch
    cal = {"gps": CalibrationResult({"sigma_e_m": (0.004, "m"), "sigma_n_m": (0.005, "m"),
                                     "sigma_u_m": (0.02, "m")})}
    tr = GpsReference(Options(qualities=(3,))).compute(
        Context(inputs={"gps": [inp]}, site=SITE, calibration=cal))
    assert len(tr) == 99
    np.testing.assert_allclose(tr.sigma_enu_m[0], [0.004, 0.005, 0.02])


def test_other_grid_is_refused():
    inp = straight()
    inp = StreamInput(inp.ref, inp.spec, inp.records, inp.mounting, inp.instrument,
                      {"crs": "EPSG:4326"})
    with pytest.raises(ValueError, match="site grid"):
        GpsReference().compute(Context(inputs={"gps": [inp]}, site=SITE))
