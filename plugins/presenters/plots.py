"""Figures of a session: the four kinds the original drew (spec section 8, "Presentation").

- ``route``: every track in grid coordinates, the reference route (``/truth`` or the RTK
  fixes), the filtered route with its 3-sigma ellipses at intervals; equal axes, north up.
  When some track wanders far off (DR-IMU drifts hundreds of metres), ``route_zoom`` repeats
  the figure framed on the reference and the fused tracks.
- ``deviation``: horizontal distance from the reference over time.
- ``sigma``: the reported standard deviation (east and north) over time.
- calibration, when the calibration results hold the curves: ``bias_vs_length`` (bias
  estimate against the length of the static recording), ``allan`` (Allan deviation with the
  fitted noise lines), ``growth`` (the interval method's sigma(t) polynomial),
  ``compass_deviation`` (the (heading, deviation) pairs with the fitted Fourier series).

Figures are :class:`matplotlib.figure.Figure` objects drawn with the Agg canvas; pyplot and
its global state are not used, so a presenter never changes the caller's backend.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import attrs
import numpy as np

from ns1002_core.interfaces import CalibrationResult, Context, Presenter, Slot
from ns1002_core.options import option
from ns1002_core.track import Track
from ns1002_plugins.presenters._common import (
    RESULTS_SLOT,
    TRUTH,
    ellipse_axes,
    horizontal_error_m,
    is_fused,
    out_dir,
    reference,
    select_tracks,
)

log = logging.getLogger(__name__)

RAD2DEG = 180.0 / math.pi
RADPS_TO_DEGPH = RAD2DEG * 3600.0  # Allan deviation of gyros is customarily in deg/h
#: minimum of the Allan deviation of pure bias instability B is sqrt(2 ln 2 / pi) B = 0.664 B
#: (IEEE Std 952-1997, Annex C, table C.2)
BI_FACTOR = math.sqrt(2 * math.log(2) / math.pi)
AXES = ("X", "Y", "Z")
AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")


def _figure(width_in: float = 8.0, height_in: float = 6.0):
    from matplotlib.figure import Figure  # heavy: only when plotting

    return Figure(figsize=(width_in, height_in), layout="constrained")


def _plain_ticks(ax) -> None:
    """Grid coordinates in full (no '+6.2e6' offset text a reader must add back)."""
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    for axis in (ax.xaxis, ax.yaxis):
        fmt = ScalarFormatter(useOffset=False)
        fmt.set_scientific(False)
        axis.set_major_formatter(fmt)
        axis.set_major_locator(MaxNLocator(nbins=7, steps=[1, 2, 2.5, 5, 10]))


def _label(name: str, track: Track) -> str:
    return f"{name} ({track.plugin})" if track.plugin and track.plugin not in name else name


def _ref_label(ref_name: str) -> str:
    return "truth (simulation)" if ref_name == TRUTH else f"reference: {ref_name} (RTK-GPS)"


def _colors(names) -> dict[str, str]:
    cycle = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
             "tab:pink", "tab:olive", "tab:cyan", "tab:gray"]
    return {n: cycle[i % len(cycle)] for i, n in enumerate(names)}


def _ellipse_epochs(t_s: np.ndarray, interval_s: float) -> np.ndarray:
    """Indices of the first epoch in each ``interval_s`` slot, plus the last epoch."""
    if len(t_s) == 0:
        return np.zeros(0, dtype=int)
    slot = np.floor((t_s - t_s[0]) / interval_s)
    idx = np.flatnonzero(np.concatenate([[True], np.diff(slot) > 0]))
    return idx if idx[-1] == len(t_s) - 1 else np.append(idx, len(t_s) - 1)


def _thin(n: int, max_points: int) -> np.ndarray:
    """Indices of every k-th of ``n`` epochs (and the last), at most about ``max_points``:
    a figure resolves ~1000 points across, while a 6-hour IMU track has millions."""
    step = max(1, -(-n // max_points))
    idx = np.arange(0, n, step)
    return idx if n == 0 or idx[-1] == n - 1 else np.append(idx, n - 1)


def _bounds(tracks: list[Track], pad_frac: float = 0.1, min_half_m: float = 1.0):
    """A square (xmin, xmax, ymin, ymax) around the tracks' horizontal positions, padded
    (square, so equal axes fill a square axes box)."""
    # per track, not over a concatenation: a day's tracks are millions of epochs each
    lo = np.min([t.enu_m[:, :2].min(axis=0) for t in tracks if len(t)], axis=0)
    hi = np.max([t.enu_m[:, :2].max(axis=0) for t in tracks if len(t)], axis=0)
    mid, half = 0.5 * (lo + hi), max(0.5 * float(np.max(hi - lo)) * (1 + pad_frac), min_half_m)
    return mid[0] - half, mid[0] + half, mid[1] - half, mid[1] + half


# --- route -------------------------------------------------------------------------------------

def route_figure(tracks: Mapping[str, Track], ref: tuple[str, Track] | None,
                 ellipse_names: set[str], *, n_sigma: float = 3.0,
                 ellipse_interval_s: float = 5.0, limits=None, title: str = "",
                 max_points: int = 5000):
    """The route plot: every track, the reference, n-sigma ellipses on ``ellipse_names``.

    limits : (xmin, xmax, ymin, ymax) in grid m, or None to fit everything.
    """
    from matplotlib.collections import EllipseCollection

    fig = _figure(8.0, 7.5)
    ax = fig.add_subplot()
    colors = _colors(tracks)
    crs = next(iter(tracks.values())).crs if tracks else (ref[1].crs if ref else "local")
    if ref is not None:
        name, r = ref
        k = _thin(len(r), max_points)
        ax.plot(r.enu_m[k, 0], r.enu_m[k, 1], color="black", lw=3.5, alpha=0.35,
                label=_ref_label(name), zorder=1, solid_capstyle="round")
    shown_ellipse = False
    for name, track in tracks.items():
        if ref is not None and track is ref[1]:
            continue
        c = colors[name]
        k = _thin(len(track), max_points)
        ax.plot(track.enu_m[k, 0], track.enu_m[k, 1], color=c, lw=1.4, label=_label(name, track),
                zorder=3)
        ax.plot(track.enu_m[-1, 0], track.enu_m[-1, 1], "o", color=c, ms=5, zorder=4)
        if name in ellipse_names:
            idx = _ellipse_epochs(track.t_s, ellipse_interval_s)
            major, minor, az = ellipse_axes(track.cov_enu_m2[idx, :2, :2])
            ok = np.isfinite(major) & (major > 0)
            if ok.any():
                idx, major, minor, az = idx[ok], major[ok], minor[ok], az[ok]
                # one collection for all ellipses (thousands on a long run); matplotlib's
                # angle is counter-clockwise from +E, the azimuth clockwise from +N
                ax.add_collection(EllipseCollection(
                    2 * n_sigma * major, 2 * n_sigma * minor, 90.0 - np.degrees(az),
                    units="xy", offsets=track.enu_m[idx, :2], offset_transform=ax.transData,
                    facecolors="none", edgecolors=c, linewidths=0.8, alpha=0.8, zorder=2))
                ax.plot(track.enu_m[idx, 0], track.enu_m[idx, 1], "+", color=c, ms=6,
                        zorder=4)
                shown_ellipse = True
    starts = [t.enu_m[0, :2] for t in ([ref[1]] if ref else []) + list(tracks.values()) if len(t)]
    if starts:
        ax.plot(*starts[0], "k^", ms=8, label="start", zorder=5)
    if shown_ellipse:
        from matplotlib.lines import Line2D

        ax.add_artist(ax.legend(handles=[Line2D([], [], color="gray", lw=0.8, marker="+",
                                                label=f"{n_sigma:g}-sigma ellipse every "
                                                      f"{ellipse_interval_s:g} s")],
                                loc="lower right", fontsize=8))
    if limits is None:
        ax.set_aspect("equal", adjustable="datalim")
    else:  # fixed limits: the axes box takes the shape instead
        ax.set_xlim(limits[0], limits[1])
        ax.set_ylim(limits[2], limits[3])
        ax.set_aspect("equal", adjustable="box")
    _plain_ticks(ax)
    ax.grid(True, alpha=0.4)
    grid = ("local grid (offsets from the start point)" if crs == "local" else crs)
    ax.set_xlabel(f"grid easting E [m], {grid}")
    ax.set_ylabel("grid northing N [m]")
    ax.set_title(title or "Route: tracks and reference (north up, end points as dots)")
    ax.annotate("", xy=(0.05, 0.95), xytext=(0.05, 0.86), xycoords="axes fraction",
                arrowprops={"arrowstyle": "-|>", "color": "black"})
    ax.text(0.05, 0.965, "N", transform=ax.transAxes, ha="center", va="bottom",
            fontsize=11, fontweight="bold")
    fig.legend(loc="outside lower center", ncols=3, fontsize=8)
    return fig


def deviation_figure(tracks: Mapping[str, Track], ref: tuple[str, Track], *,
                     threshold_m: float = 0.5, scale: str = "log", max_points: int = 5000):
    """Horizontal distance of every track from the reference, over session time."""
    fig = _figure(9.0, 5.0)
    ax = fig.add_subplot()
    colors = _colors(tracks)
    for name, track in tracks.items():
        if track is ref[1]:
            continue
        t_s, err_m = horizontal_error_m(track, ref[1])
        if len(t_s):
            k = _thin(len(t_s), max_points)
            ax.plot(t_s[k], err_m[k], color=colors[name], lw=1.2, label=_label(name, track))
    ax.axhline(threshold_m, color="black", ls="--", lw=1, label=f"goal {threshold_m:g} m")
    if scale == "log":
        ax.set_yscale("log")
        # errors start at 0; below 1 mm (under any instrument's resolution) is not worth
        # decades of empty axis
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, 1e-3), max(hi, 10 * threshold_m))
    ax.grid(True, which="both", alpha=0.3)
    ax.set_xlabel("session time [s]")
    ax.set_ylabel("horizontal deviation [m]")
    ax.set_title(f"Horizontal deviation of each track from the {_ref_label(ref[0])}")
    fig.legend(loc="outside right upper", fontsize=8)
    return fig


def sigma_figure(tracks: Mapping[str, Track], max_points: int = 5000):
    """Reported standard deviation of east and north over session time."""
    fig = _figure(9.0, 6.5)
    ax_e, ax_n = fig.subplots(2, 1, sharex=True)
    colors = _colors(tracks)
    any_line = False
    floor = math.inf  # the smallest positive sigma after each track's first epoch
    for name, track in tracks.items():
        var = np.diagonal(track.cov_enu_m2, axis1=1, axis2=2)[:, :2]  # a view, no copy
        if not np.any(var > 0):
            continue  # an exact track (truth) has nothing to show
        floor = min(floor, float(np.min(var[1:], where=var[1:] > 0, initial=math.inf)))
        k = _thin(len(track), max_points)
        for ax, axis in ((ax_e, 0), (ax_n, 1)):
            ax.plot(track.t_s[k], np.sqrt(var[k, axis]), color=colors[name], lw=1.2,
                    label=_label(name, track))
        any_line = True
    for ax, comp in ((ax_e, "east"), (ax_n, "north")):
        if any_line:
            ax.set_yscale("log")
            if math.isfinite(floor):
                # a track starts from an exactly known point (sigma 0): the floor is the
                # smallest sigma reported after that, not decades of empty axis
                ax.set_ylim(bottom=0.5 * math.sqrt(floor))
        ax.grid(True, which="both", alpha=0.3)
        ax.set_ylabel(f"σ {comp} [m]")
    ax_n.set_xlabel("session time [s]")
    ax_e.set_title("Standard deviation of the position, as each track reports it")
    if any_line:
        fig.legend(*ax_e.get_legend_handles_labels(), loc="outside right upper", fontsize=8)
    return fig


# --- calibration -------------------------------------------------------------------------------

def _unit_kind(key: str, unit: str) -> str:
    """"gyro", "accel" or "" from a value's name and unit."""
    u = unit.replace(" ", "")
    if "gyro" in key or u in ("rad/s", "rad s-1"):
        return "gyro"
    if "accel" in key or u in ("m/s^2", "m/s2", "m s-2"):
        return "accel"
    return ""


