"""Running a pipeline: raw bytes -> streams -> calibration -> tracks -> fused -> presenters.

:func:`run` processes a session file in batch; :class:`LivePipeline` is the streaming form
(feed bytes as they arrive, get records on the session clock out), used while recording.
Nothing here reads ``/truth``.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import sys
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from ns1002_core.errors import NS1002Error, ProcessingError, SessionError
from ns1002_core.interfaces import CalibrationResult, Context, Instrument, Site, StreamInput
from ns1002_core.nav import timebase
from ns1002_core.nav.decoding import DiskColumn, FusedSpill, Spill, decode_bytes
from ns1002_core.registry import Registry, default_registry
from ns1002_core.spec import Spec, StepEntry, assign_inputs, load_spec
from ns1002_core.streams import Records, select
from ns1002_core.track import FusedResult, Track

log = logging.getLogger(__name__)


@attrs.define
class RunResult:
    """What a run produced (also stored in its results file, ``results_path``)."""

    spec: Spec
    session_path: Path
    results_path: Path | None = None
    streams: dict[str, StreamInput] = attrs.field(factory=dict)   # "inst.stream" -> input
    counters: dict[str, dict[str, Any]] = attrs.field(factory=dict)
    clocks: dict[str, timebase.ClockFit] = attrs.field(factory=dict)
    calibration: dict[str, Any] = attrs.field(factory=dict)
    tracks: dict[str, Track] = attrs.field(factory=dict)
    fused: dict[str, FusedResult] = attrs.field(factory=dict)
    files: list[Path] = attrs.field(factory=list)
    t0_s: float = 0.0  # session time of the first received byte


# --- decoding ------------------------------------------------------------------------------

def _import_bytes(inst: Instrument, data: bytes, source: str) -> dict[str, Records]:
    """Run a file importer on bytes kept in /raw (written there by `ns1002 import`); errors
    name the user's file ``source``, not the temporary copy."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / (Path(source).name or "imported")
        path.write_bytes(data if isinstance(data, bytes) else data[()].tobytes())
        try:
            return inst.read_file(path)
        except NS1002Error as exc:
            raise type(exc)(str(exc).replace(str(path), source)) from None
        except Exception as exc:
            raise ProcessingError(f"{source}: {inst.name} cannot read it: "
                                  f"{str(exc).replace(str(path), source)}") from exc


def decode_raw(inst: Instrument, data: bytes, chunk_t_s: np.ndarray, chunk_end: np.ndarray,
               raw_attrs: Mapping[str, Any], baudrate: float | None = None, *,
               reconnects_s: np.ndarray | None = None, name: str = "", spill=None
               ) -> tuple[dict[str, Records], dict[str, Any], dict[str, timebase.ClockFit]]:
    """One ``/raw/<instrument>`` group's streams on the session clock: a file importer reads
    the imported file's bytes, a byte-stream driver decodes them (:func:`decode_bytes`, with
    the recorder's reconnect times). The group's ``clock_offset_s`` (stated at import) is
    added to every ``t_s``."""
    source = raw_attrs.get("imported_from")
    if hasattr(inst, "read_file") and source:
        streams = _import_bytes(inst, data, str(source))
        counters: dict[str, Any] = {
            "records": sum(len(r["t_s"]) for r in streams.values()),
            "per_stream": {k: len(r["t_s"]) for k, r in streams.items()}}
        clocks: dict[str, timebase.ClockFit] = {}
    else:
        streams, counters, clocks = decode_bytes(inst, data, chunk_t_s, chunk_end,
                                                 baudrate=baudrate, reconnects_s=reconnects_s,
                                                 name=name, spill=spill)
    offset = float(raw_attrs.get("clock_offset_s", 0.0))
    if offset:
        for recs in streams.values():
            recs["t_s"] = recs["t_s"] + offset
    return streams, counters, clocks


