"""One time base for every stream: session seconds on the host monotonic clock.

Two steps per instrument:

1. Reception time of each record, ``t_rx_s``: the chunk holding the record's last byte was
   timestamped when it arrived; bytes earlier in that chunk arrived earlier by one character
   time each (10 bits per byte for 8N1 at the port's baud rate), so
   ``t_rx = t_chunk - (chunk_end - byte_end) * bits_per_byte / baud``. Where the decoder
   gives ``byte_start``, the record is timed by its first byte: the device sent it when it
   had the value, so the record's own transmission time is taken off too.
2. If the device has its own clock (a ``t_dev_s`` column), a clock model
   ``t = a + b * t_dev`` is fitted under the *lower envelope* of the reception times: USB and
   OS latency only ever delay a reception, never advance it, so the line that bounds all
   points from below and is closest to them on average is the least-latency mapping
   (the linear-programming estimator of Moon, Skelly & Towsley, "Estimation and removal of
   clock skew from network delay measurements", IEEE INFOCOM 1999). Devices without a clock
   keep their reception times.

Across gaps (a pulled cable, a reconnect, a burst of corruption) two more steps apply, in
:func:`sync_clock`: the wraps of a counter-based device time that the gap hid are restored
from the reception times (:func:`resolve_wraps`), and the clock is fitted piecewise, cut at
every reception gap and recorder reconnect, so a device that was reset, or a wrap count
that could not be told, mistimes nothing beyond its own piece. Every gap is listed with its
length, and a fit whose drift or jitter no crystal and USB link would give is warned about.

The original's method (spec section 8: "true" IMU packets and linear interpolation) is
:func:`original_sync`, kept to compare against.
"""

from __future__ import annotations

import itertools
import logging

import attrs
import numpy as np

log = logging.getLogger(__name__)

#: a crystal oscillator is within 100 ppm; 0.1 % is a mistimed stream, not a clock
PLAUSIBLE_DRIFT = 1e-3
#: USB-serial latency is milliseconds (16 ms latency timer); 50 ms RMS is not a link
PLAUSIBLE_JITTER_S = 0.05


@attrs.frozen
class ClockFit:
    """``t_session = offset_s + (1 + drift) * t_dev_s``; ``jitter_s`` is the RMS of the
    reception latency above the envelope; ``gaps``/``reversals`` count device-clock jumps
    larger than ``gap_factor`` nominal periods and steps backwards."""

    offset_s: float
    drift: float
    jitter_s: float
    latency_p99_s: float
    n: int
    gaps: int = 0
    reversals: int = 0
    method: str = "lower-envelope"
    #: (session time at the gap's start, its length), s, from the device time (sync_clock)
    gap_list: tuple[tuple[float, float], ...] = ()
    pieces: int = 1

    def apply(self, t_dev_s: np.ndarray) -> np.ndarray:
        return self.offset_s + (1.0 + self.drift) * np.asarray(t_dev_s, dtype=float)

    def problems(self, t0_s: float = 0.0) -> list[str]:
        """What a user should hear about the fit: gaps (the first five, times from ``t0_s``)
        and steps back of the device clock; [] when there are none."""
        out = []
        if self.gaps:
            shown = ", ".join(f"{d:.2f} s at t={t - t0_s:.1f} s" for t, d in self.gap_list[:5])
            out.append(f"{self.gaps} gap{'s' * (self.gaps > 1)} in the data ({shown}"
                       f"{', ...' * (self.gaps > 5)}); the clock is fitted in {self.pieces} "
                       f"piece{'s' * (self.pieces > 1)}")
        if self.reversals:
            out.append(f"the device clock steps back {self.reversals} times; the clock is "
                       f"fitted in {self.pieces} pieces")
        return out

    def as_attrs(self) -> dict[str, float | int | np.ndarray]:
        """The fit as a stream's ``clock_*`` attributes (docs/session-format.md)."""
        return {"clock_offset_s": self.offset_s, "clock_drift": self.drift,
                "clock_jitter_s": self.jitter_s, "clock_latency_p99_s": self.latency_p99_s,
                "clock_gaps": self.gaps, "clock_reversals": self.reversals,
                "clock_pieces": self.pieces,
                "clock_gap_length_s": np.asarray([d for _, d in self.gap_list], float)}


