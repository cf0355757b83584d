"""Pipeline specs: a TOML file that wires a run, validated with every problem reported at once.

Layout (see ``docs/pipeline-spec.md`` and ``examples/``)::

    version = 1
    [session]          name, input (a session file), operator, live
    [site]             crs, start_e_m, start_n_m, start_u_m, latitude_deg, height_m, ...
    [instruments.X]    plugin, port | file, serial = {...}, mounting = {...}, options = {...},
                       stream_mounting = {STREAM = {...}}, latency_s, clock_offset_s
    [calibration.X]    plugin, inputs, session, window_s, options
    [sources.X]        plugin, inputs, calibration, options
    [filters.X]        plugin, inputs, calibration, options
    [presenters.X]     plugin, inputs, options
    [live]             boundaries, ... (declared by the live room: ns1002_spec_sections)

An input is ``"instrument.stream"`` (a decoded stream) or the name of a source or filter (its
track). An instrument's streams are those its options define (a ``csv_import`` mapping
names its own); an instrument without ``options`` takes those stored with its raw data in
the session (``ns1002 import`` stores them). An instrument may name a recording, ``file``
(``$VARS`` expanded, relative to the spec's folder), instead of a ``port``.
Problems are :class:`~ns1002_core.errors.Problem` objects:
``file:line: key.path: what is wrong; how to fix it``.
"""

from __future__ import annotations

import graphlib
import json
import logging
import math
import os
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import attrs

from ns1002_core.errors import PluginError, Problem, SpecError
from ns1002_core.interfaces import KnownPoint, Mounting, SerialSettings, Site, Slot, StreamInput
from ns1002_core.options import build_options, closest, option, rule
from ns1002_core.registry import Registry, default_registry

log = logging.getLogger(__name__)

SPEC_VERSION = 1

# section -> plugin kind
SECTIONS = {"instruments": "instruments", "calibration": "calibration",
            "sources": "positioning", "filters": "filters", "presenters": "presenters"}
TOP_KEYS = ("version", "session", "site", *SECTIONS)  # and the hooks' ns1002_spec_sections
ENTRY_KEYS = {
    "instruments": ("plugin", "port", "file", "serial", "mounting", "stream_mounting",
                    "latency_s", "clock_offset_s", "options", "description"),
    "calibration": ("plugin", "inputs", "session", "window_s", "options", "description"),
    "sources": ("plugin", "inputs", "calibration", "options", "description"),
    "filters": ("plugin", "inputs", "calibration", "options", "description"),
    "presenters": ("plugin", "inputs", "options", "description"),
}


@attrs.frozen
class SessionSection:
    name: str = option("", doc="Session name")
    input: str = option("", doc="Session file to process (relative to the spec file)")
    operator: str = option("", doc="Who recorded it")
    live: bool = option(False, doc="Record/process from the instruments' ports")
    time_sync: Literal["clock-model", "original"] = option(
        "clock-model", doc="One time base: device clocks fitted under the reception times "
        "(ns1002_core/nav/timebase.py), or the original's mapping onto the IMU timer through "
        "'true' packets and linear interpolation (spec section 8), to compare the two")


@attrs.frozen
class SiteSection:
    crs: str = option("local", doc="CRS of all E/N/U output, e.g. EPSG:25832, or 'local'")
    start_e_m: float = option(0.0, unit="m", doc="Start point easting (manhole centre)")
    start_n_m: float = option(0.0, unit="m", doc="Start point northing")
    start_u_m: float = option(0.0, unit="m", doc="Start point height")
    latitude_deg: float | None = option(
        None, unit="deg", doc="Latitude, for normal gravity (from crs if unset)",
        validator=attrs.validators.optional(rule(lambda v: -90 <= v <= 90, "within -90..90",
                                                 "give degrees north")))
    height_m: float = option(0.0, unit="m", doc="Ellipsoidal height, for normal gravity")
    start_heading_deg: float | None = option(None, unit="deg",
                                             doc="Known start heading (grid), if any")
    start_sigma_m: float | None = option(
        None, unit="m", validator=attrs.validators.optional(attrs.validators.ge(0)),
        doc="1-sigma per horizontal axis of the start point's survey")
    start_heading_sigma_deg: float | None = option(
        None, unit="deg", validator=attrs.validators.optional(attrs.validators.gt(0)),
        doc="1-sigma of the typed-in start heading (default 5 deg, with a warning)")