def project_geodetic(streams: Mapping[str, StreamInput], site: Site) -> None:
    """Give every geodetic_position stream grid columns ``e_m, n_m, u_m`` on the site's grid
    (ns1002_core/nav/projection.py), so it fits wherever a grid_position does. For a "local"
    site the grid is the ENU tangent plane at the session's earliest fix, placed at the start
    point; its origin is kept in the stream's attributes."""
    from ns1002_core.nav import projection

    geo = {r: s for r, s in streams.items() if s.spec.kind == "geodetic_position"}
    if not geo:
        return
    origin = None
    if site.crs == "local":
        origin = projection.earliest_fix([s.records for s in geo.values()])
        if origin is None:
            return
    for s in geo.values():
        r = s.records
        if origin is None:
            enu = projection.to_grid(r["lat_rad"], r["lon_rad"], r["h_m"], site.crs)
        else:
            enu = (projection.local_enu(r["lat_rad"], r["lon_rad"], r["h_m"], origin)
                   + np.asarray(site.start_enu_m, float))
            s.attrs.update(local_origin_lat_deg=float(np.degrees(origin[0])),
                           local_origin_lon_deg=float(np.degrees(origin[1])),
                           local_origin_h_m=float(origin[2]))
        r["e_m"], r["n_m"], r["u_m"] = enu[:, 0], enu[:, 1], enu[:, 2]
        s.attrs["crs"] = site.crs


# --- running -------------------------------------------------------------------------------

def _progress(total: int, enabled: bool | None):
    from tqdm import tqdm  # shown on a terminal unless told

    return tqdm(total=total, disable=not (sys.stderr.isatty() if enabled is None else enabled),
                unit="step", leave=False)


def window(recs: Records, window_s: tuple[float, float] | None, t0_s: float) -> Records:
    """The records between ``window_s`` seconds counted from the start of the recording."""
    if window_s is None:
        return recs
    t = recs["t_s"] - t0_s
    return select(recs, (t >= window_s[0]) & (t <= window_s[1]))


def plugin_versions(spec: Spec, registry: Registry | None = None) -> dict[str, str]:
    """``kind:plugin -> "distribution version"`` of every plugin the spec uses, and ns1002's,
    from the registry's entry points (no scan of the installed files)."""
    from ns1002_core import __version__
    from ns1002_core.spec import SECTIONS

    registry, out = registry or default_registry(), {"ns1002": __version__}
    for section, kind in SECTIONS.items():
        for e in getattr(spec, section).values():
            found = [i for i in registry.find(e.plugin) if i.kind == kind]
            out[f"{kind}:{e.plugin}"] = (f"{found[0].distribution} {found[0].version}"
                                         if found else "(in-process)")
    return dict(sorted(out.items()))


@contextlib.contextmanager
def plugin_step(section: str, name: str) -> Iterator[None]:
    """Turn an unexpected exception inside a plugin into an error naming the step."""
    try:
        yield
    except NS1002Error:
        raise
    except Exception as exc:
        raise ProcessingError(f"{section}.{name}: the plugin failed: {type(exc).__name__}: "
                              f"{exc} (run with --debug for the traceback)") from exc


def _release(spec: Spec, result: RunResult, done: int) -> None:
    """Forget the streams no step after ``spec.order[done]`` reads (a filter reads its sources'
    to restart them): they are in the results file, and most of a long run's memory."""
    later = [spec.sources.get(n) or spec.filters[n] for n in spec.order[done + 1:]]
    needed = {r for e in [*later, *spec.presenters.values()] for ref in e.inputs
              for r in (ref, *getattr(spec.sources.get(ref), "inputs", ()))}
    for ref in set(result.streams) - needed:
        del result.streams[ref]


