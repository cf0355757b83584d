"""Compass deviation (spec 7.3): Fourier fit with covariance, corrections, noise per direction."""

from __future__ import annotations

import importlib.util
import math

import attrs
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ns1002_core.errors import ProcessingError
from ns1002_core.interfaces import Context, Mounting, Site, StreamInput
from ns1002_core.nav.compass import deviation_rad, grid_bearing_rad, interval_circular_mean, wrap_pi
from ns1002_core.nav.geodesy import meridian_convergence_rad
from ns1002_core.options import build_options
from ns1002_core.streams import Column, StreamSpec
from ns1002_core.track import Track
from ns1002_plugins.calibration.compass_deviation import (
    CompassDeviation,
    CompassDeviationOptions,
    declination_wmm_rad,
    fit_deviation,
    fit_deviation_robust,
    sigma_by_direction,
    site_lonlat_deg,
)
from tests.docfigures import stated

DEG = math.pi / 180
TRUE_COEFFS = np.array([0.5, 2.8, -0.6, 0.4, -0.3]) * DEG


def _reading_of(bearing_rad: np.ndarray, corr_rad: float) -> np.ndarray:
    """The compass reading m whose corrected value m + dev(m) + corr is the bearing, the
    deviation written out from TRUE_COEFFS (A + B sin + C cos + D sin 2 + E cos 2), by fixed
    point iteration (the deviation's slope, under 0.07, makes it contract)."""
    a, b1, c, d, e = TRUE_COEFFS
    m = bearing_rad.copy()
    for _ in range(60):
        m = bearing_rad - corr_rad - (a + b1 * np.sin(m) + c * np.cos(m) + d * np.sin(2 * m)
                                      + e * np.cos(2 * m))
    return m
HEADING = StreamSpec("heading", "heading", (Column("heading_rad", "float64", "rad"),),
                     attrs={"reference": "magnetic"})
HAS_PYPROJ = importlib.util.find_spec("pyproj") is not None
HAS_PYGEOMAG = importlib.util.find_spec("pygeomag") is not None
AALBORG_UTM32 = (552000.0, 6322000.0)  # about 57.04 N 9.87 E


def stream(spec: StreamSpec, **cols) -> StreamInput:
    recs = {k: np.asarray(v, float) for k, v in cols.items()}
    recs["byte_end"] = np.arange(len(recs["t_s"]), dtype=np.int64)
    return StreamInput(f"x.{spec.name}", spec, recs, Mounting(), "x", dict(spec.attrs))


def table(rng, sigma_ref=0.9 * DEG, decl=0.0, conv=0.0):
    """The original's table: 36 compass headings in 10 deg steps, bearing sigma 0.9 deg."""
    h = np.arange(0, 360, 10) * DEG
    ref = h + decl + deviation_rad(h, TRUE_COEFFS) - conv + rng.normal(0, sigma_ref, len(h))
    return [(float(a), float(b)) for a, b in zip(np.degrees(h), np.degrees(ref) % 360,
                                                  strict=True)]


def test_fit_recovers_the_series_within_its_covariance():
    rng = np.random.default_rng(1)
    h = np.arange(0, 360, 10) * DEG
    obs = deviation_rad(h, TRUE_COEFFS) + rng.normal(0, 0.9 * DEG, len(h))
    coeffs, cov, resid = fit_deviation(h, obs, order=2)
    z = (coeffs - TRUE_COEFFS) / np.sqrt(np.diag(cov))
    assert np.all(np.abs(z) < 4)  # 5 normal deviates, each within 4 sigma
    # 36 evenly spread pairs: X^T X = diag(36, 18, 18, 18, 18), so sigma_A = s0 / 6
    assert math.sqrt(cov[0, 0]) == pytest.approx(np.std(resid, ddof=5) / 6, rel=1e-9)
    assert np.std(resid, ddof=5) == pytest.approx(0.9 * DEG, rel=0.3)  # chi2(31): 13 % rel sd


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=5, max_size=5), st.floats(0, 2 * math.pi))
def test_noiseless_fit_is_exact_and_wrap_safe(coeffs_deg, phase):
    coeffs = np.radians(coeffs_deg)
    h = (np.arange(12) * 30 * DEG + phase) % (2 * math.pi)
    # observed as (reference - compass) with both wrapped to [0, 2 pi): crosses 0/360
    ref = (h + deviation_rad(h, coeffs)) % (2 * math.pi)
    got, _, resid = fit_deviation(h, wrap_pi(ref - h), order=2)
    np.testing.assert_allclose(got, coeffs, atol=1e-12)
    assert np.max(np.abs(resid)) < 1e-12


def test_robust_fit_drops_lagging_pairs():
    rng = np.random.default_rng(8)
    h = np.arange(0, 360, 5) * DEG
    obs = deviation_rad(h, TRUE_COEFFS) + rng.normal(0, 0.5 * DEG, len(h))
    obs[[3, 20, 41]] += np.array([6.0, -5.0, 8.0]) * DEG  # the compass lagging after turns
    coeffs, _, _, kept = fit_deviation_robust(h, obs, order=2)
    assert np.flatnonzero(~kept).tolist() == [3, 20, 41]
    np.testing.assert_allclose(coeffs, TRUE_COEFFS, atol=0.3 * DEG)  # 0.5 deg / sqrt(69/2)
    plain, _, _, all_kept = fit_deviation_robust(h, obs, order=2, reject_sigma=0)
    assert all_kept.all() and np.max(np.abs(plain - TRUE_COEFFS)) > np.max(np.abs(coeffs -
                                                                                 TRUE_COEFFS))


def test_order_one_leaves_second_harmonics_zero():
    h = np.arange(0, 360, 20) * DEG
    coeffs, cov, _ = fit_deviation(h, deviation_rad(h, TRUE_COEFFS[:3]), order=1)
    np.testing.assert_allclose(coeffs, [*TRUE_COEFFS[:3], 0, 0], atol=1e-12)
    assert np.all(cov[3:] == 0) and np.all(cov[:, 3:] == 0)


def test_too_few_pairs_is_explained():
    with pytest.raises(ProcessingError, match="needs more than 5 pairs"):
        fit_deviation(np.array([0.0, 1.0, 2.0]), np.zeros(3), order=2)


def test_order_option_is_validated():
    _, problems = build_options(CompassDeviationOptions, {"order": 3})
    assert problems and problems[0].key == "options.order"


def test_plugin_from_table_with_declination_and_convergence():
    decl, conv = 1.446 * DEG, 0.4 * DEG
    opts = CompassDeviationOptions(pairs_deg=table(np.random.default_rng(2), decl=decl,
                                                   conv=conv),
                                   declination_rad=decl, convergence_source="option",
                                   convergence_rad=conv)
    cal = CompassDeviation(opts).calibrate(Context(name="compass"))
    z = (cal["coeffs_rad"] - TRUE_COEFFS) / np.sqrt(np.diag(cal["cov_coeffs_rad2"]))
    assert np.all(np.abs(z) < 4)
    assert cal["declination_rad"] == decl and cal["convergence_rad"] == conv
    # one pair per 10 deg: no sector has 10 readings, so sigma is the fit's residual RMS
    assert cal["sigma_heading_rad"] == pytest.approx(cal["residual_rms_rad"])
    # the chain applied to a compass reading gives the reference bearing back
    h = np.array([90.0 * DEG])
    expected = h + decl + deviation_rad(h, TRUE_COEFFS) - conv
    got = grid_bearing_rad(h, cal["coeffs_rad"], decl, conv)
    assert abs(wrap_pi(got - expected)[0]) < 0.6 * DEG  # 0.9 deg / sqrt(36 / 5) ~ 0.34 deg


def straight_legs(rng, compass_sigma_deg):
    """A vehicle driving 8 straight 30 m legs at 1 m/s, one per sector; RTK fixes at 1 Hz and a
    10 Hz compass with a sector-dependent spread (table 6.1 style)."""
    t_fix, e, n, t_c, h = [], [], [], [], []
    pos, t0 = np.zeros(2), 0.0
    for k, bearing in enumerate(np.arange(8) * 45 * DEG):
        ts = t0 + np.arange(31.0)
        legs = pos + np.outer(ts - t0, [math.sin(bearing), math.cos(bearing)])
        t_fix.append(ts)
        e.append(legs[:, 0] + rng.normal(0, 0.007, 31))
        n.append(legs[:, 1] + rng.normal(0, 0.007, 31))
        tc = t0 + np.arange(0.05, 30.0, 0.1)
        mag = bearing - deviation_rad(bearing, TRUE_COEFFS)  # decl = conv = 0 here
        t_c.append(tc)
        h.append(mag + rng.normal(0, compass_sigma_deg[k] * DEG, len(tc)))
        pos, t0 = legs[-1], t0 + 40.0  # 10 s to turn on the spot (no fixes then)
    return (np.concatenate(t_fix), np.concatenate(e), np.concatenate(n), np.concatenate(t_c),
            np.concatenate(h))


def test_plugin_from_compass_and_reference_track_gives_noise_per_direction():
    sig = [0.8, 0.4, 1.1, 1.6, 1.0, 0.7, 1.6, 0.7]  # table 6.1's spreads, deg
    t_fix, e, n, t_c, h = straight_legs(np.random.default_rng(3), sig)
    ref = Track(t_fix, np.stack([e, n, np.zeros_like(e)], 1), np.zeros((len(e), 3, 3)))
    ctx = Context(inputs={"heading": [stream(HEADING, t_s=t_c, heading_rad=h)],
                          "reference": [ref]}, name="compass")
    opts = CompassDeviationOptions(min_step_m=0.9, max_spread_rad=10 * DEG, min_per_sector=5)
    cal = CompassDeviation(opts).calibrate(ctx)
    z = (cal["coeffs_rad"] - TRUE_COEFFS) / np.sqrt(np.diag(cal["cov_coeffs_rad2"]))
    assert np.all(np.abs(z) < 4)
    assert len(cal["sigma_by_direction_rad"]) == 8
    # each pair: mean of 10 readings (sigma / sqrt 10) against a 1 m RTK bearing (0.57 deg);
    # the largest sector (1.6 deg) gives sqrt(0.51^2 + 0.57^2) = 0.76 deg, with 30 pairs a
    # 13 % standard error: 0.55-1.0 deg
    assert math.degrees(cal["sigma_heading_rad"]) == pytest.approx(0.76, abs=0.22)
    assert cal["sigma_heading_rad"] == max(cal["sigma_by_direction_rad"])
    mean = CompassDeviation(attrs.evolve(opts, sigma_statistic="mean")).calibrate(ctx)
    assert mean["sigma_heading_rad"] == pytest.approx(np.mean(cal["sigma_by_direction_rad"]))


