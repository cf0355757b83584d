"""The compiled exact mechanisation against the vectorised one (two implementations)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ns1002_core.nav.strapdown import mechanise, start_state

G = 9.815


def _motion(n: int, rng: np.random.Generator):
    t = np.cumsum(rng.uniform(0.007, 0.008, n))  # 134 Hz with jitter
    w = rng.normal(0.0, 0.3, (n, 3)) + np.array([0.0, 0.0, 0.2])  # turning, rad/s
    f = rng.normal(0.0, 0.5, (n, 3)) + np.array([0.0, 0.0, -G])
    return t, w, f


@pytest.mark.parametrize("chunks", [1, 7])
def test_compiled_exact_mechanisation_equals_the_vectorised_scan(chunks):
    rng = np.random.default_rng(4)
    t, w, f = _motion(20_001, rng)
    s0 = start_state(t[0], np.array([0.01, -0.02, 1.0]), w[0], f[0], G)
    # a trailing batch axis of one takes the vectorised (blocked-scan) path
    sb = start_state(t[:1], np.array([[0.01, -0.02, 1.0]]), w[:1], f[:1], G)
    ref = mechanise(sb, t[1:, None], w[1:, None], f[1:, None], G)
    parts, s = [], s0
    for idx in np.array_split(np.arange(1, len(t)), chunks):
        att, vel, pos, s = mechanise(s, t[idx], w[idx], f[idx], G)
        parts.append((att, vel, pos))
    att, vel, pos = (np.concatenate(p) for p in zip(*parts, strict=True))
    # 150 s of a noisy turning trajectory (positions reach ~17 km as the noise integrates):
    # the same equations in another order differ by rounding (measured 1e-14 in the
    # quaternion, 5e-10 m in position: 3e-14 relative); a wrong term would leave metres
    assert np.max(np.abs(att - ref[0][:, 0])) < 1e-12
    assert np.max(np.abs(vel - ref[1][:, 0])) < 1e-9
    assert np.max(np.abs(pos - ref[2][:, 0])) < 1e-8
    assert np.max(np.abs(pos)) > 1.0  # it moved: the comparison is not of zeros
    assert s.t_s == t[-1] and math.isclose(float(np.sum(s.att ** 2)), 1.0, rel_tol=1e-12)
    assert np.allclose(s.pos_ned_m, pos[-1], rtol=0, atol=0)


def test_compiled_euler_angles_equal_the_numpy_form():
    from ns1002_core.nav.rotation import euler_from_quat

    q = np.random.default_rng(5).normal(size=(5000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    fast = euler_from_quat(q)  # >= 4096 quaternions: the compiled loop
    slow = np.concatenate([euler_from_quat(q[i:i + 1000]) for i in range(0, 5000, 1000)])
    # the same libm functions on the same products: equal to a few ulps
    assert np.max(np.abs(fast - slow)) < 1e-13
    assert np.ptp(fast[:, 2]) > 6.0  # every yaw: the comparison spans the whole circle


@pytest.mark.parametrize("batch", [False, True], ids=["compiled-loop", "blocked-scan"])
def test_a_slow_constant_rotation_is_the_closed_form_quaternion(batch):
    # 1e-5 rad/s about z at 134 Hz: 7.5e-8 rad per step, below the 1e-6 rad where the exact
    # update takes the series of sin(a/2)/a; after 60 s yaw = 6e-4 rad and the quaternion is
    # (cos(yaw/2), 0, 0, sin(yaw/2)) (Groves eq. 2.37 composed). Rounding over 8,000 steps
    # leaves ~1e-13; a wrong series term errs the increment by its share (1/48 -> 2 %)
    rate = 1e-5
    t = np.arange(0.0, 60.0, 1 / 134.0)
    w = np.tile([0.0, 0.0, rate], (len(t), 1))
    f = np.tile([0.0, 0.0, -G], (len(t), 1))
    if batch:
        s0 = start_state(t[:1], np.zeros((1, 3)), w[:1], f[:1], G)
        att = mechanise(s0, t[1:, None], w[1:, None], f[1:, None], G)[0][:, 0]
    else:
        s0 = start_state(t[0], np.zeros(3), w[0], f[0], G)
        att = mechanise(s0, t[1:], w[1:], f[1:], G)[0]
    yaw = rate * (t[1:] - t[0])
    np.testing.assert_allclose(att[:, 3], np.sin(yaw / 2), rtol=0, atol=1e-13)
    np.testing.assert_allclose(att[:, 0], np.cos(yaw / 2), rtol=0, atol=1e-13)
    assert att[-1, 3] > 2.9e-4  # it turned: sin(3e-4)


def test_the_first_order_start_attitude_is_the_zyx_dcm_of_its_angles():
    # (seed 26.) roll 0.1, pitch -0.2, yaw 0.3 rad: C_nb = Rz(yaw) Ry(pitch) Rx(roll),
    # written out here
    r, p, y = 0.1, -0.2, 0.3
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    s = start_state(0.0, np.array([r, p, y]), np.zeros(3), np.array([0.0, 0.0, -9.81]), 9.81,
                    first_order=True)
    np.testing.assert_allclose(s.att, rz @ ry @ rx, atol=1e-15)


@pytest.mark.parametrize("batch", [False, True], ids=["first-order", "blocked-scan"])
def test_a_constant_acceleration_in_two_calls_is_the_closed_form(batch):
    # (seed 30.) level, not turning, 0.5 m/s^2 forward (north) at 100 Hz for 10 s, the
    # samples passed in two calls (the second starts from the first's state): v = a t and
    # x = a t^2 / 2, which the trapezoids integrate exactly (to round-off, 1e-12 m on 25 m).
    # The first-order update, or the exact one over a trailing batch axis of one
    a = 0.5
    t = np.arange(1001) * 0.01
    w, f = np.zeros((1001, 3)), np.tile([a, 0.0, -G], (1001, 1))
    ax = (slice(None), None) if batch else (slice(None),)
    s = (start_state(t[:1], np.zeros((1, 3)), w[:1], f[:1], G) if batch else
         start_state(t[0], np.zeros(3), w[0], f[0], G, first_order=True))
    parts = []
    for c in (slice(1, 400), slice(400, None)):
        _, _, pos, s = mechanise(s, t[c][ax], w[c][ax], f[c][ax], G, first_order=not batch)
        parts.append(pos[:, 0] if batch else pos)
    pos = np.concatenate(parts)
    np.testing.assert_allclose(pos[:, 0], a * t[1:] ** 2 / 2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pos[:, 1:], 0.0, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 10, 63])
def test_a_short_batched_rotation_of_under_64_samples_is_the_closed_form_quaternion(n):
    # (seed 32.) the blocked scan's short form: fewer than 64 samples over a trailing batch
    # axis (two trajectories, 0.5 and -1.0 rad/s about z at 100 Hz): each step turns rate x
    # 0.01 s (the mean of two equal rates), so q_k = (cos(yaw/2), 0, 0, sin(yaw/2)) with yaw =
    # rate (t_k - t_0) (Groves eq. 2.37 composed); round-off over at most 63 steps ~1e-15
    rates = np.array([0.5, -1.0])
    t = np.arange(n + 1) * 0.01
    w = np.zeros((n + 1, 2, 3))
    w[..., 2] = rates
    f = np.tile([0.0, 0.0, -G], (n + 1, 2, 1))
    s0 = start_state(t[:1].repeat(2), np.zeros((2, 3)), w[0], f[0], G)
    tb = np.repeat(t[1:, None], 2, axis=1)
    att = mechanise(s0, tb, w[1:], f[1:], G)[0]
    yaw = (t[1:, None] - t[0]) * rates
    np.testing.assert_allclose(att[..., 0], np.cos(yaw / 2), rtol=0, atol=1e-14)
    np.testing.assert_allclose(att[..., 3], np.sin(yaw / 2), rtol=0, atol=1e-14)
    np.testing.assert_allclose(att[..., 1:3], 0.0, atol=1e-15)
