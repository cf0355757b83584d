"""Error-state (indirect) INS: the error dynamics, the aiding measurement models, the update.

Local-level NED frame from the start point, flat and non-rotating (spec section 3: no Earth
rate, transport rate or curvature, like the mechanisation in :mod:`.strapdown` and the
simulator). Errors are *estimate minus truth* (Groves, *Principles of GNSS, Inertial and
Multisensor Integrated Navigation*, 2nd ed., ch. 14), with the attitude error ``psi`` a small
rotation of the estimated body frame in NED::

    C_nb_est = (I + [psi x]) C_nb        (Groves sec. 5.6.1, small-angle attitude error)

State layout (``IDX``): position p (3), velocity v (3), attitude psi (3), gyro bias bg (3),
accelerometer bias ba (3), gyro scale factor sg (3), odometer scale factor k (1), compass
deviation-coefficient errors dc (5: A, B, C, D, E of the deviation series), and the error of
the INS's signed forward distance since the start, s (1), that the odometer measures. The
corrected IMU outputs are ``w = (w_meas - bg_est) / (1 + sg_est)`` and ``f = f_meas - ba_est``, so::

    d(dp)/dt  = dv
    d(dv)/dt  = -[f_n x] psi - C_nb dba + C_nb n_a          (Groves sec. 14.2.4, flat Earth)
    d(psi)/dt = -C_nb dbg - C_nb diag(w_b) dsg + C_nb n_g   (Groves sec. 14.2.4)
    d(db)/dt  = -db / tau + n_b                                 (first-order Gauss-Markov)
    d(ds)/dt  = C_bn[0] dv + (C_bn [v_n x])[0] psi               (s = integral of (C_bn v)_x)

The distance state makes the odometer a measurement of distance, not of speed: its reading
errors do not accumulate (an integrated measurement carried by an augmented state, as in
Brown & Hwang, *Introduction to Random Signals and Applied Kalman Filtering*, ch. 9; the
row is the forward body velocity's error, the H of :func:`odometer_speed`, integrated).

Every measurement model below returns ``(dz, H, R)`` with ``dz = h(x_est) - z`` (predicted
minus measured), so ``dz = H dx + noise`` and the estimated error is subtracted
(:func:`correct`). Shapes are documented per function; nothing here imports the framework.
"""

from __future__ import annotations

import math

import numpy as np

# --- the state layout ---------------------------------------------------------------------------

P, V, PSI, BG, BA, SG = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15),
                         slice(15, 18))
K_ODO = 18
DC = slice(19, 24)
S_DIST = 24
N_STATES = 25
IDX = {"p": P, "v": V, "psi": PSI, "bg": BG, "ba": BA, "sg": SG, "k_odo": K_ODO, "dc": DC,
       "s": S_DIST}


