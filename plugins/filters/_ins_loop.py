"""The INS filter's epoch loop, compiled: mechanisation, covariance propagation, every aiding
update with its gate, the stored forward pass; and the RTS smoother over it.

The same algorithm as the numpy methods of :class:`ns1002_plugins.filters.ins.InsForward`
(``_epoch``, ``_standstill``, ``_compass_updates``, ``_odometer_updates``, ``_fix_updates``,
``_inclinometer_updates``; docs/estimator.md), which stay as the readable reference the tests
and benchmarks/bench_ins.py hold this loop to. The models are :mod:`._ins_models`. Known
points are left to Python: the loop returns at the epoch one is due (:data:`KNOWN`).

All state lives in arrays the caller owns, so a call can stop anywhere between epochs and the
next one resumes: ``xs = (nav, bg, ba, sg, coeffs, cov, dx_epoch, st)`` with the scalars in
``st`` (indices ``S_*``), the options and constants in ``cfg`` (indices ``C_*``), the inputs as
tuples of columns, the stored pass ``store = (t, q, v, p, phi, pm, pp, dx)`` and the counters
``out = (counts (kinds, 3): accepted, rejected, dof; nis_val, nis_kind)``.
"""

from __future__ import annotations

import math

import numpy as np

from ns1002_plugins.filters import _ins_models as mdl
from ns1002_plugins.filters._ins_kernel import (
    S_END_STATIC,
    S_KODO,
    S_LAST_TURN,
    S_LAST_ZARU_K,
    S_N,
    S_NIS,
    S_PATH,
    S_PATH_COMPASS,
    S_PRIOR_DONE,
    S_PTR_D,
    S_PTR_F,
    S_PTR_H,
    S_PTR_L,
    S_S_FWD,
    S_S_NOM,
    S_SAT_D,
    S_SAT_F,
    S_T_DUE,
    S_TICK_PREV,
    S_WAS_STATIC,
    mechanise_block,
)
from ns1002_plugins.filters._jit import kernel

N = mdl.N
# aiding kinds: the order of ins.AIDING
ZUPT, ZARU, LEVELLING, NHC, ODOMETER, FIX_DISTANCE, COMPASS, INCLINOMETER, GNSS = range(9)
HEADING_PRIOR = 10
# return codes
DONE, FULL, KNOWN = 0, 1, 2
# cfg: the options and constants
(C_TICK, C_ODO_INT, C_COMPASS_INT, C_SETTLE, C_TURN, C_VIBRATION, C_ZUPT, C_ZARU, C_NHC,
 C_LEVEL_REST, C_ZUPT_SIGMA, C_NHC_SIGMA, C_ODO_SIGMA, C_INCL_SIGMA, C_FIX_POSITION, C_ARW,
 C_VRW, C_GYRO_BI, C_ACCEL_BI, C_TAU, C_GRAVITY, C_MOUNT_YAW, C_DECL, C_CONV, C_COMPASS_SIGMA,
 C_GATE1, C_GATE2, C_GATE3, C_PRIOR_USE, C_PRIOR_HEADING, C_PRIOR_SIGMA, C_T_MOTION,
 C_HAVE_HEADING, C_HAVE_DIST, C_HAVE_FIXES, C_HAVE_LEV, C_HAVE_LEVER, C_LEV_MOUNT0,
 C_LEV_MOUNT1, C_KP_DIST, C_DISTURB_SIGMA, C_DISTURB_LENGTH, C_GAP_S, C_GAP_ACCEL, C_GAP_TILT,
 C_GAP_YAW, C_ODO_SLIP, C_ODO_WALK, C_ODO_TIME, C_START_DISTURB, C_START_LENGTH,
 C_SIZE) = range(52)
NIS_ROOM = 8  # the updates of one epoch besides its odometer records and fixes

_mech = kernel(mechanise_block)


