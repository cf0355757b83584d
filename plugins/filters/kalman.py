"""Kalman filter of the original (spec section 6): constant velocity, position observations.

State x = [E, N, vE, vN]; between epochs dt apart (spec 6; Bar-Shalom, Li & Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, 6.3.3, "discrete white noise
acceleration")::

    F = [[I, dt I], [0, I]],   G = [[dt^2/2 I], [dt I]],   Q = G Sigma_w G^T
    x- = F x,   P- = F P F^T + Q

Each observation is a position (E, N) of one track with its 2x2 covariance R (the horizontal
block of the track's covariance), H = [I 0]. The observations of one epoch have a
block-diagonal R, so they are applied one after the other, which equals the batch update
b = [E_IMU, N_IMU, E_AK, N_AK] of the spec exactly (Simon, *Optimal State Estimation*, 6.1).
Each update is in Joseph form (Bucy & Joseph 1968; Simon eq. 5.19)::

    K = P- H^T (H P- H^T + R)^-1,   x = x- + K (z - H x-),
    P = (I - K H) P- (I - K H)^T + K R K^T

with symmetry enforced and positive semi-definiteness checked at every epoch; a NaN or a
covariance that is not PSD raises :class:`~ns1002_core.errors.ProcessingError` naming the
epoch and its time.

Epochs are the union of the observation times, so at an epoch without a DR-AK position only
the IMU rows are used (spec 6). ``method`` feeds the filter as spec 6 describes: 1 fuses the
finished tracks; 2 restarts the DR-IMU source from each filtered point that included a DR-AK
position; 3 restarts both. Sources are restarted through
:class:`~ns1002_core.interfaces.Propagator` (``ctx.sources``).
"""

from __future__ import annotations

import logging
import math
from typing import Literal

import attrs
import numpy as np

from ns1002_core.errors import ProcessingError
from ns1002_core.interfaces import Context, Filter, Slot
from ns1002_core.options import option
from ns1002_core.track import FusedResult, Track
from ns1002_plugins.filters._jit import jit
from ns1002_plugins.filters.rts import rts_backward, smoothed_track

log = logging.getLogger(__name__)

#: spec 6: mean acceleration spread of the 11 test runs (from RTK-GPS), m/s^2
SIGMA_W_MPS2 = (0.469, 0.596)
STATE_UNIT = "m, m, m/s, m/s (E, N grid; vE, vN)"
COV_UNIT = "products of m, m, m/s, m/s (4x4)"

OK, BAD_TIME, BAD_OBSERVATION, S_NOT_PD, P_NOT_PSD = 0, 1, 2, 3, 4
_WHAT = {
    BAD_TIME: ("its time is not after the previous epoch's (or is NaN)",
               "fix the time base of the inputs"),
    BAD_OBSERVATION: ("observation {obs} has a NaN or infinite position or covariance",
                      "find where that source produced it (a failed reset or bad input)"),
    S_NOT_PD: ("the innovation covariance of observation {obs} is not positive definite",
               "give that observation a positive covariance (its sigma is zero or negative?)"),
    P_NOT_PSD: ("the filtered covariance is not positive semi-definite or not finite",
                "check the observation covariances near this epoch"),
}


# --- the numerical core ------------------------------------------------------------------------

