"""Recorded NMEA 0183 text files (gpsd-style logs) into heading, position, distance and
attitude streams.

The log is framed like a live stream (:mod:`._nmea`: comment lines starting with ``#``,
binary junk and broken sentences are skipped and counted) and each sentence is routed:

=================  =========================================  =====================
stream (kind)      sentences                                  decoded as in
=================  =========================================  =====================
heading            HDM, HDG (magnetic)                        azimuth1000
heading_true       HDT, THS (true)                            azimuth1000
grid               LLK, LLQ                                   gps500
geodetic           GGA, RMC, GLL                              gps500
distance           VLW                                        odometer
attitude           PASHR (heading, roll, pitch), XDR angles   here
course             VTG (course and speed over ground)         here
water_speed        VHW (speed through water, headings)        here (kind velocity)
rate_of_turn       ROT                                        here
=================  =========================================  =====================

Every record carries the sentence's ``talker`` (``b"GP"``, ``b"HC"``; a proprietary
``$P...`` sentence gives its first two letters). The ``talkers`` option keeps only the
sentences of the given talkers (proprietary ones always pass), so two compasses in one log
are two instruments of one file, each with its own heading stream. Sentences dropped by the
filter count as not routed (``bytes_not_routed``), as do sentences of no stream.

Plausibility (counted in ``bad_records``, the sentence then gives no record): VTG and VHW
courses, headings outside 0-360 deg and negative speeds; a ROT marked invalid (``V``) is
simply not used. VTG comes in two layouts, NMEA 2.3+ with the unit letters
(``054.7,T,034.4,M,005.5,N,010.2,K,A``) and the old one without (``054.7,034.4,005.5,010.2``);
both are read. A speed missing in knots is taken from km/h.

:meth:`NmeaLog.read_file` times every sentence from the receiver's own UTC: the sentences
that carry a time (GGA, RMC, GLL, ZDA, LLK, LLQ; dates from RMC/ZDA/LLK) are anchors, and a
sentence between two anchors gets the time linearly interpolated by byte position (the
log was written at a constant baud rate, so bytes are a clock between fixes). ``t_s`` is
seconds since the first anchor; before the first and after the last anchor the mean
bytes-per-second of the log extrapolates. With no timed sentence at all the nominal
``baudrate`` (10 bits per byte, 8N1) is the clock.

XDR angle transducers (type ``A``, unit ``D``) named in ``xdr_roll_names`` /
``xdr_pitch_names`` give roll / pitch (``yaw_rad`` NaN), with the sender's sign [?]: B&G's
``HEEL`` is taken as roll, starboard down positive, ``TRIM`` as pitch, bow up positive.
PASHR (``$PASHR,hhmmss.sss,hhh.hh,T,rrr.rr,ppp.pp,...``) gives true heading, roll and pitch.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, ClassVar, Literal

import attrs
import numpy as np

from ns1002_core.interfaces import Emulator, Encoded, Instrument, SerialSettings
from ns1002_core.options import option
from ns1002_core.streams import Column, Records, StreamSpec, concat

from . import _nmea
from ._emulate import StreamEmulator, encode_timed
from .azimuth1000 import HEADING_COLUMNS, heading_bodies, heading_records
from .gps500 import (
    GEODETIC_COLUMNS,
    GRID_COLUMNS,
    KNOT_MPS,
    GnssParser,
    geodetic_bodies,
    grid_bodies,
)
from .odometer import DISTANCE_COLUMNS, NMI_M, VlwParser

log = logging.getLogger(__name__)

PASHR, XDR = 0, 1

ATTITUDE_COLUMNS = (
    Column("roll_rad", "float64", "rad", "roll, right side down positive (NaN: not sent)"),
    Column("pitch_rad", "float64", "rad", "pitch, nose up positive (NaN: not sent)"),
    Column("yaw_rad", "float64", "rad", "true heading (PASHR; NaN for XDR)"),
    Column("t_dev_s", "float64", "s", "PASHR UTC time of day (NaN for XDR)"),
    Column("sentence", "uint8", "", "0 PASHR, 1 XDR"),
)


TALKER = Column("talker", "S2", "", "talker ID of the sentence (proprietary: first 2 letters)")
KMH_MPS = 1.0 / 3.6
DEG_PER_MIN_RADPS = np.pi / 180.0 / 60.0

COURSE_COLUMNS = (
    Column("course_rad", "float64", "rad", "course over ground, true (NaN: not sent)"),
    Column("course_magnetic_rad", "float64", "rad", "course over ground, magnetic (NaN: "
           "not sent)"),
    Column("speed_mps", "float64", "m/s", "speed over ground"),
)
WATER_COLUMNS = (
    Column("vel_body_mps", "float64", "m/s", "(speed through water, 0, 0): along the keel; "
           "leeway and current are not known to the log", (3,)),
    Column("heading_rad", "float64", "rad", "heading, true (NaN: not sent)"),
    Column("heading_magnetic_rad", "float64", "rad", "heading, magnetic (NaN: not sent)"),
    Column("speed_mps", "float64", "m/s", "speed through water"),
)
ROT_COLUMNS = (
    Column("rate_radps", "float64", "rad/s", "rate of turn, positive when the bow turns to "
           "starboard (clockwise seen from above)"),
)


@attrs.frozen
class Options:
    talkers: tuple[str, ...] = option(
        (), doc="keep only sentences of these talker IDs, e.g. ['HC'] (proprietary $P "
        "sentences always pass); empty: all")
    date_order: Literal["mmddyy", "ddmmyy"] = option(
        "mmddyy", doc="LLK/LLQ date order (see gps500)")
    detect_date_order: bool = option(True, doc="switch the LLK/LLQ date order as gps500 does "
                                     "(the first date, or 3 in a row once learned)")
    no_fix: Literal["keep", "drop"] = option("keep", doc="position sentences with empty "
                                             "coordinates: keep as NaN records, or drop")
    vlw_field: Literal["auto", "water_total", "water_trip", "ground_total", "ground_trip"] = \
        option("auto", doc="which VLW distance is the distance stream (see odometer)")
    xdr_roll_names: tuple[str, ...] = option(("HEEL", "ROLL"), doc="XDR angle names read as "
                                             "roll")
    xdr_pitch_names: tuple[str, ...] = option(("TRIM", "PTCH", "PITCH"), doc="XDR angle names "
                                              "read as pitch")
    baudrate: int = option(4800, unit="bit/s", doc="clock of last resort: a log without any "
                           "timed sentence is timed at this rate", validator=attrs.validators.gt(0))
    require_checksum: bool = option(True, doc="drop sentences without *hh")
    max_length: int = option(0, unit="byte", doc="longest sentence accepted; 0 (default) "
                             "for no limit, as real receivers exceed NMEA's 82 (e.g. "
                             "high-precision GGA of 92)")


def plausible_attitude(roll_deg: np.ndarray, pitch_deg: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles can be: roll within +-180 deg, pitch within +-90 deg (a pitch of
    171 deg, as tnt-revolution.log's XDR sends, is a misread field, not an attitude). A NaN
    (not sent) is plausible."""
    return ~(np.abs(roll_deg) > 180.0) & ~(np.abs(pitch_deg) > 90.0)