def _display(kind: str, ys: Mapping[str, tuple[np.ndarray, str]], kinds: Mapping[str, str],
             gyro: tuple[float, str]) -> tuple[float, str]:
    """(scale, unit) a panel of ``kind`` is drawn in: gyros in degrees, accelerometers in
    m/s², anything else as stored."""
    if kind == "gyro":
        return gyro
    if kind == "accel":
        return 1.0, "m/s²"
    return 1.0, next((u for k, (_, u) in ys.items() if kinds[k] == kind), "")


def _curves(cal: CalibrationResult, axis_pattern: str, value_pattern: str
            ) -> tuple[np.ndarray, str, dict[str, tuple[np.ndarray, str]]] | None:
    """A 1-D abscissa whose name matches ``axis_pattern`` and the arrays of the same length
    whose names match ``value_pattern``: ``(x, x_key, {key: (values (m,) or (m, k), unit)})``."""
    for key, (value, _unit) in cal.values.items():
        x = np.asarray(value)
        if not re.search(axis_pattern, key) or x.ndim != 1 or x.size < 2 or x.dtype.kind != "f":
            continue
        ys = {k: (np.asarray(v), u) for k, (v, u) in cal.values.items()
              if k != key and re.search(value_pattern, k) and np.ndim(v) >= 1
              and np.shape(v)[0] == x.size}
        if ys:
            return x, key, ys
    return None