def test_plugin_from_reference_heading_stream():
    rng = np.random.default_rng(4)
    t_ref = np.arange(0.0, 36.0) * 10.0  # a total station bearing every 10 s, turning 10 deg
    bearing = (np.arange(36) * 10 * DEG)
    t_c = np.arange(0.0, 360.0, 0.1)
    true_b = np.floor(t_c / 10.0) * 10 * DEG
    h = true_b - deviation_rad(true_b, TRUE_COEFFS) + rng.normal(0, 0.3 * DEG, len(t_c))
    ref_spec = StreamSpec("bearing", "heading", (Column("heading_rad", "float64", "rad"),),
                          attrs={"reference": "grid"})
    ctx = Context(inputs={"heading": [stream(HEADING, t_s=t_c, heading_rad=h)],
                          "reference": [stream(ref_spec, t_s=t_ref + 0.02, heading_rad=bearing)]})
    cal = CompassDeviation().calibrate(ctx)
    np.testing.assert_allclose(cal["coeffs_rad"], TRUE_COEFFS, atol=4 * 0.3 * DEG / 3)


def test_no_pairs_is_explained():
    with pytest.raises(ProcessingError, match="give pairs_deg"):
        CompassDeviation().calibrate(Context(name="compass"))


def test_interval_circular_mean_counts_and_wraps():
    t = np.array([0.1, 0.2, 0.3, 1.5, 1.6])
    a = np.radians([350.0, 10.0, 0.0, 90.0, 90.0])
    mean, count, res = interval_circular_mean(t, a, np.array([0.0, 1.0, 2.0, 3.0]))
    assert count.tolist() == [0, 3, 2, 0]
    assert abs(wrap_pi(mean[1])) < 1e-12 and mean[2] == pytest.approx(math.pi / 2)
    assert mean[3] == pytest.approx(math.pi / 2)  # no reading: the last one
    assert res[1] == pytest.approx((1 + 2 * math.cos(10 * DEG)) / 3)


@pytest.mark.skipif(not HAS_PYPROJ, reason="pyproj not installed (extra `geo`)")
def test_convergence_from_pyproj_sign_and_size():
    import pyproj

    gamma = meridian_convergence_rad("EPSG:25832", *AALBORG_UTM32)
    lon, lat = pyproj.Transformer.from_crs("EPSG:25832", "EPSG:4326",
                                           always_xy=True).transform(*AALBORG_UTM32)
    # east of the central meridian (9 E) in the north, grid north lies east of true north:
    # gamma ~ (lon - 9 deg) sin(lat) (Snyder eq. 8-17, first term)
    assert gamma == pytest.approx(math.radians((lon - 9.0) * math.sin(math.radians(lat))),
                                  rel=0.01)
    factors = pyproj.Proj("EPSG:25832").get_factors(lon, lat)
    assert abs(gamma) == pytest.approx(math.radians(abs(factors.meridian_convergence)),
                                       rel=1e-4)
    site = Site(crs="EPSG:25832", start_enu_m=(*AALBORG_UTM32, 0.0))
    cal = CompassDeviation(CompassDeviationOptions(pairs_deg=table(np.random.default_rng(5))))
    assert cal.calibrate(Context(site=site))["convergence_rad"] == pytest.approx(gamma)
    # the original's grid and site: KP2000 Jutland (EPSG:2196) at Aalborg University's
    # parking lots (57.02 N 9.99 E): "0.4 deg at the test site" (spec 3)
    e, n = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:2196", always_xy=True).transform(
        9.99, 57.02)
    assert math.degrees(meridian_convergence_rad("EPSG:2196", e, n)) == pytest.approx(0.4,
                                                                                    abs=0.05)
    # a local grid has no meridians: its north is true north
    assert cal.calibrate(Context())["convergence_rad"] == 0.0


@pytest.mark.skipif(not (HAS_PYPROJ and HAS_PYGEOMAG), reason="pyproj/pygeomag not installed "
                    "(extra `geo`)")
def test_declination_from_the_world_magnetic_model():
    site = Site(crs="EPSG:25832", start_enu_m=(*AALBORG_UTM32, 0.0))
    opts = CompassDeviationOptions(pairs_deg=table(np.random.default_rng(6)),
                                   declination_source="wmm", decimal_year=2026.0)
    cal = CompassDeviation(opts).calibrate(Context(site=site))
    # Aalborg: 1.45 deg E in 2009 (spec 3), rising about 0.15 deg a year since: 4-5 deg E in 2026
    assert 3.5 < math.degrees(cal["declination_rad"]) < 5.5
    assert "WMM" in cal.attrs["declination"]
    # the original's date: it used 1.446 deg at Aalborg (spec 3); WMM 2010 gives 1.43 deg
    site = Site(crs="EPSG:25832", start_enu_m=(556000.0, 6322000.0, 0.0))  # 57.04 N 9.92 E
    lon, lat = site_lonlat_deg(site)
    assert math.degrees(declination_wmm_rad(lon, lat, 0.0, 2009.5)) == pytest.approx(1.446,
                                                                                  abs=0.05)


def test_wmm_without_a_location_is_explained():
    opts = CompassDeviationOptions(pairs_deg=table(np.random.default_rng(7)),
                                   declination_source="wmm")
    with pytest.raises(ProcessingError, match="needs the site's location"):
        CompassDeviation(opts).calibrate(Context())


# --- through the simulator and the pipeline ----------------------------------------------------

SCENARIO = """
name = "CompassCalibration"
description = "8 straight legs of 12 m, one per 45 deg, for the compass deviation"
seed = 5
route = [
{legs}
]

[site]
crs = "EPSG:25832"
start_e_m = 559000.0
start_n_m = 6319500.0
start_heading_deg = 0.0

[motion]
static_s = 5.0

[instruments.compass]
plugin = "azimuth1000"

[instruments.gps]
plugin = "gps500"
"""

SPEC = """
version = 1
[site]
crs = "EPSG:25832"
start_e_m = 559000.0
start_n_m = 6319500.0
[instruments.compass]
plugin = "azimuth1000"
[instruments.gps]
plugin = "gps500"
[calibration.compass]
plugin = "compass_deviation"
inputs = ["compass.heading", "gps.grid"]
options = {{ declination_rad = {decl}, min_per_sector = 5 }}
"""


@pytest.mark.skipif(not HAS_PYPROJ, reason="pyproj not installed (extra `geo`)")
def test_pipeline_calibration_drive_recovers_the_simulated_deviation(tmp_path):
    pytest.importorskip("ns1002_core.sim", reason="the simulator is not available")
    import h5py

    from ns1002_core.pipeline import run
    from ns1002_core.sim.record import simulate
    from ns1002_core.sim.scenario import parse_scenario

    legs = ",\n".join(["{go = 12.0, speed_mps = 1.0}, {turn = 45.0, rate_dps = 15.0}"] * 8)
    session = simulate(parse_scenario(SCENARIO.format(legs=legs)), tmp_path / "cal.h5", seed=5)
    with h5py.File(session) as f:  # the truth: read by the test, never by processing
        truth = f["truth"]
        coeffs = truth["errors/compass/deviation_coeffs_rad"][()]
        decl, conv = truth.attrs["declination_rad"], truth.attrs["convergence_rad"]
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.format(decl=float(decl)))
    cal = run(spec, session, out_dir=tmp_path / "out").calibration["compass"]
    assert cal["convergence_rad"] == pytest.approx(conv, abs=2e-4)  # pyproj vs the simulator
    # about 90 one-metre steps: RTK bearing 0.57 deg, compass mean 0.3 deg; each coefficient
    # then has sigma ~0.13 deg; the fitted covariance says the same within a factor 2
    sigma = np.sqrt(np.diag(cal["cov_coeffs_rad2"]))
    assert np.all(sigma < 0.3 * DEG)
    assert np.all(np.abs(cal["coeffs_rad"] - coeffs) < np.maximum(4 * sigma, 0.15 * DEG))
    # noise per direction, 8 sectors of ~11 pairs: a pair is the mean of 10 readings with
    # table 6.1's spread (up to 1.6 deg: 0.51 deg) against a 1 m RTK bearing (0.57 deg), so
    # 0.76 deg in the worst sectors; the maximum of 8 sample sigmas of 11 values: 0.5-1.3 deg
    assert len(cal["sigma_by_direction_rad"]) == 8
    assert 0.5 * DEG < cal["sigma_heading_rad"] < 1.3 * DEG


# --- jointly with the gyro ---------------------------------------------------------------------

INERTIAL = StreamSpec("inertial", "inertial", (
    Column("gyro_radps", "float64", "rad/s", shape=(3,)),
    Column("accel_mps2", "float64", "m/s^2", shape=(3,))))
GRID = StreamSpec("grid", "grid_position", (Column("e_m", "float64", "m"),
                                            Column("n_m", "float64", "m"),
                                            Column("u_m", "float64", "m"),
                                            Column("quality", "int64")))


def hand_deviation_deg(h_rad):
    """The compass's deviation in this test, to ADD to its reading h (written out here, not
    the plugin's series function)."""
    return (0.2 + 3.6 * np.sin(h_rad) - 1.2 * np.cos(h_rad) + 0.4 * np.sin(2 * h_rad)
            + 0.3 * np.cos(2 * h_rad))


def _calibrate_swing(heading, grid, imu, decl: float, conv: float):
    """compass_deviation over a swing drive's streams, declination and convergence given."""
    ctx = Context(inputs={"heading": [heading], "reference": [grid], "gyro": [imu]},
                  site=Site("local", (552000.0, 6322000.0, 0.0)), name="cal")
    return CompassDeviation(CompassDeviationOptions(
        declination_rad=decl, convergence_source="option", convergence_rad=conv)
    ).calibrate(ctx)