def run(spec: Spec | str | Path, session_path: str | Path | None = None, *,
        out_dir: str | Path | None = None, registry: Registry | None = None,
        progress: bool | None = None, keep_streams: bool = True) -> RunResult:
    """Process a session with a pipeline spec; store and return everything it produces.

    spec : a :class:`Spec` or the path of a spec file
    session_path : the session file (default: the spec's ``session.input``), only read
    out_dir : folder for ``<name>.results.h5`` and presenters' files (default ``<name>-out``)
    keep_streams : False (``ns1002 run``): drop streams after their last reader, extras once stored
    """
    from ns1002_core.session import Session, results_path

    registry = registry or default_registry()
    if not isinstance(spec, Spec):
        spec = load_spec(spec, registry, session=session_path)
    session_path = Path(session_path) if session_path else spec.input_path()
    if session_path is None and spec.instruments and all(
            e.file is not None for e in spec.instruments.values()):
        # one command from recordings to result: the session is built from the spec's files
        folder = Path(out_dir) if out_dir else spec.path.with_name(spec.path.stem + "-out")
        session_path = folder / f"{spec.path.stem}.h5"
        build_session(spec, session_path)
        out_dir = folder
    if session_path is None:
        raise SessionError(f"{spec.path}: no session to process; give one with -i SESSION, "
                           f"set `input` in [session], or give every instrument a `file`")
    out = Path(out_dir) if out_dir else session_path.with_name(session_path.stem + "-out")
    result = RunResult(spec, session_path, results_path(session_path, out))
    bar = _progress(len(spec.instruments) + len(spec.calibration) + len(spec.order), progress)
    # the recording is only read: derived data go to the results file, which links it
    with Session.open(session_path) as raw, bar, Session.create_results(
            result.results_path, raw, spec=spec.text,
            plugin_versions=plugin_versions(spec, registry)) as session:
        spec = attrs.evolve(spec, site=site_of(raw, spec))
        result.spec = spec
        registry.hooks.run_started(spec, session_path)
        _decode_all(spec, raw, session, result, registry, bar, spill=not keep_streams)
        _calibrate_all(spec, result, bar, session)
        for i, name in enumerate(spec.order):
            if not keep_streams:
                _release(spec, result, i - 1)
            _step(spec, name, result, session, registry, keep_streams)
            bar.update()
        if not keep_streams:
            _release(spec, result, len(spec.order) - 1)
            result.fused = {k: attrs.evolve(f, extras={}) for k, f in result.fused.items()}
            for ref, s in result.streams.items():  # a presenter's input, read before closing
                result.streams[ref] = attrs.evolve(s, records={k: np.asarray(v) for k, v
                                                               in s.records.items()})
    # presenters read the closed results file, so no link is followed from a writable file
    for name, entry in spec.presenters.items():
        ctx = step_context(spec, entry, result, out_dir=out / name if len(spec.presenters) > 1
                           else out, session_path=session_path,
                           results_path=result.results_path, spec_path=spec.path)
        with plugin_step("presenters", name):
            result.files.extend(entry.create().present(ctx))
        # a presenter's cyclic garbage (matplotlib figures holding views of a day's /truth,
        # 0.5 GB) is freed now, not at some later collection while the next one reads its own
        gc.collect()
    registry.hooks.run_finished(result)
    return result


def _step(spec: Spec, name: str, result: RunResult, session, registry: Registry,
          keep_streams: bool) -> None:
    """Compute one source or filter of ``spec.order`` and store what it gives."""
    entry = spec.sources.get(name) or spec.filters[name]
    if entry.section == "sources":
        with plugin_step(entry.section, name):
            track = entry.create().compute(step_context(spec, entry, result))
        result.tracks[name] = _named(track, name, entry)
        session.write_track(name, result.tracks[name])
        registry.hooks.track_computed(name, result.tracks[name])
        return
    sink = None if keep_streams else FusedSpill(session.h5, name)
    with plugin_step(entry.section, name):
        fused = entry.create().fuse(step_context(spec, entry, result, spill=sink))
    session.write_fused(name, fused)
    # a filter's per-epoch states (1 kB each) stay on disk: the later filters (rts) read
    # them from there, the presenters read tracks
    result.fused[name] = fused if sink is None else attrs.evolve(fused, extras=sink.stored())
    registry.hooks.fused(name, fused)