@attrs.frozen
class KnownPointSection:
    """One ``[[site.known_points]]`` table: a surveyed point and when the vehicle is on it."""

    name: str = option("", doc="What the point is (e.g. 'end manhole')")
    e_m: float = option(0.0, unit="m", doc="Easting")
    n_m: float = option(0.0, unit="m", doc="Northing")
    u_m: float = option(0.0, unit="m", doc="Height")
    sigma_m: float = option(0.01, unit="m", validator=attrs.validators.gt(0),
                            doc="1-sigma per horizontal axis of its survey")
    sigma_u_m: float | None = option(None, unit="m", doc="1-sigma of its height (None: unused)")
    t_s: float | None = option(None, unit="s", doc="Session time the vehicle is on it")
    at: str | None = option(None, doc="'end': when the vehicle has stopped at the end")
    distance_m: float | None = option(None, unit="m", doc="Chainage along the route")


@attrs.frozen
class MountingSection:
    rotation_deg: tuple[float, float, float] = option(
        (0.0, 0.0, 0.0), unit="deg", doc="Sensor-to-body roll, pitch, yaw (Z-Y-X)")
    lever_arm_m: tuple[float, float, float] = option(
        (0.0, 0.0, 0.0), unit="m", doc="Body-frame offset from the body origin to the sensor")
    axes: Literal["FRD", "FLU"] = option(
        "FRD", doc="Axes the angles and lever arm are written in: ns1002's X fwd, Y right, "
        "Z down, or ROS REP-103's X fwd, Y left, Z up (a static_transform_publisher's "
        "`x y z yaw pitch roll` as lever_arm_m = [x, y, z], rotation_deg = [roll, pitch, yaw])")

    def mounting(self) -> Mounting:
        rot = tuple(math.radians(a) for a in self.rotation_deg)
        if self.axes == "FLU":
            from ns1002_core.nav.mounting import frd_from_flu

            return Mounting(*frd_from_flu(rot, self.lever_arm_m))
        return Mounting(rot, self.lever_arm_m)


@attrs.frozen
class InstrumentEntry:
    name: str
    plugin: str
    cls: type
    options: Any
    port: str
    serial: SerialSettings
    mounting: Mounting
    latency_s: float = 0.0  # the device's own delay from measurement to its first byte
    file: Path | None = None  # a recording of this instrument (instead of a port)
    clock_offset_s: float = 0.0  # added to a recording's times (file instruments)
    # streams whose sensor is mounted otherwise (a bag's IMU and wheel odometry)
    stream_mounting: Mapping[str, Mounting] = attrs.field(factory=dict)

    def create(self):
        return self.cls(self.options)

    def mounting_of(self, stream: str) -> Mounting:
        return self.stream_mounting.get(stream, self.mounting)

    def stream_inputs(self, inst: Any, streams: Mapping[str, Any]) -> dict[str, StreamInput]:
        """Its decoded ``streams`` as inputs by reference ``"name.stream"``, timed when the
        device measured (less its ``latency_s``), for a run and a calibration session alike."""
        out = {}
        for sspec in inst.streams:
            if (recs := streams.get(sspec.name)) is not None:
                recs["t_s"] = recs["t_s"] - self.latency_s if self.latency_s else recs["t_s"]
                out[f"{self.name}.{sspec.name}"] = StreamInput(
                    f"{self.name}.{sspec.name}", sspec, recs, self.mounting_of(sspec.name),
                    self.plugin, dict(sspec.attrs))
        return out


@attrs.frozen
class StepEntry:
    """A calibration, source, filter or presenter of a spec."""

    section: str
    name: str
    plugin: str
    cls: type
    options: Any
    inputs: tuple[str, ...]
    calibration: tuple[str, ...] = ()
    session: str = ""
    window_s: tuple[float, float] | None = None  # seconds from the start of the recording

    def create(self):
        return self.cls(self.options)


@attrs.frozen(eq=False)
class Spec:
    path: Path
    text: str
    version: int
    session: SessionSection
    site: Site
    instruments: dict[str, InstrumentEntry]
    calibration: dict[str, StepEntry]
    sources: dict[str, StepEntry]
    filters: dict[str, StepEntry]
    presenters: dict[str, StepEntry]
    order: tuple[str, ...]  # sources and filters, dependencies first
    kinds: dict[str, str] = attrs.field(factory=dict)  # input reference -> stream kind/"track"
    site_given: bool = True  # False: take the site from the session's /session attributes

    def input_path(self) -> Path | None:
        return expand_path(self.session.input, self.path.parent) if self.session.input else None


