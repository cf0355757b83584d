"""imu_static: biases and levelling from synthetic static data with known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ns1002_core.interfaces import Context, Mounting, Site, StreamInput
from ns1002_core.nav.gravity import normal_gravity
from ns1002_core.streams import Column, StreamSpec
from ns1002_plugins.calibration.imu_static import (
    ImuStatic,
    Options,
    detect_standstill,
    expected_specific_force,
    window_stats,
)
from tests.docfigures import stated

RATE_HZ = 134.0
LAT = math.radians(57.0)
G = normal_gravity(LAT)
SITE = Site(latitude_rad=LAT)
INERTIAL = StreamSpec("inertial", "inertial", (Column("gyro_radps", "float64", "rad/s", shape=(3,)),
                                               Column("accel_mps2", "float64", "m/s^2",
                                                      shape=(3,))))
LEVELLING = StreamSpec("levelling", "levelling", (Column("bank_rad", "float64", "rad"),
                                                  Column("elevation_rad", "float64", "rad")))
# IMU400CC noise at 134 Hz: ARW 2.25 deg/sqrt(h) and VRW 0.1 m/s/sqrt(h) times sqrt(rate)
GYRO_NOISE = 2.25 * math.pi / 180 / 60 * math.sqrt(RATE_HZ)
ACCEL_NOISE = 0.1 / 60 * math.sqrt(RATE_HZ)
BG = np.array([-0.022, -0.025, 0.053]) * math.pi / 180  # spec table 8.2
BA = np.array([-0.0002, 0.0015, 0.0020])
BANK, ELEV = math.radians(0.8), math.radians(-1.3)


def static_imu(rng, duration_s=60.0, moving_after_s=None, mounting=None):
    t = np.arange(0, duration_s, 1 / RATE_HZ)
    n = len(t)
    gyro = BG + rng.normal(0, GYRO_NOISE, (n, 3))
    accel = expected_specific_force(BANK, ELEV, G) + BA + rng.normal(0, ACCEL_NOISE, (n, 3))
    if moving_after_s is not None:
        k = t > moving_after_s
        accel[k, 0] += 0.3 * np.sin(2 * (t[k] - moving_after_s))  # pushing the trolley
        gyro[k, 2] += 0.2 * np.sin(0.5 * (t[k] - moving_after_s))  # and turning it
    rec = {"t_s": t + 100.0, "gyro_radps": gyro, "accel_mps2": accel}
    return StreamInput("imu.inertial", INERTIAL, rec, mounting or Mounting(), "imu400cc")


def calibrate(imu, levelling=None, **options):
    inputs = {"imu": [imu]} | ({"levelling": [levelling]} if levelling is not None else {})
    return ImuStatic(Options(**options)).calibrate(Context(inputs=inputs, site=SITE))


def test_biases_within_three_sigma_of_their_own_uncertainty_with_known_levelling():
    res = calibrate(static_imu(np.random.default_rng(11)), bank_rad=BANK, elevation_rad=ELEV)
    for name, true in (("gyro_bias_radps", BG), ("accel_bias_mps2", BA)):
        sigma = res[f"sigma_{name}"]
        assert np.all(np.abs(res[name] - true) < 3 * sigma), name
        # ... and that uncertainty is the white-noise standard error (1 min at 134 Hz)
        noise = GYRO_NOISE if name.startswith("gyro") else ACCEL_NOISE
        assert np.all(sigma >= noise / math.sqrt(8040) * 0.95) and np.all(sigma < 5 * noise / 90)
    assert res.attrs["levelling"] == "options"
    assert res["duration_s"] == pytest.approx(60.0, abs=0.02) and res["t0_s"] == 100.0


def test_a_drifting_bias_widens_its_uncertainty_beyond_white_noise():
    # A gyro bias that drifts by D over the standstill (a warming sensor): the mean is the
    # mid-window value, and the bias at the window's ends is D/2 from it. White noise alone
    # claims the standard error GYRO_NOISE/sqrt(8040) = 8.5e-5 rad/s; the halves' means
    # differ by D/2, so the uncertainty must reach D/4 = 5e-4 rad/s. Each half's mean carries
    # 1.2e-4 of noise, so the halves' term is D/4 +- 8.5e-5 (17 %): rtol 0.5 is 3 sigma.
    drift = np.array([2e-3, -2e-3, 2e-3])  # rad/s over the minute
    imu = static_imu(np.random.default_rng(12))
    t = imu.records["t_s"] - imu.records["t_s"][0]
    imu.records["gyro_radps"] += np.outer(t / t[-1] - 0.5, drift)
    res = calibrate(imu, bank_rad=BANK, elevation_rad=ELEV)
    sigma = res["sigma_gyro_bias_radps"]
    np.testing.assert_allclose(sigma, np.abs(drift) / 4, rtol=0.5)
    assert np.all(np.abs(res["gyro_bias_radps"] - BG) < 3 * sigma)


def test_levelling_from_accelerometers_absorbs_the_horizontal_bias(caplog):
    with caplog.at_level("INFO", logger="ns1002_plugins.calibration.imu_static"):
        res = calibrate(static_imu(np.random.default_rng(12)))
    # the horizontal biases act as a tilt of b/g: 1.5e-3/9.8 rad = 0.009 deg
    assert res["bank_rad"] == pytest.approx(BANK - BA[1] / G, abs=3 * res["sigma_bank_rad"])
    assert res["elevation_rad"] == pytest.approx(ELEV + BA[0] / G,
                                                 abs=3 * res["sigma_elevation_rad"])
    # the vertical bias (along gravity) is still found
    f_exp = expected_specific_force(res["bank_rad"], res["elevation_rad"], G)
    along = res["accel_bias_mps2"] @ (f_exp / G)
    assert along == pytest.approx(BA @ (expected_specific_force(BANK, ELEV, G) / G), abs=3e-4)
    # 1 min of white noise: 0.019 m/s^2 / sqrt(8040) / g = 2.2e-5 rad (0.001 deg), for the
    # elevation (the x force) as for the bank (seed 30)
    assert 1.5e-5 < res["sigma_bank_rad"] < 3e-5
    assert 1.5e-5 < res["sigma_elevation_rad"] < 3e-5
    # the log gives the standstill's length, 100-159.99 s: 60.0 s (seed 30)
    assert ": 60.0 s static" in caplog.text


def test_levelling_stream_is_used_when_given():
    imu = static_imu(np.random.default_rng(13))
    t = imu.records["t_s"][::134]
    lev = StreamInput("incl.levelling", LEVELLING,
                      {"t_s": t, "bank_rad": np.full(len(t), BANK),
                       "elevation_rad": np.full(len(t), ELEV)}, Mounting(), "inclinometer")
    res = calibrate(imu, lev)
    assert res.attrs["levelling"] == "levelling stream"
    assert np.all(np.abs(res["accel_bias_mps2"] - BA) < 3 * res["sigma_accel_bias_mps2"])


def test_standstill_detected_before_the_motion_starts():
    imu = static_imu(np.random.default_rng(14), duration_s=90.0, moving_after_s=45.0)
    res = calibrate(imu, bank_rad=BANK, elevation_rad=ELEV)
    # windows of 1 s every 0.5 s: the standstill ends within a window of the true start
    assert 44.0 <= res["t1_s"] - 100.0 <= 45.0
    assert np.all(np.abs(res["gyro_bias_radps"] - BG) < 3 * res["sigma_gyro_bias_radps"])
    rec = imu.records
    assert detect_standstill(rec["t_s"], rec["gyro_radps"], rec["accel_mps2"]) == \
        res["n_samples"]


@pytest.mark.parametrize("still_s", [30.0, 600.0, 1200.0])
def test_standstill_found_however_long_the_session_behind_it(still_s):
    # the detection reads a growing prefix (a long session costs what its start does): a
    # standstill longer than the first prefix (2^16 samples = 489 s) must still be found
    # whole, and the answer must not depend on what follows the first motion
    imu = static_imu(np.random.default_rng(15), duration_s=still_s + 60.0,
                     moving_after_s=still_s)
    rec = imu.records
    k = detect_standstill(rec["t_s"], rec["gyro_radps"], rec["accel_mps2"])
    assert still_s - 1.0 <= k / RATE_HZ <= still_s
    cut = int((still_s + 5.0) * RATE_HZ)
    assert k == detect_standstill(rec["t_s"][:cut], rec["gyro_radps"][:cut],
                                  rec["accel_mps2"][:cut])


def test_too_short_standstill_is_explained():
    imu = static_imu(np.random.default_rng(15), duration_s=30.0, moving_after_s=3.0)
    with pytest.raises(ValueError, match="window_s"):
        calibrate(imu)


def test_mounting_is_respected():
    # sensor turned 180 deg about Z: the biases stay in the sensor frame
    rng = np.random.default_rng(16)
    flip = np.diag([-1.0, -1.0, 1.0])
    imu = static_imu(rng)
    rec = dict(imu.records)
    body_f = rec["accel_mps2"] - BA
    rec["accel_mps2"] = body_f @ flip.T + BA  # sensor = C_sb f_b + sensor bias
    imu = StreamInput(imu.ref, imu.spec, rec, Mounting((0.0, 0.0, math.pi)), imu.instrument)
    res = calibrate(imu, bank_rad=BANK, elevation_rad=ELEV)
    assert np.all(np.abs(res["accel_bias_mps2"] - BA) < 3 * res["sigma_accel_bias_mps2"] + 1e-12)


def test_bias_vs_length_curve_converges():
    res = calibrate(static_imu(np.random.default_rng(17)))
    length, curve = res["length_s"], res["gyro_bias_vs_length_radps"]
    assert length[-1] == pytest.approx(res["duration_s"]) and np.all(np.diff(length) > 0)
    np.testing.assert_allclose(curve[-1], res["gyro_bias_radps"], rtol=1e-9)


# --- found by mutation testing (tools/mutation.py, docs/testing.md) -----------------------

def test_window_stats_equal_a_loop_of_mean_and_sample_std():
    # the one-pass cumulative sums against numpy's mean and std (ddof 1) window by window;
    # 23 samples, windows of 5 every 3: the last window (18-22) ends at the last sample
    rng = np.random.default_rng(4)
    x = rng.normal(0.0, 0.01, (23, 2)) + np.array([3.0, -7.0])
    mean, std = window_stats(x, 5, 3)
    starts = range(0, 19, 3)
    np.testing.assert_allclose(mean, [x[a:a + 5].mean(axis=0) for a in starts], atol=1e-14)
    np.testing.assert_allclose(std, [x[a:a + 5].std(axis=0, ddof=1) for a in starts],
                               rtol=1e-9)
    # the shortest window with a spread, two samples: std = |a - b| / sqrt(2) (ddof 1)
    _, std2 = window_stats(x, 2, 1)
    np.testing.assert_allclose(std2, np.abs(x[1:] - x[:-1]) / math.sqrt(2), rtol=1e-6)


def test_levelling_stream_outside_the_standstill_is_not_averaged():
    # the inclinometer also reads while the trolley is carried (before and after the
    # standstill, 5 deg off): only its readings within the static records count
    imu = static_imu(np.random.default_rng(13))
    t_imu = imu.records["t_s"]
    t = np.arange(t_imu[0] - 20.0, t_imu[-1] + 20.0, 1.0)
    inside = (t >= t_imu[0]) & (t <= t_imu[-1])
    off = np.where(inside, 0.0, math.radians(5.0))
    lev = StreamInput("incl.levelling", LEVELLING,
                      {"t_s": t, "bank_rad": BANK + off, "elevation_rad": ELEV + off},
                      Mounting(), "inclinometer")
    res = calibrate(imu, lev)
    assert res["bank_rad"] == pytest.approx(BANK, abs=1e-12)
    assert res["elevation_rad"] == pytest.approx(ELEV, abs=1e-12)


def test_the_halves_are_the_means_of_the_first_and_second_half():
    # a gyro bias ramping by D over the standstill (noise-free here): the first half's mean
    # is the bias at a quarter of the record, BG - D/4, the second's BG + D/4
    drift = np.array([2e-3, -2e-3, 4e-3])  # rad/s over the minute
    imu = static_imu(np.random.default_rng(13))
    t = imu.records["t_s"] - imu.records["t_s"][0]
    imu.records["gyro_radps"] = BG + np.outer(t / t[-1] - 0.5, drift)
    res = calibrate(imu, bank_rad=BANK, elevation_rad=ELEV)
    np.testing.assert_allclose(res["gyro_bias_halves_radps"], [BG - drift / 4, BG + drift / 4],
                               rtol=0, atol=1e-6)  # one sample of the ramp is D / 8040


def test_the_bias_curve_averages_at_least_two_samples():
    # a 5 Hz record: the curve's first length (0.1 s) holds one sample only; its point is the
    # mean of the first two, not a single reading, and each later point the mean of the
    # samples within its length
    rng = np.random.default_rng(14)
    t = np.arange(0.0, 30.0, 0.2)
    gyro = BG + rng.normal(0, 1e-3, (len(t), 3))
    accel = np.tile(expected_specific_force(BANK, ELEV, G), (len(t), 1))
    imu = StreamInput("imu.inertial", INERTIAL, {"t_s": t, "gyro_radps": gyro,
                                                 "accel_mps2": accel}, Mounting(), "imu400cc")
    res = calibrate(imu, bank_rad=BANK, elevation_rad=ELEV, standstill="all")
    length, curve = res["length_s"], res["gyro_bias_vs_length_radps"]
    assert length[0] == pytest.approx(0.1)
    np.testing.assert_allclose(curve[0], gyro[:2].mean(axis=0), rtol=1e-12)
    k = np.searchsorted(t, 5.0, side="right")  # the 5 s point: samples at 0 .. 5.0 s
    np.testing.assert_allclose(curve[list(length).index(5.0)], gyro[:k].mean(axis=0),
                               rtol=1e-12)


def test_a_noise_free_standstill_is_found():
    # a simulated IMU without noise: every window's spread is zero, so only the spread floor
    # (a tenth of the thresholds) keeps the still windows still; the standstill ends where
    # the push starts (20 s), to within the half-window step
    t = np.arange(0.0, 40.0, 1 / RATE_HZ)
    gyro = np.tile(BG, (len(t), 1))
    accel = np.tile(expected_specific_force(BANK, ELEV, G), (len(t), 1))
    accel[t > 20.0, 0] += 0.3
    n = detect_standstill(t, gyro, accel)
    assert 19.0 <= t[n - 1] <= 20.0


def test_max_duration_s_keeps_the_standstills_first_seconds():
    # a 60 s standstill (starting at t = 100 s) cut to its first 20 s: the samples before
    # 100 + 20 s, i.e. 20 s * 134 Hz = 2680 of them, the last at 100 + 2679 / 134 s
    res = calibrate(static_imu(np.random.default_rng(21)), max_duration_s=20.0,
                    bank_rad=BANK, elevation_rad=ELEV)
    assert res["n_samples"] == 2680
    assert res["t1_s"] == pytest.approx(100.0 + 2679 / RATE_HZ, abs=1e-9)


def test_a_given_levelling_keeps_its_own_sigma():
    # bank and elevation typed in (or from an inclinometer): their sigma is the option's
    # sigma_levelling_rad, not the accelerometers' first-order tilt sigma (2e-5 rad here)
    res = calibrate(static_imu(np.random.default_rng(22)), bank_rad=BANK, elevation_rad=ELEV,
                    sigma_levelling_rad=1e-3)
    assert res["sigma_bank_rad"] == res["sigma_elevation_rad"] == 1e-3


def test_a_slow_tilt_ends_the_standstill_by_its_mean_not_its_spread():
    # after 20 s of standstill the trolley is tilted slowly: the x force ramps 0.02 m/s^2 per
    # second. Within a 1 s window that adds 0.02 / sqrt(12) = 0.006 m/s^2 of spread (below
    # the noise's 3 x 0.019), but the window mean leaves the first one's by 0.05 m/s^2 (the
    # threshold) once the window starts 2 s into the ramp: the standstill ends at 22 s
    # (windows every 0.5 s; +-0.5 s for the noise of a window mean, 0.0017 m/s^2)
    imu = static_imu(np.random.default_rng(23), duration_s=40.0)
    rec = imu.records
    t = rec["t_s"] - rec["t_s"][0]
    rec["accel_mps2"][:, 0] += 0.02 * np.maximum(t - 20.0, 0.0)
    k = detect_standstill(rec["t_s"], rec["gyro_radps"], rec["accel_mps2"])
    assert 21.5 <= t[k] <= 22.5


def test_a_vibration_ends_a_quiet_standstill():
    # a quiet unit (accelerometer noise 0.002 m/s^2) whose engine starts at 20 s: the force
    # then scatters by 0.02 m/s^2 about the same mean. That is over 3 x the first window's
    # spread (0.006) and over the floor of a tenth of the threshold (0.005), though under
    # the 0.05 m/s^2 threshold itself: the standstill ends there (windows every 0.5 s)
    rng = np.random.default_rng(24)
    t = np.arange(0.0, 40.0, 1 / RATE_HZ)
    n = len(t)
    gyro = BG + rng.normal(0, 1e-5, (n, 3))
    sigma = np.where(t < 20.0, 0.002, 0.02)[:, None]
    accel = expected_specific_force(BANK, ELEV, G) + sigma * rng.normal(0, 1, (n, 3))
    k = detect_standstill(t, gyro, accel)
    assert 19.0 <= t[k] <= 20.0


# --- seed 25's survivors (tools/mutation.py, docs/testing.md) ------------------------------

@pytest.mark.parametrize(("n", "want"), [(3, 0), (4, 4)])
def test_a_record_shorter_than_a_window_is_standing_from_four_samples(n, want):
    # at 134 Hz a 1 s window is 134 samples: a record shorter than one window stands still
    # as a whole, once it has the four samples a window's spread needs at the least; three
    # samples give no standstill
    t = np.arange(n) / 134.0
    gyro, accel = np.zeros((n, 3)), np.tile([0.0, 0.0, -9.81], (n, 1))
    assert detect_standstill(t, gyro, accel) == want


# --- sample 6's survivors (seed 26; tools/mutation.py, docs/testing.md) --------------------

def test_the_absorbed_bias_note_is_only_for_accelerometer_levelling():
    # levelled by the accelerometers, the horizontal biases are absorbed into the tilt (the
    # note says so); levelled by an inclinometer stream they are not, and no note is given
    imu = static_imu(np.random.default_rng(16), duration_s=20.0)
    t = imu.records["t_s"][::134]
    lev = StreamInput("incl.levelling", LEVELLING,
                      {"t_s": t, "bank_rad": np.full(len(t), BANK),
                       "elevation_rad": np.full(len(t), ELEV)}, Mounting(), "inclinometer")
    assert calibrate(imu, lev).attrs["note"] == ""
    assert "absorbed" in calibrate(imu).attrs["note"]


def test_the_detectors_default_thresholds_end_the_standstill():
    # 134 Hz, 20 s, still for 10 s, then (a) a steady turn of 2 deg/s, over the default 0.5
    # deg/s; or a vibration: the force alternating +-a sample by sample (a window's spread is
    # a x sqrt(w / (w - 1)) exactly, its mean unchanged), a = 0.01 m/s^2 for 10 s and then
    # (b) 3.5 x that, over the default noise_factor 3 x the first window's spread: the
    # standstill ends within a window (1 s) of 10 s; (c) 2.5 x, under it: all of it stands
    n = 20 * 134
    t = np.arange(n) / 134.0
    accel = np.tile([0.0, 0.0, -9.81], (n, 1))
    turn = np.zeros((n, 3))
    turn[t >= 10.0, 2] = math.radians(2.0)
    k = detect_standstill(t, turn, accel)
    assert 9.0 <= t[k] <= 10.0
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)[:, None]
    for factor, end in ((3.5, 10.0), (2.5, None)):
        shaking = accel + 0.01 * sign * np.where(t >= 10.0, factor, 1.0)[:, None]
        k = detect_standstill(t, np.zeros((n, 3)), shaking)
        if end is None:
            assert k == n
        else:
            assert end - 1.0 <= t[k] <= end


def test_the_accelerometer_bias_curve_ends_at_the_bias():
    # (seed 26.) the accelerometers' bias-vs-length curve is the mean of the force less the
    # expected force of the given levelling: over the whole record it is the bias estimate
    res = calibrate(static_imu(np.random.default_rng(18)), bank_rad=BANK, elevation_rad=ELEV)
    curve = res["accel_bias_vs_length_mps2"]
    np.testing.assert_allclose(curve[-1], res["accel_bias_mps2"], rtol=1e-9, atol=1e-15)
    assert np.all(np.abs(curve[-1] - BA) < 3 * res["sigma_accel_bias_mps2"] + 1e-12)


# --- sample 8's survivors (seed 28; tools/mutation.py, docs/testing.md) --------------------

def test_the_window_length_comes_from_the_first_ten_thousand_samples_rate():
    # 12 000 samples, the first 5000 steps 10 ms, the later ones 20 ms (the unit's rate
    # switched): the rate is the median step of the first 10 000 samples, 5000 of 10 ms and
    # 4999 of 20 ms, so 10 ms, and a 1 s window is 100 samples, one every 50. A turn of
    # 1 rad/s from sample 11 000 on: the first window holding it starts at sample 10 950
    # (50 j + 100 > 11 000), and the standstill is the 10 950 samples before it
    n = 12_000
    dt = np.where(np.arange(n - 1) < 5000, 0.01, 0.02)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    gyro = np.zeros((n, 3))
    gyro[11_000:, 2] = 1.0
    assert detect_standstill(t, gyro, np.tile([0.0, 0.0, -9.81], (n, 1))) == 10_950


# --- sample 12's survivors (seed 32; tools/mutation.py, docs/testing.md) -------------------

def test_the_shortest_standstill_accepted_is_the_documented_min_duration_s():
    # docs/calibration.md: less than min_duration_s (10 s) is an error. At 134 Hz, 1341
    # samples span 1340 / 134 = 10.0 s exactly (accepted), 1340 samples 9.993 s (refused,
    # the message giving the limit)
    limit = float(stated("docs/calibration.md",
                         r"Less than `min_duration_s` \((\d+) s; \d+ s for `imu_growth`\)")[0])
    assert limit == 10.0
    for n, ok in ((1341, True), (1340, False)):
        t = np.arange(n) / RATE_HZ
        accel = np.tile(expected_specific_force(BANK, ELEV, G), (n, 1))
        imu = StreamInput("imu.inertial", INERTIAL, {"t_s": t, "gyro_radps": np.zeros((n, 3)),
                                                     "accel_mps2": accel}, Mounting(), "imu")
        if ok:
            assert calibrate(imu, standstill="all")["duration_s"] == pytest.approx(10.0)
        else:
            with pytest.raises(ValueError, match=r"only 10\.0 s of standstill.*"
                                                 r"min_duration_s = 10\.0 s"):
                calibrate(imu, standstill="all")


def test_the_accelerometer_halves_are_the_bias_in_each_half():
    # noise-free force with an accelerometer bias ramping by D over the minute, levelling
    # given: each half's mean less the expected force is the bias at a quarter of the record,
    # BA - D/4 and BA + D/4 (the expected force, ~9.8 m/s^2, is taken off, not added)
    drift = np.array([4e-3, -2e-3, 6e-3])  # m/s^2 over the minute
    imu = static_imu(np.random.default_rng(13))
    t = imu.records["t_s"] - imu.records["t_s"][0]
    imu.records["accel_mps2"] = (expected_specific_force(BANK, ELEV, G) + BA
                                 + np.outer(t / t[-1] - 0.5, drift))
    res = calibrate(imu, bank_rad=BANK, elevation_rad=ELEV)
    np.testing.assert_allclose(res["accel_bias_halves_mps2"], [BA - drift / 4, BA + drift / 4],
                               rtol=0, atol=1e-6)  # one sample of the ramp is D / 8040


def test_the_levelling_stream_is_averaged_over_the_whole_standstill():
    # an inclinometer read once a second over the 60 s standstill (100 .. 159.99 s), its
    # bank and elevation drifting by 1e-3 rad/s about BANK and ELEV at mid-standstill: the
    # 60 readings at 100, 101, .., 159 s are BANK + 1e-3 (k - 29.5), k = 0..59, whose mean
    # is BANK (the first reading alone is 29.5 mrad off)
    imu = static_imu(np.random.default_rng(13))
    k = np.arange(60)
    ramp = 1e-3 * (k - 29.5)
    lev = StreamInput("incl.levelling", LEVELLING,
                      {"t_s": 100.0 + k, "bank_rad": BANK + ramp, "elevation_rad": ELEV - ramp},
                      Mounting(), "inclinometer")
    res = calibrate(imu, lev)
    assert res.attrs["levelling"] == "levelling stream"
    assert res["bank_rad"] == pytest.approx(BANK, abs=1e-12)
    assert res["elevation_rad"] == pytest.approx(ELEV, abs=1e-12)


# --- sample 13's survivors (seed 33; tools/mutation.py, docs/testing.md) -------------------

def test_the_white_noise_sigma_of_a_bias_is_the_sample_deviation_over_sqrt_n():
    # 1608 samples (12 s at 134 Hz), every axis the bias plus +s, -s, +s, ... (s = 0.01 deg/s
    # on the gyros, 0.003 m/s^2 on the accelerometers): each half (804 samples, an even
    # count) has the bias as its mean, so the halves' term is 0 and the sigma is the
    # standard error s_x / sqrt(n) with the sample deviation s_x = s sqrt(n / (n - 1))
    # (n - 1 degrees of freedom, the mean estimated): s / sqrt(n - 1), not s / sqrt(n)
    n = 1608
    t = np.arange(n) / RATE_HZ
    alt = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)[:, None]
    sg, sa = 0.01 * math.pi / 180, 0.003
    gyro = BG + sg * alt
    accel = expected_specific_force(BANK, ELEV, G) + BA + sa * alt
    imu = StreamInput("imu.inertial", INERTIAL, {"t_s": t + 100.0, "gyro_radps": gyro,
                                                 "accel_mps2": accel}, Mounting(), "imu400cc")
    cal = calibrate(imu, standstill="all", bank_rad=BANK, elevation_rad=ELEV)
    assert cal["n_samples"] == n
    np.testing.assert_allclose(cal["gyro_bias_halves_radps"], [BG, BG], rtol=0, atol=1e-15)
    np.testing.assert_allclose(cal["sigma_gyro_bias_radps"], np.full(3, sg / math.sqrt(n - 1)),
                               rtol=1e-9)
    np.testing.assert_allclose(cal["sigma_accel_bias_mps2"], np.full(3, sa / math.sqrt(n - 1)),
                               rtol=1e-9)
