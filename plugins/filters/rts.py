"""Rauch-Tung-Striebel smoother over a stored Kalman forward pass (spec section 6).

For the constant-velocity model of :mod:`ns1002_plugins.filters.kalman`, with F_{k+1} the
transition from epoch k to k+1 (Rauch, Tung & Striebel 1965; Simon, *Optimal State
Estimation*, 9.4.2; spec 6)::

    A_k   = P_k|k F^T (P_k+1|k)^-1
    x_k|n = x_k|k + A_k (x_k+1|n - x_k+1|k)
    P_k|n = P_k|k + A_k (P_k+1|n - P_k+1|k) A_k^T

The gain is computed by a Cholesky solve with P_k+1|k rather than an explicit inverse.
"""

from __future__ import annotations

import math

import numpy as np

from ns1002_core.errors import ProcessingError
from ns1002_core.interfaces import Context, Filter, Slot
from ns1002_core.track import FusedResult, Track
from ns1002_plugins.filters._jit import jit


def _rts_loop(t_s, x_pred, cov_pred, x_filt, cov_filt, x_s, cov_s, info):  # pragma: no cover
    """Backward pass, in place on x_s (n, 4) and cov_s (n, 4, 4); info[0] = failing epoch."""
    n = t_s.shape[0]
    fp = np.empty((4, 4))
    low = np.empty((4, 4))
    g = np.empty((4, 4))
    dx = np.empty(4)
    dp = np.empty((4, 4))
    for i in range(4):
        x_s[n - 1, i] = x_filt[n - 1, i]
        for j in range(4):
            cov_s[n - 1, i, j] = cov_filt[n - 1, i, j]
    for k in range(n - 2, -1, -1):
        dt = t_s[k + 1] - t_s[k]
        # F P_k|k, F = [[I, dt I], [0, I]]
        for c in range(4):
            fp[0, c] = cov_filt[k, 0, c] + dt * cov_filt[k, 2, c]
            fp[1, c] = cov_filt[k, 1, c] + dt * cov_filt[k, 3, c]
            fp[2, c] = cov_filt[k, 2, c]
            fp[3, c] = cov_filt[k, 3, c]
        # Cholesky P_k+1|k = L L^T (Golub & Van Loan 4.2.1)
        for i in range(4):
            for j in range(i + 1):
                s = cov_pred[k + 1, i, j]
                for m in range(j):
                    s -= low[i, m] * low[j, m]
                if i == j:
                    if not s > 0.0:
                        info[0] = k + 1
                        return
                    low[i, i] = math.sqrt(s)
                else:
                    low[i, j] = s / low[j, j]
        # G = P_k+1|k^-1 F P_k|k = A_k^T, column by column
        for c in range(4):
            for i in range(4):
                s = fp[i, c]
                for m in range(i):
                    s -= low[i, m] * g[m, c]
                g[i, c] = s / low[i, i]
            for i in range(3, -1, -1):
                s = g[i, c]
                for m in range(i + 1, 4):
                    s -= low[m, i] * g[m, c]
                g[i, c] = s / low[i, i]
        for i in range(4):
            dx[i] = x_s[k + 1, i] - x_pred[k + 1, i]
            for j in range(4):
                dp[i, j] = cov_s[k + 1, i, j] - cov_pred[k + 1, i, j]
        for i in range(4):
            s = x_filt[k, i]
            for a in range(4):
                s += g[a, i] * dx[a]
            x_s[k, i] = s
        for i in range(4):
            for j in range(i, 4):
                s = 0.0
                for a in range(4):
                    t = 0.0
                    for b in range(4):
                        t += dp[a, b] * g[b, j]
                    s += g[a, i] * t
                v = 0.5 * (cov_filt[k, i, j] + cov_filt[k, j, i]) + s
                cov_s[k, i, j] = v
                cov_s[k, j, i] = v
        for i in range(4):
            if not (math.isfinite(x_s[k, i]) and cov_s[k, i, i] >= 0.0):
                info[0] = k
                return
    info[0] = -1