# --- locating keys in the text -----------------------------------------------------------

_HEADER = re.compile(r"^\s*\[\s*([^\]]+?)\s*\]")
_KEY = re.compile(r'^\s*([A-Za-z0-9_\-."]+?)\s*=')
_INLINE_KEY = re.compile(r'[{,]\s*([A-Za-z0-9_\-"]+)\s*=')


def _split_key(key: str) -> list[str]:
    return [p.strip().strip('"') for p in key.split(".")]


def key_lines(text: str) -> dict[str, int]:
    """Map dotted key paths to the 1-based line where they are written (tables too)."""
    lines: dict[str, int] = {}
    table: list[str] = []
    for n, line in enumerate(text.splitlines(), 1):
        stripped = line.split("#", 1)[0] if '"' not in line else line
        if m := _HEADER.match(stripped):
            table = _split_key(m.group(1))
            for i in range(1, len(table) + 1):
                lines.setdefault(".".join(table[:i]), n)
            continue
        if m := _KEY.match(stripped):
            path = table + _split_key(m.group(1))
            for i in range(len(table) + 1, len(path) + 1):
                lines.setdefault(".".join(path[:i]), n)
            rest = stripped[m.end():]
            if "{" in rest:
                # keys of an inline table on the same line, one nesting level
                for km in _INLINE_KEY.finditer(rest):
                    lines.setdefault(".".join([*path, km.group(1).strip('"')]), n)
    return lines


class _Collector:
    def __init__(self, path: Path, text: str):
        self.file = str(path)
        self.lines = key_lines(text)
        self.problems: list[Problem] = []

    def line(self, key: str) -> int:
        parts = key.split(".")
        while parts:
            if (k := ".".join(parts)) in self.lines:
                return self.lines[k]
            parts.pop()
        return 1

    def add(self, key: str, message: str, fix: str = "") -> None:
        self.problems.append(Problem(self.file, self.line(key), key, message, fix))


# --- loading ----------------------------------------------------------------------------

def _options(c: _Collector, cls, values, key):
    if values is not None and not isinstance(values, Mapping):
        c.add(key, f"must be a table, got {values!r}",
              f"write `{key.rsplit('.', 1)[-1]} = {{ ... }}`")
        return None
    obj, problems = build_options(cls, values, key)
    for p in problems:
        c.add(p.key, p.message, p.fix)
    return obj


def _known_points(c: _Collector, value, key: str = "site.known_points"
                  ) -> tuple[KnownPoint, ...]:
    """``[[site.known_points]]`` tables -> :class:`KnownPoint` (docs/pipeline-spec.md)."""
    if value is None:
        return ()
    if not isinstance(value, list):
        c.add(key, f"must be a list of tables, got {value!r}",
              "write one `[[site.known_points]]` table per point")
        return ()
    out = []
    for i, item in enumerate(value):
        sec = _options(c, KnownPointSection, item, f"{key}[{i}]")
        if sec is None:
            continue
        try:
            out.append(KnownPoint(sec.name or f"point {i}", (sec.e_m, sec.n_m, sec.u_m),
                                  sec.sigma_m, sec.sigma_u_m, sec.t_s, sec.at, sec.distance_m))
        except ValueError as exc:
            c.add(f"{key}[{i}]", str(exc), "give one of t_s = SECONDS, at = 'end' or "
                  "distance_m = CHAINAGE")
    return tuple(out)


def _str_list(c: _Collector, value, key) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        c.add(key, f"must be a list of names, got {value!r}",
              'write e.g. `inputs = ["imu.inertial"]`')
        return ()
    return tuple(value)


def load_spec(path: str | Path, registry: Registry | None = None, *,
              session: str | Path | None = None) -> Spec:
    """Load and validate a spec; raises :class:`SpecError` listing every problem.

    session : the session it will process (default: the spec's ``session.input``); its
        stored instrument options stand in for ``options`` the spec leaves out."""
    spec, problems = check_spec(path, registry, session=session)
    if problems:
        raise SpecError(problems)
    return spec


