"""Kalman filter (spec 6): consistency, FilterPy agreement, methods 1/2/3, numerical guards."""

from __future__ import annotations

import importlib.util
import math
import os

import numpy as np
import pytest

from ns1002_core.errors import ProcessingError
from ns1002_core.interfaces import Context, PositionSource, Site
from ns1002_core.track import Track
from ns1002_plugins.filters import kalman as kmod
from ns1002_plugins.filters.kalman import (
    Kalman,
    KalmanOptions,
    kalman_forward,
    process_noise,
    stack_observations,
)
from tests.docfigures import assert_states, stated

SW = process_noise(kmod.SIGMA_W_MPS2)
R_IMU = np.diag([0.3**2, 0.4**2])
R_AK = np.array([[0.010, 0.004], [0.004, 0.020]])  # correlated, as DR-AK's (spec 5)
P0 = np.diag([0.01**2, 0.01**2, 0.5**2, 0.5**2])


def simulate(rng, n=200, dt=0.1, every=10):
    """Constant-velocity truth driven by the model's own white acceleration (spec 6), seen
    at every epoch by an IMU-like source and at every 10th by a DR-AK-like one."""
    t = np.arange(n) * dt
    x = np.empty((n, 4))
    x[0] = rng.multivariate_normal([0, 0, 0, 0], P0)
    g = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    w = rng.multivariate_normal([0, 0], SW, n)
    for k in range(1, n):
        x[k] = f @ x[k - 1] + g @ w[k]
    z = np.empty((n, 2, 2))
    z[:, 0] = x[:, :2] + rng.multivariate_normal([0, 0], R_IMU, n)
    z[:, 1] = x[:, :2] + rng.multivariate_normal([0, 0], R_AK, n)
    r = np.empty((n, 2, 2, 2))
    r[:, 0], r[:, 1] = R_IMU, R_AK
    present = np.ones((n, 2), dtype=bool)
    present[:, 1] = np.arange(n) % every == 0
    return t, x, z, r, present


def nees(x_true, x_est, cov):
    e = x_true - x_est
    return np.einsum("ni,ni->n", e, np.linalg.solve(cov, e[..., None])[..., 0])


def test_nees_is_chi_square_consistent():
    from scipy.stats import chi2

    rng = np.random.default_rng(1)
    runs, n = 100, 200
    values = np.empty((runs, n))
    for i in range(runs):
        t, x, z, r, present = simulate(rng, n)
        fp = kalman_forward(t, z, r, present, np.zeros(4), P0, SW)
        values[i] = nees(x, fp.x_filt, fp.cov_filt)
    anees = values.mean(axis=0)
    # per epoch, the average of 100 NEES of a consistent 4-state filter is chi2(400) / 100
    lo, hi = chi2.ppf([0.005, 0.995], 4 * runs) / runs
    assert np.mean((anees > lo) & (anees < hi)) > 0.95  # 99 % expected inside
    # all 20 000 values: mean 4; time correlation leaves ~2000 independent ones (sd ~0.06)
    assert values.mean() == pytest.approx(4.0, abs=0.25)


def information_form(t, z, r, present, x0, p0, sw):
    """The same filter written differently, as an independent reference: the prediction in
    matrix form (F, G Q G^T of spec 6), every epoch's observations fused at once in the
    information form P+^-1 = P-^-1 + sum H^T R^-1 H (Bar-Shalom, Li & Kirubarajan 2001,
    eq. 7.2.4-2), where the plugin's loop updates one 2-vector at a time in Joseph form."""
    n = len(t)
    x, p, t_prev = x0.copy(), p0.copy(), t[0]
    out = [np.empty((n, 4)), np.empty((n, 4, 4)), np.empty((n, 4)), np.empty((n, 4, 4))]
    h = np.eye(2, 4)
    for k in range(n):
        dt = t[k] - t_prev
        t_prev = t[k]
        f = np.eye(4) + dt * np.eye(4, k=2)
        g = np.vstack([dt**2 / 2 * np.eye(2), dt * np.eye(2)])
        x, p = f @ x, f @ p @ f.T + g @ sw @ g.T
        out[0][k], out[1][k] = x, p
        info, y = np.linalg.inv(p), np.linalg.solve(p, x)
        for j in np.flatnonzero(present[k]):
            r_inv = np.linalg.inv(r[k, j])
            info += h.T @ r_inv @ h
            y += h.T @ r_inv @ z[k, j]
        p = np.linalg.inv(info)
        x = p @ y
        out[2][k], out[3][k] = x, p
    return out


@pytest.mark.parametrize("compiled", [True, False], ids=["numba", "python"])
def test_loop_equals_the_information_form(compiled):
    rng = np.random.default_rng(2)
    t, _, z, r, present = simulate(rng, 100)
    want = information_form(t, z, r, present, np.zeros(4), P0, SW)
    if compiled:
        fp = kalman_forward(t, z, r, present, np.zeros(4), P0, SW)
        got = [fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt]
    else:  # the loop's own Python source, which runs where numba is missing
        got = [np.empty((100, 4)), np.empty((100, 4, 4)), np.empty((100, 4)),
               np.empty((100, 4, 4))]
        info = np.zeros(3, dtype=np.int64)
        kmod._forward_loop(t, z, r, present, np.zeros(4), P0.copy(), 0.0, SW, *got, info)
        assert info[1] == 0
    # the two forms differ by rounding only: relative 1e-9 leaves room for the inverses
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-9, atol=1e-12)