def skew(a: np.ndarray) -> np.ndarray:
    """``[a x]`` (3, 3) of a vector (3,)."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


# --- dynamics -----------------------------------------------------------------------------------

def transition(c_nb: np.ndarray, f_n: np.ndarray, w_b: np.ndarray, dt: float,
               tau_g_s: float, tau_a_s: float, vel_n: np.ndarray | None = None) -> np.ndarray:
    """First-order transition matrix ``Phi = I + F dt`` (N_STATES, N_STATES) over ``dt``.

    c_nb : (3, 3) attitude, f_n : (3,) specific force in NED, w_b : (3,) body rate, mean over
    the interval (the interval is a few IMU samples, so F is constant to first order;
    Groves eq. 14.72 / 3.34); vel_n : (3,) the velocity, for the distance row (None: the
    distance error held)."""
    phi = np.eye(N_STATES)
    phi[P, V] = dt * np.eye(3)
    phi[V, PSI] = -dt * skew(f_n)
    phi[V, BA] = -dt * c_nb
    phi[PSI, BG] = -dt * c_nb
    phi[PSI, SG] = -dt * c_nb * w_b[None, :]
    phi[BG, BG] = math.exp(-dt / tau_g_s) * np.eye(3)
    phi[BA, BA] = math.exp(-dt / tau_a_s) * np.eye(3)
    if vel_n is not None:  # ds' = the forward body velocity's error (odometer_speed's H)
        c_bn = c_nb.T
        phi[S_DIST, V] = dt * c_bn[0]
        phi[S_DIST, PSI] = dt * (c_bn @ skew(np.asarray(vel_n, float)))[0]
    return phi


def process_noise(c_nb: np.ndarray, dt: float, arw_rad_per_sqrt_s: float,
                  vrw_mps_per_sqrt_s: np.ndarray | float, gyro_bi_radps: float,
                  tau_g_s: float, accel_bi_mps2: float, tau_a_s: float) -> np.ndarray:
    """Discrete process noise Q (N_STATES, N_STATES) over ``dt`` from the IMU noise model:
    white noise on rate (ARW) and specific force (VRW), rotated into NED, and Gauss-Markov
    biases of steady-state sigma ``*_bi`` (Groves sec. 14.2.6; Gelb, *Applied Optimal
    Estimation*, table 3.8-1: q = 2 sigma^2 / tau)."""
    q = np.zeros((N_STATES, N_STATES))
    vrw2 = np.broadcast_to(np.asarray(vrw_mps_per_sqrt_s, float) ** 2, (3,))
    q[V, V] = (c_nb * vrw2[None, :]) @ c_nb.T * dt
    q[PSI, PSI] = np.eye(3) * arw_rad_per_sqrt_s ** 2 * dt
    q[BG, BG] = np.eye(3) * gyro_bi_radps ** 2 * (1 - math.exp(-2 * dt / tau_g_s))
    q[BA, BA] = np.eye(3) * accel_bi_mps2 ** 2 * (1 - math.exp(-2 * dt / tau_a_s))
    return q


def gap_noise(gap_s: float, accel_sigma_mps2: float, tilt_rate_sigma_radps: float,
              yaw_rate_sigma_radps: float) -> np.ndarray:
    """Process noise Q (N_STATES, N_STATES) of an IMU gap of ``gap_s`` coasted over (attitude
    and velocity held): the vehicle's unknown motion inside it. Its acceleration is white
    over the gap (continuous white-noise acceleration, Bar-Shalom, Li & Kirubarajan 2001,
    sec. 6.2.2) of density q = sigma_a^2 T, so the velocity changes by sigma_a T (1 sigma)
    and the position is not tied to that change (var p | v = sigma_a^2 T^4 / 12)::

        Q_pv = sigma_a^2 T [T^3/3 I, T^2/2 I; T^2/2 I, T I]

    and the attitude by a rate constant over the gap (random constant, Gelb table 3.8-1):
    Q_psi = diag(s_tilt, s_tilt, s_yaw)^2 T^2."""
    q = np.zeros((N_STATES, N_STATES))
    t = gap_s
    q[0:6, 0:6] = accel_sigma_mps2 ** 2 * t * np.block(
        [[t ** 3 / 3 * np.eye(3), t ** 2 / 2 * np.eye(3)],
         [t ** 2 / 2 * np.eye(3), t * np.eye(3)]])
    q[PSI, PSI] = np.diag([tilt_rate_sigma_radps, tilt_rate_sigma_radps,
                           yaw_rate_sigma_radps]) ** 2 * t * t
    return q



def gap_distance_noise(gap_s: float, accel_sigma_mps2: float, fwd_n: np.ndarray) -> np.ndarray:
    """The distance state's part of :func:`gap_noise`: coasting, the INS's forward distance
    moves as its position along the forward axis fwd_n (3,) (the body x axis in NED), so the
    gap's unknown motion enters s as it enters p along fwd_n: var s = sigma_a^2 T^4 / 3,
    cov(s, p) = fwd_n var s, cov(s, v) = fwd_n sigma_a^2 T^3 / 2."""
    q = np.zeros((N_STATES, N_STATES))
    a2, t = accel_sigma_mps2 ** 2, gap_s
    u = np.asarray(fwd_n, float)
    q[S_DIST, S_DIST] = a2 * t ** 4 / 3
    q[S_DIST, P] = q[P, S_DIST] = u * a2 * t ** 4 / 3
    q[S_DIST, V] = q[V, S_DIST] = u * a2 * t ** 3 / 2
    return q


# --- the update ---------------------------------------------------------------------------------

def update(cov: np.ndarray, dz: np.ndarray, h: np.ndarray, r: np.ndarray, gate: float
           ) -> tuple[np.ndarray | None, np.ndarray, float]:
    """One Kalman update of the error state, with a Mahalanobis gate.

    cov : (n, n) prior covariance, dz : (m,) predicted minus measured, h : (m, n), r : (m, m)
    gate : the largest accepted NIS ``dz^T S^-1 dz`` (a chi-square quantile)
    Returns ``(dx (n,) or None when rejected, posterior covariance, NIS)``::

        S = H P H^T + R,  K = P H^T S^-1,  dx = K dz,  P+ = P - K S K^T

    (Groves sec. 3.2.2; Bar-Shalom, Li & Kirubarajan 2001, eq. 5.2.3-15), symmetrised. The
    measurements have m <= 3 rows, so S is inverted directly.
    """
    pht = cov @ h.T
    s = h @ pht + r
    try:
        s_inv = np.linalg.inv(s) if len(dz) > 1 else 1.0 / s
    except np.linalg.LinAlgError:
        return None, cov, math.inf
    nis = float(dz @ s_inv @ dz)
    if not nis <= gate or nis < 0:
        return None, cov, nis
    k = pht @ s_inv
    cov = cov - k @ pht.T
    return k @ dz, 0.5 * (cov + cov.T), nis



def correct(q_nb: np.ndarray, vel_n: np.ndarray, pos_n: np.ndarray, dx: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feed the estimated errors back into the navigation solution (closed loop; Groves
    sec. 14.1.1): ``p -= dp``, ``v -= dv``, ``C_nb <- (I - [psi x]) C_nb`` as the exact
    rotation ``q_nb <- q(-psi) (x) q_nb``. q_nb : (4,) [w, x, y, z]."""
    psi = dx[PSI]
    angle = math.sqrt(float(psi @ psi))
    half = 0.5 * angle
    s = 0.5 if angle < 1e-12 else math.sin(half) / angle
    dq = np.array([math.cos(half), -psi[0] * s, -psi[1] * s, -psi[2] * s])
    w0, x0, y0, z0 = dq
    w1, x1, y1, z1 = q_nb
    q = np.array([w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1, w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
                  w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1, w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1])
    return q / math.sqrt(float(q @ q)), vel_n - dx[V], pos_n - dx[P]