def check_spec(path: str | Path, registry: Registry | None = None, *,
               session: str | Path | None = None) -> tuple[Spec | None, list[Problem]]:
    """Validate a spec file: ``(spec or None, every problem found)``."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        return None, [Problem(str(path), 0, "(file)", f"cannot read the spec: {exc.strerror}",
                              "check the path")]
    text, problem = _text_of(raw, path)
    if problem is not None:
        return None, [problem]
    return check_spec_text(text, path, registry, session=session)


# --- checks beyond the types (kept apart, so moving option coercion elsewhere stays easy) ---

def _text_of(raw: bytes, path: Path) -> tuple[str, Problem | None]:
    """The spec's text, or the problem with its encoding (TOML is UTF-8 without a BOM)."""
    if raw.startswith(b"\xef\xbb\xbf"):
        return "", Problem(str(path), 1, "(file)", "starts with a UTF-8 byte-order mark "
                           "(some Windows editors add one)", "save it as UTF-8 without BOM")
    try:
        return raw.decode("utf-8"), None
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        return "", Problem(str(path), line, "(file)", f"not UTF-8 text (byte "
                           f"0x{raw[exc.start]:02x} at offset {exc.start})",
                           "save the spec as UTF-8 (e.g. Latin-1 accents must be re-encoded)")


def stored_options(session_path: str | Path | None) -> dict[str, dict[str, Any]]:
    """Instrument name -> the options stored with its raw data (``/raw/<name>`` attribute
    ``options``, written by ``ns1002 import`` and ``ns1002 record``); {} without a file."""
    if session_path is None or not Path(session_path).is_file():
        return {}
    from ns1002_core.session import Session

    try:
        with Session.open(session_path) as s:
            return {name: json.loads(s.raw(name)[3].get("options", "{}") or "{}")
                    for name in s.raw_instruments()}
    except Exception as exc:  # an unreadable session is reported when it is run
        log.debug("%s: stored options not read (%s)", session_path, exc)
        return {}


def expand_path(value: str, base: Path) -> Path:
    """A path from a spec: ``$VARS`` and ``~`` expanded, relative to the spec's folder."""
    p = Path(os.path.expanduser(os.path.expandvars(value)))
    return p if p.is_absolute() else base / p


def _plugin_entries(c: _Collector, doc: Mapping[str, Any], registry: Registry
                    ) -> dict[str, dict[str, Any]]:
    """section -> name -> (plugin class, its table), for every entry whose plugin is known."""
    entries: dict[str, dict[str, Any]] = {}
    for section, kind in SECTIONS.items():
        entries[section] = {}
        table = doc.get(section, {})
        if not isinstance(table, Mapping):
            c.add(section, "must be a table of named entries",
                  f"write `[{section}.NAME]` tables")
            continue
        for name, entry in table.items():
            key = f"{section}.{name}"
            if not isinstance(entry, Mapping):
                c.add(key, "must be a table", f"write `[{key}]` with `plugin = ...`")
                continue
            for k in entry:
                if k not in ENTRY_KEYS[section]:
                    c.add(f"{key}.{k}", f"unknown key in a {section} entry",
                          closest(k, ENTRY_KEYS[section]))
            plugin = entry.get("plugin")
            if not isinstance(plugin, str) or not plugin:
                c.add(key, "missing `plugin`",
                      f"add `plugin = \"...\"`; installed {kind}: "
                      f"{', '.join(registry.names(kind)) or '(none)'}")
                continue
            try:
                cls = registry.get(kind, plugin)
            except PluginError as exc:
                c.add(f"{key}.plugin", str(exc), f"installed {kind}: "
                      f"{', '.join(registry.names(kind)) or '(none)'}")
                continue
            entries[section][name] = (cls, entry)
    return entries



def _recording(c: _Collector, key: str, file: Any, port: str, path: Path) -> Path | None:
    """An instrument's ``file``: the recording it is read from instead of a port."""
    if file is None:
        return None
    if not isinstance(file, str) or not file:
        c.add(f"{key}.file", f"must be a path to a recording, got {file!r}",
              'write e.g. `file = "$NS1002_SHARED/testdata/gpsd/hemi.log"`')
        return None
    if port:
        c.add(f"{key}.file", "an instrument has a `port` or a `file`, not both",
              "remove one of them")
        return None
    file_path = expand_path(file, path.parent)
    if "$" in str(file_path):
        c.add(f"{key}.file", f"{file!r}: an environment variable is not set ({file_path})",
              "set it (e.g. export NS1002_SHARED=...) or write the path out")
    elif not file_path.exists():
        c.add(f"{key}.file", f"no such file {file_path}",
              "give the path of the recording, relative to the spec's folder")
    return file_path