def reception_times(byte_end: np.ndarray, chunk_t_s: np.ndarray, chunk_end: np.ndarray,
                    baudrate: float | None = None, bits_per_byte: float = 10.0) -> np.ndarray:
    """Host reception time (s) of the byte just before each ``byte_end`` offset.

    With ``baudrate``, a byte arrived at the latest one character time per later byte before
    every later chunk's stamp: ``min over chunks j >= its own of chunk_t_j - (chunk_end_j -
    byte) * bits / baud``. A host that reads two buffered packets at once stamps both with one
    time; taking only the byte's own chunk then put its bytes after those of the next chunk
    (a 6 h session had compass records 4 ms out of order), the minimum keeps byte order.
    """
    byte_end = np.asarray(byte_end, dtype=np.int64)
    if len(chunk_end) == 0:
        return np.full(byte_end.shape, np.nan)
    idx = np.searchsorted(chunk_end, byte_end, side="left")
    idx = np.minimum(idx, len(chunk_end) - 1)
    if not baudrate:
        return chunk_t_s[idx].astype(float)
    bt = bits_per_byte / baudrate
    a = np.asarray(chunk_t_s, dtype=float) - np.asarray(chunk_end, dtype=float) * bt
    latest = np.fmin.accumulate(a[::-1])[::-1]  # min over this chunk and every later one
    return latest[idx] + byte_end * bt


def first_byte_times(records, baudrate: float | None, bits_per_byte: float = 10.0
                     ) -> np.ndarray:
    """When the record's first byte left the device: ``t_rx_s`` less the character times of
    the record itself, where the decoder gives ``byte_start``; else ``t_rx_s``."""
    t = np.asarray(records["t_rx_s"], dtype=float)
    if "byte_start" not in records or not baudrate:
        return t.copy()
    return t - (records["byte_end"] - records["byte_start"]) * (bits_per_byte / baudrate)