def add_recording(session, name: str, inst: Instrument, path: Path, *,
                  clock_offset_s: float = 0.0, mounting: Any = None) -> dict[str, int]:
    """Put a recorded file into ``/raw/<name>`` of an open session, as ``ns1002 import`` does:
    a file importer's file is kept whole (read again at run, so errors name ``path``), a
    byte-stream log is kept as received bytes. Returns the records per stream, read now so a
    bad file fails before anything is written."""
    from ns1002_core.errors import UsageError

    if name in session.raw_instruments():
        raise UsageError(f"{session.path}: already holds /raw/{name}; give the instrument "
                         f"another name (--name)")
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise UsageError(f"{path}: cannot read ({exc.strerror})") from None
    # a byte dump of a serial device arrived at its baud rate: one chunk, received when its
    # last byte was (10 bits a byte, 8N1); a file importer's own times need none
    t_end = 0.0 if hasattr(inst, "read_file") else len(data) * 10.0 / inst.serial.baudrate
    if hasattr(inst, "read_file"):
        streams = inst.read_file(Path(path))
    else:
        streams = decode_bytes(inst, data, np.array([t_end]), np.array([len(data)]),
                               baudrate=inst.serial.baudrate)[0]
    counts = {k: len(v["byte_end"]) for k, v in streams.items() if len(v["byte_end"])}
    w = session.add_raw(name, plugin=inst.name, serial=inst.serial, mounting=mounting,
                        options=inst.options)
    w.append(data, t_end)
    w.group.attrs["imported_from"] = str(path)
    w.group.attrs["clock_offset_s"] = float(clock_offset_s)
    return counts


def build_session(spec: Spec, session_path: Path) -> Path:
    """A session made from the recorded ``file`` of every instrument of ``spec`` (replaced
    if it exists)."""
    from ns1002_core.session import Session

    session_path.parent.mkdir(parents=True, exist_ok=True)
    with Session.create(session_path, name=spec.session.name or spec.path.stem,
                        site=spec.site or Site(), overwrite=True) as s:
        for name, entry in spec.instruments.items():
            if entry.file is None:
                raise SessionError(f"{spec.path}: instruments.{name} has no `file`; a session "
                                   f"is built from files only when every instrument has one")
            counts = add_recording(s, name, entry.create(), entry.file,
                                   clock_offset_s=entry.clock_offset_s, mounting=entry.mounting)
            log.info("%s: %s from %s: %s", session_path, name, entry.file, counts)
    return session_path


def site_of(session, spec: Spec | None = None) -> Site:
    """The site of a run, built in one place (:meth:`Site.from_attrs`): the ``[site]`` of
    ``spec`` when it has one (it overrides the session's all together), else what the
    recorder, importer or simulator wrote in the ``/session`` attributes
    (docs/session-format.md); the latitude from the CRS when neither gives it."""
    if spec is not None and spec.site_given:
        return site_latitude(spec.site)
    return site_latitude(Site.from_attrs(session.attrs, where=session.path))


def site_latitude(site: Site) -> Site:
    """``site`` with its latitude derived from the CRS at the start point when unset (the
    spec's ``latitude_deg`` says "from crs if unset"); a local grid has none to give."""
    if site.latitude_rad is not None or site.crs == "local":
        return site
    from ns1002_core.nav.geodesy import latitude_rad

    try:
        lat = latitude_rad(site.crs, site.start_enu_m[0], site.start_enu_m[1])
    except Exception as exc:  # pyproj's CRSError or a point outside the grid
        log.warning("site: no latitude from %s at %s (%s); give [site] latitude_deg",
                    site.crs, site.start_enu_m[:2], exc)
        return site
    return attrs.evolve(site, latitude_rad=lat)


