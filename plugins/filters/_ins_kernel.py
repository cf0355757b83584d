"""The INS filter's inner loop: strapdown mechanisation of a block of IMU samples.

The same equations as :func:`ns1002_core.nav.strapdown.mechanise` (spec section 4: the
rate between two samples is their mean, the attitude update is the exact quaternion of the
rotation vector, velocity and position by the trapezoidal rule; Groves 2nd ed. sec. 5.3-5.5),
written as a scalar loop so numba compiles it (:mod:`._jit`), because the filter stops every
few samples to correct the solution. The corrections are applied to the raw samples here:
``w = (w_raw - bg) / (1 + sg)``, ``f = f_raw - ba`` (body frame).

A sample interval longer than ``gap_s`` is an IMU gap (a dropout): nothing is known of the
rate and force inside it, so the solution coasts across it (attitude and velocity held,
position advanced by the velocity) instead of integrating the two samples around it as if
the motion were smooth; the filter adds the vehicle's possible motion over the gap to the
covariance (errorstate.gap_noise, docs/estimator.md "IMU gaps").
"""

from __future__ import annotations

import math

import numpy as np

from ns1002_plugins.filters._jit import jit

# The scalars of the filter's state between epochs, one float64 array shared by the numpy
# methods of ins.InsForward (as attributes) and the compiled loop (:mod:`._ins_loop`): the
# last tick, the signed forward distance, the last turn, the heading prior done, the sample
# after the last ZARU window, the start of the final standstill (nan: moving), the read
# pointers of heading, distance, fixes, levelling, the last odometer update (t, s, reading,
# valid) and fix (t, s, index, valid), the odometer scale factor, the epochs stored, the
# NIS values buffered in one call of the loop, the ground driven either way and its value at
# the last compass update, whether the previous epoch was at rest, and the signed forward
# distance as mechanised (S_S_NOM: without the distance state's corrections, which S_S_FWD
# takes; the fix distances' mean speed is of the mechanised velocity, as before the state);
# S_T_DUE: the time the next epoch's sample must reach, as the last call of the loop found
# it before stopping to wait for that sample (-inf: not known; new odometer records or fixes
# may move it), so the calls on the IMU records before it return at once.
(S_TICK_PREV, S_S_FWD, S_LAST_TURN, S_PRIOR_DONE, S_LAST_ZARU_K, S_END_STATIC, S_PTR_H,
 S_PTR_D, S_PTR_F, S_PTR_L, S_SAT_D, _, _, _, S_SAT_F, _, _, _, S_KODO, S_N, S_NIS,
 S_PATH, S_PATH_COMPASS, S_WAS_STATIC, S_S_NOM, S_T_DUE, S_SIZE) = range(27)


