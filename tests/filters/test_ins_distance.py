"""The odometer as a distance (the INS's distance-error state, errorstate.S_DIST): its row of
Phi against the forward speed it integrates, the compiled forms against the reference, and a
creeping stop-and-go run (TVInspection's main line in short) where mean speeds over 1 s
windows let the along-track error grow by centimetres per leg."""

from __future__ import annotations

import h5py
import numpy as np

from ns1002_core.nav import errorstate as es
from ns1002_core.nav.rotation import dcm_from_euler
from ns1002_core.pipeline import run
from ns1002_core.sim.record import simulate
from ns1002_core.sim.scenario import parse_scenario
from ns1002_plugins.filters import _ins_models as mdl
from tests.filters.test_ins import SPEC

INPUTS = '["imu.inertial", "compass.heading", "odometer.distance"]'

RNG = np.random.default_rng(5)


def _forward_speed(c_nb, vel_n):
    return float((c_nb.T @ vel_n)[0])


def test_the_distance_row_is_the_error_of_the_forward_speed():
    # s' = (C_bn v)_x; with C_nb_est = (I + [psi x]) C_nb and v_est = v + dv its error rate
    # is the row's v and psi columns times (dv, psi), to second order in the small errors
    dt = 0.1
    for _ in range(20):
        c = dcm_from_euler(*RNG.uniform(-0.3, 0.3, 2), RNG.uniform(-np.pi, np.pi))
        v = RNG.normal(0, 0.5, 3)
        dv, psi = RNG.normal(0, 1e-3, 3), RNG.normal(0, 1e-4, 3)
        c_est = (np.eye(3) + es.skew(psi)) @ c
        exact = _forward_speed(c_est, v + dv) - _forward_speed(c, v)
        phi = es.transition(c, np.zeros(3), np.zeros(3), dt, 300.0, 300.0, v)
        row = phi[es.S_DIST] / dt
        linear = row[es.V] @ dv + row[es.PSI] @ psi
        # second-order terms: |psi| |dv| + |psi|^2 |v| ~ 1e-7 + 1e-8 m/s against 1e-3
        assert abs(linear - exact) < 5e-7
        assert phi[es.S_DIST, es.S_DIST] == 1.0


def test_the_compiled_distance_row_and_model_equal_the_reference():
    c = dcm_from_euler(0.1, -0.05, 2.0)
    v, dt = np.array([0.3, -0.2, 0.01]), 0.1
    phi = np.eye(mdl.N)
    mdl.transition(phi, c, np.array([0.1, 0.0, -9.8]), np.zeros(3), dt, 300.0)
    mdl.distance_row(phi, c, v, dt)
    ref = es.transition(c, np.array([0.1, 0.0, -9.8]), np.zeros(3), dt, 300.0, 300.0, v)
    np.testing.assert_allclose(phi, ref, atol=1e-15)
    dz, h, r = np.zeros(3), np.zeros((3, mdl.N)), np.zeros(3)
    assert mdl.odometer_distance(12.5, 12.43, 0.004, 0.01, dz, h, r) == 1
    dz_ref, h_ref, r_ref = es.odometer_distance(12.5, 12.43, 0.004, 0.01)
    np.testing.assert_allclose(dz[:1], dz_ref, atol=1e-15)
    np.testing.assert_allclose(h[:1], h_ref, atol=1e-15)
    np.testing.assert_allclose(r[:1], np.diag(r_ref), atol=1e-18)


def test_the_gap_noise_of_the_distance_is_that_of_the_position_along_the_body():
    c = dcm_from_euler(0.0, 0.0, 0.7)
    cov = np.zeros((mdl.N, mdl.N))
    mdl.add_gap_distance_noise(cov, 2.0, 0.3, c)
    q = es.gap_distance_noise(2.0, 0.3, c[:, 0])
    np.testing.assert_allclose(cov, q, atol=1e-15)
    # s moves as p along the forward axis: var s = u^T Q_pp u of the position's gap noise
    qp = es.gap_noise(2.0, 0.3, 0.0, 0.0)[es.P, es.P]
    assert abs(q[es.S_DIST, es.S_DIST] - c[:, 0] @ qp @ c[:, 0]) < 1e-12


LEGS = "\n".join(["  {go = 1.0, speed_mps = 0.15, accel_mps2 = 0.1},", "  {stop = 3.0},"] * 12)
# the IMU with only its white noise and turn-on biases, a perfect counter and compass: what
# is left is the IMU's datasheet noise (ARW 2.25 deg/sqrt(h)) and the counter's 1 cm count
CREEP = f"""name = "creep"
seed = 3
route = [
{LEGS}
]
[site]
start_heading_deg = 180.0
survey_sigma_m = 0.0
survey_sigma_u_m = 0.0
[motion]
static_s = 30.0
end_s = 1.0
[instruments.imu]
plugin = "imu400cc"
errors = {{accel_scale_sigma = 0.0, gyro_scale_sigma = 0.0, misalignment_sigma_deg = 0.0, \
gyro_instability_dps = 1e-07, gyro_temp_coeff_dps_per_C = 0.0, accel_instability_mps2 = 1e-09, \
accel_temp_coeff_mps2_per_C = 0.0, vibration_accel_mps2 = 0.0, vibration_gyro_dps = 0.0}}
[instruments.compass]
plugin = "azimuth1000"
errors = {{deviation_deg = [0.0, 0.0, 0.0, 0.0, 0.0]}}
[instruments.odometer]
plugin = "odometer"
errors = {{scale_sigma = 0.0, slip_sigma_m = 0.0, stretch = 0.0}}
options = {{format = "line", counts_per_m = 100.0}}
"""

# the odometer's scale known to 1e-4: the count is the only distance error left
OPTIONS = "declination_rad = {decl!r}, convergence_rad = {conv!r}, " \
    "odometer_scale_sigma = 1e-4, smooth = false"


def test_a_creeping_run_with_a_perfect_counter_stays_on_its_count(tmp_path):
    """12 legs of 1 m at 0.15 m/s, 3 s stops, due south. With the counter's scale known
    (1e-4 prior), the forward filter's along-track error at each stop is the count's +-5 mm,
    its time tag's and the ZUPT's mm: 2 cm. The mean speeds over 1 s windows this state
    replaced left 0.074 m on this run (measured; docs/estimator.md)."""
    path = simulate(parse_scenario(CREEP, "creep.toml"), tmp_path / "creep.h5", seed=3)
    with h5py.File(path) as f:  # the truth, for the test only; processing never reads it
        tr = f["truth"]
        t, enu, vel = tr["t_s"][()], tr["enu_m"][()], tr["vel_enu_mps"][()]
        decl, conv = float(tr.attrs["declination_rad"]), float(tr.attrs["convergence_rad"])
    spec = tmp_path / "creep.toml"
    spec.write_text(SPEC.format(inputs=INPUTS, options=OPTIONS.format(decl=decl, conv=conv)))
    track = run(spec, path, out_dir=tmp_path / "out", progress=False).fused["ins"].filtered
    north = np.interp(track.t_s, t, enu[:, 1])
    still = np.interp(track.t_s, t, np.hypot(vel[:, 0], vel[:, 1])) < 1e-9
    along = track.enu_m[:, 1] - north  # due south: along-track is north
    stops = still & (track.t_s > 31.0)
    assert stops.sum() > 300  # 12 stops of 3 s at 10 Hz
    assert np.abs(along[stops]).max() < 0.02
    # and the filter knows it: 3 sigma covers the error at every stop
    assert np.all(np.abs(along[stops]) < 3 * np.sqrt(track.cov_enu_m2[stops, 1, 1]))