# --- measurement models -------------------------------------------------------------------------
# Each: (dz (m,), H (m, N_STATES), R (m, m)); dz = predicted - measured.

def zero_velocity(vel_n: np.ndarray, sigma_mps: float):
    """ZUPT: the vehicle stands, v_n = 0 (Groves sec. 15.4.1; Foxlin 2005). H = [0 I 0 ...]."""
    h = np.zeros((3, N_STATES))
    h[:, V] = np.eye(3)
    return vel_n.copy(), h, np.eye(3) * sigma_mps ** 2


def zero_rate(gyro_mean_radps: np.ndarray, gyro_bias_est: np.ndarray, sigma_radps: float):
    """Zero angular rate at standstill: the mean raw gyro output is its bias (Groves sec.
    15.4.1). Predicted bg_est, measured mean output: dz = dbg + noise. H = [.. I (bg) ..]."""
    h = np.zeros((3, N_STATES))
    h[:, BG] = np.eye(3)
    return gyro_bias_est - gyro_mean_radps, h, np.eye(3) * sigma_radps ** 2


def levelling(c_nb: np.ndarray, f_b_mean: np.ndarray, gravity_mps2: float, sigma_mps2: float):
    """Levelling at rest: the corrected specific force is -C_bn g_n (Groves sec. 5.6.2).

    With C_nb_est = (I + [psi x]) C_nb: -C_bn_est g = f_b - C_bn [g x] psi, so
    dz = -C_bn_est g - f_b_meas = -C_bn [g x] psi + dba; H_psi = -C_bn [g_n x], H_ba = I."""
    g_n = np.array([0.0, 0.0, gravity_mps2])
    h = np.zeros((3, N_STATES))
    h[:, PSI] = -c_nb.T @ skew(g_n)
    h[:, BA] = np.eye(3)
    return -c_nb.T @ g_n - f_b_mean, h, np.eye(3) * sigma_mps2 ** 2


