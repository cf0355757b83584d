"""NMEA 0183 framing, checksums and field helpers shared by the built-in NMEA drivers.

A sentence is ``$<address>,<fields>*hh<CR><LF>`` (protocols-research.md 5.1): ``hh`` is the XOR
of every byte strictly between ``$`` and ``*``, as two hex digits. Everything here works on a
whole buffer at once: the buffer is scanned once with numpy for ``$``/``!`` (sentence starts),
``*`` and line feeds; checksums come from a prefix XOR, so no Python code runs per byte.
Python runs once per *selected* sentence only to split its fields (``bytes.split``), which
numpy cannot do.

Framing rules (the decoder never raises):

* a frame starts at ``$`` (or ``!``, AIS, framed only so it delimits) and ends after the next
  ``<LF>``, or just before the next ``$``/``!`` (concatenated sentences in real logs); a
  ``<CR>`` followed by one byte there is taken as ``<CR><LF>`` with a damaged LF;
* accepted: printable ASCII only, ``*hh`` directly before the terminator (an optional ``<CR>``),
  the checksum right, and at most ``max_length`` bytes from ``$`` to the end of ``hh``
  (NMEA allows 80 between ``$`` and ``<CR><LF>``, spec 2.4);
* without ``*hh`` a frame is accepted only when ``require_checksum`` is False;
* an unterminated frame at the end of the buffer waits for more bytes (up to
  :data:`MAX_TAIL` bytes).
"""

from __future__ import annotations

import abc
import logging
from collections.abc import Sequence
from datetime import date

import attrs
import numpy as np

from ns1002_core.interfaces import Decoder, Instrument
from ns1002_core.streams import Records

log = logging.getLogger(__name__)

#: an unterminated frame longer than this is junk, not a sentence still arriving
MAX_TAIL = 1024

_DOLLAR, _BANG, _STAR, _COMMA, _LF, _CR = 36, 33, 42, 44, 10, 13