@kernel
def apply(kind, m, xs, ws, out, cfg):  # pragma: no cover - compiled
    """Gate, update and feed back the measurement in ws's dz, h, r (``m`` rows); counted
    under ``kind``. Returns whether it was accepted (ins.InsForward._apply)."""
    nav, bg, ba, sg, coeffs, cov, dx_epoch, st = xs
    dz, h, r, dx, pht = ws[2], ws[3], ws[4], ws[5], ws[6]
    counts, nis_val, nis_kind = out
    counts[kind, 2] = m
    gate = cfg[C_GATE1 + m - 1]
    nis = mdl.update(cov, dz, h, r, m, gate, dx, pht)
    j = int(st[S_NIS])
    st[S_NIS] = j + 1
    if not nis <= gate or nis < 0:
        counts[kind, 1] += 1
        nis_val[j], nis_kind[j] = nav[16], -(kind + 1)  # a rejection: its time
        return False
    counts[kind, 0] += 1
    nis_val[j], nis_kind[j] = nis, kind
    mdl.correct(nav, dx)
    for i in range(3):
        bg[i] -= dx[9 + i]
        ba[i] -= dx[12 + i]
        sg[i] -= dx[15 + i]
    st[S_KODO] -= dx[18]
    st[S_S_FWD] -= dx[24]
    if cfg[C_HAVE_HEADING]:
        for i in range(5):
            coeffs[i] -= dx[19 + i]
    for i in range(N):
        dx_epoch[i] += dx[i]
    return True


@kernel
def imu_static(f, w, bg0, k0, k1, h, accel_limit, gyro_limit, out):  # pragma: no cover
    """The IMU's standstill test of samples k0..k1-1 into out[:k1 - k0] (the first part of
    ins.InsForward._static, the same operations in the same order, so the same flags):
    the accelerometer variance and the gyro mean square over the samples j - h .. j + h
    against their limits, the window sums as differences of running sums from k0 - h."""
    lo, hi = max(k0 - h, 0), min(k1 + h, f.shape[0])
    m = hi - lo
    c1, c2, cg = np.zeros((m + 1, 3)), np.zeros((m + 1, 3)), np.zeros(m + 1)
    for i in range(m):
        for ax in range(3):
            x = f[lo + i, ax]
            c1[i + 1, ax] = c1[i, ax] + x
            c2[i + 1, ax] = c2[i, ax] + x * x
        g0, g1, g2 = w[lo + i, 0] - bg0[0], w[lo + i, 1] - bg0[1], w[lo + i, 2] - bg0[2]
        g = g0 * g0 + g1 * g1
        cg[i + 1] = cg[i] + (g + g2 * g2)
    for j in range(k1 - k0):
        idx = k0 + j - lo
        a, z = max(idx - h, 0), min(idx + h + 1, m)
        cnt = z - a
        var = 0.0
        for ax in range(3):
            s1 = c1[z, ax] - c1[a, ax]
            var += (c2[z, ax] - c2[a, ax]) - s1 * s1 / cnt
        var = var / max(cnt - 1, 1) / 3
        ms = (cg[z] - cg[a]) / cnt / 3
        out[j] = var < accel_limit and ms < gyro_limit


@kernel
def counter_still(d_t, d_m, t, k0, k1, window, ok):  # pragma: no cover - compiled
    """The odometer's part of ins.InsForward._static, the same comparisons: ok[j] cleared
    where the count read at t[k0 + j] + window differs from the count at t[k0 + j] - window
    (the last record at or before each; a crawler creeping moves a count only every few
    tenths of a second)."""
    for j in range(k1 - k0):
        i1 = np.searchsorted(d_t, t[k0 + j] + window, "right") - 1
        i0 = np.searchsorted(d_t, t[k0 + j] - window, "right") - 1
        if i1 >= 0 and d_m[max(i1, 0)] != d_m[max(i0, 0)]:
            ok[j] = False


@kernel
def moving_vrw(f, t, k, vrw):  # pragma: no cover - compiled
    """The VRW while moving: the data sheet's, or the accelerometer spread over the 64
    samples up to k when larger (ins.InsForward._moving_vrw)."""
    lo = max(k - 63, 0)
    if k + 1 - lo < 8:
        return vrw
    s = 0.0
    for i in range(lo + 1, k + 1):
        for a in range(3):
            d = f[i, a] - f[i - 1, a]
            s += d * d
    var = s / (3 * (k - lo)) / 2  # white noise: var(diff) = 2 var
    dt = (t[k] - t[lo]) / (k - lo)
    return max(vrw, math.sqrt(var * dt))