def filterpy_run(t, z, r, present, x0, p0):
    """The same problem through FilterPy's KalmanFilter, batch update per epoch."""
    from filterpy.kalman import KalmanFilter, rts_smoother

    n, m = present.shape
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x, kf.P = x0.copy(), p0.copy()
    xs, ps, fs, qs = [], [], [], []
    t_prev = t[0]
    for k in range(n):
        dt = t[k] - t_prev
        t_prev = t[k]
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        g = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
        kf.predict(F=f, Q=g @ SW @ g.T)
        obs = [j for j in range(m) if present[k, j]]
        h = np.zeros((2 * len(obs), 4))
        rr = np.zeros((2 * len(obs), 2 * len(obs)))
        for a, j in enumerate(obs):
            h[2 * a, 0] = h[2 * a + 1, 1] = 1.0
            rr[2 * a:2 * a + 2, 2 * a:2 * a + 2] = r[k, j]
        kf.update(z[k, obs].reshape(-1), R=rr, H=h)
        xs.append(kf.x.copy())
        ps.append(kf.P.copy())
        fs.append(f)
        qs.append(g @ SW @ g.T)
    # FilterPy's rts_smoother takes Fs[k], Qs[k] as the step from k to k+1
    fs, qs = np.array(fs[1:] + fs[:1]), np.array(qs[1:] + qs[:1])
    x_s, p_s, _, _ = rts_smoother(np.array(xs), np.array(ps), fs, qs)
    return np.array(xs), np.array(ps), x_s, p_s


@pytest.mark.skipif(importlib.util.find_spec("filterpy") is None,
                    reason="filterpy not installed (extras `test` or `bench`)")
def test_matches_filterpy_to_rounding():
    from ns1002_plugins.filters.rts import rts_backward

    rng = np.random.default_rng(3)
    t, _, z, r, present = simulate(rng, 300)
    fp = kalman_forward(t, z, r, present, np.zeros(4), P0, SW)
    x_s, p_s = rts_backward(t, fp.x_pred, fp.cov_pred, fp.x_filt, fp.cov_filt)
    xf, pf, xs2, ps2 = filterpy_run(t, z, r, present, np.zeros(4), P0)
    # sequential vs batch update and Cholesky vs inverse differ only by rounding
    np.testing.assert_allclose(fp.x_filt, xf, atol=1e-12)
    np.testing.assert_allclose(fp.cov_filt, pf, atol=1e-12)
    np.testing.assert_allclose(x_s, xs2, atol=1e-10)
    np.testing.assert_allclose(p_s, ps2, atol=1e-10)


def test_nan_observation_names_the_epoch():
    rng = np.random.default_rng(4)
    t, _, z, r, present = simulate(rng, 50)
    z[17, 0, 1] = np.nan
    with pytest.raises(ProcessingError, match=r"epoch 17 \(t = 1\.700 s\).*observation imu"):
        kalman_forward(t, z, r, present, np.zeros(4), P0, SW, names=("imu", "ak"))


def test_nan_where_absent_is_ignored():
    rng = np.random.default_rng(5)
    t, _, z, r, present = simulate(rng, 50)
    z[3, 1] = np.nan  # epoch 3 has no DR-AK observation
    fp = kalman_forward(t, z, r, present, np.zeros(4), P0, SW)
    assert np.all(np.isfinite(fp.x_filt))


def test_negative_covariance_names_the_epoch():
    rng = np.random.default_rng(6)
    t, _, z, r, present = simulate(rng, 50)
    r[20, 0] = -np.eye(2)
    with pytest.raises(ProcessingError, match=r"epoch 20 .*not positive definite"):
        kalman_forward(t, z, r, present, np.zeros(4), P0, SW)


def test_time_going_back_names_the_epoch():
    t = np.array([0.0, 1.0, 0.5])
    z = np.zeros((3, 1, 2))
    r = np.tile(np.eye(2), (3, 1, 1, 1))
    with pytest.raises(ProcessingError, match=r"epoch 2 .*not after"):
        kalman_forward(t, z, r, np.ones((3, 1), bool), np.zeros(4), P0, SW)


def test_bad_shapes_name_the_argument():
    with pytest.raises(ValueError, match="cov_z_m2 must have shape"):
        kalman_forward(np.zeros(3), np.zeros((3, 1, 2)), np.zeros((3, 2, 2)),
                       np.ones((3, 1), bool), np.zeros(4), P0, SW)
    # one coordinate per observation (E only) is no position: named, not read past its end
    with pytest.raises(ValueError, match=r"z_m must have shape \(n=3, m, 2\), got \(3, 1, 1\)"):
        kalman_forward(np.zeros(3), np.zeros((3, 1, 1)), np.zeros((3, 1, 2, 2)),
                       np.ones((3, 1), bool), np.zeros(4), P0, SW)


def test_exact_observation_keeps_covariance_semidefinite():
    # a start point known exactly (zero covariance) zeroes the position variance; that is
    # semi-definite, not an error
    t = np.array([0.0, 0.1])
    z = np.zeros((2, 1, 2))
    r = np.zeros((2, 1, 2, 2))
    fp = kalman_forward(t, z, r, np.ones((2, 1), bool), np.zeros(4), P0, SW)
    assert fp.cov_filt[0, 0, 0] == pytest.approx(0.0, abs=1e-20)



def test_an_indefinite_covariance_with_a_positive_diagonal_is_refused():
    # E and vE correlated beyond 1 (covariance 2 with unit variances): every variance is
    # positive, but the determinant of that 2x2 block is 1 - 4 < 0, so no distribution has
    # this covariance. A diagonal check cannot see it; the elimination must
    p = np.diag([1.0, 1.0, 1.0, 1.0])
    p[0, 2] = p[2, 0] = 2.0
    t = np.array([0.0, 0.1])
    z = np.zeros((2, 1, 2))
    r = np.tile(np.eye(2), (2, 1, 1, 1))
    with pytest.raises(ProcessingError, match=r"epoch 0 .*not positive semi-definite"):
        kalman_forward(t, z, r, np.zeros((2, 1), bool), np.zeros(4), p, SW)
    p[0, 2] = p[2, 0] = 0.9  # a correlation of 0.9 is a covariance: accepted
    fp = kalman_forward(t, z, r, np.zeros((2, 1), bool), np.zeros(4), p, SW)
    assert fp.cov_filt[0, 0, 2] == pytest.approx(0.9)


