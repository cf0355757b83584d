"""The INS filter's block mechanisation equals the shared strapdown mechanisation
(ns1002_core.nav.strapdown) on the same samples, compiled and as plain Python."""

from __future__ import annotations

import numpy as np
import pytest

from ns1002_core.nav.rotation import quat_from_euler, quat_from_rotvec, quat_rotate
from ns1002_core.nav.strapdown import mechanise, start_state
from ns1002_plugins.filters._ins_kernel import compiled, mechanise_block, new_nav

G = 9.81


@pytest.fixture
def samples():
    rng = np.random.default_rng(11)
    n = 400
    t = np.cumsum(rng.uniform(0.006, 0.009, n))  # 134 Hz with jitter
    w = rng.normal(0, 0.3, (n, 3)) + np.array([0.0, 0.0, 0.5])  # turning, rad/s
    f = rng.normal(0, 0.5, (n, 3)) + np.array([0.0, 0.0, -G])
    return t, w, f


@pytest.mark.parametrize("kernel", [mechanise_block, compiled()], ids=["python", "compiled"])
def test_block_mechanisation_equals_the_strapdown_one(samples, kernel):
    t, w, f = samples
    rpy0 = np.array([0.02, -0.01, 1.0])
    s0 = start_state(t[0], rpy0, w[0], f[0], G)
    att, vel, pos, _ = mechanise(s0, t[1:], w[1:], f[1:], G)
    nav = new_nav(quat_from_euler(rpy0), t[0])
    nav[10:13] = w[0]
    a0 = quat_rotate(quat_from_euler(rpy0), f[0])
    a0[2] += G
    nav[13:16] = a0
    acc = np.zeros(11)
    z = np.zeros(3)
    kernel(t, w, f, 1, 200, nav, z, z, z, G, np.inf, acc)  # in two blocks, as the filter stops
    kernel(t, w, f, 200, len(t), nav, z, z, z, G, np.inf, acc)
    # the same equations in a different order of floating-point operations
    np.testing.assert_allclose(nav[7:10], pos[-1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(nav[4:7], vel[-1], rtol=0, atol=1e-10)
    q = att[-1] * np.sign(att[-1][0])
    np.testing.assert_allclose(nav[0:4] * np.sign(nav[0]), q, atol=1e-12)
    assert acc[0] == pytest.approx(t[-1] - t[199])  # the second block's duration


def test_corrections_are_applied_to_the_raw_samples(samples):
    """A gyro bias estimate equal to a constant added rate cancels it exactly."""
    t, w, f = samples
    bias = np.array([0.01, -0.02, 0.03])
    out = []
    for w_in, bg in ((w, np.zeros(3)), (w + bias, bias)):
        nav = new_nav(np.array([1.0, 0, 0, 0]), t[0])
        nav[10:13] = w_in[0] - bg
        acc = np.zeros(11)
        compiled()(t, w_in, f, 1, len(t), nav, bg, np.zeros(3), np.zeros(3), G, np.inf, acc)
        out.append(nav.copy())
    np.testing.assert_allclose(out[0], out[1], atol=1e-12)


# --- found by mutation testing (tools/mutation.py, docs/testing.md) -----------------------

def _turn_at_constant_rate(rate: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The compiled mechanisation at rest in gravity, turning at ``rate`` (rad/s) from the
    identity attitude for ``duration_s`` at 134 Hz: (sample times, final nav state)."""
    t = np.arange(0.0, duration_s + 1e-9, 1 / 134)
    w = np.tile(rate, (len(t), 1))
    f = np.tile([0.0, 0.0, -G], (len(t), 1))
    nav = new_nav(np.array([1.0, 0.0, 0.0, 0.0]), t[0])
    nav[10:13] = rate
    z = np.zeros(3)
    compiled()(t, w, f, 1, len(t), nav, z, z, z, G, np.inf, np.zeros(11))
    return t, nav


def test_a_fast_constant_rotation_is_the_closed_form_quaternion():
    # 20 rad/s about a fixed axis (0.15 rad per 134 Hz step): for a constant rate the mean-
    # rate rotation vector is exact, so after 1 s q = exp(w t / 2), to rounding. The small-
    # angle series of sin(|a|/2)/|a| would err by |a|^4/3840 per step: 1e-5 rad over 134 steps
    rate = np.array([12.0, 0.0, 16.0])  # |w| = 20 rad/s
    t, nav = _turn_at_constant_rate(rate, 1.0)
    want = quat_from_rotvec(rate * (t[-1] - t[0]))
    np.testing.assert_allclose(nav[0:4] * np.sign(nav[0] * want[0]), want, atol=1e-11)


def test_scale_factors_are_applied_per_axis():
    # a gyro reading (1 + s_g) times the rate on each axis, with that s_g estimated,
    # mechanises as the true rate: the axes' factors differ, so a mix-up shows
    t = np.arange(0.0, 2.0, 1 / 134)
    rate = np.array([0.3, -0.2, 0.5])
    sg = np.array([0.01, 0.02, 0.04])
    out = []
    for w_in, sg_est in ((rate, np.zeros(3)), (rate * (1 + sg), sg)):
        w = np.tile(w_in, (len(t), 1))
        f = np.tile([0.0, 0.0, -G], (len(t), 1))
        nav = new_nav(np.array([1.0, 0.0, 0.0, 0.0]), t[0])
        nav[10:13] = rate
        z = np.zeros(3)
        compiled()(t, w, f, 1, len(t), nav, z, z, sg_est, G, np.inf, np.zeros(11))
        out.append(nav.copy())
    np.testing.assert_allclose(out[1], out[0], atol=1e-12)


def test_a_slow_rotation_takes_the_series_and_is_the_closed_form_quaternion():
    # 1e-5 rad/s (7.5e-8 rad per 134 Hz step, below the series branch's 1e-6): the series
    # 1/2 - |a|^2/48 errs by |a|^4/3840, nothing at this size, so q = exp(w t / 2) to rounding
    rate = np.array([6e-6, 0.0, -8e-6])
    t, nav = _turn_at_constant_rate(rate, 2.0)
    want = quat_from_rotvec(rate * (t[-1] - t[0]))
    np.testing.assert_allclose(nav[0:4], want, atol=1e-15)


def test_the_block_integrals_of_rate_and_forward_distance():
    # level, heading north, reversing at a steady 2 m/s (v_n = -2 north) for 1 s while
    # turning about x at 0.01 rad/s: the block's integral of w_b is the rate times 1 s, the
    # signed forward distance -2 m to first order in the 0.01 rad of tilt (cos 0.005 ~ 1 -
    # 1.3e-5: 3e-5 m), the path +2 m, and over level ground f_n integrates to (0, 0, -g)
    t = np.arange(0.0, 1.0 + 1e-9, 0.01)
    rate = np.array([0.01, 0.0, 0.0])
    w = np.tile(rate, (len(t), 1))
    nav = new_nav(np.array([1.0, 0.0, 0.0, 0.0]), t[0])
    nav[4] = -2.0
    nav[10:13] = rate
    acc = np.zeros(11)
    f = np.tile([0.0, 0.0, -G], (len(t), 1))
    z = np.zeros(3)
    compiled()(t, w, f, 1, len(t), nav, z, z, z, G, np.inf, acc)
    assert acc[0] == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(acc[4:7], rate * 1.0, atol=1e-15)
    assert acc[7] == pytest.approx(-2.0, abs=1e-4)
    assert acc[8] == pytest.approx(2.0, abs=1e-4)
    assert acc[3] == pytest.approx(-G, rel=1e-4)


def test_the_forward_distance_of_a_climb_is_along_the_body_axis():
    # (seed 26.) pitched 30 deg nose up, heading north, climbing along the body x axis at a
    # steady 1.5 m/s for 1 s (v_n = 1.5 (cos 30, 0, -sin 30), the force -C_bn g that holds
    # it): the forward body velocity (C_bn v)_x is 1.5 m/s, its down part counted with the
    # tilt's sign, so the signed distance and the path are 1.5 m
    th = np.radians(30.0)
    c_nb = np.array([[np.cos(th), 0.0, np.sin(th)], [0.0, 1.0, 0.0],
                     [-np.sin(th), 0.0, np.cos(th)]])
    t = np.arange(0.0, 1.0 + 1e-9, 0.01)
    f = np.tile(-(c_nb.T @ np.array([0.0, 0.0, G])), (len(t), 1))
    nav = new_nav(quat_from_euler(np.array([0.0, th, 0.0])), t[0])
    nav[4:7] = 1.5 * c_nb[:, 0]
    acc = np.zeros(11)
    z = np.zeros(3)
    compiled()(t, np.zeros((len(t), 3)), f, 1, len(t), nav, z, z, z, G, np.inf, acc)
    np.testing.assert_allclose(nav[4:7], 1.5 * c_nb[:, 0], atol=1e-12)
    assert acc[7] == pytest.approx(1.5, abs=1e-12)
    assert acc[8] == pytest.approx(1.5, abs=1e-12)


def test_the_block_integral_of_the_force_is_per_navigation_axis():
    # (seed 32.) level, heading north, no rotation (C_nb = I exactly), a steady body force
    # (0.3, -0.2, -g) for 1 s: the block's integral of f_n is that force times 1 s on each
    # of north, east and down (what the error model's velocity-attitude coupling reads)
    t = np.arange(0.0, 1.0 + 1e-9, 0.01)
    force = np.array([0.3, -0.2, -G])
    nav = new_nav(np.array([1.0, 0.0, 0.0, 0.0]), t[0])
    acc = np.zeros(11)
    z = np.zeros(3)
    compiled()(t, np.zeros((len(t), 3)), np.tile(force, (len(t), 1)), 1, len(t), nav, z, z, z,
               G, np.inf, acc)
    np.testing.assert_allclose(acc[1:4], force * 1.0, rtol=1e-12)


def test_the_block_integral_of_the_rate_is_per_body_axis():
    # (seed 33.) a constant body rate (0.01, -0.02, 0.03) rad/s for 1 s, at 100 Hz and at
    # 50 Hz: whatever the attitude does, the block's integral of w_b is that rate times
    # 1 s on each axis, independent of the step (what the error model's bias coupling reads)
    rate = np.array([0.01, -0.02, 0.03])
    for step in (0.01, 0.02):
        t = np.arange(0.0, 1.0 + 1e-9, step)
        nav = new_nav(np.array([1.0, 0.0, 0.0, 0.0]), t[0])
        nav[10:13] = rate
        acc = np.zeros(11)
        z = np.zeros(3)
        compiled()(t, np.tile(rate, (len(t), 1)), np.tile([0.0, 0.0, -G], (len(t), 1)), 1,
                   len(t), nav, z, z, z, G, np.inf, acc)
        np.testing.assert_allclose(acc[4:7], rate * 1.0, rtol=1e-12)