def attitude_records(fr: _nmea.Frames, roll_names, pitch_names
                     ) -> tuple[Records, np.ndarray, int]:
    """PASHR and XDR attitude: (records, frames used, implausible frames dropped)."""
    parts, used, bad = [], [], 0
    idx = fr.select(b"PASHR")
    if len(idx):
        f = fr.fields(idx, 5)
        yaw, roll, pitch = (_nmea.to_float(f[:, k]) for k in (1, 3, 4))
        sent = np.isfinite(roll) & np.isfinite(pitch)
        ok = sent & plausible_attitude(roll, pitch)
        bad += int(np.count_nonzero(sent & ~ok))
        keep = np.flatnonzero(ok)
        parts.append({"roll_rad": np.deg2rad(roll[keep]), "pitch_rad": np.deg2rad(pitch[keep]),
                      "yaw_rad": np.deg2rad(yaw[keep]),
                      "t_dev_s": _nmea.hms_to_s(f[keep, 0]),
                      "sentence": np.full(len(keep), PASHR, np.uint8),
                      "byte_end": fr.byte_end(idx[keep]),
                      "byte_start": fr.byte_start(idx[keep])})
        used.append(idx[keep])
    idx = fr.select(b"XDR")
    if len(idx):
        groups = 8
        f = fr.fields(idx, 4 * groups).reshape(len(idx), groups, 4)  # type, value, unit, name
        angle = (f[:, :, 0] == b"A") & (f[:, :, 2] == b"D")
        value = _nmea.to_float(f[:, :, 1].reshape(-1)).reshape(len(idx), groups)
        out = []
        for names in (roll_names, pitch_names):
            hit = angle & np.isin(f[:, :, 3], np.array([n.encode() for n in names], "S"))
            hit &= np.isfinite(value)
            first = np.argmax(hit, axis=1)
            out.append(np.where(hit.any(axis=1), value[np.arange(len(idx)), first], np.nan))
        roll, pitch = out
        sent = np.isfinite(roll) | np.isfinite(pitch)
        ok = sent & plausible_attitude(roll, pitch)
        bad += int(np.count_nonzero(sent & ~ok))
        keep = np.flatnonzero(ok)
        n = len(keep)
        parts.append({"roll_rad": np.deg2rad(roll[keep]), "pitch_rad": np.deg2rad(pitch[keep]),
                      "yaw_rad": np.full(n, np.nan), "t_dev_s": np.full(n, np.nan),
                      "sentence": np.full(n, XDR, np.uint8), "byte_end": fr.byte_end(idx[keep]),
                      "byte_start": fr.byte_start(idx[keep])})
        used.append(idx[keep])
    return _nmea.merge(parts), np.concatenate(used) if used else np.zeros(0, np.int64), bad


