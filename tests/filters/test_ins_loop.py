"""The compiled INS loop (plugins/filters/_ins_loop.py, _ins_models.py) against independent
references: every model against the matrix forms of ns1002_core.nav.errorstate (themselves
checked against finite differences in tests/nav), hand-derived closed forms (a constant-velocity
line, repeated ZUPTs, a stationary IMU), and the whole forward pass and smoother against the
numpy methods of InsForward on a simulated session with every aiding type."""

from __future__ import annotations

import json
import math

import attrs
import h5py
import numpy as np
import pytest

from ns1002_core.nav import errorstate as es
from ns1002_core.nav.rotation import euler_from_quat, quat_from_euler
from ns1002_core.pipeline import run, step_context
from ns1002_core.sim import simulate_builtin
from ns1002_core.spec import load_spec
from ns1002_plugins.filters import _ins_models as mdl
from ns1002_plugins.filters.ins import Ins, InsForward, InsLive, smooth, smooth_compiled

G = 9.81
RNG = np.random.default_rng(5)


def _attitude():
    rpy = np.array([0.05, -0.08, 2.3])
    q = quat_from_euler(rpy)
    c = np.empty((3, 3))
    mdl.c_nb_of(q, c)
    return rpy, q, c


def _filled(fn, *args):
    dz, h, r = np.zeros(3), np.full((3, es.N_STATES), np.nan), np.zeros(3)
    m = fn(*args, dz, h, r)
    return dz[:m], h[:m], np.diag(r[:m])


def test_attitude_helpers_equal_the_rotation_module():
    rpy, q, c = _attitude()
    out = np.empty(3)
    mdl.rpy_of(q, out)
    np.testing.assert_allclose(out, euler_from_quat(q), atol=1e-15)
    # C_nb maps body to NED: its first column is the body's forward axis
    assert c[:, 0] == pytest.approx([math.cos(rpy[2]) * math.cos(rpy[1]),
                                     math.sin(rpy[2]) * math.cos(rpy[1]), -math.sin(rpy[1])])


def test_every_measurement_model_equals_its_matrix_form():
    rpy, _, c = _attitude()
    v = np.array([0.7, -0.4, 0.05])
    cases = [
        (mdl.zero_velocity, (v, 0.01), es.zero_velocity(v, 0.01)),
        (mdl.zero_rate, (np.array([1e-3, -2e-3, 3e-4]), np.array([1e-4, 0, 2e-4]), 1e-4),
         es.zero_rate(np.array([1e-3, -2e-3, 3e-4]), np.array([1e-4, 0, 2e-4]), 1e-4)),
        (mdl.levelling, (c, np.array([0.3, -0.2, -9.7]), G, 1e-3),
         es.levelling(c, np.array([0.3, -0.2, -9.7]), G, 1e-3)),
        (mdl.non_holonomic, (c, v, 0.02), es.non_holonomic(c, v, 0.02)),
        (mdl.odometer_speed, (c, v, 0.8, 0.78, 0.004, 0.01),
         es.odometer_speed(c, v, 0.8, 0.78, 0.004, 0.01)),
        (mdl.compass_heading, (rpy, 2.1, 2.05, 0.01, 0.02),
         es.compass_heading(rpy, 2.1, 2.05, 0.01, 0.02)),
        (mdl.heading_prior, (rpy, -3.0, 0.1), es.heading_prior(rpy, -3.0, 0.1)),
        (mdl.inclinometer, (rpy, 0.04, -0.07, 1e-4), es.inclinometer(rpy, 0.04, -0.07, 1e-4)),
    ]
    lever, fix, pos = np.array([0.3, -0.1, 0.5]), np.array([4.0, 2.0, -0.3]), np.array([4.1, 1.9,
                                                                                        -0.2])
    for sigma in (np.array([0.02, 0.02, 0.04]), np.array([0.02, 0.02, np.inf])):
        cases.append((mdl.position_fix, (pos, c, lever, fix, sigma),
                      es.position_fix(pos, c, lever, fix, sigma)))
    for fn, args, (dz, h, r) in cases:
        got = _filled(fn, *args)
        # the same equations in another order of floating-point operations
        np.testing.assert_allclose(got[0], dz, rtol=0, atol=1e-14, err_msg=fn.__name__)
        np.testing.assert_allclose(got[1], h, rtol=0, atol=1e-14, err_msg=fn.__name__)
        np.testing.assert_allclose(got[2], r, rtol=1e-15, atol=0, err_msg=fn.__name__)