def swing_drive(rng, decl, conv):
    """A 36-gon drive: 12 s straight at 0.5 m/s per grid heading 0, 10, ..., 350 deg, turns of
    10 deg at 10 deg/s on the spot. Gyro at 100 Hz with a 0.05 deg/s bias and the IMU400CC's
    2.25 deg/sqrt(h) random walk; compass at 10 Hz with 1 deg white noise; fixes at 1 Hz with
    7 mm per axis."""
    leg_s, turn_s = 12.0, 1.0
    t_g = np.arange(0.0, 36 * (leg_s + turn_s), 0.01)
    phase = np.mod(t_g, leg_s + turn_s)
    rate = np.where(phase >= leg_s, math.radians(10.0), 0.0)  # turning after each leg
    psi = np.concatenate([[0.0], np.cumsum(rate[:-1] * 0.01)])
    speed = np.where(phase < leg_s, 0.5, 0.0)
    e = np.concatenate([[0.0], np.cumsum((speed * np.sin(psi))[:-1] * 0.01)])
    n = np.concatenate([[0.0], np.cumsum((speed * np.cos(psi))[:-1] * 0.01)])
    gyro = np.zeros((len(t_g), 3))
    gyro[:, 2] = rate + math.radians(0.05) + rng.normal(0, math.radians(2.25 / 60) / 0.1,
                                                        len(t_g))
    accel = np.tile([0.0, 0.0, -9.81], (len(t_g), 1))
    t_c = np.arange(0.05, t_g[-1], 0.1)
    grid = np.interp(t_c, t_g, psi)
    m = grid - decl + conv
    for _ in range(30):  # the reading whose corrected value is the grid heading
        m = grid - decl + conv - np.radians(hand_deviation_deg(m))
    reading = np.mod(m + rng.normal(0, DEG, len(t_c)), 2 * math.pi)
    t_f = np.arange(0.0, t_g[-1], 1.0)
    fe = np.interp(t_f, t_g, e) + 552000.0 + rng.normal(0, 0.007, len(t_f))
    fn = np.interp(t_f, t_g, n) + 6322000.0 + rng.normal(0, 0.007, len(t_f))
    return (stream(HEADING, t_s=t_c, heading_rad=reading),
            stream(GRID, t_s=t_f, e_m=fe, n_m=fn, u_m=np.zeros(len(t_f)),
                   quality=np.full(len(t_f), 3)),
            StreamInput("imu.inertial", INERTIAL, {"t_s": t_g, "gyro_radps": gyro,
                                                   "accel_mps2": accel}, Mounting(), "imu"))


def test_joint_fit_with_the_gyro_recovers_a_hand_written_deviation():
    """Per leg about 85 settled compass readings of 1 deg (0.11 deg) and 8 fixes over 3.5 m
    (a line's bearing: 7 mm / sqrt(sum s^2) = 0.12 deg): 0.16 deg per leg, so the curve at a
    heading is known to about 0.16 x sqrt(5 / 36) = 0.06 deg; its worst heading stays under
    4 of those, and the stated sigma is that size and covers the error (4 sigma)."""
    decl, conv = 1.446 * DEG, 0.815 * DEG
    h = np.radians(np.arange(0.0, 360.0, 1.0))
    worst = []
    for seed in range(3):
        heading, grid, imu = swing_drive(np.random.default_rng(seed), decl, conv)
        ctx = Context(inputs={"heading": [heading], "reference": [grid], "gyro": [imu]},
                      site=Site("local", (552000.0, 6322000.0, 0.0)), name="cal")
        cal = CompassDeviation(CompassDeviationOptions(
            declination_rad=decl, convergence_source="option", convergence_rad=conv)
        ).calibrate(ctx)
        assert cal.attrs["method"] == "joint with the gyro" and cal.attrs["n_legs"] >= 34
        fitted = np.degrees(design(h) @ cal["coeffs_rad"])
        err = np.abs(fitted - hand_deviation_deg(h))
        sigma = np.degrees(cal["sigma_deviation_by_heading_rad"])
        assert 0.02 < sigma.max() < 0.15
        # the noise per direction is of single readings (1 deg here), not of leg means: the
        # largest of 8 sectors of about 380 readings each lies within 15 % (3.6 % each)
        assert cal["sigma_heading_rad"] == pytest.approx(DEG, rel=0.15)
        assert np.all(err <= 4 * sigma + 1e-3)
        worst.append(err.max())
    assert max(worst) < 0.25


def design(h):
    return np.stack([np.ones_like(h), np.sin(h), np.cos(h), np.sin(2 * h), np.cos(2 * h)], 1)


def test_deviation_sigma_is_the_propagated_covariance():
    from ns1002_plugins.calibration.compass_deviation import deviation_sigma_rad

    cov = np.diag([1.0, 4.0, 9.0, 16.0, 25.0]) * 1e-6
    # at h = 0 the row is [1, 0, 1, 0, 1]; at 90 deg [1, 1, 0, 0, -1]
    np.testing.assert_allclose(deviation_sigma_rad(np.array([0.0, math.pi / 2]), cov),
                               np.sqrt([1e-6 + 9e-6 + 25e-6, 1e-6 + 4e-6 + 25e-6]), rtol=1e-9)


def test_sectors_with_fewer_than_min_count_readings_are_left_out():
    # (mutation testing.) 10 readings at north, 9 at east, 8 sectors: only north has the
    # default min_count = 10; its sigma is the sample standard deviation of its residuals
    north = np.array([-2.0, -1.0, 0.0, 1.0, 2.0, -2.0, -1.0, 0.0, 1.0, 2.0]) * DEG
    heading = np.concatenate([np.full(10, 10.0), np.full(9, 90.0)]) * DEG
    resid = np.concatenate([north, np.full(9, 0.5 * DEG)])
    centre, sigma, count = sigma_by_direction(heading, resid)
    assert centre.tolist() == [0.0] and count.tolist() == [10]
    # sum of squares 2 x (4 + 1 + 0 + 1 + 4) = 20 deg^2 over 9: sqrt(20 / 9) deg
    assert sigma[0] == pytest.approx(math.sqrt(20 / 9) * DEG, rel=1e-12)


def test_the_decimal_year_lies_within_this_year():
    # the WMM's date: year + the elapsed fraction of it, so in [year, year + 1)
    import datetime as dt

    from ns1002_plugins.calibration import compass_deviation as cd

    year = dt.datetime.now(dt.UTC).year
    assert year <= cd._decimal_year_now() < year + 1


def test_a_drive_without_a_step_gives_no_pairs():
    # standing still: no step of min_step_m, no pair, empty arrays (not one garbage pair)
    from ns1002_plugins.calibration import compass_deviation as cd

    t = np.arange(10.0)
    out = cd._bearing_steps(t, np.zeros(10), t, np.zeros(10), np.zeros(10), 1.0, 0.1)
    assert [a.shape for a in out] == [(0,)] * 4  # headings, bearings, step starts, ends


def _turning_compass():
    """A compass read once a second over 0..369 s, turning 10 deg every 10 s, noise-free:
    the times, the readings and the grid bearing reference's spec. Each reading is the one
    whose corrected value h + deviation(h) is the true bearing (spec 7.3's series, written
    out here, solved by fixed-point iteration)."""
    t_c = np.arange(0.0, 370.0)
    true_b = np.floor(t_c / 10.0) * 10 * DEG
    h = true_b.copy()
    a, b, c, d, e = TRUE_COEFFS
    for _ in range(30):
        h = true_b - (a + b * np.sin(h) + c * np.cos(h) + d * np.sin(2 * h) + e * np.cos(2 * h))
    ref_spec = StreamSpec("bearing", "heading", (Column("heading_rad", "float64", "rad"),),
                          attrs={"reference": "grid"})
    return t_c, h, ref_spec


def test_each_reference_bearing_pairs_with_the_nearest_compass_reading():
    # a compass read once a second, turning 10 deg every 10 s; each total-station bearing is
    # taken 0.3 s before the turn's first reading (10 k s), so its nearest reading is the
    # one after it (0.3 s away), not the one before (0.7 s away, 10 deg behind). Noise-free:
    # the fit is the hand-written deviation to rounding
    k = np.arange(1, 37)
    t_c, h, ref_spec = _turning_compass()
    ctx = Context(inputs={"heading": [stream(HEADING, t_s=t_c, heading_rad=h)],
                          "reference": [stream(ref_spec, t_s=10.0 * k - 0.3,
                                               heading_rad=(10 * k * DEG) % (2 * np.pi))]})
    cal = CompassDeviation(CompassDeviationOptions(max_gap_s=1.0)).calibrate(ctx)
    np.testing.assert_allclose(cal["coeffs_rad"], TRUE_COEFFS, atol=1e-6 * DEG)


def test_a_reference_bearing_exactly_max_gap_s_from_a_reading_is_paired():
    # as above, but each bearing is taken 0.25 s after a reading (exact in binary) and
    # max_gap_s = 0.25: "within max_gap_s" includes the limit, so every bearing is paired
    k = np.arange(1, 37)
    t_c, h, ref_spec = _turning_compass()
    ctx = Context(inputs={"heading": [stream(HEADING, t_s=t_c, heading_rad=h)],
                          "reference": [stream(ref_spec, t_s=10.0 * k + 0.25,
                                               heading_rad=(10 * k * DEG) % (2 * np.pi))]})
    cal = CompassDeviation(CompassDeviationOptions(max_gap_s=0.25)).calibrate(ctx)
    np.testing.assert_allclose(cal["coeffs_rad"], TRUE_COEFFS, atol=1e-6 * DEG)


def test_a_typed_in_table_needs_no_input_stream():
    # pairs_deg alone (the original's prism table): the spec checks without any instrument
    from pathlib import Path

    from ns1002_core.spec import check_spec_text

    text = ('version = 1\n[calibration.dev]\nplugin = "compass_deviation"\n'
            'options = { pairs_deg = [[0, 1], [90, 92], [180, 183], [270, 274], [45, 46], '
            '[135, 137], [225, 228], [315, 319]] }\n')
    spec, problems = check_spec_text(text, Path("table.toml"))
    assert problems == [] and spec.calibration["dev"].inputs == ()


