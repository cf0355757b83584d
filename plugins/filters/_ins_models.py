"""The INS error model in the form the compiled epoch loop (:mod:`._ins_loop`) calls.

The same equations as :mod:`ns1002_core.nav.errorstate` (which has them in matrix form, with
their sources, and is the reference the tests hold these to), written over scalars and
preallocated arrays so numba compiles them: no allocation per epoch. State layout as there:
p 0:3, v 3:6, psi 6:9, bg 9:12, ba 12:15, sg 15:18, k_odo 18, dc 19:24, s 24.

Every measurement model fills ``dz (3,)``, ``h (3, 24)`` and the diagonal of R, ``r (3,)``,
in its first ``m`` rows and returns ``m``; ``dz`` is predicted minus measured.
"""

from __future__ import annotations

import math

import numpy as np

from ns1002_plugins.filters._jit import kernel

N = 25
TWO_PI = 2.0 * math.pi


@kernel
def c_nb_of(q, c):  # pragma: no cover - compiled
    """C_nb (3, 3) of the quaternion q [w, x, y, z] into c (Groves eq. 2.34)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    c[0, 0] = w * w + x * x - y * y - z * z
    c[0, 1] = 2 * (x * y - w * z)
    c[0, 2] = 2 * (x * z + w * y)
    c[1, 0] = 2 * (x * y + w * z)
    c[1, 1] = w * w - x * x + y * y - z * z
    c[1, 2] = 2 * (y * z - w * x)
    c[2, 0] = 2 * (x * z - w * y)
    c[2, 1] = 2 * (y * z + w * x)
    c[2, 2] = w * w - x * x - y * y + z * z


@kernel
def rpy_of(q, out):  # pragma: no cover - compiled
    """Z-Y-X Euler angles of q into out (3,) (rotation.euler_from_quat)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    c31 = min(max(2 * (x * z - w * y), -1.0), 1.0)
    out[0] = math.atan2(2 * (y * z + w * x), w * w - x * x - y * y + z * z)
    out[1] = -math.asin(c31)
    out[2] = math.atan2(2 * (x * y + w * z), w * w + x * x - y * y - z * z)


@kernel
def wrap(a):  # pragma: no cover - compiled
    """a wrapped to [-pi, pi] (math.remainder(a, 2 pi) to round-off)."""
    return a - TWO_PI * math.floor(a / TWO_PI + 0.5)


# --- dynamics (errorstate.transition / process_noise) ------------------------------------------

@kernel
def transition(phi, c, f_n, w_b, dt, tau_s):  # pragma: no cover - compiled
    """Phi = I + F dt into phi (24, 24) (Groves sec. 14.2.4, flat Earth; eq. 14.72)."""
    phi[:, :] = 0.0
    for i in range(N):
        phi[i, i] = 1.0
    e = math.exp(-dt / tau_s)
    for i in range(3):
        phi[i, 3 + i] = dt                                   # dp' = dv
        phi[9 + i, 9 + i] = e                                # Gauss-Markov biases
        phi[12 + i, 12 + i] = e
        for j in range(3):
            phi[3 + i, 12 + j] = -dt * c[i, j]                # dv' = -C dba
            phi[6 + i, 9 + j] = -dt * c[i, j]                 # psi' = -C dbg
            phi[6 + i, 15 + j] = -dt * c[i, j] * w_b[j]       # psi' = -C diag(w) dsg
    # dv' = -[f_n x] psi
    phi[3, 7], phi[3, 8] = dt * f_n[2], -dt * f_n[1]
    phi[4, 6], phi[4, 8] = -dt * f_n[2], dt * f_n[0]
    phi[5, 6], phi[5, 7] = dt * f_n[1], -dt * f_n[0]


@kernel
def add_process_noise(cov, c, dt, arw, vrw, gyro_bi, accel_bi, tau_s):  # pragma: no cover
    """cov += Q over dt: white rate and specific-force noise (ARW, VRW, rotated into NED)
    and Gauss-Markov biases, q = sigma^2 (1 - exp(-2 dt / tau)) (Groves sec. 14.2.6; Gelb
    table 3.8-1). C diag(vrw^2) C^T = vrw^2 I for a scalar VRW."""
    g = gyro_bi * gyro_bi * (1 - math.exp(-2 * dt / tau_s))
    a = accel_bi * accel_bi * (1 - math.exp(-2 * dt / tau_s))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for m in range(3):
                s += c[i, m] * c[j, m]
            cov[3 + i, 3 + j] += s * vrw * vrw * dt
        cov[6 + i, 6 + i] += arw * arw * dt
        cov[9 + i, 9 + i] += g
        cov[12 + i, 12 + i] += a


