"""Summary: a Markdown table (readable as plain text) of the evaluation figures per track.

Errors are horizontal distances from the reference route: ``/truth`` for simulated sessions,
else the RTK fixes (a ``gps_reference`` track), as the original evaluated its runs (spec
section 10). The figures come from :mod:`ns1002_core.nav.metrics`, the formulas
``ns1002 evaluate`` uses, so this table and that command agree (tests/presenters/test_summary.py).
Duration, distance and the final sigma are always given, with or without a reference.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import attrs
import numpy as np

from ns1002_core.interfaces import CalibrationResult, Context, Presenter, Slot
from ns1002_core.nav import metrics
from ns1002_core.options import option
from ns1002_core.track import Track
from ns1002_plugins.presenters._common import (
    RESULTS_SLOT,
    TRUTH,
    motion_start_s,
    out_dir,
    path_length_m,
    reference,
    select_tracks,
)

log = logging.getLogger(__name__)


def track_metrics(track: Track, ref: Track | None, threshold_m: float = 0.5,
                  t_start_s: float | None = None) -> dict[str, float]:
    """Evaluation figures of one track (pure; NaN where a figure does not apply).

    Keys: epochs, duration_s, distance_m (the reference's path length over the track's time
    span when there is a reference, else the track's own), end/max/rms_error_m,
    first_exceed_s (seconds after ``t_start_s``, default the track's first epoch, when the
    horizontal error first exceeds ``threshold_m``; NaN if never), end_error_pct (of
    distance_m), inside_3sigma (fraction of epochs with a non-degenerate covariance whose
    error lies inside the 3-sigma ellipse), nees (mean squared Mahalanobis distance of the
    horizontal error, 2 for a consistent estimate), final_sigma_e_m, final_sigma_n_m.
    """
    n = len(track)
    nan = math.nan
    out = {"epochs": float(n), "duration_s": float(track.t_s[-1] - track.t_s[0]) if n else nan,
           "distance_m": path_length_m(track), "end_error_m": nan, "max_error_m": nan,
           "rms_error_m": nan, "first_exceed_s": nan, "end_error_pct": nan,
           "inside_3sigma": nan, "nees": nan,
           "final_sigma_e_m": float(track.sigma_enu_m[-1, 0]) if n else nan,
           "final_sigma_n_m": float(track.sigma_enu_m[-1, 1]) if n else nan}
    if ref is None or n == 0:
        return out
    # one pass against the reference (a 6 h truth has 4.3 M epochs): the error vectors serve
    # the distances and the consistency below
    inside, e_m = metrics.horizontal_error_m(track.t_s, track.enu_m, ref.t_s, ref.enu_m)
    rows = metrics.as_rows(inside)  # views of a day's track, not copies
    t_s, err_m = track.t_s[rows], np.hypot(e_m[:, 0], e_m[:, 1])
    if len(t_s) == 0:
        return out
    # the reference's path over the span (a 6 h truth has 4.3 M epochs)
    i0, i1 = np.searchsorted(ref.t_s, t_s[0]), np.searchsorted(ref.t_s, t_s[-1], side="right")
    distance = path_length_m(ref, int(i0), int(i1))
    over = np.flatnonzero(err_m > threshold_m)
    out.update(distance_m=distance, end_error_m=float(err_m[-1]), max_error_m=float(err_m.max()),
               rms_error_m=float(np.sqrt(np.mean(err_m ** 2))),
               first_exceed_s=float(t_s[over[0]] - (track.t_s[0] if t_start_s is None
                                                    else t_start_s)) if len(over) else nan,
               end_error_pct=100.0 * float(err_m[-1]) / distance if distance > 0 else nan)
    # consistency: d^2 = e^T P^-1 e with the horizontal 2x2 block, where P is invertible;
    # det <= (1e-6 m)^4 is an exact (zero-covariance) track
    d2 = metrics.nees_2d(e_m, track.cov_enu_m2[rows], min_det_m4=1e-24)
    fraction, nees = metrics.inside_3sigma_fraction(d2), metrics.mean_nees(d2)
    if fraction is not None:
        out.update(inside_3sigma=fraction, nees=nees)
    return out


def _fmt(value: Any, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}f}"


#: (heading, metric key, digits)
COLUMNS = [("track", "", 0), ("epochs", "epochs", 0), ("duration s", "duration_s", 1),
           ("distance m", "distance_m", 2), ("end error m", "end_error_m", 3),
           ("end error %", "end_error_pct", 2), ("max error m", "max_error_m", 3),
           ("RMS error m", "rms_error_m", 3), ("> {thr} m after s", "first_exceed_s", 1),
           ("in 3σ %", "inside_3sigma", 1), ("NEES", "nees", 2),
           ("final σE m", "final_sigma_e_m", 3),
           ("final σN m", "final_sigma_n_m", 3)]


def markdown_table(rows: Mapping[str, Mapping[str, float]], threshold_m: float = 0.5) -> str:
    """A Markdown table of :func:`track_metrics` results, one row per track."""
    head = [h.format(thr=f"{threshold_m:g}") for h, _, _ in COLUMNS]
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join(["---"] + ["---:"] * (len(COLUMNS) - 1)) + "|"]
    for name, m in rows.items():
        cells = [name]
        for _, key, digits in COLUMNS[1:]:
            v = m.get(key, math.nan)
            cells.append(_fmt(100.0 * v if key == "inside_3sigma" else v, digits))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def calibration_lines(calibration: Mapping[str, CalibrationResult]) -> list[str]:
    """The scalar and per-axis calibration values, one bullet each, angles also in degrees
    (the curves are drawn by the plots presenter)."""
    lines = []
    for name, cal in calibration.items():
        for key, (value, unit) in cal.values.items():
            a = np.asarray(value)
            if a.dtype.kind not in "fiu" or a.size > 3 or a.size == 0:
                continue
            text = _vector(a, "{:.6g}") + (f" {unit}" if unit else "")
            if (unit == "rad" or unit.startswith("rad/")) and a.dtype.kind == "f":
                text += f" = {_vector(np.degrees(a), '{:.4g}')} {'deg' + unit[3:]}"
            lines.append(f"- {name}.{key} = {text}")
    return lines


def _vector(a: np.ndarray, fmt: str) -> str:
    shown = ", ".join(fmt.format(x) for x in a.ravel())
    return f"({shown})" if a.ndim else shown


class Summary(Presenter):
    """Evaluation figures per track as a Markdown table (summary.md)."""

    name = "summary"
    description = "Markdown table per track: end/max/RMS error vs the reference, sigma, distance"
    inputs: ClassVar[tuple[Slot, ...]] = (RESULTS_SLOT,)

    @attrs.frozen
    class Options:
        threshold_m: float = option(0.5, unit="m", doc="Report when the error first exceeds "
                                    "this (the original's goal, spec section 10)",
                                    validator=attrs.validators.gt(0))
        filename: str = option("summary.md", doc="Name of the file written")

    def present(self, ctx: Context) -> list[Path]:
        tracks = select_tracks(ctx)
        ref = reference(ctx, tracks)
        truth = ref is not None and ref[0] == TRUTH
        t0 = motion_start_s(ctx.session_path) if truth else None
        rows = {}
        for name, track in tracks.items():
            if ref is not None and track is ref[1]:
                continue
            m = track_metrics(track, ref[1] if ref else None, self.options.threshold_m, t0)
            rows[name] = m
        title = ctx.session_path.stem if ctx.session_path else ctx.name or "session"
        text = [f"# Summary: {title}", ""]
        text.append(f"Reference: {ref[0]} ({len(ref[1])} epochs)." if ref else
                    "Reference: none (no /truth and no gps_reference track): errors omitted.")
        text += ["", markdown_table(rows, self.options.threshold_m), "",
                 "Errors are horizontal distances (m) from the reference interpolated to the "
                 "track's epochs; distance is the reference's path length over the track's "
                 "span (the track's own without a reference); 'in 3σ' is the share of epochs "
                 "inside the 3-sigma ellipse (expected 98.9 % for a consistent estimate) and "
                 "NEES the mean squared Mahalanobis distance (expected 2); the time is "
                 + ("seconds after the vehicle starts moving." if t0 is not None else
                    "seconds after the track's first epoch.")]
        cal = calibration_lines(ctx.calibration)
        if cal:
            text += ["", "## Calibration", "", *cal]
        path = out_dir(ctx) / self.options.filename
        path.write_text("\n".join(text) + "\n", encoding="utf-8")
        log.info("summary of %d tracks:\n%s", len(rows), markdown_table(rows))
        return [path]