def _named(track: Track, name: str, entry: StepEntry) -> Track:
    options = attrs.asdict(entry.options) if entry.options is not None else {}
    return attrs.evolve(track, producer=name, plugin=entry.plugin, options=options)


def _decode_all(spec: Spec, raw, session, result: RunResult, registry: Registry, bar,
                spill: bool = False) -> None:
    have = raw.raw_instruments()
    reconnects = raw.reconnects()
    chunk_ends: dict[str, np.ndarray] = {}
    starts = [raw.h5["raw"][n]["chunk_t_s"][:1] for n in have]
    result.t0_s = float(np.min(np.concatenate(starts))) if any(len(s) for s in starts) else 0.0
    # instruments only a calibration of another session reads (e.g. the RTK receiver of the
    # compass calibration drive, where the run itself is in a sewer) need not be in this one
    used = {ref.split(".", 1)[0] for e in [*spec.sources.values(), *spec.calibration.values()]
            if not getattr(e, "session", "") for ref in e.inputs}
    for name, entry in spec.instruments.items():
        if name not in have and name not in used:
            log.info("%s: no /raw/%s; instrument %r is read only by calibrations of other "
                     "sessions", raw.path, name, name)
            continue
        if name not in have:
            raise SessionError(f"{raw.path}: has no /raw/{name} for instrument {name!r} of "
                               f"{spec.path}; the file holds {', '.join(have) or 'no raw data'} "
                               f"— remove [instruments.{name}] (and the steps using it) from "
                               f"the spec, or run it on a session that recorded {name}")
        data, chunk_t, chunk_end, attrs_ = raw.raw(name, lazy=True)
        recorded = attrs_.get("plugin")
        recorded = recorded.decode() if isinstance(recorded, bytes) else recorded
        if recorded and recorded != entry.plugin:
            raise SessionError(f"{raw.path}: /raw/{name} was recorded with plugin "
                               f"{recorded!r}, but {spec.path} says plugin = "
                               f"{entry.plugin!r} for [instruments.{name}]; set plugin = "
                               f"{recorded!r} there, or use the session recorded with "
                               f"{entry.plugin}")
        inst, sink = entry.create(), Spill(session.h5, name) if spill else None
        with plugin_step("instruments", name):
            streams, counters, clocks = decode_raw(inst, data, chunk_t, chunk_end, attrs_,
                                                   entry.serial.baudrate,
                                                   reconnects_s=reconnects.get(name), name=name,
                                                   spill=sink)
        for sname, recs in streams.items():  # a spilled stream's columns stay on disk
            recs.update(sink.columns(sname) if sink else {})
        result.counters[name] = counters
        chunk_ends[name] = chunk_end
        for sname, fit in clocks.items():
            result.clocks[f"{name}.{sname}"] = fit
            for problem in fit.problems(result.t0_s):
                log.warning("%s.%s: %s", name, sname, problem)
        result.streams.update(entry.stream_inputs(inst, streams))
        bar.update()
    if spec.session.time_sync == "original":
        _original_sync(spec, result, chunk_ends)
    project_geodetic(result.streams, spec.site)
    for ref, s in result.streams.items():
        inst_name = ref.split(".", 1)[0]
        extra = {"time_sync": spec.session.time_sync}
        # a projected geodetic stream: its grid and, for "local", the tangent plane's origin
        extra.update({k: v for k, v in s.attrs.items()
                      if k == "crs" or k.startswith("local_origin_")})
        if ref in result.clocks:
            extra.update(result.clocks[ref].as_attrs())
        session.write_stream(inst_name, s.spec, s.records, result.counters[inst_name], extra)
        if any(isinstance(v, DiskColumn) for v in s.records.values()):  # its timing too
            g = session.h5[f"streams/{inst_name}/{s.spec.name}"]
            result.streams[ref] = s = attrs.evolve(s, records={c: DiskColumn(g[c]) for c in g})
        registry.hooks.records_decoded(inst_name, s.spec.name, s.records)