def _speed(knots: np.ndarray, kmh: np.ndarray) -> np.ndarray:
    kn = _nmea.to_float(knots) * KNOT_MPS
    return np.where(np.isfinite(kn), kn, _nmea.to_float(kmh) * KMH_MPS)


def _angle_ok(deg: np.ndarray) -> np.ndarray:
    """NaN (not sent) or within 0..360 deg."""
    return ~np.isfinite(deg) | ((deg >= 0) & (deg <= 360))


def course_records(fr: _nmea.Frames) -> tuple[Records, np.ndarray, int]:
    """VTG: (records, frames used, implausible count); both layouts (module docstring)."""
    idx = fr.select(b"VTG")
    if not len(idx):
        return {}, np.zeros(0, np.int64), 0
    f = fr.fields(idx, 9)
    new = f[:, 1] == b"T"  # NMEA 2.3+: course,T,course,M,knots,N,kmh,K[,mode]
    true = _nmea.to_float(f[:, 0])  # first in both forms
    mag = _nmea.to_float(np.where(new, f[:, 2], f[:, 1]))
    speed = _speed(np.where(new, f[:, 4], f[:, 2]), np.where(new, f[:, 6], f[:, 3]))
    sent = np.isfinite(true) | np.isfinite(mag) | np.isfinite(speed)
    plausible = _angle_ok(true) & _angle_ok(mag) & (~np.isfinite(speed) | (speed >= 0))
    # FAA mode N: "data not valid" (NMEA 2.3)
    valid = np.where(new, f[:, 8] != b"N", True)
    keep = np.flatnonzero(sent & plausible & valid)
    return ({"course_rad": np.deg2rad(true[keep]), "course_magnetic_rad": np.deg2rad(mag[keep]),
             "speed_mps": speed[keep], "byte_end": fr.byte_end(idx[keep]),
             "byte_start": fr.byte_start(idx[keep])}, idx[keep],
            int(np.count_nonzero(sent & ~plausible)))


def water_records(fr: _nmea.Frames) -> tuple[Records, np.ndarray, int]:
    """VHW (heading true,T,magnetic,M,knots,N,km/h,K): (records, frames used, implausible)."""
    idx = fr.select(b"VHW")
    if not len(idx):
        return {}, np.zeros(0, np.int64), 0
    f = fr.fields(idx, 8)
    true, mag = _nmea.to_float(f[:, 0]), _nmea.to_float(f[:, 2])
    speed = _speed(f[:, 4], f[:, 6])
    sent = np.isfinite(speed)
    plausible = _angle_ok(true) & _angle_ok(mag) & (speed >= 0)
    keep = np.flatnonzero(sent & plausible)
    vel = np.zeros((len(keep), 3))
    vel[:, 0] = speed[keep]
    return ({"vel_body_mps": vel, "heading_rad": np.deg2rad(true[keep]),
             "heading_magnetic_rad": np.deg2rad(mag[keep]),
             "speed_mps": speed[keep], "byte_end": fr.byte_end(idx[keep]),
             "byte_start": fr.byte_start(idx[keep])}, idx[keep],
            int(np.count_nonzero(sent & ~plausible)))


