"""A small synthetic session for the presenter tests: an L-shaped route with its truth, an
RTK reference, a drifting DR-IMU track, a DR-AK track and a Kalman result, plus calibration
results holding the curves the plots draw. Everything is deterministic (fixed seeds)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from ns1002_core.interfaces import CalibrationResult, Context, Site
from ns1002_core.track import FusedResult, Track

CRS = "EPSG:25832"  # UTM 32N, the grid of Aalborg
START = np.array([555000.0, 6323000.0, 10.0])


def truth_path(t_s: np.ndarray) -> np.ndarray:
    """South 30 m at 1 m/s (0-30 s), turn on the spot (30-35 s), west 20 m (35-55 s), stop."""
    south = np.clip(t_s, 0, 30)
    west = np.clip(t_s - 35, 0, 20)
    return START + np.column_stack([-west, -south, np.zeros_like(t_s)])


def diag_cov(sigma_e, sigma_n, sigma_u=None, rho=0.0):
    sigma_e, sigma_n = np.broadcast_arrays(np.asarray(sigma_e, float), np.asarray(sigma_n, float))
    sigma_u = sigma_e if sigma_u is None else np.broadcast_to(sigma_u, sigma_e.shape)
    cov = np.zeros((sigma_e.size, 3, 3))
    cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = sigma_e ** 2, sigma_n ** 2, sigma_u ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = rho * sigma_e * sigma_n
    return cov


@pytest.fixture
def scene(tmp_path) -> Context:
    return make_scene(tmp_path)


def make_scene(tmp_path) -> Context:
    rng = np.random.default_rng(7)
    t_truth = np.arange(0.0, 60.0 + 1e-9, 0.01)
    truth_enu = truth_path(t_truth)
    session = tmp_path / "run.h5"
    with h5py.File(session, "w") as f:
        f.attrs["format"] = "ns1002-session"
        f.create_group("raw")
        f.create_group("session").attrs["crs"] = CRS
        f.create_dataset("truth/t_s", data=t_truth).attrs["unit"] = "s"
        f.create_dataset("truth/enu_m", data=truth_enu).attrs["unit"] = "m"
        step = np.hypot(*np.diff(truth_enu[:, :2], axis=0).T)
        f.create_dataset("truth/distance_m", data=np.r_[0.0, np.cumsum(step)])
        f["truth"].attrs.update({"t_motion_start_s": 0.0, "crs": CRS, "start_enu_m": START})

    t10 = np.arange(0.0, 60.0 + 1e-9, 0.1)
    rtk = Track(t10, truth_path(t10) + rng.normal(0, 0.007, (t10.size, 3)),
                diag_cov(np.full(t10.size, 0.007), 0.007), producer="gps_reference",
                plugin="gps_reference", crs=CRS)
    t_imu = np.arange(0.0, 60.0 + 1e-9, 0.05)
    drift = np.column_stack([0.004 * t_imu ** 3, -0.002 * t_imu ** 3, 0 * t_imu])
    dr_imu = Track(t_imu, truth_path(t_imu) + drift, diag_cov(0.01 * t_imu ** 1.5 + 1e-3,
                                                              0.012 * t_imu ** 1.5 + 1e-3),
                   producer="dr_imu", plugin="dr_imu", crs=CRS)
    t1 = np.arange(0.0, 60.0 + 1e-9, 1.0)
    # a 1 deg heading error rotating the route about the start: error grows with distance
    local = truth_path(t1) - START
    a = np.radians(1.0)
    rot = np.column_stack([np.cos(a) * local[:, 0] + np.sin(a) * local[:, 1],
                           -np.sin(a) * local[:, 0] + np.cos(a) * local[:, 1], local[:, 2]])
    dr_ak = Track(t1, START + rot, diag_cov(0.01 + 0.005 * t1, 0.01 + 0.004 * t1, rho=0.3),
                  producer="dr_ak", plugin="dr_ak", crs=CRS)
    sig = 0.15 + 0.1 * np.abs(np.sin(t10))
    filtered = Track(t10, truth_path(t10) + rng.normal(0, 0.1, (t10.size, 3)),
                     diag_cov(sig * 1.6, sig, rho=-0.5), producer="kalman", plugin="kalman",
                     crs=CRS)
    smoothed = Track(t10, truth_path(t10) + rng.normal(0, 0.05, (t10.size, 3)),
                     diag_cov(sig / 2, sig / 3), producer="kalman", plugin="kalman", crs=CRS)
    fused = {"kalman": FusedResult(filtered, smoothed)}
    tracks = {"gps_reference": rtk, "dr_imu": dr_imu, "dr_ak": dr_ak}
    calibration = make_calibration(rng)
    ctx = Context(tracks=tracks, fused=fused, calibration=calibration, site=Site(crs=CRS),
                  out_dir=tmp_path / "out", session_path=session, name="test")
    return ctx


def make_calibration(rng) -> dict[str, CalibrationResult]:
    bias = np.radians([-0.022, -0.025, 0.053])
    length_s = np.array([5.0, 10, 20, 30, 40, 50, 60])
    gyro_vs = bias + np.radians(0.01) * rng.normal(size=(7, 3)) / np.sqrt(length_s)[:, None]
    acc_bias = np.array([-0.0001, 0.0015, 0.002])
    acc_vs = acc_bias + 0.002 * rng.normal(size=(7, 3)) / np.sqrt(length_s)[:, None]
    static = CalibrationResult({
        "gyro_bias_radps": (bias, "rad/s"), "accel_bias_mps2": (acc_bias, "m/s^2"),
        "bank_rad": (0.001, "rad"), "elevation_rad": (-0.002, "rad"), "duration_s": (60.0, "s"),
        "length_s": (length_s, "s"), "gyro_bias_vs_length_radps": (gyro_vs, "rad/s"),
        "accel_bias_vs_length_mps2": (acc_vs, "m/s^2")})
    tau = np.logspace(-2, 3, 30)
    arw, bi = 1e-3, 2e-5
    vrw, abi = 2e-3, 5e-5
    gyro_adev = np.sqrt((arw / np.sqrt(tau)) ** 2 + (0.664 * bi) ** 2)[:, None] * [1, 1.2, 0.8]
    acc_adev = np.sqrt((vrw / np.sqrt(tau)) ** 2 + (0.664 * abi) ** 2)[:, None] * [1, 0.9, 1.3]
    t_int = np.array([1.0, 2, 5, 10, 20, 50, 100, 200, 270])
    m = np.floor(3000 / t_int)  # intervals in a 50-minute recording (spec 7.2)
    var_e = (1e-6 * t_int ** 4 + 1e-4 * t_int ** 2) * (1 + rng.normal(0, np.sqrt(2 / (m - 1))))
    var_n = (2e-6 * t_int ** 4 + 2e-4 * t_int ** 2) * (1 + rng.normal(0, np.sqrt(2 / (m - 1))))
    growth = CalibrationResult({
        "arw_rad_per_sqrt_s": (arw, "rad/s^0.5"), "vrw_mps_per_sqrt_s": (vrw, "m/s^1.5"),
        "bias_instability_radps": (bi, "rad/s"), "accel_bias_instability_mps2": (abi, "m/s^2"),
        "allan_tau_s": (tau, "s"), "allan_gyro_radps": (gyro_adev, "rad/s"),
        "allan_accel_mps2": (acc_adev, "m/s^2"),
        # variance(t) = 1e-6 t^4 + 1e-4 t^2: lowest degree first
        "poly_e_m2": (np.array([0, 0, 1e-4, 0, 1e-6]), "m^2"),
        "poly_n_m2": (np.array([0, 0, 2e-4, 0, 2e-6]), "m^2"), "valid_until_s": (270.0, "s"),
        "interval_s": (t_int, "s"), "n_intervals": (m, ""),
        "var_e_m2": (var_e, "m^2"), "var_n_m2": (var_n, "m^2"),
        "sigma_sigma_e_m": (np.sqrt(var_e / (2 * (m - 1))), "m"),
        "sigma_sigma_n_m": (np.sqrt(var_n / (2 * (m - 1))), "m")})
    coeffs = np.radians([0.5, 3.0, -1.0, 0.4, 0.2])
    h = np.radians(np.arange(0, 360, 10.0))
    from ns1002_plugins.presenters.plots import fourier_deviation

    dev = fourier_deviation(coeffs, h) + np.radians(0.3) * rng.normal(size=h.size)
    compass = CalibrationResult({
        "coeffs_rad": (coeffs, "rad"), "declination_rad": (np.radians(1.446), "rad"),
        "convergence_rad": (np.radians(0.4), "rad"), "sigma_heading_rad": (np.radians(1.6), "rad"),
        "pair_heading_rad": (h, "rad"), "pair_deviation_rad": (dev, "rad"),
        "cov_coeffs_rad2": (np.diag(np.full(5, np.radians(0.3) ** 2 / 18)), "rad^2"),
        "sector_centre_rad": (np.radians(np.arange(0, 360, 45.0)), "rad"),
        "sigma_by_direction_rad": (np.radians([0.8, 1.0, 1.6, 1.6, 0.8, 0.7, 1.1, 0.7]), "rad")})
    return {"imu_static": static, "imu_growth": growth, "compass_deviation": compass}
