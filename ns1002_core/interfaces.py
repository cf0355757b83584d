"""The four plugin interfaces (and calibration), and the small types they exchange.

A plugin is a class deriving from one of :class:`Instrument`, :class:`PositionSource`,
:class:`Filter`, :class:`Presenter` or :class:`Calibration`, registered under an entry point
in the group ``ns1002.<kind>`` (``instruments``, ``positioning``, ``filters``, ``presenters``,
``calibration``). Its class attributes describe it without running it; its ``Options`` attrs
class (see :mod:`ns1002_core.options`) declares its options.

Data flow of a run::

    /raw bytes --Instrument.decoder()--> records --timebase--> streams
    streams --Calibration.calibrate()--> CalibrationResult
    streams + calibration --PositionSource.compute()--> Track
    tracks + streams (+ sources, to restart) --Filter.fuse()--> FusedResult
    everything --Presenter.present()--> files
"""

from __future__ import annotations

import abc
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Literal, Protocol

import attrs
import numpy as np

from ns1002_core.errors import SessionError
from ns1002_core.options import rule
from ns1002_core.streams import Records, StreamSpec
from ns1002_core.track import FusedResult, Track

Phase = Literal["open", "start", "stop"]


# --- serial instruments ------------------------------------------------------------------

@attrs.frozen
class SerialSettings:
    """Port settings, with pyserial's names and meanings, in the ranges a UART takes
    (pyserial: FIVEBITS..EIGHTBITS; STOPBITS_ONE, _ONE_POINT_FIVE, _TWO)."""

    baudrate: int = attrs.field(default=9600, validator=rule(
        lambda v: 0 < v <= 12_000_000, "a positive rate up to 12000000",
        "give the device's rate, e.g. 9600 or 38400"))
    bytesize: int = attrs.field(default=8, validator=rule(
        lambda v: v in (5, 6, 7, 8), "5, 6, 7 or 8", "most devices use 8"))
    parity: Literal["N", "E", "O", "M", "S"] = "N"
    stopbits: float = attrs.field(default=1, validator=rule(
        lambda v: v in (1, 1.5, 2), "1, 1.5 or 2", "most devices use 1"))
    xonxoff: bool = False
    rtscts: bool = False
    dsrdtr: bool = False

    def pyserial_kwargs(self) -> dict[str, Any]:
        return attrs.asdict(self)


@attrs.frozen
class Command:
    """One step of an instrument's open/start/stop sequence.

    ``send`` goes to the device as is. If ``expect`` is given it is a regular expression (on
    bytes) the reply must match within ``timeout_s``; the step is tried ``retries`` times.
    ``flush_input`` discards pending input first (needed when the unit may be streaming).
    """

    send: bytes
    expect: bytes | None = None
    timeout_s: float = 1.0
    retries: int = 3
    flush_input: bool = False
    doc: str = ""


@attrs.define
class DecodeCounters:
    """What a decoder has seen so far. ``gaps`` counts dropped records detected from the
    device's own counter or timer; ``per_stream`` counts records per stream.
    ``bytes_skipped`` is what is not a well-formed record (garbage, corruption);
    ``bytes_not_routed`` counts well-formed messages the driver has no stream for (e.g.
    NMEA GSV), so they do not read as corruption; ``bad_records`` counts well-formed records
    dropped for an impossible value (a checksum-valid ``1e999``, a count beyond 64 bits, a
    course outside 0-360 deg, a value out of the device's range)."""

    bytes_in: int = 0
    records: int = 0
    bad_checksums: int = 0
    resyncs: int = 0
    bytes_skipped: int = 0
    gaps: int = 0
    bad_records: int = 0
    per_stream: dict[str, int] = attrs.field(factory=dict)
    bytes_not_routed: int = 0

    def as_dict(self) -> dict[str, Any]:
        return attrs.asdict(self)