@kernel
def add_gap_noise(cov, gap_s, accel_sigma, tilt_rate_sigma, yaw_rate_sigma):  # pragma: no cover
    """cov += Q of an IMU gap coasted over (errorstate.gap_noise): per axis, a white
    acceleration of density s^2 T over T gives var p = s^2 T^4/3, cov p v = s^2 T^3/2,
    var v = s^2 T^2; an unknown constant rate var psi = s_w^2 T^2."""
    a2, t = accel_sigma * accel_sigma, gap_s
    for i in range(3):
        cov[i, i] += a2 * t ** 4 / 3
        cov[i, 3 + i] += a2 * t ** 3 / 2
        cov[3 + i, i] += a2 * t ** 3 / 2
        cov[3 + i, 3 + i] += a2 * t * t
    cov[6, 6] += (tilt_rate_sigma * t) ** 2
    cov[7, 7] += (tilt_rate_sigma * t) ** 2
    cov[8, 8] += (yaw_rate_sigma * t) ** 2


@kernel
def add_gap_distance_noise(cov, gap_s, accel_sigma, c):  # pragma: no cover - compiled
    """cov += the distance state's part of an IMU gap's Q (errorstate.gap_distance_noise),
    the forward axis u = C_nb[:, 0]."""
    a2, t = accel_sigma * accel_sigma, gap_s
    cov[24, 24] += a2 * t ** 4 / 3
    for i in range(3):
        u = c[i, 0]
        cov[24, i] += u * a2 * t ** 4 / 3
        cov[i, 24] += u * a2 * t ** 4 / 3
        cov[24, 3 + i] += u * a2 * t ** 3 / 2
        cov[3 + i, 24] += u * a2 * t ** 3 / 2


@kernel
def sparse_of(phi, rows, cols, vals):  # pragma: no cover - compiled
    """The entries of Phi - I that are not zero (a few dozen of 576) into rows, cols, vals
    (each (N * N,)); returns their number."""
    n = 0
    for i in range(N):
        for j in range(N):
            v = phi[i, j] - 1.0 if i == j else phi[i, j]
            if v != 0.0:
                rows[n], cols[n], vals[n] = i, j, v
                n += 1
    return n


@kernel
def propagate(cov, phi, work, rows, cols, vals):  # pragma: no cover - compiled
    """cov <- Phi cov Phi^T in place (Groves eq. 3.15; Q is added after). Phi is the
    identity plus a few blocks (:func:`transition`), so with E = Phi - I:
    work = cov + E cov, then cov = work + work E^T: about 2 x 24 x (entries of E) products
    instead of 2 x 24^3."""
    n = sparse_of(phi, rows, cols, vals)
    work[:, :] = cov
    for e in range(n):
        i, m, v = rows[e], cols[e], vals[e]
        for j in range(N):
            work[i, j] += v * cov[m, j]
    cov[:, :] = work
    for e in range(n):
        j, m, v = rows[e], cols[e], vals[e]
        for i in range(N):
            cov[i, j] += v * work[i, m]


@kernel
def symmetrise(cov):  # pragma: no cover - compiled
    for i in range(N):
        for j in range(i + 1, N):
            s = 0.5 * (cov[i, j] + cov[j, i])
            cov[i, j] = s
            cov[j, i] = s


@kernel
def symmetrise_upper(cov):  # pragma: no cover - compiled
    """The lower triangle of cov set to its upper one."""
    for i in range(N):
        for j in range(i + 1, N):
            cov[j, i] = cov[i, j]


