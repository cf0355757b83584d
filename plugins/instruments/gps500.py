"""Leica GPS System 500 (SR500/SR530): local-grid NMEA ``$--LLK`` / ``$--LLQ``, plus GGA/RMC/GLL.

LLK and LLQ share one layout (protocols-research.md 4.2)::

    $GPLLK,hhmmss.ss,mmddyy,eeeeee.eee,M,nnnnnn.nnn,M,q,ss,d.d,hhh.hhh,M*hh

time, date, grid easting and northing (m), quality (0 no fix, 1 navigation fix, 2 RTK float,
3 RTK fixed), satellites used, GDOP (LLK) or coordinate quality CQ in m (LLQ), height (m).
Leica writes the date **mmddyy**, Trimble ``ddmmyy`` [?]: ``date_order`` chooses, and with
``detect_date_order`` the first date, when impossible in that order but possible in the other,
switches it; once dates have read in an order, only 3 such dates in a row switch it (one
damaged date does not; :class:`DateOrder`), each switch logged once. Any talker ID (GN when
several GNSS are used). Empty fields mean "no fix": such records are kept with NaN
coordinates, or dropped (``no_fix = "drop"``); the decoder counts them in ``no_fix``.

Streams: ``grid`` (kind grid_position) from LLK/LLQ, ``geodetic`` (kind geodetic_position)
from GGA/RMC/GLL. ``t_dev_s`` is the receiver's UTC as seconds since midnight of the first
date seen (RMC/ZDA/LLK dates), unwrapped across midnight. Serial settings are configured on
the receiver; 9600 8N1 is the common default [I].
"""

from __future__ import annotations

import logging
from datetime import date
from typing import Any, ClassVar, Literal

import attrs
import numpy as np

from ns1002_core.interfaces import Encoded, Instrument, SerialSettings
from ns1002_core.options import option
from ns1002_core.streams import Column, Records, StreamSpec
from ns1002_plugins.instruments.models.gps500 import MODEL as SENSOR_MODEL

from . import _nmea
from ._emulate import StreamEmulator, encode_timed

log = logging.getLogger(__name__)

LLK, LLQ = 0, 1
GGA, RMC, GLL = 0, 1, 2
KNOT_MPS = 1852.0 / 3600.0  # 1 kn = 1 nmi/h, 1 nmi = 1852 m (research 5.2)

GRID_COLUMNS = (
    Column("e_m", "float64", "m", "grid easting (NaN: no fix)"),
    Column("n_m", "float64", "m", "grid northing (NaN: no fix)"),
    Column("u_m", "float64", "m", "height, orthometric (ellipsoidal when no geoid)"),
    Column("quality", "uint8", "", "0 no fix, 1 navigation, 2 RTK float, 3 RTK fixed"),
    Column("n_sats", "int16", "", "satellites used (-1: not sent)"),
    Column("dop", "float64", "", "LLK: GDOP; LLQ: coordinate quality CQ (m)"),
    Column("t_dev_s", "float64", "s", "UTC, s since midnight of the first date"),
    Column("sentence", "uint8", "", "0 LLK, 1 LLQ"),
)
GEODETIC_COLUMNS = (
    Column("lat_rad", "float64", "rad", "latitude (NaN: no fix)"),
    Column("lon_rad", "float64", "rad", "longitude (NaN: no fix)"),
    Column("h_m", "float64", "m", "GGA: ellipsoidal height (altitude + geoid separation; "
           "altitude when no separation is sent); NaN for RMC/GLL"),
    Column("geoid_sep_m", "float64", "m", "GGA geoid separation (NaN: not sent)"),
    Column("quality", "uint8", "", "GGA fix quality; RMC/GLL: 1 valid, 0 invalid"),
    Column("n_sats", "int16", "", "satellites used (-1: not sent)"),
    Column("hdop", "float64", "", "GGA HDOP"),
    Column("speed_mps", "float64", "m/s", "RMC speed over ground"),
    Column("course_rad", "float64", "rad", "RMC course over ground, true"),
    Column("t_dev_s", "float64", "s", "UTC, s since midnight of the first date"),
    Column("sentence", "uint8", "", "0 GGA, 1 RMC, 2 GLL"),
)