class Decoder(abc.ABC):
    """Incremental decoder: bytes in, in any chunking; records out.

    Subclasses implement :meth:`parse`. The base keeps the unconsumed tail for the next
    chunk, so a record split across chunks is never lost, and keeps absolute byte offsets.
    A decoder never raises on bad bytes: it skips and counts them. A record with an
    infinite value is dropped here, for every driver, and counted in ``bad_records``
    (NaN stays: it means "not sent").
    """

    def __init__(self, instrument: Instrument):
        self.instrument = instrument
        self.counters = DecodeCounters()
        self._tail = b""
        self._offset = 0  # absolute offset of self._tail[0] in the raw stream

    @abc.abstractmethod
    def parse(self, buf: bytes, offset: int, final: bool) -> tuple[dict[str, Records], int]:
        """Decode complete records from ``buf``.

        buf : the unconsumed tail followed by the new bytes
        offset : absolute offset of ``buf[0]`` in the instrument's byte stream
        final : True at the end of the stream (no more bytes will come)

        Returns ``(records by stream name, number of bytes consumed)``. Every record set has
        a ``byte_end`` column (absolute offsets). Bytes consumed without yielding a record
        must be counted in ``self.counters`` (``bytes_skipped``, ``bad_checksums``,
        ``resyncs``).
        """

    def feed(self, data: bytes) -> dict[str, Records]:
        self.counters.bytes_in += len(data)
        buf = self._tail + bytes(data) if self._tail else bytes(data)
        return self._run(buf, final=False)

    def finish(self) -> dict[str, Records]:
        """Flush at end of stream; an incomplete tail is counted as skipped bytes."""
        out = self._run(self._tail, final=True)
        if self._tail:
            self.counters.bytes_skipped += len(self._tail)
            self._offset += len(self._tail)
            self._tail = b""
        return out

    def _run(self, buf: bytes, final: bool) -> dict[str, Records]:
        out, consumed = self.parse(buf, self._offset, final)
        self._tail = buf[consumed:]
        self._offset += consumed
        for name, recs in list(out.items()):
            inf = _infinite_rows(recs)
            if inf.any():
                self.counters.bad_records += int(inf.sum())
                out[name] = recs = {k: v[~inf] for k, v in recs.items()}
                if inf.all():
                    del out[name]
                    continue
            n = len(recs["byte_end"])
            self.counters.records += n
            self.counters.per_stream[name] = self.counters.per_stream.get(name, 0) + n
        return out


def _infinite_rows(recs: Records) -> np.ndarray:
    """Rows with +-inf in any float column."""
    n = len(recs["byte_end"])
    bad = np.zeros(n, bool)
    for v in recs.values():
        if v.dtype.kind == "f" and len(v) == n:
            bad |= np.isinf(v).reshape(n, -1).any(axis=1) if v.ndim > 1 else np.isinf(v)
    return bad


@attrs.frozen
class Encoded:
    """Bytes a device sends for a run of records: ``ends[i]`` is the offset just after record i."""

    data: bytes
    ends: np.ndarray


class Emulator(abc.ABC):
    """A device in software: it answers commands and streams bytes like the real one.

    The live-recording tools run emulators behind pseudo-terminals; tests talk to them with
    pyserial. Time is the emulated device's time in seconds since the emulator started.
    """

    @abc.abstractmethod
    def handle(self, data: bytes) -> bytes:
        """Bytes received from the host; returns the immediate reply (may be empty)."""

    @abc.abstractmethod
    def poll(self, t_s: float) -> bytes:
        """Bytes the device sends on its own between the previous call and time ``t_s``."""


# --- sensor models (the simulator's side of an instrument) ---------------------------------

@attrs.frozen
class StreamOut:
    """One stream a sensor model measured: its columns and when each record was taken."""

    values: dict[str, np.ndarray]   # columns of the stream (SI)
    t_sample_s: np.ndarray          # session time of the measurement
    t_emit_s: np.ndarray            # session time the record starts to leave the device


@attrs.frozen
class SensorOutput:
    """What a sensor model returns: per stream (a device whose packets carry several streams
    returns one entry with all their columns), and the drawn error parameters (written to
    the session's ``/truth/errors/<instrument>``)."""

    streams: dict[str, StreamOut]
    params: dict[str, Any]


