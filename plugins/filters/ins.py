"""INS: a closed-loop error-state (indirect) Kalman filter on the raw inertial stream.

The strapdown mechanisation (spec section 4, exact attitude update) runs on every IMU sample
(:mod:`._ins_kernel`); a 24-state error model (:mod:`ns1002_core.nav.errorstate`: position,
velocity, attitude, gyro and accelerometer biases, gyro scale factors, odometer scale factor,
compass deviation-coefficient errors) is propagated at the covariance epochs and corrected by
the aiding measurements, and every estimated error is fed back into the mechanisation
(Groves, *Principles of GNSS, Inertial and Multisensor Integrated Navigation*, 2nd ed.,
ch. 14; Titterton & Weston ch. 12). Then a Rauch-Tung-Striebel pass over the stored error
state smooths the whole route, so a fix at the end manhole corrects it all; the smoothed
track and its covariance are the result. docs/estimator.md has every model and its source.

Covariance epochs: the first IMU sample at or after each tick of ``update_interval_s`` and
after each aiding measurement's time. Updates at an epoch, each with its own R and a
Mahalanobis gate (rejections counted, and reported with the NIS per aiding type in the
result's extras):

- ``zupt``/``zaru``: zero velocity and zero angular rate while the IMU and the odometer say
  the vehicle stands (a causal detector: trailing window, thresholds as options);
- ``nhc``: no lateral and no vertical body velocity while moving;
- ``odometer``: the mean forward speed between odometer epochs (signed: a counter counting
  down moves backwards), with the scale-factor state; or ``fix_distance``: the distance
  between consecutive grid fixes projected on the direction of travel (the seed's
  GPS-derived distance; the fixes' positions are not used);
- ``compass``: the mean corrected bearing over ``compass_interval_s``, away from turns;
- ``inclinometer``: bank and elevation at standstill;
- ``gnss``: grid (or projected geodetic) positions with the antenna's lever arm
  (``fixes_use = "position"``), and ``gnss_velocity`` where ``fix_velocity_sigma_mps`` is set;
  ``fix_outage_s`` drops the fixes of a time window (a simulated outage);
- ``velocity``: a body velocity (wheel odometry's twist, robot_localization's bags), the
  newest reading at each tick, with the odometer's scale-factor state; NHC is then left out;
- ``attitude``: an AHRS's roll, pitch and yaw through its mounting (robot_localization's
  bags: the IMU message's orientation), one reading every ``attitude_interval_s``;
- ``known_point``: the site's known points (start manhole as the initial covariance, end
  manhole / surveyed points as fixes) and ``heading_prior``: a typed-in start heading.
"""

from __future__ import annotations

import functools
import json
import logging
import math
from typing import Any, Literal

import attrs
import numpy as np

from ns1002_core.errors import ProcessingError
from ns1002_core.interfaces import CalibrationResult, Context, Filter, KnownPoint, Slot
from ns1002_core.nav import errorstate as es
from ns1002_core.nav.gravity import normal_gravity
from ns1002_core.nav.mounting import M_NED_ENU as NED_FROM_ENU  # its own inverse
from ns1002_core.nav.mounting import body_attitude
from ns1002_core.nav.rotation import cross, euler_from_quat, quat_from_euler
from ns1002_core.nav.sensing import DEG, SQRT_H
from ns1002_core.options import option
from ns1002_core.track import FusedResult, Track
from ns1002_plugins.filters import _ins_kernel as kern
from ns1002_plugins.filters._ins_kernel import new_nav

log = logging.getLogger(__name__)

# the compiled loop counts by position (_ins_loop's kind constants): new kinds go at the end
AIDING = ("zupt", "zaru", "levelling", "nhc", "odometer", "fix_distance", "compass",
          "inclinometer", "gnss", "known_point", "heading_prior", "gnss_velocity", "attitude",
          "velocity")


def chi2_cdf(x: float, dof: int) -> float:
    """Chi-square CDF for 1, 2 or 3 degrees of freedom, closed forms (Abramowitz & Stegun
    26.4.4-26.4.5): erf(sqrt(x/2)); 1 - exp(-x/2); erf(sqrt(x/2)) - sqrt(2x/pi) exp(-x/2)."""
    if dof == 1:
        return math.erf(math.sqrt(x / 2))
    if dof == 2:
        return 1 - math.exp(-x / 2)
    if dof == 3:
        return math.erf(math.sqrt(x / 2)) - math.sqrt(2 * x / math.pi) * math.exp(-x / 2)
    raise ValueError(f"dof must be 1, 2 or 3, got {dof}")


def chi2_quantile(p: float, dof: int) -> float:
    """The ``p`` quantile of chi-square with ``dof`` (1-3) degrees of freedom (the gates),
    by bisection of :func:`chi2_cdf` (scipy.stats would cost seconds of import)."""
    lo, hi = 0.0, 200.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if chi2_cdf(mid, dof) < p else (lo, mid)
    return 0.5 * (lo + hi)


# --- options ------------------------------------------------------------------------------------

_ge0 = attrs.validators.ge(0)
_gt0 = attrs.validators.gt(0)
_opt_gt0 = attrs.validators.optional(_gt0)


@attrs.frozen
class InsOptions:
    update_interval_s: float = option(0.1, unit="s", validator=_gt0,
                                      doc="Tick of the covariance epochs and of ZUPT/NHC")
    gate_probability: float = option(
        0.9999, validator=attrs.validators.and_(_gt0, attrs.validators.lt(1)),
        doc="Mahalanobis gate of every update: chi-square quantile of this probability")
    smooth: bool = option(True, doc="Rauch-Tung-Striebel smoothing over the error state")
    # IMU noise model: data-sheet values (IMU400CC, spec 2.1), unless imu_growth gives them
    arw_rad_per_sqrt_s: float = option(
        math.radians(2.25) / SQRT_H, unit="rad/s**0.5", validator=_gt0,
        doc="Gyro angle random walk (2.25 deg/sqrt(h): data sheet, spec 2.1)")
    vrw_mps_per_sqrt_h: float = option(0.1, unit="m/s/hour**0.5", validator=_gt0,
                                       doc="Accelerometer velocity random walk (data sheet)")
    vibration: bool = option(
        True, doc="Add the vibration measured on the run (accelerometer noise above the "
        "data sheet's while moving) to the velocity process noise")
    gyro_instability_radps: float = option(
        math.radians(0.003), unit="rad/s", validator=_gt0, doc="Gyro bias instability "
        "(Gauss-Markov sigma) when no imu_growth is given (0.003 deg/s: spec table 8.2 spread)")
    accel_instability_mps2: float = option(
        0.0005, unit="m/s^2", validator=_gt0, doc="Accelerometer bias instability when no "
        "imu_growth is given (spec table 8.2 spread)")
    bias_tau_s: float = option(300.0, unit="s", validator=_gt0,
                               doc="Correlation time of the bias Gauss-Markov processes")
    gyro_bias_sigma_radps: float = option(
        math.radians(0.02), unit="rad/s", validator=_gt0, doc="Prior sigma of the gyro bias "
        "around the imu_static value (or 0; 0.02 deg/s): the standstill refines it")
    accel_bias_sigma_mps2: float = option(
        0.03, unit="m/s^2", validator=_gt0, doc="Prior sigma of the accelerometer bias "
        "(turn-on, a few mg: data sheet < 8.5 mg)")
    gyro_scale_sigma: float = option(0.003, validator=_gt0,
                                     doc="Prior sigma of the gyro scale-factor errors")
    # IMU gaps (dropouts): coasted over, the vehicle's possible motion in the covariance
    imu_gap_s: float = option(
        0.1, unit="s", validator=_gt0, doc="A sample interval longer than this is an IMU gap "
        "(13 samples of the 134 Hz IMU400CC): coasted over, not integrated through")
    gap_accel_sigma_mps2: float = option(
        0.3, unit="m/s^2", validator=_gt0, doc="The vehicle's acceleration inside an IMU gap, "
        "1 sigma (assumed: a crawler or car starting or braking)")
    gap_tilt_rate_sigma_radps: float = option(
        math.radians(0.2), unit="rad/s", validator=_gt0,
        doc="Its roll and pitch rate inside a gap, 1 sigma (assumed: 0.2 deg/s, a ground "
        "vehicle; docs/estimator.md: at 1 deg/s the tilt, then unobserved for seconds, "
        "takes up the velocity innovations and the track diverges)")
    gap_yaw_rate_sigma_radps: float = option(
        math.radians(5.0), unit="rad/s", validator=_gt0,
        doc="Its turn rate inside a gap, 1 sigma (assumed: 5 deg/s)")
    # start
    start_sigma_m: float = option(0.005, unit="m", validator=_gt0,
                                  doc="Start point sigma per axis when the site gives none")
    heading_sigma_rad: float = option(
        math.radians(5.0), unit="rad", validator=_gt0, doc="Sigma of a typed-in start heading "
        "that comes without one (5 deg; a warning says so)")
    align_max_s: float = option(120.0, unit="s", validator=_gt0,
                                doc="Longest initial standstill used for the alignment")
    # standstill
    zupt: bool = option(True, doc="Zero-velocity updates at standstill")
    zaru: bool = option(True, doc="Zero-angular-rate updates at standstill")
    zupt_window_s: float = option(0.5, unit="s", validator=_gt0,
                                  doc="Trailing window of the standstill detector")
    zupt_accel_ratio: float = option(
        1.6, validator=_gt0, doc="Standstill when the accelerometer variance over the window "
        "is below this multiple of the noise model's (VRW^2 x rate)")
    zupt_gyro_ratio: float = option(
        1.6, validator=_gt0, doc="... and the gyro mean square below this multiple of ARW^2 "
        "x rate")
    zupt_sigma_mps: float = option(
        0.01, unit="m/s", validator=_gt0, doc="ZUPT sigma per axis: rocking at rest and the "
        "IMU errors the model leaves out (0.01 m/s as Foxlin 2005, Skog et al. 2010)")
    levelling_at_rest: bool = option(
        False, doc="Also a levelling update at every standstill (the initial alignment always "
        "levels); off by default: ZUPT already holds the tilt, and both use the same data")
    # motion constraints
    nhc: bool = option(True, doc="Non-holonomic constraint while moving")
    nhc_sigma_mps: float = option(0.01, unit="m/s", validator=_gt0,
                                  doc="NHC sigma: lateral/vertical slip and sway of the body")
    # odometer
    odometer_interval_s: float = option(1.0, unit="s", validator=_gt0,
                                        doc="Odometer updates: distance over about this time")
    odometer_sigma_m: float | None = option(
        None, unit="m", validator=_opt_gt0, doc="Sigma of one reading of the distance since "
        "the first (default: the stream's resolution: +-1/2 count and the reading's time tag)")
    odometer_slip_sigma_m: float = option(
        0.005, unit="m", validator=_ge0, doc="Wheel slip each time the vehicle comes to rest, "
        "N(0, s), a random walk of the distance reading (assumed, as the simulator's 5 mm)")
    odometer_walk_sigma_m_per_sqrt_m: float = option(
        0.0, unit="m/m**0.5", validator=_ge0, doc="Random walk of the distance reading with "
        "the distance driven: variance s^2 per metre (0: a wheel; a cable counter's cable "
        "stretches and snakes on pushed legs, examples/inspection.toml)")
    odometer_time_sigma_s: float = option(
        0.03, unit="s", validator=_ge0, doc="Sigma of an odometer reading's time tag (the "
        "serial link's latency the clock model leaves, assumed): the speed times it is "
        "added to the reading's sigma")
    odometer_scale_sigma: float = option(0.01, validator=_gt0,
                                         doc="Prior sigma of the odometer scale factor")
    # compass
    compass_interval_s: float = option(1.0, unit="s", validator=_gt0,
                                       doc="Compass updates: mean bearing over this time")
    compass_settle_s: float = option(
        2.0, unit="s", validator=_ge0, doc="No compass update within this time of a turn "
        "(the compass lags, spec 5)")
    turn_rate_radps: float = option(math.radians(2.0), unit="rad/s", validator=_gt0,
                                    doc="A turn, for the compass hold-off (2 deg/s)")
    compass_sigma_rad: float | None = option(
        None, unit="rad", validator=_opt_gt0, doc="Sigma of one reading (default: the "
        "compass calibration's sigma at that heading, else 1.6 deg, spec 7.3)")
    compass_disturbance_sigma_rad: float = option(
        0.0, unit="rad", validator=_ge0, doc="Sigma of the magnetic disturbance of the "
        "site's iron, fixed in space, so readings at one place share it (0: an open site; "
        "in a sewer 0.5 deg, the level of reinforced-concrete pipe, docs/scenarios.md: "
        "median 0.37 deg along the route; the start manhole has its own, "
        "compass_start_disturbance_sigma_rad); added to every compass update's R")
    compass_start_disturbance_sigma_rad: float | None = option(
        None, unit="rad", validator=_opt_gt0, doc="Sigma of the disturbance where the run "
        "starts, whose compass readings align the heading before any other measures it (in "
        "a sewer the start manhole's cast-iron frame and cover right above the camera, 1.7 "
        "deg, and a joint, 1 deg: docs/scenarios.md; default: "
        "compass_disturbance_sigma_rad)")
    compass_start_disturbance_length_m: float | None = option(
        None, unit="m", validator=attrs.validators.optional(_ge0), doc="The start's place: "
        "compass readings within this much driven ground of the start share its "
        "disturbance, one update for all of them (a manhole frame's field at 2x its depth "
        "below is 9 % of the field right below it: 5 m for a 2.5 m deep pipe; default: "
        "compass_disturbance_length_m)")
    compass_disturbance_length_m: float = option(
        1.0, unit="m", validator=_ge0, doc="With a disturbance sigma: the distance over "
        "which it changes (the joint spacing of a pipe); one compass update per this much "
        "driven ground, none while standing, so one place's disturbance is counted once")
    declination_rad: float = option(
        0.0, unit="rad", doc="Magnetic declination (east +) when no compass calibration "
        "gives it")
    convergence_rad: float = option(
        0.0, unit="rad", doc="Grid convergence when no compass calibration gives it")
    # inclinometer
    inclinometer_sigma_rad: float = option(
        math.radians(0.01), unit="rad", validator=_gt0,
        doc="Inclinometer sigma (noise and zero offset; 0.01 deg)")
    # grid fixes
    fixes_use: Literal["position", "distance"] = option(
        "position", doc="A grid_position input: GNSS position fixes, or only the distance "
        "between consecutive fixes (the original's GPS-derived distance; no positions used)")
    fix_qualities: tuple[int, ...] = option(
        (), doc="Fix qualities that carry the calibrated sigma (e.g. [3] for the GPS 500's "
        "RTK fixed); empty: all")
    other_fix_sigma_m: float | None = option(
        0.05, unit="m", validator=_opt_gt0, doc="Sigma per axis of the other fixes (float "
        "RTK: a decimetre error correlated over ~10 s changes by ~0.065 m in 1 s, i.e. "
        "0.05 m per fix of a distance); None: drop them")
    fix_sigma_m: float | None = option(
        None, unit="m", validator=_opt_gt0, doc="Fix sigma per horizontal axis (default: the "
        "stream's sigma_m column, a gps_static calibration, else 0.02 m)")
    known_points: bool = option(
        True, doc="Use the site's known points (end manhole, surveyed points) as fixes")
    start: Literal["site", "first_fix"] = option(
        "site", doc="The start point: the site's (start manhole), or the first position fix "
        "with its sigma (a rover whose start nobody surveyed)")
    fix_outage_s: tuple[float, float] | None = option(
        None, unit="s", doc="Drop the fixes with t_s in [start, end] (session seconds): a "
        "simulated GNSS outage, to see the IMU carry the track")
    fix_velocity_sigma_mps: float | None = option(
        None, unit="m/s", validator=_opt_gt0, doc="Use the fixes' NED velocity "
        "(`vel_ned_mps`, GNSS Doppler) with this sigma per axis; without a compass the first "
        "second's mean velocity also gives the initial heading. None: velocities unused")
    velocity_sigma_mps: float = option(
        0.05, unit="m/s", validator=_gt0, doc="Sigma per axis of a body velocity (wheel "
        "odometry twist: slip and skid of the wheels)")
    attitude_interval_s: float = option(1.0, unit="s", validator=_gt0,
                                        doc="AHRS attitude updates: one reading this often")
    attitude_sigma_rad: float | None = option(
        None, unit="rad", validator=_opt_gt0, doc="Sigma of an AHRS's roll, pitch and yaw "
        "(default: the stream's stated covariance `cov_att_rad2`, else 1 deg)")
    attitude_yaw: bool = option(
        True, doc="Update with the AHRS's yaw; false: roll and pitch only, its yaw gives the "
        "start heading alone (a yaw the data show to be wrong, docs/realdata.md)")