def _original_sync(spec: Spec, result: RunResult, chunk_ends: dict[str, np.ndarray]) -> None:
    """The original's time base (spec section 8): the IMU's own timer, with every other
    reception time mapped onto it through the "true" IMU packets, those read when the rest
    of the buffer was empty (the record that ends its chunk)."""
    ref = next((r for r, s in result.streams.items()
                if s.spec.kind == "inertial" and "t_dev_s" in s.records
                and len(s.records["t_dev_s"])), None)
    if ref is None:
        raise ProcessingError(f"{spec.path}: session.time_sync = 'original' needs an IMU "
                              f"stream with its own timer (t_dev_s); none was decoded")
    imu = result.streams[ref].records
    ends = chunk_ends[ref.split(".", 1)[0]]
    true = np.isin(imu["byte_end"], ends)
    t_pc, t_imu = imu["t_rx_s"][true], imu["t_dev_s"][true]
    offset = t_pc[0] - t_imu[0]  # keep the session clock's origin
    for r, s in result.streams.items():
        rec = s.records
        rec["t_s"] = (rec["t_dev_s"] + offset if r == ref
                      else timebase.original_sync(rec["t_rx_s"], t_pc, t_imu) + offset)
        result.clocks.pop(r, None)


def _calibrate_all(spec: Spec, result: RunResult, bar, session) -> None:
    for name, entry in spec.calibration.items():
        result.calibration[name] = cal = calibrate(spec, entry, result.streams, result.t0_s,
                                                   spec.site, result.session_path)
        session.write_calibration(name, cal)
        bar.update()


def calibrate(spec: Spec, entry: StepEntry, streams: Mapping[str, StreamInput], t0_s: float,
              site: Site, session_path: Path) -> CalibrationResult:
    """One ``[calibration.X]`` entry on ``streams`` or its own ``session`` (batch and live)."""
    if entry.session:
        streams = streams_of(spec, calibration_session(spec, entry, session_path))
        t0_s = min((float(s.records["t_s"][0]) for s in streams.values()
                    if len(s.records["t_s"])), default=0.0)
    assigned, _ = assign_inputs(entry.cls.inputs, entry.inputs, spec.kinds)
    inputs = {slot: [attrs.evolve(streams[r], records=window(streams[r].records, entry.window_s,
                                                             t0_s)) for r in refs]
              for slot, refs in assigned.items()}
    with plugin_step("calibration", entry.name):
        return entry.create().calibrate(Context(inputs=inputs, site=site, name=entry.name))


def calibration_session(spec: Spec, entry: StepEntry, session_path: Path) -> Path:
    """A calibration entry's separate session: a relative path is looked for beside the spec,
    then beside the session being processed (calibrations are recorded with the runs)."""
    path = Path(entry.session)
    if path.is_absolute():
        candidates = [path]
    else:
        candidates = [spec.path.parent / path, session_path.parent / path]
    for c in candidates:
        if c.exists():
            return c
    raise SessionError(f"{spec.path}: calibration.{entry.name}.session: no "
                       f"{entry.session!r} beside the spec or the session "
                       f"({', '.join(str(c) for c in candidates)}); record the calibration "
                       f"drive with your instruments (`ns1002 record SPEC -o "
                       f"{Path(str(entry.session)).name}`, e.g. the compass swing) and put it "
                       f"there, or fix the path")


def streams_of(spec: Spec, path: Path) -> dict[str, StreamInput]:
    """Decode a separate calibration session with the same instruments (not stored)."""
    from ns1002_core.session import Session

    out = {}
    with Session.open(path) as s:
        have = s.raw_instruments()
        for name, entry in spec.instruments.items():
            if name not in have:
                continue
            data, t, end, raw_attrs = s.raw(name)
            inst = entry.create()
            streams, _, _ = decode_raw(inst, data, t, end, raw_attrs, entry.serial.baudrate)
            out.update(entry.stream_inputs(inst, streams))
    project_geodetic(out, spec.site)
    return out


