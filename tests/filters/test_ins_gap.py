"""The INS across an IMU gap (a 3 s dropout of the inertial stream): the solution coasts over
it and the covariance grows with the vehicle's possible motion inside it, so the error after
the gap stays inside the reported 3-sigma (docs/estimator.md, IMU gaps)."""

from __future__ import annotations

import json
import math

import attrs
import numpy as np
import pytest

from ns1002_core.nav import errorstate as es
from ns1002_core.nav.rotation import euler_from_quat
from ns1002_core.pipeline import step_context
from ns1002_plugins.filters import _ins_models as mdl
from ns1002_plugins.filters._ins_kernel import compiled, new_nav
from ns1002_plugins.filters.ins import Ins
from tests.filters.test_ins import _errors, _run, _session

G = 9.81
CUT_S = (24.0, 27.0)  # on the first 15 m leg, driven at 1 m/s from t = 20 s


def imu_gap_context(folder, cut_s=CUT_S):
    """The test route run once, then the INS's context with the IMU records of ``cut_s``
    removed (a cable pulled): ``(ins options, that context, truth, first IMU time after the
    gap)``. benchmarks/study_ins_gap.py uses it too."""
    session, truth, corr = _session(folder, "route")
    result = _run(folder, session, "base", corr)
    entry = result.spec.filters["ins"]
    ctx = step_context(result.spec, entry, result)
    imu = ctx.inputs["imu"][0]
    t = imu.records["t_s"]
    keep = (t < cut_s[0]) | (t > cut_s[1])
    cut = attrs.evolve(imu, records={k: v[keep] for k, v in imu.records.items()})
    cut_ctx = attrs.evolve(ctx, inputs={**ctx.inputs, "imu": [cut]})
    return entry.options, cut_ctx, truth, float(t[keep][np.searchsorted(t[keep], cut_s[1])])


@pytest.fixture(scope="module")
def gap_run(tmp_path_factory):
    options, cut_ctx, truth, t_after = imu_gap_context(tmp_path_factory.mktemp("ins_gap"))
    return Ins(options).fuse(cut_ctx), truth, t_after, (options, cut_ctx)


def test_the_error_after_an_imu_gap_is_inside_the_grown_covariance(gap_run):
    fused, truth, t_after, _ = gap_run
    track = fused.filtered
    err, d2 = _errors(track, truth)
    i = int(np.searchsorted(track.t_s, t_after))
    sigma = np.sqrt(np.trace(track.cov_enu_m2[:, :2, :2], axis1=1, axis2=2))
    # the 3 s of unknown motion (0.3 m/s^2: 1.56 m per axis, 0.78 m of it left once the
    # odometer pins the velocity) widen the ellipse well beyond the 2-4 cm before the gap
    assert sigma[i] > 3 * sigma[i - 1]
    # ... and the truth lies inside its 3-sigma ellipse (2 dof: d^2 <= 9) over the next 10 s;
    # before the coasting the first epoch after the gap was 0.57 m off at 0.07 m sigma
    after = (track.t_s >= t_after) & (track.t_s <= t_after + 10.0)
    assert np.all(d2[after] <= 9.0)
    _, d2_s = _errors(fused.smoothed, truth)  # the smoother's too (same epochs)
    assert np.all(d2_s[after] <= 9.0)
    assert err[after].max() < 0.3  # coasting at the pre-gap velocity on a straight at 1 m/s
    # no update after the gap is lost to the gate (they were, the track diverging 6 m)
    assert fused.extras["counts_odometer"][0][1] == 0
    facts = json.loads(bytes(fused.extras["facts"][0]).decode())
    assert facts["imu_gaps"]["count"] == 1
    assert facts["imu_gaps"]["coasted_s"] == pytest.approx(3.0, abs=0.02)  # +- one sample