def rot_records(fr: _nmea.Frames) -> tuple[Records, np.ndarray]:
    """ROT (deg/min, negative: bow to port; A valid): (records, frames used)."""
    idx = fr.select(b"ROT")
    if not len(idx):
        return {}, np.zeros(0, np.int64)
    f = fr.fields(idx, 2)
    rate = _nmea.to_float(f[:, 0])
    keep = np.flatnonzero(np.isfinite(rate) & (f[:, 1] == b"A"))
    return ({"rate_radps": rate[keep] * DEG_PER_MIN_RADPS, "byte_end": fr.byte_end(idx[keep]),
             "byte_start": fr.byte_start(idx[keep])}, idx[keep])


def _only_talkers(fr: _nmea.Frames, talkers: tuple[str, ...]) -> tuple[_nmea.Frames, np.ndarray]:
    """The frames of the given talkers (and proprietary ones), and their indices in ``fr``."""
    idx = np.arange(len(fr.start))
    if not talkers or not len(idx):
        return fr, idx
    a = np.frombuffer(fr.buf, dtype=np.uint8)
    tk = _nmea.talker(fr, idx)
    keep = np.flatnonzero(np.isin(tk, np.array([t.encode() for t in talkers], "S2"))
                          | (a[fr.start + 1] == ord("P")))
    sub = attrs.evolve(fr, start=fr.start[keep], addr_end=fr.addr_end[keep],
                       text_end=fr.text_end[keep], end=fr.end[keep], key=fr.key[keep],
                       n_commas=fr.n_commas[keep])
    return sub, keep


class _Decoder(_nmea.NmeaDecoder):
    def __init__(self, instrument, **kw):
        super().__init__(instrument, **kw)
        o = instrument.options
        self.gnss = GnssParser(o)
        self.vlw = VlwParser(o.vlw_field)

    def records(self, fr):
        o = self.instrument.options
        fr, kept = _only_talkers(fr, o.talkers)
        heading, heading_true, u1, bad1 = heading_records(fr)
        grid, geo, u2 = self.gnss.parse(fr)
        dist, u3 = self.vlw.parse(fr)
        att, u4, bad4 = attitude_records(fr, o.xdr_roll_names, o.xdr_pitch_names)
        course, u5, bad5 = course_records(fr)
        water, u6, bad6 = water_records(fr)
        rot, u7 = rot_records(fr)
        self.counters.bad_records += bad1 + bad4 + bad5 + bad6
        out = _nmea.nonempty(heading=heading, heading_true=heading_true, grid=grid,
                             geodetic=geo, distance=dist, attitude=att, course=course,
                             water_speed=water, rate_of_turn=rot)
        if len(fr.start):
            ends = fr.end.astype(np.int64) + fr.offset
            for recs in out.values():  # the talker of the sentence each record came from
                recs["talker"] = _nmea.talker(fr, np.searchsorted(ends, recs["byte_end"]))
        used = np.unique(np.concatenate([u1, u2, u3, u4, u5, u6, u7])).astype(np.int64)
        return out, kept[used]