def rts_backward(t_s: np.ndarray, x_pred: np.ndarray, cov_pred: np.ndarray, x_filt: np.ndarray,
                 cov_filt: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed states and covariances from a stored forward pass (spec 6).

    t_s : ndarray, shape (n,), epoch times (s)
    x_pred, x_filt : ndarray, shape (n, 4), predicted and filtered [E, N, vE, vN]
    cov_pred, cov_filt : ndarray, shape (n, 4, 4)
    out : C-contiguous float64 ``(x (n, 4), cov (n, 4, 4))`` to write into; they may be
        ``x_filt`` and ``cov_filt`` themselves, which are then overwritten (the loop reads
        an epoch's filtered values before it writes that epoch's smoothed ones), saving a
        day's 0.2 GB

    Returns ``(x_smooth (n, 4), cov_smooth (n, 4, 4))``. Raises ProcessingError naming the
    epoch whose predicted covariance is not positive definite.
    """
    t_s = np.ascontiguousarray(t_s, dtype=np.float64)
    n = t_s.shape[0]
    arrays = {}
    for name, value, tail in (("x_pred", x_pred, (4,)), ("cov_pred", cov_pred, (4, 4)),
                              ("x_filt", x_filt, (4,)), ("cov_filt", cov_filt, (4, 4))):
        a = np.ascontiguousarray(value, dtype=np.float64)
        if a.shape != (n, *tail):
            raise ValueError(f"{name} must have shape {(n, *tail)}, got {a.shape}")
        arrays[name] = a
    x_s, cov_s = (np.empty((n, 4)), np.empty((n, 4, 4))) if out is None else out
    for name, a, tail in (("out[0]", x_s, (4,)), ("out[1]", cov_s, (4, 4))):
        if a.shape != (n, *tail) or a.dtype != np.float64 or not a.flags.c_contiguous:
            raise ValueError(f"{name} must be a C-contiguous float64 array of shape "
                             f"{(n, *tail)}, got {a.dtype} {a.shape}")
    if n == 0:
        return x_s, cov_s
    info = np.zeros(1, dtype=np.int64)
    jit(_rts_loop)(t_s, arrays["x_pred"], arrays["cov_pred"], arrays["x_filt"],
                   arrays["cov_filt"], x_s, cov_s, info)
    if info[0] >= 0:
        k = int(info[0])
        raise ProcessingError(f"RTS smoother: epoch {k} (t = {t_s[k]:.3f} s): the predicted "
                              f"covariance is not positive definite or the result is not "
                              f"finite; check the forward pass at that epoch")
    return x_s, cov_s


def smoothed_track(filtered: Track, x_s: np.ndarray, cov_s: np.ndarray, producer: str,
                   plugin: str) -> Track:
    """The filtered track with its E, N, velocity and covariances replaced by smoothed ones."""
    n = len(filtered)
    enu = filtered.enu_m.copy()
    enu[:, :2] = x_s[:, :2]
    cov = filtered.cov_enu_m2.copy()
    cov[:, :2, :2] = cov_s[:, :2, :2]
    vel = np.zeros((n, 3))
    vel[:, :2] = x_s[:, 2:]
    cov_v = np.zeros((n, 3, 3))
    cov_v[:, :2, :2] = cov_s[:, 2:, 2:]
    return Track(filtered.t_s, enu, cov, vel_enu_mps=vel, cov_vel_m2ps2=cov_v, producer=producer,
                 plugin=plugin, options=filtered.options, crs=filtered.crs)


class Rts(Filter):
    name = "rts"
    description = "Rauch-Tung-Striebel smoother over a kalman filter's stored forward pass"
    inputs = (Slot("forward", ("track",), doc="a kalman filter (its stored forward pass)"),)
    Options = None

    def fuse(self, ctx: Context) -> FusedResult:
        track = ctx.one("forward")
        name = getattr(track, "producer", "")
        fused = ctx.fused.get(name)
        if fused is None or "x_pred" not in fused.extras:
            have = [k for k, f in ctx.fused.items() if "x_pred" in f.extras]
            raise ProcessingError(f"{ctx.name or self.name}: input {name!r} is not a kalman "
                                  f"filter with a stored forward pass; give one of: "
                                  f"{', '.join(have) or '(none in this run)'}")
        ex = {k: v[0] for k, v in fused.extras.items()}
        f = fused.filtered
        x_s, cov_s = rts_backward(f.t_s, ex["x_pred"], ex["cov_pred"], ex["x_filt"],
                                  ex["cov_filt"])
        smoothed = smoothed_track(f, x_s, cov_s, ctx.name or self.name, self.name)
        return FusedResult(f, smoothed, {"x_smooth": (x_s, fused.extras["x_filt"][1]),
                                         "cov_smooth": (cov_s, fused.extras["cov_filt"][1])})