def _covariance(n=es.N_STATES):
    a = RNG.normal(size=(n, n)) * 0.1
    return a @ a.T + np.eye(n) * 1e-3


def test_propagation_equals_the_matrix_form():
    c = _attitude()[2]
    f_n, w_b, dt = np.array([0.4, -0.3, -9.8]), np.array([0.01, -0.02, 0.3]), 0.1
    p0 = _covariance()
    phi = np.empty((es.N_STATES, es.N_STATES))
    mdl.transition(phi, c, f_n, w_b, dt, 300.0)
    np.testing.assert_allclose(phi, es.transition(c, f_n, w_b, dt, 300.0, 300.0), atol=1e-16)
    cov, work = p0.copy(), np.empty_like(p0)
    idx = np.empty(es.N_STATES ** 2, np.int64)
    mdl.propagate(cov, phi, work, idx, idx.copy(), np.empty(es.N_STATES ** 2))
    mdl.add_process_noise(cov, c, dt, 6e-4, 2e-3, 5e-5, 5e-4, 300.0)
    ref = phi @ p0 @ phi.T + es.process_noise(c, dt, 6e-4, 2e-3, 5e-5, 300.0, 5e-4, 300.0)
    np.testing.assert_allclose(cov, ref, rtol=1e-12, atol=1e-17)


def test_update_equals_the_matrix_form_and_gates():
    c = _attitude()[2]
    p0 = _covariance()
    dz, h, r = es.non_holonomic(c, np.array([0.7, -0.4, 0.05]), 0.05)
    ref_dx, ref_cov, ref_nis = es.update(p0, dz, h, r, 1e6)
    cov, dx, pht = p0.copy(), np.zeros(es.N_STATES), np.empty((es.N_STATES, 3))
    nis = mdl.update(cov, np.r_[dz, 0], np.vstack([h, np.zeros((1, es.N_STATES))]),
                     np.r_[np.diag(r), 0], 2, 1e6, dx, pht)
    assert nis == pytest.approx(ref_nis, rel=1e-12)
    np.testing.assert_allclose(dx, ref_dx, rtol=1e-10, atol=1e-16)
    np.testing.assert_allclose(cov, ref_cov, rtol=1e-10, atol=1e-16)
    # beyond the gate: rejected, the covariance untouched
    cov = p0.copy()
    nis = mdl.update(cov, np.r_[dz, 0], np.vstack([h, np.zeros((1, es.N_STATES))]),
                     np.r_[np.diag(r), 0], 2, 0.5 * ref_nis, dx, pht)
    assert nis > 0.5 * ref_nis
    np.testing.assert_array_equal(cov, p0)


def test_constant_velocity_line_has_the_closed_form_covariance():
    """Level, not rotating, moving at constant velocity, only velocity uncertainty and VRW:
    Phi^n = [[I, n dt I], [0, I]] exactly, so after n steps
    P_pp = (n dt)^2 P_vv(0) + q dt^2 sum_{m<n} m^2 = (n dt)^2 P_vv(0) + q dt^2 (n-1) n (2n-1)/6
    with q = VRW^2 dt added to P_vv each step (derived by hand; errorstate.transition)."""
    c = np.eye(3)
    f_n = np.array([0.0, 0.0, -G])  # at constant velocity the accelerometers read -g
    dt, n, vrw, p_vv = 0.1, 300, 2e-3, 0.01 ** 2
    cov = np.zeros((es.N_STATES, es.N_STATES))
    cov[es.V, es.V] = np.eye(3) * p_vv
    phi, work = np.empty_like(cov), np.empty_like(cov)
    idx, vals = np.empty(es.N_STATES ** 2, np.int64), np.empty(es.N_STATES ** 2)
    for _ in range(n):
        mdl.transition(phi, c, f_n, np.zeros(3), dt, 300.0)
        mdl.propagate(cov, phi, work, idx, idx.copy(), vals)
        mdl.add_process_noise(cov, c, dt, 0.0, vrw, 0.0, 0.0, 300.0)
    q = vrw ** 2 * dt
    expected = (n * dt) ** 2 * p_vv + q * dt ** 2 * (n - 1) * n * (2 * n - 1) / 6
    np.testing.assert_allclose(np.diag(cov[es.P, es.P]), expected, rtol=1e-12)
    assert np.all(cov[es.PSI, es.PSI] == 0.0)  # no attitude noise, no tilt coupling


