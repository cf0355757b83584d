"""Vectorised framing of fixed-length binary packets (shared by the imu400cc and gx1 drivers).

A packet starts with a header byte that fixes its length and ends with a checksum. Finding
packets in a byte buffer without per-byte Python work:

0. a buffer that is a clean run of one packet type from its first byte (the usual case) is
   checked in one pass, one packet per row; otherwise:
1. every header byte with a complete window is a *candidate*; all candidates' checksums are
   verified at once (cumulative sums, so each check is two look-ups);
2. a passing candidate is *strong* when another passing one starts where it ends (or it starts
   right after the previous call's last packet): packets of a stream chain end to start;
3. strong candidates are taken greedily forward (earliest first, no overlap);
4. *weak* (isolated) passing candidates fill the gaps left, those on the grid of the
   neighbouring packets first (and only those, where the gap's two ends share one grid). The
   grid of the previous call's last packet is kept across the chunk boundary, and a weak
   candidate off it with no packet after it yet waits for more bytes (``BLIND_WAIT``).

Why not plain greedy over all passing candidates: a header value inside a payload (0xFF is the
high byte of every small negative int16) passes an 8-bit checksum once in 256; after a corrupted
packet, plain greedy would take such a window and lose the intact packet that overlaps it.
Requiring a chain (steps 2-3) makes a false pick need two independent checksum accidents.
"""

from __future__ import annotations

import abc
import bisect
import functools
from collections.abc import Callable, Mapping

import attrs
import numpy as np

from ns1002_core.interfaces import Decoder, Instrument
from ns1002_core.streams import Records

#: check_rows(rows) -> bool array: do the packets in the rows of ``rows`` (m, length) pass?
CheckRows = Callable[[np.ndarray], np.ndarray]
#: check(arr, starts, lengths) -> bool array: do the packets of ``lengths`` (array) at
#: ``starts`` (ascending) pass their checksum?
Check = Callable[[np.ndarray, np.ndarray, int], np.ndarray]


@attrs.frozen
class Framing:
    """Result of :func:`frame` on one buffer (offsets relative to the buffer)."""

    starts: np.ndarray      # int64, committed packets, ascending
    lengths: np.ndarray     # int64, their lengths
    consumed: int           # bytes the caller may drop (committed packets + skipped bytes)
    skipped: int            # bytes consumed that belong to no committed packet
    stretches: int          # skipped stretches starting in this buffer (resyncs)
    bad: int                # failed candidates in the skipped stretches (non-overlapping)
    ends_in_skip: bool      # the consumed part ends with skipped bytes