class NmeaLog(Instrument):
    name: ClassVar[str] = "nmea_log"
    description: ClassVar[str] = ("Recorded NMEA text log (gpsd style): heading, grid and "
                                  "geodetic position, VLW distance, PASHR/XDR attitude, "
                                  "VTG course/speed, VHW, ROT, timed from the receiver's UTC")
    serial: ClassVar[SerialSettings] = SerialSettings(baudrate=4800)
    streams: ClassVar[tuple[StreamSpec, ...]] = (
        StreamSpec("heading", "heading", (*HEADING_COLUMNS, TALKER), doc="HDM/HDG",
                   attrs={"reference": "magnetic"}),
        StreamSpec("heading_true", "heading", (*HEADING_COLUMNS, TALKER), doc="HDT/THS",
                   attrs={"reference": "true"}),
        StreamSpec("grid", "grid_position", (*GRID_COLUMNS, TALKER), doc="$--LLK / $--LLQ"),
        StreamSpec("geodetic", "geodetic_position", (*GEODETIC_COLUMNS, TALKER),
                   doc="$--GGA / $--RMC / $--GLL"),
        StreamSpec("distance", "distance", (*DISTANCE_COLUMNS, TALKER), doc="$--VLW"),
        StreamSpec("attitude", "attitude", (*ATTITUDE_COLUMNS, TALKER),
                   doc="$PASHR, $--XDR angles", frame="vessel: X forward, Y starboard, Z down"),
        StreamSpec("course", "other", (*COURSE_COLUMNS, TALKER),
                   doc="$--VTG course and speed over ground"),
        StreamSpec("water_speed", "velocity", (*WATER_COLUMNS, TALKER),
                   doc="$--VHW speed through water and headings", frame="vessel: X forward"),
        StreamSpec("rate_of_turn", "other", (*ROT_COLUMNS, TALKER), doc="$--ROT"),
    )
    Options: ClassVar[type] = Options

    def decoder(self) -> _Decoder:
        return _Decoder(self, max_length=self.options.max_length,
                        require_checksum=self.options.require_checksum)

    def read_file(self, path: Path | str) -> dict[str, Records]:
        """Decode a log file; every record gets ``t_s`` (see the module docstring)."""
        data = Path(path).read_bytes()
        dec = self.decoder()
        parts: dict[str, list[Records]] = {}
        for out in (dec.feed(data), dec.finish()):
            for name, recs in out.items():
                parts.setdefault(name, []).append(recs)
        log.info("%s: %s; unused sentences %s", path, dec.counters, dec.ignored)
        ubx = data.count(b"\xb5\x62")  # the u-blox binary sync characters
        if ubx >= 10 and not any(len(r["byte_end"]) for p in parts.values() for r in p):
            from ns1002_core.errors import UsageError

            raise UsageError(f"{path}: this is u-blox UBX binary ({ubx} frames), not NMEA "
                             f"text; import it with `ns1002 import ubx_log {path}`")
        pos = [p for p, _ in dec.gnss.anchors]
        t = [v for _, v in dec.gnss.anchors]
        clock = _clock(np.concatenate(pos) if pos else np.zeros(0),
                       np.concatenate(t) if t else np.zeros(0), self.options.baudrate, path)
        result = {}
        for name, p in parts.items():
            recs = concat(p)
            recs["t_s"] = clock(recs["byte_end"])
            result[name] = recs
        return result

    def encode(self, stream: str, records: Records) -> Encoded:
        """Sentences as a log holds them (HC heading, GP position, II VLW/XDR talkers)."""
        self.stream(stream)
        o = self.options
        day0 = 733559  # 2009-06-01, the t_dev_s = 0 date of encoded logs
        if stream in ("heading", "heading_true"):
            bodies = heading_bodies(records, "HC")
        elif stream == "grid":
            bodies = grid_bodies(records, "GP", day0, o.date_order)
        elif stream == "geodetic":
            bodies = geodetic_bodies(records, "GP", day0)
        elif stream == "distance":
            bodies = [f"IIVLW,,N,,N,{d:.4f},N,{d:.4f},N"
                      for d in np.asarray(records["distance_m"]) / NMI_M]
        elif stream in ("course", "water_speed"):
            bodies = _motion_bodies(stream, records)
        elif stream == "rate_of_turn":
            bodies = [f"TIROT,{_nmea.fmt(r, 1)},A"
                      for r in np.asarray(records["rate_radps"]) / DEG_PER_MIN_RADPS]
        else:
            bodies = _attitude_bodies(records, o)
        return Encoded(*_nmea.sentences(bodies))

    def example(self, rng: np.random.Generator, n: int = 50) -> dict[str, Records]:
        from .azimuth1000 import Azimuth1000
        from .gps500 import GPS500
        from .odometer import Odometer

        out = {**Azimuth1000().example(rng, n), **GPS500().example(rng, n)}
        dist = Odometer().example(rng, n)["distance"]
        dist["resolution_m"] = np.full(n, NMI_M * 1e-4)
        out["distance"] = dist
        t = 3600.0 + np.arange(n) * 0.04
        pashr = rng.random(n) < 0.5
        nan = np.full(n, np.nan)
        out["attitude"] = {
            "roll_rad": np.deg2rad(np.round(rng.normal(0, 3, n), 2)),
            "pitch_rad": np.deg2rad(np.round(rng.normal(0, 2, n), 2)),
            "yaw_rad": np.where(pashr, np.deg2rad(np.round(rng.uniform(0, 359, n), 2)), nan),
            "t_dev_s": np.where(pashr, np.round(t, 3), nan),
            "sentence": np.where(pashr, PASHR, XDR).astype(np.uint8), "t_s": t - t[0]}
        # XDR carries one decimal
        x = ~pashr
        for k in ("roll_rad", "pitch_rad"):
            out["attitude"][k][x] = np.deg2rad(np.round(np.rad2deg(out["attitude"][k][x]), 1))
        # VTG/VHW: angles with one decimal, speeds with two in knots (what is sent)
        deg1 = np.deg2rad(np.round(rng.uniform(0, 359.9, (2, n)), 1))
        kn = np.round(rng.uniform(0, 30, n), 2)
        out["course"] = {"course_rad": deg1[0], "course_magnetic_rad": deg1[1],
                         "speed_mps": kn * KNOT_MPS, "t_s": t - t[0]}
        vel = np.zeros((n, 3))
        vel[:, 0] = kn * KNOT_MPS
        out["water_speed"] = {"vel_body_mps": vel, "heading_rad": deg1[1],
                              "heading_magnetic_rad": deg1[0], "speed_mps": kn * KNOT_MPS,
                              "t_s": t - t[0]}
        out["rate_of_turn"] = {"rate_radps": np.round(rng.normal(0, 30, n), 1)
                               * DEG_PER_MIN_RADPS, "t_s": t - t[0]}
        return out

    def emulator(self, records: dict[str, Records] | Records | None = None, *,
                 stream: str = "heading", loop: bool = False, **kwargs: Any) -> Emulator:
        """Replays ``records`` of ``stream`` (default: generated) at their ``t_s``."""
        if records is None:
            records = {stream: self.example(np.random.default_rng(0), 200)[stream]}
        return StreamEmulator(*encode_timed(self, records, stream), loop=loop)