@kernel
def inverse(s, m, out):  # pragma: no cover - compiled
    """The inverse of the symmetric m x m (m <= 3) leading block of s into out, by its
    adjugate (Cramer's rule); False when singular."""
    if m == 1:
        det = s[0, 0]
        if det == 0.0 or not math.isfinite(det):
            return False
        out[0, 0] = 1.0 / det
        return True
    if m == 2:
        det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
        if det == 0.0 or not math.isfinite(det):
            return False
        out[0, 0], out[1, 1] = s[1, 1] / det, s[0, 0] / det
        out[0, 1], out[1, 0] = -s[0, 1] / det, -s[1, 0] / det
        return True
    c00 = s[1, 1] * s[2, 2] - s[1, 2] * s[2, 1]
    c01 = s[1, 2] * s[2, 0] - s[1, 0] * s[2, 2]
    c02 = s[1, 0] * s[2, 1] - s[1, 1] * s[2, 0]
    det = s[0, 0] * c00 + s[0, 1] * c01 + s[0, 2] * c02
    if det == 0.0 or not math.isfinite(det):
        return False
    out[0, 0], out[1, 0], out[2, 0] = c00 / det, c01 / det, c02 / det
    out[0, 1] = (s[0, 2] * s[2, 1] - s[0, 1] * s[2, 2]) / det
    out[1, 1] = (s[0, 0] * s[2, 2] - s[0, 2] * s[2, 0]) / det
    out[2, 1] = (s[0, 1] * s[2, 0] - s[0, 0] * s[2, 1]) / det
    out[0, 2] = (s[0, 1] * s[1, 2] - s[0, 2] * s[1, 1]) / det
    out[1, 2] = (s[0, 2] * s[1, 0] - s[0, 0] * s[1, 2]) / det
    out[2, 2] = (s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]) / det
    return True


# --- the update (errorstate.update) ------------------------------------------------------------

@kernel
def update(cov, dz, h, r, m, gate, dx, pht):  # pragma: no cover - compiled
    """One gated Kalman update in place: S = H P H^T + R, NIS = dz^T S^-1 dz; accepted when
    0 <= NIS <= gate: K = P H^T S^-1, dx = K dz, P <- P - K S K^T, symmetrised (Groves sec.
    3.2.2; Bar-Shalom et al. eq. 5.2.3-15). pht (24, 3) is work space. Returns the NIS
    (inf when S is singular); dx is filled only when accepted."""
    for i in range(N):
        for a in range(m):
            s = 0.0
            for j in range(N):
                s += cov[i, j] * h[a, j]
            pht[i, a] = s
    sm = np.zeros((3, 3))
    for a in range(m):
        for b in range(m):
            s = r[a] if a == b else 0.0
            for j in range(N):
                s += h[a, j] * pht[j, b]
            sm[a, b] = s
    s_inv = np.zeros((3, 3))
    if not inverse(sm, m, s_inv):
        return math.inf
    nis = 0.0
    for a in range(m):
        for b in range(m):
            nis += dz[a] * s_inv[a, b] * dz[b]
    if not nis <= gate or nis < 0:
        return nis
    k = np.empty((N, 3))
    for i in range(N):
        for b in range(m):
            s = 0.0
            for a in range(m):
                s += pht[i, a] * s_inv[a, b]
            k[i, b] = s
    for i in range(N):
        s = 0.0
        for a in range(m):
            s += k[i, a] * dz[a]
        dx[i] = s
    for i in range(N):
        for j in range(N):
            s = 0.0
            for a in range(m):
                s += k[i, a] * pht[j, a]
            cov[i, j] -= s
    symmetrise(cov)
    return nis


@kernel
def correct(nav, dx):  # pragma: no cover - compiled
    """Closed-loop feedback into the navigation state (errorstate.correct): p -= dp,
    v -= dv, q <- q(-psi) (x) q (Groves sec. 14.1.1)."""
    px, py, pz = dx[6], dx[7], dx[8]
    angle = math.sqrt(px * px + py * py + pz * pz)
    half = 0.5 * angle
    s = 0.5 if angle < 1e-12 else math.sin(half) / angle
    w0, x0, y0, z0 = math.cos(half), -px * s, -py * s, -pz * s
    w1, x1, y1, z1 = nav[0], nav[1], nav[2], nav[3]
    qw = w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1
    qx = w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1
    qy = w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1
    qz = w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    nav[0], nav[1], nav[2], nav[3] = qw / norm, qx / norm, qy / norm, qz / norm
    for i in range(3):
        nav[4 + i] -= dx[3 + i]
        nav[7 + i] -= dx[i]