def mechanise_block(t_s, w_raw, f_raw, a, b, nav, bg, ba, sg, gravity, gap_s,
                    acc):  # pragma: no cover
    """Mechanise samples ``a .. b-1`` in place, coasting over intervals longer than gap_s.

    t_s : (n,); w_raw, f_raw : (n, 3) body-frame rate and specific force, bias not removed
    nav : (17,) float64 state, updated in place: q_nb (0:4), v_n (4:7), p_n (7:10), the
    previous sample's corrected rate (10:13), its NED acceleration incl. gravity (13:16),
    and the previous sample time (16)
    bg, ba, sg : (3,) current estimates of gyro bias, accelerometer bias, gyro scale factor
    acc : (11,) float64, filled with what the error model needs over the block: duration
    (0), the integrals of f_n (1:4) and w_b (4:7) over it, the signed forward body
    distance (7), the path length (8), the time coasted over gaps (9); 10 is spare
    """
    for i in range(11):
        acc[i] = 0.0
    for k in range(a, b):
        wx = (w_raw[k, 0] - bg[0]) / (1.0 + sg[0])
        wy = (w_raw[k, 1] - bg[1]) / (1.0 + sg[1])
        wz = (w_raw[k, 2] - bg[2]) / (1.0 + sg[2])
        fx, fy, fz = f_raw[k, 0] - ba[0], f_raw[k, 1] - ba[1], f_raw[k, 2] - ba[2]
        dt = t_s[k] - nav[16]
        gap = dt > gap_s  # coast: no rotation, no acceleration over the gap
        # rotation vector: the mean rate between the samples (spec 4 step 2)
        tx = 0.0 if gap else 0.5 * (wx + nav[10]) * dt
        ty = 0.0 if gap else 0.5 * (wy + nav[11]) * dt
        tz = 0.0 if gap else 0.5 * (wz + nav[12]) * dt
        ang = math.sqrt(tx * tx + ty * ty + tz * tz)
        c = math.cos(0.5 * ang)
        s = 0.5 - ang * ang / 48.0 if ang < 1e-6 else math.sin(0.5 * ang) / ang
        dw, dx, dy, dz = c, tx * s, ty * s, tz * s
        qw, qx, qy, qz = nav[0], nav[1], nav[2], nav[3]
        # q <- q (x) dq (Groves eq. 2.37, sec. 5.5.1)
        nw = qw * dw - qx * dx - qy * dy - qz * dz
        nx = qw * dx + qx * dw + qy * dz - qz * dy
        ny = qw * dy - qx * dz + qy * dw + qz * dx
        nz = qw * dz + qx * dy - qy * dx + qz * dw
        norm = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw / norm, nx / norm, ny / norm, nz / norm
        nav[0], nav[1], nav[2], nav[3] = qw, qx, qy, qz
        # C_nb of q (Groves eq. 2.34) applied to f, plus gravity (NED down)
        c00 = qw * qw + qx * qx - qy * qy - qz * qz
        c01 = 2 * (qx * qy - qw * qz)
        c02 = 2 * (qx * qz + qw * qy)
        c10 = 2 * (qx * qy + qw * qz)
        c11 = qw * qw - qx * qx + qy * qy - qz * qz
        c12 = 2 * (qy * qz - qw * qx)
        c20 = 2 * (qx * qz - qw * qy)
        c21 = 2 * (qy * qz + qw * qx)
        c22 = qw * qw - qx * qx - qy * qy + qz * qz
        fn0 = c00 * fx + c01 * fy + c02 * fz
        fn1 = c10 * fx + c11 * fy + c12 * fz
        fn2 = c20 * fx + c21 * fy + c22 * fz
        an0, an1, an2 = fn0, fn1, fn2 + gravity
        v0, v1, v2 = nav[4], nav[5], nav[6]
        u0, u1, u2 = v0, v1, v2
        if gap:
            acc[9] += dt
        else:
            u0 += 0.5 * (an0 + nav[13]) * dt
            u1 += 0.5 * (an1 + nav[14]) * dt
            u2 += 0.5 * (an2 + nav[15]) * dt
        nav[7] += 0.5 * (v0 + u0) * dt
        nav[8] += 0.5 * (v1 + u1) * dt
        nav[9] += 0.5 * (v2 + u2) * dt
        nav[4], nav[5], nav[6] = u0, u1, u2
        nav[10], nav[11], nav[12] = wx, wy, wz
        nav[13], nav[14], nav[15] = an0, an1, an2
        nav[16] = t_s[k]
        # what the error model and the odometer need
        acc[0] += dt
        if not gap:  # over a gap f_n and w_b integrate to nothing (coasting)
            acc[1] += fn0 * dt
            acc[2] += fn1 * dt
            acc[3] += fn2 * dt
            acc[4] += wx * dt
            acc[5] += wy * dt
            acc[6] += wz * dt
        fwd = c00 * u0 + c10 * u1 + c20 * u2  # forward body velocity (C_bn v)_x
        acc[7] += fwd * dt
        acc[8] += abs(fwd) * dt


def compiled():
    """The compiled block mechanisation (numba, or plain Python without it)."""
    return jit(mechanise_block)


def new_nav(q_nb: np.ndarray, t0_s: float) -> np.ndarray:
    """The (17,) state of :func:`mechanise_block` at rest at the origin, attitude ``q_nb``
    (at rest the previous acceleration C f + g is 0)."""
    nav = np.zeros(17)
    nav[0:4] = q_nb
    nav[16] = t0_s
    return nav
