"""Compass calibration: deviation as a Fourier series, declination, meridian convergence, noise.

The heading-correction chain of the original (spec section 5, 3)::

    grid bearing = magnetic heading + declination + deviation(magnetic heading) - convergence

Deviation is periodic in heading, so it is modelled by the classical low-order Fourier series
(spec 7.3 **Improve**; Bowditch, *American Practical Navigator*, ch. 6, "deviation table")::

    deviation(h) = A + B sin h + C cos h + D sin 2h + E cos 2h        (order 2; order 1: A, B, C)

fitted by least squares to (compass heading, reference bearing) pairs, with the covariance of
the coefficients from the fit's residuals (Ghilani, *Adjustment Computations*, ch. 11:
``Cov = s0^2 (X^T X)^-1``, ``s0^2 = r^T r / (m - p)``).

The pairs come from an option table (the original's 36 headings measured by total station), or
from a heading stream plus a reference: a heading-kind stream (true or grid bearing), a
grid-position stream or a :class:`~ns1002_core.track.Track` (bearing of travel between
positions).

**Jointly with the gyro** (an ``inertial`` input from the calibration drive): the gyro gives
the heading *changes* between the calibration headings far better than the bearing of a short
step between two fixes (1.1 deg for 0.5 m at 7 mm per axis), so each step's compass mean is
fitted against the gyro heading, and the fixes only fix the gyro heading's frame: its
offset, scale factor and a bias drift (piecewise linear in time, knots every
``drift_knot_s``). Per step j (compass mean m_j, gyro heading G_j, fix bearing b_j)::

    compass: x(m_j) c - p0 - k G_j - d(t_j) = G_j + p0' - (m_j + decl - conv)
    fixes:   p0 + k G_j + d(t_j)           = b_j - G_j - p0'

(p0' a first guess of the offset; c the series, p0, k, d the frame), weighted least squares
with the two groups' variances estimated from their residuals (variance component estimation,
Koch, *Parameter Estimation and Hypothesis Testing in Linear Models*, 2nd ed., 3.6). The
coefficients' covariance is the c block of the inverted normal matrix; the heading sigma of the
calibration at heading h is ``sqrt(x(h) Cov_c x(h)^T)`` (``sigma_deviation_by_heading_rad`` on
a 1-deg grid, :func:`deviation_sigma_rad`).

Noise per direction follows the original's table 6.1: the spread of the corrected compass per
heading sector; the filter uses the maximum, as the original did (option: the mean).

Declination is an option or, with ``declination_source = "wmm"``, the World Magnetic Model
through the optional package ``pygeomag`` (the ``geo`` extra: ``pip install 'ns1002[geo]'``);
meridian convergence comes from pyproj (a dependency) for the site's CRS.
"""

from __future__ import annotations

import itertools
import logging
import math
from typing import Literal

import attrs
import numpy as np

from ns1002_core.errors import ProcessingError
from ns1002_core.interfaces import Calibration, CalibrationResult, Context, Site, Slot
from ns1002_core.nav.compass import (
    design_matrix,
    deviation_rad,
    interval_circular_mean,
    wrap_pi,
)
from ns1002_core.nav.geodesy import meridian_convergence_rad
from ns1002_core.options import option
from ns1002_core.track import Track

log = logging.getLogger(__name__)

N_COEFFS = 5
WMM_EPOCHS = (2010, 2015, 2020, 2025)  # the World Magnetic Models pygeomag ships


# --- pure functions -------------------------------------------------------------------------