def _lower_hull(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Indices of the lower convex hull of points sorted by x (Andrew's monotone chain)."""
    xs, ys = x.tolist(), y.tolist()  # Python floats: numpy scalars cost 5x per operation
    hull: list[int] = []
    for i, (xi, yi) in enumerate(zip(xs, ys, strict=True)):
        while len(hull) >= 2:
            o, a = hull[-2], hull[-1]
            if (xs[a] - xs[o]) * (yi - ys[o]) - (ys[a] - ys[o]) * (xi - xs[o]) <= 0:
                hull.pop()
            else:
                break
        hull.append(i)
    return np.asarray(hull)


def fit_clock(t_dev_s: np.ndarray, t_rx_s: np.ndarray, *, nominal_period_s: float | None = None,
              gap_factor: float = 1.5, stats: bool = True) -> ClockFit:
    """Fit ``t_rx >= a + b t_dev`` minimising the summed latency (see module docstring).

    stats : also the jitter and latency p99 of the fit (False: 0, for a caller that computes
    them over all its pieces, as :func:`sync_clock` does)."""
    x = np.asarray(t_dev_s, dtype=float)
    y = np.asarray(t_rx_s, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.all():
        x, y = x[ok], y[ok]
    dx = np.diff(x)
    reversals = int(np.sum(dx < 0))
    period = nominal_period_s or (float(np.median(dx[dx > 0])) if np.any(dx > 0) else 0.0)
    gaps = int(np.sum(dx > gap_factor * period)) if period > 0 else 0
    if len(x) < 2 or np.ptp(x) <= 0:
        off = float(np.min(y - x)) if len(x) else 0.0
        return ClockFit(off, 0.0, 0.0, 0.0, len(x), gaps, reversals)
    if reversals:  # device times come in order but for a clock step: sort only then
        order = np.argsort(x, kind="stable")
        xs, ys = x[order], y[order]
    else:
        xs, ys = x, y
    # For long recordings search the hull over the least-latency point of each block (clocks
    # run at nearly 1:1, so y - x ranks latency); the final shift below keeps every point
    # above the line.
    block = max(1, len(xs) // 20000)
    if block > 1:
        m = len(xs) // block * block
        k = np.argmin((ys[:m] - xs[:m]).reshape(-1, block), axis=1)
        idx = np.arange(0, m, block) + k
        xs_h, ys_h = np.append(xs[idx], xs[m:]), np.append(ys[idx], ys[m:])
    else:
        xs_h, ys_h = xs, ys
    hull = _lower_hull(xs_h, ys_h)
    xm = float(np.mean(x))
    # the optimum line is the hull edge spanning the mean abscissa
    j = int(np.clip(np.searchsorted(xs_h[hull], xm) - 1, 0, len(hull) - 2))
    i0, i1 = hull[j], hull[j + 1]
    b = (ys_h[i1] - ys_h[i0]) / (xs_h[i1] - xs_h[i0])
    a = ys_h[i0] - b * xs_h[i0]
    lat = y - (a + b * x)
    a += min(0.0, float(lat.min()))  # points dropped by the subsampling must stay above
    if not stats:
        return ClockFit(float(a), float(b - 1.0), 0.0, 0.0, len(x), gaps, reversals)
    lat = y - (a + b * x)
    return ClockFit(float(a), float(b - 1.0), float(np.sqrt(np.mean(lat**2))),
                    float(np.quantile(lat, 0.99)), len(x), gaps, reversals)


def resolve_wraps(t_dev_s: np.ndarray, t_rx_s: np.ndarray, wrap_s: float,
                  window: int = 64) -> np.ndarray:
    """The device time with the whole wraps restored that a gap hid from the decoder.

    t_dev_s, t_rx_s : ndarray, shape (n,) -- device time unwrapped on the assumption of less
        than one wrap between records, and the reception times (finite, in record order)
    wrap_s : the device time's period (a 16-bit timer: 65536 ticks)
    Returns t_dev_s plus k * wrap_s, k >= 0 whole wraps per step.

    Latency only delays a reception, so over a run of records ``min(t_rx - t_dev)`` is the
    clock offset plus the least latency, steady to a millisecond. Where the reception step
    exceeds the device step by more than half a wrap (a wrap may hide there), the wraps lost
    are that offset's jump across the step, in whole wraps, rounded *down*:
    k = floor((min after - min before + tol) / wrap_s), over up to ``window`` records each
    side bounded by the neighbouring candidate steps. Rounded down because latency only
    delays: records that all arrive late after the step (a loaded host reading a burst)
    raise the minimum after it by up to a wrap less ``tol`` without adding one, where
    rounding to the nearest added a wrap at half of it (26 ms at 134 Hz: seen under load).
    ``tol`` covers what can lower the minimum after the step: the least latency before it
    and the drift over the step (1e-4 of a crystal, taken twice).
    """
    x = np.asarray(t_dev_s, dtype=float)
    y = np.asarray(t_rx_s, dtype=float)
    if len(x) < 2 or not wrap_s or wrap_s <= 0:
        return x.copy()
    z = y - x
    cand = np.flatnonzero(np.diff(y) - np.diff(x) > 0.5 * wrap_s)  # step cand -> cand + 1
    if not len(cand):
        return x.copy()
    bounds = np.concatenate([[0], cand + 1, [len(x)]])  # segments between candidate steps
    step = np.zeros(len(x))  # wraps restored at each step, summed once below (not per step:
    for j, c in enumerate(cand):  # a day with thousands of latency spikes made that O(n^2))
        a, b = max(bounds[j], c + 1 - window), c + 1           # the records before the step
        d, e = c + 1, min(bounds[j + 2], c + 1 + window)       # and after it
        tol = 0.1 * wrap_s + 2e-4 * (y[c + 1] - y[c])
        step[c + 1] = max(np.floor((z[d:e].min() - z[a:b].min() + tol) / wrap_s), 0.0)
    return x + np.cumsum(step) * wrap_s


def _cuts(t_dev_s: np.ndarray, t_rx_s: np.ndarray, cut_s: float,
          reconnects_s: np.ndarray) -> np.ndarray:
    """Record indices that start a new clock piece: after a reception pause of ``cut_s``
    or more, at a device clock step (back, or a step that disagrees with the reception
    step by more than ``cut_s``: a reset, a looping replay), and the first record received
    after each recorder reconnect."""
    y = np.asarray(t_rx_s, dtype=float)
    dx, dy = np.diff(np.asarray(t_dev_s, dtype=float)), np.diff(y)
    step = (dy >= cut_s) | (dx < 0) | (np.abs(dx - dy) > cut_s)
    cuts = set((np.flatnonzero(step) + 1).tolist())
    for t in np.asarray(reconnects_s, dtype=float):
        i = int(np.searchsorted(y, t, side="left"))
        if 0 < i < len(y):
            cuts.add(i)
    return np.asarray(sorted(cuts), dtype=np.int64)


def _merge_tiny(edges: np.ndarray, min_points: int) -> np.ndarray:
    """Piece boundaries (0, cuts..., n) with every piece of fewer than ``min_points``
    records joined to the next (the last one to the one before)."""
    out = [int(edges[0])]
    for e in edges[1:-1]:
        if int(e) - out[-1] >= min_points:
            out.append(int(e))
    n = int(edges[-1])
    if len(out) > 1 and n - out[-1] < min_points:
        out.pop()
    return np.asarray([*out, n], dtype=np.int64)


def sync_clock(t_dev_s: np.ndarray, t_rx_s: np.ndarray, *, wrap_s: float | None = None,
               nominal_period_s: float | None = None, gap_factor: float = 1.5,
               cut_s: float = 1.0, min_span_s: float = 10.0, min_points: int = 20,
               reconnects_s: np.ndarray | None = None, name: str = "") -> tuple[
                   np.ndarray, np.ndarray, ClockFit]:
    """Session times of a stream with a device clock, across gaps.

    t_dev_s, t_rx_s : ndarray, shape (n,) -- device time (NaN: not sent) and the reception
        (first-byte) times, finite, in record order
    wrap_s : the device time's wrap period, if it wraps (see :func:`resolve_wraps`)
    cut_s : a reception pause at least this long starts a new clock piece (at least ten
        nominal periods, so a 1 Hz device is not cut at every record)
    min_span_s : a piece shorter than this takes the drift of the longest piece (a second
        of envelope cannot tell 100 ppm), or none when that is as short, and fits only its
        offset
    min_points : a piece of fewer records joins the next one (the last, the one before):
        the first packets after a reconnect often arrive late together, and an envelope
        over two of them is their latency, not the clock
    reconnects_s : session times of the recorder's reconnects (``/events/gaps`` ends)
    Returns ``(t_s, t_dev_s with the wraps restored, summary ClockFit)``; records without a
    device time keep their reception time.
    """
    x = np.asarray(t_dev_s, dtype=float).copy()
    y = np.asarray(t_rx_s, dtype=float)
    t_s = y.copy()
    has = np.isfinite(x) & np.isfinite(y)
    # all timed (the usual case): views, not copies (a day at 134 Hz is 93 MB a column)
    idx = slice(None) if has.all() else np.flatnonzero(has)
    xs, ys = x[idx], y[idx]
    if len(xs) < 2:
        return t_s, x, ClockFit(0.0, 0.0, 0.0, 0.0, len(xs), method="reception")
    if wrap_s:
        xs = resolve_wraps(xs, ys, wrap_s)
        x[idx] = xs
    dx = np.diff(xs)
    period = nominal_period_s or (float(np.median(dx[dx > 0])) if np.any(dx > 0) else 0.0)
    cuts = _cuts(xs, ys, max(cut_s, 10 * period),
                 np.empty(0) if reconnects_s is None else reconnects_s)
    edges = _merge_tiny(np.concatenate([[0], cuts, [len(xs)]]), min_points)
    pieces = list(itertools.pairwise(edges))
    fits = [fit_clock(xs[a:b], ys[a:b], nominal_period_s=period or None, gap_factor=gap_factor,
                      stats=False) for a, b in pieces]
    spans = [float(np.ptp(xs[a:b])) if b > a else 0.0 for a, b in pieces]
    best = fits[int(np.argmax(spans))]
    # a piece too short to tell its own drift takes the longest piece's, if that one is
    # long enough, else none: a crystal's 1e-4 over a short piece is below the latency,
    # while an envelope over two seconds of a loaded host can be off by 1e-3
    fallback = best.drift if max(spans) >= min_span_s else 0.0
    t_fit = np.empty(len(xs))
    for (a, b), f, span in zip(pieces, fits, spans, strict=True):
        drift, off = f.drift, f.offset_s
        if span < min_span_s:
            drift = fallback
            off = float(np.min(ys[a:b] - (1.0 + drift) * xs[a:b]))
        t_fit[a:b] = off + (1.0 + drift) * xs[a:b]
    lat = ys - t_fit
    t_s[idx] = t_fit
    big = np.flatnonzero(dx > gap_factor * period) if period > 0 else np.empty(0, int)
    gap_list = tuple((float(t_fit[i]), float(t_fit[i + 1] - t_fit[i])) for i in big)
    fit = ClockFit(best.offset_s, best.drift, float(np.sqrt(np.mean(lat**2))),
                   float(np.quantile(lat, 0.99)), len(xs), len(big), int(np.sum(dx < 0)),
                   "lower-envelope" if len(fits) == 1 else "lower-envelope, piecewise",
                   gap_list, len(fits))
    who = name or "clock"
    steps = int(np.sum((dx < 0) | (np.abs(dx - np.diff(ys)) > max(cut_s, 10 * period))))
    if steps:
        log.warning("%s: the device clock steps %d time%s (back, or against the reception "
                    "times); each part is timed on its own", who, steps, "s" * (steps > 1))
    if abs(fit.drift) > PLAUSIBLE_DRIFT or fit.jitter_s > PLAUSIBLE_JITTER_S:
        log.warning("%s: implausible clock fit (drift %+.0f ppm, jitter %.3f s; a crystal is "
                    "within 100 ppm and USB latency milliseconds): check the reception times "
                    "and the device's timer settings", who, fit.drift * 1e6, fit.jitter_s)
    return t_s, x, fit


def original_sync(t_obs_rx_s: np.ndarray, t_true_rx_s: np.ndarray,
                  t_true_dev_s: np.ndarray) -> np.ndarray:
    """The original mapping (spec section 8): each observation's PC time is mapped to IMU time
    by linear interpolation between the two nearest "true" IMU packets,
    t_IMU(obs) = t_IMU(1) + (t_PC(obs) - t_PC(1)) / (t_PC(2) - t_PC(1)) * (t_IMU(2) - t_IMU(1))."""
    return np.interp(t_obs_rx_s, t_true_rx_s, t_true_dev_s)