def test_repeated_zupts_add_information():
    """k ZUPTs of sigma s on velocity variance P0 alone: 1/P = 1/P0 + k/s^2 (information
    adds; Bar-Shalom eq. 5.2.3-15 in information form)."""
    p0, s, k = 0.1 ** 2, 0.01, 25
    cov = np.zeros((es.N_STATES, es.N_STATES))
    cov[es.V, es.V] = np.eye(3) * p0
    dz, h, r = np.zeros(3), np.zeros((3, es.N_STATES)), np.zeros(3)
    dx, pht = np.zeros(es.N_STATES), np.empty((es.N_STATES, 3))
    for _ in range(k):
        m = mdl.zero_velocity(np.zeros(3), s, dz, h, r)
        mdl.update(cov, dz, h, r, m, 100.0, dx, pht)
    np.testing.assert_allclose(np.diag(cov[es.V, es.V]), 1 / (1 / p0 + k / s ** 2), rtol=1e-12)


def test_smoother_equals_the_matrix_form():
    """A random closed-loop pass (positive definite covariances, consistent P- = Phi P+ Phi^T
    + Q) through the compiled backward pass and errorstate.rts_error_state."""
    n, ns = 12, es.N_STATES
    _, q0, c = _attitude()
    phi, pm, pp = np.zeros((n, ns, ns)), np.zeros((n, ns, ns)), np.zeros((n, ns, ns))
    p = _covariance()
    phi[0], pm[0], pp[0] = np.eye(ns), p, p
    for k in range(1, n):
        f_n = RNG.normal(0, 1, 3) + np.array([0, 0, -G])
        phi[k] = es.transition(c, f_n, RNG.normal(0, .1, 3), 0.1, 300.0, 300.0)
        pm[k] = phi[k] @ pp[k - 1] @ phi[k].T + _covariance() * 1e-2
        dz, h, r = es.zero_velocity(RNG.normal(0, 0.01, 3), 0.01)
        pp[k] = es.update(pm[k], dz, h, r, 1e9)[1]
    arr = {"t": np.arange(n) * 0.1, "q": np.tile(q0, (n, 1)), "v": RNG.normal(0, 1, (n, 3)),
           "p": RNG.normal(0, 5, (n, 3)), "phi": phi, "pm": pm, "pp": pp,
           "dx": RNG.normal(0, 1e-3, (n, ns))}
    ref, got = smooth(arr), smooth_compiled(arr)
    for key in ("q", "v", "p", "cov"):
        np.testing.assert_allclose(got[key], ref[key], rtol=1e-9, atol=1e-13, err_msg=key)
    assert not np.shares_memory(got["cov"], arr["pp"])  # not in place unless asked


# --- the whole filter -----------------------------------------------------------------------

SPEC = """version = 1
[session]
name = "loop"
[instruments.imu]
plugin = "imu400cc"
mounting = { rotation_deg = [0, 0, 0], lever_arm_m = [0.2, -0.1, 0.3] }
[instruments.compass]
plugin = "azimuth1000"
[instruments.gps]
plugin = "gps500"
[instruments.odometer]
plugin = "odometer"
options = { format = "line", counts_per_m = 100.0 }
[instruments.inclinometer]
plugin = "inclinometer"
[calibration.imu_bias]
plugin = "imu_static"
inputs = ["imu.inertial"]
[filters.inspection]
plugin = "ins"
inputs = ["imu.inertial", "compass.heading", "odometer.distance"]
calibration = ["imu_bias"]
[filters.inspection.options]
compass_disturbance_sigma_rad = "0.5 deg"
compass_start_disturbance_sigma_rad = "2 deg"
compass_start_disturbance_length_m = 5.0
[filters.gnss]
plugin = "ins"
inputs = ["imu.inertial", "gps.grid", "inclinometer.levelling"]
calibration = ["imu_bias"]
options = { levelling_at_rest = true, vibration = false }
[filters.seed]
plugin = "ins"
inputs = ["imu.inertial", "compass.heading", "gps.grid"]
calibration = ["imu_bias"]
options = { fixes_use = "distance", compass_sigma_rad = 0.02 }
"""


