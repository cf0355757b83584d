"""DR-IMU: strapdown dead reckoning from the IMU in a local-level NED frame.

Mechanisation (spec section 4; Titterton & Weston, *Strapdown Inertial Navigation
Technology*, 2nd ed., ch. 3 and 11; Groves, *Principles of GNSS, Inertial and Multisensor
Integrated Navigation*, 2nd ed., ch. 5), with the simplifications of spec section 3 (no Earth
rate, Coriolis, transport rate or curvature; gravity is one normal-gravity value):

1. sensor -> body: ``w_b = C_bs (w_s - b_g)``, ``f_b = C_bs (f_s - b_a)``;
2. attitude: ``q_k = q_(k-1) (x) dq_k`` with ``dq_k`` the exact quaternion of the rotation
   vector ``theta_k = (w_(k-1) + w_k) / 2 * (t_k - t_(k-1))`` (the rate between two samples
   from their time stamps), renormalised; or the original's first-order update
   ``C_k = C_(k-1) (I + [theta_k x])`` (``attitude_update = "first_order"``);
3. ``a_n = C_nb f_b + (0, 0, gamma)``: the "inertial" kind delivers *specific force*
   (``(0, 0, -g)`` at rest and level), so gravity is added back in NED;
4. velocity and position by the trapezoidal rule.

The prefix products of step 2 are computed by a blocked scan (sequential inside blocks of
about sqrt(n) samples, vectorised across blocks, then the block prefixes applied at once),
so the whole mechanisation is a fixed number of numpy passes over the samples.

Position covariance (per horizontal axis, elapsed time ``t`` since the start or a restart;
Groves 2nd ed. sections 5.7 and 14.2.6; the double-integrated random walks as in IEEE Std
952-1997 annex C)::

    var(t) = P0 + s_v0^2 t^2 + g^2 s_tilt^2 t^4 / 4     initial position, velocity, tilt
           + VRW^2 t^3 / 3                              accelerometer white noise
           + g^2 ARW^2 t^5 / 20                         gyro white noise -> tilt random walk
           + b_a^2 t^4 / 4 + g^2 b_g^2 t^6 / 36         residual accelerometer / gyro bias

E and N are given the same variance, no cross-covariance; up has no tilt terms. With the
original's interval method (``growth_model = "interval"``, spec 7.2) E and N come from the
fitted polynomials instead, continued past their validity by the noise model.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Literal

import attrs
import numpy as np

from ns1002_core.interfaces import (
    CalibrationResult,
    Context,
    PositionSource,
    Slot,
    StreamInput,
)
from ns1002_core.nav.alignment import compass_alignment
from ns1002_core.nav.growth import Growth
from ns1002_core.nav.rotation import cross, euler_from_dcm, euler_from_quat
from ns1002_core.nav.sensing import SQRT_H
from ns1002_core.nav.strapdown import mechanise, start_state
from ns1002_core.options import option
from ns1002_core.track import Track

log = logging.getLogger(__name__)

CHUNK = 1 << 18  # samples per vectorised pass (bounds the temporaries to ~100 MB)


# --- the plugin ------------------------------------------------------------------------------

@attrs.frozen
class Options:
    attitude_update: Literal["exact", "first_order"] = option(
        "exact", doc="Attitude integration: exact rotation-vector quaternion update, "
        "renormalised, or the original's first-order C(I+A) (spec 4 step 2)")
    decimate: int = option(1, doc="Use every n-th IMU record (the original used 3: 134 -> 45 Hz)",
                           validator=attrs.validators.ge(1))
    calibration: str = option(
        "", doc="Name of the imu_static calibration to use (default: the one with biases)")
    growth: str = option("", doc="Name of the imu_growth calibration to use (default: any)")
    growth_model: Literal["noise", "interval"] = option(
        "noise", doc="Position covariance from the noise parameters (Allan) or the original's "
        "interval polynomials (spec 7.2; needs imu_growth with the interval method)")
    heading_rad: float | None = option(
        None, unit="rad", doc="Initial grid heading; default the corrected compass over the "
        "standstill (the `heading` input, spec 4), else the site's typed-in start heading")
    compass_calibration: str = option(
        "", doc="Name of the compass_deviation calibration correcting the `heading` input "
        "(default: the one among this source's calibrations that has coeffs_rad)")
    alignment_s: float = option(
        10.0, unit="s", validator=attrs.validators.gt(0),
        doc="Compass readings averaged for the initial heading when no imu_static "
        "standstill is given (before the start, else after it)")
    compass_correlation_s: float = option(
        0.6, unit="s", validator=attrs.validators.ge(0),
        doc="Compass lag: readings closer than twice this are not independent (spec 5: the "
        "compass lags in turns; the simulator's 0.6 s)")
    bank_rad: float | None = option(
        None, unit="rad", doc="Initial bank (roll); default levelling stream, then calibration")
    elevation_rad: float | None = option(
        None, unit="rad", doc="Initial elevation (pitch); default levelling stream, then "
        "calibration")
    t_start_s: float | None = option(
        None, unit="s", doc="Start of dead reckoning; default the end of the imu_static "
        "standstill when it lies in this stream, else the first record")
    gravity_mps2: float | None = option(
        None, unit="m/s^2", doc="Gravity; default normal gravity (WGS 84) at the site")
    lever_arm: bool = option(
        True, doc="Compensate the mounting's lever arm (the track is then of the body origin)")
    arw_rad_per_sqrt_s: float = option(
        math.radians(2.25) / SQRT_H, unit="rad/s**0.5", doc="Gyro angle random walk when no "
        "imu_growth is given (2.25 deg/sqrt(h): IMU400CC spec, spec 2.1)")
    vrw_mps_per_sqrt_h: float = option(
        0.1, unit="m/s/hour**0.5", doc="Accelerometer velocity random walk when no imu_growth "
        "is given (IMU400CC spec, spec 2.1)")
    gyro_bias_sigma_radps: float = option(
        math.radians(0.005), unit="rad/s", doc="Residual gyro bias after calibration when no "
        "imu_growth is given (0.005 deg/s: half the spread of 13 calibrations, spec 7.1)")
    accel_bias_sigma_mps2: float = option(
        0.0005, unit="m/s^2", doc="Residual accelerometer bias after calibration when no "
        "imu_growth is given (half the spread of 13 calibrations, spec 7.1)")
    sigma_levelling_rad: float = option(
        math.radians(0.005), unit="rad", doc="Initial bank/elevation uncertainty when the "
        "calibration gives none (0.005 deg; spec 4: thousandths of a degree are needed)")
    sigma_heading_rad: float = option(
        math.radians(1.6), unit="rad", doc="Initial heading uncertainty (compass, spec 7.3: "
        "1.6 deg)")
    covariances: Literal["all", "position"] = option(
        "position", doc="Track covariances: position only (enough for the filters, a third "
        "of the memory at 134 Hz), or also velocity and attitude")
    output_every: int = option(1, doc="Keep every n-th epoch in the track",
                               validator=attrs.validators.ge(1))


class DrImu(PositionSource):
    name = "dr_imu"
    description = "Strapdown dead reckoning from the IMU (spec section 4), restartable"
    inputs = (Slot("imu", ("inertial",), doc="angular rate and specific force"),
              Slot("levelling", ("levelling",), min=0,
                   doc="inclinometer bank/elevation for the initial attitude"),
              Slot("heading", ("heading", "attitude"), min=0,
                   doc="the compass, for the initial heading: its corrected mean over the "
                       "standstill (spec 4)"))
    Options = Options

    def compute(self, ctx: Context) -> Track:
        return self.propagator(ctx).advance(math.inf)

    def propagator(self, ctx: Context) -> DrImuPropagator:
        return DrImuPropagator(self, ctx)

    def live(self, ctx: Context) -> DrImuLive:
        return DrImuLive(self, ctx)


class DrImuPropagator:
    """DR-IMU run step by step (:class:`ns1002_core.interfaces.Propagator`)."""

    def __init__(self, plugin: DrImu, ctx: Context):
        imu = self._configure(plugin, ctx)
        o, cal = self.options, self._cal
        rec = imu.records
        if "t_s" not in rec:
            raise ValueError(f"{imu.ref}: records have no session time t_s; run them through "
                             "the pipeline (or add t_s) first")
        t = np.asarray(rec["t_s"], float)
        t0 = o.t_start_s
        if t0 is None and cal is not None and "t1_s" in cal.values and t[0] <= cal["t1_s"] < t[-1]:
            t0 = float(cal["t1_s"])
        k0 = 0 if t0 is None else int(np.searchsorted(t, t0))
        sl = slice(k0, None, o.decimate)
        self._t = t[sl]
        if len(self._t) < 2:
            raise ValueError(f"{imu.ref}: fewer than two IMU records after t={t0} s")
        if np.any(np.diff(self._t) <= 0):
            k = int(np.argmax(np.diff(self._t) <= 0))
            raise ValueError(f"{imu.ref}: t_s does not increase at record {k + 1} "
                             f"(t={self._t[k + 1]:.6f} s); the time base must be fixed first")
        # the rates and forces are read a chunk at a time as they are integrated (advance):
        # a day at 134 Hz is 0.6 GB of them, which need not be in memory at once
        self._rec, self._k0 = rec, k0
        self._gyro, self._fb = self._body(0, 1)
        self._begin(ctx)

    def _body(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Body rate and specific force of the kept samples ``a:b``, read from the records."""
        d, lo, hi = self.options.decimate, max(a - 1, 0), min(b + 1, len(self._t))
        rows = slice(self._k0 + lo * d, self._k0 + (hi - 1) * d + 1, d)  # with w' neighbours
        w, f = self._to_body(np.asarray(self._rec["gyro_radps"][rows]),
                             np.asarray(self._rec["accel_mps2"][rows]))
        if self._lever is not None:
            # the body origin's specific force: f_o = f_s - w' x l - w x (w x l) (rigid body,
            # Titterton & Weston eq. 10.10); w' by central differences, whose noise does
            # not accumulate (its integral telescopes to (w(t) - w(0)) x l); a chunk's
            # neighbours give the same differences as the whole stream's
            f = self._lever_arm(f, w, np.gradient(w, self._t[lo:hi], axis=0))
        return w[a - lo:b - lo], f[a - lo:b - lo]

    def _configure(self, plugin: DrImu, ctx: Context) -> StreamInput:
        """What does not depend on the records: options, gravity, calibration, mounting.
        Shared by the batch propagator and the live form (:class:`DrImuLive`)."""
        o: Options = plugin.options
        self.options, self.name = o, ctx.name or plugin.name
        imu: StreamInput | None = ctx.one("imu")
        if imu is None:
            raise ValueError("dr_imu needs an inertial stream in its `imu` input")
        self.site = ctx.site
        self.gravity = ctx.gravity_mps2(o.gravity_mps2)
        cal = ctx.find_calibration("gyro_bias_radps", (o.calibration,) if o.calibration else ())
        if o.calibration and cal is None:
            raise ValueError(f"dr_imu: calibration {o.calibration!r} is not among this source's "
                             f"calibrations ({', '.join(ctx.calibration) or 'none'}) or has no "
                             "gyro_bias_radps; list it in the source's `calibration = [...]`")
        self._cal = cal
        self._bg = np.zeros(3) if cal is None else np.asarray(cal["gyro_bias_radps"], float)
        self._ba = np.zeros(3) if cal is None else np.asarray(cal["accel_bias_mps2"], float)
        if cal is None:
            log.warning("%s: no imu_static calibration; running with zero biases", self.name)
        self._c_bs = imu.mounting.body_from_sensor()
        lever = np.asarray(imu.mounting.lever_arm_m, float)
        self._lever = lever if o.lever_arm and np.any(lever) else None
        if cal is not None and cal.attrs.get("levelling") == "accelerometers" and \
                ctx.one("levelling") is not None:
            log.warning("%s: the levelling stream sets the initial attitude, but the imu_static "
                        "calibration took its levelling from the accelerometers, so its "
                        "horizontal accelerometer biases are absorbed in that levelling; give "
                        "the calibration the levelling stream too", self.name)
        self._first = o.attitude_update == "first_order"
        return imu

    def _to_body(self, gyro_s: np.ndarray, accel_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Calibrated body rate and specific force (spec 4 step 1, then sensor -> body)."""
        return (gyro_s - self._bg) @ self._c_bs.T, (accel_s - self._ba) @ self._c_bs.T

    def _lever_arm(self, fb: np.ndarray, w: np.ndarray, wd: np.ndarray) -> np.ndarray:
        """Specific force of the body origin from the sensor's (Titterton & Weston eq. 10.10)."""
        lever = self._lever
        return fb - cross(wd, lever) - cross(w, cross(w, lever))

    def _begin(self, ctx: Context) -> None:
        """Initial attitude, growth model and start state at ``self._t[0]``."""
        rpy0, sig_tilt = self._initial_attitude(ctx, self._cal)
        self.growth = self._growth(ctx, sig_tilt)
        self._state = start_state(self._t[0], rpy0, self._gyro[0], self._fb[0], self.gravity,
                                  self._first)
        self._k = 1  # next sample to integrate
        self._t_ref, self._cov0 = float(self._t[0]), np.zeros((3, 3))  # growth restart point
        self._tilt_at_ref = self.growth.tilt_rad
        self._var_v0 = 0.0  # horizontal velocity variance carried over a restart (m^2/s^2)
        self._emitted_first = False
        self.t_s = float(self._t[0])

    # -- set-up ----------------------------------------------------------------------------
    def _initial_attitude(self, ctx: Context, cal: CalibrationResult | None):
        o = self.options
        lev = ctx.one("levelling")
        bank = elev = None
        sig = o.sigma_levelling_rad
        if lev is not None and len(lev.records["bank_rad"]):
            lt = lev.records.get("t_s")
            k = 0 if lt is None else int(np.clip(np.searchsorted(lt, self._t[0]), 0,
                                                 len(lt) - 1))
            bank, elev = float(lev.records["bank_rad"][k]), float(lev.records["elevation_rad"][k])
        elif cal is not None and "bank_rad" in cal.values:
            bank, elev = float(cal["bank_rad"]), float(cal["elevation_rad"])
            if "sigma_bank_rad" in cal.values:
                sig = float(max(cal["sigma_bank_rad"], cal["sigma_elevation_rad"]))
        bank = o.bank_rad if o.bank_rad is not None else bank
        elev = o.elevation_rad if o.elevation_rad is not None else elev
        if bank is None:
            log.warning("%s: no bank/elevation from a levelling stream, calibration or options; "
                        "starting level", self.name)
            bank = elev = 0.0
        heading, self._sigma_heading = self._initial_heading(ctx)
        return np.array([bank, elev, heading]), sig

    def _initial_heading(self, ctx: Context) -> tuple[float, float]:
        """Option heading_rad, else the corrected compass over the standstill (spec 4), else
        the site's typed-in heading, else north with a warning; and its 1-sigma."""
        o = self.options
        sigma = o.sigma_heading_rad
        if o.heading_rad is not None:
            return o.heading_rad, sigma
        compass = ctx.one("heading")
        if compass is not None:
            a = self._compass_heading(ctx, compass)
            if a is not None:
                log.info("%s: initial heading %.2f deg +- %.2f deg from %d readings of %s",
                         self.name, math.degrees(a.heading_rad), math.degrees(a.sigma_rad),
                         a.n_readings,
                         compass.ref)
                return a.heading_rad, a.sigma_rad
        if ctx.site.start_heading_rad is not None:
            typed = ctx.site.start_heading_sigma_rad
            return ctx.site.start_heading_rad, sigma if typed is None else typed
        log.warning("%s: no start heading (no compass `heading` input, no site "
                    "start_heading_deg, no option heading_rad); starting at 0 (north)",
                    self.name)
        return 0.0, sigma

    def _compass_heading(self, ctx: Context, compass: StreamInput):
        o = self.options
        rec = compass.records
        if "t_s" not in rec:  # live: no reading before the first IMU record it integrates
            log.warning("%s: no compass reading of %s before the start", self.name, compass.ref)
            return None
        t = np.asarray(rec["t_s"], float)
        h = np.asarray(rec["heading_rad" if "heading_rad" in rec else "yaw_rad"], float)
        if self._cal is not None and "t0_s" in self._cal.values:
            lo, hi = float(self._cal["t0_s"]), float(self._cal["t1_s"])
        else:
            lo, hi = self._t[0] - o.alignment_s, self._t[0]
            if not np.any((t >= lo) & (t <= hi)):
                lo, hi = self._t[0], self._t[0] + o.alignment_s
        use = (t >= lo) & (t <= hi) & np.isfinite(h)
        if not np.any(use):
            log.warning("%s: no compass reading of %s within %.1f-%.1f s for the initial "
                        "heading", self.name, compass.ref, lo, hi)
            return None
        cal = ctx.find_calibration("coeffs_rad",
                                   (o.compass_calibration,) if o.compass_calibration else ())
        if o.compass_calibration and cal is None:
            raise ValueError(f"{self.name}: compass calibration {o.compass_calibration!r} is "
                             f"not among this source's calibrations "
                             f"({', '.join(ctx.calibration) or 'none'}); list it in the "
                             "source's `calibration = [...]`")
        if cal is None:
            log.warning("%s: no compass_deviation calibration for %s: the initial heading "
                        "is its uncorrected reading (no deviation, declination or "
                        "convergence)", self.name, compass.ref)
            coeffs, decl, conv, cov = np.zeros(5), 0.0, 0.0, None
            sigma = o.sigma_heading_rad
        else:
            coeffs, cov = np.asarray(cal["coeffs_rad"], float), cal.values.get("cov_coeffs_rad2")
            cov = None if cov is None else np.asarray(cov[0], float)
            decl, conv = float(cal["declination_rad"]), float(cal["convergence_rad"])
            sigma = float(cal["sigma_heading_rad"])
        reference = str(compass.attrs.get("reference", compass.spec.attrs.get("reference",
                                                                              "magnetic")))
        if reference in ("true", "grid"):  # spec 5: what the chain still has to add
            decl = 0.0
            conv = 0.0 if reference == "grid" else conv
        tu = np.sort(t[use])  # the rate over the readings' span, in whatever order given
        rate = (len(tu) - 1) / (tu[-1] - tu[0]) if len(tu) > 1 and tu[-1] > tu[0] else 1.0
        return compass_alignment(h[use], coeffs, decl, conv, sigma_reading_rad=sigma,
                                 cov_coeffs_rad2=cov,
                                 correlated_readings=2 * o.compass_correlation_s * rate)

    def _growth(self, ctx: Context, tilt_rad: float) -> Growth:
        o = self.options
        cal = ctx.find_calibration("arw_rad_per_sqrt_s", (o.growth,) if o.growth else ())
        if cal is None:
            cal = ctx.find_calibration("poly_e_m2", (o.growth,) if o.growth else ())
        kw: dict[str, Any] = dict(
            arw_rad_per_sqrt_s=o.arw_rad_per_sqrt_s,
            vrw_mps_per_sqrt_s=o.vrw_mps_per_sqrt_h / SQRT_H,
            gyro_bias_radps=o.gyro_bias_sigma_radps, accel_bias_mps2=o.accel_bias_sigma_mps2)
        horiz = slice(0, 2)  # the horizontal axes carry the position error

        def worst(name):
            return float(np.max(np.atleast_1d(cal[name])[horiz]))

        if cal is not None and "arw_rad_per_sqrt_s" in cal.values:
            kw.update(arw_rad_per_sqrt_s=worst("arw_rad_per_sqrt_s"),
                      vrw_mps_per_sqrt_s=worst("vrw_mps_per_sqrt_s"),
                      gyro_bias_radps=worst("bias_instability_radps"),
                      accel_bias_mps2=worst("accel_bias_instability_mps2"))
        static = ctx.find_calibration("sigma_gyro_bias_radps",
                                  (o.calibration,) if o.calibration else ())
        if static is not None:  # the residual bias is at least the calibration's own error
            kw["gyro_bias_radps"] = max(kw["gyro_bias_radps"], float(
                np.max(np.asarray(static["sigma_gyro_bias_radps"])[horiz])))
            kw["accel_bias_mps2"] = max(kw["accel_bias_mps2"], float(
                np.max(np.asarray(static["sigma_accel_bias_mps2"])[horiz])))
        if o.growth_model == "interval":
            if cal is None or "poly_e_m2" not in cal.values:
                raise ValueError("dr_imu: growth_model = 'interval' needs an imu_growth "
                                 "calibration made with the interval method (poly_e_m2); add "
                                 "it to the source's `calibration` list or use 'noise'")
            kw.update(poly_e_m2=np.asarray(cal["poly_e_m2"], float),
                      poly_n_m2=np.asarray(cal["poly_n_m2"], float),
                      valid_until_s=float(cal["valid_until_s"]))
        return Growth(**kw, gravity_mps2=self.gravity, tilt_rad=tilt_rad,
                      heading_rad=self._sigma_heading)

    # -- Propagator --------------------------------------------------------------------------
    def advance(self, t_end_s: float) -> Track:
        """Integrate the records with ``t_s <= t_end_s``; the first call includes the start."""
        k1 = int(np.searchsorted(self._t, t_end_s, side="right"))
        ks = self._k - (0 if self._emitted_first else 1)  # first sample to output
        every = self.options.output_every
        # only the epochs kept (every n-th from ks) are allocated: at 134 Hz the full track
        # of a 6 h run would be 0.44 GB
        out = self._allocate(-(-max(k1 - ks, 0) // every))
        if not self._emitted_first and k1:  # a call before the start leaves it to a later one
            s = self._state
            self._fill(out, 0, self._t[:1], s.att[None], s.vel_ned_mps[None], s.pos_ned_m[None])
            self._emitted_first = True
        # chunks keep the temporaries small (cache, and no page faults of huge temporaries)
        for a in range(self._k, k1, CHUNK):
            b = min(a + CHUNK, k1)
            att, vel, pos, self._state = mechanise(self._state, self._t[a:b], *self._body(a, b),
                                                   self.gravity, self._first)
            kept = np.arange(-(a - ks) % every, b - a, every)  # _fill works epoch by epoch
            if len(kept):
                self._fill(out, (a - ks + kept[0]) // every, self._t[a:b][kept], att[kept],
                           vel[kept], pos[kept])
        self._k = max(self._k, k1)
        self.t_s = float(self._state.t_s)
        return self._track(out, slice(None))

    def reset(self, t_s: float, enu_m: np.ndarray, cov_enu_m2: np.ndarray,
              vel_enu_mps: np.ndarray | None = None) -> None:
        """Restart from a fused position (and velocity); the attitude is kept (spec 6)."""
        e, n, u = np.asarray(enu_m, float) - np.asarray(self.site.start_enu_m, float)
        dt = max(t_s - self._t_ref, 0.0)
        tilt = self._tilt_at_ref if self._t_ref > self._t[0] else None
        if vel_enu_mps is not None:
            ve, vn, vu = np.asarray(vel_enu_mps, float)
            self._state.vel_ned_mps = np.array([vn, ve, -vu])
            self._var_v0 = 0.0  # the filter's velocity replaces ours
        else:  # our velocity error is kept and grows the position error as s_v0^2 t^2
            self._var_v0 += float(self.growth.velocity_m2ps2(np.array(dt), tilt))
        # the fused point is at t_s, our state at the last record before it: step back
        gap = t_s - float(self._state.t_s)
        self._state.pos_ned_m = np.array([n, e, -u]) - self._state.vel_ned_mps * gap
        # the attitude error keeps growing from the start; position restarts from cov_enu_m2
        self._tilt_at_ref = float(np.sqrt(self._tilt_at_ref ** 2 + self.growth.tilt_m2(dt)))
        self._t_ref, self._cov0 = float(t_s), np.asarray(cov_enu_m2, float)

    def _allocate(self, n: int) -> dict[str, np.ndarray]:
        out = {"t_s": np.empty(n), "enu_m": np.empty((n, 3)), "vel_enu_mps": np.empty((n, 3)),
               "att_rpy_rad": np.empty((n, 3)), "cov_enu_m2": np.zeros((n, 3, 3))}
        if self.options.covariances == "all":
            out["cov_vel_m2ps2"] = np.zeros((n, 3, 3))
            out["cov_att_rad2"] = np.zeros((n, 3, 3))
        return out

    def _fill(self, out: dict[str, np.ndarray], i0: int, t: np.ndarray, att: np.ndarray,
              vel: np.ndarray, pos: np.ndarray) -> None:
        """Write one chunk of epochs, converted to absolute grid E/N/U, into ``out``."""
        rows = slice(i0, i0 + len(t))
        start = self.site.start_enu_m
        out["t_s"][rows] = t
        enu, v = out["enu_m"][rows], out["vel_enu_mps"][rows]
        enu[:, 0], enu[:, 1], enu[:, 2] = pos[:, 1] + start[0], pos[:, 0] + start[1], \
            start[2] - pos[:, 2]  # NED -> ENU
        v[:, 0], v[:, 1], v[:, 2] = vel[:, 1], vel[:, 0], -vel[:, 2]
        out["att_rpy_rad"][rows] = euler_from_dcm(att) if self._first else euler_from_quat(att)
        g = self.growth
        tau = t - self._t_ref
        tilt = self._tilt_at_ref if self._t_ref > self._t[0] else None
        cov = out["cov_enu_m2"][rows]
        for i, var in enumerate(g.enu_m2(tau, tilt)):
            cov[:, i, i] = var
        if self._var_v0:
            cov[:, 0, 0] += self._var_v0 * tau * tau
            cov[:, 1, 1] += self._var_v0 * tau * tau
        if self._cov0.any():
            cov += self._cov0
        if "cov_vel_m2ps2" in out:
            cv, ca = out["cov_vel_m2ps2"][rows], out["cov_att_rad2"][rows]
            cv[:, 0, 0] = cv[:, 1, 1] = g.velocity_m2ps2(tau, tilt) + self._var_v0
            cv[:, 2, 2] = g.vrw_mps_per_sqrt_s ** 2 * tau
            dtilt = g.tilt_m2(t - self._t[0])
            ca[:, 0, 0] = ca[:, 1, 1] = g.tilt_rad ** 2 + dtilt
            ca[:, 2, 2] = g.heading_rad ** 2 + dtilt

    def _track(self, out: dict[str, np.ndarray], rows=None) -> Track:
        every = self.options.output_every
        if rows is None and every > 1:
            rows = slice(None, None, every)
        if rows is not None:
            out = {k: np.ascontiguousarray(v[rows]) for k, v in out.items()}
        return Track(**out, producer=self.name, plugin=DrImu.name,
                     options=attrs.asdict(self.options), crs=self.site.crs)


class DrImuLive(DrImuPropagator):
    """DR-IMU causally (:class:`ns1002_core.interfaces.LiveSource`): the batch propagator's
    set-up, :func:`mechanise` and covariance (``_fill``), fed the IMU records as they arrive.

    It starts at the first record at or after ``t_start_s`` (default: the first record it
    gets; the live runner feeds the records from the end of the standstill on, where the
    batch source starts too) and keeps every ``decimate``-th record from there, as batch
    does. The one difference from batch: with a lever arm, w' is the backward difference
    (batch's central difference would look one sample ahead).
    """

    def __init__(self, plugin: DrImu, ctx: Context):
        imu = self._configure(plugin, ctx)
        self.ref = imu.ref
        lev = ctx.one("levelling")
        self._lev_ref = None if lev is None else lev.ref
        compass = ctx.one("heading")
        self._compass_ref = None if compass is None else compass.ref
        self._ctx = ctx
        self._levelling: list[dict[str, np.ndarray]] = []
        self._compass: list[dict[str, np.ndarray]] = []
        self._started = False
        self._seen = 0   # records from the start on (for decimation)
        self._n_out = 0  # epochs produced (for output_every)
        self._w_last: tuple[float, np.ndarray] | None = None
        self.t_s = math.nan

    def _start_context(self) -> Context:
        """The context's levelling and compass records (those received before the live
        form was made: the standstill) and those fed since, for the start attitude."""
        from ns1002_core.streams import concat

        ctx = self._ctx
        for slot, got in (("levelling", self._levelling), ("heading", self._compass)):
            item = ctx.one(slot)
            if got and item is not None:
                rec = concat([item.records, *got], item.spec)
                ctx = attrs.evolve(ctx, inputs={**ctx.inputs, slot: [attrs.evolve(
                    item, records=rec)]})
        return ctx

    def update(self, ref: str, records) -> Track | None:
        """New records of the IMU (or of the levelling or compass stream, used for the start
        attitude: those that arrived before the first IMU record it integrates)."""
        if ref != self.ref:
            if ref == self._lev_ref and not self._started:
                self._levelling.append(records)
            if ref == self._compass_ref and not self._started:
                self._compass.append(records)
            return None
        t = np.asarray(records["t_s"], float)
        lo = 0
        if not self._started and self.options.t_start_s is not None:
            lo = int(np.searchsorted(t, self.options.t_start_s))
        elif self._started:  # a late record (reception-time jitter) cannot be integrated
            lo = int(np.searchsorted(t, self._state.t_s, side="right"))
        every = self.options.decimate
        rows = np.arange(lo, len(t))
        rows = rows[(self._seen + rows - lo) % every == 0]
        self._seen += len(t) - lo
        if not len(rows):
            return None
        t = t[rows]
        w, f = self._to_body(np.asarray(records["gyro_radps"])[rows],
                             np.asarray(records["accel_mps2"])[rows])
        if self._lever is not None:
            tp, wp = self._w_last if self._w_last is not None else (t[0], w[0])
            wd = np.diff(np.concatenate([wp[None], w]), axis=0) / \
                np.maximum(np.diff(np.concatenate([[tp], t])), 1e-12)[:, None]
            self._w_last = (float(t[-1]), w[-1])
            f = self._lever_arm(f, w, wd)
        out = self._allocate(len(t))
        i0 = 0
        if not self._started:
            self._t, self._gyro, self._fb = t[:1], w[:1], f[:1]
            self._begin(self._start_context())
            s = self._state
            self._fill(out, 0, t[:1], s.att[None], s.vel_ned_mps[None], s.pos_ned_m[None])
            self._started, self._emitted_first = True, True
            t, w, f, i0 = t[1:], w[1:], f[1:], 1
        if len(t):
            att, vel, pos, self._state = mechanise(self._state, t, w, f, self.gravity,
                                                   self._first)
            self._fill(out, i0, t, att, vel, pos)
        self.t_s = float(self._state.t_s)
        n = len(out["t_s"])
        keep = None
        if self.options.output_every > 1:
            keep = (self._n_out + np.arange(n)) % self.options.output_every == 0
        self._n_out += n
        return self._track(out, keep)