@kernel
def mechanise(imu, a, b, lever, xs, ws, cfg):  # pragma: no cover - compiled
    """Samples a..b-1 through the strapdown kernel, the body origin's specific force from the
    IMU's when it has a lever arm (ins.InsForward._mechanise / _lever_force)."""
    t, w, f = imu
    nav, bg, ba, sg, st = xs[0], xs[1], xs[2], xs[3], xs[7]
    acc = ws[8]
    if not cfg[C_HAVE_LEVER]:
        _mech(t, w, f, a, b, nav, bg, ba, sg, cfg[C_GRAVITY], cfg[C_GAP_S], acc)
    else:
        # f_o = f - w' x l - w x (w x l), w' by backward differences (Titterton & Weston 10.10)
        lo = max(a - 1, 0)
        fo = np.empty((b - a, 3))
        for k in range(a, b):
            wk = w[k] - bg
            wd = np.zeros(3)
            if k > lo:
                wd = (wk - (w[k - 1] - bg)) / max(t[k] - t[k - 1], 1e-9)
            wl = np.cross(wk, lever)
            fo[k - a] = f[k] - np.cross(wd, lever) - np.cross(wk, wl)
        _mech(t[a:b], w[a:b], fo, 0, b - a, nav, bg, ba, sg, cfg[C_GRAVITY], cfg[C_GAP_S],
              acc)
    st[S_S_FWD] += acc[7]
    st[S_S_NOM] += acc[7]
    st[S_PATH] += acc[8]
    dt = acc[0]
    if dt > 0 and abs(acc[6] / dt) > cfg[C_TURN]:
        st[S_LAST_TURN] = nav[16]


@kernel
def standstill(imu, k, xs, ws, out, cfg):  # pragma: no cover - compiled
    """ZUPT, ZARU over the samples since the last one, levelling (InsForward._standstill)."""
    t, w, f = imu
    nav, bg, ba, st = xs[0], xs[1], xs[2], xs[7]
    c, dz, h, r = ws[0], ws[2], ws[3], ws[4]
    if cfg[C_ZUPT]:
        apply(ZUPT, mdl.zero_velocity(nav[4:7], cfg[C_ZUPT_SIGMA], dz, h, r), xs, ws, out, cfg)
    lo = max(int(st[S_LAST_ZARU_K]), int(np.searchsorted(t, t[k] - cfg[C_TICK], "right")))
    if cfg[C_ZARU] and k + 1 - lo >= 3:
        span = max(t[k] - t[lo], 1e-3)
        mean = np.zeros(3)
        for i in range(lo, k + 1):
            mean += w[i]
        mean /= k + 1 - lo
        m = mdl.zero_rate(mean, bg, cfg[C_ARW] / math.sqrt(span), dz, h, r)
        apply(ZARU, m, xs, ws, out, cfg)
    st[S_LAST_ZARU_K] = k + 1
    if cfg[C_LEVEL_REST]:
        i0 = max(k - 13, 0)
        fm = np.zeros(3)
        for i in range(i0, k + 1):
            fm += f[i]
        fm = fm / (k + 1 - i0) - ba
        mdl.c_nb_of(nav[0:4], c)
        m = mdl.levelling(c, fm, cfg[C_GRAVITY], cfg[C_VRW] / math.sqrt(0.1), dz, h, r)
        apply(LEVELLING, m, xs, ws, out, cfg)