@pytest.mark.parametrize("bad", ["variance", "state"])
def test_a_negative_variance_or_a_nan_state_is_refused_at_its_epoch(bad):
    # a start covariance with a negative vE variance, or a NaN start state: the diagonal
    # check (before the elimination) names epoch 0, with the covariance's message
    p, x0 = np.diag([1.0, 1.0, 1.0, 1.0]), np.zeros(4)
    if bad == "variance":
        p[2, 2] = -0.25
    else:
        x0[3] = np.nan
    t = np.array([0.0, 0.1])
    with pytest.raises(ProcessingError, match=r"epoch 0 .*not positive semi-definite or not "
                                              r"finite"):
        kalman_forward(t, np.zeros((2, 1, 2)), np.tile(np.eye(2), (2, 1, 1, 1)),
                       np.zeros((2, 1), bool), x0, p, SW)

# --- the plugin and its methods ---------------------------------------------------------------

START = (552000.0, 6320000.0, 10.0)


def track(t, en, var, name, plugin):
    n = len(t)
    enu = np.column_stack([en + np.array(START[:2]), np.full(n, START[2])])
    cov = np.zeros((n, 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = var
    return Track(t, enu, cov, vel_enu_mps=np.zeros((n, 3)), producer=name, plugin=plugin,
                 crs="EPSG:25832")


class FakeProp:
    """Serves a fixed track shifted by the offsets of its resets; records them."""

    def __init__(self, base: Track):
        self.base, self.offset, self.resets, self.served = base, np.zeros(3), [], []
        self.t_s, self.first = float(base.t_s[0]), True

    def advance(self, t_end_s):
        k = (self.base.t_s <= t_end_s) & ((self.base.t_s > self.t_s) | self.first)
        self.first = False
        out = Track(self.base.t_s[k], self.base.enu_m[k] + self.offset,
                    self.base.cov_enu_m2[k], vel_enu_mps=self.base.vel_enu_mps[k],
                    producer=self.base.producer, plugin=self.base.plugin)
        if len(out):
            self.t_s = float(out.t_s[-1])
        self.served.append(out)
        return out

    def reset(self, t_s, enu_m, cov_enu_m2, vel_enu_mps=None):
        k = int(np.searchsorted(self.base.t_s, t_s, side="right")) - 1
        self.offset = np.asarray(enu_m) - self.base.enu_m[k]
        self.resets.append((t_s, np.array(enu_m), np.array(cov_enu_m2), vel_enu_mps))


class FakeSource(PositionSource):
    name = "fake"

    def __init__(self, base: Track, props: list):
        super().__init__()
        self.base, self.props = base, props

    def compute(self, ctx):
        return self.base

    def propagator(self, ctx):
        p = FakeProp(self.base)
        self.props.append(p)
        return p


def scene(rng):
    """1 m/s east; an IMU-like track at 10 Hz drifting north as t^2, a DR-AK-like one at 1 Hz."""
    t_imu = np.round(np.arange(0.0, 20.0001, 0.1), 10)
    t_ak = np.arange(0.0, 21.0)
    truth_imu = np.column_stack([t_imu, np.zeros_like(t_imu)])
    imu = track(t_imu, truth_imu + np.column_stack([0 * t_imu, 0.02 * t_imu**2]),
                0.01 + (0.02 * t_imu**2) ** 2, "imu", "dr_imu")
    ak_en = np.column_stack([t_ak, np.zeros_like(t_ak)]) + rng.normal(0, 0.02, (len(t_ak), 2))
    ak = track(t_ak, ak_en, 0.02**2 * (1 + t_ak), "ak", "dr_ak")
    return imu, ak


def run_method(method, smooth=False, **options):
    imu, ak = scene(np.random.default_rng(7))
    props = {"imu": [], "ak": []}
    sources = {"imu": (FakeSource(imu, props["imu"]), Context()),
               "ak": (FakeSource(ak, props["ak"]), Context())}
    ctx = Context(inputs={"tracks": [imu, ak]}, site=Site(crs="EPSG:25832", start_enu_m=START),
                  sources=sources, name="kf")
    fused = Kalman(KalmanOptions(method=method, smooth=smooth, **options)).fuse(ctx)
    return fused, props, imu, ak


def test_method_1_fuses_the_finished_tracks():
    fused, props, imu, ak = run_method(1, smooth=True)
    assert props == {"imu": [], "ak": []}  # nothing restarted
    f = fused.filtered
    np.testing.assert_array_equal(f.t_s, np.union1d(imu.t_s, ak.t_s))
    assert f.crs == "EPSG:25832" and f.producer == "kf" and f.plugin == "kalman"
    ex = fused.extras
    assert ex["x_filt"][0].shape == (len(f), 4) and ex["cov_pred"][0].shape == (len(f), 4, 4)
    np.testing.assert_allclose(ex["x_filt"][0][:, :2], f.enu_m[:, :2])
    assert ex["anchor_epoch"][0].sum() == len(ak.t_s)
    assert fused.smoothed is not None and "x_smooth" in ex
    # the DR-AK epochs pin the track: end within a few DR-AK sigmas of the truth (20 m east)
    assert np.hypot(*(f.enu_m[-1, :2] - START[:2] - [20.0, 0.0])) < 0.3


def test_method_2_restarts_dr_imu_from_each_filtered_dr_ak_point():
    fused, props, imu, _ = run_method(2)
    assert len(props["imu"]) == 1 and props["ak"] == []
    resets = props["imu"][0].resets
    x_filt, anchor = fused.extras["x_filt"][0], fused.extras["anchor_epoch"][0]
    t = fused.filtered.t_s
    assert [r[0] for r in resets] == list(t[anchor])
    for (t_r, enu, cov, vel), k in zip(resets, np.flatnonzero(anchor), strict=True):
        np.testing.assert_allclose(enu[:2], x_filt[k, :2])
        np.testing.assert_allclose(vel[:2], x_filt[k, 2:])
        assert enu[2] == START[2]
        # by default the source continues from its own covariance (the original's)
        np.testing.assert_allclose(cov, imu.cov_enu_m2[np.searchsorted(imu.t_s, t_r)])
    filtered, props, _, _ = run_method(2, restart_covariance="filtered")
    for (_, _, cov, _), k in zip(props["imu"][0].resets,
                                 np.flatnonzero(filtered.extras["anchor_epoch"][0]), strict=True):
        np.testing.assert_allclose(cov[:2, :2], filtered.extras["cov_filt"][0][k, :2, :2])
    # after a restart the IMU observations continue from the filtered point: the drift seen
    # by the filter is only that since the last DR-AK epoch, so method 2 ends closer
    one, _, _, _ = run_method(1)
    err = lambda f: np.abs(f.filtered.enu_m[:, 1] - START[1])  # noqa: E731 - truth is N = 0
    assert err(fused).max() < err(one).max()


def test_restarted_observations_keep_the_unrestarted_covariance_by_default():
    # a restarted DR-IMU reports a small covariance (growth since the restart only), but its
    # error still holds the drift of its velocity and attitude: the original kept the
    # covariance of the time since the start (spec 6), and so does restart_covariance="track"
    class Shrinking(FakeProp):
        def advance(self, t_end_s):
            out = super().advance(t_end_s)
            if self.resets:
                out = Track(out.t_s, out.enu_m, out.cov_enu_m2 * 1e-4, vel_enu_mps=out.vel_enu_mps,
                            producer=out.producer, plugin=out.plugin)
            return out

    def fused_with(prop_cls, **options):
        imu, ak = scene(np.random.default_rng(11))

        class Source(FakeSource):
            def propagator(self, ctx):
                return prop_cls(self.base)

        ctx = Context(inputs={"tracks": [imu, ak]}, site=Site(start_enu_m=START), name="kf",
                      sources={"imu": (Source(imu, []), Context())})
        return Kalman(KalmanOptions(method=2, **options)).fuse(ctx).extras["cov_filt"][0]

    np.testing.assert_allclose(fused_with(Shrinking), fused_with(FakeProp))
    assert not np.allclose(fused_with(Shrinking, restart_covariance="source"),
                           fused_with(FakeProp))


def test_method_3_restarts_both():
    fused, props, _, ak = run_method(3)
    assert len(props["imu"]) == 1 and len(props["ak"]) == 1
    n_anchor = int(fused.extras["anchor_epoch"][0].sum())
    assert len(props["imu"][0].resets) == len(props["ak"][0].resets) == n_anchor
    # the DR-AK source was restarted from the filtered point: what it served next starts there
    served = [s for s in props["ak"][0].served if len(s)]
    x_filt = fused.extras["x_filt"][0]
    k = np.flatnonzero(fused.extras["anchor_epoch"][0])
    steps = np.diff(ak.enu_m[:, :2], axis=0)
    for i in range(1, len(served)):
        np.testing.assert_allclose(served[i].enu_m[0, :2], x_filt[k[i - 1], :2] + steps[i - 1],
                                   atol=1e-9)


def test_methods_2_and_3_need_a_dr_ak_track():
    imu, _ = scene(np.random.default_rng(8))
    ctx = Context(inputs={"tracks": [imu]}, sources={"imu": (FakeSource(imu, []), Context())})
    with pytest.raises(ProcessingError, match="no input is a dr_ak track"):
        Kalman(KalmanOptions(method=2)).fuse(ctx)


def test_method_2_without_the_source_is_explained():
    imu, ak = scene(np.random.default_rng(9))
    ctx = Context(inputs={"tracks": [imu, ak]}, name="kf")
    with pytest.raises(ProcessingError, match="restarts 'imu', but that source is not"):
        Kalman(KalmanOptions(method=2)).fuse(ctx)


def test_tracks_in_different_grids_are_refused():
    imu, ak = scene(np.random.default_rng(12))
    local = Track(ak.t_s, ak.enu_m, ak.cov_enu_m2, producer="ak", plugin="dr_ak", crs="local")
    with pytest.raises(ProcessingError, match="different grids"):
        Kalman().fuse(Context(inputs={"tracks": [imu, local]}, name="kf"))


def test_stack_observations_union_of_times():
    a = track(np.array([0.0, 1.0, 2.0]), np.zeros((3, 2)), 1.0, "a", "dr_imu")
    b = track(np.array([1.0, 1.5]), np.ones((2, 2)), 2.0, "b", "dr_ak")
    t, z, r, present = stack_observations([a, b], np.array(START[:2]))
    assert t.tolist() == [0.0, 1.0, 1.5, 2.0]
    assert present.tolist() == [[True, False], [True, True], [False, True], [True, False]]
    np.testing.assert_allclose(z[1, 1], [1.0, 1.0])
    assert r[2, 1, 0, 0] == 2.0


def test_nan_in_a_track_names_epoch_and_source():
    imu, ak = scene(np.random.default_rng(10))
    enu = ak.enu_m.copy()
    enu[5, 0] = math.nan
    bad = Track(ak.t_s, enu, ak.cov_enu_m2, producer="ak", plugin="dr_ak", crs=ak.crs)
    ctx = Context(inputs={"tracks": [imu, bad]}, site=Site(start_enu_m=START), name="kf")
    with pytest.raises(ProcessingError, match=r"epoch 50 \(t = 5\.000 s\).*observation ak"):
        Kalman().fuse(ctx)


# --- through the pipeline, on a simulated original run ---------------------------------------

SPEC = """
version = 1
[session]
name = "KloakHoved2"
[site]
crs = "EPSG:25832"
start_e_m = {e}
start_n_m = {n}
start_u_m = {u}
latitude_deg = 57.0
start_heading_deg = {heading}
[instruments.imu]
plugin = "imu400cc"
[instruments.compass]
plugin = "azimuth1000"
[instruments.gps]
plugin = "gps500"
[calibration.imu_cal]
plugin = "imu_static"
inputs = ["imu.inertial"]
[sources.dr_ak]
plugin = "dr_ak"
inputs = ["compass.heading", "gps.grid"]
calibration = ["imu_cal"]
options = {{ deviation_coeffs_rad = {coeffs}, declination_rad = {decl}, convergence_rad = {conv} }}
[sources.dr_ak_plain]
plugin = "dr_ak"
inputs = ["compass.heading", "gps.grid"]
calibration = ["imu_cal"]
options = {{ declination_rad = {decl}, convergence_rad = {conv} }}
[sources.dr_imu]
plugin = "dr_imu"
inputs = ["imu.inertial"]
calibration = ["imu_cal"]
[filters.m1]
plugin = "kalman"
inputs = ["dr_imu", "dr_ak"]
[filters.m2]
plugin = "kalman"
inputs = ["dr_imu", "dr_ak"]
options = {{ method = 2 }}
[filters.m3]
plugin = "kalman"
inputs = ["dr_imu", "dr_ak"]
options = {{ method = 3 }}
[filters.smooth]
plugin = "rts"
inputs = ["m1"]
"""


@pytest.fixture(scope="module")
def kloak_hoved2(tmp_path_factory):
    pytest.importorskip("ns1002_core.sim", reason="the simulator is not available")
    import h5py

    from ns1002_core.pipeline import run
    from ns1002_core.sim import simulate_builtin

    folder = tmp_path_factory.mktemp("kh2")
    session = simulate_builtin("KloakHoved2", 2, folder / "kh2.h5")
    with h5py.File(session) as f:  # the truth is read by the test only, never by processing
        tr = f["truth"]
        truth = (tr["t_s"][()], tr["enu_m"][()])
        start = tr.attrs["start_enu_m"]
        values = dict(e=start[0], n=start[1], u=start[2],
                      heading=math.degrees(tr["att_rpy_rad"][0, 2]) % 360,
                      coeffs=list(map(float, tr["errors/compass/deviation_coeffs_rad"][()])),
                      decl=float(tr.attrs["declination_rad"]),
                      conv=float(tr.attrs["convergence_rad"]))
    spec = folder / "spec.toml"
    spec.write_text(SPEC.format(**values))
    return run(spec, session, out_dir=folder / "out"), truth


def error_m(track, truth):
    t, enu = truth
    ref = np.stack([np.interp(track.t_s, t, enu[:, i]) for i in range(2)], axis=1)
    return np.hypot(*(track.enu_m[:, :2] - ref).T)


def test_pipeline_dr_ak_on_the_100_m_straight(kloak_hoved2):
    result, truth = kloak_hoved2
    # spec 10 / issue 5 validation: < 0.5 m with the deviation correction, > 3 m without
    # (the simulated deviation at east is about 3.5 deg: 2 x 100 m x sin(1.75 deg) = 6.1 m)
    assert error_m(result.tracks["dr_ak"], truth)[-1] < 0.5
    assert error_m(result.tracks["dr_ak_plain"], truth)[-1] > 3.0


def test_pipeline_runs_methods_1_2_3_and_the_smoother(kloak_hoved2):
    result, truth = kloak_hoved2
    for name in ("m1", "m2", "m3"):
        fused = result.fused[name]
        f = fused.filtered
        assert np.all(np.isfinite(f.enu_m)) and np.all(np.isfinite(f.cov_enu_m2))
        anchor = fused.extras["anchor_epoch"][0]
        assert anchor.sum() == len(result.tracks["dr_ak"])
        # filtered points with a DR-AK observation: the original had 0.5-3 m on runs with
        # turns; on the straight the DR-AK track itself is within 0.5 m, so 1.5 m is ample
        assert error_m(f, truth)[anchor].max() < 1.5, name
    smooth = result.fused["smooth"]
    assert smooth.smoothed is not None and len(smooth.smoothed) == len(result.fused["m1"].filtered)
    sig_f = np.trace(result.fused["m1"].filtered.cov_enu_m2, axis1=1, axis2=2)
    sig_s = np.trace(smooth.smoothed.cov_enu_m2, axis1=1, axis2=2)
    assert np.all(sig_s <= sig_f + 1e-12)


def test_doc_figures_of_methods_1_2_3_on_kloak_hoved2(kloak_hoved2):
    # docs/kalman.md states the end errors of this run; read there, so they cannot drift
    result, truth = kloak_hoved2
    *ends, anchored = stated("docs/kalman.md", r"methods 1, 2 and 3 then end (\d+\.\d+), "
                             r"(\d+\.\d+) and (\d+\.\d+) m off, with DR-AK epochs within "
                             r"(\d+\.\d+) m \(seed 2")
    worst = 0.0
    for name, printed in zip(("m1", "m2", "m3"), ends, strict=True):
        fused = result.fused[name]
        err = error_m(fused.filtered, truth)
        assert_states("docs/kalman.md", printed, err[-1], f"the end error of method {name[1]}")
        worst = max(worst, err[fused.extras["anchor_epoch"][0]].max())
    assert_states("docs/kalman.md", anchored, worst, "the worst error at a DR-AK epoch")


def test_method_3_time_grows_linearly_with_the_session():
    # Each restart must cost the same however long the session: interpolating the unrestarted
    # covariance over the whole track at every restart made a 3 h run 7x a 1 h one. Linear
    # time gives a ratio near the length ratio (8); the quadratic form gave 25-30 here. The
    # bound sits between, and best-of-3 in the same process takes out a loaded machine.
    import time

    class SearchProp(FakeProp):  # the fake's own advance must not be the quadratic part
        def advance(self, t_end_s):
            a = 0 if self.first else int(np.searchsorted(self.base.t_s, self.t_s, "right"))
            b = int(np.searchsorted(self.base.t_s, t_end_s, "right"))
            self.first = False
            out = Track(self.base.t_s[a:b], self.base.enu_m[a:b] + self.offset,
                        self.base.cov_enu_m2[a:b], vel_enu_mps=self.base.vel_enu_mps[a:b],
                        producer=self.base.producer, plugin=self.base.plugin)
            if len(out):
                self.t_s = float(out.t_s[-1])
            return out

    class Source(FakeSource):
        def propagator(self, ctx):
            return SearchProp(self.base)

    def seconds(duration_s):
        t_imu, t_ak = np.arange(0.0, duration_s, 0.1), np.arange(0.0, duration_s, 1.0)
        imu = track(t_imu, np.column_stack([t_imu, 0 * t_imu]), 0.01 + 1e-4 * t_imu, "imu",
                    "dr_imu")
        ak = track(t_ak, np.column_stack([t_ak, 0 * t_ak]), 0.02**2, "ak", "dr_ak")
        ctx = Context(inputs={"tracks": [imu, ak]}, site=Site(start_enu_m=START), name="kf",
                      sources={"imu": (Source(imu, []), Context()),
                               "ak": (Source(ak, []), Context())})
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            Kalman(KalmanOptions(method=3)).fuse(ctx)
            best = min(best, time.perf_counter() - t0)
        return best

    seconds(50.0)  # warm (numba loaded)
    short, long = seconds(300.0), seconds(2400.0)
    assert long / short < 16.0, f"method 3: 8x the session took {long / short:.1f}x the time"


def test_live_late_fix_at_an_existing_epoch_equals_batch():
    # DR-AK epochs arrive after the IMU epochs of the same instants (a GPS fix is decoded
    # late). A late fix at an existing epoch's time must be merged into that epoch, not
    # start a second one: the live state then equals the batch pass over the same inputs.
    from ns1002_plugins.filters.kalman import KalmanLive

    imu, ak = scene(np.random.default_rng(9))
    site = Site(crs="EPSG:25832", start_enu_m=START)
    plugin = Kalman(KalmanOptions())
    live = KalmanLive(plugin, Context(inputs={"tracks": ["imu", "ak"]}, site=site, name="kf"),
                      history_s=100.0)
    from ns1002_plugins.filters.kalman import _slice as cut
    live.update("imu", cut(imu, -1, 5.0))
    for t_fix in range(5):  # each fix late, at the time of an IMU epoch already filtered
        live.update("ak", cut(ak, t_fix - 0.5, t_fix + 0.5))
    t, x, p = live.state()
    batch = plugin.fuse(Context(inputs={"tracks": [cut(imu, -1, 5.0), cut(ak, -1, 4.5)]},
                                site=site, name="kf"))
    np.testing.assert_array_equal(t, batch.filtered.t_s)  # 51 epochs, none doubled
    np.testing.assert_allclose(x, batch.extras["x_filt"][0], atol=1e-9)
    np.testing.assert_allclose(p, batch.extras["cov_filt"][0], atol=1e-12)


def test_live_drops_what_is_older_than_its_history_and_counts_it(caplog):
    # 3 s of history kept at t = 10 s: fixes at 2..6 s lie before the oldest kept state and
    # cannot be filtered any more (counted as late, logged); those at 7..9 s are. The result
    # is the same as never receiving the old ones
    from ns1002_plugins.filters.kalman import KalmanLive
    from ns1002_plugins.filters.kalman import _slice as cut

    imu, ak = scene(np.random.default_rng(10))
    site = Site(crs="EPSG:25832", start_enu_m=START)
    states = []
    for first_fix in (1.5, 6.5):
        live = KalmanLive(Kalman(KalmanOptions()),
                          Context(inputs={"tracks": ["imu", "ak"]}, site=site, name="kf"),
                          history_s=3.0)
        live.update("imu", cut(imu, -1, 10.0))
        with caplog.at_level("WARNING"):
            live.update("ak", cut(ak, first_fix, 9.5))
        states.append((live.late, live.state()))
    (late, (t, x, p)), (late_fresh, (t2, x2, p2)) = states
    assert (late, late_fresh) == (5, 0)
    assert "5 observations of ak older than the 3 s history dropped" in caplog.text
    np.testing.assert_array_equal(t, t2)
    np.testing.assert_allclose(x, x2, atol=1e-12)
    np.testing.assert_allclose(p, p2, atol=1e-15)


def test_the_log_counts_the_restarts(caplog):
    # method 1 restarts nothing (its log says 0, although its last epoch is a DR-AK one);
    # method 2 restarts at each of the 21 DR-AK epochs (0..20 s)
    for method, restarts in ((1, 0), (2, 21)):
        caplog.clear()
        with caplog.at_level("INFO", logger="ns1002_plugins.filters.kalman"):
            run_method(method)
        assert f"method {method}, 201 epochs, {restarts} restarts" in caplog.text


def test_a_full_acceleration_covariance_is_taken_as_given():
    """Sigma_w as a full (2, 2) covariance (E and N accelerations correlated) enters the
    prediction as it is: over dt with no observation, P = F P0 F' + G Sigma_w G' with the
    white-acceleration G of spec 6 written out here; a (3, 3) is refused."""
    sw = np.array([[0.25, 0.12], [0.12, 0.36]])
    q = process_noise(sw)
    dt = 0.5
    out = kalman_forward(np.array([0.0, dt]), np.zeros((2, 1, 2)), np.tile(np.eye(2), (2, 1, 1, 1)),
                         np.zeros((2, 1), bool), np.zeros(4), P0, q)
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    g = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
    # the cross term E-vN = dt^3/2 * 0.12: only the off-diagonal of Sigma_w makes it
    ref = f @ P0 @ f.T + g @ sw @ g.T
    # arithmetic only: a few roundings of O(1e-2) numbers
    np.testing.assert_allclose(out.cov_pred[1], ref, rtol=1e-12, atol=1e-15)
    assert out.cov_pred[1][0, 3] == pytest.approx(dt**3 / 2 * 0.12, rel=1e-12)
    with pytest.raises(ValueError, match="shape"):
        process_noise(np.eye(3))


# --- sample 5's open survivor (tools/mutation.py, docs/testing.md) ------------------------

def test_a_restart_before_the_sources_first_epoch_keeps_that_epochs_height():
    # DR-AK from 0 s, the restarted DR-IMU only from 1 s (10 Hz), its height rising 1 cm per
    # epoch: the restart at DR-AK's 0 s epoch has no DR-IMU epoch up to it, so U, its
    # variance and vU are those of DR-IMU's first epoch (at 1 s), not of its second
    t_imu = np.round(np.arange(1.0, 10.0001, 0.1), 10)
    imu = track(t_imu, np.column_stack([t_imu, 0 * t_imu]), 0.01, "imu", "dr_imu")
    imu.enu_m[:, 2] += 0.01 * np.arange(len(t_imu))
    imu.cov_enu_m2[:, 2, 2] = 0.04 + 0.001 * np.arange(len(t_imu))
    imu.vel_enu_mps[:, 2] = 0.1 * np.arange(len(t_imu))
    t_ak = np.arange(0.0, 11.0)
    ak = track(t_ak, np.column_stack([t_ak, 0 * t_ak]), 0.02**2, "ak", "dr_ak")
    props = {"imu": []}
    ctx = Context(inputs={"tracks": [imu, ak]}, site=Site(crs="EPSG:25832", start_enu_m=START),
                  sources={"imu": (FakeSource(imu, props["imu"]), Context())}, name="kf")
    Kalman(KalmanOptions(method=2, reset_velocity=True)).fuse(ctx)
    t_r, enu, cov, vel = props["imu"][0].resets[0]
    assert t_r == 0.0
    assert enu[2] == START[2] and cov[2, 2] == 0.04 and vel[2] == 0.0


# --- sample 7's survivors (seed 27; tools/mutation.py, docs/testing.md) --------------------

def test_the_warm_up_runs_the_loop_on_one_epoch_before_a_live_recording(monkeypatch):
    # the live navigator calls warm_up before recording (ns1002_core/live/livenav.py): one
    # epoch at t = 0 with state 0, P0 = I and one observation (0, 0) with R = I. At the
    # first epoch nothing is predicted (dt = 0), so the update alone, worked out by hand:
    # K = P H' (H P H' + R)^-1 = [I/2; 0], P = (I - K H) P = diag(1/2, 1/2, 1, 1), x = 0.
    # A shape error there would stop the recording before its first packet.
    runs = []

    def recorded(*args, **kwargs):
        runs.append(kalman_forward(*args, **kwargs))
        return runs[-1]

    monkeypatch.setattr(kmod, "kalman_forward", recorded)
    Kalman.warm_up()
    (fwd,) = runs
    np.testing.assert_array_equal(fwd.x_filt, np.zeros((1, 4)))
    np.testing.assert_array_equal(fwd.cov_filt[0], np.diag([0.5, 0.5, 1.0, 1.0]))
    if not os.environ.get("NS1002_NO_NUMBA"):
        # and the compiled loop has its signature now (loaded from numba's cache or
        # compiled): the first live epoch does not pay for it
        assert kmod.jit(kmod._forward_loop).signatures


# --- sample 12's survivors (seed 32; tools/mutation.py, docs/testing.md) -------------------

def test_a_start_covariance_symmetric_to_round_off_is_predicted_exactly_symmetric():
    # a P0 made by matrix products is symmetric only to round-off: here p03 and p30 differ
    # in their last bit. The prediction symmetrises every pair, so what it stores (and the
    # smoother factors) is exactly symmetric, and equal to the mean of F P0 F' + G Sw G' and
    # its transpose (spec 6; G of the white-acceleration model written out)
    p0 = P0.copy()
    p0[0, 3] = p0[3, 0] = 1e-3
    p0[1, 3] = p0[3, 1] = -2e-3
    p0[2, 3] = p0[3, 2] = 4e-3
    p0[3, 0] = np.nextafter(p0[3, 0], 1.0)
    p0[3, 1] = np.nextafter(p0[3, 1], 0.0)
    p0[3, 2] = np.nextafter(p0[3, 2], 1.0)
    sw, dt = np.diag([0.25, 0.36]), 0.5
    out = kalman_forward(np.array([dt]), np.zeros((1, 1, 2)), np.tile(np.eye(2), (1, 1, 1, 1)),
                         np.zeros((1, 1), bool), np.zeros(4), p0, sw, t0_s=0.0)
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    g = np.array([[dt**2 / 2, 0], [0, dt**2 / 2], [dt, 0], [0, dt]])
    ref = f @ p0 @ f.T + g @ sw @ g.T
    c = out.cov_pred[0]
    np.testing.assert_array_equal(c, c.T)
    np.testing.assert_allclose(c, (ref + ref.T) / 2, rtol=1e-14, atol=1e-18)


def test_a_restarted_source_serving_more_epochs_than_its_track_had_is_fused_whole():
    # method 2 sizes its store from the finished tracks (201 DR-IMU + 21 DR-AK epochs); a
    # restarted DR-IMU that serves at 20 Hz (401 epochs) overflows it, and the store grows.
    # Every served epoch is fused, in order, and the first window (up to the first DR-AK
    # epoch at 0 s, then up to 1 s) is kalman_forward's over those epochs alone
    imu, ak = scene(np.random.default_rng(12))
    t_dense = np.round(np.arange(0.0, 20.0001, 0.05), 10)
    dense = track(t_dense, np.column_stack([t_dense, 0.02 * t_dense**2]),
                  0.01 + (0.02 * t_dense**2) ** 2, "imu", "dr_imu")

    class Dense(FakeSource):
        def propagator(self, ctx):
            return FakeProp(dense)

    ctx = Context(inputs={"tracks": [imu, ak]}, site=Site(crs="EPSG:25832", start_enu_m=START),
                  sources={"imu": (Dense(imu, []), Context())}, name="kf")
    o = KalmanOptions(method=2)
    fused = Kalman(o).fuse(ctx)
    np.testing.assert_array_equal(fused.filtered.t_s, t_dense)  # the DR-AK times among them
    assert len(t_dense) > len(imu.t_s) + len(ak.t_s) + 1
    # the window up to the first restart: the DR-IMU epoch and the DR-AK one at t = 0 s
    z = np.stack([dense.enu_m[:1, :2], ak.enu_m[:1, :2]], axis=1) - np.array(START[:2])
    r = np.stack([dense.cov_enu_m2[:1, :2, :2], ak.cov_enu_m2[:1, :2, :2]], axis=1)
    r = r + o.obs_sigma_floor_m**2 * np.eye(2)
    p0 = np.diag([o.initial_sigma_m**2] * 2 + [o.initial_sigma_mps**2] * 2)
    first = kalman_forward(t_dense[:1], z, r, np.ones((1, 2), bool), np.zeros(4), p0,
                           process_noise(o.sigma_w_mps2), 0.0)
    origin = np.array([*START[:2], 0.0, 0.0])  # the extras are in grid E/N, as the track
    np.testing.assert_allclose(fused.extras["x_filt"][0][:1] - origin, first.x_filt, atol=1e-9)
    np.testing.assert_allclose(fused.extras["cov_filt"][0][:1], first.cov_filt, atol=1e-15)


def test_a_late_fix_at_the_last_trimmed_epoch_continues_from_that_epochs_state():
    # live, 3 s of history at t = 10 s: the epochs up to 6.9 s are trimmed and the state
    # after 6.9 s is kept as the start of the rest. A fix stamped 6.9 s arriving now is not
    # older than that state: it is applied to it (dt = 0) and the pass re-run from there.
    # Sequential updates of independent observations at one epoch equal the joint update,
    # so the state from 7 s on is the batch pass's over the same inputs
    from ns1002_plugins.filters.kalman import KalmanLive
    from ns1002_plugins.filters.kalman import _slice as cut

    imu, _ = scene(np.random.default_rng(13))
    site = Site(crs="EPSG:25832", start_enu_m=START)
    plugin = Kalman(KalmanOptions())
    live = KalmanLive(plugin, Context(inputs={"tracks": ["imu", "ak"]}, site=site, name="kf"),
                      history_s=3.0)
    live.update("imu", cut(imu, -1, 10.0))
    t69 = imu.t_s[69]
    assert t69 == 6.9 and live.state()[0][0] == 7.0  # 6.9 s is trimmed, 7.0 s is kept
    fix = track(np.array([t69]), np.array([[t69 + 0.05, 0.03]]), 0.02**2, "ak", "dr_ak")
    live.update("ak", fix)
    assert live.late == 0
    t, x, p = live.state()
    batch = plugin.fuse(Context(inputs={"tracks": [cut(imu, -1, 10.0), fix]}, site=site,
                                name="kf"))
    k = np.searchsorted(batch.filtered.t_s, t)
    np.testing.assert_array_equal(batch.filtered.t_s[k], t)
    np.testing.assert_allclose(x, batch.extras["x_filt"][0][k], atol=1e-9)
    np.testing.assert_allclose(p, batch.extras["cov_filt"][0][k], rtol=1e-9, atol=1e-15)


# --- sample 13's survivors (seed 33) ---------------------------------------------------------

def test_a_small_covariance_that_is_clearly_indefinite_is_refused():
    # the definiteness check is relative to the covariance's own scale (its largest
    # variance, 1e-6 m^2 here): the E/N block [[1, 1 + 1e-6], [1 + 1e-6, 1]] 1e-6 has the
    # eigenvalue -1e-12 m^2, a millionth of the scale, far past the 1e-9 round-off allowance.
    # No time passes (t0 = t_s[0]) and nothing is observed, so the pass stores it as given
    p0 = np.eye(4) * 1e-6
    p0[0, 1] = p0[1, 0] = 1e-6 * (1 + 1e-6)
    with pytest.raises(ProcessingError, match="not positive semi-definite"):
        kalman_forward(np.array([0.0]), np.zeros((1, 1, 2)), np.tile(np.eye(2), (1, 1, 1, 1)),
                       np.zeros((1, 1), bool), np.zeros(4), p0, SW, t0_s=0.0)
    # and one a thousand times less indefinite than the allowance passes
    p0[0, 1] = p0[1, 0] = 1e-6 * (1 + 1e-12)
    kalman_forward(np.array([0.0]), np.zeros((1, 1, 2)), np.tile(np.eye(2), (1, 1, 1, 1)),
                   np.zeros((1, 1), bool), np.zeros(4), p0, SW, t0_s=0.0)


def test_the_live_tracks_velocity_and_its_covariance_are_batchs():
    # one DR-IMU track in one call: the live form emits every epoch once, filtered with
    # what batch had at that epoch, so its track is batch's, velocities (about 1 m/s east
    # and 0.04 t m/s north, scene()) and their covariance included
    from ns1002_plugins.filters.kalman import KalmanLive

    imu, _ = scene(np.random.default_rng(14))
    site = Site(crs="EPSG:25832", start_enu_m=START)
    plugin = Kalman(KalmanOptions())
    live = KalmanLive(plugin, Context(inputs={"tracks": ["imu"]}, site=site, name="kf"),
                      history_s=100.0)
    got = live.update("imu", imu)
    want = plugin.fuse(Context(inputs={"tracks": [imu]}, site=site, name="kf")).filtered
    np.testing.assert_array_equal(got.t_s, want.t_s)
    assert np.ptp(want.vel_enu_mps[:, 1]) > 0.1  # north and east velocities differ
    np.testing.assert_allclose(got.vel_enu_mps, want.vel_enu_mps, atol=1e-12)
    np.testing.assert_allclose(got.cov_vel_m2ps2, want.cov_vel_m2ps2, rtol=1e-12, atol=1e-15)