_HEX = np.full(256, -1, dtype=np.int16)
for _i, _c in enumerate(b"0123456789ABCDEF"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX[_c] = 10 + _i


def checksum(body: bytes) -> int:
    """XOR of the bytes between ``$`` and ``*`` (protocols-research.md 5.1)."""
    return int(np.bitwise_xor.reduce(np.frombuffer(body, dtype=np.uint8))) if body else 0


def sentence(body: str) -> bytes:
    """``$body*hh<CR><LF>`` with the checksum of ``body``."""
    raw = body.encode("ascii")
    return b"$%s*%02X\r\n" % (raw, checksum(raw))


def sentences(bodies: Sequence[str]) -> tuple[bytes, np.ndarray]:
    """Many sentences joined, and the offset just after each (an ``Encoded``'s parts)."""
    parts = [sentence(b) for b in bodies]
    ends = np.cumsum([len(p) for p in parts], dtype=np.int64) if parts else np.zeros(0, np.int64)
    return b"".join(parts), ends


@attrs.frozen(eq=False)
class Frames:
    """The accepted sentences of one buffer.

    All index arrays are local to ``buf``; ``offset`` turns them into absolute offsets.
    start : index of ``$``; addr_end : index of the first ``,`` (or of ``*``);
    text_end : index of ``*`` (or end of the text without a checksum); end : index just after
    the terminator; key : the sentence type (``b"HDM"``; whole address for ``$P...``).
    """

    buf: bytes
    offset: int
    start: np.ndarray
    addr_end: np.ndarray
    text_end: np.ndarray
    end: np.ndarray
    key: np.ndarray
    consumed: int
    bad_checksums: int
    rejected: int
    n_commas: np.ndarray  # commas between addr_end and text_end, i.e. the number of fields

    def select(self, *types: bytes) -> np.ndarray:
        """Indices of the frames whose type is one of ``types``."""
        want = np.array(types, dtype="S8").view(np.uint64)
        return np.flatnonzero(np.isin(self.key.view(np.uint64), want))

    def byte_end(self, idx: np.ndarray) -> np.ndarray:
        return self.end[idx].astype(np.int64) + self.offset

    def byte_start(self, idx: np.ndarray) -> np.ndarray:
        """Absolute offset of each sentence's ``$``: the core times a sentence by its first
        byte, sent when the device had its value (``ns1002_core.nav.timebase``)."""
        return self.start[idx].astype(np.int64) + self.offset

    def fields(self, idx: np.ndarray, n: int) -> np.ndarray:
        """The first ``n`` fields (after the address) of frames ``idx``, as an ``S`` array
        (len(idx), n); missing fields are ``b""``."""
        out_width = 1
        groups = []
        a = self.addr_end[idx]
        b = self.text_end[idx]
        # fields = commas in [addr_end, text_end); group by count so each group reshapes
        k = self.n_commas[idx]
        for kk in np.unique(k):
            rows = np.flatnonzero(k == kk)
            if kk == 0:
                groups.append((rows, None))
                continue
            # one contiguous text per group: each sentence's "f1,...,fk" followed by ","
            lo, hi = a[rows] + 1, b[rows] + 1
            lens = hi - lo
            pos = np.repeat(lo - np.cumsum(lens) + lens, lens) + np.arange(lens.sum())
            chars = np.frombuffer(self.buf + b",", dtype=np.uint8)[pos]  # "," past EOF
            chars[np.cumsum(lens) - 1] = _COMMA
            parts = chars.tobytes().split(b",")[:-1]
            arr = np.array(parts, dtype="S").reshape(len(rows), int(kk))
            out_width = max(out_width, arr.dtype.itemsize)
            groups.append((rows, arr))
        out = np.zeros((len(idx), n), dtype=f"S{out_width}")
        for rows, arr in groups:
            if arr is not None:
                m = min(n, arr.shape[1])
                out[rows, :m] = arr[:, :m]
        return out


def frame(buf: bytes, offset: int, final: bool, *, max_length: int = 82,
          require_checksum: bool = True) -> Frames:
    """Find and check every sentence of ``buf`` (see the module docstring)."""
    a = np.frombuffer(buf, dtype=np.uint8)
    n = len(a)
    never = n + 1  # "no such position" for ends
    starts = np.flatnonzero((a == _DOLLAR) | (a == _BANG))
    lfs = np.flatnonzero(a == _LF)
    # frame end: after the next LF, or at the next start, whichever comes first
    j = np.searchsorted(lfs, starts)
    nxt_lf = lfs[np.minimum(j, len(lfs) - 1)] + 1 if len(lfs) else np.full(len(starts), never)
    nxt_lf = np.where(j < len(lfs), nxt_lf, never)
    end = np.minimum(nxt_lf, np.append(starts[1:], never))
    consumed = n
    if len(starts) and end[-1] > n:
        # the last frame is still arriving: keep it, unless it is already hopeless
        if not final and n - starts[-1] <= MAX_TAIL:
            consumed = int(starts[-1])
        end[-1] = n
    keep = end <= consumed
    starts, end = starts[keep], end[keep]
    if not len(starts):
        return Frames(buf, offset, *(np.zeros(0, np.int64),) * 4, np.zeros(0, "S8"),
                      consumed, 0, 0, np.zeros(0, np.int64))

    # text end: strip the LF and one CR
    lf_term = a[end - 1] == _LF
    te = end - lf_term
    te = te - ((te > starts) & (a[np.maximum(te - 1, 0)] == _CR))
    # CR is a second terminator: "*hh<CR>" and one damaged byte where the LF was
    te = te - 2 * (~lf_term & (te - 2 > starts) & (a[np.maximum(te - 2, 0)] == _CR))
    terminated = lf_term | (end < n) | final  # ended by LF, by the next sentence, or by EOF

    # checksum: '*' three bytes before the text end, two hex digits after it
    has_star = (te - starts >= 4) & (a[np.maximum(te - 3, 0)] == _STAR)
    star = np.where(has_star, te - 3, te)
    hi = _HEX[a[np.minimum(star + 1, n - 1)]]
    lo = _HEX[a[np.minimum(star + 2, n - 1)]]
    prefix = np.concatenate([np.zeros(1, np.uint8), np.bitwise_xor.accumulate(a)])
    xor = prefix[star] ^ prefix[starts + 1]  # XOR of a[start+1:star]
    sum_ok = has_star & (hi >= 0) & (lo >= 0) & ((hi * 16 + lo) == xor)

    # printable ASCII only between '$' and the text end
    bad = np.flatnonzero((a < 32) | (a > 126))
    bad = bad[(a[bad] != _CR) & (a[bad] != _LF)]  # terminators lie outside [start, te)
    printable = np.searchsorted(bad, te) == np.searchsorted(bad, starts)
    fits = (te - starts + 2 <= max_length) if max_length > 0 else True  # + CR LF
    ok = terminated & printable & fits & (a[starts] == _DOLLAR) & (star - starts >= 2)
    ok &= sum_ok | (~has_star & (not require_checksum))
    bad_checksums = int(np.count_nonzero(has_star & ~sum_ok & terminated & printable))

    good = np.flatnonzero(ok)
    s, e, t = starts[good], end[good], star[good]
    # address: up to the first comma (or the '*' when there are no fields)
    commas = np.flatnonzero(a == _COMMA)
    ci = np.searchsorted(commas, s)
    fc = commas[np.minimum(ci, len(commas) - 1)] if len(commas) else t
    addr_end = np.where(ci < len(commas), np.minimum(fc, t), t)
    n_commas = np.searchsorted(commas, t) - np.searchsorted(commas, addr_end)
    return Frames(buf, offset, s, addr_end, t, e, _keys(a, s, addr_end), consumed,
                  bad_checksums, int(len(starts) - len(good)), n_commas)


def _keys(a: np.ndarray, s: np.ndarray, addr_end: np.ndarray) -> np.ndarray:
    """Sentence type per frame: the 3 letters after a 2-character talker ID, or the whole
    address of a proprietary ``$P`` sentence (up to 8 characters)."""
    n = len(a)
    alen = addr_end - s - 1
    prop = (a[np.minimum(s + 1, n - 1)] == ord("P")) if n else np.zeros(0, bool)
    first = np.where(prop, s + 1, s + 3)
    length = np.where(prop, np.minimum(alen, 8), np.where(alen == 5, 3, 0))
    idx = first[:, None] + np.arange(8)
    chars = np.where(np.arange(8) < length[:, None], a[np.minimum(idx, n - 1)] if n else 0, 0)
    return np.ascontiguousarray(chars.astype(np.uint8)).view("S8").reshape(-1)


def talker(fr: Frames, idx: np.ndarray) -> np.ndarray:
    """The 2-character talker IDs of frames ``idx`` (``S2``)."""
    a = np.frombuffer(fr.buf, dtype=np.uint8)
    chars = a[fr.start[idx][:, None] + np.array([1, 2])]
    return np.ascontiguousarray(chars).view("S2").reshape(-1)


# --- field conversion --------------------------------------------------------------------

_NUMERIC = np.zeros(256, bool)
_NUMERIC[list(b"0123456789+-.eE")] = True
_NUMERIC[0] = True  # the padding of short items in an S array


def to_float(col: np.ndarray) -> np.ndarray:
    """Numeric fields -> float64; empty or malformed fields -> NaN (never raises)."""
    col = np.asarray(col)
    if col.dtype.kind != "S":
        col = col.astype("S")
    n = len(col)
    out = np.full(n, np.nan)
    if not n or col.dtype.itemsize == 0:
        return out
    chars = np.ascontiguousarray(col).view(np.uint8).reshape(n, col.dtype.itemsize)
    ok = np.flatnonzero(_NUMERIC[chars].all(axis=1) & (chars[:, 0] != 0))
    try:
        out[ok] = col[ok].astype(np.float64)
    except ValueError:  # only digits and signs, yet not a number: "1.2.3", "-", "e5"
        out[ok] = [_float_or_nan(v) for v in col[ok]]
    return out


def _float_or_nan(v: bytes) -> float:
    try:
        return float(v)
    except ValueError:
        return float("nan")


def malformed(f: np.ndarray, numeric: Sequence[int] = (),
              units: Sequence[tuple[int, bytes]] = ()) -> np.ndarray:
    """Rows of fields ``f`` (an ``S`` array) with a numeric field that is not empty yet no
    number, or a unit field that is not empty yet not its unit: damage the checksum missed
    (two flips with one XOR pattern), never a record to keep."""
    bad = np.zeros(len(f), bool)
    for k in numeric:
        bad |= (f[:, k] != b"") & ~np.isfinite(to_float(f[:, k]))  # and 1e999
    for k, unit in units:
        bad |= (f[:, k] != b"") & (f[:, k] != unit)
    return bad


def implausible(f: np.ndarray, ranges: Sequence[tuple[int, float, float]] = (),
                letters: Sequence[tuple[int, bytes]] = (),
                positions: Sequence[tuple[int, float]] = ()) -> np.ndarray:
    """Rows of fields ``f`` with a field that is sent but cannot be what the protocol
    defines: a number outside ``[lo, hi]`` (``ranges``: field, lo, hi), a letter not among
    ``letters`` (field, allowed bytes, e.g. ``b"AV"``), a ``(d)ddmm.mmmm`` with minutes of
    60 or more or degrees above the limit (``positions``: field, 90 or 180). Like
    :func:`malformed`: damage the checksum missed, never a record to keep."""
    bad = np.zeros(len(f), bool)
    for k, lo, hi in ranges:
        v = to_float(f[:, k])
        bad |= (f[:, k] != b"") & ~((v >= lo) & (v <= hi))
    for k, allowed in letters:
        bad |= (f[:, k] != b"") & ~np.isin(f[:, k], [allowed[i:i + 1] for i in
                                                      range(len(allowed))])
    for k, limit in positions:
        v = to_float(f[:, k])
        v = np.where(np.isfinite(v), v, -1.0)  # empty, malformed or 1e999: impossible
        deg = np.floor(v / 100)
        minutes = v - deg * 100
        bad |= (f[:, k] != b"") & ~((v >= 0) & (minutes < 60) & (deg + minutes / 60 <= limit))
    return bad


def to_int(col: np.ndarray, fill: int = -1, dtype: str = "int16") -> np.ndarray:
    """Integer fields; empty, malformed or out-of-range ones -> ``fill``."""
    f = to_float(col)
    info = np.iinfo(dtype)
    good = np.isfinite(f) & (f == np.round(f)) & (f >= info.min) & (f <= info.max)
    return np.where(good, f, fill).astype(dtype)


def hms_to_s(col: np.ndarray) -> np.ndarray:
    """``hhmmss.ss`` -> seconds of the day (NaN when empty or impossible)."""
    v = to_float(col)
    v = np.where(np.isinf(v), np.nan, v)  # 1e999: no time of day
    h = np.floor(v / 10000)
    m = np.floor(v / 100) % 100
    s = v - h * 10000 - m * 100
    ok = (h < 24) & (m < 60) & (s < 61) & (v >= 0)
    return np.where(ok, h * 3600 + m * 60 + s, np.nan)


def ddmm_to_rad(col: np.ndarray, hemi: np.ndarray, negative: bytes) -> np.ndarray:
    """``(d)ddmm.mmmm`` + hemisphere letter -> radians (NaN when empty or impossible)."""
    v = to_float(col)
    v = np.where(np.isinf(v), np.nan, v)  # 1e999: no position
    deg = np.floor(v / 100)
    minutes = v - deg * 100
    ok = (minutes < 60) & (v >= 0)
    sign = np.where(hemi == negative, -1.0, 1.0)
    return np.where(ok, np.deg2rad(sign * (deg + minutes / 60)), np.nan)


def rad_to_ddmm(rad: float, width: int, decimals: int, letters: str) -> str:
    """Radians -> ``(d)ddmm.mmmmm,H`` (the inverse of :func:`ddmm_to_rad`)."""
    if not np.isfinite(rad):
        return ","
    deg = abs(np.rad2deg(rad))
    scale = 10 ** decimals
    total = round(deg * 60 * scale)  # minutes in units of the last digit, carry-safe
    d, m = divmod(total, 60 * scale)
    return (f"{d:0{width}d}{m // scale:02d}.{m % scale:0{decimals}d},"
            f"{letters[1] if rad < 0 else letters[0]}")


def s_to_hms(t_s: float, decimals: int = 2) -> str:
    """Seconds (of the day or since a midnight) -> ``hhmmss.ss``."""
    if not np.isfinite(t_s):
        return ""
    scale = 10 ** decimals
    c = round((t_s % 86400) * scale)
    s, frac = divmod(c, scale)
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h % 24:02d}{m:02d}{s:02d}" + (f".{frac:0{decimals}d}" if decimals else "")