@kernel
def compass_updates(head, sig_table, t_k, xs, ws, out, cfg):  # pragma: no cover
    """The mean corrected bearing over the compass interval, away from turns
    (InsForward._compass_updates and grid_bearing, spec 5)."""
    th, hr = head
    nav, coeffs, st = xs[0], xs[4], xs[7]
    rpy, dz, h, r = ws[1], ws[2], ws[3], ws[4]
    i0 = int(st[S_PTR_H])
    start = th[i0] if i0 < len(th) else math.inf
    if t_k < start + cfg[C_COMPASS_INT]:
        return
    i1 = int(np.searchsorted(th, t_k, "right"))
    if i1 <= i0:
        return
    st[S_PTR_H] = i1
    if t_k - st[S_LAST_TURN] < cfg[C_SETTLE]:
        return
    start = st[S_PATH] < cfg[C_START_LENGTH]  # the start's place: one update there too
    length = cfg[C_START_LENGTH] if start else cfg[C_DISTURB_LENGTH]
    if cfg[C_DISTURB_SIGMA] > 0 and st[S_PATH] - st[S_PATH_COMPASS] < length:
        return  # one update per place: its iron's disturbance is counted once
    ms = mc = gs = gc = 0.0
    for i in range(i0, i1):
        x = hr[i]
        ms += math.sin(x)
        mc += math.cos(x)
        g = (x + cfg[C_DECL] + coeffs[0] + coeffs[1] * math.sin(x) + coeffs[2] * math.cos(x)
             + coeffs[3] * math.sin(2 * x) + coeffs[4] * math.cos(2 * x) - cfg[C_CONV])
        gs += math.sin(g)
        gc += math.cos(g)
    n = i1 - i0
    mag = math.atan2(ms / n, mc / n)
    bearing = math.atan2(gs / n, gc / n)
    sigma = cfg[C_COMPASS_SIGMA]
    if math.isnan(sigma):  # NaN: the calibration's sigma by direction, periodic
        sigma = np.interp(mag % (2 * math.pi), sig_table[0], sig_table[1])
    mdl.rpy_of(nav[0:4], rpy)
    # white reading noise averages down; the place's disturbance does not (Gelb 3.8); the
    # start's place (a manhole's frame right above) has its own
    sigma = math.hypot(sigma / math.sqrt(n),
                       cfg[C_START_DISTURB] if start else cfg[C_DISTURB_SIGMA])
    m = mdl.compass_heading(rpy, bearing, mag, cfg[C_MOUNT_YAW], sigma, dz, h, r)
    if apply(COMPASS, m, xs, ws, out, cfg):
        st[S_PATH_COMPASS] = st[S_PATH]


@kernel
def s_fwd_at(t, t_k, xs, ws, slot=S_S_FWD):  # pragma: no cover - compiled
    """The signed forward distance at a time just before the current sample (slot
    S_S_FWD: corrected by the distance state; S_S_NOM: as mechanised)."""
    nav, st, c = xs[0], xs[7], ws[0]
    mdl.c_nb_of(nav[0:4], c)
    fwd = c[0, 0] * nav[4] + c[1, 0] * nav[5] + c[2, 0] * nav[6]
    return st[slot] - fwd * (t_k - t)


@kernel
def odometer_updates(dist, t_k, xs, ws, out, cfg):  # pragma: no cover - compiled
    """The distance since the first odometer record, about every odometer interval
    (InsForward._odometer_updates/_odometer_epoch). st[S_SAT_D:+4] = the last update's time,
    the INS distance and the reading at the first record, valid."""
    td, dd, res = dist
    st = xs[7]
    dz, h, r = ws[2], ws[3], ws[4]
    i = int(st[S_PTR_D])
    while i < len(td) and td[i] <= t_k:
        t = td[i]
        s = s_fwd_at(t, t_k, xs, ws)
        if not st[S_SAT_D + 3]:
            st[S_SAT_D], st[S_SAT_D + 1], st[S_SAT_D + 2], st[S_SAT_D + 3] = t, s, dd[i], 1.0
        elif t - st[S_SAT_D] >= cfg[C_ODO_INT] * 0.999:
            st[S_SAT_D] = t
            sigma = cfg[C_ODO_SIGMA] if math.isfinite(cfg[C_ODO_SIGMA]) else res[i]
            c, v = ws[0], xs[0][4:7]  # c is C_nb now (s_fwd_at)
            fwd = c[0, 0] * v[0] + c[1, 0] * v[1] + c[2, 0] * v[2]
            # the reading's time tag: an error dt in it is fwd dt of distance
            sigma = math.hypot(sigma, fwd * cfg[C_ODO_TIME])
            m = mdl.odometer_distance(s - st[S_SAT_D + 1], dd[i] - st[S_SAT_D + 2],
                                      st[S_KODO], sigma, dz, h, r)
            apply(ODOMETER, m, xs, ws, out, cfg)
        i += 1
    st[S_PTR_D] = i