# --- what the filter is given -------------------------------------------------------------------

@attrs.frozen
class Noise:
    """The IMU noise model in SI units."""

    arw: float           # rad/sqrt(s)
    vrw: float           # m/s/sqrt(s)
    gyro_bi: float       # rad/s
    accel_bi: float      # m/s^2
    tau_s: float


def _find(ctx: Context, value: str) -> CalibrationResult | None:
    return next((c for c in ctx.calibration.values() if value in c.values), None)


def deviation_covariance(cal: CalibrationResult, coeffs: np.ndarray) -> np.ndarray:
    """Covariance (5, 5) of the compass deviation coefficients, rad^2.

    ``cov_coeffs_rad2`` (the fit's) when the calibration gives it; else from its pairs:
    their residuals averaged per 10-degree heading sector (the readings of one leg share
    their error: the reference bearing is smooth, so sectors, not readings, are the
    independent observations), and the least-squares covariance s^2 (A^T A)^-1 of those
    sector means (Ghilani, *Adjustment Computations*, ch. 11)."""
    if "cov_coeffs_rad2" in cal.values:
        c = np.asarray(cal["cov_coeffs_rad2"], float)
        out = np.eye(5) * 1e-12
        out[:len(c), :len(c)] = c
        return out
    p = len(coeffs)
    if "pair_heading_rad" not in cal.values:
        out = np.eye(5) * 1e-12
        out[0, 0] = float(cal["sigma_heading_rad"]) ** 2
        return out
    h = np.asarray(cal["pair_heading_rad"], float)
    d = np.asarray(cal["pair_deviation_rad"], float)
    kept = np.asarray(cal["pair_kept"], bool) if "pair_kept" in cal.values else np.ones(len(h),
                                                                                        bool)
    h, d = h[kept], d[kept]
    a = np.stack([es.deviation_basis(x)[:p] for x in h])
    r = np.remainder(d - a @ coeffs[:p] + math.pi, 2 * math.pi) - math.pi
    sector = np.floor(np.remainder(h, 2 * math.pi) / (10 * DEG)).astype(int)
    ids = np.unique(sector)
    centre = np.array([math.atan2(np.mean(np.sin(h[sector == i])),
                                  np.mean(np.cos(h[sector == i]))) for i in ids])
    mean_r = np.array([np.mean(r[sector == i]) for i in ids])
    am = np.stack([es.deviation_basis(x)[:p] for x in centre])
    dof = max(len(ids) - p, 1)
    s2 = float(np.sum(mean_r ** 2) / dof)
    out = np.eye(5) * 1e-12
    out[:p, :p] = s2 * np.linalg.inv(am.T @ am)
    return out


@attrs.define
class Aiding:
    """Counters of one aiding type: accepted updates, rejections, the NIS of each accepted."""

    accepted: int = 0
    rejected: int = 0
    nis: list[float] = attrs.field(factory=list)
    dof: int = 1
    t_rejected_s: list[float] = attrs.field(factory=list)  # when: e.g. where the iron was


# --- the forward pass ---------------------------------------------------------------------------

class _Scalar:
    """An attribute of :class:`InsForward` held in its state array ``_st`` (the layout of
    :mod:`._ins_kernel`), so the numpy methods and the compiled loop share it."""

    def __init__(self, index: int, kind: type | None = float):  # None: nan means None
        self.index, self.kind = index, kind

    def __get__(self, obj, cls=None):
        v = float(obj._st[self.index])
        if self.kind is None:
            return None if math.isnan(v) else v
        return self.kind(v)

    def __set__(self, obj, value) -> None:
        obj._st[self.index] = math.nan if value is None else value


STORE = {"t": (), "q": (4,), "v": (3,), "p": (3,), "phi": (es.N_STATES, es.N_STATES),
         "pm": (es.N_STATES, es.N_STATES), "pp": (es.N_STATES, es.N_STATES),
         "dx": (es.N_STATES,)}  # the stored forward pass, per epoch