T_MAX_S = 90.0  # the numpy reference on the first 90 s only (about 10 s of CPU)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("loop")
    session = simulate_builtin("KloakHoved1", 1, folder / "s.h5")
    with h5py.File(session, "a") as f:
        # known points of every kind where the route truly passes (read from /truth here,
        # as a surveyor would know them; processing never reads /truth)
        tr = f["truth"]
        t, enu, dist = tr["t_s"][()], tr["enu_m"][()], tr["distance_m"][()]

        def at(i, **when):
            e, n, u = (float(x) for x in enu[i])
            return {"e_m": e, "n_m": n, "u_m": u, "sigma_m": 0.05, **when}

        i_chain = int(np.searchsorted(dist, 0.5 * np.interp(T_MAX_S - 10, t, dist)))
        f["session"].attrs["known_points"] = json.dumps([
            {"name": "timed", **at(int(np.searchsorted(t, 60.0)), t_s=60.0)},
            {"name": "chainage", "sigma_u_m": 0.1, **at(i_chain, distance_m=float(dist[i_chain]))},
            {"name": "end", **at(int(np.searchsorted(t, T_MAX_S)), at="end")}])
    # the tests build their own passes from the filters' contexts: the run decodes and
    # calibrates only (the three filters over the whole route cost minutes a mutant when the
    # loop runs as Python, tools/mutation.py), and takes the whole spec's entries
    spec, inputs = folder / "spec.toml", folder / "inputs.toml"
    spec.write_text(SPEC)
    inputs.write_text(SPEC.partition("[filters.")[0])
    result = run(inputs, session, out_dir=folder / "out", progress=False)
    result.spec = attrs.evolve(load_spec(spec, session=session), site=result.spec.site)
    return result


def _pass(plugin, ctx, compiled, t_max_s):
    """Ins.fuse on the first t_max_s of every input (short, for the numpy reference)."""
    fwd = InsForward(plugin, ctx, compiled)
    for key in ("imu", "heading", "distance", "fixes", "levelling"):
        item = ctx.one(key)
        if item is not None:
            rec = item.records
            sel = rec["t_s"] <= t_max_s
            fwd.add(key, {k: v[sel] for k, v in rec.items()})
    new = fwd.advance(math.inf, final=True)
    fwd.finish()
    arr = fwd.arrays()
    # advance returns the epochs its loop added: all but the start, stored by the alignment
    assert new == len(arr["t"]) - 1
    return fwd, arr, (smooth_compiled(arr) if compiled else smooth(arr))


@pytest.mark.parametrize("name", ["inspection", "gnss", "seed"])
def test_compiled_pass_equals_the_numpy_reference(runs, name):
    entry = runs.spec.filters[name]
    ctx = step_context(runs.spec, entry, runs)
    plugin = Ins(entry.options)
    fast, a, sa = _pass(plugin, ctx, True, T_MAX_S)
    ref, b, sb = _pass(plugin, ctx, False, T_MAX_S)
    used = {k for k, st in ref.stats.items() if st.accepted}
    expected = {"inspection": {"zupt", "zaru", "nhc", "odometer", "compass", "known_point"},
                "gnss": {"zupt", "zaru", "levelling", "nhc", "gnss", "inclinometer",
                         "known_point"},
                "seed": {"zupt", "zaru", "nhc", "compass", "fix_distance", "known_point"}}[name]
    assert expected <= used, {k: (st.accepted, st.rejected) for k, st in ref.stats.items()}
    # every path of the loop is exercised
    np.testing.assert_array_equal(a["t"], b["t"])
    for k in ("p", "v"):  # a few ulps of position, accumulated over 90 s of feedback
        np.testing.assert_allclose(a[k], b[k], rtol=0, atol=1e-9, err_msg=k)
        np.testing.assert_allclose(sa[k], sb[k], rtol=0, atol=1e-9, err_msg=k)
    np.testing.assert_allclose(np.abs(a["q"]), np.abs(b["q"]), atol=1e-12)
    np.testing.assert_allclose(a["pp"], b["pp"], rtol=1e-7, atol=1e-16)
    np.testing.assert_allclose(sa["cov"], sb["cov"], rtol=1e-6, atol=1e-15)
    for kind, st in ref.stats.items():
        got = fast.stats[kind]
        assert (got.accepted, got.rejected) == (st.accepted, st.rejected), kind
        np.testing.assert_allclose(got.nis, st.nis, rtol=1e-6, atol=1e-12, err_msg=kind)
        np.testing.assert_allclose(got.t_rejected_s, st.t_rejected_s, atol=1e-9, err_msg=kind)
    for key, value in ref.facts()["estimated"].items():
        np.testing.assert_allclose(fast.facts()["estimated"][key], value, rtol=1e-7,
                                   atol=1e-12, err_msg=key)