def _forward_loop(t_s, z, r, present, x, p, t_prev, sw, x_pred, p_pred, x_filt, p_filt,
                  info):  # pragma: no cover - compiled; its Python form is tested directly
    """Forward pass in place; info = [epoch, code, observation] on failure (code 0: ok)."""
    n, m = present.shape
    kg = np.empty((4, 2))
    mm = np.empty((4, 4))
    w = np.empty((4, 4))
    for e in range(n):
        dt = t_s[e] - t_prev
        if not dt >= 0.0:
            info[0], info[1], info[2] = e, 1, -1
            return
        t_prev = t_s[e]
        # predict (spec 6), closed form for F = [[I, dt I], [0, I]]
        x[0] += dt * x[2]
        x[1] += dt * x[3]
        for i in range(2):
            for c in range(4):
                p[i, c] += dt * p[i + 2, c]
        for row in range(4):
            for j in range(2):
                p[row, j] += dt * p[row, j + 2]
        q11, q12, q22 = dt**4 / 4.0, dt**3 / 2.0, dt**2
        for i in range(2):
            for j in range(2):
                p[i, j] += q11 * sw[i, j]
                p[i, j + 2] += q12 * sw[i, j]
                p[i + 2, j] += q12 * sw[i, j]
                p[i + 2, j + 2] += q22 * sw[i, j]
        for i in range(4):
            for j in range(i + 1, 4):
                v = 0.5 * (p[i, j] + p[j, i])
                p[i, j] = v
                p[j, i] = v
        for i in range(4):
            x_pred[e, i] = x[i]
            for j in range(4):
                p_pred[e, i, j] = p[i, j]
        # update with each position observation (Joseph form)
        for o in range(m):
            if not present[e, o]:
                continue
            z0, z1 = z[e, o, 0], z[e, o, 1]
            r00, r11 = r[e, o, 0, 0], r[e, o, 1, 1]
            r01 = 0.5 * (r[e, o, 0, 1] + r[e, o, 1, 0])
            if not (math.isfinite(z0) and math.isfinite(z1) and math.isfinite(r00)
                    and math.isfinite(r01) and math.isfinite(r11)):
                info[0], info[1], info[2] = e, 2, o
                return
            s00, s01, s11 = p[0, 0] + r00, p[0, 1] + r01, p[1, 1] + r11
            det = s00 * s11 - s01 * s01
            if not (s00 > 0.0 and det > 0.0):
                info[0], info[1], info[2] = e, 3, o
                return
            i00, i01, i11 = s11 / det, -s01 / det, s00 / det
            for i in range(4):
                kg[i, 0] = p[i, 0] * i00 + p[i, 1] * i01
                kg[i, 1] = p[i, 0] * i01 + p[i, 1] * i11
            y0, y1 = z0 - x[0], z1 - x[1]
            for i in range(4):
                x[i] += kg[i, 0] * y0 + kg[i, 1] * y1
            for i in range(4):  # M = (I - K H) P
                for c in range(4):
                    mm[i, c] = p[i, c] - kg[i, 0] * p[0, c] - kg[i, 1] * p[1, c]
            for i in range(4):  # P = M (I - K H)^T + K R K^T
                for j in range(i, 4):
                    v = (mm[i, j] - mm[i, 0] * kg[j, 0] - mm[i, 1] * kg[j, 1]
                         + kg[i, 0] * (r00 * kg[j, 0] + r01 * kg[j, 1])
                         + kg[i, 1] * (r01 * kg[j, 0] + r11 * kg[j, 1]))
                    p[i, j] = v
                    p[j, i] = v
        # positive semi-definite check: Gaussian elimination with zero pivots allowed
        scale = 0.0
        for i in range(4):
            if not (math.isfinite(x[i]) and p[i, i] >= 0.0):
                info[0], info[1], info[2] = e, 4, -1
                return
            scale = max(scale, p[i, i])
            for j in range(4):
                w[i, j] = p[i, j]
                if not math.isfinite(p[i, j]):
                    info[0], info[1], info[2] = e, 4, -1
                    return
        for c in range(4):
            d = w[c, c]
            if d < -1e-9 * scale:
                info[0], info[1], info[2] = e, 4, -1
                return
            if d <= 1e-12 * scale:
                continue
            for i in range(c + 1, 4):
                f = w[i, c] / d
                for j in range(c + 1, 4):
                    w[i, j] -= f * w[c, j]
        for i in range(4):
            x_filt[e, i] = x[i]
            for j in range(4):
                p_filt[e, i, j] = p[i, j]
    info[0], info[1], info[2] = -1, 0, -1


@attrs.frozen(eq=False)
class ForwardPass:
    """Predicted and filtered states (n, 4) and covariances (n, 4, 4) at each epoch."""

    t_s: np.ndarray
    x_pred: np.ndarray
    cov_pred: np.ndarray
    x_filt: np.ndarray
    cov_filt: np.ndarray