def test_a_joint_fit_over_too_few_legs_is_explained():
    # the first five legs of the swing drive: an order-2 series (5 coefficients) with the
    # gyro's unknown start heading needs more than 1 + 2 * 2 = 5 legs
    decl, conv = 1.446 * DEG, 0.815 * DEG
    heading, grid, imu = swing_drive(np.random.default_rng(0), decl, conv)

    def cut(s, t_max=5 * 13.0 - 0.5):
        sel = np.asarray(s.records["t_s"]) < t_max
        return attrs.evolve(s, records={k: np.asarray(v)[sel] for k, v in s.records.items()})

    ctx = Context(inputs={"heading": [cut(heading)], "reference": [cut(grid)],
                          "gyro": [cut(imu)]}, site=Site("local", (552000.0, 6322000.0, 0.0)),
                  name="cal")
    with pytest.raises(ProcessingError, match=r"only 5 straight legs.*needs more than 5"):
        CompassDeviation(CompassDeviationOptions(
            declination_rad=decl, convergence_source="option", convergence_rad=conv)
        ).calibrate(ctx)


# --- seed 22's survivors (tools/mutation.py, docs/testing.md) ------------------------------

def test_the_joint_fit_takes_a_gyro_drift_with_knots_every_drift_knot_s():
    # 21 noise-free legs over 100 s (one per 5 s, headings 17 deg apart): the gyro heading is
    # the grid heading less an offset and a drift that is piecewise linear with corners at
    # 0, 20, ..., 100 s, the knots of drift_knot_s = 20 s; so the fit is exact to round-off,
    # while other knots could not follow the corners
    from ns1002_plugins.calibration.compass_deviation import fit_deviation_gyro

    t = np.arange(0.0, 101.0, 5.0)
    b = np.radians(17.0 * np.arange(21)) % (2 * np.pi)  # grid bearing of each leg
    corr = 0.02  # declination - convergence
    m = _reading_of(b, corr)
    drift = np.interp(t, np.arange(0.0, 101.0, 20.0),
                      np.radians([0.0, 0.4, -0.3, 0.5, 0.1, -0.6]))
    g = b - 0.7 - drift
    fit = fit_deviation_gyro(m, b, g, t, corr, drift_knot_s=20.0)
    np.testing.assert_allclose(fit["coeffs_rad"], TRUE_COEFFS, atol=1e-9)
    assert np.all(fit["kept"])


def test_steps_of_the_bearing_pairs_start_at_the_last_kept_position():
    # a reference driving due north in 0.1 m steps: with min_step_m = 0.5 every 5th position
    # starts a step (0, 5, 10, ...), each 0.5 m from the one before, bearing 0
    from ns1002_plugins.calibration import compass_deviation as cd

    n_pos = np.arange(0, 31) * 0.1
    t = np.arange(31.0)
    _, bearing, t0, t1 = cd._bearing_steps(t, np.zeros(31), t, np.zeros(31), n_pos, 0.5,
                                              0.1)
    np.testing.assert_array_equal(t0, [0.0, 5.0, 10.0, 15.0, 20.0, 25.0])
    np.testing.assert_array_equal(t1, [5.0, 10.0, 15.0, 20.0, 25.0, 30.0])
    np.testing.assert_allclose(bearing, 0.0, atol=1e-12)


def test_a_joint_drive_ending_on_a_leg_keeps_it_and_its_readings_fill_every_sector():
    # the swing drive cut 10 s into its 36th leg (no turn after it): that leg still counts,
    # up to 0.5 s before the data end; and the noise per direction is over the readings'
    # headings on [0, 2 pi): all eight 45-degree sectors, centred on 0, 45, ... 315 deg
    decl, conv = 1.446 * DEG, 0.815 * DEG
    heading, grid, imu = swing_drive(np.random.default_rng(1), decl, conv)

    def cut(s, t_max=35 * 13.0 + 10.0):
        sel = np.asarray(s.records["t_s"]) < t_max
        return attrs.evolve(s, records={k: np.asarray(v)[sel] for k, v in s.records.items()})

    ctx = Context(inputs={"heading": [cut(heading)], "reference": [cut(grid)],
                          "gyro": [cut(imu)]}, site=Site("local", (552000.0, 6322000.0, 0.0)),
                  name="cal")
    cal = CompassDeviation(CompassDeviationOptions(
        declination_rad=decl, convergence_source="option", convergence_rad=conv)
    ).calibrate(ctx)
    assert cal.attrs["n_legs"] == 36
    np.testing.assert_allclose(cal["sector_centre_rad"], np.radians(np.arange(0.0, 360.0, 45.0)),
                               atol=1e-12)
    # (seed 28.) the legs at grid 300-330 deg read 303-332 deg magnetic (less declination
    # and deviation: swing_drive's fixed point), 5 deg or more (5 sigma of the compass
    # noise) inside the sector of 315 deg (292.5-337.5): it holds at least their 4 x 75
    # readings (each leg has about 85 settled ones), whole turns taken off at 360 deg only
    assert cal["sector_count"][7] >= 4 * 75


# --- seed 23's survivors (tools/mutation.py, docs/testing.md) ------------------------------

