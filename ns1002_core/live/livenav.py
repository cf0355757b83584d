"""Live navigation: the pipeline run causally while recording.

:class:`LiveNavigator` takes each instrument's decoded records as the recorder receives them
(:class:`~ns1002_core.pipeline.LivePipeline` output) and pushes them through the *live forms*
of the spec's sources and filters (``PositionSource.live(ctx)`` / ``Filter.live(ctx)``, see
:class:`~ns1002_core.interfaces.LiveSource`), in the spec's order. Every output epoch of the
shown track (the last filter, else the first source fed by an inertial stream, else the first
source; ``[live] output`` chooses) goes to the live forms of presenters
(``Presenter.live``: the ``boundaries`` presenter's alerts) and is timed: *latency* is host
time when the position is updated minus the reception time of the chunk that completed it
(the chunk holding the packet's last byte).

Calibrations, in this order of preference, per ``[calibration.X]`` entry:

1. given to the navigator (``ns1002 live --use-calibration SESSION``: the results stored by
   ``ns1002 record --calibration``);
2. computed at start from the entry's ``session`` (as a batch run does);
3. computed from the standstill at the start of this recording: the navigator buffers
   ``[live] standstill_s`` seconds (default 60, the original's minute; or the entry's
   ``window_s`` end), calibrates, then starts the sources at the calibration's ``t1_s`` with
   the buffered records from there on.

Events (positions, alerts, latency figures) are kept in memory and written to the session
when recording ends (``/live/positions``, ``/live/alerts``, attributes of ``/live``): SWMR
forbids new datasets while the file is open for writing (after a ``kill -9`` they are lost;
``/raw`` is not, and batch runs recompute positions from it). They are facts of the
recording, what was known at the time: batch runs never remove ``/live``.

Spec table (all optional)::

    [live]
    boundaries = "parcels.geojson"      # relative to the spec
    boundaries_crs = "EPSG:4326"        # when the file is WGS84 lon/lat without a "crs"
    confirm_probability = 0.95
    output = "kalman"
    standstill_s = 60.0
"""

from __future__ import annotations

import logging
import math
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from ns1002_core.errors import Problem, ProcessingError, SpecError
from ns1002_core.interfaces import CalibrationResult, Context, StreamInput
from ns1002_core.nav.growth import unknown_motion_m2
from ns1002_core.options import build_options, option
from ns1002_core.pipeline import site_latitude
from ns1002_core.spec import Spec, assign_inputs, key_lines
from ns1002_core.streams import Records, concat, select
from ns1002_core.track import TRACK_COLUMNS, Track

log = logging.getLogger(__name__)


@attrs.frozen
class LiveSection:
    """``[live]``: read by ``ns1002 live`` (:mod:`ns1002_core.live.livenav`), checked with the
    rest of the spec (declared by ``ns1002_spec_sections`` in :mod:`ns1002_core.live.cli`)."""

    boundaries: str = option("", doc="GeoJSON file of polygons to watch (relative to the spec)")
    boundaries_crs: str = option(
        "", doc="CRS of the boundary coordinates when the file names none (default: the "
        "site's); e.g. EPSG:4326 for RFC 7946 lon/lat")
    confirm_probability: float = option(
        0.95, doc="A crossing is confirmed when the probability that it really crossed "
        "reaches this", validator=[attrs.validators.ge(0.5), attrs.validators.lt(1.0)])
    output: str = option("", doc="Source or filter whose track is shown and watched (default: "
                         "the last filter, else the IMU source)")
    standstill_s: float = option(
        60.0, unit="s", validator=attrs.validators.gt(0),
        doc="Standstill at the start used for calibrations without a session")
    history_s: float = option(
        5.0, unit="s", validator=attrs.validators.gt(0),
        doc="How far back a filter re-runs for a late observation")
    coast_accel_mps2: float = option(0.5, unit="m/s^2", validator=attrs.validators.gt(0), doc=(
        "Sigma of the unknown acceleration while an inertial stream is silent (coasting)"))


def live_options(spec: Spec, **overrides: Any) -> LiveSection:
    """The spec's ``[live]`` table (with CLI overrides), every problem reported at once."""
    values = dict(tomllib.loads(spec.text).get("live", {}) if spec.text else {})
    values.update({k: v for k, v in overrides.items() if v is not None})
    opts, problems = build_options(LiveSection, values, "live")
    if problems:
        lines = key_lines(spec.text) if spec.text else {}
        raise SpecError([Problem(str(spec.path), lines.get(p.key, lines.get("live", 1)), p.key,
                                 p.message, p.fix) for p in problems])
    return opts