@kernel
def fix_updates(fixes, t_k, fix_lever, xs, ws, out, cfg):  # pragma: no cover - compiled
    """GNSS positions with the lever arm, or the distance between consecutive fixes along
    the direction of travel (InsForward._fix_updates/_fix_epoch)."""
    tf, ned, sig = fixes
    nav, st = xs[0], xs[7]
    c, dz, h, r = ws[0], ws[2], ws[3], ws[4]
    i = int(st[S_PTR_F])
    while i < len(tf) and tf[i] <= t_k:
        t = tf[i]
        if cfg[C_FIX_POSITION]:
            pos = nav[7:10] - nav[4:7] * (t_k - t)
            sn = np.array([sig[i], sig[i], 2 * sig[i]])
            mdl.c_nb_of(nav[0:4], c)
            m = mdl.position_fix(pos, c, fix_lever, ned[i], sn, dz, h, r)
            apply(GNSS, m, xs, ws, out, cfg)
            i += 1
            continue
        # the mechanised distance: the fix distance's H is the mean velocity error (as the
        # distance state's corrections are not in it: they would count twice)
        s = s_fwd_at(t, t_k, xs, ws, S_S_NOM)
        valid = st[S_SAT_F + 3]
        t0, s0, i0 = st[S_SAT_F], st[S_SAT_F + 1], int(st[S_SAT_F + 2])
        st[S_SAT_F], st[S_SAT_F + 1], st[S_SAT_F + 2], st[S_SAT_F + 3] = t, s, i, 1.0
        span = t - t0
        if valid and 0 < span <= 5.0:
            fx, fy = c[0, 0], c[1, 0]  # c is C_nb now (s_fwd_at)
            norm = max(math.sqrt(fx * fx + fy * fy), 1e-9)
            along = ((ned[i, 0] - ned[i0, 0]) * fx + (ned[i, 1] - ned[i0, 1]) * fy) / norm
            sigma = math.sqrt(sig[i] ** 2 + sig[i0] ** 2) / span
            m = mdl.odometer_speed(c, nav[4:7], (s - s0) / span, along / span, 0.0, sigma,
                                   dz, h, r)
            h[0, 18] = 0.0  # the fixes have no scale error
            apply(FIX_DISTANCE, m, xs, ws, out, cfg)
        i += 1
    st[S_PTR_F] = i


@kernel
def inclinometer_updates(lev, t_k, static, xs, ws, out, cfg):  # pragma: no cover
    """Bank and elevation means at standstill (InsForward._inclinometer_updates)."""
    tl, bank, elev = lev
    nav, st, rpy = xs[0], xs[7], ws[1]
    dz, h, r = ws[2], ws[3], ws[4]
    i0 = int(st[S_PTR_L])
    i1 = int(np.searchsorted(tl, t_k, "right"))
    if i1 <= i0:
        return
    st[S_PTR_L] = i1
    if not static:  # accelerations tilt an inclinometer's pendulum
        return
    b = np.mean(bank[i0:i1]) - cfg[C_LEV_MOUNT0]
    e = np.mean(elev[i0:i1]) - cfg[C_LEV_MOUNT1]
    mdl.rpy_of(nav[0:4], rpy)
    apply(INCLINOMETER, mdl.inclinometer(rpy, b, e, cfg[C_INCL_SIGMA], dz, h, r), xs, ws, out,
          cfg)