class InsForward:
    """The forward filter, run up to a given time as the inputs arrive (batch: all at once).

    It keeps the inputs as growing columnar buffers; :meth:`advance` processes the IMU
    samples up to a time, with every measurement up to it. The standstill detector, the
    measurement windows and the epochs depend only on data up to each epoch, so batch and
    live give the same result on the same input.

    ``compiled``: the epoch loop in numba (:mod:`._ins_loop`, the default), or the numpy
    methods below (``_epoch`` and the aiding methods: the same equations in matrix form, the
    reference the tests and benchmarks/bench_ins.py hold the compiled loop to).
    """

    _t_prev_tick = _Scalar(kern.S_TICK_PREV)
    _s_fwd = _Scalar(kern.S_S_FWD)   # signed forward distance, the distance state's fed back
    _s_nom = _Scalar(kern.S_S_NOM)   # the same as mechanised (the fix distances')
    _last_turn_t = _Scalar(kern.S_LAST_TURN)
    _prior_done = _Scalar(kern.S_PRIOR_DONE, bool)
    _last_zaru_k = _Scalar(kern.S_LAST_ZARU_K, int)
    _end_static_from = _Scalar(kern.S_END_STATIC, None)
    k_odo = _Scalar(kern.S_KODO)
    _was_static = _Scalar(kern.S_WAS_STATIC, bool)
    _path = _Scalar(kern.S_PATH)                   # driven ground, either way (m)
    _path_compass = _Scalar(kern.S_PATH_COMPASS)   # _path at the last compass update
    _n = _Scalar(kern.S_N, int)   # epochs stored

    def __init__(self, plugin: Ins, ctx: Context, compiled: bool = True):
        o: InsOptions = plugin.options
        self._st = np.zeros(kern.S_SIZE)
        self._st[kern.S_END_STATIC] = math.nan
        self._st[kern.S_T_DUE] = -math.inf
        self.compiled = compiled
        self.o, self.name, self.site = o, ctx.name or plugin.name, ctx.site
        imu = ctx.one("imu")
        if imu is None:
            raise ProcessingError(f"{self.name}: needs an inertial stream in `inputs`")
        self.imu_ref = imu.ref
        self._c_bs = imu.mounting.body_from_sensor()
        lever = np.asarray(imu.mounting.lever_arm_m, float)
        self._lever = lever if np.any(lever) else None
        if ctx.site.latitude_rad is None:
            raise ProcessingError(f"{self.name}: normal gravity needs the site latitude; set "
                                  f"`latitude_deg` in the spec's [site]")
        self.gravity = normal_gravity(ctx.site.latitude_rad, ctx.site.height_m)
        static = _find(ctx, "gyro_bias_radps")
        self._bg0 = np.zeros(3) if static is None else \
            self._c_bs @ np.asarray(static["gyro_bias_radps"], float)
        self._ba0 = np.zeros(3) if static is None else \
            self._c_bs @ np.asarray(static["accel_bias_mps2"], float)
        self.noise = self._noise(ctx)
        self._facts: dict[str, Any] = {"noise": attrs.asdict(self.noise)}
        # aiding inputs
        self.refs: dict[str, str] = {}
        self._mount_yaw = 0.0
        self._coeffs, self._dev_cov = np.zeros(5), np.eye(5) * 1e-12
        head = ctx.one("heading")
        if head is not None:
            self.refs["heading"] = head.ref
            self._mount_yaw = float(head.mounting.rotation_rad[2])
            self._compass(ctx, head)
        dist = ctx.one("distance")
        if dist is not None:
            self.refs["distance"] = dist.ref
        fixes = ctx.one("fixes")
        if fixes is not None:
            self.refs["fixes"] = fixes.ref
            self._fix_lever = np.asarray(fixes.mounting.lever_arm_m, float)
        att = ctx.one("attitude")
        if att is not None:
            self.refs["attitude"] = att.ref
            self._att_c_bs = att.mounting.body_from_sensor()
        vel = ctx.one("velocity")
        if vel is not None:
            self.refs["velocity"] = vel.ref
            self._vel_c_bs = vel.mounting.body_from_sensor()
        lev = ctx.one("levelling")
        if lev is not None:
            self.refs["levelling"] = lev.ref
            self._lev_mount = np.asarray(lev.mounting.rotation_rad[:2], float)
        gps = _find(ctx, "sigma_e_m")
        self._fix_sigma = o.fix_sigma_m if o.fix_sigma_m is not None else (
            None if gps is None else math.hypot(float(gps["sigma_e_m"]),
                                                float(gps["sigma_n_m"])) / math.sqrt(2))
        self.buf: dict[str, dict[str, np.ndarray]] = {}
        # key -> (its buffer as last set by add, the arrays it views, with room to grow,
        # its generation); the columns derived from them (_derived)
        self._room: dict[str, tuple[dict[str, np.ndarray], dict[str, np.ndarray], int]] = {}
        self._columns: dict[tuple, tuple[int, int, np.ndarray]] = {}
        self._config: tuple | None = None  # _loop_config's, of what it depends on
        self._config_fixed: tuple | None = None  # its fixed part
        self._stats = {k: Aiding() for k in AIDING}
        # the compiled loop's counters (kinds, 3: accepted, rejected, dof) and NIS values
        # (a rejection's time, kind -(i + 1)), kept whole; added to _stats when read
        self._out = (np.zeros((len(AIDING), 3), np.int64), np.empty(256),
                     np.empty(256, np.int64))
        self._folded = (np.zeros((len(AIDING), 3), np.int64), 0)
        self._kern = kern.compiled()
        self._aligned = False
        self._done_k = 0          # IMU samples processed
        self._epochs: list[tuple] = []
        self._store = {k: np.zeros((256, *shape)) for k, shape in STORE.items()}
        # epochs dropped from the store's front, and how many more may be when it fills (the
        # live form's, once shown: its store then keeps the size its first burst needed)
        self.dropped = self.shown = 0
        self._gates = {d: chi2_quantile(o.gate_probability, d) for d in (1, 2, 3)}
        self._known = list(ctx.site.known_points) if o.known_points else []
        beyond = self._beyond_compiled()
        if compiled and beyond:
            log.info("%s: %s run in the numpy loop (the compiled loop has no model for "
                     "them yet)", self.name, " and ".join(beyond))
            self.compiled = False
        if self.compiled:  # the loop config's fixed part now, not on the first live epoch
            self._config_fixed = self._fixed_config(_loop())
        self._p0 = self._initial_covariance()

    def _initial_covariance(self) -> np.ndarray:
        """The error covariance at the alignment but for the start position's block and the
        heading's variance (set there: they depend on the site and the heading's source)."""
        o = self.o
        p = np.zeros((es.N_STATES, es.N_STATES))
        p[es.V, es.V] = np.eye(3) * 0.01 ** 2
        p[es.PSI, es.PSI] = np.diag([(2 * DEG) ** 2, (2 * DEG) ** 2, (10 * DEG) ** 2])
        p[es.BG, es.BG] = np.eye(3) * o.gyro_bias_sigma_radps ** 2
        p[es.BA, es.BA] = np.eye(3) * o.accel_bias_sigma_mps2 ** 2
        p[es.SG, es.SG] = np.eye(3) * o.gyro_scale_sigma ** 2
        p[es.K_ODO, es.K_ODO] = o.odometer_scale_sigma ** 2
        # the distance error starts at 0 (s = 0 here); a floor keeps P positive definite for
        # the smoother's Cholesky factor
        p[es.S_DIST, es.S_DIST] = 1e-3 ** 2
        p[es.DC, es.DC] = self._dev_cov if "heading" in self.refs else np.eye(5) * 1e-12
        return p

    def _beyond_compiled(self) -> list[str]:
        """The aiding of this configuration that only the numpy loop models: an AHRS
        attitude, a body velocity, GNSS velocities (docs/estimator.md, Speed)."""
        return [what for what, used in (("attitude", "attitude" in self.refs),
                                        ("velocity", "velocity" in self.refs),
                                        ("GNSS velocities",
                                         self.o.fix_velocity_sigma_mps is not None)) if used]

    # -- set-up --------------------------------------------------------------------------------
    def _noise(self, ctx: Context) -> Noise:
        o = self.o
        kw = dict(arw=o.arw_rad_per_sqrt_s, vrw=o.vrw_mps_per_sqrt_h / SQRT_H,
                  gyro_bi=o.gyro_instability_radps, accel_bi=o.accel_instability_mps2,
                  tau_s=o.bias_tau_s)
        growth = _find(ctx, "arw_rad_per_sqrt_s")
        if growth is not None:  # measured on this IMU (Allan variance, imu_growth)
            kw.update(arw=float(np.max(growth["arw_rad_per_sqrt_s"])),
                      vrw=float(np.max(growth["vrw_mps_per_sqrt_s"])),
                      gyro_bi=float(np.max(growth["bias_instability_radps"])),
                      accel_bi=float(np.max(growth["accel_bias_instability_mps2"])))
        return Noise(**kw)

    def _compass(self, ctx: Context, head) -> None:
        cal = _find(ctx, "coeffs_rad")
        ref = str(head.attrs.get("reference", head.spec.attrs.get("reference", "magnetic")))
        self._coeffs = np.zeros(5)
        self._dev_cov = np.eye(5) * 1e-12
        self._decl, self._conv = self.o.declination_rad, self.o.convergence_rad
        self._sigma_dirs: tuple[np.ndarray, np.ndarray] | None = None
        self._sigma_compass = 1.6 * DEG  # spec 7.3
        if cal is not None:
            c = np.asarray(cal["coeffs_rad"], float)
            self._coeffs[:len(c)] = c
            self._dev_cov = deviation_covariance(cal, c)
            self._decl, self._conv = float(cal["declination_rad"]), float(cal["convergence_rad"])
            self._sigma_compass = float(cal["sigma_heading_rad"])
            if "sigma_by_direction_rad" in cal.values and len(cal["sigma_by_direction_rad"]):
                self._sigma_dirs = (np.asarray(cal["sector_centre_rad"], float),
                                    np.asarray(cal["sigma_by_direction_rad"], float))
        else:
            log.warning("%s: no compass_deviation calibration: the compass is used without "
                        "deviation correction, with 1.6 deg sigma", self.name)
        if ref == "true":
            self._decl = 0.0
        elif ref == "grid":
            self._decl = self._conv = 0.0

    def _compass_sigma(self, heading_rad: float) -> float:
        if self.o.compass_sigma_rad is not None:
            return self.o.compass_sigma_rad
        if self._sigma_dirs is None:
            return self._sigma_compass
        c, s = self._sigma_dirs
        order = np.argsort(c)
        c, s = c[order], s[order]
        return float(np.interp(heading_rad % (2 * math.pi), c, s, period=2 * math.pi))

    def grid_bearing(self, heading_rad: np.ndarray) -> np.ndarray:
        """Magnetic compass heading -> grid bearing (spec 5: + declination + deviation -
        convergence)."""
        h = np.asarray(heading_rad, float)
        basis = np.stack([np.ones_like(h), np.sin(h), np.cos(h), np.sin(2 * h), np.cos(2 * h)],
                         axis=-1)
        return h + self._decl + basis @ self._coeffs - self._conv

    # -- input buffers -----------------------------------------------------------------------
    def add(self, key: str, records: dict[str, np.ndarray]) -> None:
        """Append records of ``key`` ("imu", "heading", "distance", "fixes", "levelling")."""
        cols = _COLUMNS[key] + (("vel_ned_mps",) if key == "fixes" and
                                self.o.fix_velocity_sigma_mps is not None else ())
        new = {c: np.asarray(records[c], float) for c in cols if c in records}
        if "t_s" not in new:
            raise ProcessingError(f"{self.name}: {key} records have no t_s")
        if key == "imu":
            w = np.asarray(records["gyro_radps"], float) @ self._c_bs.T
            f = np.asarray(records["accel_mps2"], float) @ self._c_bs.T
            new = {"t_s": new["t_s"], "w": w, "f": f}
        if key == "velocity":
            new["vel_body_mps"] = new["vel_body_mps"] @ self._vel_c_bs.T
        if key == "attitude":  # the sensor's attitude as the body's (nav.mounting)
            rpy = body_attitude(new["roll_rad"], new["pitch_rad"], new["yaw_rad"],
                                self._att_c_bs)
            var = np.full((len(rpy), 3), (self.o.attitude_sigma_rad or DEG) ** 2)
            if self.o.attitude_sigma_rad is None and "cov_att_rad2" in new:
                stated = np.diagonal(new["cov_att_rad2"], axis1=1, axis2=2)
                var = np.where(np.isfinite(stated) & (stated > 0), stated, var)
            if not self.o.attitude_yaw:
                var[:, 2] = math.inf  # an infinite sigma: the yaw row is left out
            new = {"t_s": new["t_s"], "rpy": rpy, "var": var}
        ok = np.isfinite(new["t_s"])
        for c, v in new.items():
            if c in ("t_s", "quality"):
                continue
            good = ~np.isnan(v) if c == "var" else np.isfinite(v)  # an inf sigma: unused
            if not good.all():  # (the per-record reduction only where one is bad)
                ok &= good if v.ndim == 1 else good.reshape(len(v), -1).all(axis=1)
        if key == "fixes" and self.o.fix_outage_s is not None:
            ok &= ~((new["t_s"] >= self.o.fix_outage_s[0]) &
                    (new["t_s"] <= self.o.fix_outage_s[1]))
        if key == "fixes" and self.o.fix_qualities and "quality" in new:
            good = np.isin(new["quality"], self.o.fix_qualities)
            ok &= good if self.o.other_fix_sigma_m is None else (good | (new["quality"] > 0))
        if not ok.all():
            new = {c: v[ok] for c, v in new.items()}
        old = self.buf.get(key)
        if old is not None and len(old["t_s"]):
            keep = new["t_s"] > old["t_s"][-1]  # time order per input
            if not keep.all():
                new = {c: v[keep] for c, v in new.items()}
        elif len(new["t_s"]) > 1:
            keep = np.concatenate([[True], np.diff(new["t_s"]) > 0])
            new = {c: v[keep] for c, v in new.items()}
        self.buf[key] = _appended(self._room, key, old, new)
        if key in ("distance", "fixes"):  # the epochs' times depend on them
            self._st[kern.S_T_DUE] = -math.inf

    # -- the standstill detector ---------------------------------------------------------------
    def _static(self, k0: int, k1: int) -> np.ndarray:
        """Standstill flags of IMU samples k0..k1-1, each from the window of
        ``zupt_window_s`` centred on it: accelerometer variance and gyro mean square against
        the noise model's per-sample variances (a GLRT-like test; Skog et al., IEEE TBME
        57(11), 2010), and no odometer count within ``zupt_window_s`` either side (a creeping
        crawler moves a count only every few tenths of a second). The look-ahead is half a
        window (IMU) and a window (odometer): the live form waits that long (:meth:`lag_s`)."""
        b = self.buf["imu"]
        t = b["t_s"]
        h = max(round(0.5 * self.o.zupt_window_s * self._rate), 1)
        if k1 <= k0:
            return np.zeros(0, bool)
        sa2 = self.noise.vrw ** 2 * self._rate
        sg2 = self.noise.arw ** 2 * self._rate
        if self.compiled:  # the same, compiled (_ins_loop.imu_static)
            ok = np.empty(k1 - k0, bool)
            _loop().imu_static(b["f"], b["w"], self._bg0, k0, k1, h,
                            self.o.zupt_accel_ratio * sa2, self.o.zupt_gyro_ratio * sg2, ok)
        else:
            ok = self._imu_static(k0, k1, h, sa2, sg2)
        d = self.buf.get("distance")
        if d is not None and len(d["t_s"]) and self.compiled:  # (_ins_loop.counter_still)
            _loop().counter_still(d["t_s"], d["distance_m"], t, k0, k1, self.o.zupt_window_s,
                                  ok)
        elif d is not None and len(d["t_s"]):
            tt = t[k0:k1]
            i1 = np.searchsorted(d["t_s"], tt + self.o.zupt_window_s, side="right") - 1
            i0 = np.searchsorted(d["t_s"], tt - self.o.zupt_window_s, side="right") - 1
            moved = (i1 >= 0) & (d["distance_m"][np.maximum(i1, 0)] !=
                                 d["distance_m"][np.maximum(i0, 0)])
            ok &= ~moved
        if "velocity" in self.buf and len(self.buf["velocity"]["t_s"]):
            ok &= ~self._wheels_turning(t[k0:k1])
        return ok

    def _imu_static(self, k0: int, k1: int, h: int, sa2: float, sg2: float) -> np.ndarray:
        """The IMU's part of :meth:`_static` (numpy; the compiled loop's is
        :func:`._ins_loop.imu_static`)."""
        b = self.buf["imu"]
        lo, hi = max(k0 - h, 0), min(k1 + h, len(b["t_s"]))
        f, w = b["f"][lo:hi], b["w"][lo:hi] - self._bg0
        idx = np.arange(k0, k1) - lo
        a, z = np.maximum(idx - h, 0), np.minimum(idx + h + 1, hi - lo)
        cnt = z - a

        def window_sum(x):  # sums over [j - h, j + h] (fewer samples at the ends)
            c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(x, axis=0)])
            return c[z] - c[a]

        s1, s2 = window_sum(f), window_sum(f * f)
        var_a = np.sum(s2 - s1 * s1 / cnt[:, None], axis=1) / np.maximum(cnt - 1, 1) / 3
        ms_g = window_sum(np.sum(w * w, axis=1)) / cnt / 3
        return (var_a < self.o.zupt_accel_ratio * sa2) & (ms_g < self.o.zupt_gyro_ratio * sg2)

    def _wheels_turning(self, tt: np.ndarray) -> np.ndarray:
        """True where the body velocity input (a wheel twist) reads more than 3 sigma within
        ``zupt_window_s``: a vibrating vehicle on the move is no standstill."""
        v = self.buf["velocity"]
        fast = np.linalg.norm(v["vel_body_mps"], axis=1) > 3 * self.o.velocity_sigma_mps
        c = np.concatenate([[0], np.cumsum(fast)])
        i0 = np.searchsorted(v["t_s"], tt - self.o.zupt_window_s, side="left")
        i1 = np.searchsorted(v["t_s"], tt + self.o.zupt_window_s, side="right")
        return c[i1] > c[i0]

    def lag_s(self) -> float:
        """How far behind the newest input the live form processes (the detector's
        look-ahead)."""
        return self.o.zupt_window_s + 0.05

    # -- alignment -----------------------------------------------------------------------------
    def _align(self, t_end: float) -> bool:
        """Initial attitude and covariance from the initial standstill, once it has ended (or
        lasted ``align_max_s``): levelling from the mean specific force, heading from the
        compass mean, then the updates of the standstill refine both."""
        b = self.buf.get("imu")
        if b is None or len(b["t_s"]) < 50:
            return False
        t = b["t_s"]
        self._rate = 1.0 / float(np.median(np.diff(t[:50])))  # the same in batch and live
        k_end = int(np.searchsorted(t, t_end, side="right"))
        moving = self._first_moving(k_end)
        if len(moving):
            k_static = int(moving[0])
        elif t[k_end - 1] - t[0] >= self.o.align_max_s:
            k_static = k_end
        else:
            return False  # still standing: wait for the end of the standstill
        k_static = max(k_static, 2)
        moving_start = t[k_static - 1] - t[0] < 1.0
        k_level = k_static
        if moving_start:
            log.warning("%s: the session starts moving (%.2f s of standstill); the initial "
                        "levelling and heading are rough", self.name, t[k_static - 1] - t[0])
            # level on the first second all the same: the vehicle's own acceleration then
            # tilts it (a ground vehicle starting off: up to ~0.5 m/s^2, 3 deg; NaveGo's
            # rover: 0.6 m/s^2 over its first second), which the levelling's sigma allows
            k_level = max(min(int(np.searchsorted(t, t[0] + 1.0)), k_end), k_static)
        self._t_motion = float(t[k_static - 1])
        if self.o.start == "first_fix":
            self._start_from_first_fix()
        f = np.mean(b["f"][:k_level] - self._ba0, axis=0)
        roll = math.atan2(-f[1], -f[2])  # at rest f_b = -C_bn g (Groves eq. 5.101)
        pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
        heading, source = self._initial_heading(t[0], t[k_static - 1])
        self._facts.update(initial_heading_source=source,
                           initial_rpy_deg=[roll / DEG, pitch / DEG, heading / DEG])
        q = quat_from_euler(np.array([roll, pitch, heading]))
        self.nav = new_nav(q, float(t[0]))
        self.bg, self.ba, self.sg = self._bg0.copy(), self._ba0.copy(), np.zeros(3)
        self.k_odo = 0.0
        o = self.o
        p = self._p0.copy()
        s0 = self.site.start_sigma_m if self.site.start_sigma_m is not None else o.start_sigma_m
        p[0, 0] = p[1, 1] = s0 ** 2
        p[2, 2] = (2 * s0) ** 2
        if source == "typed-in":
            p[8, 8] = self._typed_heading_sigma() ** 2
        elif source == "none":
            p[8, 8] = (30 * DEG) ** 2
        self.cov = p
        # the levelling update with the standstill's mean specific force (Groves 5.6.2):
        # it ties the tilt to the horizontal accelerometer biases, as they truly are
        sig = self.noise.vrw / math.sqrt(max(t[k_static - 1] - t[0], 0.1))
        sig = max(sig, 0.5) if moving_start else sig
        self._dx_epoch = np.zeros(es.N_STATES)
        self._apply(*es.levelling(self._c_nb(), f, self.gravity, max(sig, 1e-5)), "levelling")
        self._aligned = True
        self._k = 1            # next IMU sample to mechanise
        self._t_prev_tick = float(t[0])
        self._s_fwd = 0.0      # signed forward distance since the start (m)
        self._s_nom = 0.0      # the same without the distance state's corrections
        self._path = 0.0
        self._path_compass = -math.inf
        self._s_at: dict[str, tuple[float, float]] = {}  # key -> (t, s_fwd) at its last update
        self._ptr = {k: 0 for k in ("heading", "distance", "fixes", "levelling", "attitude",
                                         "velocity")}
        self._t_attitude = -math.inf
        self._last_turn_t = -math.inf
        self._prior_done = False
        self._last_zaru_k = 0
        self._end_static_from: float | None = None
        self._record_epoch(np.eye(es.N_STATES), p, self.cov, self._dx_epoch)
        return True

    def _start_from_first_fix(self) -> None:
        """The site's start point and sigma from the first position fix (``start =
        "first_fix"``): the track's origin is where the receiver first put it."""
        fx = self.buf.get("fixes")
        if fx is None or not len(fx["t_s"]):
            raise ProcessingError(f"{self.name}: start = 'first_fix' needs position fixes in "
                                  f"`inputs` before the motion starts")
        self.site = attrs.evolve(self.site, start_enu_m=(float(fx["e_m"][0]),
                                                         float(fx["n_m"][0]),
                                                         float(fx["u_m"][0])),
                                 start_sigma_m=self._fix_sigma_of(0))

    def _first_moving(self, k_end: int) -> np.ndarray:
        """The first moving sample before k_end (as an array of 0 or 1 index), the detector
        run over growing chunks: a sample's flag depends only on its window, so this is
        :meth:`_static` (0, k_end) without flagging a whole session at alignment."""
        k0, size = 0, 4096
        while k0 < k_end:
            k1 = min(k0 + size, k_end)
            moving = np.flatnonzero(~self._static(k0, k1))
            if len(moving):
                return moving[:1] + k0
            k0, size = k1, 2 * size
        return np.zeros(0, int)

    def _initial_heading(self, t0: float, t1: float) -> tuple[float, str]:
        h = self.buf.get("heading")
        if h is not None and len(h["t_s"]):
            sel = (h["t_s"] >= t0) & (h["t_s"] <= max(t1, t0 + 1.0))
            if not sel.any():
                sel = np.zeros(len(h["t_s"]), bool)
                sel[0] = True
            g = self.grid_bearing(h["heading_rad"][sel]) - self._mount_yaw
            return math.atan2(np.mean(np.sin(g)), np.mean(np.cos(g))), "compass"
        if self.site.start_heading_rad is not None:
            return self.site.start_heading_rad, "typed-in"
        a = self.buf.get("attitude")
        if a is not None and len(a["t_s"]):
            return float(a["rpy"][0, 2]), "attitude"
        fx = self.buf.get("fixes")
        if fx is not None and "vel_ned_mps" in fx:  # the course over ground (in motion)
            v = fx["vel_ned_mps"][fx["t_s"] <= fx["t_s"][0] + 1.0].mean(axis=0)
            if math.hypot(v[0], v[1]) > 3 * self.o.fix_velocity_sigma_mps:
                return math.atan2(v[1], v[0]), "fix_velocity"
        log.warning("%s: no compass and no start heading: starting at grid north with a "
                    "30 deg sigma", self.name)
        return 0.0, "none"

    # -- helpers -------------------------------------------------------------------------------
    def _c_nb(self) -> np.ndarray:
        w, x, y, z = self.nav[0:4]
        return np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])

    def _rpy(self) -> np.ndarray:
        return euler_from_quat(self.nav[0:4])

    def _apply(self, dz, h, r, kind: str) -> bool:
        """Gate, update and feed back one measurement; counted under ``kind``."""
        st = self.stats[kind]
        st.dof = len(dz)
        dx, cov, nis = es.update(self.cov, dz, h, r, self._gates[len(dz)])
        if dx is None:
            st.rejected += 1
            st.t_rejected_s.append(float(self.nav[16]))
            return False
        st.nis.append(nis)
        st.accepted += 1
        self.cov = cov
        self._feedback(dx)
        return True

    def _feedback(self, dx: np.ndarray) -> None:
        q, v, p = es.correct(self.nav[0:4], self.nav[4:7], self.nav[7:10], dx)
        self.nav[0:4], self.nav[4:7], self.nav[7:10] = q, v, p
        self.bg -= dx[es.BG]
        self.ba -= dx[es.BA]
        self.sg -= dx[es.SG]
        self.k_odo -= dx[es.K_ODO]
        self._s_fwd -= dx[es.S_DIST]
        self._coeffs = self._coeffs - dx[es.DC] if "heading" in self.refs else self._coeffs
        self._dx_epoch += dx

    def _record_epoch(self, phi, p_prior, p_post, dx) -> None:
        if self._n >= len(self._store["t"]):
            self._grow_store()  # (the live form's may drop shown epochs: n after it)
        n, s = self._n, self._store
        s["t"][n], s["q"][n], s["v"][n], s["p"][n] = (self.nav[16], self.nav[0:4],
                                                      self.nav[4:7], self.nav[7:10])
        s["phi"][n], s["pm"][n], s["pp"][n], s["dx"][n] = phi, p_prior, p_post, dx
        self._n = n + 1

    def _reserve(self, n: int) -> None:
        """Room for n epochs in the store at once (else the loop stops to grow it)."""
        if n > len(self._store["t"]):
            self._grow_store(n)

    def _grow_store(self, size: int | None = None) -> None:
        """Room for ``size`` epochs (default: one more than stored): the epochs the live form
        has shown dropped first (:attr:`shown`; the last one always stays, known points
        update it), else twice the present room (amortised O(1))."""
        size = max(size or 0, self._n + 1)
        d = min(self.shown, self._n - 1)
        if d > 0:
            for v in self._store.values():
                v[:self._n - d] = v[d:self._n]
            self._n -= d
            self.dropped += d
            self.shown = 0
            size -= d
        cap = len(self._store["t"])
        if size <= cap:
            return
        size = max(size, 2 * cap)
        for k, v in self._store.items():
            new = np.empty((size, *v.shape[1:]))
            new[:self._n] = v[:self._n]
            self._store[k] = new

    # -- the loop ------------------------------------------------------------------------------
    def advance(self, t_end: float, final: bool = False) -> int:
        """Process the IMU samples with ``t_s <= t_end``; returns the number of new epochs.
        Samples after the last epoch wait for the next call unless ``final``."""
        if not self._aligned and not self._align(t_end):
            return 0
        t = self.buf["imu"]["t_s"]
        k_last = int(np.searchsorted(t, t_end, side="right"))
        if k_last <= self._k or (not final and t[k_last - 1] < self._st[kern.S_T_DUE]):
            return 0  # no new sample, or none yet at the next epoch's time (S_T_DUE)
        if self.compiled:
            return self._advance_compiled(k_last, final)
        n0 = self._n
        flags = self._static(self._k, k_last)
        tick = self.o.update_interval_s
        k = self._k
        self._st[kern.S_T_DUE] = -math.inf
        while k < k_last:
            # the next epoch: the first sample at or after the next tick or measurement
            t_next = min(self._t_prev_tick + tick, self._next_measurement_time())
            k1 = max(int(np.searchsorted(t, t_next, side="left")), k)
            if k1 >= k_last:
                if not final:
                    self._st[kern.S_T_DUE] = t_next
                    break  # the epoch's sample has not arrived yet
                k1 = k_last - 1
            self._mechanise(k, k1 + 1)
            static = bool(np.all(flags[k - self._k:k1 + 1 - self._k]))
            self._epoch(k1, static)
            if t[k1] >= self._t_prev_tick + tick:
                self._t_prev_tick = float(t[k1])
            k = k1 + 1
        self._k = k
        return self._n - n0

    # -- the compiled loop --------------------------------------------------------------------
    def _advance_compiled(self, k_last: int, final: bool) -> int:
        """:meth:`advance` through :func:`._ins_loop.run_epochs` (the samples before
        ``k_last``): it returns when done, when the store needs room, or at an epoch with a
        known point due (applied here)."""
        loop = _loop()
        b = self.buf["imu"]
        t, n0 = b["t_s"], self._n
        flags = self._static(self._k, k_last)
        imu, inputs = (t, b["w"], b["f"]), self._loop_inputs(self._loop_config(loop)[2])
        k = self._k
        # the epochs to come: a tick each, one per odometer record or fix not yet used at
        # most (the records before the read pointers are done: a live call's room does not
        # grow with the history)
        pending = (len(inputs[2][0]) - int(self._st[kern.S_PTR_D]) +
                   len(inputs[3][0]) - int(self._st[kern.S_PTR_F]))
        due = int((t[k_last - 1] - t[k]) / self.o.update_interval_s) + pending + 64
        self._reserve(self._n + due)
        while True:
            cfg, kp_t, _ = self._loop_config(loop)
            xs = (self.nav, self.bg, self.ba, self.sg, self._coeffs, self.cov, self._dx_epoch,
                  self._st)
            room = min(len(self._store["t"]) - self._n, due)
            self._nis_room(loop.NIS_ROOM * room + pending + 16)
            k, status = loop.run_epochs(k, k_last, final, flags, self._k, imu, inputs, kp_t,
                                        xs, self._out, tuple(self._store.values()), cfg)
            if status == loop.FULL:
                if self._n >= len(self._store["t"]):
                    self._grow_store()
                else:  # the NIS values' room
                    self._nis_room(len(self._out[1]))
            elif status == loop.KNOWN:
                self._known_point_updates(float(self.nav[16]))
                self._restore_last()
            else:
                break
        self._k = k
        return self._n - n0

    def _nis_room(self, m: int) -> None:
        """Room for ``m`` more NIS values in :attr:`_out` (doubled when short)."""
        counts, val, kind = self._out
        n = int(self._st[kern.S_NIS])
        if n + m > len(val):
            size = max(2 * len(val), n + m)
            grown = np.empty(size), np.empty(size, np.int64)
            grown[0][:n], grown[1][:n] = val[:n], kind[:n]
            self._out = (counts, *grown)

    @property
    def stats(self) -> dict[str, Aiding]:
        """Per aiding type its counters and NIS values (the compiled loop's added on reading:
        counting them on every live update cost a tenth of its time)."""
        counts, nis_val, nis_kind = self._out
        done, n0 = self._folded
        n = int(self._st[kern.S_NIS])
        if n == n0:
            return self._stats
        val, kind = nis_val[n0:n], nis_kind[n0:n]
        for i in np.flatnonzero((counts[:, :2] != done[:, :2]).any(axis=1)).tolist():
            st = self._stats[AIDING[i]]
            st.accepted += int(counts[i, 0] - done[i, 0])
            st.rejected += int(counts[i, 1] - done[i, 1])
            st.dof = int(counts[i, 2])
            st.nis.extend(val[kind == i].tolist())
            st.t_rejected_s.extend(val[kind == -(i + 1)].tolist())
        self._folded = (counts.copy(), n)
        return self._stats

    def _loop_inputs(self, table: tuple[np.ndarray, np.ndarray] | None) -> tuple:
        """The aiding columns as the loop takes them (empty when an input is absent);
        ``table``: :meth:`_sigma_table`'s."""
        z, buf = np.zeros(0), self.buf
        h = buf.get("heading") if "heading" in self.refs else None
        head = (z, z) if h is None else (h["t_s"], h["heading_rad"])
        d = buf.get("distance") if "distance" in self.refs else None
        dist = (z, z, z) if d is None else (
            d["t_s"], d["distance_m"],
            d["resolution_m"] if "resolution_m" in d else
            self._derived("distance", "resolution_m", lambda i0, i1: np.full(i1 - i0, 0.01)))
        fx = buf.get("fixes") if "fixes" in self.refs else None
        if fx is None:
            fixes = (z, np.zeros((0, 3)), z)
        else:
            start = np.asarray(self.site.start_enu_m, float)

            def ned(i0: int, i1: int) -> np.ndarray:  # exact: NED_FROM_ENU permutes, signs
                enu = np.stack([fx["e_m"][i0:i1], fx["n_m"][i0:i1], fx["u_m"][i0:i1]],
                               axis=1) - start
                return enu @ NED_FROM_ENU.T

            fixes = (fx["t_s"], self._derived("fixes", ("ned", *start.tolist()), ned),
                     self._derived("fixes", "sigma", lambda i0, i1: np.array(
                         [self._fix_sigma_of(i) for i in range(i0, i1)], float)))
        lv = buf.get("levelling") if "levelling" in self.refs else None
        lev = (z, z, z) if lv is None else (lv["t_s"], lv["bank_rad"], lv["elevation_rad"])
        table = (np.zeros(2), np.zeros(2)) if table is None else table
        fix_lever = getattr(self, "_fix_lever", np.zeros(3))
        imu_lever = np.zeros(3) if self._lever is None else self._lever
        return head, table, dist, fixes, lev, fix_lever, imu_lever

    def _derived(self, key: str, name, rows) -> np.ndarray:
        """A column derived row by row from the buffer of ``key``, ``rows(i0, i1)`` giving
        rows i0..i1-1: kept and extended as the buffer grows (an input's rows do not change
        once added), so each call computes only the new rows; all of them again when the
        buffer was set from outside :meth:`add`."""
        b = self.buf[key]
        n = len(b["t_s"])
        room = self._room.get(key)
        gen = room[2] if room is not None and room[0] is b else None
        if gen is None:
            return np.ascontiguousarray(rows(0, n))
        have = self._columns.get((key, name))
        if have is None or have[0] != gen:
            have = (gen, 0, None)
        _, n0, col = have
        if col is None or n > n0:
            new = np.asarray(rows(n0, n), float)
            if col is None or n > len(col):
                grown = np.empty((max(2 * n, 64), *new.shape[1:]))
                if col is not None:
                    grown[:n0] = col[:n0]
                col = grown
            col[n0:n] = new
        self._columns[(key, name)] = (gen, n, col)
        return col[:n]

    def _sigma_table(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The compass calibration's sigma by direction as np.interp(period=2 pi) extends it
        (sorted on [0, 2 pi), one point wrapped at each end), or None for a constant sigma."""
        if "heading" not in self.refs or self.o.compass_sigma_rad is not None or \
                self._sigma_dirs is None:
            return None
        c, s = self._sigma_dirs
        c = np.remainder(c, 2 * math.pi)
        order = np.argsort(c)
        c, s = c[order], s[order]
        return (np.concatenate([c[-1:] - 2 * math.pi, c, c[:1] + 2 * math.pi]),
                np.concatenate([s[-1:], s, s[:1]]))

    def _loop_config(self, loop) -> tuple[np.ndarray, np.ndarray, tuple | None]:
        """The options and constants as the loop's ``cfg`` array, the pending known points'
        times and :meth:`_sigma_table` (made again only when what they depend on changed:
        the alignment, the heading prior, the known points applied; the rest once, when the
        filter is set up, so that the live form's first epoch does not build it)."""
        key = (self._t_motion, self._prior_done, self._facts.get("initial_heading_source"),
               [id(kp) for kp in self._known])
        if self._config is not None and self._config[0] == key and self._config[1] is self.site:
            return self._config[2]
        if self._config_fixed is None:
            self._config_fixed = self._fixed_config(loop)
        cfg, table = self._config_fixed
        cfg = cfg.copy()
        prior = not (self.site.start_heading_rad is None or
                     self._facts.get("initial_heading_source") == "typed-in")
        cfg[loop.C_PRIOR_USE] = prior and not self._prior_done
        cfg[loop.C_PRIOR_HEADING] = self.site.start_heading_rad if prior else 0.0
        cfg[loop.C_PRIOR_SIGMA] = (self._typed_heading_sigma() if prior and not
                                   self._prior_done else 1.0)
        cfg[loop.C_T_MOTION] = self._t_motion
        cfg[loop.C_KP_DIST] = min((kp.distance_m for kp in self._known
                                   if kp.distance_m is not None), default=math.inf)
        kp_t = np.array([kp.t_s for kp in self._known if kp.t_s is not None], float)
        self._config = (key, self.site, (cfg, kp_t, table))
        return cfg, kp_t, table

    def _fixed_config(self, loop) -> tuple[np.ndarray, tuple | None]:
        """The part of :meth:`_loop_config` fixed while the filter runs (nothing the
        alignment or a start at the first fix changes), and the sigma table."""
        o, nz, cfg = self.o, self.noise, np.zeros(loop.C_SIZE)
        head = "heading" in self.refs
        table = self._sigma_table()
        start_length, start_disturbance = self._start_place()
        values = {
            loop.C_TICK: o.update_interval_s, loop.C_ODO_INT: o.odometer_interval_s,
            loop.C_COMPASS_INT: o.compass_interval_s, loop.C_SETTLE: o.compass_settle_s,
            loop.C_TURN: o.turn_rate_radps, loop.C_VIBRATION: o.vibration, loop.C_ZUPT: o.zupt,
            loop.C_ZARU: o.zaru, loop.C_NHC: o.nhc, loop.C_LEVEL_REST: o.levelling_at_rest,
            loop.C_ZUPT_SIGMA: o.zupt_sigma_mps, loop.C_NHC_SIGMA: o.nhc_sigma_mps,
            loop.C_ODO_SIGMA: math.nan if o.odometer_sigma_m is None else o.odometer_sigma_m,
            loop.C_ODO_SLIP: o.odometer_slip_sigma_m,
            loop.C_ODO_WALK: o.odometer_walk_sigma_m_per_sqrt_m,
            loop.C_ODO_TIME: o.odometer_time_sigma_s,
            loop.C_INCL_SIGMA: o.inclinometer_sigma_rad,
            loop.C_FIX_POSITION: o.fixes_use == "position", loop.C_ARW: nz.arw,
            loop.C_VRW: nz.vrw, loop.C_GYRO_BI: nz.gyro_bi, loop.C_ACCEL_BI: nz.accel_bi,
            loop.C_TAU: nz.tau_s, loop.C_GRAVITY: self.gravity,
            loop.C_MOUNT_YAW: self._mount_yaw,
            loop.C_DECL: self._decl if head else 0.0, loop.C_CONV: self._conv if head else 0.0,
            loop.C_COMPASS_SIGMA: (math.nan if table is not None else
                                   self._compass_sigma(0.0) if head else 0.0),
            loop.C_GATE1: self._gates[1], loop.C_GATE2: self._gates[2],
            loop.C_GATE3: self._gates[3],
            loop.C_HAVE_HEADING: head, loop.C_HAVE_DIST: "distance" in self.refs,
            loop.C_HAVE_FIXES: "fixes" in self.refs,
            loop.C_HAVE_LEV: "levelling" in self.refs, loop.C_HAVE_LEVER: self._lever is not None,
            loop.C_LEV_MOUNT0: self._lev_mount[0] if "levelling" in self.refs else 0.0,
            loop.C_LEV_MOUNT1: self._lev_mount[1] if "levelling" in self.refs else 0.0,
            loop.C_DISTURB_SIGMA: o.compass_disturbance_sigma_rad,
            loop.C_START_LENGTH: start_length, loop.C_START_DISTURB: start_disturbance,
            loop.C_DISTURB_LENGTH: o.compass_disturbance_length_m,
            loop.C_GAP_S: o.imu_gap_s, loop.C_GAP_ACCEL: o.gap_accel_sigma_mps2,
            loop.C_GAP_TILT: o.gap_tilt_rate_sigma_radps,
            loop.C_GAP_YAW: o.gap_yaw_rate_sigma_radps,
        }
        for i, v in values.items():
            cfg[i] = v
        return cfg, table

    def _next_measurement_time(self) -> float:
        nxt = math.inf
        for key in ("distance", "fixes"):
            if key in self.buf:
                td = self.buf[key]["t_s"]
                i = self._ptr[key]
                if key == "distance" and "distance" in self._s_at:  # the next one used
                    t_min = self._s_at["distance"][0] + 0.999 * self.o.odometer_interval_s
                    i = max(i, int(np.searchsorted(td, t_min, side="left")))
                if i < len(td):
                    nxt = min(nxt, float(td[i]))
        for kp in self._known:
            if kp.t_s is not None and kp.t_s > self.nav[16]:
                nxt = min(nxt, kp.t_s)
        return nxt

    def _mechanise(self, a: int, b: int) -> None:
        buf = self.buf["imu"]
        acc = np.zeros(11)
        if self._lever is None:
            self._kern(buf["t_s"], buf["w"], buf["f"], a, b, self.nav, self.bg, self.ba,
                       self.sg, self.gravity, self.o.imu_gap_s, acc)
        else:
            self._kern(buf["t_s"][a:b], buf["w"][a:b], self._lever_force(a, b), 0, b - a,
                       self.nav, self.bg, self.ba, self.sg, self.gravity, self.o.imu_gap_s, acc)
        self._acc = acc
        self._s_fwd += acc[7]
        self._s_nom += acc[7]
        self._path += acc[8]
        dt = acc[0]
        if dt > 0 and abs(acc[6] / dt) > self.o.turn_rate_radps:
            self._last_turn_t = float(self.nav[16])

    def _lever_force(self, a: int, b: int) -> np.ndarray:
        """The body origin's specific force from the IMU's: f_o = f - w' x l - w x (w x l)
        (rigid body, Titterton & Weston eq. 10.10), w' by backward differences (causal)."""
        buf = self.buf["imu"]
        lo = max(a - 1, 0)
        w = buf["w"][lo:b] - self.bg
        t = buf["t_s"][lo:b]
        wd = np.zeros_like(w)
        wd[1:] = np.diff(w, axis=0) / np.maximum(np.diff(t), 1e-9)[:, None]
        lever = self._lever
        fo = buf["f"][lo:b] - cross(wd, lever) - cross(w, cross(w, lever))
        return fo[a - lo:]

    def _epoch(self, k: int, static: bool) -> None:
        """Propagate the covariance to IMU sample k and apply the measurements due."""
        o, acc = self.o, self._acc
        dt = acc[0]
        c_nb = self._c_nb()
        if dt > 0:
            f_n, w_b = acc[1:4] / dt, acc[4:7] / dt
            phi = es.transition(c_nb, f_n, w_b, dt, self.noise.tau_s, self.noise.tau_s,
                                self.nav[4:7])
            vrw = self.noise.vrw if static or not o.vibration else self._moving_vrw(k)
            q = es.process_noise(c_nb, dt, self.noise.arw, vrw, self.noise.gyro_bi,
                                 self.noise.tau_s, self.noise.accel_bi, self.noise.tau_s)
            # the counter's error grows with the distance driven (cable stretch, snaking),
            # and by the wheel's slip each time the vehicle comes to rest
            q[es.S_DIST, es.S_DIST] += o.odometer_walk_sigma_m_per_sqrt_m ** 2 * acc[8]
            if static and not self._was_static:
                q[es.S_DIST, es.S_DIST] += o.odometer_slip_sigma_m ** 2
            self._was_static = static
            if acc[9] > 0:  # an IMU gap coasted over (docs/estimator.md, IMU gaps)
                q = q + es.gap_noise(acc[9], o.gap_accel_sigma_mps2,
                                     o.gap_tilt_rate_sigma_radps, o.gap_yaw_rate_sigma_radps)
                q = q + es.gap_distance_noise(acc[9], o.gap_accel_sigma_mps2, c_nb[:, 0])
            self.cov = phi @ self.cov @ phi.T + q
            self.cov = 0.5 * (self.cov + self.cov.T)
        else:
            phi = np.eye(es.N_STATES)
        p_prior = self.cov.copy()
        self._dx_epoch = np.zeros(es.N_STATES)
        t_k = float(self.nav[16])
        tick_due = t_k >= self._t_prev_tick + o.update_interval_s - 1e-9
        # the inputs with records so far (live, an instrument may not have sent yet: the
        # compiled loop takes it as empty)
        have = self.refs.keys() & self.buf.keys()
        if tick_due:
            if static and (o.zupt or o.zaru):
                self._standstill(k)
            elif "velocity" in have:
                self._velocity_update(t_k)
            elif o.nhc:
                self._apply(*es.non_holonomic(c_nb, self.nav[4:7].copy(), o.nhc_sigma_mps),
                            "nhc")
            if static:
                self._end_static_from = t_k if self._end_static_from is None else \
                    self._end_static_from
            else:
                self._end_static_from = None
        if "heading" in have:
            self._compass_updates(t_k)
        if not self._prior_done and t_k >= self._t_motion:
            self._heading_prior()
        if "distance" in have:
            self._odometer_updates(t_k)
        if "fixes" in have:
            self._fix_updates(t_k)
        if "levelling" in have:
            self._inclinometer_updates(t_k, static)
        if "attitude" in have:
            self._attitude_updates(t_k)
        self._known_point_updates(t_k)
        self._record_epoch(phi, p_prior, self.cov, self._dx_epoch)

    def _moving_vrw(self, k: int) -> float:
        """The velocity random walk while moving: the data sheet's, or the vibration measured
        as the accelerometer spread over the 64 samples up to sample k when larger
        (m/s/sqrt(s))."""
        b = self.buf["imu"]
        lo = max(k - 63, 0)
        if k + 1 - lo < 8:
            return self.noise.vrw
        t = b["t_s"][lo:k + 1]
        d = np.diff(b["f"][lo:k + 1], axis=0)
        var = float(np.mean(d * d)) / 2  # white noise: var(diff) = 2 var
        dt = float(np.mean(np.diff(t)))
        return max(self.noise.vrw, math.sqrt(var * dt))

    # -- aiding --------------------------------------------------------------------------------
    def _standstill(self, k: int) -> None:
        o = self.o
        if o.zupt:
            self._apply(*es.zero_velocity(self.nav[4:7].copy(), o.zupt_sigma_mps), "zupt")
        b = self.buf["imu"]
        t = b["t_s"]
        lo = max(self._last_zaru_k, int(np.searchsorted(t, t[k] - o.update_interval_s,
                                                        side="right")))
        if o.zaru and k + 1 - lo >= 3:
            # at rest the raw rate is the bias; the mean of white rate noise over T has
            # sigma ARW / sqrt(T)
            span = max(float(t[k] - t[lo]), 1e-3)
            self._apply(*es.zero_rate(np.mean(b["w"][lo:k + 1], axis=0), self.bg,
                                      self.noise.arw / math.sqrt(span)), "zaru")
        self._last_zaru_k = k + 1
        if o.levelling_at_rest:
            f = np.mean(b["f"][max(k - 13, 0):k + 1], axis=0) - self.ba
            self._apply(*es.levelling(self._c_nb(), f, self.gravity,
                                      self.noise.vrw / math.sqrt(0.1)), "levelling")

    def _compass_updates(self, t_k: float) -> None:
        h = self.buf["heading"]
        th = h["t_s"]
        i0 = self._ptr["heading"]
        win = self.o.compass_interval_s
        start = th[i0] if i0 < len(th) else math.inf
        if t_k < start + win:
            return
        i1 = int(np.searchsorted(th, t_k, side="right"))
        if i1 <= i0:
            return
        self._ptr["heading"] = i1
        if t_k - self._last_turn_t < self.o.compass_settle_s:
            return
        start_length, start_sigma = self._start_place()
        start = self._path < start_length  # the start's place: one update there too
        length = start_length if start else self.o.compass_disturbance_length_m
        if self.o.compass_disturbance_sigma_rad > 0 and self._path - self._path_compass < length:
            return
        raw = h["heading_rad"][i0:i1]
        mag = math.atan2(np.mean(np.sin(raw)), np.mean(np.cos(raw)))
        g = self.grid_bearing(raw)
        bearing = math.atan2(np.mean(np.sin(g)), np.mean(np.cos(g)))
        # the readings' noise is white (lag-1 autocorrelation 0.04 at rest,
        # docs/estimator.md): the mean of n has sigma / sqrt(n); the iron's disturbance is the
        # same for all of them (a random constant per place: Gelb 3.8, added variance)
        place = start_sigma if start else self.o.compass_disturbance_sigma_rad
        sigma = math.hypot(self._compass_sigma(mag) / math.sqrt(len(raw)), place)
        if self._apply(*es.compass_heading(self._rpy(), bearing, mag, self._mount_yaw, sigma),
                       "compass"):
            self._path_compass = self._path

    def _start_place(self) -> tuple[float, float]:
        """(driven length, disturbance sigma) of the start's place: its own options where
        given, else the route's."""
        o = self.o
        length, sigma = o.compass_start_disturbance_length_m, o.compass_start_disturbance_sigma_rad
        return (o.compass_disturbance_length_m if length is None else length,
                o.compass_disturbance_sigma_rad if sigma is None else sigma)

    def _heading_prior(self) -> None:
        self._prior_done = True
        if self.site.start_heading_rad is None or \
                self._facts.get("initial_heading_source") == "typed-in":
            return
        self._apply(*es.heading_prior(self._rpy(), self.site.start_heading_rad,
                                      self._typed_heading_sigma()), "heading_prior")

    def _typed_heading_sigma(self) -> float:
        sigma = self.site.start_heading_sigma_rad
        if sigma is None:
            sigma = self.o.heading_sigma_rad
            log.warning("%s: the start heading comes without a sigma; taken as %.1f deg "
                        "(set [site] start_heading_sigma_deg)", self.name, sigma / DEG)
        return sigma

    def _odometer_updates(self, t_k: float) -> None:
        d = self.buf["distance"]
        td, dist = d["t_s"], d["distance_m"]
        i = self._ptr["distance"]
        while i < len(td) and td[i] <= t_k:
            self._odometer_epoch(float(td[i]), float(dist[i]), t_k,
                                 float(d["resolution_m"][i]) if "resolution_m" in d else 0.01)
            i += 1
        self._ptr["distance"] = i

    def _s_fwd_at(self, t: float, t_k: float, nominal: bool = False) -> float:
        """The signed forward distance at a time just before the current sample
        (``nominal``: as mechanised, without the distance state's corrections)."""
        fwd = float((self._c_nb().T @ self.nav[4:7])[0])
        return (self._s_nom if nominal else self._s_fwd) - fwd * (t_k - t)

    def _odometer_epoch(self, t: float, dist: float, t_k: float, res: float) -> None:
        """The odometer's distance since its first record against the INS's
        (errorstate.odometer_distance), about every ``odometer_interval_s``.
        ``_s_at["distance"]`` = (time of the last update, INS distance and reading at the
        first record)."""
        s = self._s_fwd_at(t, t_k)
        last = self._s_at.get("distance")
        if last is None:
            self._s_at["distance"] = (t, s, dist)
            return
        t0, s_ref, d_ref = last
        if t - t0 < self.o.odometer_interval_s * 0.999:
            return
        self._s_at["distance"] = (t, s_ref, d_ref)
        sigma = self.o.odometer_sigma_m if self.o.odometer_sigma_m is not None else res
        # the reading's time tag: an error dt in it is the forward speed times dt of distance
        fwd = float((self._c_nb().T @ self.nav[4:7])[0])
        sigma = math.hypot(sigma, fwd * self.o.odometer_time_sigma_s)
        self._apply(*es.odometer_distance(s - s_ref, dist - d_ref, self.k_odo, sigma),
                    "odometer")

    def _fix_updates(self, t_k: float) -> None:
        fx = self.buf["fixes"]
        tf = fx["t_s"]
        i = self._ptr["fixes"]
        while i < len(tf) and tf[i] <= t_k:
            self._fix_epoch(i, float(tf[i]), t_k)
            i += 1
        self._ptr["fixes"] = i

    def _fix_sigma_of(self, i: int) -> float:
        fx = self.buf["fixes"]
        if self.o.fix_qualities and "quality" in fx and \
                fx["quality"][i] not in self.o.fix_qualities:
            return float(self.o.other_fix_sigma_m or math.inf)
        if "sigma_m" in fx and np.isfinite(fx["sigma_m"][i]) and self.o.fix_sigma_m is None:
            return float(fx["sigma_m"][i])
        return self._fix_sigma if self._fix_sigma is not None else 0.02

    def _fix_ned(self, i: int) -> np.ndarray:
        fx = self.buf["fixes"]
        start = np.asarray(self.site.start_enu_m, float)
        enu = np.array([fx["e_m"][i], fx["n_m"][i], fx["u_m"][i]]) - start
        return NED_FROM_ENU @ enu

    def _fix_epoch(self, i: int, t: float, t_k: float) -> None:
        o = self.o
        sigma = self._fix_sigma_of(i)
        if o.fixes_use == "position":
            pos = self.nav[7:10] - self.nav[4:7] * (t_k - t)
            sn = np.array([sigma, sigma, 2 * sigma])
            self._apply(*es.position_fix(pos, self._c_nb(), self._fix_lever, self._fix_ned(i),
                                         sn), "gnss")
            if "vel_ned_mps" in self.buf["fixes"]:  # Doppler; the lever arm's w x l left out
                self._apply(*es.velocity_fix(self.nav[4:7].copy(),
                                             self.buf["fixes"]["vel_ned_mps"][i],
                                             o.fix_velocity_sigma_mps), "gnss_velocity")
            return
        # the mechanised distance: the fix distance's H is the mean velocity error (the
        # distance state's corrections are not in it: they would count twice)
        s = self._s_fwd_at(t, t_k, nominal=True)
        last = self._s_at.get("fixes")
        self._s_at["fixes"] = (t, s, i)
        if last is None:
            return
        t0, s0, i0 = last
        span = t - t0
        if span <= 0 or span > 5.0:
            return
        c = self._c_nb()
        fwd_h = np.array([c[0, 0], c[1, 0]])
        fwd_h /= max(np.linalg.norm(fwd_h), 1e-9)
        dp = (self._fix_ned(i) - self._fix_ned(int(i0)))[:2]
        # the distance between the fixes, signed along the direction of travel; the
        # difference of two fixes has variance sigma_1^2 + sigma_2^2 per axis
        sig2 = sigma ** 2 + self._fix_sigma_of(int(i0)) ** 2
        self._apply_fix_distance(c, (s - s0) / span, float(dp @ fwd_h) / span,
                                 math.sqrt(sig2) / span)

    def _apply_fix_distance(self, c, speed_ins, speed_meas, sigma) -> None:
        dz, h, r = es.odometer_speed(c, self.nav[4:7].copy(), speed_ins, speed_meas, 0.0, sigma)
        h[0, es.K_ODO] = 0.0  # the fixes have no scale error
        self._apply(dz, h, r, "fix_distance")

    def _inclinometer_updates(self, t_k: float, static: bool) -> None:
        lv = self.buf["levelling"]
        tl = lv["t_s"]
        i0 = self._ptr["levelling"]
        i1 = int(np.searchsorted(tl, t_k, side="right"))
        if i1 <= i0:
            return
        self._ptr["levelling"] = i1
        if not static:  # accelerations tilt an inclinometer's pendulum
            return
        bank = float(np.mean(lv["bank_rad"][i0:i1])) - self._lev_mount[0]
        elev = float(np.mean(lv["elevation_rad"][i0:i1])) - self._lev_mount[1]
        self._apply(*es.inclinometer(self._rpy(), bank, elev,
                                     self.o.inclinometer_sigma_rad), "inclinometer")

    def _velocity_update(self, t_k: float) -> None:
        v = self.buf["velocity"]
        i = int(np.searchsorted(v["t_s"], t_k, side="right")) - 1
        if i < self._ptr["velocity"]:
            return  # no new reading since the last tick
        self._ptr["velocity"] = i + 1
        self._apply(*es.body_velocity(self._c_nb(), self.nav[4:7].copy(), v["vel_body_mps"][i],
                                      self.k_odo, self.o.velocity_sigma_mps), "velocity")

    def _attitude_updates(self, t_k: float) -> None:
        """The AHRS's newest reading, every ``attitude_interval_s``: its errors are
        correlated (it is itself a filter), so its readings are not averaged."""
        a = self.buf["attitude"]
        i = int(np.searchsorted(a["t_s"], t_k, side="right")) - 1
        if i < self._ptr["attitude"] or t_k < self._t_attitude + self.o.attitude_interval_s:
            return
        self._ptr["attitude"], self._t_attitude = i + 1, t_k
        dz, h, r = es.attitude_fix(self._rpy(), a["rpy"][i], np.sqrt(a["var"][i]))
        use = np.isfinite(a["var"][i])  # an infinite sigma leaves that angle out
        self._apply(dz[use], h[use], r[np.ix_(use, use)], "attitude")

    def _known_point_updates(self, t_k: float) -> None:
        for kp in list(self._known):
            if kp.t_s is not None and kp.t_s <= t_k:
                self._known.remove(kp)
                pos = self.nav[7:10] - self.nav[4:7] * (t_k - kp.t_s)
                self._fix_known(kp, pos)
            elif kp.distance_m is not None and abs(self._s_fwd) >= kp.distance_m:
                self._known.remove(kp)
                self._fix_known(kp, self.nav[7:10])

    def _fix_known(self, kp: KnownPoint, pos_n: np.ndarray) -> None:
        start = np.asarray(self.site.start_enu_m, float)
        fix = NED_FROM_ENU @ (np.asarray(kp.enu_m, float) - start)
        sd = np.array([kp.sigma_m, kp.sigma_m,
                       math.inf if kp.sigma_u_m is None else kp.sigma_u_m])
        self._apply(*es.position_fix(pos_n, self._c_nb(), np.zeros(3), fix, sd), "known_point")

    def finish(self) -> None:
        """At the end of the input: the known points "at the end" (when the vehicle has
        stopped at the end of the session), applied at the last epoch; the smoother carries
        them back over the final standstill and the whole route."""
        for kp in list(self._known):
            if kp.at == "end":
                self._known.remove(kp)
                if self._end_static_from is None:
                    log.warning("%s: known point %r is 'at the end', but the vehicle does not "
                                "stand at the end; applied at the last epoch anyway",
                                self.name, kp.name)
                last = self._n - 1
                self.cov = self._store["pp"][last].copy()
                self._dx_epoch = self._store["dx"][last].copy()
                self._fix_known(kp, self.nav[7:10].copy())
                self._restore_last()
        for kp in self._known:
            log.warning("%s: known point %r was never reached (t_s/distance_m beyond the "
                        "session); not used", self.name, kp.name)

    # -- results -------------------------------------------------------------------------------
    def _restore_last(self) -> None:
        """The last stored epoch after updates applied to it afterwards (known points)."""
        s, last = self._store, self._n - 1
        s["pp"][last], s["dx"][last] = self.cov, self._dx_epoch
        s["q"][last], s["v"][last], s["p"][last] = self.nav[0:4], self.nav[4:7], self.nav[7:10]

    def arrays(self, since: int = 0, copy: bool = True) -> dict[str, np.ndarray]:
        """The stored epochs from ``since``; ``copy=False``: views of the store."""
        n = self._n
        return {k: v[since:n].copy() if copy else v[since:n] for k, v in self._store.items()}

    def facts(self) -> dict[str, Any]:
        out = dict(self._facts)
        out["aiding"] = {k: {"accepted": v.accepted, "rejected": v.rejected}
                         for k, v in self.stats.items() if v.accepted or v.rejected}
        t = self.buf["imu"]["t_s"] if "imu" in self.buf else np.zeros(0)
        gaps = np.diff(t)[np.diff(t) > self.o.imu_gap_s]
        out["imu_gaps"] = {"count": len(gaps), "coasted_s": float(np.sum(gaps))}
        out["estimated"] = {"gyro_bias_dps": (self.bg / DEG).tolist(),
                            "accel_bias_mps2": self.ba.tolist(),
                            "gyro_scale": self.sg.tolist(), "odometer_scale": self.k_odo}
        return out


def _appended(rooms: dict, key: str, old: dict[str, np.ndarray] | None,
              new: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``old`` (the buffer of ``key``) with ``new`` appended, as views of arrays with room to
    spare (doubled when full: amortised O(1) per record, where concatenating the whole buffer
    on every record cost O(history)). ``rooms``: key -> (the buffer as last returned, the
    arrays it views, a generation counted up when the buffer starts anew: its rows are
    those of before while it stays the same, :meth:`InsForward._derived`)."""
    room = rooms.get(key)
    if old is None or room is None or room[0] is not old or room[1].keys() != new.keys():
        # the first records, a buffer set from outside, or other columns: as new arrays
        # (an input's columns are those of its first records)
        if old is not None and len(old["t_s"]):
            new = {c: np.concatenate([old[c], v]) for c, v in new.items()}
        cap = {c: v.copy() for c, v in new.items()}
        n0, gen = 0, (room[2] + 1 if room is not None else 0)
    else:
        cap, n0, gen = room[1], len(old["t_s"]), room[2]
        m = n0 + len(new["t_s"])
        if m > len(cap["t_s"]):
            grown = {}
            for c, v in cap.items():
                grown[c] = np.empty((max(2 * len(v), m, 64), *v.shape[1:]))
                grown[c][:n0] = v[:n0]
            cap = grown
        for c, v in new.items():
            cap[c][n0:m] = v
    n = n0 + len(new["t_s"])
    view = {c: v[:n] for c, v in cap.items()}
    rooms[key] = (view, cap, gen)
    return view


@functools.cache
def _loop():
    """:mod:`._ins_loop` (imported on first use: it imports numba; a ``from`` import per
    live update went through importlib's Python ``_handle_fromlist``)."""
    from ns1002_plugins.filters import _ins_loop

    return _ins_loop


_COLUMNS = {
    "imu": ("t_s", "gyro_radps", "accel_mps2"),
    "heading": ("t_s", "heading_rad"),
    "distance": ("t_s", "distance_m", "resolution_m"),
    "fixes": ("t_s", "e_m", "n_m", "u_m", "quality", "sigma_m"),
    "levelling": ("t_s", "bank_rad", "elevation_rad"),
    "attitude": ("t_s", "roll_rad", "pitch_rad", "yaw_rad", "cov_att_rad2"),
    "velocity": ("t_s", "vel_body_mps"),
}


# --- tracks -------------------------------------------------------------------------------------

def make_track(t, q, v, p, cov, site, name: str, options: dict, compiled: bool = True) -> Track:
    """NED states and error covariances (n, 24, 24) -> a grid ENU :class:`Track`;
    ``compiled``: by :func:`._ins_loop.track_rows` (one call, where the numpy form below,
    its reference, makes some 20: the live form builds a track on every update)."""
    start = np.asarray(site.start_enu_m, float)
    if compiled:
        n = len(t)
        enu, vel, rpy = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        cov_p, cov_v, cov_a = np.empty((n, 3, 3)), np.empty((n, 3, 3)), np.empty((n, 3, 3))
        _loop().track_rows(q, v, p, cov, start, enu, vel, cov_p, cov_v, rpy, cov_a)
    else:
        enu = p @ NED_FROM_ENU.T + start
        vel = v @ NED_FROM_ENU.T
        t_ = NED_FROM_ENU
        cov_p = t_ @ cov[:, es.P, es.P] @ t_.T
        cov_v = t_ @ cov[:, es.V, es.V] @ t_.T
        rpy = euler_from_quat(q)
        # attitude covariance: d(rpy) = J psi
        jac = euler_jacobians(rpy)
        cov_a = jac @ cov[:, es.PSI, es.PSI] @ np.swapaxes(jac, 1, 2)
    return Track(t, enu, cov_p, vel, cov_v, rpy, cov_a, producer=name, plugin="ins",
                 options=options, crs=site.crs)


def euler_jacobians(rpy: np.ndarray) -> np.ndarray:
    """:func:`ns1002_core.nav.errorstate.euler_jacobian` of every row of rpy (n, 3):
    (n, 3, 3)."""
    p, y = rpy[:, 1], rpy[:, 2]
    cp, sp, cy, sy = np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    jac = np.zeros((len(rpy), 3, 3))  # filled in place: a third of np.stack's time per epoch
    jac[:, 0, 0], jac[:, 0, 1] = cy / cp, sy / cp
    jac[:, 1, 0], jac[:, 1, 1] = -sy, cy
    jac[:, 2, 0], jac[:, 2, 1], jac[:, 2, 2] = cy * sp / cp, sy * sp / cp, 1.0
    return jac


def smooth_compiled(arr: dict[str, np.ndarray], in_place: bool = False
                    ) -> dict[str, np.ndarray]:
    """:func:`smooth` by the compiled backward pass (:func:`._ins_loop.rts_backward`);
    ``in_place``: over arr's q, v, p and pp (no copies of the forward pass)."""
    from ns1002_plugins.filters import _ins_loop as loop

    q, v, p, cov = (arr[k] if in_place else arr[k].copy() for k in ("q", "v", "p", "pp"))
    bad = loop.rts_backward(arr["phi"], arr["pm"], cov, arr["dx"], q, v, p, len(q))
    if bad >= 0:
        raise ProcessingError(f"INS smoother: epoch {bad} (t = {arr['t'][bad]:.3f} s): the "
                              f"predicted covariance is singular; check the forward pass there")
    return {"t": arr["t"], "q": q, "v": v, "p": p, "cov": cov}


def smooth(arr: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The RTS pass (:func:`ns1002_core.nav.errorstate.rts_error_state`) applied: smoothed
    q, v, p and covariance at every epoch (numpy, the reference of :func:`smooth_compiled`)."""
    phi = np.concatenate([arr["phi"][1:], np.eye(es.N_STATES)[None]])  # phi[k]: k -> k + 1
    dx, cov = es.rts_error_state(phi, arr["pm"], arr["pp"], arr["dx"])
    q = np.stack([es.correct(qk, vk, pk, d)[0] for qk, vk, pk, d in
                  zip(arr["q"], arr["v"], arr["p"], dx, strict=True)])
    return {"t": arr["t"], "q": q, "v": arr["v"] - dx[:, es.V], "p": arr["p"] - dx[:, es.P],
            "cov": cov}


# --- the plugin ---------------------------------------------------------------------------------

class Ins(Filter):
    name = "ins"
    description = ("Error-state INS on the raw IMU: ZUPT, NHC, odometer, compass, known "
                   "points, GNSS; RTS-smoothed")
    inputs = (
        Slot("imu", ("inertial",), doc="angular rate and specific force (the mechanisation)"),
        Slot("heading", ("heading",), min=0, doc="a magnetic compass"),
        Slot("distance", ("distance",), min=0, doc="an odometer or cable counter"),
        Slot("fixes", ("grid_position", "geodetic_position"), min=0,
             doc="GNSS fixes (geodetic ones projected on the site's grid): positions, or "
             "only their distances (`fixes_use`)"),
        Slot("levelling", ("levelling",), min=0, doc="an inclinometer (bank, elevation)"),
        Slot("attitude", ("attitude",), min=0, doc="an AHRS's roll, pitch, yaw"),
        Slot("velocity", ("velocity",), min=0, doc="a body velocity (wheel odometry twist)"),
    )
    Options = InsOptions

    def live(self, ctx: Context) -> InsLive:
        return InsLive(self, ctx)

    @staticmethod
    def warm_up() -> None:
        """Import numba and compile (or load from its cache) the epoch loop now, before a
        live recording's first packet (the live navigator calls this): on the first live
        epoch it took 0.3-3.5 s mid-drive (benchmarks/bench_live.py). The live form on 10 s
        of a synthetic IMU at 134 Hz, 5 s standing then accelerating (the alignment waits
        for the standstill's end); the loop's argument types do not depend on the data."""
        from ns1002_core.interfaces import Mounting, Site, StreamInput

        n = 1340
        t = np.arange(n) / 134.0
        accel = np.tile([0.0, 0.0, -9.81], (n, 1))
        accel[n // 2:, 0] = 0.5
        recs = {"t_s": t, "t_rx_s": t, "gyro_radps": np.zeros((n, 3)), "accel_mps2": accel}
        imu = StreamInput("imu.inertial", None, recs, Mounting(), "warm-up")
        site = Site(latitude_rad=1.0, start_heading_rad=0.0, start_heading_sigma_rad=0.1)
        live = Ins().live(Context(inputs={"imu": [imu]}, site=site, name="warm-up"))
        live.update(imu.ref, recs)
        live.finish()

    def fuse(self, ctx: Context, compiled: bool = True) -> FusedResult:
        """``compiled=False``: the numpy reference loop and smoother (tests, benchmarks)."""
        fwd = InsForward(self, ctx, compiled)
        for key in _COLUMNS:
            item = ctx.one(key)
            if item is not None:
                fwd.add(key, item.records)
        fwd.advance(math.inf, final=True)
        if not fwd._aligned:
            raise ProcessingError(f"{fwd.name}: fewer than 50 IMU records; nothing to do")
        fwd.finish()
        gaps = fwd.facts()["imu_gaps"]
        if gaps["count"]:
            log.warning("%s: %d IMU gap(s) longer than %.2f s, %.1f s in all, coasted over "
                        "(the covariance grows with them)", fwd.name, gaps["count"],
                        self.options.imu_gap_s, gaps["coasted_s"])
        arr = fwd.arrays(copy=False)  # fwd ends here
        options = attrs.asdict(self.options)
        filtered = make_track(arr["t"], arr["q"], arr["v"], arr["p"], arr["pp"], fwd.site,
                              fwd.name, options, compiled=fwd.compiled)
        smoothed = None
        if self.options.smooth:
            # the filtered track holds copies, so the smoother may overwrite the pass
            s = smooth_compiled(arr, in_place=True) if fwd.compiled else smooth(arr)
            smoothed = make_track(s["t"], s["q"], s["v"], s["p"], s["cov"], fwd.site, fwd.name,
                                  options, compiled=fwd.compiled)
        return FusedResult(filtered, smoothed, aiding_extras(fwd))


def aiding_extras(fwd: InsForward) -> dict[str, tuple[np.ndarray, str]]:
    """Per aiding type: ``nis_<type>`` (the NIS of every accepted update),
    ``counts_<type>`` = [accepted, rejected, dof] and ``rejected_t_<type>`` (the session
    times of the rejections); ``facts`` as JSON bytes."""
    out: dict[str, tuple[np.ndarray, str]] = {}
    for k, st in fwd.stats.items():
        if st.accepted or st.rejected:
            out[f"nis_{k}"] = (np.asarray(st.nis, float), "")
            out[f"counts_{k}"] = (np.array([st.accepted, st.rejected, st.dof]), "")
            out[f"rejected_t_{k}"] = (np.asarray(st.t_rejected_s, float), "s")
    out["facts"] = (np.frombuffer(json.dumps(fwd.facts()).encode(), np.uint8), "json")
    return out


class InsLive:
    """The forward filter causally (:class:`ns1002_core.interfaces.LiveSource`): records in,
    filtered epochs out, through the same :class:`InsForward` as batch.

    Each input's records go into its buffer; the filter runs up to ``hold_s`` behind the
    newest IMU record (the standstill detector looks half a window ahead, and the aiding
    records, a 1 Hz GNSS fix say, arrive later than the IMU samples of their time). When
    every aiding record arrives within ``hold_s`` of the IMU samples of its time, the epochs
    equal batch's forward pass exactly (a test asserts it). Known points ``at = "end"`` are
    applied by :meth:`finish`.
    """

    def __init__(self, plugin: Ins, ctx: Context, hold_s: float = 2.0, compiled: bool = True):
        self.fwd = InsForward(plugin, ctx, compiled)
        self.hold_s = max(hold_s, self.fwd.lag_s())
        self._keys = {ref: key for key, ref in self.fwd.refs.items()}
        self._keys[self.fwd.imu_ref] = "imu"
        self._emitted = 0
        self._options = attrs.asdict(plugin.options)
        self.t_s = math.nan

    def update(self, ref: str, records) -> Track | None:
        key = self._keys.get(ref)
        if key is None or not len(records["t_s"]):
            return None
        self.fwd.add(key, records)
        if key != "imu":
            return None
        self.fwd.advance(float(self.fwd.buf["imu"]["t_s"][-1]) - self.hold_s)
        return self._emit()

    def finish(self) -> Track | None:
        """At the end of the input: the rest of the samples and the "at the end" points."""
        self.fwd.advance(math.inf, final=True)
        if self.fwd._aligned:
            self.fwd.finish()
        return self._emit()

    def _emit(self) -> Track | None:
        fwd = self.fwd
        n = fwd.dropped + fwd._n  # epochs so far
        if n <= self._emitted:
            return None
        a = fwd.arrays(self._emitted - fwd.dropped, copy=False)  # make_track copies
        self._emitted = n
        self.t_s = float(a["t"][-1])
        track = make_track(a["t"].copy(), a["q"], a["v"], a["p"], a["pp"], fwd.site,
                           fwd.name, self._options)
        # shown: the store may drop them when full (no smoother runs live), so a day's
        # recording keeps the size of its first burst of epochs, not 0.5 GB an hour
        fwd.shown = fwd._n - 1
        return track

