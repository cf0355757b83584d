"""What every presenter needs: which tracks to show, the reference route, errors against it.

Pure functions on :class:`~ns1002_core.track.Track` (columnar numpy); the only I/O is
:func:`read_truth`, which opens the session's ``/truth`` group (simulated sessions) with h5py.
Presenters may read ``/truth``; processing plugins never do.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ns1002_core.errors import UsageError
from ns1002_core.interfaces import Context, Slot
from ns1002_core.nav import metrics
from ns1002_core.track import Track

log = logging.getLogger(__name__)

#: the slot every presenter declares: tracks named in the spec; none given = everything
RESULTS_SLOT = Slot("results", ("track",), min=0, max=None,
                    doc="Tracks to present; when none are given, every track and fused result")

TRUTH = "truth"


def select_tracks(ctx: Context) -> dict[str, Track]:
    """Tracks to present, by display name, in a stable order.

    With ``ctx.inputs["results"]`` given, those tracks (named after the entry in ``ctx.tracks``
    or ``ctx.fused`` they are, else after their producer); otherwise every track in
    ``ctx.tracks`` and every fused result as ``<filter>.filtered`` / ``<filter>.smoothed``.
    A track object reachable under two names is listed once.
    """
    known: dict[int, str] = {}
    everything: dict[str, Track] = {}
    for name, track in ctx.tracks.items():
        known.setdefault(id(track), name)
        everything.setdefault(name, track)
    for name, fused in ctx.fused.items():
        for part in ("filtered", "smoothed"):
            track = getattr(fused, part)
            if track is not None and id(track) not in known:
                known[id(track)] = f"{name}.{part}"
                everything[f"{name}.{part}"] = track
    chosen = ctx.inputs.get("results") or ()
    if not chosen:
        return everything
    out: dict[str, Track] = {}
    for i, track in enumerate(chosen):
        if not isinstance(track, Track):
            raise TypeError(f"presenter input #{i} is a {type(track).__name__}, not a Track; "
                            f"give presenters the names of sources or filters")
        name = known.get(id(track)) or track.producer or f"result{i}"
        while name in out:  # two unnamed tracks from one producer
            name += "'"
        out[name] = track
    return out


def is_fused(name: str, ctx: Context) -> bool:
    """True when the display name comes from a filter (its filtered or smoothed track)."""
    head, _, part = name.rpartition(".")
    return part in ("filtered", "smoothed") and head in ctx.fused


#: the most epochs of /truth a presenter holds (5.8 h at 200 Hz)
MAX_TRUTH_EPOCHS = 2**22


def _every(dataset, step: int, block: int = 2**20) -> np.ndarray:
    """Rows 0, step, 2 step, ... and the last row of an HDF5 dataset, read a block at a time
    (h5py's own strided read of a day's truth held 2 GB at once)."""
    n = len(dataset)
    # copies: a view would keep its whole block, so the day's truth, until the concatenation
    parts = [dataset[a:min(a + block, n)][(-a) % step::step].copy() for a in range(0, n, block)]
    if (n - 1) % step:
        parts.append(dataset[n - 1:n])  # the route's end
    return np.concatenate(parts)


def read_truth(session_path: Path | None, crs: str | None = None) -> Track | None:
    """The simulated ground truth ``/truth`` (datasets ``t_s`` (n,), ``enu_m`` (n, 3) in the
    grid named by its ``crs`` attribute) as a Track with zero covariance, or None when absent.

    crs : the grid of the tracks it is compared with. When that is ``"local"`` (offsets from
        the start point) and the truth is in a real grid, the truth is shifted by its
        ``start_enu_m`` attribute into offsets too, as ``ns1002_core.sim.evaluate`` does.
    """
    if session_path is None or not Path(session_path).exists():
        return None
    import h5py  # heavy: only when a presenter runs

    with h5py.File(session_path, "r") as f:
        g = f.get("truth")
        if g is None or "t_s" not in g or "enu_m" not in g:
            return None
        # a day at 200 Hz is 17 M epochs (0.55 GB): a longer truth is read every k-th epoch,
        # so at most MAX_TRUTH_EPOCHS; linear interpolation between samples dt apart is then
        # off by at most a dt^2 / 8 (0.2 mm at 1 m/s^2 and dt = 25 ms)
        step = max(1, -(-len(g["t_s"]) // MAX_TRUTH_EPOCHS))
        if step > 1:
            log.info("%s: /truth read every %d-th of its %d epochs", session_path, step,
                     len(g["t_s"]))
        t_s, enu_m = (np.asarray(g[k][()] if step == 1 else _every(g[k], step), dtype=float)
                      for k in ("t_s", "enu_m"))
        session = f["session"].attrs if "session" in f else {}
        truth_crs = str(g.attrs.get("crs", session.get("crs", "local")))
        start = np.asarray(g.attrs.get("start_enu_m", session.get("start_enu_m", np.zeros(3))),
                           dtype=float)
    if enu_m.ndim != 2 or enu_m.shape != (len(t_s), 3) or len(t_s) < 2:
        log.warning("%s: /truth has t_s %s and enu_m %s, expected (n,) and (n, 3); ignoring it",
                    session_path, t_s.shape, enu_m.shape)
        return None
    if crs == "local" and truth_crs != "local":
        enu_m, truth_crs = enu_m - start, "local"
    keep = np.concatenate([[True], np.diff(t_s) > 0])  # Track wants strictly increasing time
    if not keep.all():  # (a 6 h truth is 4.3 M epochs: no copy when nothing is dropped)
        t_s, enu_m = t_s[keep], enu_m[keep]
    # exact: zero covariance, one read-only block for every epoch (not 72 bytes each)
    zero = np.broadcast_to(np.zeros((3, 3)), (len(t_s), 3, 3))
    return Track(t_s, enu_m, zero, producer=TRUTH, plugin=TRUTH, crs=truth_crs)


def motion_start_s(session_path: Path | None) -> float | None:
    """When the simulated vehicle starts moving (``/truth`` attribute ``t_motion_start_s``),
    so times can count from the start of the route rather than the calibration minute."""
    if session_path is None or not Path(session_path).exists():
        return None
    import h5py  # heavy: only when a presenter runs

    with h5py.File(session_path, "r") as f:
        value = f["truth"].attrs.get("t_motion_start_s") if "truth" in f else None
    return None if value is None else float(value)


def reference(ctx: Context, tracks: Mapping[str, Track]) -> tuple[str, Track] | None:
    """The route errors are measured against: ``/truth`` when the session has it, else the
    RTK fixes (a ``gps_reference`` track, as the original did), else None."""
    crs = next(iter(tracks.values())).crs if tracks else ctx.site.crs
    truth = read_truth(ctx.session_path, crs)
    if truth is not None:
        return TRUTH, truth
    pool = {**ctx.tracks, **tracks}
    for name, track in pool.items():
        if track.plugin == "gps_reference" or name == "gps_reference":
            return name, track
    return None


def horizontal_error_m(track: Track, ref: Track) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal distance from the reference at the track's epochs.

    The reference is interpolated linearly to the track times (truth at >= 100 Hz and RTK at
    10 Hz both sample the route far finer than its curvature); epochs outside the
    reference's time span are left out. Returns ``(t_s (m,), error_m (m,))``.
    """
    inside, e_m = metrics.horizontal_error_m(track.t_s, track.enu_m, ref.t_s, ref.enu_m)
    return track.t_s[inside], np.hypot(e_m[:, 0], e_m[:, 1])