@kernel
def epoch(k, static, imu, inputs, kp_t, xs, ws, out, store, cfg):  # pragma: no cover
    """Propagate the covariance to IMU sample k, apply the measurements due, store the epoch
    (InsForward._epoch). Returns whether a known point is due (the caller applies it)."""
    t, f = imu[0], imu[2]
    head, sig_table, dist, fixes, lev, fix_lever, _ = inputs
    nav, cov, dx_epoch, st = xs[0], xs[5], xs[6], xs[7]
    c, rpy, dz, h, r, work, acc = ws[0], ws[1], ws[2], ws[3], ws[4], ws[7], ws[8]
    s_t, s_q, s_v, s_p, s_phi, s_pm, s_pp, s_dx = store
    n = int(st[S_N])
    phi = s_phi[n]
    dt = acc[0]
    mdl.c_nb_of(nav[0:4], c)
    if dt > 0:
        mdl.transition(phi, c, acc[1:4] / dt, acc[4:7] / dt, dt, cfg[C_TAU])
        mdl.distance_row(phi, c, nav[4:7], dt)
        vrw = cfg[C_VRW] if static or not cfg[C_VIBRATION] else moving_vrw(f, t, k, cfg[C_VRW])
        mdl.propagate(cov, phi, work, ws[9], ws[10], ws[11])
        mdl.add_process_noise(cov, c, dt, cfg[C_ARW], vrw, cfg[C_GYRO_BI], cfg[C_ACCEL_BI],
                              cfg[C_TAU])
        # the counter's error grows with the distance driven (a cable's stretch and snaking),
        # and by the wheel's slip each time the vehicle comes to rest
        cov[24, 24] += cfg[C_ODO_WALK] ** 2 * acc[8]
        if static and not st[S_WAS_STATIC]:
            cov[24, 24] += cfg[C_ODO_SLIP] ** 2
        st[S_WAS_STATIC] = 1.0 if static else 0.0
        if acc[9] > 0:  # an IMU gap coasted over: the motion inside it is unknown
            mdl.add_gap_noise(cov, acc[9], cfg[C_GAP_ACCEL], cfg[C_GAP_TILT], cfg[C_GAP_YAW])
            mdl.add_gap_distance_noise(cov, acc[9], cfg[C_GAP_ACCEL], c)
        mdl.symmetrise(cov)
    else:
        phi[:, :] = np.eye(N)
    s_pm[n, :, :] = cov
    dx_epoch[:] = 0.0
    t_k = nav[16]
    if t_k >= st[S_TICK_PREV] + cfg[C_TICK] - 1e-9:
        if static and (cfg[C_ZUPT] or cfg[C_ZARU]):
            standstill(imu, k, xs, ws, out, cfg)
        elif cfg[C_NHC]:
            apply(NHC, mdl.non_holonomic(c, nav[4:7], cfg[C_NHC_SIGMA], dz, h, r), xs, ws, out,
                  cfg)
        if not static:
            st[S_END_STATIC] = math.nan
        elif math.isnan(st[S_END_STATIC]):
            st[S_END_STATIC] = t_k
    if cfg[C_HAVE_HEADING]:
        compass_updates(head, sig_table, t_k, xs, ws, out, cfg)
    if not st[S_PRIOR_DONE] and t_k >= cfg[C_T_MOTION]:
        st[S_PRIOR_DONE] = 1.0
        if cfg[C_PRIOR_USE]:
            mdl.rpy_of(nav[0:4], rpy)
            m = mdl.heading_prior(rpy, cfg[C_PRIOR_HEADING], cfg[C_PRIOR_SIGMA], dz, h, r)
            apply(HEADING_PRIOR, m, xs, ws, out, cfg)
    if cfg[C_HAVE_DIST]:
        odometer_updates(dist, t_k, xs, ws, out, cfg)
    if cfg[C_HAVE_FIXES]:
        fix_updates(fixes, t_k, fix_lever, xs, ws, out, cfg)
    if cfg[C_HAVE_LEV]:
        inclinometer_updates(lev, t_k, static, xs, ws, out, cfg)
    s_t[n] = t_k
    s_q[n, :] = nav[0:4]
    s_v[n, :] = nav[4:7]
    s_p[n, :] = nav[7:10]
    s_pp[n, :, :] = cov
    s_dx[n, :] = dx_epoch
    st[S_N] = n + 1
    known = abs(st[S_S_FWD]) >= cfg[C_KP_DIST]
    for tk in kp_t:
        known = known or tk <= t_k
    return known


@kernel
def next_measurement_time(dist, fixes, kp_t, xs, cfg):  # pragma: no cover - compiled
    """The time of the next odometer record used, fix or timed known point
    (InsForward._next_measurement_time)."""
    nav, st = xs[0], xs[7]
    nxt = math.inf
    td, tf = dist[0], fixes[0]
    i = int(st[S_PTR_D])
    if st[S_SAT_D + 3]:
        i = max(i, int(np.searchsorted(td, st[S_SAT_D] + 0.999 * cfg[C_ODO_INT], "left")))
    if i < len(td):
        nxt = min(nxt, td[i])
    i = int(st[S_PTR_F])
    if i < len(tf):
        nxt = min(nxt, tf[i])
    for tk in kp_t:
        if tk > nav[16]:
            nxt = min(nxt, tk)
    return nxt


