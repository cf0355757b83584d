"""imu_growth: Allan deviation and the interval method on synthetic white noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ns1002_core.interfaces import Context, Mounting, Site, StreamInput
from ns1002_core.nav.gravity import normal_gravity
from ns1002_core.nav.growth import Growth
from ns1002_core.options import build_options
from ns1002_core.streams import Column, StreamSpec
from ns1002_plugins.calibration.imu_growth import (
    ImuGrowth,
    Options,
    allan_deviation,
    noise_parameters,
)
from ns1002_plugins.calibration.imu_static import expected_specific_force
from ns1002_plugins.positioning.dr_imu import DrImu
from ns1002_plugins.positioning.dr_imu import Options as DrOptions
from tests.docfigures import stated

LAT = math.radians(57.0)
G = normal_gravity(LAT)
SITE = Site(latitude_rad=LAT, start_heading_rad=0.0)
INERTIAL = StreamSpec("inertial", "inertial", (Column("gyro_radps", "float64", "rad/s", shape=(3,)),
                                               Column("accel_mps2", "float64", "m/s^2",
                                                      shape=(3,))))
ARW = 2.25 * math.pi / 180 / 60  # rad/sqrt(s), IMU400CC spec
VRW = 0.1 / 60  # m/s/sqrt(s)


def white_imu(rng, duration_s, rate_hz=50.0, gyro_bias=(1e-4, -2e-4, 9e-4)):
    t = np.arange(0, duration_s, 1 / rate_hz)
    n = len(t)
    gyro = np.array(gyro_bias) + rng.normal(0, ARW * math.sqrt(rate_hz), (n, 3))
    accel = (expected_specific_force(0.01, -0.02, G) + np.array([1e-3, 2e-3, -1e-3])
             + rng.normal(0, VRW * math.sqrt(rate_hz), (n, 3)))
    return StreamInput("imu.inertial", INERTIAL, {"t_s": t, "gyro_radps": gyro,
                                                   "accel_mps2": accel}, Mounting(), "imu400cc")


def test_allan_slope_of_white_noise_is_minus_one_half():
    rng = np.random.default_rng(21)
    tau0, sigma = 0.01, 0.3
    tau, adev = allan_deviation(rng.normal(0, sigma, (200_000, 2)), tau0)
    keep = tau <= tau[-1] / 10  # the long taus have few clusters
    slope = np.polyfit(np.log10(tau[keep]), np.log10(adev[keep]), 1)[0]
    assert slope == pytest.approx(-0.5, rel=0.10)
    # white noise of density N: sigma(tau) = N / sqrt(tau) with N = sigma sqrt(tau0)
    n_coef, _ = noise_parameters(tau, adev)
    np.testing.assert_allclose(n_coef, sigma * math.sqrt(tau0), rtol=0.10)


def test_allan_of_a_random_walk_rises_with_slope_one_half():
    # rate random walk K: sigma(tau) = K sqrt(tau / 3) (IEEE 952 table C.2)
    rng = np.random.default_rng(22)
    tau0, k = 0.01, 0.02
    rate = np.cumsum(rng.normal(0, k * math.sqrt(tau0), 200_000))
    tau, adev = allan_deviation(rate, tau0)
    keep = (tau >= 1.0) & (tau <= tau[-1] / 10)
    slope = np.polyfit(np.log10(tau[keep]), np.log10(adev[keep, 0]), 1)[0]
    assert slope == pytest.approx(0.5, rel=0.15)


def test_noise_parameters_recovered_from_a_static_recording():
    res = ImuGrowth(Options(methods=("allan",))).calibrate(
        Context(inputs={"imu": [white_imu(np.random.default_rng(23), 600.0)]}, site=SITE))
    # 30 000 samples: over seeds 0-4 the estimates scatter by at most 3 %
    np.testing.assert_allclose(res["arw_rad_per_sqrt_s"], ARW, rtol=0.05)
    np.testing.assert_allclose(res["vrw_mps_per_sqrt_s"], VRW, rtol=0.05)
    assert res["allan_gyro_radps"].shape == (len(res["allan_tau_s"]), 3)
    # no flicker floor in white noise: the Allan curve falls as N / sqrt(tau) to the longest
    # tau, so the 'instability' (the floor / 0.664, IEEE 952 C.1) is N / sqrt(tau_max) / 0.664
    # in rad/s. At tau_max a quarter of the record leaves ~4 clusters: a factor ~2 of scatter.
    floor = ARW / math.sqrt(res["allan_tau_s"][-1]) / math.sqrt(2 * math.log(2) / math.pi)
    assert np.all((res["bias_instability_radps"] > floor / 2.5)
                  & (res["bias_instability_radps"] < floor * 2.0))


@pytest.mark.parametrize("gyro_bias", [(1e-4, -2e-4, 9e-4), (0.05, -2e-4, 9e-4)])
def test_interval_method_matches_the_noise_model(gyro_bias):
    # (seed 30: also with an uncalibrated gyro bias of 0.05 rad/s, 2.9 deg/s, about x: the
    # recording's own mean rate is taken off first, so the intervals see the noise alone;
    # were it added instead, a 120 s interval would roll 12 rad and the variances not follow)
    rng = np.random.default_rng(24)
    imu = white_imu(rng, 1800.0, rate_hz=20.0, gyro_bias=gyro_bias)
    res = ImuGrowth(Options(methods=("interval",), degree=4,
                            interval_lengths_s=(5.0, 10.0, 20.0, 30.0, 60.0, 90.0, 120.0))
                    ).calibrate(Context(inputs={"imu": [imu]}, site=SITE))
    L, var_e, var_n, m = res["interval_s"], res["var_e_m2"], res["var_n_m2"], res["n_intervals"]
    model = Growth(ARW, VRW, 0.0, 0.0, G).horizontal_m2(L)
    # each variance from m intervals has a relative sd of sqrt(2/(m-1)) (15 % .. 50 %); the
    # mean log-ratio over 7 lengths and two axes is good to about 15 %
    ratio = np.log(np.r_[var_e, var_n] / np.r_[model, model])
    assert abs(ratio.mean()) < 0.3
    assert np.all(np.abs(ratio) < 3 * np.sqrt(2 / (np.r_[m, m] - 1)) + 0.1)
    from numpy.polynomial import polynomial as P

    fit = P.polyval(L, res["poly_e_m2"])
    assert res["poly_e_m2"][0] == 0.0 and res["valid_until_s"] == pytest.approx(120.0, abs=0.1)
    assert np.all(np.abs(np.log(fit / var_e)) < 1.0)


def test_dr_imu_uses_the_interval_polynomials():
    rng = np.random.default_rng(25)
    cal = ImuGrowth(Options(methods=("interval",), degree=3,
                            interval_lengths_s=(5.0, 10.0, 20.0, 40.0, 60.0))
                    ).calibrate(Context(inputs={"imu": [white_imu(rng, 900.0, 20.0)]},
                                        site=SITE))
    from numpy.polynomial import polynomial as P

    # the fit: var(0) = 0 plus degree 3 terms, through each interval's variance within
    # 3 of that variance's own relative sigma sqrt(2 / (m - 1)) (m intervals of that length)
    poly, L, m = cal["poly_e_m2"], cal["interval_s"], cal["n_intervals"]
    assert len(poly) == 4 and poly[0] == 0.0
    np.testing.assert_array_less(np.abs(P.polyval(L, poly) - cal["var_e_m2"]),
                                 3 * cal["var_e_m2"] * np.sqrt(2 / (m - 1)))
    imu = white_imu(rng, 100.0, 20.0)
    ctx = Context(inputs={"imu": [imu]}, calibration={"growth": cal}, site=SITE)
    track = DrImu(DrOptions(growth_model="interval")).compute(ctx)

    k = np.searchsorted(track.t_s, 30.0)
    assert track.cov_enu_m2[k, 0, 0] == pytest.approx(P.polyval(track.t_s[k],
                                                                cal["poly_e_m2"]), rel=1e-9)
    # beyond valid_until_s the noise model continues the growth
    assert np.all(np.diff(track.cov_enu_m2[track.t_s > 60.0, 0, 0]) >= 0)


@pytest.mark.parametrize("degree", [17, 8])
def test_too_short_for_the_degree_is_explained(degree):
    # 2 min at 20 Hz hold 3 intervals of at most 30 s (2399 // 600 = 3; 40 s: 2): 8 lengths,
    # 1-5, 10, 20, 30 s, too few for the original's degree 17; and for degree 8 (seed 28):
    # its 8 coefficients (no constant) would pass through all 8 points, with no length left
    # over to average the variances' scatter, so d + 1 lengths are asked for
    imu = white_imu(np.random.default_rng(26), 120.0, 20.0)
    with pytest.raises(ValueError, match=f"8 usable interval lengths for a degree {degree} "):
        ImuGrowth(Options(methods=("interval",), degree=degree)).calibrate(
            Context(inputs={"imu": [imu]}, site=SITE))


def test_default_interval_lengths_are_the_originals():
    # spec 7.2: intervals of 1, 2, 3, 4, 5, 10, 20, ..., 270 s
    assert Options().interval_lengths_s == (1.0, 2.0, 3.0, 4.0, 5.0,
                                            *(float(k) for k in range(10, 271, 10)))


def test_interval_lengths_and_the_sigma_of_each_variance():
    # 20 Hz: a 5 s interval is 100 steps, from its first sample to its 101st, so its length
    # is 5 s exactly; a variance from m intervals has a standard error of its square root
    # of sigma / sqrt(2 (m - 1)) (the sample standard deviation of m Gaussian values)
    imu = white_imu(np.random.default_rng(27), 600.0, rate_hz=20.0)
    lengths = (5.0, 10.0, 20.0, 30.0, 60.0)
    res = ImuGrowth(Options(methods=("interval",), degree=2, interval_lengths_s=lengths)
                    ).calibrate(Context(inputs={"imu": [imu]}, site=SITE))
    np.testing.assert_allclose(res["interval_s"], lengths, rtol=0, atol=1e-9)
    m = res["n_intervals"]
    assert list(m) == [119, 59, 29, 19, 9]  # (12000 - 1) // steps: whole intervals only
    for axis in "en":
        np.testing.assert_allclose(res[f"sigma_sigma_{axis}_m"] / np.sqrt(res[f"var_{axis}_m2"]),
                                   1 / np.sqrt(2 * (m - 1)), rtol=1e-12)


def test_the_random_walk_is_read_where_the_clusters_are_many():
    # slope -1/2 is reached at 10 s = tau_max / 10 and kept beyond, where a recording holds
    # few clusters (here also twice as high: a few unlucky clusters); before, the slope runs
    # from -0.2 to -0.5 (log10 adev = -0.2 x - 0.05 x^2, x = log10 tau + 2). The coefficient
    # comes from the short taus' end, where adev sqrt(tau) is 0.25 .. 0.28, not from the
    # shortest (0.1) nor from the long ones (0.56)
    tau = np.logspace(-2, 2, 41)
    x = np.log10(tau) + 2
    la = np.where(tau <= 10.0, -0.2 * x - 0.05 * x**2, -1.05 - 0.5 * (x - 3) + np.log10(2.0))
    n_coef, _ = noise_parameters(tau, 10 ** la[:, None])
    assert 0.24 < n_coef[0] < 0.29


def test_the_standstill_rule_is_imu_statics():
    from ns1002_plugins.calibration.imu_static import Options as StaticOptions

    o, s = Options(), StaticOptions()
    assert (o.gyro_threshold_radps, o.accel_threshold_mps2, o.noise_factor, o.window_s) == (
        s.gyro_threshold_radps, s.accel_threshold_mps2, s.noise_factor, s.window_s)


def test_the_standstill_times_are_its_first_and_last_samples():
    # the whole 120 s record (50 Hz) stands still: t0_s, t1_s are its first and last sample
    # (DR and DR-AK start where a calibration's t1_s says the standstill ended)
    imu = white_imu(np.random.default_rng(31), 120.0)
    imu.records["t_s"] = imu.records["t_s"] + 40.0
    res = ImuGrowth(Options(methods=("allan",))).calibrate(
        Context(inputs={"imu": [imu]}, site=SITE))
    assert res["t0_s"] == 40.0
    assert res["t1_s"] == pytest.approx(40.0 + 5999 / 50.0, abs=1e-9)
    assert res["duration_s"] == pytest.approx(5999 / 50.0, abs=1e-9)


def test_the_bias_instability_is_the_allan_floor_over_0_664():
    # IEEE 952 C.1: a flicker floor B sits at B sqrt(2 ln 2 / pi) = 0.664 B on the Allan
    # curve; a hand-made curve N / sqrt(tau) + 0.664 B at its floor reads back B
    from ns1002_plugins.calibration.imu_growth import noise_parameters

    tau = np.logspace(-2, 3, 51)
    n_, b_ = 1e-4, 2e-5  # the floor from tau = 56 s on
    floor = b_ * math.sqrt(2 * math.log(2) / math.pi)
    adev = np.maximum(n_ / np.sqrt(tau), floor)[:, None]
    _, b = noise_parameters(tau, adev)
    assert b[0] == pytest.approx(b_, rel=1e-12)


def test_the_default_polynomials_are_of_degree_6():
    # the option's default (docs/validation.md: degree 6, the original 17): seven
    # coefficients per axis, the constant 0 (no growth at the start)
    imu = white_imu(np.random.default_rng(25), 1800.0, rate_hz=20.0)
    res = ImuGrowth(Options(methods=("interval",))).calibrate(
        Context(inputs={"imu": [imu]}, site=SITE))
    assert res["degree"] == 6
    assert len(res["poly_e_m2"]) == 7 and res["poly_e_m2"][0] == 0.0


# --- sample 5's open survivors (tools/mutation.py, docs/testing.md) -----------------------

def test_without_a_minus_one_half_slope_the_nearest_slope_gives_the_random_walk():
    # a hand-made curve with no point within 0.1 of slope -1/2: slope -0.99 up to 0.1 s
    # (adev sqrt(tau) 0.98 .. 0.32), then two decades lower with slope -0.38 (0.12 from
    # -1/2, adev sqrt(tau) = 10^(-2.38 + 0.12 log10 tau): 0.0033 at 0.13 s .. 0.0055 at
    # 10 s = tau_max / 10); the nearest slope is -0.38's, so the coefficient is on that
    # branch, not on the steep one (0.49 from -1/2)
    tau = np.logspace(-2, 2, 41)
    x = np.log10(tau)
    la = np.where(x <= -1 + 1e-9, -0.99 * (x + 1), -2.0 - 0.38 * (x + 1))
    n_coef, _ = noise_parameters(tau, 10 ** la[:, None])
    assert 0.0032 < n_coef[0] < 0.0056


def test_the_growth_polynomial_is_the_least_squares_fit_weighted_by_each_variances_sigma():
    # the variances' polynomial is fitted through 0 with each variance weighted by 1 / its
    # standard deviation, var x sqrt(2 / (m - 1)) for a sample variance of m Gaussian ends:
    # the weighted normal equations written here in t (not the plugin's t / T), for a
    # degree-2 polynomial through five lengths with 119 .. 9 intervals
    imu = white_imu(np.random.default_rng(27), 600.0, rate_hz=20.0)
    lengths = (5.0, 10.0, 20.0, 30.0, 60.0)
    res = ImuGrowth(Options(methods=("interval",), degree=2, interval_lengths_s=lengths)
                    ).calibrate(Context(inputs={"imu": [imu]}, site=SITE))
    t, m = np.asarray(res["interval_s"]), np.asarray(res["n_intervals"], float)
    for axis in "en":
        var = np.asarray(res[f"var_{axis}_m2"])
        w = 1.0 / (var * np.sqrt(2.0 / (m - 1))) ** 2
        x = np.stack([t, t**2], 1)
        want = np.linalg.solve(x.T @ (w[:, None] * x), x.T @ (w * var))
        np.testing.assert_allclose(res[f"poly_{axis}_m2"], [0.0, *want], rtol=1e-9)


def test_the_floors_first_point_is_on_the_random_walks_side():
    # slope -1 (quantisation noise) down to a flat floor of 1e-3 from 1 s on: the central
    # difference at the floor's first point (tau = 1 s, the curve's minimum) is (-1 + 0) / 2
    # = -1/2, the only point of slope -1/2 +- 0.1, so N = 1e-3 x sqrt(1 s) is read there
    # (the minimum belongs to the side left of the floor), not at the -1 branch's start
    tau = np.logspace(-2, 2, 41)
    x = np.log10(tau)
    la = np.where(x <= 1e-9, -x - 3.0, -3.0)
    n_coef, _ = noise_parameters(tau, 10 ** la[:, None])
    assert n_coef[0] == pytest.approx(1e-3, rel=1e-9)


def test_the_cluster_sizes_span_each_decade_in_equal_steps_both_ends_included():
    # (seed 27.) 4000 samples at 100 Hz, max_fraction 1/4: cluster sizes from 1 to 1000, three
    # per decade, so 3 x 3 + 1 = 10 sizes, m = 10^(i/3) rounded, i = 0..9 (10^(1/3) = 2.154,
    # 10^(2/3) = 4.642): 1, 2, 5, 10, 22, 46, 100, 215, 464, 1000, tau = m x 10 ms
    rate = np.random.default_rng(27).normal(0.0, 1.0, (4000, 1))
    tau, adev = allan_deviation(rate, 0.01, points_per_decade=3)
    m = [1, 2, 5, 10, 22, 46, 100, 215, 464, 1000]
    np.testing.assert_allclose(tau, np.array(m) * 0.01, rtol=1e-12)
    assert adev.shape == (10, 1)


def test_the_random_walk_is_read_on_the_minus_one_half_slope_not_on_a_flat_stretch():
    # (seed 30.) log10 adev flat at -1 up to tau = 0.1 s, then slope -1/2 down to the minimum
    # at 10 s (= tau_max / 10), then rising: on the -1/2 stretch adev sqrt(tau) is
    # 10^(-1 - (x + 1) / 2 + x / 2) = 10^-1.5 exactly (x = log10 tau); the flat points, also
    # left of the minimum, are not the random walk's (their adev sqrt(tau) is 0.01 .. 0.03)
    tau = np.logspace(-2, 2, 41)
    x = np.log10(tau)
    la = np.select([x <= -1 + 1e-9, x <= 1 + 1e-9], [-1.0, -1.5 - 0.5 * x], -2.5 + 0.5 * x)
    n_coef, _ = noise_parameters(tau, 10 ** la[:, None])
    assert n_coef[0] == pytest.approx(10**-1.5, rel=1e-9)


# --- sample 12's survivors (seed 32; tools/mutation.py, docs/testing.md) -------------------

def test_the_east_and_north_variances_are_each_their_own_axis():
    # heading north, bank and elevation about 0: the body's y accelerometer drives east, its
    # x north. Gyro noise-free, accelerometer white noise 3 VRW on y and VRW on x: a velocity
    # random walk q gives a position variance q^2 t^3 / 3, so var_e / var_n = 9 at every
    # length. 600 s at 20 Hz, lengths 1-20 s (599 .. 29 intervals): each log-ratio has a sd
    # of about sqrt(2 x 2 / (m - 1)) (0.08 .. 0.38), their mean over five lengths one of 0.10:
    # within 0.3 (3 sigma) of ln 9 = 2.20 (seed 32: 2.03; var_e = var_n would give 0)
    rng = np.random.default_rng(32)
    t = np.arange(0, 600.0, 0.05)
    n = len(t)
    gyro = np.tile([1e-4, -2e-4, 9e-4], (n, 1))
    accel = np.tile(expected_specific_force(0.0, 0.0, G), (n, 1))
    accel[:, 0] += rng.normal(0, VRW * math.sqrt(20.0), n)
    accel[:, 1] += rng.normal(0, 3 * VRW * math.sqrt(20.0), n)
    imu = StreamInput("imu.inertial", INERTIAL, {"t_s": t, "gyro_radps": gyro,
                                                 "accel_mps2": accel}, Mounting(), "imu400cc")
    res = ImuGrowth(Options(methods=("interval",), degree=2,
                            interval_lengths_s=(1.0, 2.0, 5.0, 10.0, 20.0))
                    ).calibrate(Context(inputs={"imu": [imu]}, site=SITE))
    ratio = np.log(res["var_e_m2"] / res["var_n_m2"])
    assert abs(ratio.mean() - math.log(9.0)) < 0.3
    L = res["interval_s"]
    assert np.all(np.abs(np.log(res["var_n_m2"] / (VRW**2 * L**3 / 3))) < 1.0)


def test_the_allan_curve_has_the_documented_points_per_decade():
    # docs/calibration.md: cluster sizes on a logarithmic grid, points_per_decade (10). A
    # 4000-sample record (50 Hz, 80 s, standing still throughout) has m_max = 1000; between
    # m = 100 and 1000 the grid is 10^(2 + i / 10), i = 0..10, rounded: 100, 126 (10^0.1 =
    # 1.2589), 158, 200, 251, 316, 398, 501, 631, 794, 1000
    per_decade = int(stated("docs/calibration.md",
                            r"\(`points_per_decade`, (\d+)\)")[0])
    assert per_decade == 10
    imu = white_imu(np.random.default_rng(33), 80.0)
    res = ImuGrowth(Options(methods=("allan",), standstill="all")).calibrate(
        Context(inputs={"imu": [imu]}, site=SITE))
    m = np.rint(np.asarray(res["allan_tau_s"]) / 0.02).astype(int)
    assert m[-1] == 1000
    assert m[m >= 100].tolist() == [100, 126, 158, 200, 251, 316, 398, 501, 631, 794, 1000]


def test_the_random_walk_is_not_read_past_a_tenth_of_the_longest_tau():
    # a hand-made curve on tau = 0.5, 1, 2, 4, 8, 10.5, 20, 40, 100 s (tau_max / 10 = 10 s):
    # log10 adev flat at 0 up to 8 s, falling with slope -1 to its minimum at 10.5 s, then
    # rising with slope +0.7. np.gradient's slope at 10.5 s is the spacing-weighted mean of
    # its two sides, (0.118 x 0.7 + 0.280 x (-1)) / 0.398 = -0.496 (log10 steps 0.118 and
    # 0.280), but 10.5 s is past tau_max / 10: not read. Left of it no slope is within 0.1 of
    # -1/2 (8 s: (0.301 x (-1) + 0.118 x 0) / 0.419 = -0.72; the flat points 0), so the
    # nearest, 8 s's, gives N = 10^0 x sqrt(8)
    tau = np.array([0.5, 1.0, 2.0, 4.0, 8.0, 10.5, 20.0, 40.0, 100.0])
    x = np.log10(tau)
    x8, x105 = math.log10(8.0), math.log10(10.5)
    la = np.select([x <= x8 + 1e-12, x <= x105 + 1e-12], [0.0, -(x - x8)],
                   -(x105 - x8) + 0.7 * (x - x105))
    n_coef, _ = noise_parameters(tau, 10 ** la[:, None])
    assert n_coef[0] == pytest.approx(math.sqrt(8.0), rel=1e-12)


@pytest.mark.parametrize(("n", "ok"), [(7, False), (8, True)])
def test_the_allan_deviation_needs_eight_samples(n, ok):
    # as its message says: 7 samples are refused, 8 give a curve (m_max = 8 // 4 = 2: m = 1,
    # 2; for the alternating +-1 rate the integrated x is 0, 1, 0, 1, ..: m = 1 gives second
    # differences of 2, sigma = sqrt(4 / 2) = sqrt(2); m = 2 gives 0)
    rate = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    if not ok:
        with pytest.raises(ValueError, match="need at least 8 samples, got 7"):
            allan_deviation(rate, 1.0)
        return
    tau, adev = allan_deviation(rate, 1.0)
    np.testing.assert_allclose(tau, [1.0, 2.0])
    np.testing.assert_allclose(adev[:, 0], [math.sqrt(2.0), 0.0], atol=1e-15)


def test_the_polynomial_degree_may_be_as_low_as_one():
    # degree's validator: at least 1 (a straight line through the origin) is accepted, 0
    # refused with the option's key
    _, problems = build_options(Options, {"degree": 1})
    assert problems == []
    _, problems = build_options(Options, {"degree": 0})
    assert problems and problems[0].key == "options.degree"


# --- sample 13's survivors (seed 33; tools/mutation.py, docs/testing.md) -------------------

def test_each_interval_variance_is_the_sample_variance_of_the_end_points():
    # 6 s at 10 Hz (61 samples), level, heading north, gyro 0, accelerometers reading only
    # gravity but for single-sample impulses of c = 1 m/s^2: north (x) +c at sample 5 and -c
    # at 55, east (y) +c at 12 and -c at 33. Each axis sums to 0, so the recording's own
    # bias and levelling are 0. With the trapezoidal mechanisation an impulse c at sample s
    # inside an interval of k steps moves its end point by c dt^2 (k - s) (the velocity
    # steps by c dt/2 at s and again at s + 1). In units of c dt^2 = 0.01 m:
    #   1 s intervals (k = 10, m = 6): north 5, 0, 0, 0, 0, -5; east 0, 8, 0, -7, 0, 0
    #   2 s intervals (k = 20, m = 3): north 15, 0, -5;          east 8, -7, 0
    # sample variances (sum of squares less m mean^2, over m - 1 degrees of freedom):
    #   north (50 - 0) / 5 = 10 and (250 - 3 (10/3)^2) / 2 = 108.33..;
    #   east (113 - 6 (1/6)^2) / 5 = 22.566.. and (113 - 3 (1/3)^2) / 2 = 56.33..
    n = 61
    t = np.arange(n) * 0.1
    accel = np.tile([0.0, 0.0, -G], (n, 1))
    accel[5, 0], accel[55, 0], accel[12, 1], accel[33, 1] = 1.0, -1.0, 1.0, -1.0
    imu = StreamInput("imu.inertial", INERTIAL, {"t_s": t, "gyro_radps": np.zeros((n, 3)),
                                                 "accel_mps2": accel}, Mounting(), "imu400cc")
    res = ImuGrowth(Options(methods=("interval",), degree=1, interval_lengths_s=(1.0, 2.0),
                            standstill="all", min_duration_s=1.0, gravity_mps2=G)
                    ).calibrate(Context(inputs={"imu": [imu]}, site=SITE))
    assert list(res["n_intervals"]) == [6, 3]
    u = 0.01**2  # (c dt^2)^2, m^2
    np.testing.assert_allclose(res["var_n_m2"], [10.0 * u, (250.0 - 100.0 / 3.0) / 2.0 * u],
                               rtol=1e-9)
    np.testing.assert_allclose(res["var_e_m2"], [(113.0 - 1.0 / 6.0) / 5.0 * u,
                                                (113.0 - 1.0 / 3.0) / 2.0 * u], rtol=1e-9)
