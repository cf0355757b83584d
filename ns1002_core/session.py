"""Session files (the recording, only ever appended to by the recorder) and the results
files a run writes beside them, both readable with plain h5py: ``docs/session-format.md``.

A results file (format "ns1002-results") holds /streams, /calibration, /tracks, /fused and
reaches the session's /raw, /session, /truth, /events, /live through HDF5 external links;
it names the session by absolute path, size, mtime and SHA-256, checked when it is opened.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ns1002_core.errors import SessionError
from ns1002_core.interfaces import Site

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
FORMAT = "ns1002-session"
RESULTS_FORMAT = "ns1002-results"
# the facts of the recording, which a results file reaches by external links
RECORDED = ("raw", "session", "truth", "events", "live")
RAW_CHUNK = 1 << 16


def results_path(session_path: Path, out_dir: Path) -> Path:
    """Where ``ns1002 run -i SESSION -o OUT`` writes what it derives."""
    return Path(out_dir) / f"{Path(session_path).stem}.results.h5"


def file_sha256(path: Path) -> str:
    import hashlib

    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def raw_problem(h5, path: Path) -> str | None:
    """What keeps a results file from its raw session: moved, changed (size or mtime differ
    and so does the SHA-256: a copy with the same bytes is fine), or a writable open (HDF5
    follows external links with the file's intent: the session would open writable)."""
    a, raw = h5.attrs, Path(str(h5.attrs["raw_session"]))
    fix = f"process it again: `ns1002 run SPEC -i SESSION -o {path.parent}`"
    if h5.mode != "r":
        return f"{path}: a results file opens read-only, or its links open {raw} writable"
    if not raw.is_file():
        return f"{path}: its raw session {raw} is not there (moved?); put it back, or {fix}"
    st = raw.stat()
    if (st.st_size, st.st_mtime_ns) != (a["raw_size"], a["raw_mtime_ns"]) \
            and file_sha256(raw) != a["raw_sha256"]:
        return f"{path}: its raw session {raw} has changed since it was processed; {fix}"
    return None


def _h5py():
    import h5py  # heavy: imported only when a session is opened

    return h5py


def _jsonable(value: Any) -> Any:
    import attrs

    if attrs.has(type(value)):
        return attrs.asdict(value)
    return value


def _writer_alive(path: Path) -> bool:
    """Does another process hold the file open for writing (HDF5 locks it with flock)?"""
    import fcntl

    with open(path, "rb") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
    return False


def recover(path: str | Path) -> None:
    """Make a session whose recorder was killed writable again.

    The file still says "open for write"; everything flushed before the kill is intact and
    is copied, group by group, into a fresh file that replaces it.
    """
    h5py = _h5py()
    path = Path(path)
    if _writer_alive(path):
        raise SessionError(f"{path}: is being recorded by another process; wait for it to "
                           f"stop, or open it read-only")
    tmp = path.with_name(path.name + ".recovering")
    with h5py.File(path, "r", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        for name in src:
            src.copy(src[name], dst, name=name)
    tmp.replace(path)
    log.warning("%s: recovered a session whose recorder did not close it (killed?); the data "
                "up to its last flush are kept", path)


# --- validation on open -------------------------------------------------------------------
# Each check returns messages "<path>: <dataset>: what, at the first bad index; fix". Kept
# apart from the reading code: Session.open raises the first, `ns1002 inspect` lists all.

#: /session attributes that must be finite numbers when present (degrees, metres)
_NUMERIC_ATTRS = ("latitude_deg", "start_heading_deg", "height_m", "start_sigma_m",
                  "start_heading_sigma_deg", "start_e_m", "start_n_m", "start_u_m")
_FIX_RAW = "re-record it, or repair the file with h5py (docs/session-format.md)"
#: the datasets of a /raw/<instrument> group: dtype kinds accepted, what they must be
_RAW_DATASETS = {"bytes": ("u", "uint8, 1-D (the bytes as received)"),
                 "chunk_t_s": ("f", "float64, 1-D (s)"),
                 "chunk_end": ("iu", "int64, 1-D (byte offsets)")}


def _show(v: Any) -> Any:
    """An attribute value as the user wrote it (not numpy's repr)."""
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    return v.tolist() if isinstance(v, np.ndarray | np.generic) else v


def _first(bad: np.ndarray) -> int:
    return int(np.flatnonzero(bad)[0])


def _parses(value: Any, parse) -> bool:
    """Whether ``parse(value)`` neither raises nor returns False."""
    try:
        return parse(value) is not False
    except (TypeError, ValueError, IndexError):
        return False


def _finite(value: Any, n: int = 1) -> bool:
    x = np.asarray(value, dtype=float).reshape(-1)
    return x.size == n and bool(np.isfinite(x).all())


def _check_root(h5, path: Path) -> list[str]:
    where = f"{path}: /session attribute"
    # (attribute, its test, what it must be and the fix)
    checks = [(k, _finite,
               "is not a finite number; set it, or delete it and give the value in the spec's "
               "[site]") for k in _NUMERIC_ATTRS]
    checks += [("start_enu_m", lambda v: _finite(v, 3),
                "is not three finite numbers (e, n, u in m); fix it or give [site] "
                "start_enu_m in the spec"),
               ("known_points", json.loads,
                "is not JSON; write it as a JSON list (docs/session-format.md)")]
    v = h5.attrs.get("schema_version")
    out = [] if v is None or _parses(v, int) else [
        f"{path}: attribute schema_version = {_show(v)!r} is not an integer; set it to "
        f"{SCHEMA_VERSION} (h5py: f.attrs['schema_version'] = {SCHEMA_VERSION})"]
    a = h5["session"].attrs if "session" in h5 else {}
    return out + [f"{where} {k} = {_show(a[k])!r} {what}" if k != "known_points" else
                  f"{where} known_points {what}"
                  for k, test, what in checks if k in a and not _parses(a[k], test)]


def _check_raw(g, path: Path) -> list[str]:
    """One /raw/<instrument> group: datasets, dtypes, shapes, monotonic chunk index."""
    where = f"{path}: {g.name}"
    missing = [k for k in _RAW_DATASETS if k not in g]
    if missing:
        return [f"{where} lacks {', '.join(missing)}; a raw group needs bytes, chunk_t_s and "
                f"chunk_end (docs/session-format.md)"]
    out = [f"{where}/{name} is {g[name].dtype} with shape {g[name].shape}; it must be {what}; "
           f"{_FIX_RAW}" for name, (kinds, what) in _RAW_DATASETS.items()
           if g[name].dtype.kind not in kinds or g[name].ndim != 1
           or (name == "bytes" and g[name].dtype != np.uint8)]
    if out:
        return out
    tv, ev = g["chunk_t_s"][()], g["chunk_end"][()]
    n = min(len(tv), len(ev))  # a killed recorder may leave one longer: Session.raw trims
    tv, ev = tv[:n], ev[:n]
    if n and not np.isfinite(tv).all():
        out.append(f"{where}/chunk_t_s[{_first(~np.isfinite(tv))}] is not finite; every chunk "
                   f"needs its reception time; {_FIX_RAW}")
    elif n > 1 and (np.diff(tv) < 0).any():
        i = _first(np.diff(tv) < 0) + 1
        out.append(f"{where}/chunk_t_s[{i}] = {tv[i]:.6f} s goes back from {tv[i - 1]:.6f} s; "
                   f"reception times never decrease (a host clock step?); {_FIX_RAW}")
    if n and (ev[0] <= 0 or (n > 1 and (np.diff(ev) <= 0).any())):
        i = 0 if ev[0] <= 0 else _first(np.diff(ev) <= 0) + 1
        out.append(f"{where}/chunk_end[{i}] = {int(ev[i])} does not increase; each chunk ends "
                   f"after the previous one; {_FIX_RAW}")
    if "options" in g.attrs and not _parses(g.attrs["options"], json.loads):
        out.append(f"{where}: attribute options = {str(g.attrs['options'])[:40]!r} is not "
                   f"JSON; write it as a JSON object (e.g. '{{}}') or delete it")
    if "plugin" in g.attrs and not isinstance(g.attrs["plugin"], str | bytes):
        out.append(f"{where}: attribute plugin = {_show(g.attrs['plugin'])!r} is not a name; "
                   f"set it to the driver's name (e.g. 'imu400cc')")
    return out


def check(h5, path: Path) -> list[str]:
    """Every problem of an open session file (empty: fine)."""
    out = _check_root(h5, path)
    if "raw" in h5:
        for name in h5["raw"]:
            out += _check_raw(h5["raw"][name], path)
    return out


class RawWriter:
    """Appends received chunks to ``/raw/<instrument>``; safe to use while the file grows."""

    def __init__(self, group):
        self.group = group
        self._bytes = group["bytes"]
        self._t = group["chunk_t_s"]
        self._end = group["chunk_end"]
        self.n_bytes = int(self._bytes.shape[0])
        self.n_chunks = int(self._t.shape[0])

    def append(self, data: bytes, t_s: float) -> None:
        """One chunk received at host time ``t_s`` (session clock, s)."""
        if data:
            self.append_many(data, np.array([t_s]), np.array([len(data)]))

    def append_many(self, data: bytes, chunk_t_s: np.ndarray, chunk_end: np.ndarray) -> None:
        """Many chunks at once: ``chunk_end`` are offsets into ``data`` (as in the file)."""
        chunk_end = np.asarray(chunk_end, dtype=np.int64)
        n = len(data)
        self._bytes.resize((self.n_bytes + n,))
        self._bytes[self.n_bytes:] = np.frombuffer(data, dtype=np.uint8)
        k = len(chunk_end)
        self._t.resize((self.n_chunks + k,))
        self._end.resize((self.n_chunks + k,))
        self._t[self.n_chunks:] = chunk_t_s
        self._end[self.n_chunks:] = chunk_end + self.n_bytes
        self.n_bytes += n
        self.n_chunks += k

    def flush(self) -> None:
        for ds in (self._bytes, self._t, self._end):
            ds.flush()


class Session:
    """An open session file. Use as a context manager; see the module docstring."""

    def __init__(self, h5file, path: Path):
        self.h5 = h5file
        self.path = path

    # --- opening --------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path, *, name: str = "", operator: str = "",
               site: Site | None = None, spec_text: str = "", overwrite: bool = False,
               extra: Mapping[str, Any] | None = None) -> Session:
        """A new session file. Refuses to overwrite unless told to. The ``site`` (default: a
        local grid from 0, 0, 0) is written by :meth:`Site.as_attrs`, its one writer."""
        h5py = _h5py()
        path = Path(path)
        if path.exists() and not overwrite:
            raise SessionError(f"{path}: exists already; choose another name or pass "
                               f"overwrite (CLI: --force)")
        try:
            f = h5py.File(path, "w", libver="latest")
        except OSError as exc:
            raise SessionError(f"{path}: cannot create the session file ({exc}); check that "
                               f"the folder exists and is writable") from None
        from ns1002_core import __version__

        f.attrs["format"] = FORMAT
        f.attrs["schema_version"] = SCHEMA_VERSION
        s = f.create_group("session")
        s.attrs.update({
            "name": name or path.stem, "operator": operator,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "spec": spec_text, "ns1002_version": __version__, "plugin_versions": "{}",
            **(site or Site()).as_attrs(), **(extra or {})})
        f.create_group("raw")
        return cls(f, path)

    @classmethod
    def create_results(cls, path: str | Path, raw: Session, **attrs: Any) -> Session:
        """A new results file for the open ``raw`` session (replaced if it exists)."""
        h5py, path, source = _h5py(), Path(path), raw.path.resolve()
        path.parent.mkdir(parents=True, exist_ok=True)
        st, f = source.stat(), h5py.File(path, "w", libver="latest")
        f.attrs.update(format=RESULTS_FORMAT, schema_version=SCHEMA_VERSION,
                       raw_session=str(source), raw_sha256=file_sha256(source),
                       raw_size=st.st_size, raw_mtime_ns=st.st_mtime_ns,
                       **{k: json.dumps(v) if isinstance(v, dict) else v
                          for k, v in attrs.items()})
        for name in RECORDED:
            if name in raw.h5:
                f[name] = h5py.ExternalLink(str(source), f"/{name}")
        return cls(f, path)

    @classmethod
    def open(cls, path: str | Path, mode: str = "r", *, swmr: bool = False,
             validate: bool = True) -> Session:
        """Open an existing session (``mode`` "r" or "a"). A file with only ``/raw`` (and
        optionally ``/session``) written by any tool is accepted. With ``validate`` a
        malformed file (see :func:`check`) raises SessionError naming its first problem."""
        h5py = _h5py()
        path = Path(path)
        if not path.exists():
            raise SessionError(f"{path}: no such session file; check the path or create one "
                               f"with `ns1002 simulate` or `ns1002 record`")
        try:
            f = h5py.File(path, mode, swmr=swmr) if mode == "r" else h5py.File(path, mode)
        except OSError as exc:
            if "already open for write" not in str(exc):
                raise SessionError(f"{path}: not a readable HDF5 session ({exc})") from None
            # a recording is running, or was killed: its data up to the last flush are
            # readable in SWMR mode
            if mode == "r":
                f = h5py.File(path, "r", swmr=True)
            else:
                recover(path)
                f = h5py.File(path, mode)
        raw = raw_problem(f, path) if f.attrs.get("format") == RESULTS_FORMAT else None
        problems = [raw] if raw else check(f, path) if validate else []
        if problems:
            f.close()
            more = (f" (and {len(problems) - 1} more; `ns1002 inspect {path}` lists them)"
                    if len(problems) > 1 else "")
            raise SessionError(problems[0] + more)
        version = f.attrs.get("schema_version")
        if version is not None and _parses(version, lambda v: int(v) > SCHEMA_VERSION):
            f.close()
            raise SessionError(f"{path}: schema_version {int(version)} is newer than this "
                               f"ns1002 reads ({SCHEMA_VERSION}); upgrade ns1002")
        if "raw" not in f and "streams" not in f and "tracks" not in f:
            f.close()
            raise SessionError(f"{path}: has no /raw group, so it is not a session; see "
                               f"docs/session-format.md for the layout")
        return cls(f, path)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.h5.id.valid:
            self.h5.close()

    def flush(self) -> None:
        self.h5.flush()

    def start_swmr(self) -> None:
        """Let readers open the file while it grows (no new groups can be made after)."""
        self.h5.swmr_mode = True

    # --- metadata -------------------------------------------------------------------------
    @property
    def attrs(self) -> dict[str, Any]:
        if "session" not in self.h5:
            return {}
        return {k: (v.decode() if isinstance(v, bytes) else v)
                for k, v in self.h5["session"].attrs.items()}

    # --- raw ------------------------------------------------------------------------------
    def add_raw(self, instrument: str, *, plugin: str, serial: Any = None,
                mounting: Any = None, options: Any = None, port: str = "") -> RawWriter:
        """Create (or reopen, to append) ``/raw/<instrument>``."""
        raw = self.h5.require_group("raw")
        if instrument in raw:
            return RawWriter(raw[instrument])
        g = raw.create_group(instrument)
        g.create_dataset("bytes", shape=(0,), maxshape=(None,), dtype=np.uint8,
                         chunks=(RAW_CHUNK,))
        g.create_dataset("chunk_t_s", shape=(0,), maxshape=(None,), dtype=np.float64,
                         chunks=(4096,)).attrs["unit"] = "s"
        g.create_dataset("chunk_end", shape=(0,), maxshape=(None,), dtype=np.int64,
                         chunks=(4096,)).attrs["unit"] = "byte"
        g["bytes"].attrs["unit"] = "byte"
        g.attrs["plugin"] = plugin
        g.attrs["port"] = port
        if serial is not None:
            for k, v in _jsonable(serial).items():
                g.attrs[f"serial_{k}"] = v
        if mounting is not None:
            m = _jsonable(mounting)
            g.attrs["mounting_rotation_rad"] = np.asarray(m["rotation_rad"], float)
            g.attrs["mounting_lever_arm_m"] = np.asarray(m["lever_arm_m"], float)
        g.attrs["options"] = json.dumps(_jsonable(options) or {}, default=str)
        return RawWriter(g)

    def raw_instruments(self) -> list[str]:
        return list(self.h5["raw"]) if "raw" in self.h5 else []

    def raw(self, instrument: str, lazy: bool = False
            ) -> tuple[bytes, np.ndarray, np.ndarray, dict[str, Any]]:
        """``(bytes, chunk_t_s, chunk_end, attrs)`` of one instrument; ``lazy``: the bytes as
        the HDF5 dataset, for reading a slice at a time (the runner's windowed decode)."""
        try:
            g = self.h5["raw"][instrument]
            data = g["bytes"] if lazy else g["bytes"][()].tobytes()
            t = g["chunk_t_s"][()]
            end = g["chunk_end"][()]
        except KeyError as exc:
            raise SessionError(f"{self.path}: /raw/{instrument} lacks {exc}; a raw group needs "
                               f"bytes, chunk_t_s and chunk_end (docs/session-format.md)") from None
        if len(t) != len(end) or (len(end) and end[-1] > len(data)):
            # a killed recorder may leave the index ahead of or behind the bytes: keep what
            # is consistent
            n = min(len(t), len(end))
            t, end = t[:n], end[:n]
            keep = end <= len(data)
            t, end = t[keep], end[keep]
            log.warning("%s: /raw/%s index was inconsistent (killed recording?); using the "
                        "%d complete chunks", self.path, instrument, len(end))
        return data, t, end, dict(g.attrs)

    def reconnects(self) -> dict[str, np.ndarray]:
        """Instrument -> session times (s) at which the recorder got it back after a gap
        (``/events/gaps``); the clock fit is cut there."""
        g = self.h5.get("events/gaps")
        if g is None or "instrument" not in g or "t_end_s" not in g:
            return {}
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in g["instrument"][()]]
        ends = np.asarray(g["t_end_s"][()], dtype=float)
        out: dict[str, list[float]] = {}
        for n, t in zip(names, ends, strict=False):
            out.setdefault(n, []).append(float(t))
        return {n: np.asarray(sorted(v)) for n, v in out.items()}

    # --- derived --------------------------------------------------------------------------
    def _fresh(self, path: str):
        if path in self.h5:
            del self.h5[path]
        return self.h5.require_group(path)

    def write_stream(self, instrument: str, spec, records: Mapping[str, np.ndarray],
                     counters: Mapping[str, Any] | None = None,
                     extra_attrs: Mapping[str, Any] | None = None) -> None:
        path = f"streams/{instrument}/{spec.name}"
        # a long stream's columns were written as it was decoded (nav.columns.Spill)
        g = self.h5[path] if path in self.h5 and "spilled" in self.h5[path].attrs \
            else self._fresh(path)
        units = {c.name: c.unit for c in spec.all_columns}
        units.update(t_s="s", t_rx_s="s")
        for col, values in records.items():
            if col not in g:
                g.create_dataset(col, data=values)  # uncompressed: as Track.to_h5
            g[col].attrs["unit"] = units.get(col, "")
        g.attrs.update({"kind": spec.kind, "doc": spec.doc, "frame": spec.frame,
                        "signs": spec.signs, "n": len(next(iter(records.values()), []))})
        for k, v in {**spec.attrs, **(extra_attrs or {})}.items():
            g.attrs[k] = v
        if counters is not None:
            g.parent.attrs["counters"] = json.dumps(dict(counters))

    def streams(self) -> Iterator[tuple[str, str]]:
        if "streams" in self.h5:
            for inst, g in self.h5["streams"].items():
                for name in g:
                    yield inst, name

    def read_stream(self, instrument: str, stream: str) -> tuple[dict[str, np.ndarray], dict]:
        g = self.h5["streams"][instrument][stream]
        return {k: v[()] for k, v in g.items()}, dict(g.attrs)

    def write_track(self, name: str, track) -> None:
        track.to_h5(self._fresh(f"tracks/{name}"))

    def read_track(self, name: str):
        from ns1002_core.track import Track

        return Track.from_h5(self.h5["tracks"][name])

    def write_fused(self, name: str, result) -> None:
        g = f"fused/{name}"  # extras spilled during the filter's run stay (Context.spill)
        result.to_h5(self.h5[g] if g in self.h5 and "spilled" in self.h5[g].attrs
                     else self._fresh(g))

    def read_fused(self, name: str):
        from ns1002_core.track import FusedResult

        return FusedResult.from_h5(self.h5["fused"][name])

    def tracks(self) -> list[str]:
        return list(self.h5["tracks"]) if "tracks" in self.h5 else []

    def fused(self) -> list[str]:
        return list(self.h5["fused"]) if "fused" in self.h5 else []

    def write_calibration(self, name: str, result) -> None:
        g = self._fresh(f"calibration/{name}")
        for key, (value, unit) in result.values.items():
            g.create_dataset(key, data=np.asarray(value)).attrs["unit"] = unit
        g.attrs["facts"] = json.dumps(result.attrs, default=str)

    def read_calibration(self, name: str):
        from ns1002_core.interfaces import CalibrationResult

        g = self.h5["calibration"][name]
        values = {k: (v[()], str(v.attrs.get("unit", ""))) for k, v in g.items()}
        return CalibrationResult(values, json.loads(g.attrs.get("facts", "{}")))

    def calibrations(self) -> list[str]:
        return list(self.h5["calibration"]) if "calibration" in self.h5 else []