def fmt(v: float, decimals: int) -> str:
    """A number with fixed decimals, or an empty field for NaN."""
    return f"{v:.{decimals}f}" if np.isfinite(v) else ""


def civil_ordinals(year: np.ndarray, month: np.ndarray, day: np.ndarray) -> np.ndarray:
    """Proleptic Gregorian day numbers (``date.toordinal``) of many dates; NaN where the date
    does not exist. Vectorised days-from-civil (H. Hinnant, "chrono-Compatible Low-Level Date
    Algorithms", 2013)."""
    y, m, d = (np.asarray(v, np.int64) for v in (year, month, day))
    leap = (y % 4 == 0) & ((y % 100 != 0) | (y % 400 == 0))
    mdays = np.array([0, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31])[np.clip(m, 0, 12)]
    ok = (m >= 1) & (m <= 12) & (d >= 1) & (d <= mdays + (leap & (m == 2))) & (y >= 1)
    yy = y - (m <= 2)
    era = yy // 400
    yoe = yy - era * 400
    doy = (153 * (m + np.where(m > 2, -3, 9)) + 2) // 5 + d - 1
    doe = yoe * 365 + yoe // 4 - yoe // 100 + doy
    days_1970 = era * 146097 + doe - 719468
    return np.where(ok, days_1970 + 719163, np.nan)  # 1970-01-01 is ordinal 719163


