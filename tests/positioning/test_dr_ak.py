"""DR-AK (spec section 5): heading-correction chain, blind-traverse covariance, restarts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ns1002_core.errors import ProcessingError
from ns1002_core.interfaces import CalibrationResult, Context, Mounting, Site, StreamInput
from ns1002_core.nav.compass import deviation_rad
from ns1002_core.streams import Column, StreamSpec
from ns1002_plugins.positioning.dr_ak import (
    DrAk,
    DrAkOptions,
    accepted_steps,
    dead_reckon,
    heading_of,
    step_covariance,
)
from tests.realdata import need

DEG = math.pi / 180
HEADING = StreamSpec("heading", "heading", (Column("heading_rad", "float64", "rad"),),
                     attrs={"reference": "magnetic"})
GRID = StreamSpec("grid", "grid_position", (Column("e_m", "float64", "m"),
                                            Column("n_m", "float64", "m"),
                                            Column("u_m", "float64", "m")))
ODO = StreamSpec("distance", "distance", (Column("distance_m", "float64", "m"),))
START = (552000.0, 6320000.0, 10.0)
DECL, CONV = 1.446 * DEG, 0.4 * DEG  # the original's site (spec 3)
# a deviation of about 3.5 deg at an easterly heading, as the original's (spec 7.3)
COEFFS = np.array([0.5, 2.8, -0.6, 0.4, -0.3]) * DEG


def stream(spec: StreamSpec, **cols) -> StreamInput:
    recs = {k: np.asarray(v, float) for k, v in cols.items()}
    recs["byte_end"] = np.arange(len(recs["t_s"]), dtype=np.int64)
    return StreamInput(f"x.{spec.name}", spec, recs, Mounting(), "x", dict(spec.attrs))


def magnetic_for(grid_bearing: float, coeffs=COEFFS, decl=DECL, conv=CONV) -> float:
    """The compass reading whose corrected bearing is ``grid_bearing`` (fixed point of the
    correction chain; converges since |d deviation / dh| < 1)."""
    h = grid_bearing
    for _ in range(50):
        h = grid_bearing - decl + conv - float(deviation_rad(h, coeffs))
    return h % (2 * math.pi)


def straight_run(rng, length_m=100.0, duration_s=82.0, bearing=90 * DEG, gps_sigma=0.007,
                 compass_sigma=0.5 * DEG):
    """KloakHoved2-like: 100 m in 82 s, GPS at 1 Hz, compass at 10 Hz (spec 9)."""
    t_gps = np.arange(0.0, duration_s + 0.5, 1.0)
    along = np.minimum(t_gps / duration_s, 1.0) * length_m
    e = START[0] + along * math.sin(bearing) + rng.normal(0, gps_sigma, len(t_gps))
    n = START[1] + along * math.cos(bearing) + rng.normal(0, gps_sigma, len(t_gps))
    t_c = np.arange(0.05, duration_s + 0.5, 0.1)
    h = magnetic_for(bearing) + rng.normal(0, compass_sigma, len(t_c))
    end = np.array(START[:2]) + length_m * np.array([math.sin(bearing), math.cos(bearing)])
    return (stream(HEADING, t_s=t_c, heading_rad=h),
            stream(GRID, t_s=t_gps, e_m=e, n_m=n, u_m=np.zeros_like(e)), end)


def context(heading, distance, calibration=None):
    return Context(inputs={"heading": [heading], "distance": [distance]},
                   calibration=calibration or {}, site=Site(crs="EPSG:25832", start_enu_m=START),
                   name="ak")


def compass_cal(coeffs=COEFFS, sigma=1.6 * DEG):
    return CalibrationResult({"coeffs_rad": (coeffs, "rad"), "declination_rad": (DECL, "rad"),
                              "convergence_rad": (CONV, "rad"),
                              "sigma_heading_rad": (sigma, "rad")})


def test_straight_line_end_error_with_and_without_deviation():
    heading, gps, end = straight_run(np.random.default_rng(1))
    with_cal = DrAk().compute(context(heading, gps, {"compass": compass_cal()}))
    # heading noise 0.5 deg averaged over 10 readings per 1.22 m step, 82 steps: lateral
    # error ~ sqrt(82) * 1.22 m * 0.16 deg = 0.03 m; GPS distances telescope along the line
    # (~0.01 m): 0.1 m is > 3 sigma
    assert np.hypot(*(with_cal.enu_m[-1, :2] - end)) < 0.1
    # without the deviation (declination and convergence still applied) the whole run is
    # rotated by the deviation at east: end error 2 L sin(delta / 2) (the original: 6.188 m)
    plain = DrAk(DrAkOptions(declination_rad=DECL, convergence_rad=CONV)).compute(
        context(heading, gps))
    delta = float(deviation_rad(magnetic_for(90 * DEG), COEFFS))
    assert delta == pytest.approx(3.5 * DEG, abs=0.3 * DEG)
    expected = 2 * 100.0 * math.sin(delta / 2)
    assert np.hypot(*(plain.enu_m[-1, :2] - end)) == pytest.approx(expected, abs=0.1)


def test_track_is_absolute_and_starts_at_the_start_point():
    heading, gps, _ = straight_run(np.random.default_rng(2))
    track = DrAk().compute(context(heading, gps, {"compass": compass_cal()}))
    assert track.crs == "EPSG:25832" and track.plugin == "dr_ak"
    np.testing.assert_allclose(track.enu_m[0], START)
    assert track.t_s[0] == 0.0 and len(track) == len(gps.records["t_s"])
    assert np.all(track.enu_m[:, 2] == START[2])


def test_step_covariance_is_the_spec_formula():
    s, a, ss, sa = 3.0, 0.7, 0.01, 1.6 * DEG
    q = step_covariance(np.array([s]), np.array([a]), ss, sa)[0]
    spec = np.array([
        [math.sin(a)**2 * ss**2 + s**2 * math.cos(a)**2 * sa**2,
         0.5 * math.sin(2 * a) * (ss**2 - s**2 * sa**2)],
        [0.5 * math.sin(2 * a) * (ss**2 - s**2 * sa**2),
         math.cos(a)**2 * ss**2 + s**2 * math.sin(a)**2 * sa**2]])
    np.testing.assert_allclose(q, spec, rtol=1e-12)


def test_covariance_matches_monte_carlo():
    rng = np.random.default_rng(3)
    n, ss, sa = 60, 0.01, 1.6 * DEG
    dist = np.full(n, 1.0)
    bearing = np.linspace(0.0, math.pi / 2, n)  # a quarter turn: E and N errors correlate
    cov0 = np.array([[0.02, 0.005], [0.005, 0.01]])
    _, cov = dead_reckon(dist, bearing, ss, sa, cov0_m2=cov0)
    trials = 4000
    d = dist + rng.normal(0, ss, (trials, n))
    a = bearing + rng.normal(0, sa, (trials, n))
    start = rng.multivariate_normal([0, 0], cov0, trials)
    end = start + np.stack([np.sum(d * np.sin(a), 1), np.sum(d * np.cos(a), 1)], axis=1)
    sample = np.cov(end.T)
    # sampling error of a covariance from 4000 draws ~ sqrt(2/4000) = 2.2 %; linearisation
    # error ~ sa^2 / 2 = 0.04 %: 8 % is > 3 sampling sigmas
    assert np.linalg.norm(sample - cov[-1]) / np.linalg.norm(cov[-1]) < 0.08


def test_previous_covariance_is_carried():
    _, cov = dead_reckon(np.ones(10), np.zeros(10), 0.01, 0.02)
    np.testing.assert_allclose(cov[:, 0, 0], np.arange(1, 11) * 0.02**2, rtol=1e-12)
    np.testing.assert_allclose(cov[:, 1, 1], np.arange(1, 11) * 0.01**2, rtol=1e-12)


def test_min_distance_stops_standstill_drift():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 61.0)
    e = START[0] + rng.normal(0, 0.007, len(t))
    n = START[1] + rng.normal(0, 0.007, len(t))
    heading = stream(HEADING, t_s=np.arange(0.05, 61, 0.1), heading_rad=np.full(610, 1.0))
    gps = stream(GRID, t_s=t, e_m=e, n_m=n, u_m=np.zeros_like(e))
    raw = DrAk().compute(context(heading, gps))
    # each false step is |difference of two fixes|: Rayleigh with sigma 0.007 sqrt 2, mean
    # 0.0124 m; 60 of them along one heading drag the track ~0.74 m (spec 5, faults)
    assert np.hypot(*(raw.enu_m[-1, :2] - START[:2])) > 0.5
    kept = DrAk(DrAkOptions(min_distance_m=0.05)).compute(context(heading, gps))
    # a step needs 0.05 m = 3.6 sigma of a fix difference: essentially none is taken
    assert np.hypot(*(kept.enu_m[-1, :2] - START[:2])) < 0.06
    # every fix is still an epoch, so a filter sees the vehicle stand rather than nothing
    np.testing.assert_array_equal(kept.t_s, raw.t_s)


def test_accepted_steps_measure_from_the_last_kept_epoch():
    p = np.array([[0.0, 0], [0.03, 0], [0.06, 0], [0.07, 0], [0.2, 0]])
    idx, dist = accepted_steps(np.arange(5.0), p, 0.05)
    assert idx.tolist() == [0, 2, 4]
    np.testing.assert_allclose(dist, [0.06, 0.14])


def test_odometer_distance_and_last_heading_mode():
    t = np.arange(0.0, 11.0)
    odo = stream(ODO, t_s=t, distance_m=t * 0.5)
    t_c = np.arange(0.05, 11.0, 0.1)
    heading = stream(HEADING, t_s=t_c, heading_rad=np.where(t_c < 5.0, 0.0, math.pi / 2))
    track = DrAk(DrAkOptions(heading_mode="last")).compute(context(heading, odo))
    # 5 steps of 0.5 m north (the last reading of step 5 is at 4.95 s), then 5 east
    np.testing.assert_allclose(track.enu_m[-1, :2] - START[:2], [2.5, 2.5], atol=1e-12)


def test_reversing_odometer_moves_backwards_in_batch_and_live():
    """10 m forward heading east, then the odometer counts 4 m down with the heading still
    east (reversing): the vehicle is 6 m east of the start, not 14 m."""
    t = np.linspace(0.0, 20.0, 201)
    dist = np.where(t <= 10.0, t, 10.0 - 0.4 * (t - 10.0))  # 1 m/s out, 0.4 m/s back
    odo = stream(ODO, t_s=t, distance_m=dist)
    t_c = np.arange(0.05, 20.1, 0.1)
    heading = stream(HEADING, t_s=t_c, heading_rad=np.full(len(t_c), math.pi / 2))
    opts = DrAkOptions(min_distance_m=0.05)
    track = DrAk(opts).compute(context(heading, odo))
    np.testing.assert_allclose(track.enu_m[-1, :2] - START[:2], [6.0, 0.0], atol=1e-9)
    # the backward steps still add their variance: the covariance grows all the way
    assert np.all(np.diff(track.cov_enu_m2[:, 1, 1]) >= 0)
    live = DrAk(opts).live(context(heading, odo))
    out = [live.update(heading.ref, heading.records), live.update(odo.ref, odo.records),
           live.finish()]
    last = [tr for tr in out if tr is not None][-1]
    np.testing.assert_allclose(last.enu_m[-1, :2] - START[:2], [6.0, 0.0], atol=1e-9)


def test_distance_epochs_sharing_a_time_use_the_last_and_time_reversal_is_an_error():
    heading = stream(HEADING, t_s=np.arange(0.05, 4, 0.1), heading_rad=np.zeros(40))
    odo = stream(ODO, t_s=[0.0, 1.0, 1.0, 2.0, 3.0], distance_m=[0.0, 0.5, 1.0, 1.5, 2.0])
    track = DrAk().compute(context(heading, odo))
    assert track.t_s.tolist() == [0.0, 1.0, 2.0, 3.0]
    np.testing.assert_allclose(track.enu_m[:, 1] - START[1], [0.0, 1.0, 1.5, 2.0])
    back = stream(ODO, t_s=[0.0, 2.0, 1.0], distance_m=[0.0, 1.0, 2.0])
    with pytest.raises(ProcessingError, match=r"distance epoch 2 \(t=1\.000000 s\)"):
        DrAk().compute(context(heading, back))


def test_mean_heading_wraps_around_north():
    t = np.arange(0.0, 3.0)
    odo = stream(ODO, t_s=t, distance_m=t)
    t_c = np.array([0.2, 0.4, 0.6, 0.8, 1.2, 1.4, 1.6, 1.8])
    h = np.radians([359.0, 1.0, 359.0, 1.0, 359.0, 1.0, 359.0, 1.0])
    track = DrAk().compute(context(stream(HEADING, t_s=t_c, heading_rad=h), odo))
    # the circular mean is north, not 180 deg as an arithmetic mean would give
    np.testing.assert_allclose(track.enu_m[-1, :2] - START[:2], [0.0, 2.0], atol=1e-12)


def test_propagator_in_pieces_equals_compute_and_reset_shifts():
    heading, gps, _ = straight_run(np.random.default_rng(5))
    ctx = context(heading, gps, {"compass": compass_cal()})
    full = DrAk().compute(ctx)
    prop = DrAk().propagator(ctx)
    parts = [prop.advance(t) for t in (10.0, 10.0, 40.5, math.inf)]
    t = np.concatenate([p.t_s for p in parts])
    np.testing.assert_array_equal(t, full.t_s)
    np.testing.assert_allclose(np.concatenate([p.enu_m for p in parts]), full.enu_m)
    np.testing.assert_allclose(np.concatenate([p.cov_enu_m2 for p in parts]), full.cov_enu_m2)

    prop = DrAk().propagator(ctx)
    prop.advance(20.0)
    k = int(np.searchsorted(full.t_s, 20.0))
    offset = np.array([1.0, -2.0, 0.0])
    cov = np.diag([0.04, 0.09, 0.25])
    prop.reset(20.0, full.enu_m[k] + offset, cov)
    rest = prop.advance(math.inf)
    np.testing.assert_allclose(rest.enu_m, full.enu_m[k + 1:] + offset, atol=1e-9)
    # the covariance restarts from the given one and grows by the same steps; the height's
    # 0.25 m^2 stays as given (DR-AK steps move nothing up: seed 29)
    grow = full.cov_enu_m2[k + 1:] - full.cov_enu_m2[k]
    np.testing.assert_allclose(rest.cov_enu_m2, cov + grow, atol=1e-15)


def test_sigma_defaults_and_calibration():
    heading, gps, _ = straight_run(np.random.default_rng(6))
    prop = DrAk().propagator(context(heading, gps))
    assert prop.facts["sigma_heading_rad"] == pytest.approx(1.6 * DEG)
    assert prop.facts["sigma_distance_m"] == pytest.approx(0.010)
    gps_cal = CalibrationResult({"sigma_e_m": (0.003, "m"), "sigma_n_m": (0.004, "m")})
    prop = DrAk().propagator(context(heading, gps, {"c": compass_cal(sigma=0.9 * DEG),
                                                    "g": gps_cal}))
    assert prop.facts["sigma_heading_rad"] == pytest.approx(0.9 * DEG)
    assert prop.facts["sigma_distance_m"] == pytest.approx(0.005)


def test_unknown_calibration_name_is_explained():
    heading, gps, _ = straight_run(np.random.default_rng(7))
    with pytest.raises(ProcessingError, match="calibration 'nope' is not given"):
        DrAk(DrAkOptions(compass_calibration="nope")).compute(context(heading, gps))


def test_real_yacht_log_heading_chain():
    """bundg_zeus_9.log (gpsd test data): a yacht 146 s under way at 5.6 kn on one course,
    HDG at 10 Hz with the variation in the sentence, GPS at 1 Hz. DR-AK from the compass and
    GPS distances against the GPS track."""
    path = need("gpsd", "bundg_zeus_9.log")
    pyproj = pytest.importorskip("pyproj", reason="pyproj (extra `geo`) projects the GPS fixes")
    from ns1002_core.nav.geodesy import meridian_convergence_rad
    from ns1002_plugins.instruments.nmea_log import NmeaLog

    log = NmeaLog()
    streams = log.read_file(path)
    geo = streams["geodetic"]
    t, first = np.unique(geo["t_s"], return_index=True)  # GGA and RMC of one fix share a time
    e, n = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32631", always_xy=True).transform(
        np.degrees(geo["lon_rad"][first]), np.degrees(geo["lat_rad"][first]))
    e, n = np.asarray(e), np.asarray(n)
    spec = log.stream("heading")
    heading = StreamInput("boat.heading", spec, streams["heading"], Mounting(), "nmea_log",
                          dict(spec.attrs))
    gps = stream(GRID, t_s=t, e_m=e, n_m=n, u_m=np.zeros_like(e))
    site = Site(crs="EPSG:32631", start_enu_m=(e[0], n[0], 0.0))
    ctx = Context(inputs={"heading": [heading], "distance": [gps]}, site=site, name="ak")
    variation = float(np.nanmedian(streams["heading"]["variation_rad"]))  # 1.3 deg E
    conv = meridian_convergence_rad("EPSG:32631", e[0], n[0])  # 5.3 E in zone 31: 1.84 deg
    track = DrAk(DrAkOptions(declination_rad=variation, convergence_rad=conv)).compute(ctx)
    plain = DrAk().compute(ctx)

    def end_error(tr):
        return math.hypot(tr.enu_m[-1, 0] - np.interp(tr.t_s[-1], t, e),
                          tr.enu_m[-1, 1] - np.interp(tr.t_s[-1], t, n))

    travelled = float(np.sum(np.hypot(np.diff(e), np.diff(n))))
    assert travelled == pytest.approx(431.3, abs=0.5)
    # What is left after the chain is the boat's leeway and the current's set: the course over
    # ground is not the heading. On a straight course, dead reckoning along the mean grid
    # heading ends L * |COG - heading| from the GPS end point (small angle; the course varies
    # by under a degree). Both from the data, independently of the plugin:
    hdg = streams["heading"]
    grid = np.unwrap(hdg["heading_rad"] + variation - conv)
    moving = (hdg["t_s"] >= t[0]) & (hdg["t_s"] <= t[-1])
    cog = math.atan2(e[-1] - e[0], n[-1] - n[0])
    offset = (cog - float(np.mean(grid[moving])) + math.pi) % (2 * math.pi) - math.pi
    assert math.degrees(abs(offset)) == pytest.approx(1.2, abs=0.3)
    assert end_error(track) == pytest.approx(travelled * abs(offset), rel=0.1)
    assert end_error(plain) > end_error(track) + 3.0  # the chain's -0.54 deg: 4 m here


def test_live_starts_at_t_start_and_takes_each_epoch_once():
    # (mutation testing: the live form's epoch filter was untested.) 0.5 m/s north from
    # t = 0 s, DR-AK from t_start_s = 5 s; the records arrive twice (a re-sent batch): the
    # track is 5 epochs of 0.5 m from the start point, 2.5 m at 10 s, as batch's
    t = np.arange(0.0, 11.0)
    odo = stream(ODO, t_s=t, distance_m=t * 0.5)
    heading = stream(HEADING, t_s=np.arange(0.05, 11.0, 0.1), heading_rad=np.zeros(110))
    opts = DrAkOptions(t_start_s=5.0)
    live = DrAk(opts).live(context(heading, odo))
    out = [live.update(heading.ref, heading.records), live.update(odo.ref, odo.records),
           live.update(odo.ref, odo.records), live.finish()]
    parts = [tr for tr in out if tr is not None]
    t_live = np.concatenate([p.t_s for p in parts])
    north = np.concatenate([p.enu_m[:, 1] for p in parts]) - START[1]
    assert t_live.tolist() == [5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
    np.testing.assert_allclose(north, [0.0, 0.5, 1.0, 1.5, 2.0, 2.5], atol=1e-12)
    batch = DrAk(opts).compute(context(heading, odo))
    np.testing.assert_allclose(batch.enu_m[:, 1] - START[1], north, atol=1e-12)


def test_bad_inputs_are_refused_with_their_names():
    # distance and bearing of different lengths; a negative minimum distance
    with pytest.raises(ValueError, match=r"got \(3,\) and \(4,\)"):
        dead_reckon(np.ones(3), np.zeros(4), 0.01, 0.01)
    with pytest.raises(ValueError, match="min_distance_m"):
        DrAkOptions(min_distance_m=-0.5)


def test_the_start_point_is_exact_by_default():
    # the start (a manhole's surveyed point) carries no covariance of its own unless given
    t = np.arange(0.0, 5.0)
    odo = stream(ODO, t_s=t, distance_m=t * 0.5)
    heading = stream(HEADING, t_s=np.arange(0.05, 5.0, 0.1), heading_rad=np.zeros(50))
    track = DrAk().compute(context(heading, odo))
    np.testing.assert_array_equal(track.cov_enu_m2[0], np.zeros((3, 3)))
    assert track.cov_enu_m2[-1, 1, 1] > 0  # and the steps grow it


def test_live_with_a_single_compass_reading_after_the_steps(caplog):
    # one compass reading, later than every step: enough to give each step its bearing
    # (the last reading), so all epochs come out, as in batch
    t = np.arange(0.0, 4.0)
    odo = stream(ODO, t_s=t, distance_m=t * 0.5)
    heading = stream(HEADING, t_s=np.array([3.5]), heading_rad=np.array([0.5 * math.pi]))
    live = DrAk().live(context(heading, odo))
    out = [live.update(odo.ref, odo.records), live.update(heading.ref, heading.records),
           live.finish()]
    parts = [tr for tr in out if tr is not None]
    east = np.concatenate([p.enu_m[:, 0] for p in parts]) - START[0]
    np.testing.assert_allclose(east, [0.0, 0.5, 1.0, 1.5], atol=1e-9)  # grid east, 90 deg
    # batch says so: the three steps (0-1, 1-2, 2-3 s) had no reading within them
    with caplog.at_level("INFO", logger="ns1002_plugins.positioning.dr_ak"):
        batch = DrAk().compute(context(heading, odo))
    np.testing.assert_allclose(batch.enu_m[:, 0] - START[0], east, atol=1e-9)
    assert "3 steps without a compass reading use the last reading" in caplog.text


def _rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def _ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _rx(a):
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def test_a_full_attitude_through_a_tilted_mounting_gives_the_bodys_yaw():
    # an AHRS mounted 30 deg in azimuth and tilted 20 deg about the body's y axis, reading
    # roll 0.1, pitch -0.2, yaw 1.0 rad: the body's yaw is that of C_nb = C_ns C_bs^T (Z-Y-X
    # written out here), not the yaw less the mounting's azimuth, which differs by ~0.02 rad
    c_bs = _rz(math.radians(30)) @ _ry(math.radians(20))
    roll, pitch, yaw = 0.1, -0.2, 1.0
    c_nb = _rz(yaw) @ _ry(pitch) @ _rx(roll) @ c_bs.T
    want = math.atan2(c_nb[1, 0], c_nb[0, 0])
    assert abs(want - (yaw - math.radians(30))) > 0.01  # the two rules are told apart
    got = heading_of({"yaw_rad": np.array([yaw]), "roll_rad": np.array([roll]),
                      "pitch_rad": np.array([pitch])}, c_bs)
    assert got[0] == pytest.approx(want, abs=1e-12)  # rotations of O(1) numbers: round-off


def test_the_standstill_end_inside_the_distances_starts_the_dead_reckoning():
    # imu_static's standstill ends at 4 s, inside the odometer's 0-9 s: the vehicle stood on
    # the start point until then, so the 1 m the odometer counted before (a wheel turned
    # while parking) moves nothing; from 4 s on 0.5 m/s: 2.5 m from the start at 9 s
    t = np.arange(0.0, 10.0)
    d = np.where(t < 4, 0.25 * t, 1.0 + 0.5 * (t - 4))
    odo = stream(ODO, t_s=t, distance_m=d)
    heading = stream(HEADING, t_s=np.arange(0.05, 10.0, 0.1), heading_rad=np.full(100, 0.3))
    static = CalibrationResult({"t1_s": (4.0, "s")})
    track = DrAk().compute(context(heading, odo, {"imu_bias": static}))
    assert track.t_s[0] >= 4.0
    moved = np.hypot(*(track.enu_m[-1, :2] - np.array(START[:2])))
    assert track.t_s[-1] == 9.0
    assert moved == pytest.approx(2.5, abs=1e-9)  # steps along one bearing: exact sums


def test_dead_reckon_sums_the_steps_from_the_start():
    # 3 m due north, then 4 m due east, then 2 m due south (bearings clockwise from grid
    # north): from (10, 20) to (10, 23), (14, 23), (14, 21); from 0 by default
    dist, bearing = np.array([3.0, 4.0, 2.0]), np.array([0.0, math.pi / 2, math.pi])
    want = np.array([[10.0, 23.0], [14.0, 23.0], [14.0, 21.0]])
    en, _ = dead_reckon(dist, bearing, 0.01, 0.01, en0_m=np.array([10.0, 20.0]))
    np.testing.assert_allclose(en, want, atol=1e-12)  # sin/cos of pi/2, pi: round-off only
    en, _ = dead_reckon(dist, bearing, 0.01, 0.01)
    np.testing.assert_allclose(en, want - [10.0, 20.0], atol=1e-12)


def test_two_distance_epochs_suffice_and_a_small_step_back_is_refused():
    # the fewest epochs DR-AK can use is two (one step of 1 m north); a distance time going
    # back by 0.5 s (less than a second) is refused like any other
    heading = stream(HEADING, t_s=np.arange(0.05, 3.0, 0.1), heading_rad=np.zeros(30))
    odo = stream(ODO, t_s=np.array([0.0, 1.0]), distance_m=np.array([0.0, 1.0]))
    track = DrAk().compute(context(heading, odo))
    assert track.t_s.tolist() == [0.0, 1.0]
    assert np.hypot(*(track.enu_m[-1, :2] - np.array(START[:2]))) == pytest.approx(1.0, abs=1e-9)
    back = stream(ODO, t_s=np.array([0.0, 1.0, 0.5, 2.0]), distance_m=np.arange(4.0))
    with pytest.raises(ProcessingError, match="does not follow the previous one"):
        DrAk().compute(context(heading, back))


# --- sample 6's survivors (seed 26; tools/mutation.py, docs/testing.md) --------------------

def test_live_returns_every_ready_epoch_at_once_and_its_time():
    # 0.5 m/s north, the compass read to 10.95 s: the odometer's batch (0 .. 10 s) is ready
    # as a whole, so its one update returns all eleven epochs, and the live form's time is
    # the last of them
    t = np.arange(0.0, 11.0)
    odo = stream(ODO, t_s=t, distance_m=t * 0.5)
    heading = stream(HEADING, t_s=np.arange(0.05, 11.0, 0.1), heading_rad=np.zeros(110))
    live = DrAk().live(context(heading, odo))
    live.update(heading.ref, heading.records)
    out = live.update(odo.ref, odo.records)
    assert out.t_s.tolist() == t.tolist()
    np.testing.assert_allclose(out.enu_m[:, 1] - START[1], t * 0.5, atol=1e-12)
    assert live.t_s == 10.0


def test_live_skips_a_distance_that_is_not_a_number():
    # the odometer's reading at 3 s is NaN (a dropped field): that epoch is left out, the
    # others step 0.5 m north each (1.0 m from 2 s to 4 s)
    t = np.arange(0.0, 6.0)
    dist = t * 0.5
    dist[3] = np.nan
    odo = stream(ODO, t_s=t, distance_m=dist)
    heading = stream(HEADING, t_s=np.arange(0.05, 6.0, 0.1), heading_rad=np.zeros(60))
    live = DrAk().live(context(heading, odo))
    parts = [live.update(heading.ref, heading.records), live.update(odo.ref, odo.records),
             live.finish()]
    parts = [p for p in parts if p is not None]
    assert np.concatenate([p.t_s for p in parts]).tolist() == [0.0, 1.0, 2.0, 4.0, 5.0]
    north = np.concatenate([p.enu_m[:, 1] for p in parts]) - START[1]
    np.testing.assert_allclose(north, [0.0, 0.5, 1.0, 2.0, 2.5], atol=1e-12)


@pytest.mark.parametrize(("reference", "options"), [
    ("true", {"declination_rad": 0.3}),
    ("grid", {"declination_rad": 0.3, "convergence_rad": 0.2})])
def test_a_true_north_or_grid_compass_takes_no_declination(reference, options, caplog):
    # a compass referenced to true north reads 90 deg: with convergence 0 the steps go due
    # grid east, whatever declination_rad says (it is for magnetic headings only); one
    # referenced to grid north (seed 27) takes neither declination nor convergence, and its
    # facts say so (0 and 0). Every step holds ten readings (10 Hz, 1 s steps), so none is
    # reported as without a reading
    t = np.arange(0.0, 5.0)
    odo = stream(ODO, t_s=t, distance_m=t * 0.5)
    spec = StreamSpec("heading", "heading", (Column("heading_rad", "float64", "rad"),),
                      attrs={"reference": reference})
    heading = stream(spec, t_s=np.arange(0.05, 5.0, 0.1), heading_rad=np.full(50, math.pi / 2))
    with caplog.at_level("INFO", logger="ns1002_plugins.positioning.dr_ak"):
        prop = DrAk(DrAkOptions(**options)).propagator(context(heading, odo))
        track = prop.advance(math.inf)
    np.testing.assert_allclose(track.enu_m[:, 0] - START[0], t * 0.5, atol=1e-9)
    np.testing.assert_allclose(track.enu_m[:, 1] - START[1], 0.0, atol=1e-9)
    assert prop.facts["declination_rad"] == 0.0
    assert prop.facts["convergence_rad"] == 0.0
    assert "without a compass reading" not in caplog.text


# --- sample 8's survivors (seed 28; tools/mutation.py, docs/testing.md) --------------------

@pytest.mark.parametrize(("roll", "pitch"), [(0.1, math.nan), (math.nan, -0.2),
                                             (math.nan, math.nan)])
def test_an_attitude_without_roll_or_pitch_loses_only_the_mountings_azimuth(roll, pitch,
                                                                              caplog):
    # an AHRS mounted 30 deg in azimuth (C_bs a rotation about z) whose records lack roll,
    # pitch or both: no C_nb can be formed, so the yaw (1.0 rad) loses the mounting's azimuth
    # only, 1.0 - 30 deg, as a heading sensor's would, and the log says so
    with caplog.at_level("WARNING", logger="ns1002_plugins.positioning.dr_ak"):
        got = heading_of({"yaw_rad": np.array([1.0]), "roll_rad": np.array([roll]),
                          "pitch_rad": np.array([pitch])}, _rz(math.radians(30)))
    assert got[0] == pytest.approx(1.0 - math.radians(30), abs=1e-12)
    assert "attitude records without roll/pitch" in caplog.text


# --- sample 9's survivors (seed 29; tools/mutation.py, docs/testing.md) --------------------

def test_a_start_point_given_a_sigma_starts_with_it_in_batch_and_live():
    # initial_sigma_m = 0.5: the start's covariance is 0.25 m^2 in east and north (the
    # surveyed point's own), none in height and none between the axes
    t = np.arange(0.0, 5.0)
    odo = stream(ODO, t_s=t, distance_m=t * 0.5)
    heading = stream(HEADING, t_s=np.arange(0.05, 5.0, 0.1), heading_rad=np.zeros(50))
    plugin = DrAk(DrAkOptions(initial_sigma_m=0.5))
    batch = plugin.compute(context(heading, odo))
    live = plugin.live(context(heading, odo))
    parts = [live.update(heading.ref, heading.records), live.update(odo.ref, odo.records),
             live.finish()]
    first = next(p for p in parts if p is not None)
    for track in (batch, first):
        np.testing.assert_array_equal(track.cov_enu_m2[0], np.diag([0.25, 0.25, 0.0]))


# --- sample 12's survivors (seed 32; tools/mutation.py, docs/testing.md) -------------------

def test_a_standstill_ending_after_the_distances_leaves_the_start_at_the_first_epoch():
    # imu_static's standstill ends at 10 s, after the odometer's last epoch (4 s): it does not
    # lie in this stream, so the traverse starts at the first distance epoch (docs/dr_ak.md,
    # t_start_s), 0.5 m/s due north: 2 m from the start at 4 s
    t = np.arange(0.0, 5.0)
    odo = stream(ODO, t_s=t, distance_m=0.5 * t)
    heading = stream(HEADING, t_s=np.arange(0.05, 5.0, 0.1), heading_rad=np.zeros(50))
    static = CalibrationResult({"t1_s": (10.0, "s")})
    track = DrAk().compute(context(heading, odo, {"imu_bias": static}))
    assert track.t_s.tolist() == t.tolist()
    np.testing.assert_allclose(track.enu_m[:, 1] - START[1], 0.5 * t, atol=1e-9)


def test_a_time_going_back_names_its_own_epoch_at_any_rate():
    # a 2 Hz odometer: 0, 0.5, 1.0 s, then 0.8 s, back 0.2 s: epoch 3 is the one that does
    # not follow (the earlier steps, 0.5 s, are forward however short)
    heading = stream(HEADING, t_s=np.arange(0.05, 3.0, 0.1), heading_rad=np.zeros(30))
    back = stream(ODO, t_s=[0.0, 0.5, 1.0, 0.8], distance_m=[0.0, 0.5, 1.0, 1.5])
    with pytest.raises(ProcessingError, match=r"distance epoch 3 \(t=0\.800000 s\)"):
        DrAk().compute(context(heading, back))


def test_live_gives_the_start_at_once_and_holds_a_step_for_a_later_compass_reading():
    # 0.5 m/s; the compass reads north (0) before 2 s, grid east (90 deg) from 2 s on. The
    # odometer's epochs (0-3 s) arrive first: the start needs no heading, so it comes out at
    # once, on the start point, and no step does. Readings to 1.45 s complete the step to
    # 1 s (0.5 m north); those to 3.95 s the steps to 2 s (north, 1.0 m) and to 3 s (east,
    # 0.5 m), each with its own interval's readings
    t = np.arange(0.0, 4.0)
    odo = stream(ODO, t_s=t, distance_m=0.5 * t)
    t_c = np.arange(0.05, 4.0, 0.1)
    rec = {"t_s": t_c, "heading_rad": np.where(t_c < 2.0, 0.0, 0.5 * math.pi)}
    live = DrAk().live(context(stream(HEADING, **rec), odo))
    first = live.update(odo.ref, odo.records)
    assert first.t_s.tolist() == [0.0]
    np.testing.assert_array_equal(first.enu_m, [START])
    early = t_c < 1.5
    second = live.update("x.heading", {k: v[early] for k, v in rec.items()})
    assert second.t_s.tolist() == [1.0]
    np.testing.assert_allclose(second.enu_m[:, :2] - START[:2], [[0.0, 0.5]], atol=1e-12)
    third = live.update("x.heading", {k: v[~early] for k, v in rec.items()})
    assert third.t_s.tolist() == [2.0, 3.0]
    np.testing.assert_allclose(third.enu_m[:, :2] - START[:2], [[0.0, 1.0], [0.5, 1.0]],
                               atol=1e-12)


# --- sample 13's survivors (seed 33; tools/mutation.py, docs/testing.md) -------------------

@pytest.mark.parametrize("name", ["min_distance_m", "sigma_distance_m", "sigma_heading_rad",
                                  "initial_sigma_m"])
def test_a_length_or_sigma_option_accepts_zero_and_refuses_a_negative_by_name(name):
    # a minimum step, a sigma, a start point's sigma: 0 is the least each can be (the
    # original's no minimum, an exact start point); anything below it, however little, is
    # refused with the option's name
    assert getattr(DrAkOptions(**{name: 0.0}), name) == 0.0
    with pytest.raises(ValueError, match=rf"^'{name}' must be >= 0: -1e-06$"):
        DrAkOptions(**{name: -1e-6})


@pytest.mark.parametrize("mode", ["mean", "last"])
def test_live_waits_past_compass_readings_that_share_the_epochs_time(mode):
    # a compass whose readings are stamped to the half second, two of them at 1.0 s (0 and
    # 60 deg: the same time stamp, in that order), fed one reading at a time after the
    # odometer (0.5 m/s, epochs 0, 1, 2 s). A reading AT an epoch's time does not complete
    # its step (docs/live.md: it waits for one later than it), since another may share the
    # time: the step to 1 s comes out with the reading at 1.5 s only, and holds both
    # readings at 1.0 s, as batch's interval (0, 1] does. Its bearing, by hand:
    #   mean of 0, 0, 60 deg: atan2(sin 60, 2 + cos 60) = atan2(sqrt 3 / 2, 5 / 2), whose
    #   sine and cosine are sqrt 3 / (2 sqrt 7) and 5 / (2 sqrt 7) (hypotenuse sqrt 7);
    #   last: the later reading at 1.0 s, 60 deg.
    # The step to 2 s is due east (90 deg) in both: east 0.5 m more
    odo = stream(ODO, t_s=[0.0, 1.0, 2.0], distance_m=[0.0, 0.5, 1.0])
    t_c = np.array([0.5, 1.0, 1.0, 1.5, 2.0, 2.5])
    deg = np.array([0.0, 0.0, 60.0, 90.0, 90.0, 90.0])
    heading = stream(HEADING, t_s=t_c, heading_rad=np.radians(deg))
    if mode == "mean":
        first = 0.5 * np.array([math.sqrt(3) / (2 * math.sqrt(7)), 5 / (2 * math.sqrt(7))])
    else:
        first = 0.5 * np.array([math.sin(60 * DEG), math.cos(60 * DEG)])
    want = np.array([[0.0, 0.0], first, first + np.array([0.5, 0.0])]) + START[:2]
    opts = DrAkOptions(heading_mode=mode)
    live = DrAk(opts).live(context(heading, odo))
    start = live.update(odo.ref, odo.records)
    assert start.t_s.tolist() == [0.0]
    out = [live.update(heading.ref, {"t_s": t_c[i:i + 1], "heading_rad": np.radians(deg[i:i + 1])})
           for i in range(len(t_c))]
    # the step to 1 s on the reading at 1.5 s (the 4th), the one to 2 s on 2.5 s (the 6th)
    assert [o is not None for o in out] == [False, False, False, True, False, True]
    assert out[3].t_s.tolist() == [1.0] and out[5].t_s.tolist() == [2.0]
    np.testing.assert_allclose(np.concatenate([start.enu_m, out[3].enu_m, out[5].enu_m])[:, :2],
                               want, rtol=0, atol=1e-12)
    batch = DrAk(opts).compute(context(heading, odo))
    np.testing.assert_allclose(batch.enu_m[:, :2], want, rtol=0, atol=1e-12)