def test_a_stationary_imu_stays_put(runs):
    """An exact, noise-free stationary IMU (zero rate, -g specific force, level): ZUPT and
    ZARU hold it, so every epoch stays at the start to round-off, level, velocity 0, and
    the bias estimates stay the calibrated ones."""
    entry = runs.spec.filters["inspection"]
    ctx = step_context(runs.spec, entry, runs)
    fwd = InsForward(Ins(attrs.evolve(entry.options, known_points=False)), ctx)
    assert np.any(fwd._bg0) and np.allclose(fwd._c_bs, np.eye(3))
    # the IMU reads exactly the calibrated biases on top of the true rest values
    t = np.arange(0.0, 130.0, 1 / 134)  # beyond align_max_s: it aligns while standing
    fwd.add("imu", {"t_s": t, "gyro_radps": np.tile(fwd._bg0, (len(t), 1)),
                    "accel_mps2": np.tile(fwd._ba0 + np.array([0.0, 0.0, -fwd.gravity]),
                                          (len(t), 1))})
    fwd.advance(math.inf, final=True)
    arr = fwd.arrays()
    assert len(arr["t"]) > 500
    np.testing.assert_allclose(arr["p"], 0.0, atol=1e-9)
    np.testing.assert_allclose(arr["v"], 0.0, atol=1e-9)
    np.testing.assert_allclose(euler_from_quat(arr["q"])[:, :2], 0.0, atol=1e-9)
    np.testing.assert_allclose(fwd.bg, fwd._bg0, rtol=0, atol=1e-15)  # ZARU saw no error


def test_the_loop_resumes_when_the_store_is_full(runs, monkeypatch):
    """Without the up-front reservation the loop stops every time its store (256 epochs at
    first) fills up and resumes after it grows: the same pass as with it."""
    entry = runs.spec.filters["inspection"]
    ctx = step_context(runs.spec, entry, runs)
    plugin = Ins(entry.options)
    _, whole, _ = _pass(plugin, ctx, True, T_MAX_S)
    monkeypatch.setattr(InsForward, "_reserve", lambda self, n: None)
    _, resumed, _ = _pass(plugin, ctx, True, T_MAX_S)
    assert len(whole["t"]) > 256 * 2  # it filled up at least twice
    for key, value in whole.items():
        np.testing.assert_array_equal(resumed[key], value, err_msg=key)


def test_the_fix_distance_does_not_read_the_distance_state(runs):
    """The distance between fixes is a mean speed (H on the velocity error): the INS's
    distance it is held against is the mechanised one. The distance state's corrections
    (errorstate.S_DIST, fed back into the signed distance for the odometer) must not enter
    it, or they count twice: without an odometer they are unobserved, and reading them
    cost the seed example 3 of 33 runs x seeds over 0.5 m and 84 % inside 3 sigma (hold-out
    seeds 11-13, docs/estimator.md; none over and 99.8 % without). Here every correction
    of that distance is disturbed at random: the track with fix distances must not change
    at all."""
    entry = runs.spec.filters["seed"]
    ctx = step_context(runs.spec, entry, runs)
    plugin = Ins(attrs.evolve(entry.options, known_points=False))  # no chainage trigger
    _, base, _ = _pass(plugin, ctx, False, T_MAX_S)
    rng = np.random.default_rng(7)
    original = InsForward._apply

    def jolted(self, dz, h, r, kind):
        ok = original(self, dz, h, r, kind)
        self._s_fwd += rng.normal(0.0, 0.05)  # as a large distance-state correction
        return ok

    InsForward._apply = jolted
    try:
        fwd, arr, _ = _pass(plugin, ctx, False, T_MAX_S)
    finally:
        InsForward._apply = original
    assert fwd.stats["fix_distance"].accepted > 30
    np.testing.assert_array_equal(arr["p"], base["p"])
    np.testing.assert_array_equal(arr["v"], base["v"])