def non_holonomic(c_nb: np.ndarray, vel_n: np.ndarray, sigma_mps: float):
    """No lateral and no vertical velocity of the body (a wheeled vehicle, a crawler in a
    pipe; Groves sec. 15.4.2; Sukkarieh 2000). v_b = C_bn v_n; with the psi error
    v_b_est = v_b + C_bn dv + C_bn [v_n x] psi. Rows y and z; measured 0."""
    c_bn = c_nb.T
    h = np.zeros((2, N_STATES))
    h[:, V] = c_bn[1:]
    h[:, PSI] = (c_bn @ skew(vel_n))[1:]
    return (c_bn @ vel_n)[1:], h, np.eye(2) * sigma_mps ** 2


def odometer_speed(c_nb: np.ndarray, vel_n: np.ndarray, speed_ins_mps: float,
                   speed_meas_mps: float, k_est: float, sigma_mps: float):
    """Odometer / distance increment as the mean forward speed over its interval (Groves
    sec. 15.4.3): the odometer reads (1 + k) times the distance; predicted (1 + k_est) times
    the INS's mean forward body speed over the same interval, measured distance / interval.
    The Jacobian is that of the forward body velocity at the update (errors vary slowly):
    H_v = (1 + k) C_bn[0], H_psi = (1 + k) (C_bn [v_n x])[0], H_k = forward speed."""
    c_bn = c_nb.T
    h = np.zeros((1, N_STATES))
    h[0, V] = (1 + k_est) * c_bn[0]
    h[0, PSI] = (1 + k_est) * (c_bn @ skew(vel_n))[0]
    h[0, K_ODO] = speed_ins_mps
    return (np.array([(1 + k_est) * speed_ins_mps - speed_meas_mps]), h,
            np.array([[sigma_mps ** 2]]))


def odometer_distance(s_ins_m: float, d_meas_m: float, k_est: float, sigma_m: float):
    """Odometer distance since its first reading: it reads (1 + k) times the distance
    driven (signed: reversing counts down); predicted (1 + k_est) times the INS's signed
    forward distance over the same time (module docstring: the distance state).
    H_s = 1 + k, H_k = the INS distance. sigma_m: one reading's error (quantisation, timing)."""
    h = np.zeros((1, N_STATES))
    h[0, S_DIST] = 1 + k_est
    h[0, K_ODO] = s_ins_m
    return (np.array([(1 + k_est) * s_ins_m - d_meas_m]), h, np.array([[sigma_m ** 2]]))


def body_velocity(c_nb: np.ndarray, vel_n: np.ndarray, vel_meas_b: np.ndarray, k_est: float,
                  sigma_mps: float):
    """A body velocity (wheel odometry's twist: forward, lateral, vertical): the rows of
    :func:`odometer_speed` (forward, read (1 + k) times long) and :func:`non_holonomic`
    (lateral, vertical) with the twist measured instead of zero. v_b = C_bn v_n."""
    c_bn = c_nb.T
    v_b = c_bn @ vel_n
    h = np.zeros((3, N_STATES))
    h[:, V] = c_bn
    h[:, PSI] = c_bn @ skew(vel_n)
    h[0] *= 1 + k_est
    h[0, K_ODO] = v_b[0]
    pred = np.array([(1 + k_est) * v_b[0], v_b[1], v_b[2]])
    return pred - vel_meas_b, h, np.eye(3) * sigma_mps ** 2