def process_noise(sigma_w_mps2: tuple[float, float] | np.ndarray) -> np.ndarray:
    """Sigma_w (2, 2), (m/s^2)^2, from per-axis sigmas (2,) or a full (2, 2) covariance."""
    a = np.asarray(sigma_w_mps2, dtype=float)
    if a.shape == (2,):
        return np.diag(a**2)
    if a.shape == (2, 2):
        return a
    raise ValueError(f"sigma_w_mps2 must have shape (2,) or (2, 2), got {a.shape}")


def kalman_forward(t_s: np.ndarray, z_m: np.ndarray, cov_z_m2: np.ndarray, present: np.ndarray,
                   x0: np.ndarray, cov_x0: np.ndarray, sigma_w_m2ps4: np.ndarray,
                   t0_s: float | None = None, *, names: tuple[str, ...] = (), epoch0: int = 0,
                   out: ForwardPass | None = None) -> ForwardPass:
    """Run the forward pass of spec 6 over n epochs with up to m position observations each.

    t_s : ndarray, shape (n,), epoch times (s), increasing
    z_m : ndarray, shape (n, m, 2), observed (E, N); cov_z_m2 : ndarray, shape (n, m, 2, 2)
    present : ndarray of bool, shape (n, m), which observations exist at each epoch
    x0 : ndarray, shape (4,), state at ``t0_s`` (default: t_s[0]); cov_x0 : shape (4, 4)
    sigma_w_m2ps4 : ndarray, shape (2, 2), acceleration noise covariance Sigma_w
    names : observation names for error messages; epoch0 : number of the first epoch in them
    out : a :class:`ForwardPass` of C-contiguous arrays of n epochs to write into (method 3
        writes each restart's window into one preallocated result instead of concatenating
        thousands of parts at the end)

    Returns a :class:`ForwardPass` (``out`` when given). Raises ProcessingError naming the
    epoch, its time and the observation when an input is NaN or a covariance loses
    definiteness.
    """
    t_s = np.ascontiguousarray(t_s, dtype=np.float64)
    if t_s.ndim != 1:
        raise ValueError(f"t_s must have shape (n,), got {t_s.shape}")
    n = t_s.shape[0]
    z_m = np.ascontiguousarray(z_m, dtype=np.float64)
    if z_m.ndim != 3 or z_m.shape[0] != n or z_m.shape[2] != 2:
        raise ValueError(f"z_m must have shape (n={n}, m, 2), got {z_m.shape}")
    m = z_m.shape[1]
    checks = (("cov_z_m2", cov_z_m2, (n, m, 2, 2), np.float64), ("present", present, (n, m),
              np.bool_), ("x0", x0, (4,), np.float64), ("cov_x0", cov_x0, (4, 4), np.float64),
              ("sigma_w_m2ps4", sigma_w_m2ps4, (2, 2), np.float64))
    a = {}
    for name, value, shape, dtype in checks:
        a[name] = np.array(value, dtype=dtype, order="C")  # copies: the loop works in place
        if a[name].shape != shape:
            raise ValueError(f"{name} must have shape {shape}, got {a[name].shape}")
    if out is None:
        out = ForwardPass(t_s, np.empty((n, 4)), np.empty((n, 4, 4)), np.empty((n, 4)),
                          np.empty((n, 4, 4)))
    if n == 0:
        return out
    info = np.zeros(3, dtype=np.int64)
    t_prev = float(t_s[0] if t0_s is None else t0_s)
    jit(_forward_loop)(t_s, z_m, a["cov_z_m2"], a["present"], a["x0"], a["cov_x0"], t_prev,
                       a["sigma_w_m2ps4"], out.x_pred, out.cov_pred, out.x_filt, out.cov_filt,
                       info)
    if info[1] != OK:
        e, code, o = (int(v) for v in info)
        obs = names[o] if 0 <= o < len(names) else str(o)
        what, fix = _WHAT[code]
        raise ProcessingError(f"Kalman filter: epoch {epoch0 + e} (t = {t_s[e]:.3f} s): "
                              f"{what.format(obs=obs)}; {fix}")
    return out