def test_the_compass_sigma_table_takes_centres_given_on_minus_pi_to_pi():
    """A compass calibration whose sector centres are given on (-pi, pi] (here -90, 0, 90,
    180 deg) gives the loop's table (np.interp without period) the linear interpolation
    around the circle, worked out by hand between the neighbouring centres."""
    fwd = object.__new__(InsForward)  # only the table's inputs: no stream is needed
    fwd.refs = {"heading": "compass"}
    fwd.o = attrs.make_class("O", {"compass_sigma_rad": attrs.field(default=None)})()
    mrad = 1e-3
    fwd._sigma_dirs = (np.array([-math.pi / 2, 0.0, math.pi / 2, math.pi]),
                       np.array([1.0, 2.0, 3.0, 4.0]) * mrad)
    x, y = fwd._sigma_table()
    # (heading, sigma): halfway 180->270 deg (4 -> 1), 270->360 (1 -> 2), 0->90 (2 -> 3),
    # and a quarter of the way 180 -> 270
    for h, want in ((5 * math.pi / 4, 2.5), (7 * math.pi / 4, 1.5), (math.pi / 4, 2.5),
                    (9 * math.pi / 8, 3.25), (3 * math.pi / 2, 1.0)):
        assert np.interp(h % (2 * math.pi), x, y) == pytest.approx(want * mrad, rel=1e-12), h


def test_the_small_inverse_is_the_adjugate_over_the_determinant():
    # 1x1, 2x2 and 3x3 symmetric blocks with their inverses worked out by hand (cofactors);
    # a singular block is refused. Exact binary fractions up to the division: round-off
    cases = [([[4.0]], [[0.25]]),
             ([[4.0, 1.0], [1.0, 3.0]], np.array([[3.0, -1.0], [-1.0, 4.0]]) / 11),
             ([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]],
              np.array([[5.0, -2.0, 1.0], [-2.0, 8.0, -4.0], [1.0, -4.0, 11.0]]) / 18)]
    for s, want in cases:
        m = len(s)
        big = np.zeros((4, 4))
        big[:m, :m] = s
        out = np.zeros((3, 3))
        assert mdl.inverse(big, m, out)
        np.testing.assert_allclose(out[:m, :m], want, rtol=1e-14, atol=1e-16)
    assert not mdl.inverse(np.zeros((4, 4)), 2, np.zeros((3, 3)))


def test_the_compiled_standstill_test_equals_the_numpy_one(runs):
    """_ins_loop.imu_static and counter_still against InsForward._imu_static and the numpy
    counter test: the same flags, bit for bit, over the whole session at once and in the
    small chunks the live form asks for (the window sums then start elsewhere), both at
    rest and moving, with the IMU alone and with the odometer's counts."""
    entry = runs.spec.filters["inspection"]
    ctx = step_context(runs.spec, entry, runs)
    fwd = InsForward(Ins(entry.options), ctx)
    fwd.add("imu", ctx.one("imu").records)
    t = fwd.buf["imu"]["t_s"]
    fwd._rate = 1.0 / float(np.median(np.diff(t[:50])))
    n = len(t)
    chunks = [(0, n), (0, 1), (n - 1, n), (5, 5)] + [(k, k + 13) for k in range(0, n - 13, 997)]
    imu_only = {}
    for counter in (False, True):
        if counter:
            fwd.add("distance", ctx.one("distance").records)
        for k0, k1 in chunks:
            fwd.compiled = True
            fast = fwd._static(k0, k1)
            fwd.compiled = False
            ref = fwd._static(k0, k1)
            assert fast.dtype == ref.dtype == bool and len(fast) == max(k1 - k0, 0)
            np.testing.assert_array_equal(fast, ref, err_msg=f"{k0}:{k1}, counter {counter}")
        whole = fwd._static(0, n)
        assert 0.1 < whole.mean() < 0.9  # both outcomes tested
        imu_only.setdefault("flags", whole)
    # the counter's part was exercised: samples the IMU alone took for standstill (26 here:
    # starts and stops, where the counts move and the IMU barely does) are moving by the
    # counts, and it never makes a moving sample still
    assert (imu_only["flags"] & ~whole).any() and not (whole & ~imu_only["flags"]).any()