def test_each_pairs_deviation_is_the_bearing_less_reading_and_corrections():
    # a typed-in table with declination 1.446 deg and convergence 0.4 deg (grid north): the
    # stored deviation of a pair is b - h - (decl - conv), written out from the table here;
    # convergence_source = "option" without a value means 0
    decl, conv = 1.446 * DEG, 0.4 * DEG
    pairs = table(np.random.default_rng(9), decl=decl, conv=conv)
    h, b = (np.radians(np.array(pairs)[:, i]) for i in (0, 1))
    cal = CompassDeviation(CompassDeviationOptions(
        pairs_deg=pairs, declination_rad=decl, convergence_source="option",
        convergence_rad=conv)).calibrate(Context(name="compass"))
    want = np.remainder(b - h - (decl - conv) + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(cal["pair_deviation_rad"], want, atol=1e-12)
    bare = CompassDeviation(CompassDeviationOptions(
        pairs_deg=pairs, convergence_source="option")).calibrate(Context(name="compass"))
    assert bare["convergence_rad"] == 0.0 and bare["declination_rad"] == 0.0


# --- seed 24's survivors and sample 5's open ones (tools/mutation.py, docs/testing.md) ----

def test_a_leg_with_exactly_three_fixes_gives_a_bearing():
    # the swing drive with its fixes thinned to three per leg, 5, 6 and 7 s into each 12 s
    # leg (inside the leg's window: 3 s settle after the turn, 0.5 s before the next): three
    # fixes 0.5 m apart are a line, so every one of the 36 legs counts
    decl, conv = 1.446 * DEG, 0.815 * DEG
    heading, grid, imu = swing_drive(np.random.default_rng(2), decl, conv)
    sel = np.isin(np.mod(np.asarray(grid.records["t_s"]), 13.0), [5.0, 6.0, 7.0])
    grid = attrs.evolve(grid, records={k: np.asarray(v)[sel] for k, v in grid.records.items()})
    cal = _calibrate_swing(heading, grid, imu, decl, conv)
    assert cal.attrs["n_legs"] == 36


def test_the_joint_fits_group_sigmas_estimate_the_simulated_noise():
    # 200 legs, compass leg means with 0.3 deg white noise, bearings with 0.1 deg, one drift
    # knot interval: each group's variance component (its residual square sum over its share
    # of the redundancy, about 200 - 6 and 200 - 2) is an unbiased estimate of its noise; a
    # sigma from about 195 degrees of freedom has a relative sigma of 1 / sqrt(2 x 195) = 5 %,
    # so 4 of those (20 %) bound it; a redundancy off by the parameters' count (n // trace
    # instead of n - trace) would make it 2.3 times too large
    from ns1002_plugins.calibration.compass_deviation import fit_deviation_gyro

    rng = np.random.default_rng(5)
    n = 200
    t = np.arange(n) * 5.0
    b = rng.uniform(0, 2 * np.pi, n)
    corr = 0.02
    m = _reading_of(b, corr)
    g = b - 0.7 - np.radians(0.5) * t / t[-1]
    fit = fit_deviation_gyro(m + rng.normal(0, 0.3 * DEG, n), b + rng.normal(0, 0.1 * DEG, n),
                             g, t, corr, drift_knot_s=1e6, reject_sigma=0.0)
    assert fit["sigma_compass_rad"] == pytest.approx(0.3 * DEG, rel=0.2)
    assert fit["sigma_bearing_rad"] == pytest.approx(0.1 * DEG, rel=0.2)


def test_a_leg_whose_compass_readings_spread_is_left_out_of_the_joint_fit():
    # the swing drive with one leg's readings alternately 8 deg either side (their circular
    # mean unchanged, their spread sqrt(-2 ln cos 8 deg) = 8.0 deg > max_spread_rad = 3 deg):
    # that leg is dropped, 35 of the 36 remain
    decl, conv = 1.446 * DEG, 0.815 * DEG
    heading, grid, imu = swing_drive(np.random.default_rng(3), decl, conv)
    t = np.asarray(heading.records["t_s"])
    leg = np.flatnonzero((t > 13.0 * 10) & (t < 13.0 * 10 + 12.0))  # the 11th leg
    h = np.array(heading.records["heading_rad"], float)
    h[leg] += np.where(np.arange(len(leg)) % 2 == 0, 8.0, -8.0) * DEG
    heading = attrs.evolve(heading, records={**heading.records, "heading_rad": h})
    cal = _calibrate_swing(heading, grid, imu, decl, conv)
    assert cal.attrs["n_legs"] == 35


@pytest.mark.parametrize("with_quality", [False, True])
def test_grid_positions_without_a_quality_filter_are_all_used(with_quality):
    # the straight legs' fixes as a grid-position stream: without a quality column the
    # default filter (RTK fixed) has nothing to read, and with qualities = () a column is
    # not read: either way every fix is used, the same pairs as the fixes as a track
    sig = [0.8, 0.4, 1.1, 1.6, 1.0, 0.7, 1.6, 0.7]
    t_fix, e, n, t_c, h = straight_legs(np.random.default_rng(3), sig)
    opts = CompassDeviationOptions(min_step_m=0.9, max_spread_rad=10 * DEG, min_per_sector=5)
    head = stream(HEADING, t_s=t_c, heading_rad=h)
    ref = Track(t_fix, np.stack([e, n, np.zeros_like(e)], 1), np.zeros((len(e), 3, 3)))
    want = CompassDeviation(opts).calibrate(Context(inputs={"heading": [head],
                                                            "reference": [ref]}))
    cols = {"t_s": t_fix, "e_m": e, "n_m": n, "u_m": np.zeros_like(e)}
    spec = StreamSpec("grid", "grid_position", tuple(
        Column(c, "float64", "m") for c in ("e_m", "n_m", "u_m")))
    if with_quality:
        cols["quality"], spec, opts = (np.ones(len(e)), GRID,
                                       attrs.evolve(opts, qualities=()))
    got = CompassDeviation(opts).calibrate(Context(inputs={"heading": [head],
                                                           "reference": [stream(spec, **cols)]}))
    assert len(want["pair_deviation_rad"]) >= 8 * 20
    np.testing.assert_array_equal(got["pair_deviation_rad"], want["pair_deviation_rad"])


def test_the_bearing_rejection_floor_is_a_third_of_the_groups_sigma():
    # 41 noise-free legs, one drift interval, exact compass; bearing errors of c, 1.4 c and
    # 3 c on four legs each, {3, 4, 36, 37}, {10, 11, 29, 30}, {16, 17, 23, 24} with signs
    # (+, -, -, +): each set sums to 0 and to 0 against the leg times, so it is orthogonal to
    # the offset and drift columns and the residuals are the errors exactly. 29 residuals
    # are 0, so the robust sigma is 0 and the rejection bound is 3 x s_b / 3 = s_b, with
    # s_b^2 = 4 c^2 (1 + 1.4^2 + 3^2) / r and the bearings' redundancy r between 39 and 40:
    # s_b = 1.094 .. 1.108 c. One round keeps the c legs and drops the 1.4 c and 3 c ones
    # (a floor of s_b / 4 would drop the c legs too, s_b / 2 keep the 1.4 c ones): the
    # offset, and so the constant A, is the mean of 33 bearings, var(A) = s_b^2 / 33 (the
    # exact compass pins A - p0 and the drift)
    from ns1002_plugins.calibration.compass_deviation import fit_deviation_gyro

    n = 41
    t = np.arange(n) * 5.0
    b = np.radians(17.0 * np.arange(n)) % (2 * np.pi)
    corr = 0.02
    m = _reading_of(b, corr)
    g = b - 0.7 - np.radians(0.5) * t / t[-1]
    c = 0.5 * DEG
    err = np.zeros(n)
    for k, size in ((3, c), (10, 1.4 * c), (16, 3.0 * c)):
        err[[k, n - 1 - k]], err[[k + 1, n - 2 - k]] = size, -size
    fit = fit_deviation_gyro(m, b + err, g, t, corr, drift_knot_s=1e6, rounds=1)
    s_b, s2 = fit["sigma_bearing_rad"], 4 * (1 + 1.4**2 + 3.0**2)
    assert c * math.sqrt(s2 / 40) <= s_b <= c * math.sqrt(s2 / 39)
    assert fit["cov_coeffs_rad2"][0, 0] == pytest.approx(s_b**2 / 33, rel=1e-6)
    np.testing.assert_allclose(fit["coeffs_rad"], TRUE_COEFFS, atol=1e-12)


# --- sample 6's survivors (seed 26; tools/mutation.py, docs/testing.md) --------------------

@pytest.mark.skipif(not (HAS_PYPROJ and HAS_PYGEOMAG), reason="pyproj/pygeomag not installed "
                    "(extra `geo`)")
def test_each_wmm_model_covers_five_years_and_a_later_date_is_extrapolated_with_a_warning(
        caplog):
    # WMM 2025 covers 2025.0 up to (not including) 2030.0: half a year either side of its end
    lon, lat = 9.92, 57.04
    declination_wmm_rad(lon, lat, 0.0, 2029.5)
    assert "outside WMM" not in caplog.text
    declination_wmm_rad(lon, lat, 0.0, 2030.5)
    assert "2030.50 is outside WMM 2025's five years" in caplog.text


def test_the_joint_fits_pairs_are_the_legs_bearing_less_reading_and_corrections():
    # each leg's stored deviation is its bearing from the fixes less its compass mean and
    # decl - conv: the hand-written deviation at that heading, to the leg's 0.16 deg (compass
    # mean 0.11 deg, fix line 0.12 deg), here within 4 of those
    decl, conv = 1.446 * DEG, 0.815 * DEG
    heading, grid, imu = swing_drive(np.random.default_rng(4), decl, conv)
    cal = _calibrate_swing(heading, grid, imu, decl, conv)
    h = np.asarray(cal["pair_heading_rad"])
    assert len(h) >= 34 and np.all((h >= 0) & (h < 2 * np.pi))
    err = np.degrees(np.asarray(cal["pair_deviation_rad"])) - hand_deviation_deg(h)
    assert np.max(np.abs(err)) < 0.65


# --- sample 10's survivors (seed 30; tools/mutation.py, docs/testing.md) -------------------

@pytest.mark.skipif(not HAS_PYGEOMAG, reason="pygeomag not installed (extra `geo`)")
def test_the_wmm_declination_takes_the_height_in_km():
    # WMM's altitude is in km above the ellipsoid: 1000 m is alt = 1 km, pygeomag's own
    # answer for it (4.45891 deg at 57.04 N 9.92 E in mid-2026, 0.0024 deg less than at 0 m;
    # a 0.1 % error in the height moves it by 2e-6 deg, over the 1e-9 deg asked)
    from pygeomag import GeoMag

    want = GeoMag(base_year=2025).calculate(glat=57.04, glon=9.92, alt=1.0, time=2026.5).d
    got = math.degrees(declination_wmm_rad(9.92, 57.04, 1000.0, 2026.5))
    assert got == pytest.approx(want, abs=1e-9)


# --- sample 12's survivors (seed 32; tools/mutation.py, docs/testing.md) -------------------

def test_a_pair_exactly_reject_sigma_robust_sigmas_off_is_kept():
    # docs/dr_ak.md: pairs whose residual EXCEEDS reject_sigma robust sigmas are dropped.
    # 36 pairs with 0.5 deg of noise and pair 7 off by 2.5 deg more (4.5 robust sigmas, the
    # largest residual); reject_sigma set so that reject_sigma x 1.4826 MAD is that residual
    # to the bit: the pair lies on the bound and is kept (one ulp less drops it alone)
    from ns1002_core.nav.compass import deviation_rad as dev

    h = np.arange(0, 360, 10) * DEG
    d = dev(h, TRUE_COEFFS) + np.random.default_rng(12).normal(0, 0.5 * DEG, 36)
    d[7] += 2.5 * DEG
    d = wrap_pi(d)
    coeffs, _, _ = fit_deviation(h, d, 2)  # the first round: all pairs
    r = wrap_pi(d - dev(h, coeffs))
    scale = 1.4826 * np.median(np.abs(r - np.median(r)))
    worst = float(np.abs(r[7]))
    assert worst == np.abs(r).max() and 4.0 < worst / scale < 5.0
    rs = worst / scale
    for _ in range(8):  # the product to the bit
        rs = (np.nextafter(rs, np.inf) if rs * scale < worst
              else np.nextafter(rs, -np.inf) if rs * scale > worst else rs)
    assert rs * scale == worst
    assert fit_deviation_robust(h, d, 2, reject_sigma=rs)[3].all()
    kept = fit_deviation_robust(h, d, 2, reject_sigma=float(np.nextafter(rs, 0.0)))[3]
    assert np.flatnonzero(~kept).tolist() == [7]


@pytest.mark.parametrize("missing", ["e_m", "n_m"])
def test_a_reference_fix_missing_one_coordinate_is_left_out(missing):
    # the straight legs' fixes as a grid-position stream whose first fix lacks its east or
    # its north (NaN): it is dropped as a whole, so the pairs are those of the fixes without
    # it (were it kept, every step from it would be NaN long: no pair at all)
    sig = [0.8, 0.4, 1.1, 1.6, 1.0, 0.7, 1.6, 0.7]
    t_fix, e, n, t_c, h = straight_legs(np.random.default_rng(3), sig)
    opts = CompassDeviationOptions(min_step_m=0.9, max_spread_rad=10 * DEG, min_per_sector=5)
    head = stream(HEADING, t_s=t_c, heading_rad=h)
    spec = StreamSpec("grid", "grid_position", tuple(
        Column(c, "float64", "m") for c in ("e_m", "n_m", "u_m")))
    cols = {"t_s": t_fix, "e_m": e.copy(), "n_m": n.copy(), "u_m": np.zeros_like(e)}
    want = CompassDeviation(opts).calibrate(Context(inputs={
        "heading": [head], "reference": [stream(spec, **{k: v[1:] for k, v in cols.items()})]}))
    cols[missing][0] = np.nan
    got = CompassDeviation(opts).calibrate(Context(inputs={"heading": [head],
                                                           "reference": [stream(spec, **cols)]}))
    assert len(want["pair_deviation_rad"]) >= 8 * 20
    np.testing.assert_array_equal(got["pair_deviation_rad"], want["pair_deviation_rad"])


def test_a_sector_needs_ten_readings_by_default():
    # the option's default min_per_sector is 10 (docs/dr_ak.md; a 36-pair table, 4-5 pairs a
    # sector, has none). A table of 10 pairs around north
    # (-4.5 .. 4.5 deg), 9 around east (86 .. 94), 4 each at 180 and 270 deg, all kept
    # (reject_sigma = 0): only the north sector is reported, with its 10 readings
    north, east = np.arange(-4.5, 5.0, 1.0), np.arange(86.0, 95.0, 1.0)
    h = np.concatenate([north % 360, east, np.full(4, 180.0), np.full(4, 270.0)])
    wobble = 0.3 * np.where(np.arange(len(h)) % 2 == 0, 1.0, -1.0)  # deg
    b = h + np.degrees(deviation_rad(np.radians(h), TRUE_COEFFS)) + wobble
    cal = CompassDeviation(CompassDeviationOptions(
        pairs_deg=[(float(x), float(y)) for x, y in zip(h, b % 360, strict=True)],
        reject_sigma=0.0)).calibrate(Context(name="compass"))
    assert cal["pair_kept"].all() and len(h) == 27
    assert cal["sector_centre_rad"].tolist() == [0.0]
    assert cal["sector_count"].tolist() == [10]
    assert stated("docs/dr_ak.md", r"`min_per_sector` readings \((\d+) by default\)") == ["10"]


def test_the_compass_rejection_floor_is_a_third_of_the_groups_sigma():
    # as the bearings' floor test, for the compass: 40 legs, two per compass heading 0, 18,
    # .., 342 deg, 5 s apart, one drift interval, exact bearings and gyro; the compass reads
    # c, 1.4 c and 3 c off on four legs each, {4, 5, 34, 35}, {10, 11, 28, 29}, {16, 17, 22,
    # 23}, signs (+, -, -, +): each set sums to 0, to 0 against the leg times and, its legs
    # pairing up on one heading, to 0 against every term of the series, so the fit is exact
    # and the residuals are the errors. 28 residuals are 0, the robust sigma is 0, and the
    # bound is 3 x s_c / 3 = s_c, s_c^2 = 4 c^2 (1 + 1.4^2 + 3^2) / r with the compass's
    # redundancy r between 40 - 7 and 40 - 5: s_c = 1.169 .. 1.204 c. One round keeps the c
    # legs and drops the 1.4 c and 3 c ones; the series' covariance is then s_c^2 (X^T X)^-1
    # over the 32 kept legs' headings (the exact bearings pin the frame)
    from ns1002_plugins.calibration.compass_deviation import fit_deviation_gyro

    n = 40
    t = np.arange(n) * 5.0
    m = np.radians(18.0 * (np.arange(n) // 2))
    a, b1, c1, d2, e2 = TRUE_COEFFS  # the series written out
    corr, c = 0.02, 0.5 * DEG
    err = np.zeros(n)
    for k, size in ((4, c), (10, 1.4 * c), (16, 3.0 * c)):
        err[[k, n - 1 - k]], err[[k + 1, n - 2 - k]] = size, -size
    # the grid heading whose compass reading m reads err too far: m + dev(m) + corr - err
    grid = (m + a + b1 * np.sin(m) + c1 * np.cos(m) + d2 * np.sin(2 * m) + e2 * np.cos(2 * m)
            + corr - err)
    g = grid - 0.7 - np.radians(0.5) * t / t[-1]
    fit = fit_deviation_gyro(m, grid, g, t, corr, drift_knot_s=1e6, rounds=1)
    s2 = 4 * (1 + 1.4**2 + 3.0**2)
    assert c * math.sqrt(s2 / 35) <= fit["sigma_compass_rad"] <= c * math.sqrt(s2 / 33)
    assert np.flatnonzero(~fit["kept"]).tolist() == [10, 11, 16, 17, 22, 23, 28, 29]
    np.testing.assert_allclose(fit["coeffs_rad"], TRUE_COEFFS, atol=1e-12)
    x = design(m[fit["kept"]])
    np.testing.assert_allclose(np.diag(fit["cov_coeffs_rad2"]), fit["sigma_compass_rad"] ** 2
                               * np.diag(np.linalg.inv(x.T @ x)), rtol=1e-6)


def zigzag_drive(decl, conv):
    """24 straight legs of 12 s at 0.5 m/s, turning on the spot at 20 deg/s alternately +160
    and -130 deg (the gyro heading goes back and forth, not steadily one way); noise-free
    gyro at 100 Hz, compass at 10 Hz, fixes at 1 Hz."""
    turns = np.where(np.arange(23) % 2 == 0, 160.0, -130.0)
    rate, speed, dt = [], [], 0.01
    for k in range(24):
        rate.append(np.zeros(1200))
        speed.append(np.full(1200, 0.5))
        if k < 23:
            steps = round(abs(turns[k]) / 20.0 / dt)
            rate.append(np.full(steps, math.copysign(math.radians(20.0), turns[k])))
            speed.append(np.zeros(steps))
    rate, speed = np.concatenate(rate), np.concatenate(speed)
    t_g = np.arange(len(rate)) * dt
    psi = np.concatenate([[0.0], np.cumsum(rate[:-1] * dt)])
    e = np.concatenate([[0.0], np.cumsum((speed * np.sin(psi))[:-1] * dt)])
    n = np.concatenate([[0.0], np.cumsum((speed * np.cos(psi))[:-1] * dt)])
    gyro = np.zeros((len(t_g), 3))
    gyro[:, 2] = rate
    t_c = np.arange(0.05, t_g[-1], 0.1)
    grid = np.interp(t_c, t_g, psi)
    m = grid - decl + conv
    for _ in range(30):  # the reading whose corrected value is the grid heading
        m = grid - decl + conv - np.radians(hand_deviation_deg(m))
    t_f = np.arange(0.0, t_g[-1], 1.0)
    return (stream(HEADING, t_s=t_c, heading_rad=np.mod(m, 2 * math.pi)),
            stream(GRID, t_s=t_f, e_m=np.interp(t_f, t_g, e) + 552000.0,
                   n_m=np.interp(t_f, t_g, n) + 6322000.0, u_m=np.zeros(len(t_f)),
                   quality=np.full(len(t_f), 3)),
            StreamInput("imu.inertial", INERTIAL, {
                "t_s": t_g, "gyro_radps": gyro,
                "accel_mps2": np.tile([0.0, 0.0, -9.81], (len(t_g), 1))}, Mounting(), "imu"))


def test_each_legs_gyro_heading_is_its_mean_over_that_leg_only():
    # a noise-free zigzag drive with one drift line (drift_knot_s = 1e6 s): the gyro heading
    # of a leg is the mean of the integrated rate over the leg's own window; the frame
    # (offset and a linear drift) fits it exactly, so the series is the hand-written
    # deviation to round-off. (The mean from the drive's start up to the leg's end would be
    # off by tens of degrees, back and forth from leg to leg: no drift line follows that)
    decl, conv = 1.446 * DEG, 0.815 * DEG
    heading, grid, imu = zigzag_drive(decl, conv)
    ctx = Context(inputs={"heading": [heading], "reference": [grid], "gyro": [imu]},
                  site=Site("local", (552000.0, 6322000.0, 0.0)), name="cal")
    cal = CompassDeviation(CompassDeviationOptions(
        declination_rad=decl, convergence_source="option", convergence_rad=conv,
        drift_knot_s=1e6)).calibrate(ctx)
    assert cal.attrs["n_legs"] == 24 and cal.attrs["n_rejected"] == 0
    h = np.radians(np.arange(0.0, 360.0, 1.0))
    err = np.degrees(design(h) @ cal["coeffs_rad"]) - hand_deviation_deg(h)
    assert np.max(np.abs(err)) < 1e-6


# --- sample 13's survivors (seed 33; tools/mutation.py, docs/testing.md) -------------------

def test_true_north_references_take_the_declination_and_no_convergence():
    # a typed-in table of true bearings (reference_north = "true"), noise-free: b = h +
    # decl + deviation(h). Grid convergence (0.4 deg, given) is stored but not taken off
    # true bearings: each pair's deviation is b - h - decl, and the series is TRUE_COEFFS
    # to round-off; the same table read as grid bearings would put 0.4 deg into A
    decl, conv = 1.446 * DEG, 0.4 * DEG
    pairs = table(np.random.default_rng(9), sigma_ref=0.0, decl=decl)
    h, b = (np.radians(np.array(pairs)[:, i]) for i in (0, 1))
    opts = CompassDeviationOptions(pairs_deg=pairs, reference_north="true", declination_rad=decl,
                                   convergence_source="option", convergence_rad=conv)
    cal = CompassDeviation(opts).calibrate(Context(name="compass"))
    assert cal["convergence_rad"] == conv and cal.attrs["reference_north"] == "true"
    want = np.remainder(b - h - decl + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(cal["pair_deviation_rad"], want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cal["coeffs_rad"], TRUE_COEFFS, rtol=0, atol=1e-9)
    grid = CompassDeviation(attrs.evolve(opts, reference_north="grid")).calibrate(
        Context(name="compass"))
    np.testing.assert_allclose(grid["coeffs_rad"], TRUE_COEFFS + np.array([conv, 0, 0, 0, 0]),
                               rtol=0, atol=1e-9)


def test_a_step_holding_a_single_compass_reading_gives_a_pair():
    # a reference driving north 1 m a second (min_step_m = 0.5: every fix starts a step) and
    # a compass read once a second, 0.5 s after each fix: each step (t_k-1, t_k] holds one
    # reading, whose circular mean is the reading itself, of spread 0: ten pairs, bearing 0
    from ns1002_plugins.calibration import compass_deviation as cd

    t = np.arange(11.0)
    reading = 0.1 * np.arange(10)
    mean, bearing, t0, t1 = cd._bearing_steps(t[:-1] + 0.5, reading, t, np.zeros(11), t, 0.5,
                                              3 * DEG)
    assert len(mean) == 10
    np.testing.assert_allclose(mean, reading, rtol=0, atol=1e-12)
    np.testing.assert_allclose(bearing, 0.0, atol=1e-12)
    np.testing.assert_array_equal(t0, t[:-1])
    np.testing.assert_array_equal(t1, t[1:])


def octagon_drive(decl, conv):
    """8 straight legs of 12 s at 0.5 m/s, grid headings 0, 135, 270, ... deg (turns of
    +135 deg on the spot at 15 deg/s, 9 s); noise-free gyro at 128 Hz (binary-exact times),
    compass at 10 Hz lagging 10 deg for 3 s after each turn (settling), else reading the
    heading; three fixes per leg, at the start, the middle and the end of the leg's window.
    Returns the streams and each leg's steady compass reading.

    The window (compass_deviation._joint): turns are where the 0.5 s (64-sample) mean rate
    exceeds 2 deg/s, i.e. the 64 samples i-32 .. i+31 hold 9 or more of the turn's (8 x 15
    / 64 = 1.875, 9: 2.11 deg/s): a turn over samples T .. T+1151 is marked from T - 23 to
    T + 1175. A leg is from settle_s (3 s) after the turn before it (the first leg: from the
    first sample, no turn before it) to 0.5 s before the next turn's mark, both ends in."""
    leg, turn, dt = 1536, 1152, 1 / 128
    rate, speed = [], []
    for k in range(8):
        rate.append(np.zeros(leg))
        speed.append(np.full(leg, 0.5))
        if k < 7:
            rate.append(np.full(turn, math.radians(15.0)))
            speed.append(np.zeros(turn))
    rate, speed = np.concatenate(rate), np.concatenate(speed)
    t_g = np.arange(len(rate)) * dt
    psi = np.concatenate([[0.0], np.cumsum(rate[:-1] * dt)])
    e = np.concatenate([[0.0], np.cumsum((speed * np.sin(psi))[:-1] * dt)])
    n = np.concatenate([[0.0], np.cumsum((speed * np.cos(psi))[:-1] * dt)])
    turns = leg + (leg + turn) * np.arange(7)  # first sample of each turn
    starts = np.r_[0.0, t_g[turns + 1176] + 3.0]
    ends = np.r_[t_g[turns - 24] - 0.5, t_g[-1] - 0.5]
    t_c = np.arange(0.05, t_g[-1], 0.1)
    grid = np.interp(t_c, t_g, psi)
    m = grid - decl + conv
    for _ in range(30):  # the reading whose corrected value is the grid heading
        m = grid - decl + conv - np.radians(hand_deviation_deg(m))
    settling = np.zeros(len(t_c), bool)
    for s in t_g[turns + turn]:  # the first straight sample after each turn
        settling |= (t_c >= s) & (t_c < s + 3.0)
    reading = np.mod(m + np.where(settling, 10 * DEG, 0.0), 2 * math.pi)
    g_leg = np.radians(135.0 * np.arange(8) % 360.0)  # each leg's grid heading
    m_leg = g_leg - decl + conv
    for _ in range(30):
        m_leg = g_leg - decl + conv - np.radians(hand_deviation_deg(m_leg))
    t_f = np.sort(np.r_[starts, 0.5 * (starts + ends), ends])
    gyro = np.zeros((len(t_g), 3))
    gyro[:, 2] = rate
    return (stream(HEADING, t_s=t_c, heading_rad=reading),
            stream(GRID, t_s=t_f, e_m=np.interp(t_f, t_g, e) + 552000.0,
                   n_m=np.interp(t_f, t_g, n) + 6322000.0, u_m=np.zeros(len(t_f)),
                   quality=np.full(len(t_f), 3)),
            StreamInput("imu.inertial", INERTIAL, {
                "t_s": t_g, "gyro_radps": gyro,
                "accel_mps2": np.tile([0.0, 0.0, -9.81], (len(t_g), 1))}, Mounting(), "imu"),
            m_leg % (2 * math.pi))


def test_a_joint_legs_window_starts_settle_s_after_a_turn_and_holds_fixes_at_both_ends():
    # the octagon drive: each leg has exactly three fixes, two of them on its window's ends
    # (a leg needs three), so every leg counts only if both ends are in the window; the
    # first leg's window starts at the first sample (no turn before it: its fix at 0 s is
    # in). The lagging readings (10 deg off, the 3 s after each turn) are all before the
    # window: each leg's compass mean is its steady reading (noise-free, to round-off),
    # while 3 s of them in a window of 11 s would spread the readings by 4.4 deg
    # (10 deg x sqrt(0.27 x 0.73), over max_spread_rad = 3 deg) and drop the leg
    decl, conv = 1.446 * DEG, 0.815 * DEG
    heading, grid, imu, steady = octagon_drive(decl, conv)  # steady: each leg's reading
    ctx = Context(inputs={"heading": [heading], "reference": [grid], "gyro": [imu]},
                  site=Site("local", (552000.0, 6322000.0, 0.0)), name="cal")
    cal = CompassDeviation(CompassDeviationOptions(
        declination_rad=decl, convergence_source="option", convergence_rad=conv,
        drift_knot_s=1e6)).calibrate(ctx)
    assert cal.attrs["n_legs"] == 8
    np.testing.assert_allclose(cal["pair_heading_rad"], steady, rtol=0, atol=1e-9)
    # and with the fixes' bearings and the gyro the series is the hand-written deviation
    h = np.radians(np.arange(0.0, 360.0, 1.0))
    err = np.degrees(design(h) @ cal["coeffs_rad"]) - hand_deviation_deg(h)
    assert np.max(np.abs(err)) < 1e-6


# --- sample 14's survivors (seed 34; tools/mutation.py, docs/testing.md) -------------------

@pytest.mark.skipif(not HAS_PYGEOMAG, reason="pygeomag not installed (extra `geo`)")
@pytest.mark.parametrize("epoch", [2010, 2015, 2020, 2025])
@pytest.mark.parametrize("into", [0.0, 2.5, 4.9])
def test_each_wmm_model_gives_the_declination_of_its_own_five_years_without_a_warning(
        caplog, epoch, into):
    # pygeomag ships WMM 2010, 2015, 2020 and 2025, each valid for [epoch, epoch + 5): a date
    # in those years takes that model's declination (pygeomag's own answer with that
    # base_year, at 57.04 N 9.92 E; another model differs there by 0.01-0.3 deg, far over the
    # 1e-9 deg asked) and no "outside" warning
    from pygeomag import GeoMag

    year = epoch + into
    want = GeoMag(base_year=epoch).calculate(glat=57.04, glon=9.92, alt=0.0, time=year).d
    with caplog.at_level("WARNING"):
        got = math.degrees(declination_wmm_rad(9.92, 57.04, 0.0, year))
    assert got == pytest.approx(want, abs=1e-9)
    assert "outside WMM" not in caplog.text


def _legs_for_origin(headings_deg, origin_deg):
    """Noise-free legs of the joint fit, one every 4 s at the given grid headings (36 or 16
    legs: 140 or 60 s, whole multiples of 20 s): each leg's compass reading is the one whose
    corrected value (TRUE_COEFFS, decl - conv = 0.02) is its bearing; the gyro heading is the
    bearing less the gyro's origin and a drift that is piecewise linear between knots every
    20 s from the first leg (the fit's drift_knot_s = 20)."""
    n = len(headings_deg)
    t = 4.0 * np.arange(n)
    b = np.radians(np.asarray(headings_deg, float)) % (2 * np.pi)
    m = _reading_of(b, 0.02)
    knots = np.arange(0.0, t[-1] + 20.0, 20.0)
    drift = np.interp(t, knots, np.radians(0.3 * np.sin(np.arange(len(knots)))))
    g = b - math.radians(origin_deg) - drift
    return m, b, g, t


@pytest.mark.parametrize("origin_deg", [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0,
                                        -90.0])
@pytest.mark.parametrize("headings_deg", [
    list(range(0, 360, 10)),  # the 36-gon
    # drives along one street and back: headings within 40 deg of north or south (cos 2h >
    # 0), and of east or west (cos 2h < 0)
    [320, 340, 0, 20, 40, 140, 160, 180, 200, 220, 330, 10, 30, 150, 190, 210],
    [50, 70, 90, 110, 130, 230, 250, 270, 290, 310, 60, 100, 120, 240, 280, 300]],
    ids=["36-gon", "north-south", "east-west"])
def test_the_joint_fit_does_not_depend_on_the_gyros_heading_origin(origin_deg, headings_deg):
    # the gyro heading is an integrated rate of arbitrary origin (fit_deviation_gyro's
    # docstring): whatever the origin, the noise-free fit is the deviation written in
    # TRUE_COEFFS and each leg's fitted grid heading is its bearing, to round-off
    from ns1002_plugins.calibration.compass_deviation import fit_deviation_gyro

    m, b, g, t = _legs_for_origin(headings_deg, origin_deg)
    fit = fit_deviation_gyro(m, b, g, t, 0.02, drift_knot_s=20.0)
    np.testing.assert_allclose(fit["coeffs_rad"], TRUE_COEFFS, rtol=0, atol=1e-9)
    np.testing.assert_allclose(wrap_pi(fit["heading_rad"] - b), 0.0, atol=1e-9)
    assert np.all(fit["kept"])


def test_reference_bearings_past_either_end_of_the_compass_pair_with_its_end_readings():
    # the compass of test_each_reference_bearing_pairs_with_the_nearest_compass_reading (read
    # once a second over 0..369 s, turning 10 deg every 10 s, noise-free), and besides its 36
    # bearings (0.3 s before each turn) four outside the compass's span: 0.4 s before its
    # first reading (bearing 0: reading 0's heading) and 0.6 s after its last (bearing 360 =
    # 0 deg: reading 369's), both within max_gap_s = 1 s, so paired with those end readings;
    # and 1.5 s before and after, over max_gap_s, left out: 38 pairs, the fit still exact
    k = np.arange(1, 37)
    t_c, h, ref_spec = _turning_compass()
    t_ref = np.r_[-1.5, -0.4, 10.0 * k - 0.3, 369.6, 370.5]
    bearing = np.r_[0.0, 0.0, (10 * k * DEG) % (2 * np.pi), 0.0, 0.0]
    ctx = Context(inputs={"heading": [stream(HEADING, t_s=t_c, heading_rad=h)],
                          "reference": [stream(ref_spec, t_s=t_ref, heading_rad=bearing)]})
    cal = CompassDeviation(CompassDeviationOptions(max_gap_s=1.0)).calibrate(ctx)
    paired = np.asarray(cal["pair_heading_rad"])
    assert len(paired) == 38
    assert paired[0] == pytest.approx(h[0] % (2 * np.pi), abs=1e-12)
    assert paired[-1] == pytest.approx(h[-1] % (2 * np.pi), abs=1e-12)
    np.testing.assert_allclose(cal["coeffs_rad"], TRUE_COEFFS, atol=1e-6 * DEG)


# --- sample 15's survivors (seed 35; tools/mutation.py, docs/testing.md) -------------------

def test_a_typed_in_table_takes_its_angles_modulo_a_turn():
    # the noise-free table of TRUE_COEFFS (b = h + deviation(h)) with its angles written
    # outside 0-360: every other compass heading as h - 360, the bearings as b - 360, b and
    # b + 360 in turn (a survey's 370 deg, -10 deg). They are the same directions: the pairs'
    # headings are h in [0, 2 pi), their deviations b - h, and the series TRUE_COEFFS, to
    # round-off, as from the table written within 0-360
    pairs = np.array(table(np.random.default_rng(15), sigma_ref=0.0))
    k = np.arange(len(pairs))
    shifted = np.stack([pairs[:, 0] - 360.0 * (k % 2), pairs[:, 1] + 360.0 * (k % 3 - 1)], 1)
    assert shifted.min() < -300 and shifted.max() > 600
    cal = CompassDeviation(CompassDeviationOptions(pairs_deg=shifted.tolist())).calibrate(
        Context(name="compass"))
    h, b = np.radians(pairs[:, 0]), np.radians(pairs[:, 1])
    np.testing.assert_allclose(cal["pair_heading_rad"], h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cal["pair_deviation_rad"], wrap_pi(b - h), rtol=0, atol=1e-12)
    np.testing.assert_allclose(cal["coeffs_rad"], TRUE_COEFFS, rtol=0, atol=1e-9)


def test_the_robust_fits_default_rejection_is_the_documented_three_robust_sigmas():
    # docs/dr_ak.md: pairs over reject_sigma (3) robust sigmas are dropped. 36 pairs 10 deg
    # apart, noise 0.5 deg x cos 3h (orthogonal to the order-2 series over equally spaced
    # headings: the fit leaves it whole) and pair 3 (30 deg, where cos 3h = 0) 1.5 deg off:
    # its residual is 1.5 x (1 - 5/36) = 1.2917 deg (the order-2 series' leverage of each of
    # 36 equally spaced pairs is 5/36), about 0.50 deg the robust sigma (1.4826 x MAD: 0.51
    # deg for the cos 3h pattern alone), so 2.6 sigmas: kept at 3, dropped at 2
    from ns1002_core.nav.compass import deviation_rad as dev

    h = np.arange(0, 360, 10) * DEG
    d = dev(h, TRUE_COEFFS) + 0.5 * DEG * np.cos(3 * h)
    d[3] += 1.5 * DEG
    (three,) = stated("docs/dr_ak.md", r"`reject_sigma` \((\d+)\) robust sigmas")
    _, _, resid, kept = fit_deviation_robust(h, d)
    assert resid[3] == pytest.approx(1.5 * DEG * 31 / 36, abs=1e-12)
    assert kept.all()
    assert fit_deviation_robust(h, d, reject_sigma=float(three))[3].all()
    assert np.flatnonzero(~fit_deviation_robust(h, d, reject_sigma=2.0)[3]).tolist() == [3]


def _octagon_calibration(heading, grid, imu):
    decl, conv = 1.446 * DEG, 0.815 * DEG
    ctx = Context(inputs={"heading": [heading], "reference": [grid], "gyro": [imu]},
                  site=Site("local", (552000.0, 6322000.0, 0.0)), name="cal")
    return CompassDeviation(CompassDeviationOptions(
        declination_rad=decl, convergence_source="option", convergence_rad=conv,
        drift_knot_s=1e6)).calibrate(ctx)


def _octagon_error_deg(cal) -> float:
    h = np.radians(np.arange(0.0, 360.0, 1.0))
    return float(np.max(np.abs(np.degrees(design(h) @ cal["coeffs_rad"])
                               - hand_deviation_deg(h))))


def test_a_joint_fit_leaves_out_compass_readings_without_a_value():
    # the octagon drive with every 7th compass reading lost (NaN heading, its time kept):
    # each leg's compass mean is over its other readings, all its steady reading, so the 8
    # legs and their means are those of the whole drive and the series is the hand-written
    # deviation to round-off (a NaN among them would make the leg's mean NaN)
    heading, grid, imu, steady = octagon_drive(1.446 * DEG, 0.815 * DEG)
    h = np.array(heading.records["heading_rad"])
    h[::7] = np.nan
    lost = attrs.evolve(heading, records={**heading.records, "heading_rad": h})
    cal = _octagon_calibration(lost, grid, imu)
    assert cal.attrs["n_legs"] == 8
    np.testing.assert_allclose(cal["pair_heading_rad"], steady, rtol=0, atol=1e-9)
    assert _octagon_error_deg(cal) < 1e-6


def test_a_yaw_jolt_shorter_than_the_turn_window_does_not_split_a_leg():
    # the octagon drive (128 Hz) with a jolt in every leg, 7.8 s into it: 5 samples at
    # +10 deg/s and 5 at -10 deg/s (a pothole; the heading back where it was 0.08 s later).
    # Its single rates are over the 2 deg/s of a turn, but the turn detector looks at the
    # 0.5 s (64-sample) mean, at most 5 x 10 / 64 = 0.78 deg/s: no turn, the 8 legs stay
    # whole (split at the jolt, no part would hold the three fixes a leg needs). The jolt's
    # 0.39 deg for 10 samples moves a leg's mean gyro heading by under 0.39 x 10 / 1300 =
    # 0.003 deg, so the series stays within 0.01 deg of the hand-written deviation
    heading, grid, imu, steady = octagon_drive(1.446 * DEG, 0.815 * DEG)
    gyro = np.array(imu.records["gyro_radps"])
    for k in range(8):
        j = k * (1536 + 1152) + 1000
        gyro[j:j + 5, 2] += math.radians(10.0)
        gyro[j + 5:j + 10, 2] -= math.radians(10.0)
    jolted = attrs.evolve(imu, records={**imu.records, "gyro_radps": gyro})
    cal = _octagon_calibration(heading, grid, jolted)
    assert cal.attrs["n_legs"] == 8
    np.testing.assert_allclose(cal["pair_heading_rad"], steady, rtol=0, atol=1e-9)
    assert _octagon_error_deg(cal) < 0.01


# --- samples 16 and 17's survivors (seeds 36, 37; tools/mutation.py, docs/testing.md) ------

@pytest.mark.parametrize("per_leg, n_legs", [(5, 36), (4, 0)])
def test_a_leg_needs_five_compass_readings_for_the_joint_fit(per_leg, n_legs):
    # the swing drive with its compass thinned to readings 5.05, 6.05, ... s into each 13 s
    # leg-and-turn (inside the leg's window: 3 s settle after the turn, 0.5 s before the next,
    # about 3.25 .. 11.25 s): five readings per leg make every one of the 36 legs count, four
    # leave none (and the fit is refused: it needs more than 1 + 2 x 2 = 5 legs)
    decl, conv = 1.446 * DEG, 0.815 * DEG
    heading, grid, imu = swing_drive(np.random.default_rng(2), decl, conv)
    into = np.mod(np.asarray(heading.records["t_s"]), 13.0)
    sel = np.any(np.isclose(into[:, None], 5.05 + np.arange(per_leg), atol=1e-6), axis=1)
    heading = attrs.evolve(heading, records={k: np.asarray(v)[sel]
                                             for k, v in heading.records.items()})
    assert sel.sum() == 36 * per_leg
    if n_legs:
        assert _calibrate_swing(heading, grid, imu, decl, conv).attrs["n_legs"] == n_legs
    else:
        with pytest.raises(ProcessingError, match=r"only 0 straight legs"):
            _calibrate_swing(heading, grid, imu, decl, conv)


@pytest.mark.parametrize("which", ["no heading", "no reference", "heading reference",
                                   "track reference"])
def test_a_joint_fit_without_a_compass_and_grid_positions_is_explained(which):
    # the joint fit with the gyro takes the bearings of lines through grid fixes: without a
    # compass, without a reference, or with a heading stream or a track as the reference, it
    # is refused with the plugin's message (not a KeyError/AttributeError from deeper in)
    heading, grid, imu = swing_drive(np.random.default_rng(0), 0.0, 0.0)
    ref = {"no heading": grid, "no reference": None,
           "heading reference": stream(attrs.evolve(HEADING, name="ref"),
                                       t_s=heading.records["t_s"],
                                       heading_rad=heading.records["heading_rad"]),
           "track reference": Track(np.asarray(grid.records["t_s"]),
                                    np.stack([grid.records["e_m"], grid.records["n_m"],
                                              grid.records["u_m"]], 1),
                                    np.zeros((len(grid.records["t_s"]), 3, 3)))}[which]
    inputs = {"gyro": [imu]}
    if which != "no heading":
        inputs["heading"] = [heading]
    if ref is not None:
        inputs["reference"] = [ref]
    ctx = Context(inputs=inputs, site=Site("local", (552000.0, 6322000.0, 0.0)), name="cal")
    with pytest.raises(ProcessingError, match=r"cal: the joint fit with the gyro needs a "
                                              r"compass `heading` and grid positions"):
        CompassDeviation(CompassDeviationOptions(convergence_source="option")).calibrate(ctx)


@pytest.mark.parametrize("which", ["heading", "reference"])
def test_pairs_from_only_a_heading_or_only_a_reference_are_explained(which):
    # without pairs_deg the pairs need both a compass heading stream and a reference: either
    # one alone is refused with the plugin's message
    t = np.arange(0.0, 10.0, 1.0)
    one = stream(HEADING, t_s=t, heading_rad=np.zeros_like(t))
    ctx = Context(inputs={which: [one]}, name="compass")
    with pytest.raises(ProcessingError, match=r"compass: give pairs_deg, or inputs with a "
                                              r"heading stream and a reference"):
        CompassDeviation().calibrate(ctx)


def test_a_reference_north_other_than_grid_or_true_is_refused_in_python_too():
    # the spec's Literal check does not run when the options are built in Python: "Grid"
    # would have been taken for "true" (no grid convergence applied)
    with pytest.raises(ValueError, match="reference_north"):
        CompassDeviationOptions(reference_north="Grid")
    assert CompassDeviationOptions(reference_north="true").reference_north == "true"