def euler_jacobian(rpy_rad: np.ndarray) -> np.ndarray:
    """d(roll, pitch, yaw) / d(psi), (3, 3): the inverse of the map from Z-Y-X Euler angle
    increments to a NED rotation, omega_n = [[cy cp, -sy, 0], [sy cp, cy, 0], [-sp, 0, 1]]
    (d roll, d pitch, d yaw) (Titterton & Weston, 2nd ed., sec. 3.6.3.3, Euler rates)."""
    _, p, y = rpy_rad
    cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy / cp, sy / cp, 0.0], [-sy, cy, 0.0], [cy * sp / cp, sy * sp / cp, 1.0]])


def deviation_basis(heading_rad: float) -> np.ndarray:
    """d deviation / d(A, B, C, D, E) at a compass heading: (1, sin h, cos h, sin 2h, cos 2h)
    (spec 5, the deviation series)."""
    return np.array([1.0, math.sin(heading_rad), math.cos(heading_rad),
                     math.sin(2 * heading_rad), math.cos(2 * heading_rad)])


def compass_heading(rpy_rad: np.ndarray, grid_bearing_rad: float, magnetic_heading_rad: float,
                    mount_yaw_rad: float, sigma_rad: float):
    """Compass: the corrected grid bearing equals the body yaw plus the compass mounting yaw.

    The bearing holds the calibration's deviation, whose coefficient errors dc (estimate
    minus truth) are states: the reading is the magnetic heading minus the true deviation,
    so the corrected bearing is yaw + mount + basis(h) dc + noise, and
    dz = (yaw_est + mount) - bearing = H_psi psi - basis(h) dc.
    H_psi is the yaw row of :func:`euler_jacobian`."""
    h = np.zeros((1, N_STATES))
    h[0, PSI] = euler_jacobian(rpy_rad)[2]
    h[0, DC] = -deviation_basis(magnetic_heading_rad)
    dz = math.remainder(rpy_rad[2] + mount_yaw_rad - grid_bearing_rad, 2 * math.pi)
    return np.array([dz]), h, np.array([[sigma_rad ** 2]])


def heading_prior(rpy_rad: np.ndarray, heading_rad: float, sigma_rad: float):
    """A typed-in start heading, as a yaw measurement with its own sigma."""
    h = np.zeros((1, N_STATES))
    h[0, PSI] = euler_jacobian(rpy_rad)[2]
    dz = math.remainder(rpy_rad[2] - heading_rad, 2 * math.pi)
    return np.array([dz]), h, np.array([[sigma_rad ** 2]])


def inclinometer(rpy_rad: np.ndarray, bank_rad: float, elevation_rad: float,
                 sigma_rad: float):
    """Inclinometer bank and elevation: the body roll and pitch (rows 0, 1 of
    :func:`euler_jacobian`)."""
    h = np.zeros((2, N_STATES))
    h[:, PSI] = euler_jacobian(rpy_rad)[:2]
    dz = np.array([math.remainder(rpy_rad[0] - bank_rad, 2 * math.pi), rpy_rad[1] - elevation_rad])
    return dz, h, np.eye(2) * sigma_rad ** 2


def attitude_fix(rpy_rad: np.ndarray, rpy_meas_rad: np.ndarray, sigma_rad: np.ndarray):
    """An AHRS's body roll, pitch and yaw (all rows of :func:`euler_jacobian`); sigma_rad (3,)
    per angle. Angles wrapped to +-pi."""
    h = np.zeros((3, N_STATES))
    h[:, PSI] = euler_jacobian(rpy_rad)
    dz = np.remainder(np.asarray(rpy_rad, float) - rpy_meas_rad + math.pi, 2 * math.pi) - math.pi
    return dz, h, np.diag(np.asarray(sigma_rad, float) ** 2)