@kernel
def run_epochs(k, k_last, final, flags, k_flags, imu, inputs, kp_t, xs, out, store,
               cfg):  # pragma: no cover - compiled
    """Epochs from IMU sample k while their samples are below k_last (all of them when
    ``final``). Returns ``(next sample, DONE | FULL | KNOWN)``: FULL when the store or the
    NIS buffer has no room for another epoch, KNOWN after an epoch with a known point due;
    call again after making room / applying it (InsForward.advance).

    inputs = (heading (t, rad), compass sigma table (x, y), distance (t, m, resolution),
    fixes (t, NED (n, 3), sigma), levelling (t, bank, elevation), GNSS lever, IMU lever)."""
    t = imu[0]
    dist, fixes = inputs[2], inputs[3]
    st = xs[7]
    ws = (np.empty((3, 3)), np.empty(3), np.empty(3), np.zeros((3, N)), np.empty(3),
          np.zeros(N), np.empty((N, 3)), np.empty((N, N)), np.zeros(11),
          np.empty(N * N, np.int64), np.empty(N * N, np.int64), np.empty(N * N))
    cap, nis_cap = store[0].shape[0], out[1].shape[0]
    st[S_T_DUE] = -math.inf
    while k < k_last:
        t_next = min(st[S_TICK_PREV] + cfg[C_TICK], next_measurement_time(dist, fixes, kp_t, xs,
                                                                          cfg))
        k1 = max(int(np.searchsorted(t, t_next, "left")), k)
        if k1 >= k_last:
            if not final:
                st[S_T_DUE] = t_next
                break  # the epoch's sample has not arrived yet
            k1 = k_last - 1
        t1 = t[k1]
        room = NIS_ROOM + (np.searchsorted(dist[0], t1, "right") - st[S_PTR_D]) + \
            (np.searchsorted(fixes[0], t1, "right") - st[S_PTR_F])
        if st[S_N] >= cap or st[S_NIS] + room > nis_cap:
            return k, FULL
        mechanise(imu, k, k1 + 1, inputs[6], xs, ws, cfg)
        static = True
        for i in range(k - k_flags, k1 + 1 - k_flags):
            static = static and flags[i]
        known = epoch(k1, static, imu, inputs, kp_t, xs, ws, out, store, cfg)
        if t1 >= st[S_TICK_PREV] + cfg[C_TICK]:
            st[S_TICK_PREV] = t1
        k = k1 + 1
        if known:
            return k, KNOWN
    return k, DONE


# --- the smoother ------------------------------------------------------------------------------

@kernel
def cholesky(a, low):  # pragma: no cover - compiled
    """Lower Cholesky factor of a (N, N) into low (Golub & Van Loan alg. 4.2.1); False when a
    is not positive definite."""
    for i in range(N):
        for j in range(i + 1):
            s = a[i, j]
            for m in range(j):
                s -= low[i, m] * low[j, m]
            if i == j:
                if not s > 0.0:
                    return False
                low[i, i] = math.sqrt(s)
            else:
                low[i, j] = s / low[j, j]
        for j in range(i + 1, N):
            low[i, j] = 0.0
    return True


@kernel
def cho_solve(low, b):  # pragma: no cover - compiled
    """b <- (L L^T)^-1 b in place, b (N, N): forward then back substitution, row-wise so the
    inner loops run along rows."""
    for i in range(N):
        for m in range(i):
            v = low[i, m]
            for c in range(N):
                b[i, c] -= v * b[m, c]
        d = 1.0 / low[i, i]
        for c in range(N):
            b[i, c] *= d
    for i in range(N - 1, -1, -1):
        for m in range(i + 1, N):
            v = low[m, i]
            for c in range(N):
                b[i, c] -= v * b[m, c]
        d = 1.0 / low[i, i]
        for c in range(N):
            b[i, c] *= d