def fit_deviation(heading_rad: np.ndarray, deviation_obs_rad: np.ndarray, order: int = 2
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares Fourier fit of the deviation (Ghilani ch. 11).

    heading_rad : ndarray, shape (m,), magnetic (compass) heading of each pair
    deviation_obs_rad : ndarray, shape (m,), observed deviation, reference minus compass (wrapped)
    order : 1 or 2

    Returns ``(coeffs_rad (5,), cov_coeffs_rad2 (5, 5), residual_rad (m,))``; unused terms of
    an order-1 fit are zero with zero variance.
    """
    h = np.asarray(heading_rad, dtype=float)
    d = wrap_pi(np.asarray(deviation_obs_rad, dtype=float))
    if h.shape != d.shape or h.ndim != 1:
        raise ValueError(f"heading_rad and deviation_obs_rad must both have shape (m,), got "
                         f"{h.shape} and {d.shape}")
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order}")
    x = design_matrix(h, order)
    p = x.shape[1]
    if len(h) <= p:
        raise ProcessingError(f"compass deviation of order {order} needs more than {p} pairs, "
                              f"got {len(h)}; add pairs or use order = 1")
    coeffs, _, rank, _ = np.linalg.lstsq(x, d, rcond=None)
    if rank < p:
        raise ProcessingError(f"compass deviation pairs do not determine an order-{order} "
                              f"series (rank {rank} < {p}); spread the pairs around the circle")
    resid = d - x @ coeffs
    s0_2 = float(resid @ resid) / (len(h) - p)
    cov = s0_2 * np.linalg.inv(x.T @ x)
    out, out_cov = np.zeros(N_COEFFS), np.zeros((N_COEFFS, N_COEFFS))
    out[:p], out_cov[:p, :p] = coeffs, cov
    return out, out_cov, resid


def deviation_sigma_rad(heading_rad: np.ndarray | float, cov_coeffs_rad2: np.ndarray
                        ) -> np.ndarray:
    """1-sigma of the fitted deviation at each heading: sqrt(x(h) Cov x(h)^T) (Ghilani ch. 6).

    heading_rad : ndarray, shape (m,) (or a scalar); cov_coeffs_rad2 : ndarray, shape (5, 5)
    """
    x = design_matrix(np.atleast_1d(np.asarray(heading_rad, float)), 2)
    return np.sqrt(np.maximum(np.einsum("mi,ij,mj->m", x, np.asarray(cov_coeffs_rad2, float),
                                        x), 0.0))


def fit_deviation_gyro(compass_rad: np.ndarray, bearing_rad: np.ndarray, gyro_rad: np.ndarray,
                       t_s: np.ndarray, correction_rad: float, *,
                       bearing_weight: np.ndarray | None = None, order: int = 2,
                       drift_knot_s: float = 20.0, reject_sigma: float = 3.0,
                       rounds: int = 6) -> dict[str, np.ndarray]:
    """The deviation fitted jointly with the gyro heading (module docstring).

    compass_rad : ndarray, shape (m,), compass (magnetic) mean heading of each leg
    bearing_rad : ndarray, shape (m,), reference bearing of each leg (grid)
    gyro_rad : ndarray, shape (m,), gyro heading (integrated rate, arbitrary origin) per leg
    t_s : ndarray, shape (m,), time of each leg
    correction_rad : declination - convergence (grid = magnetic + dev + correction)
    bearing_weight : ndarray, shape (m,), relative weight of each bearing (1 / its variance
        up to a common factor, which is estimated); default equal

    Returns a dict: ``coeffs_rad`` (5,), ``cov_coeffs_rad2`` (5, 5), ``residual_rad`` (m,)
    (compass equations), ``kept`` (m,) bool, ``sigma_compass_rad``, ``sigma_bearing_rad``
    (the two groups' estimated sigmas; the bearings' at unit weight), ``heading_rad`` (m,)
    (each leg's fitted grid heading).
    """
    m_, b, g, t = (np.asarray(a, float) for a in (compass_rad, bearing_rad, gyro_rad, t_s))
    n = len(m_)
    p = 1 + 2 * order
    wb = np.ones(n) if bearing_weight is None else np.sqrt(np.asarray(bearing_weight, float))
    # the frame: offset guess from the fixes (a circular mean of b - G)
    p0g = math.atan2(float(np.mean(np.sin(b - g))), float(np.mean(np.cos(b - g))))
    # drift: hat functions at knots; the first is the offset itself, so it is dropped. The
    # gyro's scale error is no separate unknown: in a drive turning one way at a steady pace
    # (the 36-gon) k G grows with time like a drift, and the drift absorbs it
    span = max(float(t.max() - t.min()), 1e-9)
    knots = t.min() + np.linspace(0.0, span, max(math.ceil(span / drift_knot_s), 1) + 1)
    hats = np.stack([np.interp(t, knots, np.eye(len(knots))[i]) for i in range(1, len(knots))],
                    1)
    frame = np.column_stack([np.ones(n), hats])  # p0, d(t)
    a_c = np.hstack([design_matrix(m_, order), -frame])
    a_b = np.hstack([np.zeros((n, p)), frame])
    y_c = wrap_pi(g + p0g - (m_ + correction_rad))
    y_b = wrap_pi(b - g - p0g)
    # deviation coefficient A and the offset p0 are the same constant in the compass
    # equations: only the fixes separate them, which the stacked system does
    kc, kb = np.ones(n, bool), np.ones(n, bool)
    s_c, s_b = math.radians(0.1), math.radians(0.1)
    for _ in range(rounds):
        wc_, wb_ = 1.0 / s_c, wb / s_b
        a = np.vstack([a_c[kc] * wc_, a_b[kb] * wb_[kb, None]])
        y = np.concatenate([y_c[kc] * wc_, y_b[kb] * wb_[kb]])
        x, *_ = np.linalg.lstsq(a, y, rcond=None)
        r_c, r_b = y_c - a_c @ x, (y_b - a_b @ x) * wb  # bearing residuals at unit weight
        # variance components (Koch 3.6, the redundancy-share form): each group's weighted
        # residual square sum over its share of the redundancy
        q = np.linalg.pinv(a.T @ a)
        red_c = kc.sum() - np.trace((a_c[kc] * wc_) @ q @ (a_c[kc] * wc_).T)
        red_b = kb.sum() - np.trace((a_b[kb] * wb_[kb, None]) @ q @ (a_b[kb] * wb_[kb, None]).T)
        s_c = max(math.sqrt(float(r_c[kc] @ r_c[kc]) / max(red_c, 0.5)), 1e-6)
        s_b = max(math.sqrt(float(r_b[kb] @ r_b[kb]) / max(red_b, 0.5)), 1e-6)
        if reject_sigma > 0:
            kc = np.abs(r_c) <= reject_sigma * max(_robust_sigma(r_c[kc]), s_c / 3)
            kb = np.abs(r_b) <= reject_sigma * max(_robust_sigma(r_b[kb]), s_b / 3)
    if kc.sum() <= p:
        raise ProcessingError(f"compass deviation with the gyro: only {int(kc.sum())} legs "
                              f"kept for {p} coefficients; drive more headings")
    a = np.vstack([a_c[kc] / s_c, a_b[kb] * (wb[kb, None] / s_b)])
    cov = np.linalg.pinv(a.T @ a)
    coeffs, out_cov = np.zeros(N_COEFFS), np.zeros((N_COEFFS, N_COEFFS))
    coeffs[:p], out_cov[:p, :p] = x[:p], cov[:p, :p]
    return {"coeffs_rad": coeffs, "cov_coeffs_rad2": out_cov, "residual_rad": r_c,
            "kept": kc, "sigma_compass_rad": s_c, "sigma_bearing_rad": s_b,
            "heading_rad": np.mod(g + p0g + frame @ x[p:], 2 * np.pi)}


def _robust_sigma(r: np.ndarray) -> float:
    """1.4826 x the median absolute deviation (a normal sample's sigma, robustly)."""
    return 1.4826 * float(np.median(np.abs(r - np.median(r)))) if len(r) else 0.0


def fit_deviation_robust(heading_rad: np.ndarray, deviation_obs_rad: np.ndarray, order: int = 2,
                         reject_sigma: float = 3.0, max_rounds: int = 5
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fit_deviation` with outliers removed: pairs whose residual exceeds
    ``reject_sigma`` robust sigmas (1.4826 MAD) are dropped and the fit repeated (data
    snooping, Ghilani ch. 21). Steps just after a turn, where the compass still lags (spec 5,
    faults), are what it removes. ``reject_sigma = 0`` keeps every pair.

    Returns ``(coeffs_rad (5,), cov_coeffs_rad2 (5, 5), residual_rad (m,), kept (m,) bool)``;
    residuals are given for every pair, kept or not.
    """
    h = np.asarray(heading_rad, dtype=float)
    d = wrap_pi(np.asarray(deviation_obs_rad, dtype=float))
    kept = np.ones(len(h), dtype=bool)
    for _ in range(max_rounds):
        coeffs, cov, _ = fit_deviation(h[kept], d[kept], order)
        resid = wrap_pi(d - deviation_rad(h, coeffs))
        if reject_sigma <= 0:
            break
        r = resid[kept]
        scale = 1.4826 * np.median(np.abs(r - np.median(r)))
        now = np.abs(resid) <= reject_sigma * scale if scale > 0 else kept
        if np.array_equal(now, kept):
            break
        kept = now
    return coeffs, cov, resid, kept


def sigma_by_direction(heading_rad: np.ndarray, residual_rad: np.ndarray, n_sectors: int = 8,
                       min_count: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spread of the corrected compass per heading sector (spec table 6.1).

    heading_rad, residual_rad : ndarray, shape (m,)
    Returns ``(centre_rad (k,), sigma_rad (k,), count (k,))`` for the sectors (centred on
    0, 360/n_sectors, ...) holding at least ``min_count`` readings.
    """
    width = 2 * np.pi / n_sectors
    sector = np.floor(((np.asarray(heading_rad) + width / 2) % (2 * np.pi)) / width).astype(int)
    centres, sigmas, counts = [], [], []
    for s in range(n_sectors):
        r = residual_rad[sector == s]
        if len(r) >= max(min_count, 2):
            centres.append(s * width)
            sigmas.append(float(np.std(r, ddof=1)))
            counts.append(len(r))
    return np.array(centres), np.array(sigmas), np.array(counts, dtype=np.int64)




# --- geodesy -------------------------------------------------------------------------

def _pyproj():
    try:
        import pyproj
    except ImportError:
        raise ProcessingError("meridian convergence and the magnetic model need pyproj: "
                              "reinstall ns1002 (it depends on pyproj), or give "
                              "convergence_rad and declination_rad as options") from None
    return pyproj


def site_lonlat_deg(site: Site) -> tuple[float, float]:
    """Longitude and latitude (deg) of the site's start point, from its CRS."""
    pyproj = _pyproj()
    to_geo = pyproj.Transformer.from_crs(site.crs, "EPSG:4326", always_xy=True)
    lon, lat = to_geo.transform(site.start_enu_m[0], site.start_enu_m[1])
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise ProcessingError(f"site start point {site.start_enu_m[:2]} is outside the CRS "
                              f"{site.crs}; check [site] crs and start_e_m/start_n_m")
    return float(lon), float(lat)




def declination_wmm_rad(lon_deg: float, lat_deg: float, height_m: float, decimal_year: float
                        ) -> float:
    """Magnetic declination (east positive) from the World Magnetic Model (pygeomag)."""
    try:
        from pygeomag import GeoMag
    except ImportError:
        raise ProcessingError("declination_source = 'wmm' needs the package pygeomag "
                              "(`pip install 'ns1002[geo]'`); or give declination_rad") from None
    # the model of the epoch covering the date (pygeomag ships WMM 2010-2025); before 2010
    # the 2010 model is run backwards, which its secular variation allows for a few years
    base = max([b for b in WMM_EPOCHS if b <= decimal_year] or [WMM_EPOCHS[0]])
    outside = not base <= decimal_year < base + 5
    if outside:
        log.warning("declination: %.2f is outside WMM %d's five years; extrapolating",
                    decimal_year, base)
    result = GeoMag(base_year=base).calculate(glat=lat_deg, glon=lon_deg,
                                              alt=height_m / 1000.0, time=decimal_year,
                                              allow_date_outside_lifespan=outside)
    return math.radians(float(result.d))


def _decimal_year_now() -> float:
    import datetime as dt

    now = dt.datetime.now(dt.UTC)
    start = dt.datetime(now.year, 1, 1, tzinfo=dt.UTC)
    end = dt.datetime(now.year + 1, 1, 1, tzinfo=dt.UTC)
    return now.year + (now - start) / (end - start)


# --- the plugin -------------------------------------------------------------------------------

def _bearing_pairs(t_h: np.ndarray, h: np.ndarray, t_ref: np.ndarray, e: np.ndarray,
                   n: np.ndarray, min_step_m: float, max_spread_rad: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(compass heading, bearing of travel) over each step of at least ``min_step_m``."""
    mean, bearing, _, _ = _bearing_steps(t_h, h, t_ref, e, n, min_step_m, max_spread_rad)
    return mean, bearing


def _bearing_steps(t_h: np.ndarray, h: np.ndarray, t_ref: np.ndarray, e: np.ndarray,
                   n: np.ndarray, min_step_m: float, max_spread_rad: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_bearing_pairs` with each step's start and end time."""
    keep = [0]
    for i in range(1, len(e)):  # sequential: each step starts at the last kept position
        if math.hypot(e[i] - e[keep[-1]], n[i] - n[keep[-1]]) >= min_step_m:
            keep.append(i)
    k = np.array(keep)
    if len(k) < 2:
        return np.empty(0), np.empty(0), np.empty(0), np.empty(0)
    bearing = np.arctan2(np.diff(e[k]), np.diff(n[k])) % (2 * np.pi)
    mean, count, resultant = interval_circular_mean(t_h, h, t_ref[k])
    mean, count, resultant = mean[1:], count[1:], resultant[1:]
    # steady headings only: the compass lags in turns (spec 5, known faults)
    steady = (count > 0) & (np.sqrt(-2 * np.log(np.clip(resultant, 1e-300, 1.0)))
                            <= max_spread_rad)
    return mean[steady], bearing[steady], t_ref[k][:-1][steady], t_ref[k][1:][steady]


@attrs.frozen
class CompassDeviationOptions:
    order: int = option(2, doc="Fourier order of the deviation series (1: A, B, C; 2: + D, E)",
                        validator=attrs.validators.in_((1, 2)))
    pairs_deg: list[tuple[float, float]] = option(
        factory=list, unit="deg",
        doc="Table of (compass heading, reference bearing) pairs, deg; used instead of streams")
    reference_north: Literal["grid", "true"] = option(
        "grid", doc="North of the reference bearings: 'grid' (total station, RTK track) or 'true'",
        validator=attrs.validators.in_(("grid", "true")))  # the spec checks it; Python too
    declination_source: Literal["option", "wmm"] = option(
        "option", doc="'option': declination_rad; 'wmm': World Magnetic Model (pygeomag)")
    declination_rad: float = option(
        0.0, unit="rad", doc="Magnetic declination, east positive (1.446 deg at Aalborg)")
    decimal_year: float | None = option(None, unit="year",
                                        doc="Date for the magnetic model (default: today)")
    convergence_source: Literal["option", "pyproj"] = option(
        "pyproj", doc="'pyproj': from the site's CRS (0 for a local grid); 'option': "
        "convergence_rad")
    convergence_rad: float = option(0.0, unit="rad", doc="Meridian convergence (subtracted)")
    min_step_m: float = option(0.5, unit="m", validator=attrs.validators.gt(0),
                               doc="Shortest step of a reference track giving a bearing")
    max_spread_rad: float = option(math.radians(3.0), unit="rad",
                                   doc="Drop steps whose compass readings spread more (turns)")
    qualities: tuple[int, ...] = option(
        (3,), doc="Reference fixes kept, by their `quality` column (gps500 LLK/LLQ: 3 = RTK "
        "ambiguities fixed; a float fix 10 cm off turns a 1.5 m step's bearing by 4 deg); "
        "empty: all")
    max_gap_s: float = option(1.0, unit="s",
                              doc="Largest gap between a reference bearing and a compass reading")
    reject_sigma: float = option(
        3.0, validator=attrs.validators.ge(0),
        doc="Drop pairs whose residual exceeds this many robust sigmas (0: keep all)")
    n_sectors: int = option(8, doc="Heading sectors for the noise per direction (table 6.1)",
                            validator=attrs.validators.ge(1))
    min_per_sector: int = option(10, doc="Readings a sector needs for its spread",
                                 validator=attrs.validators.ge(2))
    sigma_statistic: Literal["max", "mean"] = option(
        "max", doc="sigma_heading_rad from the sectors: 'max' (the original) or 'mean'")
    settle_s: float = option(
        3.0, unit="s", validator=attrs.validators.ge(0),
        doc="With a gyro input: steps starting sooner after a turn are left out (5 x the "
            "compass's 0.6 s lag leaves 0.7 % of the turn)")
    drift_knot_s: float = option(
        20.0, unit="s", validator=attrs.validators.gt(0),
        doc="With a gyro input: knots of its piecewise-linear heading drift (the IMU400CC's "
            "2.25 deg/sqrt(h) random walk is 0.1 deg in 7 s; longer knots measured worse, "
            "docs/scenarios.md)")


class CompassDeviation(Calibration):
    name = "compass_deviation"
    description = ("Compass deviation (Fourier series, least squares), declination, meridian "
                   "convergence and noise per direction")
    inputs = (
        Slot("heading", ("heading",), min=0, doc="the compass to calibrate"),
        Slot("reference", ("heading", "grid_position", "track"), min=0,
             doc="reference bearings: a true/grid heading stream, or positions (bearing of "
             "travel)"),
        Slot("gyro", ("inertial",), min=0,
             doc="the IMU of the calibration drive: the deviation is then fitted jointly "
                 "with its heading changes (positions as the reference)"),
    )
    Options = CompassDeviationOptions

    def calibrate(self, ctx: Context) -> CalibrationResult:
        o = self.options
        declination, conv, facts = self._corrections(ctx.site)
        correction = declination - (conv if o.reference_north == "grid" else 0.0)
        if ctx.one("gyro") is not None:
            h, ref, joint = self._joint(ctx, correction)
            coeffs, cov, resid, kept = (joint["coeffs_rad"], joint["cov_coeffs_rad2"],
                                        joint["residual_rad"], joint["kept"])
            facts.update(method="joint with the gyro", n_legs=len(h),
                         sigma_compass_leg_rad=joint["sigma_compass_rad"])
        else:
            h, ref = self._pairs(ctx)
            coeffs, cov, resid, kept = fit_deviation_robust(h, wrap_pi(ref - h - correction),
                                                            o.order, o.reject_sigma)
            facts.update(method="pairs")
        dev_obs = ref - h - correction
        if ctx.one("gyro") is not None:
            centres, sigmas, counts = sigma_by_direction(
                joint["reading_heading_rad"], joint["reading_residual_rad"], o.n_sectors,
                o.min_per_sector)
        else:
            centres, sigmas, counts = sigma_by_direction(h[kept], resid[kept], o.n_sectors,
                                                         o.min_per_sector)
        rms = float(np.sqrt(np.mean(resid[kept] ** 2)))
        if len(sigmas):
            sigma = float(np.max(sigmas) if o.sigma_statistic == "max" else np.mean(sigmas))
        else:
            sigma = rms
            log.info("%s: no heading sector has %d readings; sigma_heading_rad is the fit's "
                     "residual RMS", ctx.name or self.name, o.min_per_sector)
        facts.update(order=o.order, n_pairs=len(h), n_rejected=int(np.sum(~kept)),
                     reference_north=o.reference_north,
                     sigma_statistic=o.sigma_statistic)
        return CalibrationResult(values={
            "coeffs_rad": (coeffs, "rad"),
            "cov_coeffs_rad2": (cov, "rad^2"),
            "declination_rad": (declination, "rad"),
            "convergence_rad": (conv, "rad"),
            "sigma_heading_rad": (sigma, "rad"),
            "residual_rms_rad": (rms, "rad"),
            "sector_centre_rad": (centres, "rad"),
            "sigma_by_direction_rad": (sigmas, "rad"),
            "sector_count": (counts, ""),
            "pair_heading_rad": (h, "rad"),
            "pair_deviation_rad": (wrap_pi(dev_obs), "rad"),
            "pair_kept": (kept, ""),
            "sigma_deviation_by_heading_rad": (
                deviation_sigma_rad(np.radians(np.arange(360.0)), cov), "rad"),
        }, attrs=facts)

    def _joint(self, ctx: Context, correction_rad: float):
        """Legs of the drive between the gyro's turns, each with its compass mean, its
        bearing from a line through its fixes and its gyro heading; and the joint fit."""
        o = self.options
        heading, reference, imu = ctx.one("heading"), ctx.one("reference"), ctx.one("gyro")
        if heading is None or reference is None or isinstance(reference, Track) or \
                "e_m" not in reference.records:
            raise ProcessingError(f"{ctx.name or self.name}: the joint fit with the gyro needs "
                                  "a compass `heading` and grid positions as the `reference`")
        t_h = np.asarray(heading.records["t_s"], float)
        h = np.asarray(heading.records["heading_rad"], float)
        ok = np.isfinite(t_h) & np.isfinite(h)
        t_h, h = t_h[ok], h[ok]
        r = reference.records
        t_r, e, n = (np.asarray(r[k], float) for k in ("t_s", "e_m", "n_m"))
        ok = np.isfinite(t_r) & np.isfinite(e) & np.isfinite(n)
        if o.qualities and "quality" in r:
            ok &= np.isin(r["quality"], o.qualities)
        t_r, e, n = t_r[ok], e[ok], n[ok]
        # gyro heading: the body-z rate (NED, z down: the heading rate on level ground; the
        # tilt of a parking lot, < 0.5 deg, changes it by < 4e-5 relative), trapezoidal rule
        t_g = np.asarray(imu.records["t_s"], float)
        w = np.asarray(imu.records["gyro_radps"], float) @ imu.mounting.body_from_sensor().T
        psi = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:, 2] + w[:-1, 2]) * np.diff(t_g))])
        # turns: the rate above 2 deg/s over 0.5 s (the drive turns at 12 deg/s; the rate's
        # noise over 0.5 s is about 0.05 deg/s); a leg is the time between two turns, from
        # settle_s after the first (the compass lags, spec 5) to 0.5 s before the next
        k = max(int(0.5 / max(float(np.median(np.diff(t_g))), 1e-6)), 1)
        turning = np.abs(np.convolve(w[:, 2], np.ones(k) / k, mode="same")) > math.radians(2.0)
        edges = np.flatnonzero(np.diff(turning.astype(np.int8)))
        bounds = np.concatenate([[0], edges + 1, [len(t_g)]])
        rows = []
        for i0, i1 in itertools.pairwise(bounds):
            if turning[i0]:
                continue
            a, b = t_g[i0] + (o.settle_s if i0 > 0 else 0.0), t_g[i1 - 1] - 0.5
            fix = (t_r >= a) & (t_r <= b)
            rd = (t_h >= a) & (t_h <= b)
            if fix.sum() < 3 or rd.sum() < 5:
                continue
            pe, pn = e[fix] - e[fix].mean(), n[fix] - n[fix].mean()
            # the line through the fixes: principal axis (total least squares), oriented
            # along the travel from the first fix to the last
            vt = np.linalg.svd(np.stack([pe, pn], 1), full_matrices=False)[2]
            d = vt[0] * np.sign(vt[0] @ [pe[-1] - pe[0], pn[-1] - pn[0]] or 1.0)
            along = np.stack([pe, pn], 1) @ d
            if np.ptp(along) < o.min_step_m:
                continue  # standing: no bearing
            spread = float(np.sqrt(-2 * np.log(np.clip(np.hypot(
                np.mean(np.cos(h[rd])), np.mean(np.sin(h[rd]))), 1e-300, 1.0))))
            if spread > o.max_spread_rad:
                continue
            g_in = (t_g >= a) & (t_g <= b)
            rows.append((math.atan2(np.mean(np.sin(h[rd])), np.mean(np.cos(h[rd]))),
                         math.atan2(d[0], d[1]), float(np.mean(psi[g_in])), 0.5 * (a + b),
                         float(along @ along),  # 1/var of a line's angle ~ sum s^2
                         h[rd]))
        if len(rows) <= 1 + 2 * o.order:
            raise ProcessingError(f"{ctx.name or self.name}: only {len(rows)} straight legs "
                                  f"with fixes and a steady compass in the drive; the joint "
                                  f"fit needs more than {1 + 2 * o.order}")
        m_, b, g, t, wsum = (np.array(c) for c in list(zip(*rows, strict=True))[:5])
        fit = fit_deviation_gyro(m_, b, g, t, correction_rad, bearing_weight=wsum / wsum.mean(),
                                 order=o.order, drift_knot_s=o.drift_knot_s,
                                 reject_sigma=o.reject_sigma)
        # every settled reading against its leg's fitted heading: the noise per direction
        # of single readings (table 6.1), as the pairs give it, not of leg means
        kept = np.flatnonzero(fit["kept"])
        h_all = np.concatenate([rows[i][5] for i in kept])
        psi_all = np.concatenate([np.full(len(rows[i][5]), fit["heading_rad"][i]) for i in kept])
        fit["reading_heading_rad"] = h_all % (2 * np.pi)
        fit["reading_residual_rad"] = wrap_pi(h_all + correction_rad + deviation_rad(
            h_all, fit["coeffs_rad"]) - psi_all)
        return m_ % (2 * np.pi), b % (2 * np.pi), fit

    def _corrections(self, site: Site) -> tuple[float, float, dict]:
        o = self.options
        facts: dict = {}
        if o.convergence_source == "pyproj" and site.crs != "local":
            conv = meridian_convergence_rad(site.crs, site.start_enu_m[0], site.start_enu_m[1])
            facts["convergence"] = f"pyproj, {site.crs}"
        elif o.convergence_source == "pyproj":
            conv, facts["convergence"] = 0.0, "local grid: north = true north"
        else:
            conv, facts["convergence"] = o.convergence_rad, "option"
        if o.declination_source == "wmm":
            if site.crs == "local":
                raise ProcessingError("declination_source = 'wmm' needs the site's location: set "
                                      "[site] crs and start_e_m/start_n_m, or give "
                                      "declination_rad")
            lon, lat = site_lonlat_deg(site)
            year = o.decimal_year if o.decimal_year is not None else _decimal_year_now()
            declination = declination_wmm_rad(lon, lat, site.height_m, year)
            facts["declination"] = f"WMM (pygeomag) at {lat:.5f} N {lon:.5f} E, {year:.2f}"
        else:
            declination, facts["declination"] = o.declination_rad, "option"
        return declination, conv, facts

    def _pairs(self, ctx: Context) -> tuple[np.ndarray, np.ndarray]:
        o = self.options
        if o.pairs_deg:
            table = np.radians(np.asarray(o.pairs_deg, dtype=float).reshape(-1, 2))
            return table[:, 0] % (2 * np.pi), table[:, 1] % (2 * np.pi)
        heading, reference = ctx.one("heading"), ctx.one("reference")
        if heading is None or reference is None:
            raise ProcessingError(f"{ctx.name or self.name}: give pairs_deg, or inputs with a "
                                  f"heading stream and a reference (heading stream, grid "
                                  f"positions or a track)")
        t_h = np.asarray(heading.records["t_s"], dtype=float)
        h = np.asarray(heading.records["heading_rad"], dtype=float)
        ok = np.isfinite(t_h) & np.isfinite(h)
        t_h, h = t_h[ok], h[ok]
        if isinstance(reference, Track):
            t_r, e, n = reference.t_s, reference.enu_m[:, 0], reference.enu_m[:, 1]
        elif "heading_rad" in reference.records:
            return self._heading_pairs(t_h, h, reference)
        else:
            t_r = np.asarray(reference.records["t_s"], dtype=float)
            e = np.asarray(reference.records["e_m"], dtype=float)
            n = np.asarray(reference.records["n_m"], dtype=float)
            ok = np.isfinite(t_r) & np.isfinite(e) & np.isfinite(n)
            if o.qualities and "quality" in reference.records:
                ok &= np.isin(reference.records["quality"], o.qualities)
            t_r, e, n = t_r[ok], e[ok], n[ok]
        return _bearing_pairs(t_h, h, t_r, e, n, o.min_step_m, o.max_spread_rad)

    def _heading_pairs(self, t_h: np.ndarray, h: np.ndarray, reference
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Each reference bearing with the compass reading nearest in time."""
        t_r = np.asarray(reference.records["t_s"], dtype=float)
        b = np.asarray(reference.records["heading_rad"], dtype=float)
        j = np.clip(np.searchsorted(t_h, t_r), 1, len(t_h) - 1)
        j = np.where(np.abs(t_h[j - 1] - t_r) <= np.abs(t_h[j] - t_r), j - 1, j)
        near = np.abs(t_h[j] - t_r) <= self.options.max_gap_s
        return h[j][near] % (2 * np.pi), b[near] % (2 * np.pi)