def test_the_numpy_reference_takes_the_gap_as_the_compiled_loop(gap_run):
    """The covariance over the gap in matrix form (errorstate.gap_noise in InsForward._epoch)
    and in the compiled loop's scalar form give the same pass (to round-off, as
    tests/filters/test_ins_loop.py holds the loops without a gap)."""
    fused, _, t_after, (options, ctx) = gap_run
    ref = Ins(options).fuse(ctx, compiled=False)
    np.testing.assert_array_equal(ref.filtered.t_s, fused.filtered.t_s)
    np.testing.assert_allclose(ref.filtered.enu_m, fused.filtered.enu_m, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ref.smoothed.cov_enu_m2, fused.smoothed.cov_enu_m2, rtol=1e-6,
                               atol=1e-14)
    i = int(np.searchsorted(ref.filtered.t_s, t_after))
    assert ref.filtered.cov_enu_m2[i, 0, 0] > 9 * ref.filtered.cov_enu_m2[i - 1, 0, 0]


def test_the_kernel_coasts_over_a_gap():
    """Over an interval longer than gap_s: attitude and velocity held, p += v dt, and the
    coasted time reported; the samples after it are integrated from there."""
    t = np.array([0.0, 0.01, 3.01, 3.02])
    w = np.tile([0.0, 0.0, 0.5], (4, 1))  # a turn the gap hides
    f = np.tile([2.0, 0.0, -G], (4, 1))
    nav = new_nav(np.array([1.0, 0.0, 0.0, 0.0]), t[0])
    nav[4:7] = (1.0, 0.5, 0.0)
    nav[10:13], nav[13:16] = w[0], (2.0, 0.0, 0.0)
    acc = np.zeros(11)
    z = np.zeros(3)
    compiled()(t, w, f, 1, 2, nav, z, z, z, G, 0.1, acc)
    q1, v1, p1 = nav[0:4].copy(), nav[4:7].copy(), nav[7:10].copy()
    compiled()(t, w, f, 2, 3, nav, z, z, z, G, 0.1, acc)
    np.testing.assert_array_equal(nav[0:4], q1)
    np.testing.assert_array_equal(nav[4:7], v1)
    np.testing.assert_allclose(nav[7:10], p1 + v1 * 3.0, atol=1e-12)
    assert acc[9] == pytest.approx(3.0) and acc[0] == pytest.approx(3.0)
    assert np.all(acc[1:7] == 0.0)  # nothing sensed over the coast
    yaw = euler_from_quat(q1)[2]  # 0.005 rad: the first sample's turn
    assert yaw == pytest.approx(0.005)
    fwd = math.cos(yaw) * v1[0] + math.sin(yaw) * v1[1]  # (C_bn v)_x for a yaw only
    assert acc[7] == pytest.approx(fwd * 3.0, rel=1e-12)  # the forward body distance
    compiled()(t, w, f, 3, 4, nav, z, z, z, G, 0.1, acc)
    assert acc[9] == 0.0  # the next sample is integrated again
    # 2 m/s^2 forward for 0.01 s (the 5 mrad turn of the step leaves the magnitude to 3e-6)
    assert np.linalg.norm(nav[4:7] - v1) == pytest.approx(0.02, rel=1e-5)


def test_gap_noise_is_the_white_acceleration_model():
    """The compiled loop's entries (scalar loops) against the matrix form, and both against
    the closed form of a white acceleration of density q = s^2 T integrated over T:
    var v = q T, cov(p, v) = q T^2 / 2, var p = q T^3 / 3 per axis, so that the position
    keeps var p - cov^2 / var v = q T^3 / 12 once the velocity is known."""
    t, sa, st, sy = 3.0, 0.3, math.radians(0.2), math.radians(5.0)
    q = es.gap_noise(t, sa, st, sy)
    cov = np.zeros((es.N_STATES, es.N_STATES))
    mdl.add_gap_noise(cov, t, sa, st, sy)
    np.testing.assert_allclose(cov, q, rtol=1e-12, atol=0)
    assert q[1, 1] == pytest.approx(0.09 * 81 / 3)
    assert q[2, 5] == pytest.approx(0.09 * 27 / 2)
    assert q[3, 3] == pytest.approx(0.09 * 9)
    assert q[8, 8] == pytest.approx((sy * t) ** 2) and q[6, 6] == pytest.approx((st * t) ** 2)
    assert np.count_nonzero(q[9:, :]) == 0  # the sensor states are not the vehicle's motion
    assert q[0, 0] - q[0, 3] ** 2 / q[3, 3] == pytest.approx(0.09 * 81 / 12)
    assert np.all(np.linalg.eigvalsh(q[:6, :6]) > 0)  # p is not tied to v
