"""Decoding an instrument's raw bytes onto the session clock, in windows when it is long.

:func:`decode_bytes` feeds a driver's incremental decoder a block at a time and times its
records (:mod:`ns1002_core.nav.timebase`); ``ns1002_core.pipeline`` runs it for every
``/raw`` group. For a long stream (docs/batch.md#memory) :class:`Spill` writes the decoded
columns to the results file window by window, and :class:`DiskColumn` hands such a column
to the plugins. Here, beside the time base, because the kernel may import only ``nav``;
nothing but numpy, the decoder it is given and an h5py group.
"""

from __future__ import annotations

import itertools
import logging
from typing import Any

import numpy as np

from ns1002_core.nav import timebase

log = logging.getLogger("ns1002_core.pipeline")  # the runner's messages, as before the move
Records = dict[str, np.ndarray]


def decode_bytes(inst, data: bytes, chunk_t_s: np.ndarray | None = None,
                 chunk_end: np.ndarray | None = None, *, baudrate: float | None = None,
                 block: int = 1 << 20, reconnects_s: np.ndarray | None = None,
                 name: str = "", spill=None) -> tuple[dict[str, Records], dict[str, Any],
                                                      dict[str, timebase.ClockFit]]:
    """Decode one instrument's raw bytes (``data``: bytes, or a dataset read a ``block`` at a
    time) and put every record on the session clock.

    Returns ``(records by stream, decoder counters, clock fits by stream)``. Records gain
    ``t_rx_s`` and ``t_s`` columns (see :mod:`ns1002_core.nav.timebase`); ``reconnects_s`` are
    the recorder's reconnect times (the clock fit is cut there). ``spill(stream, pieces)``
    (a :class:`Spill`) sees the pieces after each block and returns those
    to keep.
    """
    dec = inst.decoder()
    parts: dict[str, list[Records]] = {}
    blocks = (dec.feed(data[pos:pos + block]) for pos in range(0, max(len(data), 1), block))
    for decoded in itertools.chain(blocks, [None]):  # None: the end, where the tail is flushed
        for sname, recs in (dec.finish() if decoded is None else decoded).items():
            parts.setdefault(sname, []).append(recs)
        parts = {sname: spill(sname, p) for sname, p in parts.items()} if spill else parts
    out: dict[str, Records] = {}
    clocks: dict[str, timebase.ClockFit] = {}
    for spec in inst.streams:
        # joined a column at a time, letting each column's pieces go: its size, not twice it
        pieces = [p for p in parts.pop(spec.name, []) if len(p["byte_end"])]
        recs = (pieces[0] if len(pieces) == 1 else spec.empty() if not pieces else
                {k: np.concatenate([p.pop(k) for p in pieces]) for k in list(pieces[0])})
        if chunk_t_s is not None and chunk_end is not None:
            recs["t_rx_s"] = timebase.reception_times(recs["byte_end"], chunk_t_s, chunk_end,
                                                      baudrate)
        else:
            recs["t_rx_s"] = np.full(len(recs["byte_end"]), np.nan)
        t_first = timebase.first_byte_times(recs, baudrate)
        recs["t_s"] = t_first
        if "t_dev_s" in recs and len(recs["byte_end"]):
            who = f"{name or inst.name}.{spec.name}"
            t_s, t_dev, fit = timebase.sync_clock(
                recs["t_dev_s"], t_first, wrap_s=inst.clock_wrap_s(spec.name), name=who,
                reconnects_s=reconnects_s)
            if fit.method == "reception":
                if np.isfinite(t_first).any():
                    log.info("%s: no device time in the records; timed from reception "
                             "(t_rx_s)", who)
            else:
                recs["t_s"], recs["t_dev_s"] = t_s, t_dev
                clocks[spec.name] = fit
        out[spec.name] = recs
    return out, dec.counters.as_dict(), clocks


class DiskColumn(np.lib.mixins.NDArrayOperatorsMixin):
    """A column left in an HDF5 dataset (a long run's 134 Hz stream, docs/batch.md#memory):
    a slice reads only its rows; any other use reads the whole column, as an array."""

    def __init__(self, dataset):
        self.ds = dataset
        self.shape, self.dtype, self.ndim = dataset.shape, dataset.dtype, dataset.ndim

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key):
        return self.ds[key] if isinstance(key, slice | int) else np.asarray(self)[key]

    def __array__(self, dtype=None, copy=None):
        return self.ds[()] if dtype is None else self.ds[()].astype(dtype)

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        inputs = [np.asarray(x) if isinstance(x, DiskColumn) else x for x in inputs]
        return getattr(ufunc, method)(*inputs, **kwargs)

    def __getattr__(self, name: str):  # .mean(), .copy(), ...: those of the whole column
        if name.startswith("__"):  # numpy's protocol probes (__array_interface__, ...)
            raise AttributeError(name)
        return getattr(np.asarray(self), name)


class FusedSpill:
    """A filter's extras stored in ``fused/<name>/extras`` of the results file while the
    filter runs (:attr:`ns1002_core.interfaces.Context.spill`: a day's forward pass need
    not stay in memory beside its smoothed one), and read back from there when used."""

    def __init__(self, h5, name: str):  # h5: the results file (h5py.File)
        self.h5, self.path = h5, f"fused/{name}"

    def __call__(self, key: str, value: np.ndarray, unit: str = "") -> DiskColumn:
        g = self.h5.require_group(self.path)
        g.attrs["spilled"] = True  # Session.write_fused then keeps the group
        ds = g.create_dataset(f"extras/{key}", data=value)
        ds.attrs["unit"] = unit
        return DiskColumn(ds)

    def stored(self) -> dict[str, tuple[DiskColumn, str]]:
        """Every stored extra of the filter (spilled or written with its result)."""
        g = self.h5[self.path].get("extras", {})
        return {k: (DiskColumn(v), str(v.attrs.get("unit", ""))) for k, v in g.items()}


class Spill:
    """Writes a long stream's decoded columns to the results file window by window and keeps
    only what the clock fit needs (``TIMING``) in memory: the runner's peak then depends on
    the window, not the session's length (docs/batch.md#memory). Called by
    ``pipeline.decode_bytes`` with a stream's pieces after each window."""

    RECORDS = 1 << 20  # a stream longer than this (about 2 h at 134 Hz) is spilled
    TIMING = ("byte_end", "byte_start", "t_dev_s")

    def __init__(self, h5, instrument: str):  # h5: the results file (h5py.File)
        self.h5, self.instrument, self.groups = h5, instrument, {}

    def __call__(self, stream: str, pieces: list[dict[str, np.ndarray]]):
        if stream not in self.groups:
            if sum(len(p["byte_end"]) for p in pieces) <= self.RECORDS:
                return pieces
            self.groups[stream] = g = self.h5.require_group(f"streams/{self.instrument}/{stream}")
            g.attrs["spilled"] = True
        g = self.groups[stream]
        for p in pieces:
            for col in [c for c in p if c not in self.TIMING]:
                v = p.pop(col)
                if col not in g:
                    g.create_dataset(col, data=v, maxshape=(None, *v.shape[1:]),
                                     chunks=(1 << 14, *v.shape[1:]))
                else:
                    g[col].resize(g[col].shape[0] + len(v), axis=0)
                    g[col][-len(v):] = v
        return pieces

    def columns(self, stream: str) -> dict[str, DiskColumn]:
        """The spilled columns of ``stream`` (none when it stayed in memory)."""
        g = self.groups.get(stream)
        return {} if g is None else {c: DiskColumn(g[c]) for c in g}