def stack_observations(tracks: list[Track], origin_en_m: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Observation arrays over the union of the tracks' times.

    Returns ``(t_s (n,), z_m (n, m, 2), cov_z_m2 (n, m, 2, 2), present (n, m))`` with
    positions relative to ``origin_en_m`` (2,).
    """
    t = np.unique(np.concatenate([tr.t_s for tr in tracks])) if tracks else np.empty(0)
    n, m = len(t), len(tracks)
    z, r = np.zeros((n, m, 2)), np.zeros((n, m, 2, 2))
    r[:, :, 0, 0] = r[:, :, 1, 1] = 1.0  # placeholders where absent (never read)
    present = np.zeros((n, m), dtype=bool)
    for j, tr in enumerate(tracks):
        k = np.searchsorted(t, tr.t_s)
        z[k, j] = tr.enu_m[:, :2] - origin_en_m
        r[k, j] = tr.cov_enu_m2[:, :2, :2]
        present[k, j] = True
    return t, z, r, present


# --- the plugin -----------------------------------------------------------------------------------

@attrs.frozen
class KalmanOptions:
    method: Literal[1, 2, 3] = option(
        1, doc="1: fuse the finished tracks; 2: restart DR-IMU from each filtered point with a "
        "DR-AK position; 3: restart DR-IMU and DR-AK (spec 6)")
    sigma_w_mps2: tuple[float, float] = option(
        SIGMA_W_MPS2, unit="m/s^2", doc="Acceleration noise sigma, E and N (spec 6)",
        validator=attrs.validators.deep_iterable(attrs.validators.gt(0)))
    initial_sigma_m: float = option(0.01, unit="m", validator=attrs.validators.gt(0),
                                    doc="Sigma of the start point per axis")
    initial_sigma_mps: float = option(0.5, unit="m/s", validator=attrs.validators.gt(0),
                                      doc="Sigma of the start velocity (start at rest)")
    obs_sigma_floor_m: float = option(
        0.001, unit="m", validator=attrs.validators.ge(0),
        doc="Added to every observation's sigma per axis (in variance): an exact observation "
        "(zero covariance, e.g. a start point) would make the covariance singular")
    anchors: list[str] = option(
        factory=list, doc="Tracks whose epochs trigger restarts (default: the dr_ak tracks)")
    reset_velocity: bool = option(True, doc="Restart sources with the filtered velocity too")
    restart_covariance: Literal["track", "source", "filtered"] = option(
        "track", doc="Observation covariance of a restarted source: 'track' (the original: "
        "that of its unrestarted track at the same time), 'source' (what the restarted source "
        "reports), 'filtered' (restart it with the filter's covariance; overconfident)")
    smooth: bool = option(False, doc="Also run the RTS smoother (spec 6) in this filter")


class Kalman(Filter):
    name = "kalman"
    description = "Kalman filter [E, N, vE, vN], constant velocity; methods 1/2/3 (spec 6)"
    inputs = (Slot("tracks", ("track",), min=1, max=None,
                   doc="position tracks to fuse (DR-IMU, DR-AK, ...)"),)
    Options = KalmanOptions

    def fuse(self, ctx: Context) -> FusedResult:
        o: KalmanOptions = self.options
        name = ctx.name or self.name
        tracks: list[Track] = list(ctx.inputs.get("tracks", ()))
        if not any(len(t) for t in tracks):
            raise ProcessingError(f"{name}: no track with epochs to fuse; list sources in "
                                  f"`inputs` and check that they produced positions")
        names = tuple(t.producer or f"track{j}" for j, t in enumerate(tracks))
        crs = {t.crs for t in tracks}
        if len(crs) > 1:
            raise ProcessingError(f"{name}: the tracks are in different grids ("
                                  + ", ".join(f"{nm}: {t.crs}" for nm, t in
                                              zip(names, tracks, strict=True))
                                  + "); produce them all in the site's CRS")
        anchor = np.array([(nm in o.anchors) if o.anchors else (t.plugin == "dr_ak")
                           for nm, t in zip(names, tracks, strict=True)])
        unknown = set(o.anchors) - set(names)
        if unknown:
            raise ProcessingError(f"{name}: anchors {sorted(unknown)} are not among the inputs "
                                  f"({', '.join(names)})")
        props = self._propagators(ctx, name, names, tracks, anchor)
        origin = np.asarray(ctx.site.start_enu_m[:2], float)
        sw = process_noise(o.sigma_w_mps2)
        x = np.zeros(4)
        p = np.diag([o.initial_sigma_m**2] * 2 + [o.initial_sigma_mps**2] * 2)
        t_state = min(float(t.t_s[0]) for t in tracks if len(t))
        bounds = [math.inf]
        if o.method != 1:
            bounds = [*np.unique(np.concatenate([t.t_s for t, a in zip(tracks, anchor,
                                                                        strict=True) if a])),
                      math.inf]
        buf = _Buffer(sum(len(t) for t in tracks) + 1, len(tracks))
        lo, n_done, n_resets = -math.inf, 0, 0
        for hi in bounds:
            chunk = [self._advance(props[j], tracks[j], hi) if j in props
                     else _slice(t, lo, hi) for j, t in enumerate(tracks)]
            t, z, r, present = stack_observations(chunk, origin)
            r[:, :, 0, 0] += o.obs_sigma_floor_m**2
            r[:, :, 1, 1] += o.obs_sigma_floor_m**2
            lo = hi
            if not len(t):
                continue
            fp = kalman_forward(t, z, r, present, x, p, sw, t_state, names=names,
                                epoch0=n_done, out=buf.window(n_done, t, present))
            n_done += len(t)
            x, p, t_state = fp.x_filt[-1], fp.cov_filt[-1], float(t[-1])
            if props and t[-1] == hi and present[-1, anchor].any():
                n_resets += 1
                for j, prop in props.items():
                    self._reset(prop, chunk[j], tracks[j], hi, x, p, origin)
        del chunk, z, r  # the last window's observations (0.1 kB an epoch): not smoothed
        fwd, present = buf.result(n_done)
        # from here on only fwd's views hold the pass: each array is freed once it is stored
        # (ctx.spill) and used
        del buf, fp, x, p
        for arr in (fwd.x_pred, fwd.x_filt):
            arr[:, :2] += origin
        log.info("%s: method %d, %d epochs, %d restarts", name, o.method, len(fwd.t_s), n_resets)
        filtered = self._track(fwd.t_s, fwd.x_filt, fwd.cov_filt, ctx, name)
        extras: dict[str, tuple[np.ndarray, str]] = {}

        def keep(key: str, value: np.ndarray, unit: str) -> None:
            extras[key] = (ctx.spill(key, value, unit) if ctx.spill else value, unit)

        keep("observed", present, "bool, columns: " + ", ".join(names))
        keep("anchor_epoch", present[:, anchor].any(axis=1), "bool")
        for key, unit in (("x_pred", STATE_UNIT), ("cov_pred", COV_UNIT),
                          ("x_filt", STATE_UNIT), ("cov_filt", COV_UNIT)):
            keep(key, getattr(fwd, key), unit)
        smoothed = None
        if o.smooth:
            # a stored (spilled) pass may be overwritten: a day's run then holds the pass,
            # the tracks and nothing more (docs/batch.md#memory)
            x_s, cov_s = rts_backward(fwd.t_s, fwd.x_pred, fwd.cov_pred, fwd.x_filt,
                                      fwd.cov_filt, out=(fwd.x_filt, fwd.cov_filt)
                                      if ctx.spill else None)
            del fwd  # the predicted pass, 0.2 GB a day, before the smoothed track
            smoothed = smoothed_track(filtered, x_s, cov_s, name, self.name)
            keep("x_smooth", x_s, STATE_UNIT)
            keep("cov_smooth", cov_s, COV_UNIT)
        return FusedResult(filtered, smoothed, extras)

    def live(self, ctx: Context) -> KalmanLive:
        return KalmanLive(self, ctx)

    @staticmethod
    def warm_up() -> None:
        """Compile (or load) the numba loop now, not on the first live epoch (~0.5 s)."""
        kalman_forward(np.zeros(1), np.zeros((1, 1, 2)), np.eye(2)[None, None],
                       np.ones((1, 1), bool), np.zeros(4), np.eye(4), np.eye(2))

    def _propagators(self, ctx: Context, name: str, names: tuple[str, ...],
                     tracks: list[Track], anchor: np.ndarray) -> dict[int, object]:
        """Index -> Propagator of the sources this method restarts."""
        method = self.options.method
        if method == 1:
            return {}
        if not anchor.any():
            raise ProcessingError(f"{name}: method {method} restarts at DR-AK epochs, but no "
                                  f"input is a dr_ak track; add one or set `anchors`")
        props = {}
        for j, nm in enumerate(names):
            if anchor[j] and method == 2:
                continue
            source = ctx.sources.get(nm)
            if source is None:
                if anchor[j] or tracks[j].plugin == "dr_imu":
                    raise ProcessingError(f"{name}: method {method} restarts {nm!r}, but that "
                                          f"source is not available to the filter (inputs must "
                                          f"name the source itself)")
                continue
            try:
                props[j] = source[0].propagator(source[1])
            except NotImplementedError:
                if anchor[j]:
                    raise ProcessingError(f"{name}: method 3 restarts {nm!r}, but its plugin "
                                          f"cannot be restarted; use method 2") from None
        if not any(not anchor[j] for j in props) and method == 2:
            raise ProcessingError(f"{name}: method 2 restarts DR-IMU, but no input source can "
                                  f"be restarted ({', '.join(names)}); use method 1")
        return props

    def _advance(self, prop, track: Track, t_end_s: float) -> Track:
        """The restarted source's next epochs; with restart_covariance = 'track' they carry
        the covariance of the unrestarted track at the same times (spec 6: the IMU block is
        PolyE(t), PolyN(t) of the time since the start, whatever the restarts)."""
        chunk = prop.advance(t_end_s)
        if self.options.restart_covariance != "track" or not len(chunk):
            return chunk
        # only the epochs bracketing the chunk: interpolating over the whole track at every
        # restart made method 3 quadratic in the session length
        a = max(int(np.searchsorted(track.t_s, chunk.t_s[0], side="right")) - 1, 0)
        b = min(int(np.searchsorted(track.t_s, chunk.t_s[-1], side="left")) + 1, len(track))
        flat = track.cov_enu_m2[a:b].reshape(b - a, 9)
        cov = np.stack([np.interp(chunk.t_s, track.t_s[a:b], flat[:, i]) for i in range(9)],
                       axis=1)
        return attrs.evolve(chunk, cov_enu_m2=cov.reshape(-1, 3, 3))

    def _reset(self, prop, chunk: Track, track: Track, t_s: float, x: np.ndarray,
               p: np.ndarray, origin: np.ndarray) -> None:
        # U, its variance and vU stay the source's own: its latest epoch up to t_s
        last, k = (chunk, -1) if len(chunk) else (
            track, max(int(np.searchsorted(track.t_s, t_s, side="right")) - 1, 0))
        enu = np.array([x[0] + origin[0], x[1] + origin[1], last.enu_m[k, 2]])
        cov = last.cov_enu_m2[k].copy()
        if self.options.restart_covariance == "filtered":
            cov[:2, :2], cov[:2, 2], cov[2, :2] = p[:2, :2], 0.0, 0.0
        vel = None
        if self.options.reset_velocity:
            vu = last.vel_enu_mps[k, 2] if last.vel_enu_mps is not None else 0.0
            vel = np.array([x[2], x[3], vu])
        prop.reset(t_s, enu, cov, vel)

    def _track(self, t_s: np.ndarray, x: np.ndarray, cov: np.ndarray, ctx: Context,
               name: str) -> Track:
        n = len(t_s)
        enu = np.empty((n, 3))
        enu[:, :2], enu[:, 2] = x[:, :2], ctx.site.start_enu_m[2]
        cov3 = np.zeros((n, 3, 3))
        cov3[:, :2, :2] = cov[:, :2, :2]
        vel = np.zeros((n, 3))
        vel[:, :2] = x[:, 2:]
        cov_v = np.zeros((n, 3, 3))
        cov_v[:, :2, :2] = cov[:, 2:, 2:]
        return Track(t_s, enu, cov3, vel_enu_mps=vel, cov_vel_m2ps2=cov_v, producer=name,
                     plugin=self.name, options=attrs.asdict(self.options), crs=ctx.site.crs)


class _Buffer:
    """The forward pass of all windows in one set of arrays, grown by doubling when the
    restarted sources give more epochs than the tracks had (linear time overall)."""

    def __init__(self, capacity: int, m: int):
        self.arrays = {"t_s": np.empty(capacity), "x_pred": np.empty((capacity, 4)),
                       "cov_pred": np.empty((capacity, 4, 4)), "x_filt": np.empty((capacity, 4)),
                       "cov_filt": np.empty((capacity, 4, 4)),
                       "present": np.empty((capacity, m), dtype=bool)}

    def window(self, i: int, t_s: np.ndarray, present: np.ndarray) -> ForwardPass:
        """Views of epochs i .. i + len(t_s) to write the window's pass into."""
        j = i + len(t_s)
        cap = len(self.arrays["t_s"])
        if j > cap:
            new = max(2 * cap, j)
            for k, a in self.arrays.items():
                grown = np.empty((new, *a.shape[1:]), dtype=a.dtype)
                grown[:i] = a[:i]
                self.arrays[k] = grown
        a = self.arrays
        a["t_s"][i:j], a["present"][i:j] = t_s, present
        return ForwardPass(*(a[k][i:j] for k in ("t_s", "x_pred", "cov_pred", "x_filt",
                                                  "cov_filt")))

    def result(self, n: int) -> tuple[ForwardPass, np.ndarray]:
        a = self.arrays
        return ForwardPass(*(a[k][:n] for k in ("t_s", "x_pred", "cov_pred", "x_filt",
                                                 "cov_filt"))), a["present"][:n]


def _slice(track: Track, lo: float, hi: float) -> Track:
    """The epochs in (lo, hi]; a search, not a mask, so restarts cost O(log n) each."""
    return track.select(slice(int(np.searchsorted(track.t_s, lo, side="right")),
                              int(np.searchsorted(track.t_s, hi, side="right"))))


class KalmanLive:
    """The forward pass causally (:class:`ns1002_core.interfaces.LiveSource`): tracks' new
    epochs in, filtered epochs out, through the same :func:`kalman_forward`.

    Observations reach it out of time order across tracks (a GPS fix, hence its DR-AK
    epoch, arrives after IMU epochs later than it). The filter keeps its epochs of the last
    ``history_s`` seconds with the state after each; an older observation is merged into
    them and the pass re-run from the state before it, so the current state is exactly the
    batch pass's ("reprocessing" of out-of-sequence measurements, Bar-Shalom, Li &
    Kirubarajan 2001, 8.7; Bar-Shalom, IEEE TAES 38(3), 2002). Each epoch is emitted once,
    when first filtered: the live track is what was known at the time. Method 1 only:
    methods 2 and 3 restart the sources, which the live runner does not do (it logs that).
    """

    def __init__(self, plugin: Kalman, ctx: Context, history_s: float = 5.0):
        o: KalmanOptions = plugin.options
        self.options, self.name, self.site = o, ctx.name or plugin.name, ctx.site
        tracks = list(ctx.inputs.get("tracks", ()))
        self.refs = [t if isinstance(t, str) else t.producer for t in tracks]
        if not self.refs:
            raise ProcessingError(f"{self.name}: no tracks to fuse")
        if o.method != 1:
            log.warning("%s: live processing runs the forward pass of method 1 (the sources "
                        "are not restarted); method %d is for batch runs", self.name, o.method)
        self.history_s = history_s
        self._origin = np.asarray(self.site.start_enu_m[:2], float)
        self._sw = process_noise(o.sigma_w_mps2)
        m = len(self.refs)
        self._t, self._z = np.empty(0), np.empty((0, m, 2))
        self._r, self._present = np.empty((0, m, 2, 2)), np.empty((0, m), dtype=bool)
        self._x, self._p = np.empty((0, 4)), np.empty((0, 4, 4))
        # the state before the first kept epoch; its time is the earliest observation so far
        # while nothing is trimmed (batch starts at the first epoch of any track)
        self._x0 = np.zeros(4)
        self._p0 = np.diag([o.initial_sigma_m**2] * 2 + [o.initial_sigma_mps**2] * 2)
        self._t0: float | None = None
        self._trimmed = False
        self._t_emitted = -math.inf
        self.late = 0  # observations older than the history, dropped
        self._options = attrs.asdict(o)
        self.t_s = math.nan

    def update(self, ref: str, records) -> Track | None:
        if ref not in self.refs or not isinstance(records, Track) or not len(records):
            return None
        j = self.refs.index(ref)
        t_new = records.t_s
        if self._t0 is None or (not self._trimmed and t_new[0] < self._t0):
            self._t0 = float(t_new[0])
        old = t_new < self._t0
        if old.any():
            self.late += int(old.sum())
            log.warning("%s: %d observations of %s older than the %.0f s history dropped",
                        self.name, int(old.sum()), ref, self.history_s)
            records = _slice(records, self._t0 - 1e-9, math.inf)
            t_new = records.t_s
            if not len(t_new):
                return None
        i = int(np.searchsorted(self._t, t_new[0]))  # re-run from the first epoch it touches
        t = np.union1d(self._t[i:], t_new)
        m = len(self.refs)
        z, r = np.zeros((len(t), m, 2)), np.zeros((len(t), m, 2, 2))
        r[:, :, 0, 0] = r[:, :, 1, 1] = 1.0  # placeholders where absent (never read)
        present = np.zeros((len(t), m), dtype=bool)
        k = np.searchsorted(t, self._t[i:])
        z[k], r[k], present[k] = self._z[i:], self._r[i:], self._present[i:]
        k = np.searchsorted(t, t_new)
        z[k, j] = records.enu_m[:, :2] - self._origin
        r[k, j] = records.cov_enu_m2[:, :2, :2]
        r[k, j, 0, 0] += self.options.obs_sigma_floor_m**2  # as fuse() does
        r[k, j, 1, 1] += self.options.obs_sigma_floor_m**2
        present[k, j] = True
        x0, p0, t0 = (self._x[i - 1], self._p[i - 1], self._t[i - 1]) if i else \
            (self._x0, self._p0, self._t0)
        fp = kalman_forward(t, z, r, present, x0, p0, self._sw, t0, names=tuple(self.refs))
        self._t = np.concatenate([self._t[:i], t])
        self._z = np.concatenate([self._z[:i], z])
        self._r = np.concatenate([self._r[:i], r])
        self._present = np.concatenate([self._present[:i], present])
        self._x = np.concatenate([self._x[:i], fp.x_filt])
        self._p = np.concatenate([self._p[:i], fp.cov_filt])
        self._trim()
        new = t > self._t_emitted
        if not new.any():
            return None
        self._t_emitted = float(t[-1])
        self.t_s = self._t_emitted
        return self._track(t[new], fp.x_filt[new], fp.cov_filt[new])

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The filtered epochs kept (times, states (n, 4) in grid E/N, covariances), with
        every observation received so far applied."""
        x = self._x.copy()
        x[:, :2] += self._origin
        return self._t.copy(), x, self._p.copy()

    def _trim(self) -> None:
        cut = int(np.searchsorted(self._t, self._t[-1] - self.history_s))
        if cut > 0:
            self._x0, self._p0, self._t0 = self._x[cut - 1], self._p[cut - 1], \
                float(self._t[cut - 1])
            self._trimmed = True
            for name in ("_t", "_z", "_r", "_present", "_x", "_p"):
                setattr(self, name, getattr(self, name)[cut:])

    def _track(self, t: np.ndarray, x: np.ndarray, cov: np.ndarray) -> Track:
        n = len(t)
        enu = np.empty((n, 3))
        enu[:, :2], enu[:, 2] = x[:, :2] + self._origin, self.site.start_enu_m[2]
        cov3 = np.zeros((n, 3, 3))
        cov3[:, :2, :2] = cov[:, :2, :2]
        vel, cov_v = np.zeros((n, 3)), np.zeros((n, 3, 3))
        vel[:, :2], cov_v[:, :2, :2] = x[:, 2:], cov[:, 2:, 2:]  # as batch fuse() gives
        return Track(t, enu, cov3, vel_enu_mps=vel, cov_vel_m2ps2=cov_v, producer=self.name,
                     plugin="kalman", options=self._options, crs=self.site.crs)