def date_ordinals(col: np.ndarray, order: str) -> np.ndarray:
    """6-digit dates (``ddmmyy`` or ``mmddyy``) -> proleptic Gregorian day numbers (float,
    NaN when empty or impossible). Two-digit years are 1980-2079 (GPS epoch)."""
    v = to_int(col, -1, "int32")
    first, second, yy = v // 10000, (v // 100) % 100, v % 100
    day, month = (first, second) if order == "ddmmyy" else (second, first)
    year = np.where(yy < 80, 2000 + yy, 1900 + yy)
    return np.where(v >= 0, civil_ordinals(year, month, day), np.nan)


def ordinal_to_ddmmyy(ordinal: int, order: str = "ddmmyy") -> str:
    d = date.fromordinal(int(ordinal))
    a, b = (d.day, d.month) if order == "ddmmyy" else (d.month, d.day)
    return f"{a:02d}{b:02d}{d.year % 100:02d}"


class UtcClock:
    """Receiver UTC -> seconds since midnight UTC of the first date seen, unwrapped.

    Feed (time of day, day number or NaN) in stream order. A sentence without a date takes
    the last date and a new day whenever its time of day falls back by more than 12 h
    (midnight). Until the first date arrives the day count starts at 0.
    """

    def __init__(self):
        self.day0: float | None = None   # day number of t = 0
        self.day = 0.0                   # day (relative to day0) of the last time fed
        self.last_tod = np.nan

    def __call__(self, tod_s: np.ndarray, day_number: np.ndarray) -> np.ndarray:
        out = np.full(len(tod_s), np.nan)
        ok = np.flatnonzero(np.isfinite(tod_s))
        if not len(ok):
            return out
        tod, dn = tod_s[ok], day_number[ok]
        back = np.diff(np.concatenate([[self.last_tod], tod])) < -43200
        wraps = np.cumsum(back)
        dated = np.isfinite(dn)
        if self.day0 is None and dated.any():
            k = int(np.argmax(dated))
            self.day0 = float(dn[k] - (self.day + wraps[k]))
        rel = dn - (self.day0 or 0.0)
        last = np.maximum.accumulate(np.where(dated, np.arange(len(tod)), -1))
        li = np.maximum(last, 0)
        day = np.where(last >= 0, rel[li] + wraps - wraps[li], self.day + wraps)
        out[ok] = day * 86400 + tod
        self.day, self.last_tod = float(day[-1]), float(tod[-1])
        return out