_SECONDS_FIX = {
    "latency_s": "give the delay from measurement to the first byte from the device's manual",
    "clock_offset_s": "give the time to add to the recording's times to put them on the "
                      "session clock"}


def _seconds(c: _Collector, key: str, value: Any, at_least_zero: bool) -> float:
    """An instrument's ``latency_s`` or ``clock_offset_s``: finite seconds (0 if not)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
            value) or (at_least_zero and value < 0):
        c.add(key, f"must be a number of seconds{' >= 0' * at_least_zero}, got {value!r}",
              _SECONDS_FIX[key.rsplit(".", 1)[1]])
        return 0.0
    return float(value)


def _instrument_entries(c: _Collector, entries: dict[str, dict[str, Any]],
                        session: SessionSection | None, path: Path,
                        session_file: Path | None) -> dict[str, InstrumentEntry]:
    """The validated ``[instruments.NAME]`` entries; an entry without ``options`` takes those
    stored with its raw data in ``session_file``."""
    stored: dict[str, dict[str, Any]] | None = None  # read once, only when needed
    instruments: dict[str, InstrumentEntry] = {}
    for name, (cls, entry) in entries["instruments"].items():
        key = f"instruments.{name}"
        values = entry.get("options")
        if "options" not in entry and cls.Options is not None:
            if stored is None:
                stored = stored_options(session_file)
            values = stored.get(name)
            if values:
                log.info("%s: instruments.%s takes the options stored in %s", path, name,
                         session_file)
        opts = _options(c, cls.Options, values, f"{key}.options")
        given = entry.get("serial") or {}
        if not isinstance(given, Mapping):
            c.add(f"{key}.serial", f"must be a table, got {given!r}",
                  f"write `serial = {{ baudrate = {given!r} }}`" if isinstance(given, int)
                  else "write `serial = { baudrate = 9600 }`")
            given = {}
        serial = _options(c, SerialSettings, attrs.asdict(cls.serial) | dict(given),
                          f"{key}.serial")
        mnt = _options(c, MountingSection, entry.get("mounting"), f"{key}.mounting")
        port = entry.get("port", "")
        if not isinstance(port, str):
            c.add(f"{key}.port", f"must be a device path or pyserial URL, got {port!r}",
                  'write e.g. `port = "/dev/ttyUSB0"`')
            port = ""
        file_path = _recording(c, key, entry.get("file"), port, path)
        if session is not None and session.live and not port:
            c.add(key, "a live session needs a port for every instrument",
                  'add `port = "/dev/ttyUSB0"` (or a pyserial URL such as "socket://host:4001")')
        latency, offset = (_seconds(c, f"{key}.{k}", entry.get(k, 0.0), k == "latency_s")
                           for k in ("latency_s", "clock_offset_s"))
        per_stream = {}
        table = entry.get("stream_mounting") or {}
        if not isinstance(table, Mapping):
            c.add(f"{key}.stream_mounting", "must be a table of stream -> mounting",
                  "write e.g. `stream_mounting.inertial = {rotation_deg = [0, 0, 90]}`")
            table = {}
        for sname, values in table.items():
            m = _options(c, MountingSection, values, f"{key}.stream_mounting.{sname}")
            if m is not None:
                per_stream[sname] = m.mounting()
        if None not in (opts, serial, mnt) or (opts is None and cls.Options is None
                                               and serial is not None and mnt is not None):
            instruments[name] = InstrumentEntry(name, cls.name, cls, opts, port, serial,
                                                mnt.mounting(), latency, file_path, offset,
                                                per_stream)
            have = {s.name for s in instruments[name].create().streams}
            for sname in set(per_stream) - have:
                c.add(f"{key}.stream_mounting.{sname}", f"{cls.name} has no stream {sname!r}",
                      f"its streams: {', '.join(sorted(have))}")
    return instruments


def _step_entries(c: _Collector, entries: dict[str, dict[str, Any]],
                  instruments: dict[str, InstrumentEntry]) -> tuple[
        dict[str, str], dict[str, dict[str, StepEntry]], dict[str, tuple[str, ...]]]:
    """The validated calibration, source, filter and presenter entries: ``(kinds, steps,
    deps)`` with what each reference resolves to and the track inputs of each source/filter."""
    # what each reference resolves to: a stream kind, or "track"
    kinds: dict[str, str] = {}
    streams_of: dict[str, tuple] = {}  # the streams each instrument's options define
    for name, (cls, _) in entries["instruments"].items():
        streams_of[name] = (instruments[name].create().streams if name in instruments
                            else cls.streams)
        for s in streams_of[name]:
            kinds[f"{name}.{s.name}"] = s.kind
    track_names = set(entries["sources"]) | set(entries["filters"])
    for name in track_names:
        kinds[name] = "track"

    steps: dict[str, dict[str, StepEntry]] = {s: {} for s in SECTIONS if s != "instruments"}
    deps: dict[str, tuple[str, ...]] = {}
    for section in steps:
        for name, (cls, entry) in entries[section].items():
            key = f"{section}.{name}"
            opts = _options(c, cls.Options, entry.get("options"), f"{key}.options")
            inputs = _str_list(c, entry.get("inputs"), f"{key}.inputs")
            if section == "presenters" and "inputs" not in entry:
                inputs = ()  # a presenter without inputs sees every result
            else:
                _check_inputs(c, key, cls.inputs, inputs, kinds, streams_of)
            if section == "calibration" and any(kinds.get(i) == "track" for i in inputs):
                c.add(f"{key}.inputs", "calibration takes streams, not tracks",
                      "give `instrument.stream` names")
            cal = _str_list(c, entry.get("calibration"), f"{key}.calibration")
            for cname in cal:
                if cname not in entries["calibration"]:
                    c.add(f"{key}.calibration", f"no calibration named {cname!r}",
                          closest(cname, entries["calibration"]))
            window = entry.get("window_s")
            if window is not None and not (
                    isinstance(window, list) and len(window) == 2
                    and all(isinstance(v, int | float) for v in window) and window[0] < window[1]):
                c.add(f"{key}.window_s", f"must be [start_s, end_s] with start < end, got "
                      f"{window!r}", "write e.g. `window_s = [0, 60]` (session seconds)")
                window = None
            csession = entry.get("session", "")
            if not isinstance(csession, str):
                c.add(f"{key}.session", "must be a path to a calibration session file",
                      'write e.g. `session = "calibration.h5"`')
                csession = ""
            if opts is not None or cls.Options is None:
                steps[section][name] = StepEntry(
                    section, name, cls.name, cls, opts, inputs, cal, csession,
                    tuple(window) if window else None)
            if section in ("sources", "filters"):
                deps[name] = tuple(i for i in inputs if i in track_names)
    return kinds, steps, deps



def check_spec_text(text: str, path: Path, registry: Registry | None = None, *,
                    session: str | Path | None = None) -> tuple[Spec | None, list[Problem]]:
    registry = registry or default_registry()
    session_file = None if session is None else Path(session)
    c = _Collector(path, text)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        return None, [Problem(str(path), int(m.group(1)) if m else 1, "(syntax)",
                              f"not valid TOML: {exc}", "fix the syntax at that line")]

    version = doc.get("version")
    if version is None:
        c.add("version", "missing", f"add `version = {SPEC_VERSION}` at the top")
    elif isinstance(version, bool) or version != SPEC_VERSION:  # true == 1 in Python
        c.add("version", f"unsupported spec version {version!r}",
              f"this ns1002 reads version {SPEC_VERSION}; convert the spec or upgrade ns1002")
    extra = {k: v for k, v in registry.hooks.spec_sections().items() if k not in TOP_KEYS}
    for k in doc:
        if k in extra:  # a plugin's table, checked with the rest though only it reads it
            _options(c, extra[k], doc[k], k)
        elif k not in TOP_KEYS:
            c.add(k, "unknown top-level key", closest(k, (*TOP_KEYS, *extra)))

    session = _options(c, SessionSection, doc.get("session"), "session")
    if session_file is None and session is not None and session.input:
        session_file = expand_path(session.input, path.parent)
    site_doc = doc.get("site")
    points_doc = None
    if isinstance(site_doc, Mapping) and "known_points" in site_doc:
        site_doc = dict(site_doc)
        points_doc = site_doc.pop("known_points")
    site_sec = _options(c, SiteSection, site_doc, "site")
    known_points = _known_points(c, points_doc)

    entries = _plugin_entries(c, doc, registry)

    # names must be unique across sources and filters (they name tracks)
    for name in set(entries["sources"]) & set(entries["filters"]):
        c.add(f"filters.{name}", "a source has the same name", "rename one of them")

    instruments = _instrument_entries(c, entries, session, path, session_file)

    kinds, steps, deps = _step_entries(c, entries, instruments)

    order = _toposort(c, deps, {n: s for s in ("sources", "filters") for n in entries[s]})

    # the spec's [site] as a Site (radians from here on)
    site = None if site_sec is None else Site.from_attrs(attrs.asdict(site_sec), known_points)

    if c.problems:
        return None, c.problems
    spec = Spec(path, text, int(version), session, site, instruments, steps["calibration"],
                steps["sources"], steps["filters"], steps["presenters"], order, kinds,
                "site" in doc)
    return spec, []


def fits(kind: str, slot_kinds: tuple[str, ...]) -> bool:
    """Whether a stream of ``kind`` fits a slot taking ``slot_kinds``: a geodetic_position
    stream fits wherever a grid_position does (the pipeline projects it to the site's grid,
    :func:`ns1002_core.pipeline.project_geodetic`)."""
    return kind in slot_kinds or (kind == "geodetic_position" and "grid_position" in slot_kinds)


def assign_inputs(slots: tuple[Slot, ...], inputs: tuple[str, ...], kinds: Mapping[str, str]
                  ) -> tuple[dict[str, list[str]], list[tuple[str, str]]]:
    """Give each input reference to the first slot that accepts its kind and has room.

    Returns ``(slot name -> references, [(message, fix), ...] for what does not fit)``;
    references missing from ``kinds`` are left to the caller.
    """
    assigned: dict[str, list[str]] = {s.name: [] for s in slots}
    problems = []
    for ref in inputs:
        kind = kinds.get(ref)
        if kind is None:
            continue
        slot = next((s for s in slots if fits(kind, s.kinds)
                     and (s.max is None or len(assigned[s.name]) < s.max)), None)
        if slot is None:
            accepted = sorted({k for s in slots for k in s.kinds})
            problems.append((f"{ref!r} (a {kind}) is not accepted here",
                             f"this plugin takes {', '.join(accepted) or 'no inputs'}"
                             + (" (or that slot is full)" if kind in accepted else "")))
            continue
        assigned[slot.name].append(ref)
    for s in slots:
        if len(assigned[s.name]) < s.min:
            offers = [r for r, k in kinds.items() if fits(k, s.kinds)]
            problems.append((f"needs {s.min} input(s) of kind {'/'.join(s.kinds)} for "
                             f"{s.name!r}, got {len(assigned[s.name])}",
                             f"add one of: {', '.join(offers)}" if offers else
                             f"add an instrument that provides a {'/'.join(s.kinds)} stream"))
    return assigned, problems


def _check_inputs(c: _Collector, key: str, slots: tuple[Slot, ...], inputs: tuple[str, ...],
                  kinds: dict[str, str], streams_of: dict[str, tuple]) -> None:
    for ref in inputs:
        if ref in kinds:
            continue
        inst, _, stream = ref.partition(".")
        if inst in streams_of:
            have = [s.name for s in streams_of[inst]]
            c.add(f"{key}.inputs", f"instrument {inst!r} provides no stream {stream!r}",
                  f"its streams: {', '.join(have)}")
        else:
            c.add(f"{key}.inputs", f"{ref!r} is neither an instrument stream nor a source "
                  f"or filter", closest(ref, kinds))
    others = {r: k for r, k in kinds.items() if r != key.split(".", 1)[1]}  # not itself
    for message, fix in assign_inputs(slots, inputs, others)[1]:
        c.add(f"{key}.inputs", message, fix)


def _toposort(c: _Collector, deps: dict[str, tuple[str, ...]], section_of: dict[str, str]
              ) -> tuple[str, ...]:
    """Sources and filters in an order where every input is computed first; a cycle is a
    problem naming it ("a -> b -> a": a takes b as input), and the order is then empty."""
    sorter = graphlib.TopologicalSorter({n: [d for d in ds if d in deps]
                                         for n, ds in deps.items()})
    try:
        return tuple(sorter.static_order())
    except graphlib.CycleError as exc:
        cycle = list(reversed(exc.args[1]))  # graphlib lists each node before its dependant
        c.add(f"{section_of[cycle[0]]}.{cycle[0]}.inputs", "cycle: " + " -> ".join(cycle),
              "remove one of these inputs so results flow one way")
        return ()