def test_the_compiled_track_equals_the_matrix_form():
    """_ins_loop.track_rows (make_track's compiled form) against the numpy matrix form on
    random states: position and velocity and their covariances exact (a permutation with
    signs, nav.mounting.M_NED_ENU), the Euler angles and J C J^T to round-off of the
    largest entry."""
    from types import SimpleNamespace

    from ns1002_plugins.filters.ins import make_track

    rng = np.random.default_rng(5)
    n = 40
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    a = rng.normal(size=(n, es.N_STATES + 1, es.N_STATES + 1))
    cov = a @ np.swapaxes(a, 1, 2)
    site = SimpleNamespace(start_enu_m=(559000.0, 6319500.0, 12.0), crs="EPSG:25832")
    args = (np.arange(n) * 0.1, q, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 50,
            cov, site, "x", {})
    fast, ref = make_track(*args), make_track(*args, compiled=False)
    for c in ("enu_m", "vel_enu_mps", "cov_enu_m2", "cov_vel_m2ps2"):
        np.testing.assert_array_equal(getattr(fast, c), getattr(ref, c), err_msg=c)
    np.testing.assert_allclose(fast.att_rpy_rad, ref.att_rpy_rad, rtol=0, atol=1e-15)
    scale = np.abs(ref.cov_att_rad2).max(axis=(1, 2))[:, None, None]
    np.testing.assert_allclose(fast.cov_att_rad2 / scale, ref.cov_att_rad2 / scale,
                               rtol=0, atol=1e-14)
    assert fast.crs == "EPSG:25832" and np.allclose(fast.enu_m[:, 0], 559000.0 + args[3][:, 1])


def _records_one_by_one(ctx, t_max_s):
    """Every input's records up to t_max_s one per call, in time order (aiding first at a
    tie), as the recorder delivers them."""
    items = []
    for key in ("imu", "heading", "distance", "fixes", "levelling"):
        item = ctx.one(key)
        if item is not None:
            rec = item.records
            for i in np.flatnonzero(rec["t_s"] <= t_max_s):
                items.append((float(rec["t_s"][i]), key == "imu", item.ref,
                              {k: v[i:i + 1] for k, v in rec.items()}))
    items.sort(key=lambda x: x[:2])
    return items


@pytest.mark.parametrize("name", ["inspection", "seed"])
def test_the_live_form_record_by_record_equals_the_batch_pass(runs, name):
    """InsLive fed one record per call (the odometer's and the fixes' records move the next
    epoch's time, the known points stop the loop) computes the same forward pass as batch,
    bit for bit, and its tracks are batch's filtered track."""
    from ns1002_core.live.livenav import concat_tracks
    from ns1002_plugins.filters.ins import make_track

    entry = runs.spec.filters[name]
    ctx = step_context(runs.spec, entry, runs)
    plugin = Ins(entry.options)
    batch, arr, _ = _pass(plugin, ctx, True, T_MAX_S)
    live = plugin.live(ctx)
    parts = []
    seen = []  # the counters read along the way (the compiled loop's are added on reading)
    for i, (_, _, ref, rec) in enumerate(_records_one_by_one(ctx, T_MAX_S)):
        out = live.update(ref, rec)
        if out is not None:
            parts.append(out)
        if i % 1000 == 999:
            seen.append(sum(st.accepted for st in live.fwd.stats.values()))
    assert seen[-1] > 0 and seen == sorted(seen)
    parts.append(live.finish())
    got, fwd = live.fwd.arrays(), live.fwd  # (the store may have dropped shown epochs)
    assert len(arr["t"]) > 500 and fwd.dropped + len(got["t"]) == len(arr["t"])
    for key, value in arr.items():
        np.testing.assert_array_equal(got[key], value[fwd.dropped:], err_msg=key)
    for kind, st in batch.stats.items():
        assert (live.fwd.stats[kind].accepted, live.fwd.stats[kind].rejected) == \
            (st.accepted, st.rejected), kind
    track = concat_tracks([p for p in parts if p is not None])
    want = make_track(arr["t"], arr["q"], arr["v"], arr["p"], arr["pp"], batch.site, "x", {})
    np.testing.assert_array_equal(track.t_s, want.t_s)
    if name == "seed":  # no known point updates an epoch after it was shown
        for c in ("enu_m", "cov_enu_m2", "vel_enu_mps", "cov_vel_m2ps2", "att_rpy_rad",
                  "cov_att_rad2"):
            np.testing.assert_array_equal(getattr(track, c), getattr(want, c), err_msg=c)