# --- the decoder base --------------------------------------------------------------------

class NmeaDecoder(Decoder):
    """Frames sentences and hands them to :meth:`records`; keeps the counters.

    ``bytes_skipped`` counts every consumed byte outside a well-formed sentence (garbage,
    rejected frames); ``bytes_not_routed`` the valid sentences this driver does not use (also
    counted by type in :attr:`ignored`, and so are used sentences whose values fail a
    plausibility check); ``resyncs`` counts the runs of garbage.
    """

    def __init__(self, instrument: Instrument, *, max_length: int = 82,
                 require_checksum: bool = True):
        super().__init__(instrument)
        self.max_length = max_length
        self.require_checksum = require_checksum
        self.ignored: dict[str, int] = {}
        self.rejected = 0
        self._junk_pending = False

    @abc.abstractmethod
    def records(self, fr: Frames) -> tuple[dict[str, Records], np.ndarray]:
        """Records per stream from the frames, and the indices of the frames used."""

    def parse(self, buf: bytes, offset: int, final: bool) -> tuple[dict[str, Records], int]:
        fr = frame(buf, offset, final, max_length=self.max_length,
                   require_checksum=self.require_checksum)
        out, used = self.records(fr)
        c = self.counters
        c.bad_checksums += fr.bad_checksums
        # a run of garbage is counted once, when the next good sentence ends it
        if len(fr.start):
            c.resyncs += int(fr.start[0] > 0 or self._junk_pending)
            c.resyncs += int(np.count_nonzero(fr.start[1:] > fr.end[:-1]))
            self._junk_pending = fr.consumed > fr.end[-1]
        else:
            self._junk_pending = self._junk_pending or fr.consumed > 0
        self.rejected += fr.rejected
        used_bytes = int(np.sum(fr.end[used] - fr.start[used])) if len(used) else 0
        unused = np.ones(len(fr.start), bool)
        unused[used] = False
        # well-formed sentences this driver has no stream for are not corruption
        not_routed = int(np.sum(fr.end[unused] - fr.start[unused]))
        c.bytes_not_routed += not_routed
        c.bytes_skipped += fr.consumed - used_bytes - not_routed
        if unused.any():
            types, counts = np.unique(fr.key[unused].view(np.uint64), return_counts=True)
            for t, k in zip(types.view("S8"), counts, strict=True):
                name = t.decode("ascii", "replace") or "?"
                self.ignored[name] = self.ignored.get(name, 0) + int(k)
        return out, fr.consumed


def merge(parts: Sequence[Records]) -> Records:
    """Join record batches of one stream from different sentence types, in byte order."""
    parts = [p for p in parts if len(p["byte_end"])]
    if not parts:
        return {}
    if len(parts) == 1:
        return parts[0]
    joined = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.argsort(joined["byte_end"], kind="stable")
    return {k: v[order] for k, v in joined.items()}


def nonempty(**streams: Records) -> dict[str, Records]:
    """The streams that have at least one record."""
    return {name: r for name, r in streams.items() if r and len(r["byte_end"])}