@attrs.frozen
class Options:
    date_order: Literal["mmddyy", "ddmmyy"] = option(
        "mmddyy", doc="LLK/LLQ date order: Leica documents mmddyy, Trimble ddmmyy [?]")
    detect_date_order: bool = option(True, doc="switch the date order when the first date, "
                                     "or 3 in a row once an order is learned, are impossible "
                                     "in it but not in the other")
    no_fix: Literal["keep", "drop"] = option(
        "keep", doc="sentences with empty coordinates: keep as NaN records, or drop")
    talker: str = option("GP", doc="talker ID the encoder and emulator write",
                         validator=attrs.validators.matches_re(r"[A-Z0-9]{2}"))
    start_date: str = option("2009-06-01", doc="UTC date of t_dev_s = 0 for the encoder and "
                             "emulator (ISO 8601)")
    rate_hz: float = option(1.0, unit="Hz", doc="emulator output rate",
                            validator=attrs.validators.gt(0))
    require_checksum: bool = option(True, doc="drop sentences without *hh")
    max_length: int = option(82, unit="byte", doc="longest sentence accepted (NMEA: 82); "
                             "0 for no limit")


class DateOrder:
    """LLK/LLQ dates -> day numbers, in the order (``mmddyy`` / ``ddmmyy``) the stream's dates
    have read in. Until one date has read in the configured order, a date impossible in it but
    possible in the other switches the order at once (with ``detect``). Once an order is
    learned, one damaged date must not flip it: only ``CONFIRM`` dates in a row that are
    impossible in it and possible in the other, each within a day of the one before (a real
    stream's date), switch it, and those of the batch are read in the new order (logged once
    per switch). Any other date impossible in the learned order is *unreadable*: a damaged
    sentence the checksum missed, for the caller to drop and count. ``CONFIRM`` unreadable
    dates in a row are a problem, logged once as it starts and once when dates read again."""

    CONFIRM = 3
    OTHER: ClassVar[dict[str, str]] = {"mmddyy": "ddmmyy", "ddmmyy": "mmddyy"}

    def __init__(self, order: str, detect: bool):
        self.order, self.detect = order, detect
        self.learned = False
        self.run: list[tuple[int, float]] = []  # (index in this batch or -1, other-order day)
        self.in_a_row = 0    # unreadable dates since the last readable one
        self.warned = False  # the problem (CONFIRM in a row) is logged and not yet cleared

    def __call__(self, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dates (``S`` fields) -> (day numbers, NaN when empty or unreadable; unreadable)."""
        length = np.char.str_len(col)
        six = (length == 6) & (_nmea.to_int(col, -1, "int32") >= 0)
        cur = np.where(six, _nmea.date_ordinals(col, self.order), np.nan)
        oth = np.where(six, _nmea.date_ordinals(col, self.OTHER[self.order]), np.nan)
        out, unreadable = cur.copy(), np.zeros(len(col), bool)
        present = length > 0
        if self.learned and not self.run and not self.in_a_row and \
                np.isfinite(cur[present]).all():
            return out, unreadable  # the common case: every date reads in the learned order
        self.run = [(-1, d) for _, d in self.run]  # the previous batch's are already out
        for i in np.flatnonzero(present):
            if np.isfinite(cur[i]):
                self.learned, self.run = True, []
                if self.warned:
                    log.warning("LLK/LLQ dates read as %s again, after %d impossible in it",
                                self.order, self.in_a_row)
                self.in_a_row, self.warned = 0, False
                continue
            if self.detect and np.isfinite(oth[i]):
                if self.run and abs(oth[i] - self.run[-1][1]) > 1:
                    self.run = []
                self.run.append((int(i), float(oth[i])))
                if not self.learned or len(self.run) >= self.CONFIRM:
                    self._switch(col[i], out, unreadable)
                    cur, oth = oth, cur
                    continue
            unreadable[i] = self.learned
            self.in_a_row += 1
            if self.in_a_row == self.CONFIRM and not self.warned:
                self.warned = True
                log.warning("LLK/LLQ dates are impossible as %s, the order this stream's dates "
                            "read in, %d in a row (the last %r): their sentences are dropped "
                            "as damaged; set date_order if the receiver writes %s",
                            self.order, self.in_a_row, col[i].decode("ascii", "replace"),
                            self.OTHER[self.order])
            else:
                log.debug("LLK/LLQ date %r impossible as %s", col[i], self.order)
        return out, unreadable

    def _switch(self, last: bytes, out: np.ndarray, unreadable: np.ndarray) -> None:
        other = self.OTHER[self.order]
        log.warning("LLK/LLQ date %r is impossible as %s (%d in a row); reading dates as %s "
                    "(set date_order to silence this)", last.decode("ascii", "replace"),
                    self.order, len(self.run), other)
        for j, d in self.run:
            if j >= 0:
                out[j], unreadable[j] = d, False
        self.order, self.learned, self.run = other, True, []
        self.in_a_row, self.warned = 0, False


class GnssParser:
    """LLK/LLQ/GGA/RMC/GLL/ZDA frames -> grid and geodetic records, with the UTC clock state
    carried from buffer to buffer. Also keeps ``anchors``: (byte_end, t_utc) of every timed
    sentence, for importers that time untimed sentences between them."""

    TIMED = (b"LLK", b"LLQ", b"GGA", b"RMC", b"GLL", b"ZDA")

    def __init__(self, options: Options):
        self.options = options
        self.dates = DateOrder(options.date_order, options.detect_date_order)
        self.clock = _nmea.UtcClock()
        self.no_fix = 0
        self.bad = 0  # sentences with a malformed number or unit (checksum-valid damage)
        self.anchors: list[tuple[np.ndarray, np.ndarray]] = []

    @property
    def date_order(self) -> str:
        """The LLK/LLQ date order in use (learned, see :class:`DateOrder`)."""
        return self.dates.order

    def parse(self, fr: _nmea.Frames) -> tuple[Records, Records, np.ndarray]:
        """Returns (grid records, geodetic records, frames used)."""
        idx = fr.select(*self.TIMED)
        if not len(idx):
            return {}, {}, np.zeros(0, np.int64)
        f = fr.fields(idx, 14)
        key = fr.key[idx]
        tod = np.full(len(idx), np.nan)
        day = np.full(len(idx), np.nan)
        grid = (key == b"LLK") | (key == b"LLQ")
        gga, rmc, gll, zda = (key == b"GGA"), (key == b"RMC"), (key == b"GLL"), (key == b"ZDA")
        tod[grid | gga | rmc | zda] = _nmea.hms_to_s(f[grid | gga | rmc | zda, 0])
        tod[gll] = _nmea.hms_to_s(f[gll, 4])
        grid_bad = self._grid_bad(fr.n_commas[idx[grid]], f[grid])
        if grid.any():
            # only well-formed sentences' dates teach the order; unreadable ones are damage
            gday = np.full(len(grid_bad), np.nan)
            gday[~grid_bad], unreadable = self.dates(f[grid][~grid_bad, 1])
            grid_bad[np.flatnonzero(~grid_bad)[unreadable]] = True
            day[grid] = gday
        if rmc.any():
            day[rmc] = _nmea.date_ordinals(f[rmc, 8], "ddmmyy")
        if zda.any():
            day[zda] = _zda_ordinals(f[zda])
        t_utc = self.clock(tod, day)
        timed = np.isfinite(t_utc)
        self.anchors.append((fr.byte_end(idx[timed]), t_utc[timed]))

        grid_recs = self._grid(fr, idx[grid], f[grid], key[grid], t_utc[grid], grid_bad)
        geo_recs = self._geodetic(fr, idx, f, key, t_utc, gga, rmc, gll)
        used = np.concatenate([idx[zda & timed],
                               *(np.searchsorted(fr.end, r["byte_end"] - fr.offset)
                                 for r in (grid_recs, geo_recs) if r)])
        return grid_recs, geo_recs, used

    def _keep(self, ok: np.ndarray, fix: np.ndarray) -> np.ndarray:
        self.no_fix += int(np.count_nonzero(ok & ~fix))
        return ok & fix if self.options.no_fix == "drop" else ok

    @staticmethod
    def _grid_bad(n_commas: np.ndarray, f: np.ndarray) -> np.ndarray:
        """LLK/LLQ sentences that cannot be what the receiver sends: time,date,E,M,N,M,
        quality,sats,dop,U,M (research 4.2), exactly 11 fields (a merged or cut sentence is
        not one), quality 0-3, satellites, GDOP and CQ not negative."""
        return (_nmea.malformed(f, (0, 1, 2, 4, 6, 7, 8, 9), ((3, b"M"), (5, b"M"),
                                                             (10, b"M")))
                | (n_commas != 11)
                | _nmea.implausible(f, ((6, 0, 3), (7, 0, np.inf), (8, 0, np.inf))))

    def _grid(self, fr, idx, f, key, t_utc, bad) -> Records:
        if not len(idx):
            return {}
        e, n, u = _nmea.to_float(f[:, 2]), _nmea.to_float(f[:, 4]), _nmea.to_float(f[:, 9])
        quality = _nmea.to_int(f[:, 6], 0, "int16")
        fix = np.isfinite(e) & np.isfinite(n)
        self.bad += int(bad.sum())
        keep = np.flatnonzero(self._keep(np.isfinite(t_utc) & (quality >= 0) & ~bad, fix))
        return {
            "e_m": e[keep], "n_m": n[keep], "u_m": u[keep],
            "quality": np.clip(quality[keep], 0, 255).astype(np.uint8),
            "n_sats": _nmea.to_int(f[keep, 7]), "dop": _nmea.to_float(f[keep, 8]),
            "t_dev_s": t_utc[keep],
            "sentence": np.where(key[keep] == b"LLQ", LLQ, LLK).astype(np.uint8),
            "byte_end": fr.byte_end(idx[keep]), "byte_start": fr.byte_start(idx[keep]),
        }

    def _geodetic(self, fr, idx, f, key, t_utc, gga, rmc, gll) -> Records:
        sel = gga | rmc | gll
        if not sel.any():
            return {}
        m = len(idx)
        lat, lon = np.full(m, np.nan), np.full(m, np.nan)
        # field positions of latitude and longitude differ: GGA 1-4, RMC 2-5, GLL 0-3
        for mask, c in ((gga, 1), (rmc, 2), (gll, 0)):
            if mask.any():
                lat[mask] = _nmea.ddmm_to_rad(f[mask, c], f[mask, c + 1], b"S")
                lon[mask] = _nmea.ddmm_to_rad(f[mask, c + 2], f[mask, c + 3], b"W")
        nan = np.full(m, np.nan)
        alt, sep, hdop, speed, course = nan.copy(), nan.copy(), nan.copy(), nan.copy(), nan
        quality = np.zeros(m, np.int16)
        n_sats = np.full(m, -1, np.int16)
        if gga.any():
            g = f[gga]
            alt[gga], sep[gga], hdop[gga] = (_nmea.to_float(g[:, k]) for k in (8, 10, 7))
            quality[gga], n_sats[gga] = _nmea.to_int(g[:, 5], 0), _nmea.to_int(g[:, 6])
        if rmc.any():
            speed[rmc] = _nmea.to_float(f[rmc, 6]) * KNOT_MPS
            course = np.where(rmc, 0.0, nan)
            course[rmc] = np.deg2rad(_nmea.to_float(f[rmc, 7]))
            quality[rmc] = f[rmc, 1] == b"A"
        quality[gll] = f[gll, 5] == b"A"
        h = np.where(np.isfinite(sep), alt + sep, alt)
        fix = np.isfinite(lat) & np.isfinite(lon)
        bad = np.zeros(m, bool)  # numbers and units where each sentence has them
        for mask, numeric, units in ((gga, (0, 1, 3, 5, 6, 7, 8, 10), ((9, b"M"), (11, b"M"))),
                                     (rmc, (0, 2, 4, 6, 7, 8), ()), (gll, (0, 2, 4), ())):
            if mask.any():
                bad[mask] = _nmea.malformed(f[mask], numeric, units)
        # what NMEA 0183 defines: GGA quality 0-8 (NovAtel adds 9, WAAS); RMC/GLL status A
        # or V; hemispheres N/S and E/W; latitude to 90 deg, longitude to 180, minutes below
        # 60; RMC speed not negative, course 0-360, date ddmmyy; satellites, HDOP not negative
        for mask, ranges, letters, (lat_f, lon_f) in (
                (gga, ((5, 0, 9), (6, 0, np.inf), (7, 0, np.inf)), ((2, b"NS"), (4, b"EW")),
                 (1, 3)),
                (rmc, ((6, 0, np.inf), (7, 0, 360)), ((1, b"AV"), (3, b"NS"), (5, b"EW")),
                 (2, 4)),
                (gll, (), ((1, b"NS"), (3, b"EW"), (5, b"AV")), (0, 2))):
            if mask.any():
                bad[mask] |= _nmea.implausible(f[mask], ranges, letters,
                                                ((lat_f, 90), (lon_f, 180)))
        if rmc.any():
            bad[rmc] |= (f[rmc, 8] != b"") & ~np.isfinite(_nmea.date_ordinals(f[rmc, 8],
                                                                              "ddmmyy"))
        self.bad += int(np.count_nonzero(bad & sel))
        keep = np.flatnonzero(self._keep(sel & np.isfinite(t_utc) & (quality >= 0) & ~bad,
                                         fix))
        code = np.where(rmc, RMC, np.where(gll, GLL, GGA)).astype(np.uint8)
        return {
            "lat_rad": lat[keep], "lon_rad": lon[keep], "h_m": h[keep],
            "geoid_sep_m": sep[keep], "quality": np.clip(quality[keep], 0, 255).astype(np.uint8),
            "n_sats": n_sats[keep], "hdop": hdop[keep], "speed_mps": speed[keep],
            "course_rad": course[keep], "t_dev_s": t_utc[keep], "sentence": code[keep],
            "byte_end": fr.byte_end(idx[keep]), "byte_start": fr.byte_start(idx[keep]),
        }


def _zda_ordinals(f: np.ndarray) -> np.ndarray:
    """ZDA ``hhmmss.ss,dd,mm,yyyy`` -> day numbers (NaN when impossible)."""
    d, mo, y = (_nmea.to_int(f[:, k], -1, "int32") for k in (1, 2, 3))
    y = np.where((y >= 0) & (y < 100), np.where(y < 80, 2000 + y, 1900 + y), y)  # 2-digit
    return _nmea.civil_ordinals(y, mo, d)


class _Decoder(_nmea.NmeaDecoder):
    def __init__(self, instrument, **kw):
        super().__init__(instrument, **kw)
        self.gnss = GnssParser(instrument.options)

    @property
    def no_fix(self) -> int:
        """Sentences with empty coordinates seen (kept or dropped per ``no_fix``)."""
        return self.gnss.no_fix

    def records(self, fr):
        grid, geo, used = self.gnss.parse(fr)
        self.counters.bad_records += self.gnss.bad
        self.gnss.bad = 0
        return _nmea.nonempty(grid=grid, geodetic=geo), used


def grid_bodies(records: Records, talker: str, day0: int, date_order: str) -> list[str]:
    bodies = []
    code = records.get("sentence", np.zeros(len(records["e_m"]), np.uint8))
    for i in range(len(records["e_m"])):
        t = float(records["t_dev_s"][i])
        d = _nmea.ordinal_to_ddmmyy(day0 + int(t // 86400), date_order) if np.isfinite(t) else ""
        llq = int(code[i]) == LLQ
        sats = int(records["n_sats"][i])
        bodies.append(",".join([
            f"{talker}{'LLQ' if llq else 'LLK'}", _nmea.s_to_hms(t), d,
            _nmea.fmt(records["e_m"][i], 3), "M", _nmea.fmt(records["n_m"][i], 3), "M",
            str(int(records["quality"][i])), f"{sats:02d}" if sats >= 0 else "",
            _nmea.fmt(records["dop"][i], 3 if llq else 1),
            _nmea.fmt(records["u_m"][i], 3), "M"]))
    return bodies


def geodetic_bodies(records: Records, talker: str, day0: int) -> list[str]:
    bodies = []
    code = records.get("sentence", np.zeros(len(records["lat_rad"]), np.uint8))
    for i in range(len(records["lat_rad"])):
        t = float(records["t_dev_s"][i])
        lat = _nmea.rad_to_ddmm(float(records["lat_rad"][i]), 2, 5, "NS")
        lon = _nmea.rad_to_ddmm(float(records["lon_rad"][i]), 3, 5, "EW")
        q = int(records["quality"][i])
        c = int(code[i])
        if c == RMC:
            d = _nmea.ordinal_to_ddmmyy(day0 + int(t // 86400)) if np.isfinite(t) else ""
            speed = float(records["speed_mps"][i]) / KNOT_MPS
            course = float(np.rad2deg(records["course_rad"][i]))
            bodies.append(f"{talker}RMC,{_nmea.s_to_hms(t)},{'A' if q else 'V'},{lat},{lon},"
                          f"{_nmea.fmt(speed, 2)},{_nmea.fmt(course, 1)},{d},,,"
                          f"{'A' if q else 'N'}")
        elif c == GLL:
            bodies.append(f"{talker}GLL,{lat},{lon},{_nmea.s_to_hms(t)},{'A' if q else 'V'},"
                          f"{'A' if q else 'N'}")
        else:
            sep = float(records["geoid_sep_m"][i])
            h = float(records["h_m"][i])
            alt = h - sep if np.isfinite(sep) else h
            sats = int(records["n_sats"][i])
            bodies.append(f"{talker}GGA,{_nmea.s_to_hms(t)},{lat},{lon},{q},"
                          f"{f'{sats:02d}' if sats >= 0 else ''},"
                          f"{_nmea.fmt(records['hdop'][i], 1)},{_nmea.fmt(alt, 3)},M,"
                          f"{_nmea.fmt(sep, 3)},M,,")
    return bodies


class GPS500(Instrument):
    name: ClassVar[str] = "gps500"
    sensor_model = SENSOR_MODEL  # its error model for the simulator (models/gps500.py)
    description: ClassVar[str] = ("Leica GPS System 500 RTK receiver: local-grid LLK/LLQ "
                                  "(and GGA/RMC/GLL) NMEA, 1 Hz")
    serial: ClassVar[SerialSettings] = SerialSettings(baudrate=9600)
    streams: ClassVar[tuple[StreamSpec, ...]] = (
        StreamSpec("grid", "grid_position", GRID_COLUMNS,
                   doc="local grid position from $--LLK / $--LLQ",
                   frame="grid east, north, up of the receiver's configured CRS"),
        StreamSpec("geodetic", "geodetic_position", GEODETIC_COLUMNS,
                   doc="latitude/longitude from $--GGA / $--RMC / $--GLL",
                   frame="WGS 84 (receiver datum)"),
    )
    Options: ClassVar[type] = Options

    def decoder(self) -> _Decoder:
        return _Decoder(self, max_length=self.options.max_length,
                        require_checksum=self.options.require_checksum)

    def _day0(self) -> int:
        return date.fromisoformat(self.options.start_date).toordinal()

    def encode(self, stream: str, records: Records) -> Encoded:
        self.stream(stream)
        o = self.options
        if stream == "grid":
            bodies = grid_bodies(records, o.talker, self._day0(), o.date_order)
        else:
            bodies = geodetic_bodies(records, o.talker, self._day0())
        return Encoded(*_nmea.sentences(bodies))

    def example(self, rng: np.random.Generator, n: int = 50) -> dict[str, Records]:
        """A slow drive at 1 Hz: RTK-fixed grid fixes in KP2000J-like coordinates, and the
        matching GGA/RMC; the clock starts 2 s before midnight to cross it."""
        t = 86398.0 + np.arange(n) / self.options.rate_hz
        e = np.round(546628.909 + np.cumsum(rng.normal(0.5, 0.1, n)), 3)
        nn = np.round(5250781.888 + np.cumsum(rng.normal(0.3, 0.1, n)), 3)
        u = np.round(366.582 + rng.normal(0, 0.01, n), 3)
        code = (rng.random(n) < 0.3).astype(np.uint8)
        dop = np.where(code == LLQ, np.round(rng.uniform(0.005, 0.05, n), 3),
                       np.round(rng.uniform(1.2, 3.0, n), 1))
        grid = {"e_m": e, "n_m": nn, "u_m": u,
                "quality": rng.choice([1, 2, 3], n, p=[0.1, 0.2, 0.7]).astype(np.uint8),
                "n_sats": rng.integers(5, 14, n).astype(np.int16), "dop": dop,
                "t_dev_s": t, "sentence": code, "t_s": t - t[0]}
        # latitude/longitude on a 1e-5 arc-minute grid (what the encoder writes)
        lat = np.deg2rad((55.5 * 60 + np.round(np.cumsum(rng.normal(1e-4, 2e-5, n)), 5)) / 60)
        lon = np.deg2rad(-(12.3 * 60 + np.round(np.cumsum(rng.normal(2e-4, 2e-5, n)), 5)) / 60)
        gcode = rng.choice([GGA, RMC], n).astype(np.uint8)
        gga = gcode == GGA
        nan = np.full(n, np.nan)
        sep = np.round(rng.normal(40, 1, n), 3)
        geo = {"lat_rad": lat, "lon_rad": lon,
               "h_m": np.where(gga, np.round(rng.normal(50, 1, n), 3) + sep, nan),
               "geoid_sep_m": np.where(gga, sep, nan),
               "quality": np.where(gga, rng.choice([1, 2, 4, 5], n), 1).astype(np.uint8),
               "n_sats": np.where(gga, rng.integers(5, 14, n), -1).astype(np.int16),
               "hdop": np.where(gga, np.round(rng.uniform(0.6, 2, n), 1), nan),
               "speed_mps": np.where(gga, nan, np.round(rng.uniform(0, 3, n), 2) * KNOT_MPS),
               "course_rad": np.where(gga, nan, np.deg2rad(np.round(rng.uniform(0, 359, n), 1))),
               "t_dev_s": t, "sentence": gcode, "t_s": t - t[0]}
        return {"grid": grid, "geodetic": geo}

    def emulator(self, records: dict[str, Records] | Records | None = None, *, stream: str = "grid",
                 loop: bool = True, **kwargs: Any) -> StreamEmulator:
        """Streams ``records`` of ``stream`` (default: a generated 10-minute drive) at
        their ``t_s``; with ``loop`` it starts over at the end."""
        if records is None:
            records = {stream: self.example(np.random.default_rng(0), 600)[stream]}
        return StreamEmulator(*encode_timed(self, records, stream, self.options.rate_hz),
                              loop=loop)