def percentiles(x: np.ndarray) -> dict[str, float]:
    """p50, p99 and max of latencies (s); NaN when there are none."""
    if not len(x):
        return {"p50_s": math.nan, "p99_s": math.nan, "max_s": math.nan, "n": 0}
    p50, p99 = np.percentile(x, [50, 99])
    return {"p50_s": float(p50), "p99_s": float(p99), "max_s": float(np.max(x)), "n": len(x)}


class LiveNavigator:
    """Causal processing of a spec's sources and filters (module docstring).

    >>> nav = LiveNavigator(spec)                                   # doctest: +SKIP
    >>> nav.feed("imu", live_pipeline.feed("imu", chunk, t), t, clock)  # doctest: +SKIP
    """

    def __init__(self, spec: Spec, *, calibration: Mapping[str, CalibrationResult] | None = None,
                 options: LiveSection | None = None, site=None,
                 on_event: Callable[[Any], None] | None = None):
        self.spec = spec
        self.options = options or live_options(spec)
        self.site = site_latitude(site or spec.site)
        self.on_event = on_event
        self.calibration: dict[str, CalibrationResult] = dict(calibration or {})
        self.steps = {n: spec.sources.get(n) or spec.filters[n] for n in spec.order}
        if not self.steps:
            raise SpecError([Problem(str(spec.path), 1, "sources", "no sources to run live",
                                     "add a [sources.X] entry (e.g. dr_imu)")])
        self.output = self.options.output or self._default_output()
        if self.output not in self.steps:
            raise SpecError([Problem(str(spec.path), 1, "live.output",
                                     f"{self.output!r} is not a source or filter",
                                     f"use one of {', '.join(self.steps)}")])
        self.presenters = self._live_presenters()
        for entry in self.steps.values():  # optional: one-time costs now, not mid-drive
            warm_up = getattr(entry.cls, "warm_up", None)
            if warm_up is not None:
                warm_up()
        self._from_sessions()
        self._waiting = [n for n in spec.calibration if n not in self.calibration]
        self._buffer: dict[str, list[Records]] = {}
        self._t_first: float | None = None
        self.live: dict[str, Any] = {}
        self.started = False
        self._positions: list[tuple[np.ndarray, ...]] = []
        self._latency: list[np.ndarray] = []
        self.events: list[Any] = []
        self.distance_m = 0.0
        self.last: Track | None = None
        self.counts = dict.fromkeys(self.steps, 0)
        self.left_out: dict[str, str] = {}  # steps without a live form: why
        self._t_last: dict[str, float] = {}  # newest record time per input stream
        self._real: Track | None = None  # the shown track's last epochs (its last is used)
        self._t_coast: float | None = None  # time of the last coasted epoch (None: not)
        self.coasted = 0  # epochs coasted over inertial dropouts
        if not self._waiting:
            self._start()

    # --- set-up ---------------------------------------------------------------------------------
    def _live_presenters(self) -> dict[str, Any]:
        """The live forms of the spec's presenters that have one (``Presenter.live``), and
        ``[live] boundaries``: a shortcut for the ``boundaries`` presenter with that file."""
        from ns1002_core.registry import default_registry

        ctx = Context(site=self.site, spec_path=self.spec.path)
        out: dict[str, Any] = {}
        for name, entry in self.spec.presenters.items():
            try:
                out[name] = entry.create().live(attrs.evolve(ctx, name=name))
            except NotImplementedError:
                continue  # a batch-only presenter (most are): nothing to show live
        if self.options.boundaries:
            cls = default_registry().get("presenters", "boundaries")
            o = self.options
            out["boundaries"] = cls(cls.Options(o.boundaries, o.boundaries_crs,
                                                o.confirm_probability)).live(ctx)
        return out

    def _default_output(self) -> str:
        filters = [n for n in self.spec.order if n in self.spec.filters]
        if filters:
            return filters[-1]
        for n in self.spec.order:
            for ref in self.spec.sources[n].inputs:
                if self.spec.kinds.get(ref) == "inertial":
                    return n
        return self.spec.order[0]

    def _from_sessions(self) -> None:
        """Calibrations with their own ``session``: computed as a batch run does."""
        from ns1002_core.pipeline import calibrate

        for name, entry in self.spec.calibration.items():
            if name not in self.calibration and entry.session:
                self.calibration[name] = calibrate(self.spec, entry, {}, 0.0, self.site,
                                                   self.spec.path)
                log.info("live: calibration %s computed from %s", name, entry.session)

    def _slots(self, entry, resolve) -> dict[str, list]:
        assigned, _ = assign_inputs(entry.cls.inputs, entry.inputs, self.spec.kinds)
        return {slot: [resolve(r) for r in refs] for slot, refs in assigned.items()}

    def _stream_input(self, ref: str, records: Records | None = None) -> StreamInput:
        inst, stream = ref.split(".", 1)
        entry = self.spec.instruments[inst]
        sspec = entry.create().stream(stream)
        return StreamInput(ref, sspec, sspec.empty() if records is None else records,
                           entry.mounting_of(sspec.name), entry.plugin, dict(sspec.attrs))

    def _standstill_end(self) -> float:
        """Seconds from the first record after which the waiting calibrations can run."""
        ends = [w[1] if (w := self.spec.calibration[n].window_s) is not None
                else self.options.standstill_s for n in self._waiting]
        return max(ends, default=0.0)

    def _silent(self) -> list[str]:
        """The waiting calibrations' inputs with no record yet (an instrument not sending):
        navigation waits for them rather than calibrate without."""
        return sorted({ref for n in self._waiting for ref in self.spec.calibration[n].inputs
                       if ref not in self._buffer})

    def _received(self) -> dict[str, StreamInput]:
        """Every instrument stream with the records buffered so far (the standstill)."""
        return {ref: self._stream_input(ref, concat(self._buffer.get(ref, []),
                                                    self._stream_input(ref).spec))
                for ref, kind in self.spec.kinds.items() if kind != "track"}

    def _calibrate_standstill(self) -> float | None:
        """Calibrate from the buffered start, as a batch run would on the same records;
        returns the start time of navigation."""
        from ns1002_core.pipeline import calibrate

        t1, streams = None, self._received()
        for name in self._waiting:
            cal = calibrate(self.spec, self.spec.calibration[name], streams, self._t_first,
                            self.site, self.spec.path)
            self.calibration[name] = cal
            if "t1_s" in cal.values:
                t1 = max(t1 or -math.inf, float(cal["t1_s"]))
            log.info("live: calibration %s from the standstill at the start", name)
        self._waiting = []
        return t1

    def _start(self, received: Mapping[str, StreamInput] | None = None) -> None:
        """The live forms, their inputs holding what was ``received`` before navigation
        starts (the standstill: the records a batch source sees before its start, e.g.
        DR-IMU's compass readings for its initial heading); fed from the start on."""
        from ns1002_core.pipeline import plugin_step

        for name, entry in self.steps.items():
            def resolve(ref):
                if ref in self.steps:
                    return Track(np.empty(0), np.empty((0, 3)), np.empty((0, 3, 3)),
                                 producer=ref)
                got = (received or {}).get(ref)
                return got if got is not None else self._stream_input(ref)

            ctx = Context(inputs=self._slots(entry, resolve), site=self.site, name=name,
                          calibration={c: self.calibration[c] for c in entry.calibration})
            with plugin_step(entry.section, name):
                try:
                    self.live[name] = entry.create().live(ctx)
                except NotImplementedError as exc:
                    if name == self.output:
                        raise ProcessingError(f"{entry.section}.{name}: {exc}; it cannot be "
                                              f"the live output — set [live] output to "
                                              f"another step") from None
                    # e.g. the RTK reference: batch runs use it, the live view does without
                    self.left_out[name] = str(exc)
                    log.warning("live: %s.%s left out of the live view (%s); the recording "
                                "keeps its data for `ns1002 run`", entry.section, name, exc)
        for name in self.left_out:
            self.steps.pop(name, None)
        self.started = True

    # --- running ---------------------------------------------------------------------------------
    def feed(self, instrument: str, streams: Mapping[str, Records], t_rx_s: float,
             clock: Callable[[], float] | None = None) -> Track | None:
        """Records of one received chunk -> the new epochs of the shown track (or None).

        t_rx_s : reception time of the chunk; clock : the same clock now (for latency)."""
        out: list[Track] = []
        for stream, recs in streams.items():
            if not len(recs["t_s"]):
                continue
            ref = f"{instrument}.{stream}"
            self._t_last[ref] = _t_max(recs["t_s"])
            if not self.started:
                parts = self._buffer.setdefault(ref, [])
                parts.append(recs)
                if len(parts) >= 64:  # joined as they come, not all at the standstill's end
                    parts[:] = [concat(parts)]
                t = float(np.nanmin(recs["t_s"]))
                self._t_first = t if self._t_first is None else min(self._t_first, t)
                if float(np.nanmax(recs["t_s"])) - self._t_first >= self._standstill_end() \
                        and not self._silent():
                    out.extend(self._begin_after_standstill())
                continue
            track = self._dispatch(ref, recs)
            if track is not None:
                out.append(track)
        track = (out[0] if len(out) == 1 else concat_tracks(out)) if out else None
        track = self._after_coasting(track)
        if track is None:
            return None
        done = clock() if clock is not None else math.nan
        self._emit(track, np.full(len(track), done - t_rx_s), coasting=self._t_coast is not None)
        return track

    # --- coasting over an inertial dropout -------------------------------------------------------
    def _after_coasting(self, track: Track | None) -> Track | None:
        """The shown track's new epochs, or a coasted epoch while an inertial stream is
        silent (its cable pulled) and the others go on: the shown filter then computes
        nothing (the INS steps on IMU samples) and its last sigma would stand still while
        the vehicle moves on. Coasting keeps the position moving on the last velocity and
        grows its covariance by the velocity's and an unknown acceleration's
        (nav.growth.unknown_motion_m2, ``[live] coast_accel_mps2``), every 0.2 s of the
        other streams' time, rebased on each epoch the filter still computes. When the
        stream is back the filter's epochs are shown from the last coasted one on (the view
        never steps back in time; the INS's, held 2 s behind, after up to 2 s)."""
        if track is not None and len(track):
            self._real = track  # only its last epoch is read (_coast)
            if self._t_coast is not None:
                keep = track.t_s > self._t_coast
                if not keep.any():
                    track = None
                else:
                    track = track.select(keep)
                    self._t_coast = None
            if track is not None:
                return track
        if self._real is None or not self.started:
            return None
        inertial = [r for r, d in self.dropouts(1.0).items()
                    if self.spec.kinds.get(r) == "inertial"]
        if not inertial:  # back: the filter's epochs are shown once past the last coast
            return None
        t_now = max(self._t_last.values())
        if t_now - max(self._t_coast or -math.inf, float(self._real.t_s[-1])) < 0.2:
            return None
        if self._t_coast is None:
            log.warning("live: no data from %s: %s coasts on its last velocity from "
                        "t=%.2f s, its sigma growing", ", ".join(inertial), self.output,
                        float(self._real.t_s[-1]))
        self._t_coast = t_now
        self.coasted += 1
        return _coast(self._real, t_now, self.options.coast_accel_mps2)

    def _begin_after_standstill(self) -> list[Track]:
        self._buffer = {ref: [concat(parts)] for ref, parts in self._buffer.items()}
        t1 = self._calibrate_standstill()
        self._start(self._received())
        out = []
        buffered, self._buffer = self._buffer, {}
        for ref, parts in buffered.items():
            recs = concat(parts, self._stream_input(ref).spec)
            if t1 is not None:
                recs = select(recs, recs["t_s"] >= t1)
            if len(recs["t_s"]):
                track = self._dispatch(ref, recs)
                if track is not None:
                    out.append(track)
        return out

    def _dispatch(self, ref: str, recs: Any) -> Track | None:
        produced = [(ref, recs)]
        for name, entry in self.steps.items():
            live = self.live[name]
            for r, value in list(produced):
                if r in entry.inputs:
                    track = live.update(r, value)
                    if track is not None and len(track):
                        produced.append((name, track))
                        self.counts[name] += len(track)
        shown = [v for r, v in produced if r == self.output]
        return (shown[0] if len(shown) == 1 else concat_tracks(shown)) if shown else None

    def finish(self) -> None:
        """At the end of recording: what the sources still hold (e.g. DR-AK's last epochs)."""
        for name, live in self.live.items():
            fin = getattr(live, "finish", None)
            track = fin() if fin is not None else None
            if track is not None and len(track):
                produced = [(name, track)]
                for later, entry in self.steps.items():
                    for r, value in list(produced):
                        if r in entry.inputs and later != name:
                            t = self.live[later].update(r, value)
                            if t is not None and len(t):
                                produced.append((later, t))
                for r, v in produced:
                    if r == self.output and (v := self._after_coasting(v)) is not None:
                        self._emit(v, np.full(len(v), math.nan))

    def _emit(self, track: Track, latency_s: np.ndarray, coasting: bool = False) -> None:
        # distance travelled: speed x time where the track has a velocity (a filter's is
        # smoother than its position steps, whose noise and late-fix jumps would add up),
        # else the position steps
        prev = self.last if self.last is not None and len(self.last) else None
        if track.vel_enu_mps is not None:
            t = np.concatenate([prev.t_s[-1:] if prev is not None else track.t_s[:1],
                                track.t_s])
            self.distance_m += float(np.sum(np.hypot(*track.vel_enu_mps[:, :2].T)
                                            * np.diff(t)))
        else:
            p0 = prev.enu_m[-1:, :2] if prev is not None else track.enu_m[:1, :2]
            steps = np.diff(np.concatenate([p0, track.enu_m[:, :2]]), axis=0)
            self.distance_m += float(np.sum(np.hypot(steps[:, 0], steps[:, 1])))
        self.last = track
        self._positions.append((track.t_s, track.enu_m, track.cov_enu_m2, latency_s,
                                np.full(len(track), coasting)))
        if np.isfinite(latency_s).any():  # one per update: its epochs came with one packet
            self._latency.append(latency_s[np.isfinite(latency_s)][-1:])
        for name, presenter in self.presenters.items():
            for ev in presenter.update(track):
                self.events.append(ev)
                log.warning("%s: %s", "boundary" if name == "boundaries" else name,
                            ev.describe())
                if self.on_event is not None:
                    self.on_event(ev)

    # --- figures and storage ------------------------------------------------------------------
    def latency(self, last: int | None = None) -> dict[str, float]:
        """Percentiles of the latency of the updates (of the ``last`` ones): one figure per
        update, however many epochs it brought (each position's is in :meth:`positions`)."""
        x = np.concatenate(self._latency) if self._latency else np.empty(0)
        return percentiles(x[-last:] if last else x)

    def positions(self) -> dict[str, np.ndarray]:
        if not self._positions:
            return {"t_s": np.empty(0), "enu_m": np.empty((0, 3)),
                    "cov_enu_m2": np.empty((0, 3, 3)), "latency_s": np.empty(0),
                    "coasting": np.empty(0, bool)}
        cols = list(zip(*self._positions, strict=True))
        return {"t_s": np.concatenate(cols[0]), "enu_m": np.concatenate(cols[1]),
                "cov_enu_m2": np.concatenate(cols[2]), "latency_s": np.concatenate(cols[3]),
                "coasting": np.concatenate(cols[4])}

    def speed_mps(self) -> float:
        tr = self.last
        if tr is None or not len(tr):
            return math.nan
        if tr.vel_enu_mps is not None:
            return float(np.hypot(*tr.vel_enu_mps[-1, :2]))
        return math.nan

    def status_line(self) -> str:
        """Position, sigma, distance, speed, latency of the shown track."""
        if not self.started:
            silent = self._silent() if self._t_first is not None else []
            return (f"calibrating: standstill {self._standstill_end():.0f} s, keep still"
                    + (f"; waiting for {', '.join(silent)} (no data yet)" if silent else ""))
        tr = self.last
        if tr is None or not len(tr):
            return "navigating: waiting for the first position"
        e, n, _ = tr.enu_m[-1]
        cov = tr.cov_enu_m2[-1]
        lat = self.latency(last=2000)
        lines = [f() for p in self.presenters.values() if (f := getattr(p, "line", None))]
        return (f"{self.output} t={tr.t_s[-1]:.2f}s E={e:.2f} N={n:.2f} "
                f"sigma E/N {math.sqrt(cov[0, 0]):.2f}/{math.sqrt(cov[1, 1]):.2f} m "
                f"dist {self.distance_m:.1f} m speed {self.speed_mps():.2f} m/s "
                f"latency p50/p99 {lat['p50_s'] * 1e3:.2f}/{lat['p99_s'] * 1e3:.2f} ms"
                + "".join(f" {line}" for line in lines)
                + (" COASTING (sigma growing)" if self._t_coast is not None else "")
                + "".join(f" | NO DATA from {ref} for {d:.1f} s" for ref, d in
                          self.dropouts().items()))

    def dropouts(self, min_s: float = 1.0) -> dict[str, float]:
        """Input streams silent for ``min_s`` or more while others go on: ref -> seconds
        (shown in the status line: a position without them is dead reckoning on the rest)."""
        if not self._t_last:
            return {}
        newest = max(self._t_last.values())
        return {r: newest - t for r, t in self._t_last.items() if newest - t >= min_s}

    def store(self, path: str | Path) -> None:
        """Write ``/live/positions``, ``/live/alerts`` and the figures as ``/live`` attrs."""
        from ns1002_core.session import Session

        pos = self.positions()
        with Session.open(path, "a") as s:
            if "live" in s.h5:
                del s.h5["live"]
            gl = s.h5.create_group("live")
            gp = gl.create_group("positions")
            for key, unit in (("t_s", "s"), ("enu_m", "m"), ("cov_enu_m2", "m^2"),
                              ("latency_s", "s"), ("coasting", "")):
                gp.create_dataset(key, data=pos[key]).attrs["unit"] = unit
            gp.attrs.update({"producer": self.output, "crs": self.site.crs})
            ga = gl.create_group("alerts")
            ev = [e for e in self.events if hasattr(e, "polygon_id")]  # boundary alerts
            ga.create_dataset("kind", data=np.array([e.kind for e in ev], dtype="S"))
            ga.create_dataset("t_s", data=np.array([e.t_s for e in ev], float)
                              ).attrs["unit"] = "s"
            ga.create_dataset("en_m", data=np.array([e.en_m for e in ev], float).reshape(-1, 2)
                              ).attrs["unit"] = "m"
            ga.create_dataset("polygon_id", data=np.array([e.polygon_id for e in ev], dtype="S"))
            ga.create_dataset("polygon_name", data=np.array([e.polygon_name for e in ev],
                                                            dtype="S"))
            ga.create_dataset("probability", data=np.array([e.probability for e in ev], float))
            ga.create_dataset("sigma_m", data=np.array([e.sigma_m for e in ev], float)
                              ).attrs["unit"] = "m"
            lat = self.latency()
            gl.attrs.update({f"latency_{k}": v for k, v in lat.items()})
            gl.attrs["output"] = self.output
            gl.attrs["epochs"] = len(pos["t_s"])
            gl.attrs["distance_m"] = self.distance_m
            gl.attrs["coasted"] = self.coasted