def step_context(spec: Spec, entry: StepEntry, result: RunResult, **extra) -> Context:
    def resolve(ref: str):
        if ref in result.streams:
            return result.streams[ref]
        if ref in result.tracks:
            return result.tracks[ref]
        if ref in result.fused:
            f = result.fused[ref]
            return f.smoothed if f.smoothed is not None else f.filtered
        inst = ref.split(".", 1)[0]
        if inst in spec.instruments and inst not in result.counters:  # nothing to rename
            raise SessionError(f"{spec.path}: {entry.section}.{entry.name}: input {ref!r}: the "
                               f"session {result.session_path} has no data of instrument "
                               f"{inst!r} (it has {', '.join(result.counters) or 'none'}); "
                               f"remove {ref!r} from the inputs (and the [instruments.{inst}] "
                               f"table), or record that instrument")
        raise ProcessingError(f"{entry.section}.{entry.name}: input {ref!r} produced nothing "
                              f"(its instrument decoded no records?)")

    if entry.section == "presenters" and not entry.inputs:
        inputs = {}
    else:
        assigned, _ = assign_inputs(entry.cls.inputs, entry.inputs, spec.kinds)
        inputs = {slot: [resolve(r) for r in refs] for slot, refs in assigned.items()}
    sources = {}
    if entry.section == "filters":
        for ref in entry.inputs:
            if ref in spec.sources:
                src = spec.sources[ref]
                sources[ref] = (src.create(), step_context(spec, src, result))
    calibration = {c: result.calibration[c] for c in entry.calibration}
    if entry.section == "presenters":
        calibration = dict(result.calibration)
    return Context(inputs=inputs, calibration=calibration, site=spec.site, sources=sources,
                   tracks=dict(result.tracks), fused=dict(result.fused), name=entry.name,
                   **extra)


# --- streaming -------------------------------------------------------------------------------

class LivePipeline:
    """Streaming form: feed each instrument's bytes as they arrive, get timed records out.

    >>> live = LivePipeline(load_spec("examples/original.toml"))       # doctest: +SKIP
    >>> records = live.feed("imu", chunk, t_s=time.monotonic() - t0)   # doctest: +SKIP

    Each call returns the records completed by that chunk, by stream name, with ``t_rx_s``
    and ``t_s`` (reception time, corrected by the byte position inside the chunk). Hooks
    ``ns1002_records_decoded`` see every batch.
    """

    def __init__(self, spec: Spec, registry: Registry | None = None):
        self.spec = spec
        self.registry = registry or default_registry()
        self.instruments = {n: e.create() for n, e in spec.instruments.items()}
        self.decoders = {n: i.decoder() for n, i in self.instruments.items()}
        self._bytes = dict.fromkeys(self.instruments, 0)

    def feed(self, instrument: str, data: bytes, t_s: float) -> dict[str, Records]:
        if instrument not in self.decoders:
            raise KeyError(f"no instrument {instrument!r} in {self.spec.path}; it has "
                           f"{', '.join(self.decoders)}")
        self._bytes[instrument] += len(data)
        out = self.decoders[instrument].feed(data)
        baud = self.spec.instruments[instrument].serial.baudrate
        end = np.array([self._bytes[instrument]])
        for name, recs in out.items():
            recs["t_rx_s"] = timebase.reception_times(recs["byte_end"], np.array([t_s]), end,
                                                      baud)
            # minus the measurement-to-first-byte delay, as the batch runner does
            recs["t_s"] = (timebase.first_byte_times(recs, baud)
                           - self.spec.instruments[instrument].latency_s)
            self.registry.hooks.records_decoded(instrument, name, recs)
        return out

    @property
    def counters(self) -> Mapping[str, Any]:
        return {n: d.counters.as_dict() for n, d in self.decoders.items()}