# --- measurement models (errorstate.*, same names) ---------------------------------------------

@kernel
def _clear(h, m):  # pragma: no cover - compiled
    for a in range(m):
        for j in range(N):
            h[a, j] = 0.0


@kernel
def zero_velocity(vel_n, sigma_mps, dz, h, r):  # pragma: no cover - compiled
    """ZUPT, v_n = 0 (Groves sec. 15.4.1): H_v = I."""
    _clear(h, 3)
    for a in range(3):
        dz[a] = vel_n[a]
        h[a, 3 + a] = 1.0
        r[a] = sigma_mps * sigma_mps
    return 3


@kernel
def zero_rate(gyro_mean_radps, gyro_bias_est, sigma_radps, dz, h, r):  # pragma: no cover
    """Zero angular rate at standstill (Groves sec. 15.4.1): dz = bg_est - mean rate,
    H_bg = I."""
    _clear(h, 3)
    for a in range(3):
        dz[a] = gyro_bias_est[a] - gyro_mean_radps[a]
        h[a, 9 + a] = 1.0
        r[a] = sigma_radps * sigma_radps
    return 3


@kernel
def levelling(c, f_b_mean, gravity_mps2, sigma_mps2, dz, h, r):  # pragma: no cover
    """Levelling at rest (Groves sec. 5.6.2): dz = -C_bn g_n - f_b; H_psi = -C_bn [g_n x],
    H_ba = I. With g_n = (0, 0, g): C_bn [g x] has columns (g C_bn[:, 1], -g C_bn[:, 0], 0)."""
    _clear(h, 3)
    g = gravity_mps2
    for a in range(3):
        # C_bn = C^T: C_bn[a, j] = c[j, a]
        dz[a] = -c[2, a] * g - f_b_mean[a]
        h[a, 6] = -g * c[1, a]
        h[a, 7] = g * c[0, a]
        h[a, 12 + a] = 1.0
        r[a] = sigma_mps2 * sigma_mps2
    return 3


@kernel
def _body_velocity_rows(c, vel_n, scale, row, h, a):  # pragma: no cover - compiled
    """Row ``a`` of H for the body-axis-``row`` velocity: scale (C_bn[row], (C_bn [v x])[row])
    in the v and psi columns (Groves sec. 15.4.2)."""
    cb0, cb1, cb2 = c[0, row], c[1, row], c[2, row]   # C_bn[row, :]
    h[a, 3], h[a, 4], h[a, 5] = scale * cb0, scale * cb1, scale * cb2
    # (C_bn [v x])[row] = C_bn[row] x-product: [v x] columns
    h[a, 6] = scale * (cb1 * vel_n[2] - cb2 * vel_n[1])
    h[a, 7] = scale * (cb2 * vel_n[0] - cb0 * vel_n[2])
    h[a, 8] = scale * (cb0 * vel_n[1] - cb1 * vel_n[0])
    return cb0 * vel_n[0] + cb1 * vel_n[1] + cb2 * vel_n[2]


@kernel
def distance_row(phi, c, vel_n, dt):  # pragma: no cover - compiled
    """The distance error's row of Phi (errorstate.transition with vel_n): ds' = the
    forward body velocity's error, dt (C_bn[0], (C_bn [v x])[0]) in the v and psi columns."""
    _body_velocity_rows(c, vel_n, dt, 0, phi, 24)


@kernel
def non_holonomic(c, vel_n, sigma_mps, dz, h, r):  # pragma: no cover - compiled
    """No lateral, no vertical body velocity (Groves sec. 15.4.2): rows y, z of
    v_b = C_bn v_n; H_v = C_bn[1:], H_psi = (C_bn [v_n x])[1:]."""
    _clear(h, 2)
    for a in range(2):
        dz[a] = _body_velocity_rows(c, vel_n, 1.0, a + 1, h, a)
        r[a] = sigma_mps * sigma_mps
    return 2


@kernel
def odometer_speed(c, vel_n, speed_ins_mps, speed_meas_mps, k_est, sigma_mps,
                   dz, h, r):  # pragma: no cover - compiled
    """Odometer mean forward speed (Groves sec. 15.4.3): dz = (1 + k) speed_ins - measured;
    H_v, H_psi = (1 + k) (C_bn[0], (C_bn [v x])[0]), H_k = speed_ins."""
    _clear(h, 1)
    _body_velocity_rows(c, vel_n, 1.0 + k_est, 0, h, 0)
    h[0, 18] = speed_ins_mps
    dz[0] = (1 + k_est) * speed_ins_mps - speed_meas_mps
    r[0] = sigma_mps * sigma_mps
    return 1