def position_fix(pos_n: np.ndarray, c_nb: np.ndarray, lever_b: np.ndarray,
                 fix_n: np.ndarray, sigma_n: np.ndarray):
    """A position fix of a point at ``lever_b`` (body frame) from the body origin: a known
    point, a GNSS antenna (Groves sec. 14.3.1, lever arm): p_est + C_nb_est l; with the psi error
    C_nb_est l = C_nb l + [psi x] C_nb l, so H_p = I, H_psi = -[(C_nb l) x].
    sigma_n : (3,) per NED axis; an infinite sigma leaves that axis out."""
    use = np.isfinite(sigma_n)
    arm = c_nb @ lever_b
    h = np.zeros((3, N_STATES))
    h[:, P] = np.eye(3)
    h[:, PSI] = -skew(arm)
    dz = pos_n + arm - fix_n
    return dz[use], h[use], np.diag(np.asarray(sigma_n, float)[use] ** 2)


def velocity_fix(vel_n: np.ndarray, vel_meas_n: np.ndarray, sigma_mps: float):
    """A velocity fix (GNSS Doppler) of the body origin in NED: H_v = I."""
    h = np.zeros((3, N_STATES))
    h[:, V] = np.eye(3)
    return vel_n - vel_meas_n, h, np.eye(3) * sigma_mps ** 2


# --- smoothing ----------------------------------------------------------------------------------

def rts_error_state(phi: np.ndarray, cov_prior: np.ndarray, cov_post: np.ndarray,
                    dx_applied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rauch-Tung-Striebel smoother over a closed-loop error-state forward pass.

    phi : (n, N, N), phi[k] takes epoch k to k + 1 (phi[-1] unused); any N
    cov_prior : (n, N, N) before the updates of epoch k; cov_post : (n, N, N) after them
    dx_applied : (n, N) the errors estimated and fed back at epoch k
    Returns ``(dx_s (n, N), cov_s (n, N, N))``: the smoothed errors *of the corrected
    (posterior) solution* at each epoch, to be subtracted from it, and their covariance.

    After feedback the filtered error is 0 at every epoch, so (Rauch, Tung & Striebel
    1965; Simon, *Optimal State Estimation*, eq. 9.78; the closed-loop form as in pyins)::

        A_k = P+_k Phi_k^T (P-_k+1)^-1
        dx_s_k = A_k (dx_s_k+1 + dx_applied_k+1)       (k+1's smoothed error of its prior)
        P_s_k = P+_k + A_k (P_s_k+1 - P-_k+1) A_k^T
    """
    n = len(phi)
    if cov_prior.shape != phi.shape or cov_post.shape != phi.shape or \
            dx_applied.shape != phi.shape[:2]:
        raise ValueError(f"phi, cov_prior, cov_post must share the shape (n, N, N) and "
                         f"dx_applied be (n, N); got {phi.shape}, {cov_prior.shape}, "
                         f"{cov_post.shape}, {dx_applied.shape}")
    dx_s = np.zeros(dx_applied.shape)
    cov_s = np.empty_like(cov_post)
    cov_s[-1] = cov_post[-1]
    for k in range(n - 2, -1, -1):
        pf = phi[k] @ cov_post[k]                     # Phi P+  (so A = (P- ^-1 Phi P+)^T)
        chol = np.linalg.cholesky(cov_prior[k + 1])
        a = np.linalg.solve(chol.T, np.linalg.solve(chol, pf)).T
        dx_s[k] = a @ (dx_s[k + 1] + dx_applied[k + 1])
        c = cov_post[k] + a @ (cov_s[k + 1] - cov_prior[k + 1]) @ a.T
        cov_s[k] = 0.5 * (c + c.T)
    return dx_s, cov_s