@kernel
def rts_backward(phi, pm, pp, dx, q, v, p, n):  # pragma: no cover - compiled
    """RTS over the closed-loop forward pass (errorstate.rts_error_state; Simon eq. 9.78), in
    place: q, v, p (the corrected solution of the first n epochs) become the smoothed one,
    and pp its covariance. phi[k] takes epoch k - 1 to k (as stored)::

        A_k = P+_k Phi_k+1^T (P-_k+1)^-1,  dx_s_k = A_k (dx_s_k+1 + dx_k+1)
        P_s_k = P+_k + A_k (P_s_k+1 - P-_k+1) A_k^T

    with G = A^T = (P-_k+1)^-1 Phi_k+1 P+_k by a Cholesky solve. Returns -1, or the epoch
    whose predicted covariance is not positive definite."""
    dxs, nxt, nav = np.zeros(N), np.zeros(N), np.empty(10)
    g, low = np.empty((N, N)), np.empty((N, N))
    rows, cols, vals = np.empty(N * N, np.int64), np.empty(N * N, np.int64), np.empty(N * N)
    for k in range(n - 2, -1, -1):
        # G = Phi P+ (Phi = I + E, sparse), then the solve
        m = mdl.sparse_of(phi[k + 1], rows, cols, vals)
        g[:, :] = pp[k]
        for e in range(m):
            i, j, val = rows[e], cols[e], vals[e]
            for c in range(N):
                g[i, c] += val * pp[k, j, c]
        if not cholesky(pm[k + 1], low):
            return k + 1
        cho_solve(low, g)
        for i in range(N):
            nxt[i] = dxs[i] + dx[k + 1, i]
        for i in range(N):  # dx_s = A nxt = G^T nxt
            s = 0.0
            for j in range(N):
                s += g[j, i] * nxt[j]
            dxs[i] = s
        # pp[k + 1] holds the smoothed covariance already: P_s_k = P+_k + G^T (P_s - P-) G
        # (BLAS products: the two dense 24^3 steps)
        pp[k] += np.dot(g.T, np.dot(pp[k + 1] - pm[k + 1], g))
        mdl.symmetrise(pp[k])
        nav[0:4], nav[4:7], nav[7:10] = q[k], v[k], p[k]
        mdl.correct(nav, dxs)
        q[k, :], v[k, :], p[k, :] = nav[0:4], nav[4:7], nav[7:10]
    return -1


# --- the output track --------------------------------------------------------------------------

# grid ENU from NED: east = north's axis 1, north = axis 0, up = -down (nav.mounting.M_NED_ENU,
# its own inverse), so the rotation of a vector and a covariance is exact: no sums
ENU_AXIS, ENU_SIGN = np.array([1, 0, 2]), np.array([1.0, 1.0, -1.0])


@kernel
def track_rows(q, v, p, cov, start, enu, vel, cov_p, cov_v, rpy, cov_a):  # pragma: no cover
    """ins.make_track's columns in one pass (its numpy form is the reference): grid ENU
    position (``start`` added) and velocity with their covariances, the Z-Y-X Euler angles
    and their covariance J C_psi J^T, J the Euler rates' Jacobian of the attitude error
    (errorstate.euler_jacobian; d(rpy) = J psi)."""
    jac, jc = np.zeros((3, 3)), np.empty((3, 3))
    jac[2, 2] = 1.0
    for k in range(q.shape[0]):
        for i in range(3):
            a, si = ENU_AXIS[i], ENU_SIGN[i]
            enu[k, i] = si * p[k, a] + start[i]
            vel[k, i] = si * v[k, a]
            for j in range(3):
                b, s = ENU_AXIS[j], si * ENU_SIGN[j]
                cov_p[k, i, j] = s * cov[k, a, b]
                cov_v[k, i, j] = s * cov[k, 3 + a, 3 + b]
        mdl.rpy_of(q[k], rpy[k])
        cp, sp = math.cos(rpy[k, 1]), math.sin(rpy[k, 1])
        cy, sy = math.cos(rpy[k, 2]), math.sin(rpy[k, 2])
        jac[0, 0], jac[0, 1] = cy / cp, sy / cp
        jac[1, 0], jac[1, 1] = -sy, cy
        jac[2, 0], jac[2, 1] = cy * sp / cp, sy * sp / cp
        for i in range(3):
            for j in range(3):
                s = 0.0
                for m in range(3):
                    s += jac[i, m] * cov[k, 6 + m, 6 + j]
                jc[i, j] = s
        for i in range(3):
            for j in range(3):
                s = 0.0
                for m in range(3):
                    s += jc[i, m] * jac[j, m]
                cov_a[k, i, j] = s