@pytest.mark.parametrize("compiled", [True, False])
def test_the_live_forms_store_stays_bounded_over_a_long_recording(runs, compiled):
    """Live, the shown epochs are dropped from the store when it fills (no smoother runs
    live): over 11 minutes of a stationary IMU fed a second at a time, 6000 epochs, the
    store stays at the size its first call needed (it held 0.5 GB an hour before), while a
    live form kept from dropping grows with the recording, and both show the same tracks,
    bit for bit; in the compiled loop and in the numpy one (which stores epoch by epoch)."""
    from ns1002_core.live.livenav import concat_tracks

    entry = runs.spec.filters["inspection"]
    ctx = step_context(runs.spec, entry, runs)
    plugin = Ins(attrs.evolve(entry.options, known_points=False))
    bounded, kept = (InsLive(plugin, ctx, compiled=compiled) for _ in range(2))
    t = np.arange(0.0, 660.0, 1 / 134)
    fwd = bounded.fwd
    recs = {"t_s": t, "gyro_radps": np.tile(fwd._bg0, (len(t), 1)),
            "accel_mps2": np.tile(fwd._ba0 + np.array([0.0, 0.0, -fwd.gravity]), (len(t), 1))}
    parts: dict[int, list] = {0: [], 1: []}
    sizes = []
    for a in range(0, len(t), 134):
        for i, live in enumerate((bounded, kept)):
            out = live.update(ctx.one("imu").ref, {k: v[a:a + 134] for k, v in recs.items()})
            if out is not None:
                parts[i].append(out)
        kept.fwd.shown = 0  # never drops
        sizes.append(len(fwd._store["t"]))
    for i, live in enumerate((bounded, kept)):
        parts[i].append(live.finish())
    n = kept.fwd._n
    assert n > 6000 and kept.fwd.dropped == 0 and fwd.dropped + fwd._n == n
    assert len(kept.fwd._store["t"]) >= n > 2 * max(sizes)  # the other grew with the run
    assert len(set(sizes[len(sizes) // 4:])) == 1  # the size of the alignment's burst, kept
    a, b = (concat_tracks([p for p in parts[i] if p is not None]) for i in (0, 1))
    assert len(a) == n
    for c in ("t_s", "enu_m", "cov_enu_m2", "vel_enu_mps", "att_rpy_rad", "cov_att_rad2"):
        np.testing.assert_array_equal(getattr(a, c), getattr(b, c), err_msg=c)


def test_the_loops_gap_noise_is_the_white_acceleration_model_written_out():
    # (seed 26.) what the loop adds over an IMU gap, T = 2 s, sigma_a = 0.5 m/s^2: per axis
    # var p = s^2 T^4 / 3 = 4/3, cov p v = s^2 T^3 / 2 = 1, var v = s^2 T^2 = 1; the random
    # constant rates 0.01 (tilt) and 0.02 rad/s (yaw): 4e-4 and 1.6e-3 rad^2
    from ns1002_plugins.filters import _ins_models as mdl

    cov = np.zeros((es.N_STATES, es.N_STATES))
    mdl.add_gap_noise(cov, 2.0, 0.5, 0.01, 0.02)
    want = np.zeros((es.N_STATES, es.N_STATES))
    want[0:3, 0:3] = np.eye(3) * 4 / 3
    want[0:3, 3:6] = want[3:6, 0:3] = np.eye(3)
    want[3:6, 3:6] = np.eye(3)
    want[6:9, 6:9] = np.diag([4e-4, 4e-4, 1.6e-3])
    np.testing.assert_allclose(cov, want, rtol=1e-12, atol=1e-18)


def test_the_loops_gap_distance_noise_is_the_forward_axis_part_written_out():
    # (seed 32.) the distance state over a gap, T = 2 s, sigma_a = 0.5 m/s^2, heading 30 deg
    # level: the forward axis u = (cos 30, sin 30, 0) in NED, var s = s^2 T^4 / 3 = 4/3,
    # cov(s, p) = u 4/3, cov(s, v) = u s^2 T^3 / 2 = u (errorstate.gap_distance_noise)
    from ns1002_plugins.filters import _ins_models as mdl

    yaw = math.radians(30.0)
    c = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0],
                  [0.0, 0.0, 1.0]])
    cov = np.zeros((es.N_STATES, es.N_STATES))
    mdl.add_gap_distance_noise(cov, 2.0, 0.5, c)
    u = np.array([math.sqrt(3) / 2, 0.5, 0.0])
    want = np.zeros((es.N_STATES, es.N_STATES))
    want[es.S_DIST, es.S_DIST] = 4 / 3
    want[es.S_DIST, 0:3] = want[0:3, es.S_DIST] = u * 4 / 3
    want[es.S_DIST, 3:6] = want[3:6, es.S_DIST] = u
    np.testing.assert_allclose(cov, want, rtol=1e-12, atol=1e-18)