class SimulatedTruth(Protocol):
    """What a sensor model may read of the simulator's truth
    (:class:`ns1002_core.sim.trajectory.Trajectory`; docs/scenarios.md)."""

    t_end_s: float
    start_enu_m: np.ndarray
    scenario: Any   # .site: latitude_deg, declination_deg, convergence_deg, utc_start, ...

    def state(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """Body state at the session times ``t_s``: enu_m, vel_enu_mps, c_nb, omega_b_radps,
        f_b_mps2, att_rpy_rad, distance_m, ... (docs/scenarios.md)."""

    def omega_dot(self, t_s: np.ndarray) -> np.ndarray:
        """Angular acceleration (n, 3), rad/s^2."""

    def magnetic_deflection_rad(self, enu_m: np.ndarray) -> np.ndarray:
        """Turn (n,) of the sensed magnetic north, rad clockwise, at local ENU offsets
        ``enu_m`` (n, 3) by the iron along the route (manhole rings, reinforcement, cast iron;
        the scenario's ``[magnetic]``, docs/scenarios.md); zeros where it models none."""


class SimulatedInstrument(Protocol):
    """The scenario's entry of the instrument being simulated."""

    name: str
    plugin: str
    mounting: Mounting


@attrs.frozen
class SensorModel:
    """An instrument's error model for the simulator: ``Errors`` is an attrs options class
    (the scenario's ``[instruments.X.errors]``), ``simulate(truth, instrument, errors, rng)``
    returns a :class:`SensorOutput` whose streams the driver's ``encode`` turns into bytes.
    Randomness comes only from ``rng``. A driver ships it as ``sensor_model``."""

    Errors: type
    simulate: Any   # (SimulatedTruth, SimulatedInstrument, Errors, Generator) -> SensorOutput


class Instrument(abc.ABC):
    """A driver for one kind of device.

    Class attributes: ``name`` (the entry point name), ``description``, ``serial`` (default
    :class:`SerialSettings`), ``streams`` (the :class:`StreamSpec` it produces), ``Options``
    (an attrs class or None), ``sensor_model`` (its :class:`SensorModel` for the simulator,
    or None). An instance holds its options.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    serial: ClassVar[SerialSettings] = SerialSettings()
    streams: ClassVar[tuple[StreamSpec, ...]] = ()
    Options: ClassVar[type | None] = None
    sensor_model: ClassVar[SensorModel | None] = None

    def __init__(self, options: Any = None):
        if options is None and self.Options is not None:
            options = self.Options()
        self.options = options

    def stream(self, name: str) -> StreamSpec:
        for s in self.streams:
            if s.name == name:
                return s
        raise KeyError(f"{self.name} has no stream {name!r}; it has "
                       f"{', '.join(s.name for s in self.streams)}")

    def commands(self, phase: Phase) -> Sequence[Command]:
        """The commands sent when the port is opened, when recording starts and when it
        stops. Devices that talk as soon as powered return ``()``."""
        return ()

    def polling(self) -> tuple[bytes, float] | None:
        """For devices that only answer polls: the bytes the recorder sends, and how often
        (s). Devices that talk on their own return None."""
        return None

    def configured(self, replies: Sequence[bytes]) -> Instrument:
        """This driver as the unit reported itself in reply to the "open" sequence (e.g. gains
        read from its EEPROM). The recorder stores the returned driver's options with the raw
        data, so decoding later uses them."""
        return self

    def clock_wrap_s(self, stream: str) -> float | None:
        """The period (s) after which the device time of ``stream`` wraps (a 16-bit timer:
        65536 ticks), or None. The decoder unwraps assuming less than one wrap between
        records; the time base restores the wraps a gap hid, from the reception times."""
        return None

    @abc.abstractmethod
    def decoder(self) -> Decoder:
        """A fresh incremental decoder for this device's byte stream."""

    @abc.abstractmethod
    def encode(self, stream: str, records: Records) -> Encoded:
        """The exact bytes the device sends for ``records`` of ``stream`` (for emulation)."""

    def example(self, rng: np.random.Generator, n: int = 50) -> dict[str, Records]:
        """Valid records per stream (without ``byte_end``), for conformance tests and docs.

        Drivers implement it so :func:`ns1002_core.testing.check_instrument` can exercise
        their encoder and decoder."""
        raise NotImplementedError(f"{self.name} provides no example records")

    # File importers (logs, bags, CSV) also implement:
    #     def read_file(self, path: Path) -> dict[str, Records]
    # returning records that already carry ``t_s`` (session seconds).

    def emulator(self, **kwargs: Any) -> Emulator:
        """An emulator of this device; see the driver's docs for its arguments."""
        raise NotImplementedError(f"{self.name} has no emulator")


# --- processing ----------------------------------------------------------------------------

@attrs.frozen
class Slot:
    """An input a processing plugin accepts: a name, the kinds that fit it ("track" for a
    position source's or filter's output, or a stream kind), and how many."""

    name: str
    kinds: tuple[str, ...]
    min: int = 1
    max: int | None = 1
    doc: str = ""


@attrs.frozen
class Mounting:
    """Sensor-to-body rotation (Z-Y-X Euler angles roll, pitch, yaw, rad) and lever arm (m,
    body frame, from the body origin to the sensor)."""

    rotation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def body_from_sensor(self) -> np.ndarray:
        """Rotation matrix C_bs (3, 3) taking sensor-frame vectors to the body frame
        (Titterton & Weston, Strapdown Inertial Navigation, eq. 3.47, Z-Y-X order)."""
        from ns1002_core.nav.rotation import dcm_from_euler

        return dcm_from_euler(*self.rotation_rad)


@attrs.frozen(eq=False)
class StreamInput:
    """A decoded stream handed to a processing plugin, with its instrument's facts."""

    ref: str                    # "instrument.stream"
    spec: StreamSpec
    records: Records            # includes t_s (session time) and t_rx_s
    mounting: Mounting
    instrument: str             # plugin name of the instrument
    attrs: Mapping[str, Any] = attrs.field(factory=dict)


def _one_when(point: KnownPoint, attribute: Any, value: Any) -> None:
    given = [n for n in ("t_s", "at", "distance_m") if getattr(point, n) is not None]
    if len(given) != 1:
        raise ValueError(f"known point {point.name!r}: give exactly one of t_s, at or "
                         f"distance_m, got {', '.join(given) or 'none'}")
    if point.at is not None and point.at != "end":
        raise ValueError(f"known point {point.name!r}: at = {point.at!r}; the only "
                         f"named moment is 'end' (stopped at the end of the session)")


@attrs.frozen
class KnownPoint:
    """A surveyed point the vehicle passes: a manhole, a marker (a position fix).

    enu_m : grid E, N, U (m) in the site's CRS; sigma_m : 1-sigma per horizontal axis of
    its survey; sigma_u_m : of its height (None: the height is not used). When: exactly one
    of ``t_s`` (session time), ``at = "end"`` (when the vehicle has stopped at the end of
    the session: the end manhole) or ``distance_m`` (chainage along the route from the start).
    """

    name: str
    enu_m: tuple[float, float, float] = attrs.field(converter=lambda v: tuple(map(float, v)))
    sigma_m: float = attrs.field(converter=float)
    sigma_u_m: float | None = None
    t_s: float | None = None
    at: str | None = None
    distance_m: float | None = attrs.field(default=None, validator=_one_when)


@attrs.frozen
class Site:
    """Where the session happens: the grid of all E/N/U output, the start point and what
    the operator typed in about it (survey sigmas, a start heading, known points)."""

    crs: str = "local"
    start_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    latitude_rad: float | None = None
    height_m: float = 0.0
    start_heading_rad: float | None = None
    start_sigma_m: float | None = None            # 1-sigma per horizontal axis of the start
    start_heading_sigma_rad: float | None = None  # of a typed-in start heading
    known_points: tuple[KnownPoint, ...] = ()

    @classmethod
    def from_attrs(cls, values: Mapping[str, Any], known_points: tuple[KnownPoint, ...]
                   | None = None, where: Any = "session") -> Site:
        """The one builder of a site: from the ``[site]`` keys in degrees, as a spec's
        ``[site]`` writes them and a session's ``/session`` attributes store them
        (:meth:`as_attrs`); the degrees end here. ``known_points``: already read (a spec's
        tables), else the ``known_points`` JSON of ``values``."""
        def rad(key: str) -> float | None:
            v = values.get(key)
            return None if v is None else math.radians(float(v))

        start = values.get("start_enu_m")
        if start is None:
            start = [values.get(k, 0.0) for k in ("start_e_m", "start_n_m", "start_u_m")]
        sigma = values.get("start_sigma_m")
        if known_points is None:
            known_points = known_points_of(values.get("known_points"), where)
        return cls(str(values.get("crs", "local")),
                   tuple(float(x) for x in np.asarray(start, float)), rad("latitude_deg"),
                   float(values.get("height_m", 0.0)), rad("start_heading_deg"),
                   None if sigma is None else float(sigma), rad("start_heading_sigma_deg"),
                   tuple(known_points))

    def as_attrs(self) -> dict[str, Any]:
        """The one writer: the site as ``/session`` attributes (degrees, docs/session-format.md)
        that :meth:`from_attrs` reads back; what is unknown is left out."""
        out: dict[str, Any] = {"crs": self.crs, "height_m": float(self.height_m),
                               "start_enu_m": np.asarray(self.start_enu_m, float)}
        for key, value in (("latitude_deg", self.latitude_rad),
                           ("start_heading_deg", self.start_heading_rad),
                           ("start_heading_sigma_deg", self.start_heading_sigma_rad)):
            if value is not None:
                out[key] = math.degrees(value)
        if self.start_sigma_m is not None:
            out["start_sigma_m"] = float(self.start_sigma_m)
        if self.known_points:
            out["known_points"] = known_points_json(self.known_points)
        return out


def known_points_json(points: Sequence[KnownPoint]) -> str:
    """The one writer of the ``known_points`` session attribute, which
    :func:`known_points_of` reads."""
    return json.dumps([{"name": p.name, "e_m": p.enu_m[0], "n_m": p.enu_m[1], "u_m": p.enu_m[2],
                        "sigma_m": p.sigma_m} | {k: getattr(p, k) for k in (
                            "sigma_u_m", "t_s", "at", "distance_m") if getattr(p, k) is not None}
                       for p in points])


def known_points_of(text: str | None, where: Any = "session") -> tuple[KnownPoint, ...]:
    """The ``known_points`` session attribute (a JSON list of objects ``{"name", "e_m",
    "n_m", "u_m", "sigma_m", "sigma_u_m"?, "t_s"? | "at"? | "distance_m"?}``)."""
    if text is None or text == "":
        return ()
    try:
        items = json.loads(str(text))
        return tuple(KnownPoint(str(p.get("name", f"point {i}")),
                                (p["e_m"], p["n_m"], p.get("u_m", 0.0)), p["sigma_m"],
                                p.get("sigma_u_m"), p.get("t_s"), p.get("at"),
                                p.get("distance_m")) for i, p in enumerate(items))
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise SessionError(f"{where}: /session attribute known_points is not a JSON list of "
                           f"points with e_m, n_m, sigma_m and one of t_s/at/distance_m: "
                           f"{exc}; rewrite it (docs/session-format.md)") from None


@attrs.frozen(eq=False)
class CalibrationResult:
    """Named values (arrays or numbers, each ``(value, unit)``) and free-form facts."""

    values: dict[str, tuple[Any, str]]
    attrs: dict[str, Any] = attrs.field(factory=dict)

    def __getitem__(self, name: str) -> Any:
        return self.values[name][0]


@attrs.frozen(eq=False)
class Context:
    """Everything a processing plugin gets.

    inputs : slot name -> list of :class:`StreamInput` or :class:`Track`
    calibration : calibration name -> :class:`CalibrationResult`
    site : the session's :class:`Site`
    sources : for filters, source name -> (PositionSource instance, its Context), so a filter
        can restart a source from a fused state (Kalman methods 2 and 3)
    tracks, fused : results computed so far (presenters see all of them)
    out_dir : where presenters write files (None: in-memory only)
    session_path : the (raw) session file, for presenters that read more of it (read-only)
    results_path : the run's results file (decoded streams, tracks; links the session)
    spec_path : the spec file, so files its options name are found beside it
    spill : for filters under ``ns1002 run``, ``spill(key, array, unit)`` stores one of the
        result's extras in the results file now and returns it as a column read from there, to
        put in ``extras`` instead, so a long run's per-epoch arrays need not stay in memory
        together (docs/batch.md#memory); None (tests, the Python API): keep the arrays
    """

    inputs: Mapping[str, Sequence[Any]] = attrs.field(factory=dict)
    calibration: Mapping[str, CalibrationResult] = attrs.field(factory=dict)
    site: Site = Site()
    sources: Mapping[str, tuple[Any, Context]] = attrs.field(factory=dict)
    tracks: Mapping[str, Track] = attrs.field(factory=dict)
    fused: Mapping[str, FusedResult] = attrs.field(factory=dict)
    out_dir: Path | None = None
    session_path: Path | None = None
    name: str = ""
    spec_path: Path | None = None
    results_path: Path | None = None
    spill: Any = None

    def one(self, slot: str) -> Any:
        """The single input given for ``slot`` (or None when the optional slot is empty)."""
        items = self.inputs.get(slot, ())
        return items[0] if items else None

    def find_calibration(self, value: str, names: tuple[str, ...] = ()
                         ) -> CalibrationResult | None:
        """The calibration result named in ``names`` (or, if none are, any) that has ``value``."""
        items = [self.calibration[k] for k in names if k in self.calibration] if names \
            else list(self.calibration.values())
        found = [c for c in items if value in c.values]
        return found[0] if found else None

    def gravity_mps2(self, override_mps2: float | None = None) -> float:
        """The gravity a plugin uses: the override, else normal gravity at the site (WGS 84)."""
        from ns1002_core.nav.gravity import normal_gravity

        if override_mps2 is not None:
            return float(override_mps2)
        if self.site.latitude_rad is None:
            raise ValueError("normal gravity needs the site latitude: set `latitude_deg` in the "
                             "spec's [site] (or a CRS it can be derived from), or give the "
                             "plugin option `gravity_mps2`")
        return normal_gravity(self.site.latitude_rad, self.site.height_m)


class _Processing(abc.ABC):  # noqa: B024 (the subclasses declare the abstract step)
    """Common shape of calibration, positioning, filter and presenter plugins."""

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    inputs: ClassVar[tuple[Slot, ...]] = ()
    Options: ClassVar[type | None] = None

    def __init__(self, options: Any = None):
        if options is None and self.Options is not None:
            options = self.Options()
        self.options = options


class Calibration(_Processing):
    """Static or reference data -> calibration values (biases, deviation tables, noise)."""

    @abc.abstractmethod
    def calibrate(self, ctx: Context) -> CalibrationResult: ...


class Propagator(Protocol):
    """A source that runs step by step and can be restarted from a fused state.

    Filters that feed their estimate back into a source (Kalman methods 2 and 3) use it.
    """

    t_s: float  # time of the current state, session seconds

    def advance(self, t_end_s: float) -> Track:
        """Run on to ``t_end_s``; returns the epochs with ``t_s < t <= t_end_s``."""
        ...

    def reset(self, t_s: float, enu_m: np.ndarray, cov_enu_m2: np.ndarray,
              vel_enu_mps: np.ndarray | None = None) -> None:
        """Restart from a fused position (and velocity) at ``t_s``; attitude is kept."""
        ...


class LiveSource(Protocol):
    """The causal form of a position source or filter, run while recording.

    It is built from a :class:`Context` whose inputs carry the instruments' facts (spec,
    mounting) but whose records may be empty: records arrive later, in time order per input,
    through :meth:`update`. Nothing may look ahead.
    """

    def update(self, ref: str, records: Any) -> Track | None:
        """New input for the slot item ``ref``: an ``"instrument.stream"`` reference with a
        batch of its records (columnar, with ``t_s``), or a source's name with a
        :class:`Track` of its new epochs. Returns the epochs this input completed (a Track,
        possibly empty) or None when it changed nothing."""
        ...


class PositionSource(_Processing):
    """Synchronised streams + calibration + options -> a :class:`Track`."""

    @abc.abstractmethod
    def compute(self, ctx: Context) -> Track: ...

    def propagator(self, ctx: Context) -> Propagator:
        """A restartable, step-by-step form of :meth:`compute` (optional)."""
        raise NotImplementedError(f"{self.name} cannot be restarted")

    def live(self, ctx: Context) -> LiveSource:
        """A causal form of :meth:`compute` for live processing (optional); it must share
        the plugin's numerics, so batch and live give the same positions."""
        raise NotImplementedError(f"{self.name} has no live (causal) form")


class Filter(_Processing):
    """One or more tracks and/or streams -> a :class:`FusedResult`."""

    @abc.abstractmethod
    def fuse(self, ctx: Context) -> FusedResult: ...

    def live(self, ctx: Context) -> LiveSource:
        """A causal form of :meth:`fuse` (optional): tracks' new epochs in, filtered epochs
        out (:meth:`LiveSource.update` gets the source name and a Track)."""
        raise NotImplementedError(f"{self.name} has no live (causal) form")


class LivePresenter(Protocol):
    """A presenter's live form (``ns1002 live``): new epochs of the shown track in, events to
    tell now out (``kind``, ``t_s``, ``describe()``); optional ``line()`` for the view."""

    def update(self, track: Track) -> Sequence[Any]: ...


class Presenter(_Processing):
    """A session's results -> files (returned) or screens."""

    @abc.abstractmethod
    def present(self, ctx: Context) -> list[Path]: ...

    def live(self, ctx: Context) -> LivePresenter:
        """A live form (optional): built from a Context with the site and ``spec_path``."""
        raise NotImplementedError(f"{self.name} has no live form")


#: entry-point kind -> base class
KIND_BASES: dict[str, type] = {
    "instruments": Instrument,
    "calibration": Calibration,
    "positioning": PositionSource,
    "filters": Filter,
    "presenters": Presenter,
}
