"""The error-state models: every Jacobian against a finite difference of its own measurement
function, the closed-loop feedback, the update's gate, and the RTS pass on a case with a
closed-form answer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ns1002_core.nav import errorstate as es
from ns1002_core.nav.rotation import euler_from_quat, quat_from_euler, quat_rotate


def _dcm(q):
    return np.stack([quat_rotate(q, e) for e in np.eye(3)], axis=1)


@pytest.fixture
def truth():
    rng = np.random.default_rng(3)
    q = quat_from_euler(np.array([0.05, -0.08, 2.0]))
    return q, rng.normal(size=3) * 0.7, rng.normal(size=3) * 10.0


def _estimate(q, v, p, dx):
    """The estimate whose error is ``dx``: the inverse of :func:`correct` (feedback of dx
    onto the estimate gives the truth back)."""
    psi = dx[es.PSI]
    angle = np.linalg.norm(psi)
    axis = psi / angle if angle else psi
    dq = np.concatenate([[math.cos(angle / 2)], axis * math.sin(angle / 2)])
    from ns1002_core.nav.rotation import quat_mul

    return quat_mul(dq, q), v + dx[es.V], p + dx[es.P]


def test_correct_inverts_an_injected_error(truth):
    q, v, p = truth
    dx = np.zeros(es.N_STATES)
    dx[es.P], dx[es.V], dx[es.PSI] = [0.3, -0.2, 0.1], [0.01, 0.02, -0.03], [1e-3, -2e-3, 3e-3]
    qe, ve, pe = _estimate(q, v, p, dx)
    # the estimate's attitude is the truth rotated by psi in NED: C_est = (I + [psi x]) C
    c_err = _dcm(qe) @ _dcm(q).T - np.eye(3)
    np.testing.assert_allclose(c_err, es.skew(dx[es.PSI]), atol=1e-5)  # O(psi^2) = 1e-5
    q2, v2, p2 = es.correct(qe, ve, pe, dx)
    np.testing.assert_allclose(q2 * np.sign(q2[0]), q * np.sign(q[0]), atol=1e-12)
    np.testing.assert_allclose(v2, v, atol=1e-12)
    np.testing.assert_allclose(p2, p, atol=1e-12)


CASES = {
    "nhc": lambda q, v, p: es.non_holonomic(_dcm(q), v, 0.01)[0],
    "position_fix": lambda q, v, p: es.position_fix(p, _dcm(q), np.array([0.4, -0.2, 0.9]),
                                                    np.zeros(3), np.ones(3))[0],
    "levelling": lambda q, v, p: es.levelling(_dcm(q), np.zeros(3), 9.81, 0.01)[0],
    "inclinometer": lambda q, v, p: es.inclinometer(euler_from_quat(q), 0.0, 0.0, 1e-4)[0],
    "compass": lambda q, v, p: es.compass_heading(euler_from_quat(q), 0.0, 1.0, 0.0, 0.01)[0],
    "odometer": lambda q, v, p: es.odometer_speed(_dcm(q), v, float((_dcm(q).T @ v)[0]), 0.0,
                                                  0.0, 0.01)[0],
    "attitude": lambda q, v, p: es.attitude_fix(euler_from_quat(q), np.zeros(3),
                                                np.full(3, 0.01))[0],
    "body_velocity": lambda q, v, p: es.body_velocity(_dcm(q), v, np.zeros(3), 0.0, 0.05)[0],
}
JACOBIANS = {
    "nhc": lambda q, v, p: es.non_holonomic(_dcm(q), v, 0.01)[1],
    "position_fix": lambda q, v, p: es.position_fix(p, _dcm(q), np.array([0.4, -0.2, 0.9]),
                                                    np.zeros(3), np.ones(3))[1],
    "levelling": lambda q, v, p: es.levelling(_dcm(q), np.zeros(3), 9.81, 0.01)[1],
    "inclinometer": lambda q, v, p: es.inclinometer(euler_from_quat(q), 0.0, 0.0, 1e-4)[1],
    "compass": lambda q, v, p: es.compass_heading(euler_from_quat(q), 0.0, 1.0, 0.0, 0.01)[1],
    "odometer": lambda q, v, p: es.odometer_speed(_dcm(q), v, float((_dcm(q).T @ v)[0]), 0.0,
                                                  0.0, 0.01)[1],
    "attitude": lambda q, v, p: es.attitude_fix(euler_from_quat(q), np.zeros(3),
                                                np.full(3, 0.01))[1],
    "body_velocity": lambda q, v, p: es.body_velocity(_dcm(q), v, np.zeros(3), 0.0, 0.05)[1],
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_jacobian_matches_a_finite_difference(truth, name):
    """dz(estimate) - dz(truth) = H dx to first order, for each position, velocity and
    attitude error direction (central differences of 1e-6: truncation ~1e-12)."""
    q, v, p = truth
    h = JACOBIANS[name](q, v, p)
    eps = 1e-6
    for j in range(9):  # p, v, psi: the navigation states every model may touch
        dx = np.zeros(es.N_STATES)
        dx[j] = eps
        plus = CASES[name](*_estimate(q, v, p, dx))
        minus = CASES[name](*_estimate(q, v, p, -dx))
        np.testing.assert_allclose((plus - minus) / (2 * eps), h[:, j], atol=1e-6,
                                   err_msg=f"{name}: column {j}")


def test_body_velocity_scale_column_and_wrapped_attitude():
    """The twist's forward row reads (1 + k) times the body speed: its k column is the
    speed; an AHRS yaw across +-pi gives the short way round."""
    c = np.eye(3)
    v = np.array([2.0, 0.1, -0.05])
    dz, h, r = es.body_velocity(c, v, np.array([1.9, 0.0, 0.0]), 0.01, 0.05)
    np.testing.assert_allclose(dz, [1.01 * 2.0 - 1.9, 0.1, -0.05], atol=1e-12)
    assert h[0, es.K_ODO] == pytest.approx(2.0)
    np.testing.assert_allclose(r, np.eye(3) * 0.05 ** 2)
    dz, _, _ = es.attitude_fix(np.array([0.0, 0.0, math.pi - 0.01]),
                               np.array([0.0, 0.0, -math.pi + 0.01]), np.ones(3))
    assert dz[2] == pytest.approx(-0.02)


def test_compass_deviation_columns_are_the_series_basis():
    """A deviation-coefficient error dc shifts the corrected bearing by basis(h) dc, so the
    predicted-minus-measured residual moves by -basis(h) dc."""
    h = es.compass_heading(np.array([0.0, 0.0, 1.0]), 1.0, 0.7, 0.0, 0.01)[1]
    np.testing.assert_allclose(h[0, es.DC], -es.deviation_basis(0.7))


def test_update_gate_rejects_an_outlier_and_counts_its_nis():
    """A 1 m/s velocity at "standstill" is far outside its 0.1 m/s + 0.01 m/s spread."""
    cov = np.eye(es.N_STATES) * 0.01
    dz, h, r = es.zero_velocity(np.array([1.0, 0.0, 0.0]), 0.01)  # 1 m/s at "standstill"
    dx, cov2, nis = es.update(cov, dz, h, r, gate=16.27)  # chi2(3) 0.999
    assert dx is None and cov2 is cov
    assert nis == pytest.approx(1.0 / (0.01 + 1e-4), rel=1e-9)  # dz^2 / (P + R)
    dx, cov3, nis = es.update(cov, dz * 0.01, h, r, gate=16.27)
    # the scalar gain P / (P + R) = 0.01 / 0.0101 on each velocity axis
    assert dx[es.V][0] == pytest.approx(0.01 * 0.01 / 0.0101)
    assert cov3[3, 3] == pytest.approx(0.01 * 1e-4 / 0.0101)


def test_rts_matches_the_brownian_bridge():
    """A scalar random walk (q per step) fixed at both ends (variances s0, sn): the smoothed
    variance at step k is the combination of the two one-sided ones,
    1 / (1 / (s0 + q k) + 1 / (sn + q (n - k)))."""
    n, q, s0, sn = 50, 0.02, 0.01, 0.04
    phi = np.ones((n, 1, 1))
    pm, pp, dx = np.empty((n, 1, 1)), np.empty((n, 1, 1)), np.zeros((n, 1))
    p = s0
    for k in range(n):
        if k:
            p = p + q
        pm[k] = p
        if k == n - 1:
            p = p * sn / (p + sn)
        pp[k] = p
    _, cov = es.rts_error_state(phi, pm, pp, dx)
    k = np.arange(n)
    expect = 1 / (1 / (s0 + q * k) + 1 / (sn + q * (n - 1 - k)))
    np.testing.assert_allclose(cov[:, 0, 0], expect, rtol=1e-9)


def test_rts_carries_an_end_correction_back():
    """The filter applies dx at the last epoch; with no process noise the whole route moves
    by the same amount (a constant error seen once)."""
    n = 5
    phi = np.ones((n, 1, 1))
    pm = np.ones((n, 1, 1))
    pp = np.ones((n, 1, 1))
    pp[-1] = 0.5
    dx = np.zeros((n, 1))
    dx[-1] = 0.3
    d, _ = es.rts_error_state(phi, pm, pp, dx)
    np.testing.assert_allclose(d[:-1, 0], 0.3)  # each earlier epoch still had that error
    assert d[-1, 0] == 0.0


def test_rts_bad_shapes_name_the_arguments():
    with pytest.raises(ValueError, match="dx_applied"):
        es.rts_error_state(np.ones((3, 2, 2)), np.ones((3, 2, 2)), np.ones((3, 2, 2)),
                           np.ones((3, 3)))


# --- hand values for what mutation testing found unchecked (docs/testing.md) --------------

def test_bias_states_decay_as_first_order_gauss_markov():
    # Phi_bb = exp(-dt / tau) (Groves eq. 14.72 with a Gauss-Markov bias): 10 ms of a 100 s
    # time constant keeps 0.9999 of the bias, 300 s of a 100 s one e^-3
    phi = es.transition(np.eye(3), np.zeros(3), np.zeros(3), 0.01, 300.0, 100.0)
    np.testing.assert_allclose(np.diag(phi[es.BA, es.BA]), math.exp(-1e-4), rtol=1e-15)
    np.testing.assert_allclose(np.diag(phi[es.BG, es.BG]), math.exp(-0.01 / 300), rtol=1e-15)
    phi = es.transition(np.eye(3), np.zeros(3), np.zeros(3), 300.0, 300.0, 100.0)
    np.testing.assert_allclose(np.diag(phi[es.BA, es.BA]), math.exp(-3.0), rtol=1e-15)


def test_velocity_fix_and_zero_rate_noise_are_sigma_squared():
    dz, h, r = es.velocity_fix(np.array([1.0, 2.0, 3.0]), np.array([0.5, 2.0, 2.0]), 0.2)
    np.testing.assert_allclose(dz, [0.5, 0.0, 1.0], atol=1e-15)
    np.testing.assert_array_equal(h[:, es.V], np.eye(3))
    assert np.count_nonzero(h) == 3
    np.testing.assert_allclose(r, 0.04 * np.eye(3), rtol=1e-15)
    dz, h, r = es.zero_rate(np.array([0.011, 0.0, 0.0]), np.array([0.01, 0.0, 0.0]), 0.1)
    np.testing.assert_allclose(dz, [-0.001, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(r, 0.01 * np.eye(3), rtol=1e-15)


def test_compass_innovation_wraps_across_south():
    # yaw 179 deg against a bearing of -179 deg: 2 deg apart, not 358
    dz, _, r = es.compass_heading(np.array([0.0, 0.0, math.radians(179.0)]),
                                  math.radians(-179.0), 0.0, 0.0, 0.01)
    assert dz[0] == pytest.approx(math.radians(-2.0), abs=1e-12)
    assert r[0, 0] == pytest.approx(1e-4, rel=1e-12)


def test_heading_prior_innovation_wraps_across_north():
    # yaw 1 deg against a typed-in 359 deg: 2 deg apart, not -358
    dz, _, r = es.heading_prior(np.array([0.0, 0.0, math.radians(1.0)]), math.radians(359.0),
                                0.1)
    assert dz[0] == pytest.approx(math.radians(2.0), abs=1e-12)
    assert r[0, 0] == pytest.approx(0.01, rel=1e-12)
    # and 100 deg off stays 100 deg (a half-turn period would fold it to -80)
    dz, _, _ = es.heading_prior(np.array([0.0, 0.0, math.radians(100.0)]), 0.0, 0.1)
    assert dz[0] == pytest.approx(math.radians(100.0), abs=1e-12)


# --- sample 6's survivors (seed 26; tools/mutation.py, docs/testing.md) --------------------

def test_the_gap_noise_is_the_white_acceleration_model_written_out():
    # T = 2 s, sigma_a = 0.5 m/s^2: q = sigma_a^2 T = 0.5, so Q_pp = q T^3 / 3 = 4/3, Q_pv =
    # q T^2 / 2 = 1, Q_vv = q T = 1 per axis (Bar-Shalom 6.2.2); the attitude's random
    # constant rates of 0.01 and 0.02 rad/s: (0.01 x 2)^2 = 4e-4 (tilt), 1.6e-3 (yaw)
    q = es.gap_noise(2.0, 0.5, 0.01, 0.02)
    want = np.zeros((es.N_STATES, es.N_STATES))
    want[es.P, es.P] = np.eye(3) * 4 / 3
    want[es.P, es.V] = want[es.V, es.P] = np.eye(3)
    want[es.V, es.V] = np.eye(3)
    want[es.PSI, es.PSI] = np.diag([4e-4, 4e-4, 1.6e-3])
    np.testing.assert_allclose(q, want, rtol=1e-12, atol=1e-18)


def test_the_gap_distance_noise_follows_the_position_along_the_forward_axis():
    # T = 2 s, sigma_a = 0.5 m/s^2, forward axis (0.6, 0.8, 0): var s = 0.25 x 16 / 3 = 4/3,
    # cov(s, p) = (0.6, 0.8, 0) x 4/3, cov(s, v) = (0.6, 0.8, 0) x 0.25 x 8 / 2
    u = np.array([0.6, 0.8, 0.0])
    q = es.gap_distance_noise(2.0, 0.5, u)
    want = np.zeros((es.N_STATES, es.N_STATES))
    want[es.S_DIST, es.S_DIST] = 4 / 3
    want[es.S_DIST, es.P] = want[es.P, es.S_DIST] = u * 4 / 3
    want[es.S_DIST, es.V] = want[es.V, es.S_DIST] = u * 1.0
    np.testing.assert_allclose(q, want, rtol=1e-12, atol=1e-18)


# --- sample 13's survivors (seed 33) ---------------------------------------------------------

def test_an_ahrs_fix_takes_each_angles_variance():
    # sigma (0.01, 0.02, 0.03) rad per angle: R = diag(1e-4, 4e-4, 9e-4) rad^2
    _, _, r = es.attitude_fix(np.zeros(3), np.zeros(3), np.array([0.01, 0.02, 0.03]))
    np.testing.assert_allclose(r, np.diag([1e-4, 4e-4, 9e-4]), rtol=1e-12, atol=0)


@pytest.mark.parametrize("wrong", ["cov_prior", "cov_post", "dx_applied"])
def test_the_error_state_smoother_refuses_any_one_input_of_the_wrong_shape(wrong):
    n, m = 5, es.N_STATES
    args = {"phi": np.tile(np.eye(m), (n, 1, 1)), "cov_prior": np.tile(np.eye(m), (n, 1, 1)),
            "cov_post": np.tile(np.eye(m), (n, 1, 1)), "dx_applied": np.zeros((n, m))}
    args[wrong] = args[wrong][:-1]  # one epoch short
    with pytest.raises(ValueError, match="must share the shape"):
        es.rts_error_state(**args)