def _t_max(t: np.ndarray) -> float:
    """np.nanmax of a non-empty t, in the time of np.max when there is no NaN (per chunk)."""
    m = float(t.max())
    return float(np.nanmax(t)) if math.isnan(m) else m


def _coast(last: Track, t_s: float, accel_sigma_mps2: float) -> Track:
    """One epoch at ``t_s`` from the last epoch of ``last``: p + v dt, with covariance
    P + P_v dt^2 + the unknown acceleration's (position and velocity uncorrelated with it:
    nav.growth.unknown_motion_m2; the cross-covariance P_pv is not in a Track and is left
    out). Without a velocity the position is held."""
    dt = t_s - float(last.t_s[-1])
    pp, _, vv = unknown_motion_m2(dt, accel_sigma_mps2)
    vel = last.vel_enu_mps[-1] if last.vel_enu_mps is not None else np.zeros(3)
    cov_v = last.cov_vel_m2ps2[-1] if last.cov_vel_m2ps2 is not None else np.zeros((3, 3))
    cov = last.cov_enu_m2[-1] + cov_v * dt * dt + np.diag([pp, pp, pp])
    return Track(np.array([t_s]), (last.enu_m[-1] + vel * dt)[None], cov[None],
                 vel_enu_mps=vel[None], cov_vel_m2ps2=(cov_v + np.diag([vv, vv, vv]))[None],
                 producer=last.producer, plugin=last.plugin, crs=last.crs)


def concat_tracks(tracks: list[Track]) -> Track:
    """Epochs of several tracks in time order (a later duplicate of a time dropped); an
    optional column where every track has it; the first track's metadata."""
    t = np.concatenate([tr.t_s for tr in tracks])
    rows = (order := np.argsort(t, kind="stable"))[np.diff(t[order], prepend=-np.inf) > 0]
    cols = {k: [getattr(tr, k) for tr in tracks] for k in TRACK_COLUMNS}
    return attrs.evolve(tracks[0], **{k: None if any(v is None for v in c) else
                                      np.concatenate(c)[rows] for k, c in cols.items()})