def _motion_bodies(stream: str, records: Records) -> list[str]:
    """VTG (NMEA 2.3 layout, mode A) or VHW sentences: angles 1 decimal, speeds 2."""
    a, b = ("course_rad", "course_magnetic_rad") if stream == "course" else (
        "heading_rad", "heading_magnetic_rad")
    head = "GPVTG" if stream == "course" else "IIVHW"
    tail = ",A" if stream == "course" else ""
    out = []
    for x, y, v in zip(np.rad2deg(records[a]), np.rad2deg(records[b]),
                       np.asarray(records["speed_mps"]), strict=True):
        out.append(f"{head},{_nmea.fmt(x, 1)},T,{_nmea.fmt(y, 1)},M,"
                   f"{_nmea.fmt(v / KNOT_MPS, 2)},N,{_nmea.fmt(v / KMH_MPS, 2)},K{tail}")
    return out


def _attitude_bodies(records: Records, o: Options) -> list[str]:
    bodies = []
    for i in range(len(records["roll_rad"])):
        roll, pitch = (float(np.rad2deg(records[k][i])) for k in ("roll_rad", "pitch_rad"))
        if int(records["sentence"][i]) == PASHR:
            yaw = float(np.rad2deg(records["yaw_rad"][i]))
            bodies.append(f"PASHR,{_nmea.s_to_hms(float(records['t_dev_s'][i]), 3)},"
                          f"{yaw:06.2f},T,{roll:+06.2f},{pitch:+06.2f},,,,,1,0")
        else:
            groups = []
            if np.isfinite(roll):
                groups.append(f"A,{roll:.1f},D,{o.xdr_roll_names[0]}")
            if np.isfinite(pitch):
                groups.append(f"A,{pitch:.1f},D,{o.xdr_pitch_names[0]}")
            bodies.append("IIXDR," + ",".join(groups))
    return bodies


def _clock(pos: np.ndarray, t_utc: np.ndarray, baudrate: int, path) -> Any:
    """byte offset -> seconds since the first anchor (piecewise linear, see module doc)."""
    if len(pos) == 0:
        log.warning("%s: no timed sentence (GGA/RMC/ZDA/...); timing by the nominal %d "
                    "baud instead", path, baudrate)
        rate = baudrate / 10.0  # bytes per second at 8N1 (start + 8 data + stop bits)
        return lambda b: (np.asarray(b, float) - 0.0) / rate
    back = np.count_nonzero(np.diff(t_utc) < 0)
    if back:
        log.warning("%s: the receiver's time goes back %d times; those anchors are held at "
                    "the latest time", path, back)
    t = np.maximum.accumulate(t_utc) - t_utc[0]
    span_b, span_t = float(pos[-1] - pos[0]), float(t[-1])
    rate = span_b / span_t if span_t > 0 and span_b > 0 else baudrate / 10.0

    def clock(b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, float)
        out = np.interp(b, pos, t)
        out = np.where(b < pos[0], (b - pos[0]) / rate, out)
        return np.where(b > pos[-1], t[-1] + (b - pos[-1]) / rate, out)

    return clock
