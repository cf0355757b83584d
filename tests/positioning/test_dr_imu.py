"""DR-IMU: exactness of the mechanisation on synthetic motion with known answers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ns1002_core.interfaces import CalibrationResult, Context, Mounting, Site, StreamInput
from ns1002_core.nav.gravity import normal_gravity
from ns1002_core.nav.rotation import prefix_products, quat_from_rotvec, quat_mul
from ns1002_core.streams import Column, StreamSpec
from ns1002_plugins.positioning.dr_imu import DrImu, Options
from tests.realdata import need

RATE_HZ = 134.0
LAT = math.radians(57.0)  # Aalborg
G = normal_gravity(LAT, 0.0)
INERTIAL = StreamSpec("inertial", "inertial", (Column("gyro_radps", "float64", "rad/s", shape=(3,)),
                                               Column("accel_mps2", "float64", "m/s^2",
                                                      shape=(3,))))


def times(duration_s: float, rng=None) -> np.ndarray:
    """Sample times at 134 Hz with +-1 ms jitter, so the step lengths come from t_s."""
    t = np.arange(0.0, duration_s, 1 / RATE_HZ)
    if rng is not None:
        t[1:-1] += rng.uniform(-1e-3, 1e-3, len(t) - 2)
    return t


def imu_input(t, gyro, accel, mounting: Mounting | None = None) -> StreamInput:
    records = {"t_s": t, "gyro_radps": gyro, "accel_mps2": accel}
    return StreamInput("imu.inertial", INERTIAL, records, mounting or Mounting(), "imu400cc")


def context(imu, cal=None, site=None, **kw) -> Context:
    site = site or Site(crs="EPSG:25832", start_enu_m=(550000.0, 6320000.0, 10.0),
                        latitude_rad=LAT, start_heading_rad=0.0)
    return Context(inputs={"imu": [imu]}, calibration=cal or {}, site=site, name="dr", **kw)


def run(imu, cal=None, site=None, **options):
    return DrImu(Options(**options)).compute(context(imu, cal, site))


def test_normal_gravity_reference_values():
    # WGS 84 normal gravity at the equator and the poles (NIMA TR8350.2 table 3.4)
    assert normal_gravity(0.0) == pytest.approx(9.7803253359, abs=1e-9)
    assert normal_gravity(math.pi / 2) == pytest.approx(9.8321849378, abs=1e-9)
    # free-air gradient about -3.086e-6 s^-2
    assert normal_gravity(LAT, 100.0) - normal_gravity(LAT) == pytest.approx(-3.086e-4, rel=3e-3)


def test_prefix_products_match_sequential():
    rng = np.random.default_rng(1)
    for n in (1, 5, 64, 65, 1000, 4097):
        dq = quat_from_rotvec(rng.normal(0, 0.1, (n, 3)))
        seq = dq.copy()
        for k in range(1, n):
            seq[k] = quat_mul(seq[k - 1], dq[k])
        got = prefix_products(dq, quat_mul, np.array([1.0, 0, 0, 0]))
        np.testing.assert_allclose(got, seq, atol=1e-12)


def test_stationary_with_exact_biases_does_not_drift():
    rng = np.random.default_rng(2)
    t = times(60.0, rng)
    n = len(t)
    bank, elev = math.radians(1.5), math.radians(-0.8)
    bg, ba = np.array([-4e-4, -4.5e-4, 9e-4]), np.array([-3e-4, 1.6e-3, 2e-3])
    f_level = G * np.array([math.sin(elev), -math.sin(bank) * math.cos(elev),
                            -math.cos(bank) * math.cos(elev)])
    cal = {"static": CalibrationResult({"gyro_bias_radps": (bg, "rad/s"),
                                        "accel_bias_mps2": (ba, "m/s^2"),
                                        "bank_rad": (bank, "rad"), "elevation_rad": (elev, "rad")})}
    track = run(imu_input(t, np.tile(bg, (n, 1)), np.tile(f_level + ba, (n, 1))), cal)
    local = track.enu_m - np.array([550000.0, 6320000.0, 10.0])
    # only rounding remains: 8000 steps of ~1e-16 relative on 10 m/s^2 terms
    assert np.abs(local).max() < 1e-9
    np.testing.assert_allclose(track.att_rpy_rad[-1], [bank, elev, 0.0], atol=1e-12)
    assert track.crs == "EPSG:25832" and len(track) == n


def test_constant_rotation_gives_exact_attitude():
    t = times(20.0, np.random.default_rng(3))
    w = np.array([0.02, -0.03, 0.25])  # rad/s, about a fixed body axis
    n = len(t)
    track = run(imu_input(t, np.tile(w, (n, 1)), np.tile([0, 0, -G], (n, 1))),
                gravity_mps2=G)
    from ns1002_core.nav.rotation import euler_from_quat

    expected = euler_from_quat(quat_from_rotvec(w * (t - t[0])[:, None]))
    err = np.angle(np.exp(1j * (track.att_rpy_rad - expected)))
    # the exact update composes exactly: only rounding over 2680 products
    assert np.abs(err).max() < 1e-11


def circle(duration_s: float, radius_m=5.0, speed_mps=1.0, tau_s=5.0, rng=None):
    """A right-hand circle started from rest: s(t) = v (t - tau (1 - exp(-t/tau)))."""
    t = times(duration_s, rng)
    e = np.exp(-t / tau_s)
    s = speed_mps * (t - tau_s * (1 - e))
    v = speed_mps * (1 - e)
    a = speed_mps / tau_s * e
    psi = s / radius_m
    n = len(t)
    gyro = np.zeros((n, 3))
    gyro[:, 2] = v / radius_m
    accel = np.stack([a, v ** 2 / radius_m, np.full(n, -G)], axis=1)  # specific force, body
    north, east = radius_m * np.sin(psi), radius_m * (1 - np.cos(psi))
    return t, gyro, accel, np.stack([east, north], axis=1), psi


def test_circle_with_ideal_specific_force_is_reproduced():
    t, gyro, accel, en, psi = circle(60.0, rng=np.random.default_rng(4))
    track = run(imu_input(t, gyro, accel))
    local = track.enu_m[:, :2] - np.array([550000.0, 6320000.0])
    # trapezoidal errors are ~ (w dt)^2 / 12 ~ 2e-7 of the motion: well below a millimetre
    assert np.abs(local - en).max() < 1e-3
    assert np.abs(track.enu_m[:, 2] - 10.0).max() < 1e-6
    yaw_err = np.angle(np.exp(1j * (track.att_rpy_rad[:, 2] - psi)))
    assert np.abs(yaw_err).max() < 1e-6


def test_mounting_rotation_is_undone():
    # the IMU turned 180 deg about Z (the original's fix, spec 2.1): sensor X points backwards
    t, gyro, accel, en, _ = circle(30.0)
    flip = np.diag([-1.0, -1.0, 1.0])  # C_sb for a 180 deg yaw
    imu = imu_input(t, gyro @ flip.T, accel @ flip.T, Mounting((0.0, 0.0, math.pi)))
    track = run(imu)
    local = track.enu_m[:, :2] - np.array([550000.0, 6320000.0])
    assert np.abs(local - en).max() < 1e-3


@pytest.mark.parametrize("chunk", [None, 100])
def test_first_order_update_drifts_as_predicted(chunk, monkeypatch):
    # C(I+A) with constant A: each step scales the plane normal to the axis by sqrt(1+theta^2)
    # exactly (the factors commute), so after n steps the norm is (1+theta^2)^(n/2); the same
    # when the 1350 records are read and integrated 100 at a time (seed 28: each chunk's
    # rates and forces are its own records, one row each)
    if chunk is not None:
        import ns1002_plugins.positioning.dr_imu as mod

        monkeypatch.setattr(mod, "CHUNK", chunk)
    t = np.arange(0, 30.0, 1 / 45.0)  # the original's 45 Hz
    n, w = len(t), 0.3
    gyro = np.tile([0, 0, w], (n, 1))
    imu = imu_input(t, gyro, np.tile([0, 0, -G], (n, 1)))
    prop = DrImu(Options(attitude_update="first_order")).propagator(context(imu))
    prop.advance(math.inf)
    c = prop._state.att
    theta = w / 45.0
    expected = (1 + theta ** 2) ** ((n - 1) / 2)
    assert np.linalg.norm(c[:, 0]) == pytest.approx(expected, rel=1e-9)
    assert expected - 1 > 1e-3  # a visible drift in 30 s: 0.1 % scale error
    assert c[2, 2] == pytest.approx(1.0, abs=1e-12)  # the axis itself is untouched
    # the exact update keeps the attitude orthonormal
    exact = DrImu(Options()).propagator(context(imu))
    exact.advance(math.inf)
    assert np.linalg.norm(exact._state.att) == pytest.approx(1.0, abs=1e-12)


def test_first_order_on_a_circle_errs_more_than_exact():
    t, gyro, accel, en, _ = circle(60.0)
    exact = run(imu_input(t, gyro, accel), decimate=3)
    first = run(imu_input(t, gyro, accel), decimate=3, attitude_update="first_order")
    start = np.array([550000.0, 6320000.0])
    tt = exact.t_s
    ref = np.stack([np.interp(tt, t, en[:, 0]), np.interp(tt, t, en[:, 1])], axis=1)
    e_exact = np.abs(exact.enu_m[:, :2] - start - ref).max()
    e_first = np.abs(first.enu_m[:, :2] - start - ref).max()
    # the first-order DCM grows by s(t) = exp(w^2 dt t / 2) - 1 (2.7 % after 60 s at 45 Hz),
    # scaling the 0.2 m/s^2 centripetal force; twice integrated this is bounded by
    # a w^2 dt T^3 / 12 = 3.2 m and, as the error vector turns with the circle, far less
    bound = 0.2 * 0.2 ** 2 * (3 / RATE_HZ) * 60.0 ** 3 / 12
    assert 0.01 < e_first < bound
    assert e_exact < 1e-3 and e_first > 10 * e_exact


def test_decimate_uses_every_third_record():
    t, gyro, accel, _, _ = circle(10.0)
    track = run(imu_input(t, gyro, accel), decimate=3)
    np.testing.assert_array_equal(track.t_s, t[::3])


def test_output_every_keeps_every_nth_epoch_of_the_full_track(monkeypatch):
    """Only the kept epochs are filled (chunk boundaries fall inside the 13-epoch stride
    here); they are those of the full-rate track, to rounding of the vector lengths."""
    import ns1002_plugins.positioning.dr_imu as mod

    t, gyro, accel, _, _ = circle(10.0, rng=np.random.default_rng(2))
    imu = imu_input(t, gyro, accel)
    full = run(imu, covariances="all")
    monkeypatch.setattr(mod, "CHUNK", 100)
    thin = run(imu, covariances="all", output_every=13)
    assert len(thin) == len(range(0, len(full), 13))
    for name in ("t_s", "enu_m", "vel_enu_mps", "att_rpy_rad", "cov_enu_m2", "cov_vel_m2ps2",
                 "cov_att_rad2"):
        np.testing.assert_allclose(getattr(thin, name), getattr(full, name)[::13],
                                   rtol=1e-12, atol=1e-12, err_msg=name)


def test_covariance_follows_the_growth_model():
    t = times(60.0)
    n = len(t)
    track = run(imu_input(t, np.zeros((n, 3)), np.tile([0, 0, -G], (n, 1))))
    s = track.sigma_enu_m
    assert s[0, 0] == 0.0
    # defaults at 60 s: ARW 2.25 deg/sqrt(h) -> g^2 N^2 t^5/20 = (40 m)^2; gyro bias 0.005
    # deg/s -> g^2 b^2 t^6/36 = (31 m)^2: about the original's +-50 m after 1 min (spec 10)
    assert 45.0 < s[-1, 0] < 55.0 and s[-1, 0] == s[-1, 1]
    assert np.all(np.diff(s[:, 0]) >= 0)


def test_propagator_restart_moves_position_and_keeps_attitude():
    t, gyro, accel, _, _ = circle(30.0)
    prop = DrImu(Options()).propagator(context(imu_input(t, gyro, accel)))
    first = prop.advance(10.0)
    assert first.t_s[-1] <= 10.0 and prop.t_s == first.t_s[-1]
    true_vel = first.vel_enu_mps[-1]
    target = np.array([550000.0 + 1.0, 6320000.0 + 2.0, 10.0])
    prop.reset(prop.t_s, target, np.diag([0.01, 0.01, 0.04]), true_vel)
    second = prop.advance(12.0)
    assert second.t_s[0] > first.t_s[-1]
    # the motion continues as before, displaced by the reset
    full = run(imu_input(t, gyro, accel))
    k = np.searchsorted(full.t_s, second.t_s)
    k0 = len(first) - 1
    shift = target - full.enu_m[k0]
    np.testing.assert_allclose(second.enu_m, full.enu_m[k] + shift, atol=1e-9)
    np.testing.assert_allclose(second.att_rpy_rad, full.att_rpy_rad[k], atol=1e-12)
    # covariance restarts from the given one and grows again
    assert second.cov_enu_m2[0, 0, 0] >= 0.01 and second.cov_enu_m2[0, 0, 0] < 0.02
    assert second.cov_enu_m2[-1, 0, 0] > second.cov_enu_m2[0, 0, 0]


def test_missing_latitude_is_explained():
    t = times(1.0)
    imu = imu_input(t, np.zeros((len(t), 3)), np.tile([0, 0, -G], (len(t), 1)))
    with pytest.raises(ValueError, match="latitude_deg"):
        run(imu, site=Site())


def test_lever_arm_is_compensated():
    # the sensor 0.3 m ahead of, 0.1 m right of and 0.2 m above the turning wheel (body origin)
    t, gyro, accel, en, _ = circle(60.0)
    lever = np.array([0.3, 0.1, -0.2])
    wd = np.gradient(gyro, t, axis=0)  # the circle's yaw acceleration, as the plugin sees it
    wd[:, 2] = 1.0 / 5.0 / 5.0 * np.exp(-t / 5.0)  # exact: a / R
    f_s = accel + np.cross(wd, lever) + np.cross(gyro, np.cross(gyro, lever))
    imu = imu_input(t, gyro, f_s, Mounting(lever_arm_m=tuple(lever)))
    start = np.array([550000.0, 6320000.0])
    good = run(imu).enu_m[:, :2] - start
    # uncompensated, DR follows the sensor instead: off by C(t) l - C(0) l, up to 2 |l_h|
    bad = run(imu, lever_arm=False).enu_m[:, :2] - start
    # the central-difference yaw acceleration errs by (dt^2/6) w''' ~ 1e-7 rad/s^2: negligible
    assert np.abs(good - en).max() < 1e-3
    assert np.abs(bad - en).max() > 0.5


SPEC = """
version = 1
[session]
name = "KloakStik22"
[site]
crs = "EPSG:25832"
start_e_m = 559000.0
start_n_m = 6319500.0
start_u_m = 5.0
latitude_deg = 57.015
height_m = 45.0
start_heading_deg = 180.0
[instruments.imu]
plugin = "imu400cc"
[calibration.imu_bias]
plugin = "imu_static"
inputs = ["imu.inertial"]
[sources.dr_imu]
plugin = "dr_imu"
inputs = ["imu.inertial"]
calibration = ["imu_bias"]
[sources.dr_imu_original]
plugin = "dr_imu"
inputs = ["imu.inertial"]
calibration = ["imu_bias"]
options = {attitude_update = "first_order", decimate = 3}
"""


def test_simulated_run_through_the_pipeline(tmp_path):
    """KloakStik22 simulated with the default error models, through drivers, time base and the
    pipeline: the standstill is found, and DR-IMU leaves the 0.5 m band within 3-15 s as the
    original did (spec 10: 5-10 s; over seeds 1-4 of KloakStik22, KloakHoved1/2 we see
    5.6-14 s), the exact update inside its own 3-sigma (seen: at most 3.4 sigma per axis
    of the 2D error)."""
    h5py = pytest.importorskip("h5py")
    from ns1002_core.pipeline import run as run_pipeline
    from ns1002_core.sim import simulate_builtin

    session = simulate_builtin("KloakStik22", seed=1, path=tmp_path / "stik22.h5")
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    result = run_pipeline(spec, session, out_dir=tmp_path / "out", progress=False)
    with h5py.File(session) as f:
        t_true, enu_true = f["truth/t_s"][()], f["truth/enu_m"][()]
        motion_s = f["truth/legs/t0_s"][1]  # the first leg is the 60 s standstill
    cal = result.calibration["imu_bias"]
    # 1 s windows every 0.5 s: the standstill ends at most a window before the motion
    assert motion_s - 1.5 <= cal["t1_s"] <= motion_s
    for name in ("dr_imu", "dr_imu_original"):
        tr = result.tracks[name]
        ref = np.stack([np.interp(tr.t_s, t_true, enu_true[:, i]) for i in range(3)], axis=1)
        err = np.hypot(*(tr.enu_m - ref)[:, :2].T)
        out = tr.t_s[np.argmax(err > 0.5)] - tr.t_s[0]
        assert 3.0 <= out <= 15.0, (name, out)
        if name == "dr_imu":  # the growth model knows nothing of the first-order update's drift
            sigma = np.sqrt(tr.cov_enu_m2[:, 0, 0])
            assert np.all(err[1:] < 3 * np.sqrt(2) * sigma[1:] + 0.05)  # 2D, 3 sigma


def test_real_repoimu_gyros_follow_the_vicon_rotation():
    """RepoIMU (real MEMS IMU at 100 Hz, Vicon orientation as truth): the exact update from
    the gyros alone, bias from the first second, follows the rotation angle of the truth."""
    path = need("ahrs_repoimu", "repoIMU.csv")
    d = np.genfromtxt(path, delimiter=";", skip_header=2)
    t, q_vicon, acc, gyro = d[:, 0], d[:, 1:5], d[:, 5:8], d[:, 8:11]
    frd = np.array([1.0, -1.0, -1.0])  # the file's X fwd, Y left, Z up -> X fwd, Y right, Z down
    imu = imu_input(t, gyro * frd, acc * frd)
    cal = {"bias": CalibrationResult({
        "gyro_bias_radps": (gyro[t < t[0] + 1.0].mean(axis=0) * frd, "rad/s"),
        "accel_bias_mps2": (np.zeros(3), "m/s^2")})}
    track = run(imu, cal, bank_rad=0.0, elevation_rad=0.0)
    from ns1002_core.nav.rotation import quat_conj, quat_from_euler

    def angle(q):  # rotation angle since the start: invariant to the fixed IMU-Vicon alignment
        rel = quat_mul(quat_conj(q[:1]), q)
        return 2 * np.arccos(np.clip(np.abs(rel[:, 0]), 0.0, 1.0))

    truth, ours = angle(q_vicon), angle(quat_from_euler(track.att_rpy_rad))
    assert truth.max() > math.radians(150)  # the recording really turns
    # a 1 s bias estimate leaves 0.006 rad/s / sqrt(100) = 6e-4 rad/s per axis: up to ~3 deg
    # after 90 s; plus the IMU-Vicon time alignment at rates up to 1.4 rad/s. Seen: 2.6 deg.
    assert np.degrees(np.abs(truth - ours)).max() < 4.0


def test_restart_between_records_refers_to_the_fused_time():
    # Kalman restarts at DR-AK epochs, which fall between IMU records (7.5 ms apart)
    t, gyro, accel, _, _ = circle(20.0)
    prop = DrImu(Options()).propagator(context(imu_input(t, gyro, accel)))
    before = prop.advance(10.0)
    t_fused = 10.0 + 0.004
    target = np.array([550010.0, 6320005.0, 10.0])
    prop.reset(t_fused, target, np.eye(3) * 0.01, before.vel_enu_mps[-1])
    after = prop.advance(10.1)
    dt = after.t_s[0] - t_fused
    # |a| ~ 0.2 m/s^2 over < 7.5 ms: the straight-line step is good to 1e-5 m
    np.testing.assert_allclose(after.enu_m[0], target + before.vel_enu_mps[-1] * dt, atol=1e-5)


# --- initial heading from the corrected compass (spec 4) ------------------------------------

HEADING = StreamSpec("heading", "heading", (Column("heading_rad", "float64", "rad"),),
                     attrs={"reference": "magnetic"})


def test_initial_heading_from_the_corrected_compass_over_the_standstill(caplog):
    """60 s standstill heading grid 123 deg; the compass reads magnetic, with a deviation of
    3.6 sin h - 1.2 cos h deg (hand-written here, to ADD to the reading), declination 1.446
    and convergence 0.815 deg, and white noise of 1 deg at 10 Hz. The initial yaw is the
    corrected mean: 600 readings of 1 deg (lag-correlated in pairs of 12) leave about
    0.14 deg, so 0.6 deg is 4 sigma; the stated sigma covers that noise."""
    rng = np.random.default_rng(7)
    grid, decl, conv = math.radians(123.0), math.radians(1.446), math.radians(0.815)
    m = grid - decl + conv
    for _ in range(30):  # the reading whose corrected value is grid: a fixed point
        m = grid - decl + conv - math.radians(3.6 * math.sin(m) - 1.2 * math.cos(m))
    t_c = np.arange(0.05, 60.0, 0.1)
    compass = StreamInput("compass.heading", HEADING,
                          {"t_s": t_c, "heading_rad": m + rng.normal(0, math.radians(1.0),
                                                                     len(t_c))},
                          Mounting(), "azimuth1000", {"reference": "magnetic"})
    t = times(61.0)
    n = len(t)
    imu = imu_input(t, np.zeros((n, 3)), np.tile([0.0, 0.0, -G], (n, 1)))
    cal = {"static": CalibrationResult({"gyro_bias_radps": (np.zeros(3), "rad/s"),
                                        "accel_bias_mps2": (np.zeros(3), "m/s^2"),
                                        "bank_rad": (0.0, "rad"), "elevation_rad": (0.0, "rad"),
                                        "t0_s": (0.0, "s"), "t1_s": (60.0, "s")}),
           "compass": CalibrationResult({
               "coeffs_rad": (np.radians([0.0, 3.6, -1.2, 0.0, 0.0]), "rad"),
               "cov_coeffs_rad2": (np.zeros((5, 5)), "rad^2"),
               "declination_rad": (decl, "rad"), "convergence_rad": (conv, "rad"),
               "sigma_heading_rad": (math.radians(1.0), "rad")})}
    site = Site(crs="EPSG:25832", start_enu_m=(550000.0, 6320000.0, 10.0), latitude_rad=LAT,
                start_heading_rad=math.radians(40.0))  # a typed-in heading: not used
    ctx = Context(inputs={"imu": [imu], "heading": [compass]}, calibration=cal, site=site,
                  name="dr")
    track = DrImu(Options(covariances="all")).compute(ctx)
    assert math.degrees(track.att_rpy_rad[0, 2]) == pytest.approx(123.0, abs=0.6)
    sigma_deg = math.degrees(math.sqrt(track.cov_att_rad2[0, 2, 2]))
    assert 0.05 < sigma_deg < 0.3  # 1 deg x sqrt(12 / 600) = 0.14 deg
    # without the compass: the typed-in heading; without either: north and a warning
    ctx_typed = Context(inputs={"imu": [imu]}, calibration=cal, site=site, name="dr")
    typed = DrImu(Options()).compute(ctx_typed)
    assert math.degrees(typed.att_rpy_rad[0, 2]) == pytest.approx(40.0, abs=1e-9)
    bare = Context(inputs={"imu": [imu]}, calibration=cal,
                   site=Site(crs="EPSG:25832", latitude_rad=LAT), name="dr")
    with caplog.at_level("WARNING"):
        north = DrImu(Options()).compute(bare)
    assert north.att_rpy_rad[0, 2] == pytest.approx(0.0, abs=1e-12)
    assert "no start heading" in caplog.text


# --- paths mutation testing found untested (tools/mutation.py, docs/testing.md) -----------

def test_a_time_stepping_back_is_explained():
    t = times(2.0)
    t[100] = t[98]  # a step back, not only a repeat
    n = len(t)
    with pytest.raises(ValueError, match=r"t_s does not increase at record 100 "
                                         r"\(t=0\.731343 s\)"):  # t[100] = t[98] = 98 / 134
        run(imu_input(t, np.zeros((n, 3)), np.tile([0, 0, -G], (n, 1))))


def test_compass_readings_before_the_standstill_do_not_set_the_heading(caplog):
    # carried to the manhole at 250 deg, then standing at 123 deg from t0 = 10 s to t1 = 60 s:
    # the start heading is the standstill's (uncorrected: no deviation calibration), exactly
    t_c = np.arange(0.05, 60.0, 0.1)
    heading = np.where(t_c < 10.0, math.radians(250.0), math.radians(123.0))
    compass = StreamInput("compass.heading", HEADING, {"t_s": t_c, "heading_rad": heading},
                          Mounting(), "azimuth1000", {"reference": "grid"})
    t = times(61.0)
    n = len(t)
    imu = imu_input(t, np.zeros((n, 3)), np.tile([0.0, 0.0, -G], (n, 1)))
    cal = {"static": CalibrationResult({"gyro_bias_radps": (np.zeros(3), "rad/s"),
                                        "accel_bias_mps2": (np.zeros(3), "m/s^2"),
                                        "bank_rad": (0.0, "rad"), "elevation_rad": (0.0, "rad"),
                                        "t0_s": (10.0, "s"), "t1_s": (60.0, "s")})}
    ctx = Context(inputs={"imu": [imu], "heading": [compass]}, calibration=cal,
                  site=Site(crs="EPSG:25832", latitude_rad=LAT), name="dr")
    track = DrImu(Options()).compute(ctx)
    assert math.degrees(track.att_rpy_rad[0, 2]) == pytest.approx(123.0, abs=1e-9)


def test_a_restart_without_velocity_grows_its_velocity_error_as_t_squared():
    # reset without a velocity keeps DR-IMU's own: its variance s_v0^2 (the growth model's
    # at the restart) adds s_v0^2 tau^2 to E and N tau s later; with the filter's velocity
    # nothing is added. The difference of the two is that term, so doubling tau quadruples it
    t, gyro, accel, _, _ = circle(30.0)
    cov = {}
    for with_velocity in (True, False):
        prop = DrImu(Options()).propagator(context(imu_input(t, gyro, accel)))
        first = prop.advance(10.0)
        prop.reset(prop.t_s, first.enu_m[-1], np.diag([0.01, 0.01, 0.04]),
                   first.vel_enu_mps[-1] if with_velocity else None)
        second = prop.advance(20.0)
        tau = second.t_s - float(first.t_s[-1])
        cov[with_velocity] = second.cov_enu_m2
    extra = cov[False][:, 0, 0] - cov[True][:, 0, 0]
    np.testing.assert_allclose(extra, cov[False][:, 1, 1] - cov[True][:, 1, 1], rtol=1e-12)
    ratio = extra / tau**2  # s_v0^2: one constant over the whole second leg
    assert ratio[0] > 0
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)


@pytest.mark.parametrize("lever", [None, (0.3, 0.1, -0.2)], ids=["no-lever", "lever-arm"])
def test_live_form_fed_in_chunks_equals_batch(lever):
    # DrImuLive is the batch mechanisation fed as records arrive: the same epochs (every
    # third record) and positions; with a lever arm its w' is the backward difference
    # (batch: central), off by dt w''/2 = (3/134 s)(1/125 rad/s^3)/2 = 9e-5 rad/s^2 at most,
    # a force error of that x |l| = 0.37 m, 1/2 of it x (20 s)^2 = 6.7 mm at the end
    t, gyro, accel, _, _ = circle(20.0)
    mounting = Mounting(lever_arm_m=lever) if lever else Mounting()
    imu = imu_input(t, gyro, accel, mounting)
    batch = run(imu, decimate=3)
    live = DrImu(Options(decimate=3)).live(context(imu))
    rng = np.random.default_rng(3)
    cuts = np.unique(np.concatenate([[0], rng.integers(1, len(t), 60), [len(t)]]))
    parts = []
    for a, b in itertools.pairwise(cuts):
        out = live.update("imu.inertial", {k: v[a:b] for k, v in imu.records.items()})
        if out is not None:
            parts.append(out)
    t_live = np.concatenate([p.t_s for p in parts])
    enu_live = np.concatenate([p.enu_m for p in parts])
    np.testing.assert_array_equal(t_live, batch.t_s)
    np.testing.assert_allclose(enu_live, batch.enu_m, rtol=0, atol=1e-9 if lever is None
                               else 6.7e-3)


def _still(duration_s: float) -> StreamInput:
    t = times(duration_s)
    n = len(t)
    return imu_input(t, np.zeros((n, 3)), np.tile([0.0, 0.0, -G], (n, 1)))


def test_the_propagator_is_at_the_first_record_before_it_advances():
    # the Propagator contract: t_s is the time of the state it holds; before any advance that
    # is the start (the first record), not the end of the stream
    imu = _still(5.0)
    prop = DrImu(Options()).propagator(context(imu))
    assert prop.t_s == imu.records["t_s"][0]
    prop.advance(2.0)
    assert prop.t_s == pytest.approx(2.0, abs=1 / RATE_HZ)


def test_interval_growth_needs_its_polynomials_and_follows_them():
    imu = _still(60.0)
    with pytest.raises(ValueError, match=r"growth_model = 'interval' needs an imu_growth "
                                         r".*\(poly_e_m2\)"):
        run(imu, growth_model="interval")
    # the original's fitted E and N variances (spec 7.2), hand-chosen: 0.5 t and 0.01 t^2 m^2
    # up to 100 s; within that the track's E/N variances are those polynomials, not the
    # noise model's t^3..t^6 growth
    growth = {"growth": CalibrationResult({
        "poly_e_m2": (np.array([0.0, 0.5]), "m^2"), "poly_n_m2": (np.array([0.0, 0.0, 0.01]),
                                                                   "m^2"),
        "valid_until_s": (100.0, "s")})}
    track = run(imu, growth, growth_model="interval")
    tau = track.t_s - track.t_s[0]
    np.testing.assert_allclose(track.cov_enu_m2[:, 0, 0], 0.5 * tau, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(track.cov_enu_m2[:, 1, 1], 0.01 * tau**2, rtol=1e-9, atol=1e-12)


def test_the_worst_tilt_axis_sets_the_horizontal_growth():
    # a gyro's angle random walk on x or on y tilts the platform and leaks gravity into the
    # horizontal axes alike (g^2 N^2 t^5 / 20, module docstring), so a noisy x gyro grows E
    # and N as much as an equally noisy y gyro; the z gyro (heading) does not tilt at all
    imu = _still(30.0)
    small, big = math.radians(0.1) / 60.0, math.radians(3.0) / 60.0  # 0.1, 3 deg/sqrt(h)

    def sigma_end(arw):
        cal = {"growth": CalibrationResult({
            "arw_rad_per_sqrt_s": (np.array(arw), "rad/s**0.5"),
            "vrw_mps_per_sqrt_s": (np.full(3, 1e-4), "m/s**0.5"),
            "bias_instability_radps": (np.full(3, 1e-7), "rad/s"),
            "accel_bias_instability_mps2": (np.full(3, 1e-6), "m/s^2")})}
        return run(imu, cal, sigma_levelling_rad=1e-9).sigma_enu_m[-1, 0]

    x_noisy, y_noisy = sigma_end([big, small, small]), sigma_end([small, big, small])
    z_noisy = sigma_end([small, small, big])
    assert x_noisy == pytest.approx(y_noisy, rel=1e-12)
    # g N t^2.5 / sqrt(20) at 30 s with N = 3 deg/sqrt(h): 5.9 m; the z gyro leaves 0.2 m
    assert x_noisy == pytest.approx(G * big * 30.0**2.5 / math.sqrt(20.0), rel=0.02)
    assert z_noisy < x_noisy / 10


def test_the_deviation_coefficients_uncertainty_is_not_averaged_down():
    # 600 readings average the compass noise down to ~0.14 deg, but an uncertain deviation
    # coefficient errs every reading alike: with sigma 2 deg on the constant term A the start
    # heading cannot be better than 2 deg (sqrt(2^2 + 0.14^2) = 2.005 deg)
    rng = np.random.default_rng(8)
    t_c = np.arange(0.05, 60.0, 0.1)
    compass = StreamInput("compass.heading", HEADING,
                          {"t_s": t_c, "heading_rad": math.radians(123.0)
                           + rng.normal(0, math.radians(1.0), len(t_c))},
                          Mounting(), "azimuth1000", {"reference": "grid"})
    imu = _still(61.0)
    cov = np.zeros((5, 5))
    cov[0, 0] = math.radians(2.0) ** 2
    cal = {"static": CalibrationResult({"gyro_bias_radps": (np.zeros(3), "rad/s"),
                                        "accel_bias_mps2": (np.zeros(3), "m/s^2"),
                                        "bank_rad": (0.0, "rad"), "elevation_rad": (0.0, "rad"),
                                        "t0_s": (0.0, "s"), "t1_s": (60.0, "s")}),
           "compass": CalibrationResult({
               "coeffs_rad": (np.zeros(5), "rad"), "cov_coeffs_rad2": (cov, "rad^2"),
               "declination_rad": (0.0, "rad"), "convergence_rad": (0.0, "rad"),
               "sigma_heading_rad": (math.radians(1.0), "rad")})}
    ctx = Context(inputs={"imu": [imu], "heading": [compass]}, calibration=cal,
                  site=Site(crs="EPSG:25832", latitude_rad=LAT), name="dr")
    track = DrImu(Options(covariances="all")).compute(ctx)
    sigma_deg = math.degrees(math.sqrt(track.cov_att_rad2[0, 2, 2]))
    assert 2.0 < sigma_deg < 2.05


def test_live_form_started_mid_chunk_decimates_and_thins_as_batch():
    # a start time inside the first chunk, decimation and output thinning: live must count
    # its records from the start on (not from the chunk's first), as batch does, so the
    # epochs kept are the same ones
    t, gyro, accel, _, _ = circle(12.0)
    imu = imu_input(t, gyro, accel)
    opts = dict(decimate=3, output_every=2, t_start_s=1.0)
    batch = run(imu, **opts)
    live = DrImu(Options(**opts)).live(context(imu))
    # chunks of 170 records: the first holds 170 - 134 = 36 from the start on, and counting
    # them wrongly (the whole chunk, or 170 ^ 134 = 44) shifts the decimation's phase
    parts = [live.update("imu.inertial", {k: v[a:a + 170] for k, v in imu.records.items()})
             for a in range(0, len(t), 170)]
    t_live = np.concatenate([p.t_s for p in parts if p is not None])
    assert t_live[0] == t[np.searchsorted(t, 1.0)]
    np.testing.assert_array_equal(t_live, batch.t_s)


def test_the_standstill_end_starts_the_dead_reckoning():
    # an imu_static standstill ending at 20 s inside a 40 s stream: DR starts there (spec 4),
    # its covariance zero at that start; a standstill ending after the stream is not used
    imu = _still(40.0)
    t = imu.records["t_s"]
    for t1, start in ((20.0, t[np.searchsorted(t, 20.0)]), (50.0, t[0])):
        cal = {"static": CalibrationResult({"gyro_bias_radps": (np.zeros(3), "rad/s"),
                                            "accel_bias_mps2": (np.zeros(3), "m/s^2"),
                                            "t0_s": (t1 - 20.0, "s"), "t1_s": (t1, "s")})}
        track = run(imu, cal)
        assert track.t_s[0] == start
        assert track.cov_enu_m2[0, 0, 0] == 0.0


def _start_heading_deg(t_c: np.ndarray, deg: np.ndarray, t_start_s: float,
                       reference: str = "grid") -> float:
    """DR-IMU's start heading (deg) from 40 s standing still without imu_static and a
    compass (grid by default) reading ``deg`` at ``t_c``."""
    compass = StreamInput("compass.heading", HEADING, {"t_s": t_c, "heading_rad":
                                                       np.radians(deg)},
                          Mounting(), "azimuth1000", {"reference": reference})
    ctx = Context(inputs={"imu": [_still(40.0)], "heading": [compass]}, calibration={},
                  site=Site(crs="EPSG:25832", latitude_rad=LAT), name="dr")
    track = DrImu(Options(t_start_s=t_start_s)).compute(ctx)
    return math.degrees(track.att_rpy_rad[0, 2])


def test_without_a_standstill_the_compass_before_the_start_sets_the_heading():
    # no imu_static: the start heading is the compass over alignment_s before the start
    # (here 10-20 s, reading 123 deg); earlier and later readings (250, 300 deg) are not used,
    # not even one at 20.003 s, between the first IMU record kept (20 s) and the second
    # (20.0075 s at 134 Hz): the window ends at the start record (seed 27)
    t_c = np.sort(np.r_[np.arange(0.05, 40.0, 0.1), 20.003])
    deg = np.select([t_c < 10.0, t_c <= 20.0], [250.0, 123.0], 300.0)
    assert _start_heading_deg(t_c, deg, t_start_s=20.0) == pytest.approx(123.0, abs=1e-9)


def test_the_start_attitude_covariance_is_the_prior():
    # at the start nothing has grown yet: bank/elevation variance = sigma_levelling^2, heading
    # variance = sigma_heading^2 (the options, with no calibration or compass to replace them)
    sig_tilt, sig_head = math.radians(0.02), math.radians(3.0)
    track = run(_still(5.0), covariances="all", sigma_levelling_rad=sig_tilt,
                sigma_heading_rad=sig_head)
    np.testing.assert_allclose(np.diag(track.cov_att_rad2[0]),
                               [sig_tilt**2, sig_tilt**2, sig_head**2], rtol=1e-12)


# --- seed 22's survivors (tools/mutation.py, docs/testing.md) ------------------------------

def _compass_after(t0: float = 20.0) -> StreamInput:
    # a 10 Hz compass from just after t0: 123 deg over the first alignment_s (10 s), then 300
    t_c = np.arange(t0 + 0.05, 40.0, 0.1)
    deg = np.where(t_c <= t0 + 10.0, 123.0, 300.0)
    return StreamInput("compass.heading", HEADING, {"t_s": t_c, "heading_rad": np.radians(deg)},
                       Mounting(), "azimuth1000", {"reference": "grid"})


@pytest.mark.parametrize("sigma_deg", [None, 3.0])
def test_without_readings_before_the_start_the_compass_after_it_sets_the_heading(sigma_deg):
    # no imu_static and no reading in the alignment_s before the start (20 s): the readings
    # of the alignment_s after it, 20.05-29.95 s, 100 at 10 Hz. Their variance (no deviation
    # calibration) is sigma^2 x (readings per independent one) / 100, 2 x 0.6 s x 10 Hz = 12
    # of them; sigma the option, 1.6 deg by default (spec 7.3)
    ctx = Context(inputs={"imu": [_still(40.0)], "heading": [_compass_after()]},
                  calibration={}, site=Site(crs="EPSG:25832", latitude_rad=LAT), name="dr")
    extra = {} if sigma_deg is None else {"sigma_heading_rad": math.radians(sigma_deg)}
    track = DrImu(Options(t_start_s=20.0, covariances="all", **extra)).compute(ctx)
    assert math.degrees(track.att_rpy_rad[0, 2]) == pytest.approx(123.0, abs=1e-9)
    sigma = math.radians(1.6 if sigma_deg is None else sigma_deg)
    assert track.cov_att_rad2[0, 2, 2] == pytest.approx(sigma**2 * 12 / 100, rel=1e-9)


def test_by_default_the_track_carries_position_covariances_only():
    track = run(_still(2.0))
    assert track.cov_vel_m2ps2 is None and track.cov_att_rad2 is None
    assert track.cov_enu_m2.shape == (len(track.t_s), 3, 3)


def test_a_named_calibration_is_used_and_a_missing_one_refused():
    cal = {"static": CalibrationResult({"gyro_bias_radps": (np.full(3, 1e-4), "rad/s"),
                                        "accel_bias_mps2": (np.zeros(3), "m/s^2")})}
    run(_still(2.0), cal, calibration="static")
    with pytest.raises(ValueError, match="calibration 'other' is not among"):
        run(_still(2.0), cal, calibration="other")


def test_a_repeated_time_is_explained():
    t = times(2.0)
    t[100] = t[99]  # a repeat: no time passes, no step to integrate
    n = len(t)
    with pytest.raises(ValueError, match=r"t_s does not increase at record 100 "):
        run(imu_input(t, np.zeros((n, 3)), np.tile([0, 0, -G], (n, 1))))


def test_compass_readings_all_at_one_time_count_as_one_rate():
    # two readings stamped alike (one log line), the only ones in the alignment_s after the
    # start: no rate can be measured over no time, so one reading per second is assumed and
    # the variance is sigma^2 x max(2 x 0.6 s x 1 Hz, 1) / 2, finite
    t_c = np.array([20.5, 20.5])
    compass = StreamInput("compass.heading", HEADING,
                          {"t_s": t_c, "heading_rad": np.radians([123.0, 123.0])},
                          Mounting(), "azimuth1000", {"reference": "grid"})
    ctx = Context(inputs={"imu": [_still(40.0)], "heading": [compass]}, calibration={},
                  site=Site(crs="EPSG:25832", latitude_rad=LAT), name="dr")
    track = DrImu(Options(t_start_s=20.0, covariances="all")).compute(ctx)
    assert track.cov_att_rad2[0, 2, 2] == pytest.approx(math.radians(1.6) ** 2 * 1.2 / 2,
                                                        rel=1e-12)


# --- sample 5's open survivor (tools/mutation.py, docs/testing.md) ------------------------

def test_a_propagators_later_call_keeps_every_nth_record_from_its_first(monkeypatch):
    # output_every = 3, chunks of 100 records: the first call keeps the start and every 3rd
    # record after it; a later call keeps its first new record and every 3rd after that,
    # across its chunk boundaries (the records' own times, counted here by hand)
    import ns1002_plugins.positioning.dr_imu as mod

    monkeypatch.setattr(mod, "CHUNK", 100)
    t, gyro, accel, _, _ = circle(10.0)
    prop = DrImu(Options(output_every=3)).propagator(context(imu_input(t, gyro, accel)))
    k1 = int(np.searchsorted(t, 2.0, side="right"))  # records up to 2 s: 0 .. k1 - 1
    first = prop.advance(2.0)
    np.testing.assert_array_equal(first.t_s, t[0:k1:3])
    k2 = int(np.searchsorted(t, 6.0, side="right"))
    second = prop.advance(6.0)
    np.testing.assert_array_equal(second.t_s, t[k1:k2:3])
    assert np.all(np.isfinite(second.enu_m))


# --- sample 6's survivors (seed 26; tools/mutation.py, docs/testing.md) --------------------

def test_a_time_stepping_back_names_the_record_that_does():
    # record 100 is timed between records 98 and 99 (98.5 / 134 s = 0.735075 s): the
    # message names it and its own time, not a neighbour's
    t = times(2.0)
    t[100] = 98.5 / 134
    n = len(t)
    with pytest.raises(ValueError, match=r"t_s does not increase at record 100 "
                                         r"\(t=0\.735075 s\)"):
        run(imu_input(t, np.zeros((n, 3)), np.tile([0, 0, -G], (n, 1))))


def test_readings_only_long_before_the_start_leave_the_heading_to_those_after_it():
    # no imu_static, the start at 20 s: readings at 0-5 s (250 deg), none in the 10 s before
    # the start, then 123 deg from 20 s on: the window before the start is empty, so the
    # heading is the one after it (20-30 s), not the old readings'
    t_c = np.r_[np.arange(0.05, 5.0, 0.1), np.arange(20.05, 40.0, 0.1)]
    deg = np.where(t_c < 10.0, 250.0, 123.0)
    assert _start_heading_deg(t_c, deg, t_start_s=20.0) == pytest.approx(123.0, abs=1e-9)


# --- sample 8's survivors (seed 28; tools/mutation.py, docs/testing.md) --------------------

def test_a_restart_carries_the_start_tilt_into_the_growth_after_it():
    # no sensor noise at all (ARW, VRW, biases 0) and a levelling error s = 1 mrad: the tilt
    # does not grow, so at a restart (10 s, the filter's velocity given) it is still s, and
    # after it the horizontal error is that tilt's alone: a force error g s, twice
    # integrated, g s tau^2 / 2, variance g^2 s^2 tau^4 / 4 on top of the restart's 0.01 m^2
    s = 1e-3
    prop = DrImu(Options(arw_rad_per_sqrt_s=0.0, vrw_mps_per_sqrt_h=0.0,
                         gyro_bias_sigma_radps=0.0, accel_bias_sigma_mps2=0.0,
                         sigma_levelling_rad=s, gravity_mps2=G)).propagator(
        context(_still(30.0)))
    first = prop.advance(10.0)
    prop.reset(prop.t_s, first.enu_m[-1], np.diag([0.01, 0.01, 0.04]), np.zeros(3))
    second = prop.advance(20.0)
    tau = second.t_s - float(first.t_s[-1])  # since the restart (at the last record)
    want = 0.01 + G**2 * s**2 * tau**4 / 4
    np.testing.assert_allclose(second.cov_enu_m2[:, 0, 0], want, rtol=1e-12)
    np.testing.assert_allclose(second.cov_enu_m2[:, 1, 1], want, rtol=1e-12)


# --- sample 9's survivors (seed 29; tools/mutation.py, docs/testing.md) --------------------

def test_a_decimated_run_read_in_chunks_follows_the_circle(monkeypatch):
    # every third record, read 100 kept samples (300 records) at a time: each chunk's rates
    # and forces are its own records', so the track follows the closed-form circle as the
    # whole-stream run does (the exact update at 45 Hz: within 1 mm over 60 s, as in the
    # first-order comparison above)
    import ns1002_plugins.positioning.dr_imu as mod

    monkeypatch.setattr(mod, "CHUNK", 100)
    t, gyro, accel, en, _ = circle(60.0)
    track = run(imu_input(t, gyro, accel), decimate=3)
    ref = np.stack([np.interp(track.t_s, t, en[:, 0]), np.interp(track.t_s, t, en[:, 1])], 1)
    assert np.abs(track.enu_m[:, :2] - np.array([550000.0, 6320000.0]) - ref).max() < 1e-3


def test_a_restart_with_a_climbing_velocity_climbs():
    # standing still (exact gravity), restarted at 5 s with the filter's velocity 0.5 m/s
    # east and 0.2 m/s up: the IMU feels no force, so the velocity holds and the track is
    # the straight line E += 0.5 tau, U += 0.2 tau (round-off only, 1e-9 m)
    prop = DrImu(Options(gravity_mps2=G)).propagator(context(_still(10.0)))
    first = prop.advance(5.0)
    start = first.enu_m[-1]
    prop.reset(prop.t_s, start, np.diag([0.01, 0.01, 0.04]), np.array([0.5, 0.0, 0.2]))
    second = prop.advance(10.0)
    tau = second.t_s - float(first.t_s[-1])
    np.testing.assert_allclose(second.enu_m - start,
                               np.stack([0.5 * tau, 0 * tau, 0.2 * tau], 1), atol=1e-9)


# --- sample 12's survivors (seed 32; tools/mutation.py, docs/testing.md) -------------------

def test_a_decimate_of_one_is_accepted_and_zero_refused():
    # every record (1) is the least a decimation can keep; 0 would keep none (and divide by
    # zero), so the option refuses it by name
    assert Options(decimate=1).decimate == 1
    with pytest.raises(ValueError, match="'decimate' must be >= 1: 0"):
        Options(decimate=0)


def test_a_reading_exactly_alignment_s_before_the_start_sets_the_heading():
    # no imu_static, the start at the first IMU record at or after 20 s: the window before
    # it is [start - alignment_s, start], both ends included. Its one reading lies on its
    # first end (123 deg); later readings (from 20.05 s, 300 deg) are after the start, so the
    # window after it is not used: the start heading is 123 deg
    t = _still(40.0).records["t_s"]
    start = float(t[np.searchsorted(t, 20.0)])
    t_c = np.r_[start - 10.0, np.arange(20.05, 40.0, 0.1)]
    deg = np.where(t_c < 20.0, 123.0, 300.0)
    assert _start_heading_deg(t_c, deg, t_start_s=20.0) == pytest.approx(123.0, abs=1e-9)


def test_a_magnetic_compass_without_a_calibration_gives_its_reading_uncorrected(caplog):
    # no compass_deviation calibration: the start heading is the magnetic reading as it is
    # (123 deg over the 10 s before the start), no deviation, declination or convergence
    # added, and the log says so
    t_c = np.arange(0.05, 40.0, 0.1)
    with caplog.at_level("WARNING"):
        got = _start_heading_deg(t_c, np.full(len(t_c), 123.0), t_start_s=20.0,
                                 reference="magnetic")
    assert got == pytest.approx(123.0, abs=1e-9)
    assert "no compass_deviation calibration for compass.heading" in caplog.text


def test_the_live_forms_first_rate_change_needs_no_earlier_record():
    # with a lever arm, w' of the first record integrated live has no record before it: it
    # is 0 (w[0] - w[0] over no time), whatever the chunk's last record holds. Here that
    # record (the 134th, thinned away by output_every = 2) has no time (NaN): standing still
    # with exact gravity, the 67 epochs kept (records 0, 2, ..., 132) stay on the start
    # point exactly (no rotation, so the lever arm adds nothing; zero force error)
    t = times(1.0).copy()
    n = len(t)
    t[-1] = np.nan
    imu = imu_input(t, np.zeros((n, 3)), np.tile([0.0, 0.0, -G], (n, 1)),
                    Mounting(lever_arm_m=(0.3, 0.1, -0.2)))
    live = DrImu(Options(gravity_mps2=G, output_every=2)).live(context(imu))
    out = live.update("imu.inertial", imu.records)
    assert n == 134 and len(out.t_s) == 67
    np.testing.assert_array_equal(out.enu_m, np.tile([550000.0, 6320000.0, 10.0], (67, 1)))


# --- sample 13's survivors (seed 33; tools/mutation.py, docs/testing.md) -------------------

def test_all_covariances_follow_the_growth_model_with_the_documented_defaults():
    # standing still 60 s, no imu_growth or imu_static: the noise parameters are the options'
    # defaults, which docs/dr_imu.md states (ARW 2.25 deg/sqrt(h), VRW 0.1 m/s/sqrt(h),
    # residual biases 0.005 deg/s and 0.0005 m/s^2), the start tilt sigma_levelling_rad
    # 0.005 deg and heading sigma_heading_rad 1.6 deg. Each error integrated by hand:
    #   tilt s (constant)   -> force g s:        v = g s t,       p = g s t^2 / 2
    #   accel bias b_a      ->                   v = b_a t,       p = b_a t^2 / 2
    #   VRW (white force)   -> var v = VRW^2 t,  var p = VRW^2 t^3 / 3
    #   ARW (tilt walk, var ARW^2 t) -> var v = g^2 ARW^2 t^3 / 3, var p = g^2 ARW^2 t^5 / 20
    #   gyro bias b_g (tilt b_g t)   -> v = g b_g t^2 / 2,         p = g b_g t^3 / 6
    # E and N alike, up only VRW and b_a, no cross terms; the attitude variances are the prior
    # plus ARW^2 t + b_g^2 t^2. At 60 s up is (0.1/60)^2 60^3/3 + 0.0005^2 60^4/4 = 0.2 +
    # 0.81 m^2 and its velocity (0.1/60)^2 60 = 1.67e-4 m^2/s^2
    from tests.docfigures import stated

    arw_deg, vrw, bg_deg, ba = map(float, stated(
        "docs/dr_imu.md", r"else the options: ([\d.]+) deg/sqrt\(h\) and ([\d.]+) m/s/sqrt\(h\) "
        r"\(IMU400CC data sheet, spec 2\.1\), ([\d.]+) deg/s and ([\d.]+) m/s\^2"))
    arw, vrw, bg = math.radians(arw_deg) / 60.0, vrw / 60.0, math.radians(bg_deg)
    s, h = math.radians(0.005), math.radians(1.6)
    track = run(_still(60.0), covariances="all")
    t, g2 = track.t_s - track.t_s[0], G**2
    p_h = vrw**2 * t**3 / 3 + (g2 * s**2 + ba**2) * t**4 / 4 + g2 * arw**2 * t**5 / 20 \
        + g2 * bg**2 * t**6 / 36
    v_h = vrw**2 * t + (g2 * s**2 + ba**2) * t**2 + g2 * arw**2 * t**3 / 3 \
        + g2 * bg**2 * t**4 / 4
    grown = arw**2 * t + bg**2 * t**2

    def diag(a, b, c):
        return np.einsum("ni,ij->nij", np.stack([a, b, c], 1), np.eye(3))

    assert 59.99 < t[-1] < 60.0  # the last record, 8039 / 134 s
    np.testing.assert_allclose(track.cov_enu_m2, diag(p_h, p_h, vrw**2 * t**3 / 3
                                                      + ba**2 * t**4 / 4), rtol=1e-9, atol=0)
    np.testing.assert_allclose(track.cov_vel_m2ps2, diag(v_h, v_h, vrw**2 * t),
                               rtol=1e-9, atol=0)
    np.testing.assert_allclose(track.cov_att_rad2, diag(s**2 + grown, s**2 + grown,
                                                        h**2 + grown), rtol=1e-9, atol=0)
    assert track.cov_enu_m2[-1, 2, 2] == pytest.approx(1.01, rel=2e-3)
    assert track.cov_vel_m2ps2[-1, 2, 2] == pytest.approx(1e-2 / 60, rel=2e-3)


LEVELLING = StreamSpec("levelling", "levelling", (Column("bank_rad", "float64", "rad"),
                                                  Column("elevation_rad", "float64", "rad")))


def _levelling(t_l: np.ndarray) -> dict[str, np.ndarray]:
    # an inclinometer whose reading k is bank k mrad, elevation -k/2 mrad
    k = np.arange(len(t_l), dtype=float)
    return {"t_s": t_l, "bank_rad": 1e-3 * k, "elevation_rad": -0.5e-3 * k}


def test_the_levelling_stream_sets_the_start_bank_and_elevation_from_its_reading_at_the_start():
    # readings at 0.5, 1.5, ..., 39.5 s; DR starts at the first IMU record at or after 20 s
    # (20.0 s): the reading at the start is the first at or after it, reading 20 at 20.5 s
    # (bank 20 mrad, elevation -10 mrad), not the stream's first (0) or last (39). Started at
    # the first record (0 s), it is reading 0; started after the last reading, the last one
    # (39 mrad at 39.5 s; the start 39.8 s)
    lev = StreamInput("inclinometer.levelling", LEVELLING, _levelling(np.arange(0.5, 40.0)),
                      Mounting(), "inclinometer")
    for t0, k in ((20.0, 20), (None, 0), (39.8, 39)):
        ctx = Context(inputs={"imu": [_still(40.0)], "levelling": [lev]}, calibration={},
                      site=Site(crs="EPSG:25832", latitude_rad=LAT, start_heading_rad=0.0),
                      name="dr")
        track = DrImu(Options(t_start_s=t0)).compute(ctx)
        np.testing.assert_allclose(track.att_rpy_rad[0], [1e-3 * k, -0.5e-3 * k, 0.0],
                                   rtol=0, atol=1e-12, err_msg=f"t_start_s={t0}")


@pytest.mark.parametrize("with_compass", [False, True], ids=["levelling-only", "and-compass"])
def test_the_live_form_starts_from_the_levelling_and_compass_fed_before_the_imu(with_compass):
    # live: the inclinometer (and compass) records fed before the first IMU record set the
    # start attitude, whatever else arrives (a GPS fix: ignored); the levelling's latest
    # reading before the start (reading 9 at 9.5 s: bank 9 mrad, elevation -4.5 mrad), the
    # compass's mean over the alignment_s before it (123 deg, grid). Records fed after the
    # start (bank 0.5 rad, 300 deg) change nothing. Without a compass the heading is the
    # site's typed-in 40 deg
    imu = _still(20.0)
    inputs = {"imu": [imu], "levelling": [StreamInput(
        "inclinometer.levelling", LEVELLING, LEVELLING.empty(), Mounting(), "inclinometer")]}
    if with_compass:
        inputs["heading"] = [StreamInput("compass.heading", HEADING, HEADING.empty(), Mounting(),
                                         "azimuth1000", {"reference": "grid"})]
    ctx = Context(inputs=inputs, calibration={}, name="dr",
                  site=Site(crs="EPSG:25832", latitude_rad=LAT,
                            start_heading_rad=math.radians(40.0)))
    live = DrImu(Options(t_start_s=10.0)).live(ctx)
    lev, t_c = _levelling(np.arange(0.5, 10.0)), np.arange(0.05, 10.0, 0.1)
    fed = []
    for a in range(0, 10, 5):  # the streams interleaved in chunks, as they arrive
        fed.append(live.update("inclinometer.levelling", {k: v[a:a + 5] for k, v in lev.items()}))
        if with_compass:
            sl = slice(10 * a, 10 * a + 50)
            fed.append(live.update("compass.heading", {"t_s": t_c[sl], "heading_rad": np.full(
                len(t_c[sl]), math.radians(123.0))}))
        fed.append(live.update("gps.fix", {"t_s": np.array([a + 0.5]),
                                           "enu_m": np.zeros((1, 3))}))
    assert fed == [None] * len(fed)
    t = imu.records["t_s"]
    half = len(t) // 2 + 40
    first = live.update("imu.inertial", {k: v[:half] for k, v in imu.records.items()})
    live.update("inclinometer.levelling", {"t_s": np.array([15.0]), "bank_rad": np.array([0.5]),
                                           "elevation_rad": np.array([0.5])})
    if with_compass:
        live.update("compass.heading", {"t_s": np.array([15.0]),
                                        "heading_rad": np.array([math.radians(300.0)])})
    later = live.update("imu.inertial", {k: v[half:] for k, v in imu.records.items()})
    assert first.t_s[0] == t[np.searchsorted(t, 10.0)]
    heading = math.radians(123.0 if with_compass else 40.0)
    np.testing.assert_allclose(first.att_rpy_rad[0], [9e-3, -4.5e-3, heading], rtol=0,
                               atol=1e-9)
    # standing still, no rotation: the attitude holds through both chunks
    np.testing.assert_allclose(later.att_rpy_rad, np.tile(first.att_rpy_rad[0], (len(later), 1)),
                               rtol=0, atol=1e-12)


# --- sample 14's survivors (seed 34; tools/mutation.py, docs/testing.md) -------------------

def test_a_second_restart_without_velocity_carries_the_tilt_grown_since_the_start():
    # gyro white noise alone (ARW a; no VRW, biases or start tilt): the tilt is a random walk,
    # var a^2 t since the start. Two restarts without the filter's velocity, at t1 (10 s) and
    # t2 (20 s): each adds the velocity error grown over its leg of length d, from the tilt
    # at the leg's start (var T^2) held, g T d, and the walk since, var g^2 a^2 d^3 / 3:
    #   leg 1 (T^2 = 0):          V1 = g^2 a^2 d1^3 / 3
    #   leg 2 (T^2 = a^2 t1):     V2 = g^2 a^2 t1 d2^2 + g^2 a^2 d2^3 / 3
    # and after t2, tau s on, E and N are the restart's 0.01 m^2 + (V1 + V2) tau^2 + the
    # tilt's (now var a^2 (t1 + d2)) g^2 T^2 tau^4 / 4 + the walk's g^2 a^2 tau^5 / 20. The
    # tilt carried into leg 2 is 2.1 mrad (1 sigma): V2 is 0.055 m^2/s^2 with it, 0.014 with
    # the start's 0
    a = math.radians(2.25) / 60.0
    prop = DrImu(Options(arw_rad_per_sqrt_s=a, vrw_mps_per_sqrt_h=0.0, gyro_bias_sigma_radps=0.0,
                         accel_bias_sigma_mps2=0.0, sigma_levelling_rad=0.0,
                         gravity_mps2=G)).propagator(context(_still(40.0)))
    t0 = prop.t_s
    ends = []
    for t_restart in (10.0, 20.0):
        leg = prop.advance(t_restart)
        ends.append(float(leg.t_s[-1]))
        prop.reset(prop.t_s, leg.enu_m[-1], np.diag([0.01, 0.01, 0.04]))
    third = prop.advance(30.0)
    t1, t2 = ends[0] - t0, ends[1] - t0
    d1, d2, g2a2 = t1, t2 - t1, G**2 * a**2
    v = g2a2 * d1**3 / 3 + g2a2 * t1 * d2**2 + g2a2 * d2**3 / 3
    tau = third.t_s - ends[1]
    want = 0.01 + v * tau**2 + g2a2 * t2 * tau**4 / 4 + g2a2 * tau**5 / 20
    np.testing.assert_allclose(third.cov_enu_m2[:, 0, 0], want, rtol=1e-12)
    np.testing.assert_allclose(third.cov_enu_m2[:, 1, 1], want, rtol=1e-12)


def test_a_stream_is_integrated_in_passes_of_the_documented_chunk():
    # docs/dr_imu.md: the mechanisation runs "in chunks of 2^18 records" (the temporaries
    # bounded): a 2^18 + 10 record stream (33 min at 134 Hz) is two passes, of 2^18 records
    # (the start record is the state, so they are records 1 .. 2^18) and of the 9 left
    import ns1002_plugins.positioning.dr_imu as mod
    from tests.docfigures import stated

    (power,) = stated("docs/dr_imu.md", r"array passes in chunks of 2\^(\d+) records")
    n = 2 ** int(power) + 10
    imu = imu_input(np.arange(n) / RATE_HZ, np.zeros((n, 3)), np.tile([0.0, 0.0, -G], (n, 1)))
    passes = []

    def counted(state, t, *args):
        passes.append(len(t))
        return real(state, t, *args)

    real = mod.mechanise
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(mod, "mechanise", counted)
        track = run(imu, gravity_mps2=G, output_every=4096)
    assert passes == [2 ** int(power), 9]
    assert track.t_s[-1] == (n - 1 - (n - 1) % 4096) / RATE_HZ  # every 4096th record kept


def test_a_standstill_ending_before_the_stream_is_not_its_start():
    # an imu_static standstill that ended before this stream began (t1 = -5 s) does not lie in
    # it: the dead reckoning starts at the first record, and when too few records are left to
    # integrate (three, every third kept: one) the message does not name the standstill's
    # end as the start. With t_start_s (0.01 s, after the second of the three records) the
    # message names that start
    cal = {"static": CalibrationResult({"gyro_bias_radps": (np.zeros(3), "rad/s"),
                                        "accel_bias_mps2": (np.zeros(3), "m/s^2"),
                                        "t0_s": (-25.0, "s"), "t1_s": (-5.0, "s")})}
    imu = _still(2.0)
    assert run(imu, cal).t_s[0] == imu.records["t_s"][0]
    short = imu_input(*(v[:3] for v in (imu.records["t_s"], imu.records["gyro_radps"],
                                        imu.records["accel_mps2"])))
    with pytest.raises(ValueError, match="fewer than two IMU records") as refused:
        run(short, cal, decimate=3)
    assert "-5" not in str(refused.value)
    with pytest.raises(ValueError, match=r"fewer than two IMU records .*t=0\.01 s"):
        run(short, cal, t_start_s=0.01)


def test_a_live_form_with_an_empty_compass_starts_from_the_typed_in_heading(caplog):
    # live, the compass input present but empty (its columns, no reading yet: what the live
    # runner hands over when the compass has sent nothing before the start) and nothing fed
    # before the IMU: no reading in the alignment_s before the start (10 s) nor after it, so
    # the log names that window, 10.0-20.0 s, and the heading is the site's typed-in 40 deg
    imu = _still(20.0)
    compass = StreamInput("compass.heading", HEADING, {"t_s": np.empty(0),
                                                       "heading_rad": np.empty(0)},
                          Mounting(), "azimuth1000", {"reference": "grid"})
    ctx = Context(inputs={"imu": [imu], "heading": [compass]}, calibration={}, name="dr",
                  site=Site(crs="EPSG:25832", latitude_rad=LAT,
                            start_heading_rad=math.radians(40.0)))
    live = DrImu(Options(t_start_s=10.0)).live(ctx)
    with caplog.at_level("WARNING"):
        out = live.update("imu.inertial", imu.records)
    assert "no compass reading of compass.heading within 10.0-20.0 s" in caplog.text
    assert math.degrees(out.att_rpy_rad[0, 2]) == pytest.approx(40.0, abs=1e-12)


def test_a_propagators_call_before_its_start_keeps_the_start_for_the_next():
    # a filter may ask for the state before DR-IMU's start (a GPS fix in the standstill, the
    # start being its end at 2 s): nothing has been integrated then, so the call returns no
    # epoch, and the start epoch (the first record at or after 2 s, at the start point) comes
    # with the next call, followed by every record up to its end (found by the property
    # test below: the start was marked as given and was lost)
    imu = _still(5.0)
    t = imu.records["t_s"]
    cal = {"static": CalibrationResult({"gyro_bias_radps": (np.zeros(3), "rad/s"),
                                        "accel_bias_mps2": (np.zeros(3), "m/s^2"),
                                        "t0_s": (0.0, "s"), "t1_s": (2.0, "s")})}
    prop = DrImu(Options(gravity_mps2=G)).propagator(context(imu, cal))
    k0 = int(np.searchsorted(t, 2.0))
    assert len(prop.advance(1.0)) == 0 and prop.t_s == t[k0]
    k1 = int(np.searchsorted(t, 3.0, side="right"))
    later = prop.advance(3.0)
    np.testing.assert_array_equal(later.t_s, t[k0:k1])
    np.testing.assert_array_equal(later.enu_m[0], [550000.0, 6320000.0, 10.0])

# --- any chunking, any start, against batch (samples 12-14: the live form, the propagator's
# calls and chunks, decimation and thinning, the start's levelling and compass) -------------

_C_T, _C_GYRO, _C_ACCEL, _, _ = circle(12.0, rng=np.random.default_rng(11))
_C_LT = np.arange(0.25, 12.0, 0.5)                # inclinometer at 2 Hz
_C_HT = np.arange(0.05, 12.0, 0.1)                # compass at 10 Hz
_C_FIELDS = ("t_s", "enu_m", "vel_enu_mps", "att_rpy_rad", "cov_enu_m2", "cov_vel_m2ps2",
             "cov_att_rad2")


def _aids(lt: np.ndarray, ht: np.ndarray) -> dict[str, StreamInput]:
    # bank k x 0.1 mrad at reading k, and a heading swinging 123 +- 5 deg (so the start
    # attitude depends on exactly which readings are used)
    k = np.searchsorted(_C_LT, lt).astype(float)
    return {"levelling": StreamInput("inclinometer.levelling", LEVELLING,
                                     {"t_s": lt, "bank_rad": 1e-4 * k, "elevation_rad": -5e-5 * k},
                                     Mounting(), "inclinometer"),
            "heading": StreamInput("compass.heading", HEADING,
                                   {"t_s": ht, "heading_rad": np.radians(123 + 5 * np.sin(ht))},
                                   Mounting(), "azimuth1000", {"reference": "grid"})}


@settings(max_examples=40, deadline=None, derandomize=True)
@given(decimate=st.integers(1, 3), output_every=st.integers(1, 3),
       start=st.sampled_from(["first", "t_start_s", "standstill"]), lever=st.booleans(),
       first_order=st.booleans(), aids=st.booleans(), chunk=st.sampled_from([3, 17, 100, 1 << 18]),
       cuts=st.lists(st.integers(1, len(_C_T) - 1), max_size=12),
       ends=st.lists(st.floats(-1.0, 13.0), max_size=5),
       split=st.tuples(st.integers(0, len(_C_LT)), st.integers(0, len(_C_HT))))
def test_any_chunking_of_the_propagator_and_the_live_form_gives_the_batch_track(
        decimate, output_every, start, lever, first_order, aids, chunk, cuts, ends, split):
    # one 12 s circle (jittered times), every combination of decimation, thinning, start
    # (first record, t_start_s, an imu_static standstill's end), lever arm, attitude update
    # and start aids (inclinometer and compass), integrated three ways besides batch:
    # - the propagator, advanced to random times in chunks of `chunk` records: its epochs are
    #   the full-rate batch track's, each call keeping its first new record and every
    #   output_every-th after it (the Propagator contract), to the bit (exact update; the
    #   first-order numpy scan's rounding depends on the blocks, 1e-12);
    # - the live form fed the records in random pieces (from the standstill's end on, as the
    #   live runner does), the start aids split at random between its context and updates
    #   before the IMU: the batch track itself, to the bit without a lever arm; with one its w'
    #   is the backward difference, off by dt w''/2 <= (3/134 s)(1/125 rad/s^3)/2, x |l| =
    #   0.37 m and 1/2 (12 s)^2: 2.4 mm at most, and the live form in pieces is the live
    #   form fed at once, to the bit (first order: 1e-12)
    import ns1002_plugins.positioning.dr_imu as mod

    opts = dict(decimate=decimate, covariances="all", gravity_mps2=G,
                attitude_update="first_order" if first_order else "exact")
    cal, k_feed = {}, 0
    if start == "t_start_s":
        opts["t_start_s"] = 1.23
    elif start == "standstill":
        cal = {"static": CalibrationResult({"gyro_bias_radps": (np.zeros(3), "rad/s"),
                                            "accel_bias_mps2": (np.zeros(3), "m/s^2"),
                                            "t0_s": (0.0, "s"), "t1_s": (2.0, "s")})}
        k_feed = int(np.searchsorted(_C_T, 2.0))
    mounting = Mounting(lever_arm_m=(0.3, 0.1, -0.2)) if lever else Mounting()
    imu = imu_input(_C_T, _C_GYRO, _C_ACCEL, mounting)
    site = Site(crs="EPSG:25832", start_enu_m=(550000.0, 6320000.0, 10.0), latitude_rad=LAT,
                start_heading_rad=0.0)

    def ctx(**inputs):
        return Context(inputs={"imu": [imu], **inputs}, calibration=cal, site=site, name="dr")

    full_aids = _aids(_C_LT, _C_HT) if aids else {}
    batch_ctx = ctx(**{k: [v] for k, v in full_aids.items()})
    full = DrImu(Options(**opts)).compute(batch_ctx)
    batch = DrImu(Options(**opts, output_every=output_every)).compute(batch_ctx)
    tol = dict(rtol=0, atol=1e-12 if first_order else 0)
    for name in _C_FIELDS:
        np.testing.assert_allclose(getattr(batch, name), getattr(full, name)[::output_every],
                                   **tol, err_msg=name)
    if start == "t_start_s":
        assert full.t_s[0] == _C_T[np.searchsorted(_C_T, 1.23)]
    assert np.all(np.diff(full.t_s) > 0)

    # the propagator in calls and chunks
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(mod, "CHUNK", chunk)
        prop = DrImu(Options(**opts, output_every=output_every)).propagator(batch_ctx)
        calls = [prop.advance(e) for e in [*sorted(ends), math.inf]]
    rows, k = [], 0
    for e in [*sorted(ends), math.inf]:  # the full-rate epochs a call covers: up to its end
        kb = int(np.searchsorted(full.t_s, e, side="right"))
        rows.append(np.arange(k, max(kb, k))[::output_every])
        k = max(kb, k)
    rows = np.concatenate(rows)
    assert k == len(full)
    for name in _C_FIELDS:
        got = np.concatenate([getattr(c, name) for c in calls])
        np.testing.assert_allclose(got, getattr(full, name)[rows], **tol, err_msg=name)

    # the live form in pieces, its start aids split between context and updates
    def live_run(pieces):
        before = _aids(_C_LT[:split[0]], _C_HT[:split[1]]) if aids else {}
        live = DrImu(Options(**opts, output_every=output_every)).live(
            ctx(**{k: [v] for k, v in before.items()}))
        if aids:
            rest = _aids(_C_LT[split[0]:], _C_HT[split[1]:])
            for item in rest.values():
                assert live.update(item.ref, item.records) is None
        out = [live.update("imu.inertial", {k: v[a:b] for k, v in imu.records.items()})
               for a, b in itertools.pairwise(pieces)]
        return {name: np.concatenate([getattr(p, name) for p in out if p is not None])
                for name in _C_FIELDS}

    pieces = sorted({k_feed, len(_C_T), *(c for c in cuts if c > k_feed)})
    live = live_run(pieces)
    if lever:
        whole = live_run([k_feed, len(_C_T)])
        for name in _C_FIELDS:
            np.testing.assert_allclose(live[name], whole[name], **tol, err_msg=name)
        np.testing.assert_array_equal(live["t_s"], batch.t_s)
        np.testing.assert_allclose(live["enu_m"], batch.enu_m, rtol=0, atol=2.4e-3)
    else:
        for name in _C_FIELDS:
            np.testing.assert_allclose(live[name], getattr(batch, name), **tol, err_msg=name)


# --- sample 15's survivors (seed 35; tools/mutation.py, docs/testing.md) -------------------

def _grid_compass(t_c: np.ndarray, deg: np.ndarray) -> StreamInput:
    return StreamInput("compass.heading", HEADING, {"t_s": t_c, "heading_rad": np.radians(deg)},
                       Mounting(), "azimuth1000", {"reference": "grid"})


def test_a_short_alignment_s_takes_only_the_readings_of_its_own_window():
    # no imu_static, the start at 20 s; a 10 Hz grid compass reads 250 deg up to 19.45 s and
    # 123 deg from 19.55 s on. alignment_s = 0.5 s (any positive length is allowed) takes the
    # 5 readings 19.55-19.95 s only: 123 deg, variance sigma^2 x (2 x 0.6 s x 10 Hz) / 5 with
    # the rate (5 - 1) / 0.4 s = 10 Hz, sigma 1.6 deg (no calibration); the default 10 s
    # would average in 95 readings of 250 deg. A length of 0 is refused by name
    t_c = np.arange(0.05, 40.0, 0.1)
    deg = np.where(t_c < 19.5, 250.0, 123.0)
    ctx = Context(inputs={"imu": [_still(40.0)], "heading": [_grid_compass(t_c, deg)]},
                  calibration={}, site=Site(crs="EPSG:25832", latitude_rad=LAT), name="dr")
    track = DrImu(Options(t_start_s=20.0, alignment_s=0.5, covariances="all")).compute(ctx)
    assert math.degrees(track.att_rpy_rad[0, 2]) == pytest.approx(123.0, abs=1e-9)
    assert track.cov_att_rad2[0, 2, 2] == pytest.approx(math.radians(1.6) ** 2 * 12 / 5,
                                                        rel=1e-9)
    assert Options(alignment_s=1e-3).alignment_s == 1e-3
    with pytest.raises(ValueError, match="'alignment_s' must be > 0: 0"):
        Options(alignment_s=0.0)


def test_the_plugin_listing_shows_the_levelling_and_compass_inputs_as_optional(capsys):
    # docs/dr_imu.md: the IMU is needed, a levelling stream and a compass `heading` are
    # optional (without them the options, the calibration, the site's heading): the listing
    # gives each input's count as min..max, so 1..1 for the IMU and 0..1 for the other two
    from ns1002_core.cli import main

    assert main(["plugins", "--details", "dr_imu"]) == 0
    out = capsys.readouterr().out
    assert "input imu (inertial, 1..1)" in out
    assert "input levelling (levelling, 0..1)" in out
    assert "input heading (heading/attitude, 0..1)" in out


@pytest.mark.parametrize("order", ["reversed", "shuffled"])
def test_compass_readings_out_of_time_order_give_the_heading_and_sigma_of_those_in_order(order):
    # the readings of _compass_after (123 deg, 100 at 10 Hz over 20.05-29.95 s after the
    # start) handed over in another order: a mean and a rate do not depend on it, so the
    # heading is 123 deg and the variance sigma^2 x (2 x 0.6 s x 10 Hz) / 100 = 12 / 100 of
    # sigma^2 (1.6 deg), as in order (the rate from the first and last reading as given would
    # be negative reversed, and 1 Hz taken for it)
    c = _compass_after()
    t_c, h = np.asarray(c.records["t_s"]), np.asarray(c.records["heading_rad"])
    idx = (np.arange(len(t_c))[::-1] if order == "reversed"
           else np.random.default_rng(35).permutation(len(t_c)))
    compass = _grid_compass(t_c[idx], np.degrees(h[idx]))
    ctx = Context(inputs={"imu": [_still(40.0)], "heading": [compass]},
                  calibration={}, site=Site(crs="EPSG:25832", latitude_rad=LAT), name="dr")
    track = DrImu(Options(t_start_s=20.0, covariances="all")).compute(ctx)
    assert math.degrees(track.att_rpy_rad[0, 2]) == pytest.approx(123.0, abs=1e-9)
    assert track.cov_att_rad2[0, 2, 2] == pytest.approx(math.radians(1.6) ** 2 * 12 / 100,
                                                        rel=1e-9)

