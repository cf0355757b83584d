"""RTS smoother (spec 6) over a stored forward pass: smaller errors and covariances, the plugin."""

from __future__ import annotations

import numpy as np
import pytest

from ns1002_core.errors import ProcessingError
from ns1002_core.interfaces import Context, Site
from ns1002_core.track import Track
from ns1002_plugins.filters.kalman import Kalman, KalmanOptions, kalman_forward, process_noise
from ns1002_plugins.filters.rts import Rts, _rts_loop, rts_backward

SW = process_noise((0.469, 0.596))
P0 = np.diag([0.01**2, 0.01**2, 0.5**2, 0.5**2])
R = np.diag([0.2**2, 0.3**2])


def simulate(rng, n=300, dt=0.1):
    t = np.arange(n) * dt
    x = np.empty((n, 4))
    x[0] = rng.multivariate_normal(np.zeros(4), P0)
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    g = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
    w = rng.multivariate_normal([0, 0], SW, n)
    for k in range(1, n):
        x[k] = f @ x[k - 1] + g @ w[k]
    z = (x[:, :2] + rng.multivariate_normal([0, 0], R, n))[:, None]
    return t, x, z, np.tile(R, (n, 1, 1, 1)), np.ones((n, 1), dtype=bool)


def forward(rng, n=300):
    t, x, z, r, present = simulate(rng, n)
    return t, x, kalman_forward(t, z, r, present, np.zeros(4), P0, SW)


def test_smoother_reduces_error_and_covariance():
    rng = np.random.default_rng(1)
    err_f, err_s, nees = [], [], []
    for _ in range(40):
        t, x, fp = forward(rng)
        x_s, p_s = rts_backward(t, fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt)
        # P_k|n <= P_k|k: the smoother only adds information (spec 6 formula, A (.) A^T with
        # P_k+1|n - P_k+1|k negative semi-definite)
        tr_f = np.trace(fp.cov_filt[:, :2, :2], axis1=1, axis2=2)
        tr_s = np.trace(p_s[:, :2, :2], axis1=1, axis2=2)
        assert np.all(tr_s <= tr_f + 1e-15)
        np.testing.assert_allclose(x_s[-1], fp.x_filt[-1])  # the last epoch is unchanged
        err_f.append(np.sum((fp.x_filt[:, :2] - x[:, :2]) ** 2, axis=1))
        err_s.append(np.sum((x_s[:, :2] - x[:, :2]) ** 2, axis=1))
        e = x_s - x
        nees.append(np.einsum("ni,ni->n", e, np.linalg.solve(p_s, e[..., None])[..., 0]))
    rms_f, rms_s = np.sqrt(np.mean(err_f)), np.sqrt(np.mean(err_s))
    # with 10 Hz observations of 0.2-0.3 m and this process noise the smoother roughly
    # halves the position variance away from the ends; ask for 15 % less RMS error
    assert rms_s < 0.85 * rms_f
    assert np.mean(nees) == pytest.approx(4.0, abs=0.3)  # consistent as well (12 000 values)


def matrix_rts(t, fp):
    """The smoothed states written differently, as an independent reference: the
    Rauch-Tung-Striebel recursion in its textbook matrix form with the gain from the
    stored prediction (Rauch, Tung & Striebel, AIAA J. 3(8), 1965; Simon, *Optimal State
    Estimation*, 2006, eq. 9.48), recomputing F from the epoch times, where the plugin's loop
    works in place on scalars."""
    n = len(t)
    x_s, p_s = fp.x_filt.copy(), fp.cov_filt.copy()
    for k in range(n - 2, -1, -1):
        f = np.eye(4) + (t[k + 1] - t[k]) * np.eye(4, k=2)
        a = fp.cov_filt[k] @ f.T @ np.linalg.inv(fp.cov_pred[k + 1])
        x_s[k] = fp.x_filt[k] + a @ (x_s[k + 1] - fp.x_pred[k + 1])
        p_s[k] = fp.cov_filt[k] + a @ (p_s[k + 1] - fp.cov_pred[k + 1]) @ a.T
    return x_s, p_s