@kernel
def odometer_distance(s_ins_m, d_meas_m, k_est, sigma_m, dz, h, r):  # pragma: no cover
    """Odometer distance since its first reading (errorstate.odometer_distance):
    dz = (1 + k) s_ins - measured, H_s = 1 + k, H_k = s_ins."""
    _clear(h, 1)
    h[0, 24] = 1.0 + k_est
    h[0, 18] = s_ins_m
    dz[0] = (1 + k_est) * s_ins_m - d_meas_m
    r[0] = sigma_m * sigma_m
    return 1


@kernel
def _yaw_row(rpy, h, a):  # pragma: no cover - compiled
    """Row a of H_psi: the yaw row of errorstate.euler_jacobian (Titterton & Weston 3.6.3.3)."""
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    h[a, 6], h[a, 7], h[a, 8] = cy * sp / cp, sy * sp / cp, 1.0


@kernel
def compass_heading(rpy, grid_bearing_rad, magnetic_heading_rad, mount_yaw_rad, sigma_rad,
                    dz, h, r):  # pragma: no cover - compiled
    """Compass (errorstate.compass_heading): dz = yaw + mount - bearing (wrapped),
    H_psi = the yaw row, H_dc = -(1, sin h, cos h, sin 2h, cos 2h) (spec 5)."""
    _clear(h, 1)
    _yaw_row(rpy, h, 0)
    mh = magnetic_heading_rad
    h[0, 19], h[0, 20], h[0, 21] = -1.0, -math.sin(mh), -math.cos(mh)
    h[0, 22], h[0, 23] = -math.sin(2 * mh), -math.cos(2 * mh)
    dz[0] = wrap(rpy[2] + mount_yaw_rad - grid_bearing_rad)
    r[0] = sigma_rad * sigma_rad
    return 1


@kernel
def heading_prior(rpy, heading_rad, sigma_rad, dz, h, r):  # pragma: no cover - compiled
    """A typed-in start heading as a yaw measurement."""
    _clear(h, 1)
    _yaw_row(rpy, h, 0)
    dz[0] = wrap(rpy[2] - heading_rad)
    r[0] = sigma_rad * sigma_rad
    return 1


@kernel
def inclinometer(rpy, bank_rad, elevation_rad, sigma_rad, dz, h, r):  # pragma: no cover
    """Bank and elevation: roll and pitch rows of errorstate.euler_jacobian."""
    _clear(h, 2)
    cp = math.cos(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    h[0, 6], h[0, 7] = cy / cp, sy / cp
    h[1, 6], h[1, 7] = -sy, cy
    dz[0] = wrap(rpy[0] - bank_rad)
    dz[1] = rpy[1] - elevation_rad
    r[0] = r[1] = sigma_rad * sigma_rad
    return 2


@kernel
def position_fix(pos_n, c, lever_b, fix_n, sigma_n, dz, h, r):  # pragma: no cover
    """A position fix of the point at lever_b (Groves sec. 14.3.1): dz = p + C l - fix,
    H_p = I, H_psi = -[(C l) x]; axes with an infinite sigma are left out."""
    arm = np.empty(3)
    for i in range(3):
        arm[i] = c[i, 0] * lever_b[0] + c[i, 1] * lever_b[1] + c[i, 2] * lever_b[2]
    m = 0
    for i in range(3):
        if not math.isfinite(sigma_n[i]):
            continue
        for j in range(N):
            h[m, j] = 0.0
        h[m, i] = 1.0
        # -[arm x] row i
        if i == 0:
            h[m, 7], h[m, 8] = arm[2], -arm[1]
        elif i == 1:
            h[m, 6], h[m, 8] = -arm[2], arm[0]
        else:
            h[m, 6], h[m, 7] = arm[1], -arm[0]
        dz[m] = pos_n[i] + arm[i] - fix_n[i]
        r[m] = sigma_n[i] * sigma_n[i]
        m += 1
    return m