def bias_length_figure(cal_name: str, cal: CalibrationResult):
    """Bias estimate against the length of the static recording used, as the difference
    from the value used (the whole recording), so all axes share one scale and the
    convergence shows; None without the curve."""
    found = _curves(cal, r"length", r"bias_vs_length")
    if found is None:
        return None
    length_s, _, ys = found
    kinds = {k: _unit_kind(k, u) for k, (_, u) in ys.items()}
    panels = [k for k in ("gyro", "accel") if k in kinds.values()] or [""]
    fig = _figure(8.5, 3.4 * len(panels) + 0.6)
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    finals = {"gyro": ("gyro_bias_radps", "sigma_gyro_bias_radps"),
              "accel": ("accel_bias_mps2", "sigma_accel_bias_mps2")}
    for ax, kind in zip(axes, panels, strict=True):
        scale, unit = _display(kind, ys, kinds, gyro=(RAD2DEG, "deg/s"))
        final_key, sigma_key = finals.get(kind, ("", ""))
        # the y range covers the estimates from 1/100 of the recording on: the first
        # fractions of a second scatter by orders of magnitude more
        shown = length_s >= length_s[-1] / 100
        top = 0.0
        for key, (y, _u) in ys.items():
            if kinds[key] != kind:
                continue
            y = np.atleast_2d(y.T).T  # (m, k)
            final = (np.ravel(cal[final_key]) if final_key in cal.values
                     and np.size(cal[final_key]) == y.shape[1] else y[-1])
            top = max(top, float(np.max(np.abs(y[shown] - final))) * scale)
            for j in range(y.shape[1]):
                axis = AXES[j] if y.shape[1] == 3 else str(j)
                ax.plot(length_s, (y[:, j] - final[j]) * scale, "-", marker=".",
                        color=AXIS_COLORS[j % 3],
                        label=f"{axis} axis (value used {final[j] * scale:+.4g} {unit})")
        if sigma_key in cal.values:
            # white noise: the mean of the first L of T seconds minus the mean of all T has
            # variance sigma_T^2 (T / L - 1), sigma_T the standard deviation of the whole mean
            # (the two means share the first L seconds)
            sig_t = float(np.sqrt(np.mean(np.square(cal[sigma_key]))))
            band = sig_t * np.sqrt(np.maximum(length_s[-1] / length_s - 1, 0.0)) * scale
            ax.fill_between(length_s, -band, band, color="gray", alpha=0.25, lw=0,
                            label="±1σ expected from white noise")
            top = max(top, float(np.max(band[shown])))
        if top > 0:
            ax.set_ylim(-1.2 * top, 1.2 * top)
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_ylabel(f"{kind or 'bias'} bias − value used [{unit}]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    if length_s[-1] / max(length_s[0], 1e-9) > 30:
        axes[-1].set_xscale("log")
    axes[-1].set_xlabel("length of the static recording used [s]")
    axes[0].set_title(f"{cal_name}: bias estimate vs recording length")
    return fig


def allan_figure(cal_name: str, cal: CalibrationResult):
    """Allan deviation per axis with the fitted noise lines (None if no curve is stored)."""
    found = _curves(cal, r"tau", r"adev|allan")
    if found is None:
        return None
    tau_s, _, ys = found
    kinds = {k: _unit_kind(k, u) for k, (_, u) in ys.items()}
    panels = [k for k in ("gyro", "accel") if k in kinds.values()] or [""]
    fig = _figure(6.0 * len(panels), 5.0)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    v = {k: float(np.ravel(val)[0]) for k, (val, _) in cal.values.items()
         if np.size(val) >= 1 and np.asarray(val).dtype.kind == "f"}
    for ax, kind in zip(axes, panels, strict=True):
        scale, unit = _display(kind, ys, kinds, gyro=(RADPS_TO_DEGPH, "deg/h"))
        for key, (y, _u) in ys.items():
            if kinds[key] != kind:
                continue
            y = np.atleast_2d(y.T).T
            for j in range(y.shape[1]):
                ax.loglog(tau_s, y[:, j] * scale, marker=".", ms=3, color=AXIS_COLORS[j % 3],
                          label=f"{AXES[j] if y.shape[1] == 3 else j}")
        # white noise gives sigma(tau) = N / sqrt(tau) (IEEE Std 952-1997, Annex C)
        rw, bi = (("arw_rad_per_sqrt_s", "bias_instability_radps") if kind == "gyro" else
                  ("vrw_mps_per_sqrt_s", "accel_bias_instability_mps2"))
        if rw in v and v[rw] > 0:
            ax.loglog(tau_s, v[rw] / np.sqrt(tau_s) * scale, "k--", lw=1,
                      label=f"{'ARW' if kind == 'gyro' else 'VRW'} slope −1/2: "
                            f"{v[rw] * (RAD2DEG * 60 if kind == 'gyro' else 60):.3g} "
                            f"{'deg/√h' if kind == 'gyro' else 'm/s/√h'}")
        if bi in v and v[bi] > 0:
            ax.axhline(BI_FACTOR * v[bi] * scale, color="gray", ls=":", lw=1.2,
                       label=f"bias instability {v[bi] * scale:.3g} {unit} (floor 0.664 B)")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlabel("averaging time τ [s]")
        ax.set_ylabel(f"Allan deviation [{unit}]")
        ax.set_title(f"{kind or 'sensor'}: overlapping Allan deviation")
        ax.legend(fontsize=8)
    fig.suptitle(f"{cal_name}: IMU noise parameters from a static recording")
    return fig


def _poly_variance(coeffs: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """variance(t) from the stored coefficients, lowest degree first (numpy.polynomial
    convention, as imu_growth stores them)."""
    return np.polynomial.polynomial.polyval(t_s, coeffs)


def growth_figure(cal_name: str, cal: CalibrationResult):
    """The interval method's error growth sigma(t) for E and N (None without poly_*): the
    fitted polynomial and, when stored, the measured spread per interval length with its
    own standard deviation sigma / sqrt(2 (m - 1)) (spec 7.2)."""
    if "poly_e_m2" not in cal.values or "poly_n_m2" not in cal.values:
        return None
    until = float(np.ravel(cal.values.get("valid_until_s", (270.0, "s"))[0])[0])
    # from 1 s, the shortest interval of the original (spec 7.2): sigma(0) = 0 on a log axis
    t_s = np.linspace(min(1.0, until), until, 400)
    fig = _figure(8.5, 5.0)
    ax = fig.add_subplot()
    for comp, c in (("e", "tab:blue"), ("n", "tab:orange")):
        var = _poly_variance(np.ravel(cal[f"poly_{comp}_m2"]), t_s)
        ax.plot(t_s, np.sqrt(np.maximum(var, 0.0)), color=c,
                label=f"σ{comp.upper()}(t): polynomial fit of the variance")
        if "interval_s" in cal.values and f"var_{comp}_m2" in cal.values:
            sigma = np.sqrt(np.ravel(cal[f"var_{comp}_m2"]))
            err = cal.values.get(f"sigma_sigma_{comp}_m")
            ax.errorbar(np.ravel(cal["interval_s"]), sigma,
                        yerr=None if err is None else np.ravel(err[0]), fmt="o", ms=4,
                        mfc="none", color=c, capsize=2,
                        label=f"σ{comp.upper()} measured over intervals (± its σ)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_xlabel("time since the dead-reckoning start [s]")
    ax.set_ylabel("standard deviation of the position [m]")
    ax.set_title(f"{cal_name}: DR-IMU error growth from a static recording (interval method)")
    ax.legend(fontsize=8)
    return fig


def fourier_deviation(coeffs_rad: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
    """A + B sin h + C cos h + D sin 2h + E cos 2h (+ higher orders in pairs), spec 7.3."""
    return _fourier_design(heading_rad, np.size(coeffs_rad)) @ np.ravel(coeffs_rad)


def _fourier_design(heading_rad: np.ndarray, n_coeffs: int) -> np.ndarray:
    """Rows [1, sin h, cos h, sin 2h, cos 2h, ...] (n, n_coeffs) of the series of spec 7.3."""
    cols = [np.ones_like(heading_rad, dtype=float)]
    for k in range(1, (n_coeffs - 1) // 2 + 1):
        cols += [np.sin(k * heading_rad), np.cos(k * heading_rad)]
    return np.column_stack(cols)


def compass_figure(cal_name: str, cal: CalibrationResult, max_points: int = 5000):
    """Compass deviation: observed pairs and the fitted series with its 1-sigma band, and
    the noise per direction (spec table 6.1) when stored (None without coeffs_rad)."""
    if "coeffs_rad" not in cal.values:
        return None
    coeffs = np.ravel(cal["coeffs_rad"])
    h = np.linspace(0.0, 2 * np.pi, 721)
    sectors = "sector_centre_rad" in cal.values and np.size(cal["sector_centre_rad"]) > 0
    fig = _figure(8.5, 7.5 if sectors else 5.0)
    ax, ax_s = fig.subplots(2, 1, sharex=True, height_ratios=[2, 1]) if sectors else \
        (fig.add_subplot(), None)
    design = _fourier_design(h, coeffs.size)
    dev = design @ coeffs
    ax.plot(np.degrees(h), np.degrees(dev), "k-",
            label=f"fitted Fourier series, order {(coeffs.size - 1) // 2}")
    if "cov_coeffs_rad2" in cal.values:
        # var(dev(h)) = j(h)^T C j(h), j the design row (linear error propagation)
        cov = np.asarray(cal["cov_coeffs_rad2"], float)
        sd = np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", design, cov, design), 0.0))
        ax.fill_between(np.degrees(h), np.degrees(dev - sd), np.degrees(dev + sd),
                        color="gray", alpha=0.3, lw=0, label="±1σ of the fitted series")
    found = _curves(cal, r"heading", r"deviation")
    if found is not None:
        x, _, ys = found
        k = _thin(x.size, max_points)
        for y, _u in ys.values():
            ax.plot(np.degrees(np.mod(x[k], 2 * np.pi)), np.degrees(np.ravel(y)[k]), "o", ms=3,
                    mfc="none", alpha=0.7, label=f"measured pairs ({x.size})")
            lo, hi = np.degrees(np.nanmin(y)), np.degrees(np.nanmax(y))
            pad = max(1.0, 0.3 * (hi - lo))
            if np.degrees(dev.min()) < lo - 3 * pad or np.degrees(dev.max()) > hi + 3 * pad:
                # pairs at a few headings only: the series is free elsewhere; keep the
                # data readable and say why the curve leaves the plot
                ax.set_ylim(lo - 3 * pad, hi + 3 * pad)
                ax.text(0.5, 0.02, "the series is not determined away from the measured "
                        "headings: it leaves the plot", transform=ax.transAxes,
                        ha="center", va="bottom", fontsize=8, color="tab:red")
    for key, what in (("sigma_heading_rad", "heading noise σ used"),
                      ("declination_rad", "declination (added, not drawn)"),
                      ("convergence_rad", "meridian convergence (subtracted, not drawn)")):
        if key in cal.values:
            ax.plot([], [], " ", label=f"{what}: {np.degrees(float(np.max(cal[key]))):.3f} deg")
    ax.set_xlim(0, 360)
    ax.set_xticks(np.arange(0, 361, 45))
    ax.grid(True, alpha=0.3)
    ax.set_ylabel("deviation to add [deg]")
    ax.set_title(f"{cal_name}: compass deviation, fitted series and measured pairs")
    ax.legend(fontsize=8)
    if ax_s is not None:
        ax_s.plot(np.degrees(np.mod(np.ravel(cal["sector_centre_rad"]), 2 * np.pi)),
                  np.degrees(np.ravel(cal["sigma_by_direction_rad"])), "s", color="tab:purple",
                  label="σ of the residuals per heading sector")
        ax_s.set_ylim(bottom=0)
        ax_s.grid(True, alpha=0.3)
        ax_s.set_ylabel("heading noise σ [deg]")
        ax_s.legend(fontsize=8)
    (ax_s or ax).set_xlabel("compass (magnetic) heading [deg]")
    return fig


def _zoom_frame(tracks: Mapping[str, Track], ref: tuple[str, Track] | None, fused: set[str],
                ellipse: set[str], o) -> tuple[set[str], tuple] | None:
    """The tracks that stay near the core route (reference and fused tracks) and square
    limits around them, or None when nothing (track or ellipse) reaches more than
    ``o.zoom_factor`` times the core's extent, so the full route figure is readable."""
    core = ([ref[1]] if ref is not None else []) + [tracks[n] for n in fused]
    if not core or not tracks:
        return None
    base = _bounds(core)
    size = base[1] - base[0]
    keep = {n for n, t in tracks.items()
            if n in fused or _bounds([*core, t])[1] - _bounds([*core, t])[0]
            <= o.zoom_factor * size}
    largest = 0.0
    for n in ellipse:
        t = tracks[n]
        major, _, _ = ellipse_axes(t.cov_enu_m2[_ellipse_epochs(t.t_s, o.ellipse_interval_s),
                                                :2, :2])
        largest = max(largest, float(np.nanmax(major, initial=0.0)) * o.n_sigma)
    if len(keep) == len(tracks) and 2 * largest <= o.zoom_factor * size:
        return None
    return keep, _bounds([*core, *(tracks[n] for n in keep)])


CALIBRATION_FIGURES = {"bias_vs_length": bias_length_figure, "allan": allan_figure,
                       "growth": growth_figure, "compass_deviation": compass_figure}


class Plots(Presenter):
    """Route, deviation, sigma and calibration figures as PNG and/or SVG."""

    name = "plots"
    description = ("Figures: route with reference and 3-sigma ellipses, deviation and sigma "
                   "over time, calibration curves (PNG, SVG)")
    inputs: ClassVar[tuple[Slot, ...]] = (RESULTS_SLOT,)

    @attrs.frozen
    class Options:
        formats: tuple[str, ...] = option(("png", "svg"), doc="File formats to write",
                                          validator=attrs.validators.deep_iterable(
                                              attrs.validators.in_(["png", "svg", "pdf"])))
        ellipse_interval_s: float = option(5.0, unit="s", doc="Draw an error ellipse on the "
                                           "fused tracks every so many seconds",
                                           validator=attrs.validators.gt(0))
        n_sigma: float = option(3.0, doc="Scale of the error ellipses (3: 3-sigma)",
                                validator=attrs.validators.gt(0))
        threshold_m: float = option(0.5, unit="m", doc="Goal line in the deviation plot "
                                    "(the original's 0.5 m, spec section 10)",
                                    validator=attrs.validators.gt(0))
        deviation_scale: str = option("log", doc="'log' or 'linear' deviation axis",
                                      validator=attrs.validators.in_(["log", "linear"]))
        zoom_factor: float = option(1.5, doc="Also draw route_zoom, framed on the reference "
                                    "and the fused tracks, when another track or an ellipse "
                                    "reaches more than this many times their extent",
                                    validator=attrs.validators.gt(1))
        dpi: int = option(150, doc="PNG resolution, dots per inch",
                          validator=attrs.validators.ge(50))
        max_points: int = option(5000, doc="Draw each line through at most about this many "
                                 "epochs (every k-th; keeps SVG files small)",
                                 validator=attrs.validators.ge(100))

    def present(self, ctx: Context) -> list[Path]:
        folder = out_dir(ctx)
        tracks = select_tracks(ctx)
        ref = reference(ctx, tracks)
        figures: dict[str, Any] = {}
        o = self.options
        if tracks or ref is not None:
            fused = {n for n in tracks if is_fused(n, ctx)}
            # the reference's own ellipses (RTK: 7 mm) say nothing: they mark the others
            ellipse = fused or {n for n, t in tracks.items()
                                if t.plugin != "gps_reference" and (ref is None or t is not ref[1])}
            figures["route"] = route_figure(tracks, ref, ellipse, n_sigma=o.n_sigma,
                                            ellipse_interval_s=o.ellipse_interval_s,
                                            max_points=o.max_points)
            zoom = _zoom_frame(tracks, ref, fused, ellipse, o)
            if zoom is not None:
                keep, limits = zoom
                figures["route_zoom"] = route_figure(
                    tracks, ref, ellipse & keep, n_sigma=o.n_sigma,
                    ellipse_interval_s=o.ellipse_interval_s, limits=limits,
                    max_points=o.max_points,
                    title="Route, framed on the reference and the fused tracks")
            if ref is not None and any(t is not ref[1] for t in tracks.values()):
                figures["deviation"] = deviation_figure(tracks, ref, threshold_m=o.threshold_m,
                                                        scale=o.deviation_scale,
                                                        max_points=o.max_points)
            if tracks:
                figures["sigma"] = sigma_figure(tracks, o.max_points)
        for cal_name, cal in ctx.calibration.items():
            for kind, make in CALIBRATION_FIGURES.items():
                fig = make(cal_name, cal)
                if fig is not None:
                    figures[f"{kind}_{cal_name}" if kind != cal_name else kind] = fig
        files = []
        for stem, fig in figures.items():
            for ext in self.options.formats:
                path = folder / f"{stem}.{ext}"
                fig.savefig(path, dpi=self.options.dpi)
                files.append(path)
        log.info("wrote %d figures to %s", len(figures), folder)
        return files