def greedy(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Earliest-first non-overlapping choice of intervals ``[starts, ends)`` (starts ascending).

    Returns a bool mask. Python work happens only where the choice is not simply "the next
    one" (an interval overlapping its successor), so a clean stream costs one numpy pass.
    """
    n = len(starts)
    if n == 0:
        return np.zeros(0, dtype=bool)
    irregular = np.flatnonzero(starts[1:] < ends[:-1])  # overlaps its successor
    nxt = np.searchsorted(starts, ends[irregular], side="left").tolist()  # first after its end
    irr = irregular.tolist()
    edges = np.zeros(n + 1, dtype=np.int64)  # +1 where a taken run starts, -1 after it ends
    i = 0
    while i < n:
        k = bisect.bisect_left(irr, i)
        j = irr[k] if k < len(irr) else n - 1  # the run i..j is taken; then jump past j
        edges[i] += 1
        edges[j + 1] -= 1
        i = nxt[k] if k < len(irr) else n
    return np.cumsum(edges[:-1]) > 0


def _member(values: np.ndarray, sorted_set: np.ndarray) -> np.ndarray:
    """values in sorted_set (sorted_set ascending), vectorised."""
    if len(sorted_set) == 0:
        return np.zeros(len(values), dtype=bool)
    idx = np.minimum(np.searchsorted(sorted_set, values), len(sorted_set) - 1)
    return sorted_set[idx] == values


def _chained(p: np.ndarray, e: np.ndarray) -> np.ndarray:
    """For candidates ``[p, e)`` (p ascending): does another start at e[i] or end at p[i]?
    The usual case, the neighbour in the array, is checked first without a search."""
    n = len(p)
    nxt = np.zeros(n, dtype=bool)
    nxt[:-1] = p[1:] == e[:-1]
    out = nxt.copy()
    out[1:] |= nxt[:-1]
    rest = np.flatnonzero(~out)
    if len(rest):
        e_sorted = e if np.all(e[1:] >= e[:-1]) else np.sort(e)  # sorted unless lengths mix
        out[rest] = _member(e[rest], p) | _member(p[rest], e_sorted)
    return out


def _overlaps(a: np.ndarray, b: np.ndarray, s: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Does ``[a, b)`` overlap any of the disjoint, ascending intervals ``[s, e)``?"""
    if len(s) == 0:
        return np.zeros(len(a), dtype=bool)
    idx = np.searchsorted(e, a, side="right")  # first interval ending after a
    ok = idx < len(s)
    out = np.zeros(len(a), dtype=bool)
    out[ok] = s[idx[ok]] < b[ok]
    return out


@functools.lru_cache(maxsize=16)
def _sums(lengths: tuple[int, ...], limit: int) -> np.ndarray:
    """reach[d]: can ``d`` bytes be a run of whole packets of these lengths?"""
    reach = np.zeros(limit + 1, dtype=bool)
    reach[0] = True
    for d in range(1, limit + 1):
        reach[d] = any(d >= n and reach[d - n] for n in lengths)
    return reach


def _on_grid(d: np.ndarray, wl: np.ndarray, lengths: tuple[int, ...]) -> np.ndarray:
    """Is a distance ``d`` (bytes, -1: no neighbour) a run of whole packets? One length: a
    multiple of the candidate's; mixed lengths: a sum of packet lengths (up to 16 long
    packets; farther neighbours tell nothing)."""
    if len(lengths) == 1:
        return (d >= 0) & (d % wl == 0)
    limit = 16 * max(lengths)
    reach = _sums(lengths, limit)
    return (d >= 0) & (d <= limit) & reach[np.clip(d, 0, limit)]


#: an off-grid weak candidate with no packet after it waits until this many longest packets
#: of bytes follow its start: room for 4 damaged packets and two chained intact ones after
BLIND_WAIT = 6
#: no previous packet (a distance to it is never on a grid)
_NONE = np.iinfo(np.int64).min // 4


def _fill_weak(ws: np.ndarray, wl: np.ndarray, ss: np.ndarray, se: np.ndarray,
               linked_at_zero: bool, lengths: tuple[int, ...] | None = None,
               prev_end: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weak candidates ``ws`` (lengths ``wl``) that fit between the strong picks ``[ss, se)``;
    ``prev_end``: where the previous call's last packet ended (<= 0; None: no packet yet), so
    the grid is not forgotten at a chunk boundary. Returns the chosen starts, lengths, and
    which of them are *blind*: off the grid of the packet before them with none after them in
    the buffer yet (the caller may wait for more bytes to decide those).

    Those on the grid of a neighbouring pick go first. In a gap whose two ends are on one grid
    (bytes were damaged, none inserted or lost) a real packet can only be on that grid, so
    off-grid candidates there are refused: they are windows starting inside a payload. That
    holds for one packet length only: where replies of several ``lengths`` mix, a gap may
    hold packets of any of them, so nothing is refused; candidates a whole run of packets
    away from a neighbouring pick still go first (a window shifted into a damaged packet's
    payload is not, so the intact packet it overlaps wins).
    """
    lengths = lengths or tuple(sorted(set(wl.tolist())))
    keep = ~_overlaps(ws, ws + wl, ss, se)
    ws, wl = ws[keep], wl[keep]
    if len(ws) == 0:
        return ws, wl, np.zeros(0, bool)
    gap = np.searchsorted(ss, ws)  # index of the next strong pick
    first = 0 if linked_at_zero else (_NONE if prev_end is None else prev_end)
    se0 = np.concatenate([[first], se])  # previous pick's end (_NONE: none)
    ss1 = np.concatenate([ss, [-1]])     # next pick's start (-1: none)
    before, nxt = se0[gap], ss1[gap]
    known = before > _NONE
    on_prev = known & _on_grid(np.where(known, ws - before, -1), wl, lengths)
    on_next = (nxt >= 0) & _on_grid(nxt - ws - wl, wl, lengths)
    one_grid = (len(lengths) == 1) & known & (nxt >= 0) & ((nxt - before) % wl == 0)
    aligned = on_prev | on_next
    keep = aligned | ~one_grid
    blind = known & (nxt < 0) & ~on_prev
    ws, wl, gap, aligned, blind = ws[keep], wl[keep], gap[keep], aligned[keep], blind[keep]
    order = np.lexsort((ws, ~aligned, gap))
    chosen: list[int] = []
    taken: list[tuple[int, int]] = []  # picks in the current gap (they cannot overlap others)
    current = -1
    for i in order.tolist():
        if gap[i] != current:
            current, taken = gap[i], []
        a, b = int(ws[i]), int(ws[i] + wl[i])
        if all(b <= s or a >= e for s, e in taken):
            taken.append((a, b))
            chosen.append(i)
    chosen.sort()
    return ws[chosen], wl[chosen], blind[chosen]


def frame(arr: np.ndarray, lengths: Mapping[int, int], check: Check, *, final: bool,
          linked_at_zero: bool, check_rows: CheckRows | None = None,
          prev_end: int | None = None) -> Framing:
    """Find the packets in ``arr`` (uint8).

    lengths : header byte -> packet length (bytes, including header and checksum)
    check : the checksum test (see :data:`Check`)
    final : no more bytes will come; otherwise packets whose choice could still change with
        the next bytes (those starting in the last ``2 * max length - 1`` bytes) are left for
        the next call
    linked_at_zero : the previous call's last packet ended at ``arr[0]``
    prev_end : where the previous call's last packet ended relative to ``arr[0]`` (<= 0),
        None when there was none: weak candidates keep its grid across the chunk boundary
    check_rows : for one packet length, the checksum test on an ``(m, length)`` array of
        packets laid end to end; with it a buffer that is such a clean run from its first byte
        (the usual case) is framed in one pass, with the same result as the general search
    """
    n = len(arr)
    lmax = max(lengths.values())
    horizon = n if final else max(n - 2 * lmax + 1, 0)
    if horizon == 0:  # nothing can be decided yet: wait for more bytes
        empty = np.zeros(0, dtype=np.int64)
        return Framing(empty, empty, 0, 0, 0, 0, ends_in_skip=False)
    if len(lengths) == 1:
        ((header, length),) = lengths.items()
        m = n // length
        if check_rows is not None and m >= 2:
            rows = arr[:m * length].reshape(m, length)
            if np.all(rows[:, 0] == header) and np.all(check_rows(rows)):
                # every packet chains to a neighbour: the general search would take them all
                k = min(m, -(-horizon // length))  # those starting before the horizon
                consumed = max(k * length, horizon)
                starts = np.arange(k, dtype=np.int64) * length
                return Framing(starts, np.full(k, length, dtype=np.int64), consumed,
                               consumed - k * length, int(consumed > k * length), 0,
                               ends_in_skip=consumed > k * length)
        pos = np.flatnonzero(arr[:max(n - length + 1, 0)] == header)
        lc = np.full(len(pos), length, dtype=np.int64)
    else:
        table = np.zeros(256, dtype=np.int64)
        table[list(lengths)] = list(lengths.values())
        pos = np.flatnonzero(np.isin(arr, list(lengths)))
        lc = table[arr[pos]]
        fits = pos + lc <= n
        pos, lc = pos[fits], lc[fits]
    pos = pos.astype(np.int64)
    ok = check(arr, pos, lc) if len(pos) else np.zeros(0, dtype=bool)
    p, lp = pos[ok], lc[ok]
    e = p + lp

    # strong: chained to another passing candidate (or to the previous call's last packet)
    strong = _chained(p, e)
    if linked_at_zero and len(p) and p[0] == 0:
        strong[0] = True
    ss, sl = p[strong], lp[strong]
    take = greedy(ss, ss + sl)
    ss, sl = ss[take], sl[take]
    ws, wl, blind = _fill_weak(p[~strong], lp[~strong], ss, ss + sl, linked_at_zero,
                               tuple(sorted(set(lengths.values()))), prev_end)
    late = blind & (ws > n - BLIND_WAIT * lmax)
    if not final and late.any():
        # off the grid with nothing after it yet: a window into damaged packets, or a packet
        # after lost bytes; the next bytes tell (two chained packets on the grid after it)
        horizon = min(horizon, int(ws[late].min()))
    starts = np.concatenate([ss, ws])
    lens = np.concatenate([sl, wl])
    if len(ws):
        o = np.argsort(starts, kind="stable")
        starts, lens = starts[o], lens[o]

    commit = starts < horizon
    starts, lens = starts[commit], lens[commit]
    last_end = int(starts[-1] + lens[-1]) if len(starts) else 0
    consumed = max(last_end, horizon)

    # skipped stretches: before, between and after the committed packets
    bounds_s = np.concatenate([[0], starts + lens])          # stretch starts
    bounds_e = np.concatenate([starts, [consumed]])          # stretch ends
    sizes = bounds_e - bounds_s
    skipped = int(sizes.sum())
    stretches = int((sizes > 0).sum())

    fb, fl = pos[~ok], lc[~ok]
    bad = 0
    if len(fb) and skipped:
        inside = (fb < consumed) & ~_overlaps(fb, fb + 1, starts, starts + lens)
        fb, fl = fb[inside], fl[inside]
        bad = int(greedy(fb, fb + fl).sum())
    return Framing(starts, lens, consumed, skipped, stretches, bad,
                   ends_in_skip=bool(sizes[-1] > 0))


def gather(arr: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    """The packets at ``starts`` as an ``(n, length)`` uint8 array (a view when contiguous:
    non-overlapping packets spanning exactly n * length bytes lie end to end)."""
    n = len(starts)
    if n and starts[-1] - starts[0] == (n - 1) * length:
        s0 = int(starts[0])
        return arr[s0:s0 + n * length].reshape(n, length)
    return np.lib.stride_tricks.sliding_window_view(arr, length)[starts]  # row copies


class Timer16:
    """A 16-bit device timer unwrapped into a tick count from the first packet, across calls.

    step = (current - previous) mod 2^16, or (previous - current) for a down-counter: right
    while packets come faster than one timer period."""

    def __init__(self, down: bool):
        self.down = down
        self.last: int | None = None
        self.total = 0

    def __call__(self, ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ticks (n,) raw -> (ticks since the first packet, step from the previous), int64."""
        ticks = ticks.astype(np.int64)
        prev = np.empty_like(ticks)
        prev[0] = ticks[0] if self.last is None else self.last
        prev[1:] = ticks[:-1]
        step = ((prev - ticks) if self.down else (ticks - prev)) % 65536
        total = self.total + np.cumsum(step)
        self.last, self.total = int(ticks[-1]), int(total[-1])
        return total, step


class FramedDecoder(Decoder):
    """Incremental decoder on :func:`frame`: subclasses give the packet table and checksum
    and implement :meth:`decode`; framing counters are kept here."""

    def __init__(self, instrument: Instrument, lengths: Mapping[int, int], check: Check,
                 check_rows: CheckRows | None = None):
        super().__init__(instrument)
        self.lengths, self.check, self.check_rows = dict(lengths), check, check_rows
        self._linked = False    # the last call ended right after a packet
        self._in_skip = False   # the last call ended inside skipped bytes
        self._last_end: int | None = None  # absolute end of the last packet committed

    def parse(self, buf: bytes, offset: int, final: bool) -> tuple[dict[str, Records], int]:
        arr = np.frombuffer(buf, dtype=np.uint8)
        fr = frame(arr, self.lengths, self.check, final=final, linked_at_zero=self._linked,
                   check_rows=self.check_rows,
                   prev_end=None if self._last_end is None else self._last_end - offset)
        c = self.counters
        c.bytes_skipped += fr.skipped
        c.bad_checksums += fr.bad
        continued = self._in_skip and fr.stretches and (not len(fr.starts) or fr.starts[0] > 0)
        c.resyncs += fr.stretches - int(bool(continued))  # a stretch split by the chunking
        if fr.consumed:
            self._in_skip = fr.ends_in_skip
            self._linked = bool(len(fr.starts)) and not fr.ends_in_skip
        if not len(fr.starts):
            return {}, fr.consumed
        self._last_end = offset + int(fr.starts[-1] + fr.lengths[-1])
        return self.decode(arr, fr.starts, fr.lengths, offset), fr.consumed

    @abc.abstractmethod
    def decode(self, arr: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
               offset: int) -> dict[str, Records]:
        """Records of the packets at ``starts`` (buffer offsets; ``offset`` makes them
        absolute) with their ``byte_end``."""


def merge_timed(records: Mapping[str, Records], who: str) -> tuple[Records, np.ndarray]:
    """An emulator's records: every stream's columns in one table (one packet carries them
    all) and its ``t_s``, the emulator seconds at which each packet is due."""
    cols: Records = {}
    for recs in records.values():
        cols.update(recs)
    if "t_s" not in cols:
        raise ValueError(f"{who} emulator: records need a t_s column (emulator seconds at "
                         f"which each packet is due)")
    return cols, np.asarray(cols["t_s"], dtype=np.float64)