def path_length_m(track: Track, start: int = 0, stop: int | None = None,
                  block: int = 2**20) -> float:
    """Horizontal length of the polyline through the track's positions ``start`` to
    ``stop - 1`` (m), ``block`` segments at a time (a day's truth has 17 M epochs)."""
    stop = len(track) if stop is None else stop
    total = 0.0
    for a in range(start, stop - 1, block):
        d = np.diff(track.enu_m[a:min(a + block + 1, stop), :2], axis=0)
        total += float(np.hypot(d[:, 0], d[:, 1]).sum())
    return total


def ellipse_axes(cov_en_m2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """1-sigma error ellipse of horizontal covariances.

    cov_en_m2 : ndarray, shape (n, 2, 2)
    Returns ``(semi_major_m, semi_minor_m, azimuth_rad)``, each (n,); the azimuth of the major
    axis is clockwise from grid north. The axes are the square roots of the eigenvalues of
    the 2x2 covariance (Mikhail & Ackermann, Observations and Least Squares, sec. 4.12).
    """
    see, snn, sen = cov_en_m2[:, 0, 0], cov_en_m2[:, 1, 1], cov_en_m2[:, 0, 1]
    mean = 0.5 * (see + snn)
    half = np.sqrt((0.5 * (see - snn)) ** 2 + sen ** 2)
    major = np.sqrt(np.maximum(mean + half, 0.0))
    minor = np.sqrt(np.maximum(mean - half, 0.0))
    # major-axis direction angle from east is 0.5 atan2(2 sen, see - snn); azimuth from north
    azimuth = np.mod(0.5 * np.pi - 0.5 * np.arctan2(2 * sen, see - snn), np.pi)
    return major, minor, azimuth


def file_stem(name: str) -> str:
    """A file-name-safe form of a track name (``kalman.filtered`` stays readable)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "track"


def out_dir(ctx: Context) -> Path:
    """The presenter's output folder, created; an error saying how to fix a missing one."""
    if ctx.out_dir is None:
        raise UsageError(f"presenter {ctx.name or '(unnamed)'} has no output folder; run with "
                         f"an out_dir (CLI: --out DIR)")
    path = Path(ctx.out_dir)
    path.mkdir(parents=True, exist_ok=True)
    return path