@pytest.mark.parametrize("compiled", [True, False], ids=["numba", "python"])
def test_loop_equals_the_matrix_form(compiled):
    t, _, fp = forward(np.random.default_rng(2), 80)
    want_x, want_p = matrix_rts(t, fp)
    if compiled:
        x_s, p_s = rts_backward(t, fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt)
    else:  # the loop's own Python source, which runs where numba is missing
        x_s, p_s, info = np.empty((80, 4)), np.empty((80, 4, 4)), np.zeros(1, dtype=np.int64)
        _rts_loop(t, fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt, x_s, p_s, info)
        assert info[0] == -1
    np.testing.assert_allclose(x_s, want_x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(p_s, want_p, rtol=1e-9, atol=1e-12)


def test_in_place_over_the_filtered_pass_equals_the_separate_output():
    t, _, fp = forward(np.random.default_rng(3), 80)
    want_x, want_p = rts_backward(t, fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt)
    x, p = fp.x_filt.copy(), fp.cov_filt.copy()
    got_x, got_p = rts_backward(t, fp.x_pred, fp.cov_pred, x, p, out=(x, p))
    assert got_x is x and got_p is p
    np.testing.assert_array_equal(got_x, want_x)
    np.testing.assert_array_equal(got_p, want_p)
    assert np.max(np.abs(want_x - fp.x_filt)) > 1e-3  # smoothing moved the states


def test_out_of_the_wrong_shape_or_layout_is_refused():
    t, _, fp = forward(np.random.default_rng(4), 10)
    with pytest.raises(ValueError, match=r"out\[1\] must be a C-contiguous float64"):
        rts_backward(t, fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt,
                     out=(np.empty((10, 4)), np.empty((10, 4, 4)).transpose(0, 2, 1)))
    with pytest.raises(ValueError, match=r"out\[0\] .* shape \(10, 4\), got float64 \(9, 4\)"):
        rts_backward(t, fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt,
                     out=(np.empty((9, 4)), np.empty((10, 4, 4))))


def test_indefinite_prediction_names_the_epoch():
    t, _, fp = forward(np.random.default_rng(3), 30)
    cov_pred = fp.cov_pred.copy()
    cov_pred[12] = -np.eye(4)
    with pytest.raises(ProcessingError, match=r"epoch 12 \(t = 1\.200 s\)"):
        rts_backward(t, fp.x_pred, cov_pred, fp.x_filt, fp.cov_filt)



def test_a_nan_at_the_first_epoch_is_named_too():
    # epoch 0 is a failing epoch like any other (the loop reports it as 0, not as "none")
    t, _, fp = forward(np.random.default_rng(3), 30)
    x_filt = fp.x_filt.copy()
    x_filt[0, 1] = np.nan
    with pytest.raises(ProcessingError, match=r"epoch 0 \(t = 0\.000 s\)"):
        rts_backward(t, fp.x_pred, fp.cov_pred, x_filt, fp.cov_filt)

def test_bad_shapes_name_the_argument():
    t, _, fp = forward(np.random.default_rng(4), 10)
    with pytest.raises(ValueError, match="cov_filt must have shape"):
        rts_backward(t, fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt[:, :2])


def test_a_pass_with_more_epochs_or_states_than_t_s_is_refused():
    # larger shapes too: one more stored epoch than t_s, or a 5-state covariance, would be
    # silently misaligned (the loop reads n epochs of 4 states), so both are refused
    t, _, fp = forward(np.random.default_rng(4), 10)
    x_more = np.vstack([fp.x_pred, fp.x_pred[-1:]])
    with pytest.raises(ValueError, match=r"x_pred must have shape \(10, 4\), got \(11, 4\)"):
        rts_backward(t, x_more, fp.cov_pred, fp.x_filt, fp.cov_filt)
    cov5 = np.zeros((10, 5, 5))
    cov5[:, :4, :4] = fp.cov_pred
    with pytest.raises(ValueError, match="cov_pred must have shape"):
        rts_backward(t, fp.x_pred, cov5, fp.x_filt, fp.cov_filt)


def kalman_result(rng):
    t, _, z, _, _ = simulate(rng, 100)
    n = len(t)
    enu = np.column_stack([z[:, 0], np.zeros(n)])
    cov = np.zeros((n, 3, 3))
    cov[:, :2, :2] = R
    tr = Track(t, enu, cov, producer="imu", plugin="dr_imu")
    ctx = Context(inputs={"tracks": [tr]}, site=Site(), name="kf")
    return Kalman().fuse(ctx)


def test_plugin_smooths_a_kalman_filters_stored_pass():
    fused = kalman_result(np.random.default_rng(5))
    ctx = Context(inputs={"forward": [fused.filtered]}, fused={"kf": fused}, name="smooth")
    out = Rts().fuse(ctx)
    ex = fused.extras
    x_s, p_s = rts_backward(fused.filtered.t_s, ex["x_pred"][0], ex["cov_pred"][0],
                            ex["x_filt"][0], ex["cov_filt"][0])
    np.testing.assert_allclose(out.smoothed.enu_m[:, :2], x_s[:, :2])
    np.testing.assert_allclose(out.smoothed.cov_enu_m2[:, :2, :2], p_s[:, :2, :2])
    np.testing.assert_allclose(out.smoothed.vel_enu_mps[:, :2], x_s[:, 2:])
    assert out.filtered is fused.filtered and out.smoothed.producer == "smooth"
    assert out.extras["x_smooth"][0].shape == (100, 4)


def test_plugin_explains_a_wrong_input():
    fused = kalman_result(np.random.default_rng(6))
    other = Track(np.zeros(1), np.zeros((1, 3)), np.zeros((1, 3, 3)), producer="dr")
    ctx = Context(inputs={"forward": [other]}, fused={"kf": fused}, name="smooth")
    # named by the step's own name (seed 30), the input's and the ones to choose from
    with pytest.raises(ProcessingError, match=r"^smooth: input 'dr' is not a kalman .* "
                                              r"give one of: kf"):
        Rts().fuse(ctx)


def test_kalman_smooth_option_equals_the_rts_plugin():
    rng = np.random.default_rng(7)
    t, _, z, _, _ = simulate(rng, 60)
    cov = np.zeros((60, 3, 3))
    cov[:, :2, :2] = R
    tr = Track(t, np.column_stack([z[:, 0], np.zeros(60)]), cov, producer="imu")
    fused = Kalman(KalmanOptions(smooth=True)).fuse(Context(inputs={"tracks": [tr]}, name="kf"))
    out = Rts().fuse(Context(inputs={"forward": [fused.filtered]}, fused={"kf": fused}))
    np.testing.assert_allclose(fused.smoothed.enu_m, out.smoothed.enu_m)


def test_an_empty_pass_smooths_to_empty_arrays():
    # (seed 26: the n == 0 guard.) no epochs: nothing to smooth, the shapes (0, 4), (0, 4, 4)
    from ns1002_plugins.filters.rts import rts_backward

    x_s, cov_s = rts_backward(np.zeros(0), np.zeros((0, 4)), np.zeros((0, 4, 4)),
                              np.zeros((0, 4)), np.zeros((0, 4, 4)))
    assert x_s.shape == (0, 4) and cov_s.shape == (0, 4, 4)


# --- sample 13's survivors (seed 33) ---------------------------------------------------------

def test_a_singular_prediction_names_the_epoch():
    # a predicted covariance of exactly zero (no uncertainty at all) has no inverse: the
    # smoother's gain P+ Phi' (P-)^-1 does not exist there, and it says where
    t, _, fp = forward(np.random.default_rng(3), 30)
    cov_pred = fp.cov_pred.copy()
    cov_pred[12] = 0.0
    with pytest.raises(ProcessingError, match=r"epoch 12 \(t = 1\.200 s\).*not positive "
                                              r"definite"):
        rts_backward(t, fp.x_pred, cov_pred, fp.x_filt, fp.cov_filt)


def test_the_smoothers_extras_carry_their_units():
    fused = kalman_result(np.random.default_rng(7))
    out = Rts().fuse(Context(inputs={"forward": [fused.filtered]}, fused={"kf": fused},
                             name="smooth"))
    assert out.extras["x_smooth"][1] == "m, m, m/s, m/s (E, N grid; vE, vN)"
    assert out.extras["cov_smooth"][1] == "products of m, m, m/s, m/s (4x4)"
