"""Conformance checks that any plugin can run on itself, one per kind.

>>> from ns1002_core.testing import check_instrument, check_position_source
>>> check_instrument(MyDriver)                      # doctest: +SKIP
>>> check_position_source(MySource, ctx)            # doctest: +SKIP

``check_instrument`` (drivers), ``check_calibration``, ``check_position_source`` (with its live
form against its batch form), ``check_filter``, ``check_presenter``, and
``check_live_timing`` (the live runner times records as the batch runner does).

It raises ``AssertionError`` with a message saying which property failed. Use it from a
third-party plugin's own test suite.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from ns1002_core.interfaces import (
    Calibration,
    CalibrationResult,
    Context,
    Decoder,
    Encoded,
    Filter,
    Instrument,
    PositionSource,
    Presenter,
    StreamInput,
)
from ns1002_core.streams import Records, concat
from ns1002_core.track import FusedResult, Track


def decode_all(inst: Instrument, data: bytes, chunks: list[int] | None = None
               ) -> tuple[dict[str, Records], Decoder]:
    """Decode ``data`` fed in chunks of the given sizes (all at once if None)."""
    dec = inst.decoder()
    parts: dict[str, list[Records]] = {}
    pos = 0
    for size in chunks or [len(data)]:
        for name, recs in dec.feed(data[pos:pos + size]).items():
            parts.setdefault(name, []).append(recs)
        pos += size
    if pos < len(data):
        for name, recs in dec.feed(data[pos:]).items():
            parts.setdefault(name, []).append(recs)
    for name, recs in dec.finish().items():
        parts.setdefault(name, []).append(recs)
    return {name: concat(p) for name, p in parts.items()}, dec


POSITIONAL = ("byte_end", "byte_start")  # where a record lies in the byte stream


def _strip(recs: Records) -> Records:
    return {k: v for k, v in recs.items() if k not in POSITIONAL}


def _equal(a: Records, b: Records) -> bool:
    if a.keys() != b.keys():
        return False
    return all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a)


def _random_chunks(rng: np.random.Generator, n: int) -> list[int]:
    sizes = []
    while sum(sizes) < n:
        sizes.append(int(rng.integers(1, 40)))
    return sizes


def check_instrument(cls: type[Instrument], options=None, *, seed: int = 0,
                     checksummed: bool = True) -> None:
    """Run the driver contract on ``cls``:

    1. metadata: name, description, streams;
    2. round trip: decode(encode(x)) is a fixed point after one quantisation, and the encoder
       is byte-stable;
    3. chunking: any chunking decodes to the same records and byte offsets;
    4. garbage between records is skipped and counted, no record lost;
    5. random bytes never raise;
    6. (``checksummed``) a corrupted byte inside a record never yields a wrong record.
    """
    rng = np.random.default_rng(seed)
    assert cls.name, f"{cls.__qualname__}: set the `name` class attribute"
    assert cls.description, f"{cls.name}: set `description`"
    assert cls.streams, f"{cls.name}: declare its `streams`"
    inst = cls(options)
    examples = inst.example(rng)
    assert examples, f"{cls.name}.example() returned no streams"
    for stream, sample in examples.items():
        spec = inst.stream(stream)
        enc = inst.encode(stream, sample)
        assert isinstance(enc, Encoded), f"{cls.name}.encode must return Encoded"
        n = len(next(iter(sample.values())))
        assert len(enc.ends) == n, (
            f"{cls.name}.encode({stream}): {len(enc.ends)} ends for {n} records")
        decoded, dec = decode_all(inst, enc.data)
        got = decoded.get(stream)
        assert got is not None and len(got["byte_end"]) == n, (
            f"{cls.name}: {stream}: decoded {0 if got is None else len(got['byte_end'])} of {n} "
            f"records; counters {dec.counters}")
        assert np.array_equal(got["byte_end"], enc.ends), f"{cls.name}: {stream}: byte_end != ends"
        for c in spec.columns:
            assert c.name in got, f"{cls.name}: {stream}: column {c.name} missing"
            assert got[c.name].dtype == np.dtype(c.dtype), (
                f"{cls.name}: {stream}.{c.name}: dtype {got[c.name].dtype}, declared {c.dtype}")
        again = inst.encode(stream, _strip(got))
        assert again.data == enc.data, f"{cls.name}: {stream}: encode(decode(b)) != b"
        assert dec.counters.bad_checksums == 0 and dec.counters.bytes_skipped == 0, (
            f"{cls.name}: {stream}: clean stream gave counters {dec.counters}")

        # any chunking
        chunked, _ = decode_all(inst, enc.data, _random_chunks(rng, len(enc.data)))
        assert _equal(chunked[stream], got), f"{cls.name}: {stream}: chunking changed the records"
        ones, _ = decode_all(inst, enc.data[:400], [1] * min(400, len(enc.data)))
        ref, _ = decode_all(inst, enc.data[:400])
        assert _equal(ones.get(stream, {}), ref.get(stream, {})), (
            f"{cls.name}: {stream}: byte-by-byte feeding changed the records")

        # garbage in front and between records
        starts = np.concatenate([[0], enc.ends[:-1]])
        pieces = []
        for a, b in zip(starts, enc.ends, strict=True):
            pieces.append(enc.data[a:b])
            if rng.random() < 0.3:
                pieces.append(bytes(rng.integers(0, 256, int(rng.integers(1, 8)), dtype=np.uint8)))
        noisy = b"\x00\x13garbage" + b"".join(pieces)
        dirty, ddec = decode_all(inst, noisy)
        if checksummed:
            # no wrong record may be accepted; (almost) all intact ones found
            _assert_subset(cls.name, stream, dirty.get(stream), got)
            assert len(dirty.get(stream, {"byte_end": []})["byte_end"]) >= 0.9 * n, (
                f"{cls.name}: {stream}: garbage between records lost too many records")
        assert ddec.counters.bytes_skipped > 0, f"{cls.name}: skipped bytes were not counted"

        # random bytes never raise
        for _ in range(5):
            decode_all(inst, bytes(rng.integers(0, 256, 2000, dtype=np.uint8)),
                       _random_chunks(rng, 2000))

        if checksummed:
            data = bytearray(enc.data)
            k = int(rng.integers(1, len(enc.ends)))
            a, b = int(starts[k]), int(enc.ends[k])
            pos = int(rng.integers(a + 1, b - 1)) if b - a > 2 else a
            data[pos] ^= 0x04
            bad, _ = decode_all(inst, bytes(data))
            _assert_subset(cls.name, stream, bad.get(stream), got)


def _assert_subset(name: str, stream: str, part: Records | None, full: Records) -> None:
    """Every record of ``part`` equals some record of ``full``."""
    if part is None:
        return
    keys = [k for k in full if k not in POSITIONAL]
    full_rows = {tuple(np.asarray(full[k][i]).tobytes() for k in keys)
                 for i in range(len(full["byte_end"]))}
    for i in range(len(part["byte_end"])):
        row = tuple(np.asarray(part[k][i]).tobytes() for k in keys)
        assert row in full_rows, f"{name}: {stream}: accepted a corrupted record #{i}"


def check_silent_device(inst: Instrument, phase: str = "open") -> str:
    """Serve the driver's emulator on a real pty, silenced like a dead unit, and run the
    ``phase`` commands: they must fail with a DeviceError naming the port and the expected
    reply. Returns the error message (for further checks)."""
    import attrs

    from ns1002_core.errors import DeviceError
    from ns1002_core.live.emulation import PtyServer
    from ns1002_core.live.serialio import open_port, run_commands

    cmds = [attrs.evolve(c, timeout_s=0.1, retries=2) for c in inst.commands(phase)]
    expected = [c.expect for c in cmds if c.expect is not None]
    assert expected, f"{inst.name}: the {phase!r} commands expect no reply to check"
    server = PtyServer(inst.emulator()).start()
    server.silent.set()
    try:
        ser = open_port(server.port, inst.serial)
        try:
            run_commands(ser, cmds, instrument=inst.name)
        except DeviceError as exc:
            message = str(exc)
        else:
            raise AssertionError(f"{inst.name}: a silent device passed the {phase!r} sequence")
        finally:
            ser.close()
    finally:
        server.close()
    assert server.port in message, f"{inst.name}: the error does not name the port: {message}"
    assert repr(expected[0]) in message, f"{inst.name}: the error does not name the reply"
    return message


def read_emulated(inst: Instrument, emulator, seconds: float, *, speed: float = 1.0,
                  send: bytes = b"") -> bytes:
    """What a host reads in ``seconds`` from ``emulator`` served on a real pty, through
    pyserial with the driver's serial settings (``send`` is written first)."""
    import time

    from ns1002_core.live.emulation import serve_pty
    from ns1002_core.live.serialio import open_port

    with serve_pty(emulator, speed=speed) as port:
        ser = open_port(port, inst.serial)
        try:
            if send:
                ser.write(send)
            got, t_end = b"", time.monotonic() + seconds
            while time.monotonic() < t_end:
                got += ser.read(4096)
        finally:
            ser.close()
    return got


# --- processing plugins ------------------------------------------------------------------------
#
# Each check runs the plugin on a context you build (as the batch runner would: see
# ``ns1002_core.pipeline.step_context``) and asserts what every plugin of its kind promises.
# Those with a live form also feed the same input in time-ordered chunks to ``live(ctx)``
# and assert the live epochs equal the batch ones: batch and live give the same positions.

def check_track(track: Track, who: str) -> None:
    """A Track's invariants: increasing finite times, finite positions, symmetric
    covariances with a non-negative diagonal, columns of matching length."""
    n = len(track)
    assert n > 0, f"{who}: the track is empty"
    assert np.all(np.isfinite(track.t_s)) and np.all(np.diff(track.t_s) > 0), (
        f"{who}: t_s must be finite and strictly increasing")
    assert track.enu_m.shape == (n, 3) and np.all(np.isfinite(track.enu_m)), (
        f"{who}: enu_m must be finite, shape (n, 3)")
    cov = track.cov_enu_m2
    assert cov.shape == (n, 3, 3), f"{who}: cov_enu_m2 must have shape (n, 3, 3)"
    assert np.allclose(cov, cov.swapaxes(1, 2), rtol=1e-9, atol=1e-12), (
        f"{who}: cov_enu_m2 must be symmetric")
    assert np.all(np.diagonal(cov, axis1=1, axis2=2) >= 0), f"{who}: negative variances"


def _part(value: Any, keep: np.ndarray) -> Any:
    """The rows ``keep`` of records (dict of columns) or of a Track."""
    if isinstance(value, Track):
        return value.select(keep)
    return {k: v[keep] for k, v in value.items()}


def _times(value: Any) -> np.ndarray:
    return value.t_s if isinstance(value, Track) else value["t_s"]


def _live_run(plugin: Any, ctx: Context, n_chunks: int | None, start_s: float) -> Track | None:
    """Feed every input of ``ctx`` from ``start_s`` on to ``plugin.live``, cut into
    ``n_chunks`` time slices (None: one record at a time), in time order; the epochs it
    returned, in order."""
    refs, empty, items = {}, {}, []
    for slot, values in ctx.inputs.items():
        for i, v in enumerate(values):
            ref = v.ref if isinstance(v, StreamInput) else v.producer or f"{slot}{i}"
            data = v.records if isinstance(v, StreamInput) else v
            refs[ref] = data
            empty.setdefault(slot, []).append(
                attrs.evolve(v, records=_part(data, np.zeros(len(_times(data)), bool)))
                if isinstance(v, StreamInput) else v)
    live = plugin.live(attrs.evolve(ctx, inputs=empty))
    t_end = max(float(_times(d)[-1]) for d in refs.values()) + 1e-9
    for ref, data in refs.items():
        t = _times(data)
        if n_chunks is None:
            items += [(float(t[k]), ref, _part(data, np.arange(k, k + 1)))
                      for k in np.flatnonzero(t >= start_s)]
            continue
        edges = np.linspace(start_s, t_end, n_chunks + 1)
        for a, b in itertools.pairwise(edges):
            keep = (t >= a) & (t < b)
            if keep.any():
                items.append((float(a), ref, _part(data, keep)))
    items.sort(key=lambda item: item[0])  # stable: inputs in slot order within a slice
    out = [tr for _, ref, part in items if (tr := live.update(ref, part)) is not None]
    fin = getattr(live, "finish", None)
    if fin is not None and (tr := fin()) is not None:
        out.append(tr)
    out = [tr for tr in out if len(tr)]
    if not out:
        return None
    t = np.concatenate([tr.t_s for tr in out])
    return Track(t, np.concatenate([tr.enu_m for tr in out]),
                 np.concatenate([tr.cov_enu_m2 for tr in out]))


def _assert_live_equals_batch(live: Track | None, batch: Track, who: str, atol_m: float,
                              subset: bool = False) -> None:
    """Live epochs equal the batch ones; with ``subset`` (filters, which may hold epochs
    back), every live epoch is a batch epoch with the batch position."""
    assert live is not None, f"{who}: the live form produced no epochs"
    if subset:
        idx = np.searchsorted(batch.t_s, live.t_s).clip(0, len(batch) - 1)
        assert np.allclose(batch.t_s[idx], live.t_s, rtol=0, atol=1e-9), (
            f"{who}: the live form emitted epochs the batch form has not")
        assert len(np.unique(idx)) == len(idx), f"{who}: the live form repeated epochs"
        batch = Track(batch.t_s[idx], batch.enu_m[idx], batch.cov_enu_m2[idx])
    assert len(live) == len(batch), (
        f"{who}: live gave {len(live)} epochs, batch {len(batch)}")
    np.testing.assert_allclose(live.t_s, batch.t_s, rtol=0, atol=1e-9,
                               err_msg=f"{who}: live and batch epochs differ")
    np.testing.assert_allclose(live.enu_m, batch.enu_m, rtol=0, atol=atol_m,
                               err_msg=f"{who}: live and batch positions differ")


def check_position_source(cls: type[PositionSource], ctx: Context, options: Any = None, *,
                          start_s: float | None = None, n_chunks: int = 7,
                          atol_m: float = 1e-6) -> Track:
    """Run ``compute(ctx)``: a valid, deterministic track; with a live form, the live epochs
    equal the batch ones when the same inputs (from ``start_s``, default their first
    record) are fed in ``n_chunks`` time slices. ``atol_m``: the summation-order rounding
    of grid coordinates (~1e-9 m at 6e6 m) with margin. Returns the batch track."""
    source = cls(options)
    track = source.compute(ctx)
    check_track(track, cls.__name__)
    again = cls(options).compute(ctx)
    assert np.array_equal(again.enu_m, track.enu_m), f"{cls.__name__}: not deterministic"
    if cls.live is not PositionSource.live:  # it has a live form
        t0 = min(float(_times(v if isinstance(v, Track) else v.records)[0])
                 for vs in ctx.inputs.values() for v in vs) if start_s is None else start_s
        live = _live_run(cls(options), ctx, n_chunks, t0)
        _assert_live_equals_batch(live, track, cls.__name__, atol_m)
    return track


def check_filter(cls: type[Filter], ctx: Context, options: Any = None, *,
                 live_atol_m: float | None = None, n_chunks: int | None = None
                 ) -> FusedResult:
    """Run ``fuse(ctx)``: a filtered track (and a smoothed one on the same epochs, if any),
    both valid and deterministic. With ``live_atol_m``, the live form fed the same input
    tracks in time order (one epoch at a time, or ``n_chunks`` slices) emits filtered
    epochs (it may hold the last ones back, but at least half of them) with the batch
    positions within it."""
    result = cls(options).fuse(ctx)
    assert isinstance(result, FusedResult), f"{cls.__name__}.fuse must return a FusedResult"
    check_track(result.filtered, f"{cls.__name__} filtered")
    if result.smoothed is not None:
        check_track(result.smoothed, f"{cls.__name__} smoothed")
        assert np.array_equal(result.smoothed.t_s, result.filtered.t_s), (
            f"{cls.__name__}: the smoothed track must have the filtered epochs")
    again = cls(options).fuse(ctx)
    assert np.array_equal(again.filtered.enu_m, result.filtered.enu_m), (
        f"{cls.__name__}: not deterministic")
    if live_atol_m is not None and cls.live is not Filter.live:
        t0 = min(float(v.t_s[0]) for vs in ctx.inputs.values() for v in vs)
        live = _live_run(cls(options), ctx, n_chunks, t0)
        _assert_live_equals_batch(live, result.filtered, cls.__name__, live_atol_m, subset=True)
        assert len(live) >= len(result.filtered) // 2, (
            f"{cls.__name__}: the live form emitted {len(live)} of {len(result.filtered)} epochs")
    return result


def check_calibration(cls: type[Calibration], ctx: Context, options: Any = None
                      ) -> CalibrationResult:
    """Run ``calibrate(ctx)``: a CalibrationResult whose values are ``(value, unit)`` pairs
    with string units and finite numbers, the same on a second run."""
    result = cls(options).calibrate(ctx)
    assert isinstance(result, CalibrationResult), (
        f"{cls.__name__}.calibrate must return a CalibrationResult")
    assert result.values, f"{cls.__name__}: the calibration holds no values"
    again = cls(options).calibrate(ctx)
    for key, item in result.values.items():
        assert isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], str), (
            f"{cls.__name__}: values[{key!r}] must be (value, unit)")
        value = np.asarray(item[0])
        if value.dtype.kind in "fc":
            assert np.all(np.isfinite(value) | np.isnan(value)), f"{cls.__name__}: {key}"
            np.testing.assert_array_equal(value, np.asarray(again.values[key][0]),
                                          err_msg=f"{cls.__name__}: {key} not deterministic")
    return result


def check_presenter(cls: type[Presenter], ctx: Context, out_dir: Path, options: Any = None
                    ) -> list[Path]:
    """Run ``present(ctx)`` into ``out_dir``: it returns the files it wrote, each existing,
    non-empty and inside ``out_dir``; a second run writes the same files."""
    ctx = attrs.evolve(ctx, out_dir=Path(out_dir))
    files = [Path(f) for f in cls(options).present(ctx)]
    assert files, f"{cls.__name__}: present() returned no files"
    for f in files:
        assert f.is_file() and f.stat().st_size > 0, f"{cls.__name__}: {f} is missing or empty"
        assert Path(out_dir).resolve() in f.resolve().parents, (
            f"{cls.__name__}: {f} is outside out_dir {out_dir}")
    again = [Path(f) for f in cls(options).present(ctx)]
    assert sorted(again) == sorted(files), f"{cls.__name__}: a second run wrote other files"
    return files


def check_live_timing(spec_path: str | Path, session_path: str | Path) -> None:
    """The live runner puts records on the session clock as the batch runner does: the raw
    bytes of ``session_path``, fed chunk by chunk at their reception times to
    :class:`~ns1002_core.pipeline.LivePipeline`, give every stream timed by reception (no
    device clock) the batch runner's ``t_s``, ``[instruments.X] latency_s`` included."""
    from ns1002_core.pipeline import LivePipeline, run
    from ns1002_core.session import Session
    from ns1002_core.spec import load_spec

    spec = load_spec(spec_path)
    batch = run(spec, session_path, progress=False)
    live = LivePipeline(batch.spec)
    got: dict[str, list[np.ndarray]] = {}
    with Session.open(session_path) as s:
        for name in spec.instruments:
            data, chunk_t, chunk_end, _ = s.raw(name)
            starts = np.concatenate([[0], chunk_end[:-1]])
            for a, b, t in zip(starts, chunk_end, chunk_t, strict=True):
                for stream, recs in live.feed(name, data[a:b], float(t)).items():
                    got.setdefault(f"{name}.{stream}", []).append(recs["t_s"])
    compared = []
    for ref, si in batch.streams.items():
        if ref in batch.clocks or not len(si.records["t_s"]):
            continue  # a device clock: the batch fit is not a live quantity
        assert ref in got, (f"{ref}: the batch run decoded {len(si.records['t_s'])} records, "
                            f"the live runner none")
        np.testing.assert_allclose(np.concatenate(got[ref]), si.records["t_s"], rtol=0,
                                   atol=1e-9, err_msg=f"{ref}: live and batch times differ")
        compared.append(ref)
    assert compared, (f"{session_path}: every stream is timed by its device clock, so there "
                      f"is nothing to compare; give a session with a stream timed by reception")


def mixed_stream(parts: list[tuple[Instrument, str, Records]], rng: np.random.Generator
                 ) -> bytes:
    """The bytes of several ``(driver, stream, records)`` encodings interleaved at random,
    each stream's records in order (a device sending replies of several kinds)."""
    pieces: list[list[bytes]] = []
    for inst, stream, recs in parts:
        enc = inst.encode(stream, recs)
        starts = np.concatenate([[0], enc.ends[:-1]]).astype(int)
        pieces.append([enc.data[a:b] for a, b in zip(starts, enc.ends, strict=True)])
    order = rng.permutation(np.repeat(np.arange(len(pieces)), [len(p) for p in pieces]))
    nxt = [0] * len(pieces)
    out = []
    for k in order.tolist():
        out.append(pieces[k][nxt[k]])
        nxt[k] += 1
    return b"".join(out)


def _rows(recs: Records) -> dict[int, bytes]:
    """byte_end -> the record's values as bytes (positional columns and the unwrapped device
    time left out: a lost packet may shift it by whole wraps, which the time base restores,
    ``ns1002_core.nav.timebase.resolve_wraps``)."""
    keys = sorted(k for k in recs if k not in POSITIONAL and k != "t_dev_s")
    cols = [np.ascontiguousarray(recs[k]).reshape(len(recs["byte_end"]), -1) for k in keys]
    return {int(e): b"".join(c[i].tobytes() for c in cols)
            for i, e in enumerate(recs["byte_end"])}


def corruption_figures(inst: Instrument, data: bytes, rate: float, rng: np.random.Generator,
                       chunk: int = 4096) -> dict[str, int]:
    """Flip each byte of ``data`` with probability ``rate`` (to another value) and decode.

    A record is *intact* when none of its bytes, from the end of the previous record (of
    any stream) to its own ``byte_end``, was flipped. Returns ``intact`` (records),
    ``recovered`` (intact ones decoded with their values), ``lost`` (intact ones not
    decoded) and ``wrong`` (decoded records that are no clean record: a value the
    corruption made and the checks let pass).
    """
    clean, _ = decode_all(inst, data)
    a = np.frombuffer(data, np.uint8).copy()
    hit = np.flatnonzero(rng.random(len(a)) < rate)
    a[hit] ^= rng.integers(1, 256, len(hit), dtype=np.uint8)  # never the same value
    sizes = [chunk] * (len(a) // chunk + 1)
    bad, _ = decode_all(inst, a.tobytes(), sizes)
    out = {"intact": 0, "recovered": 0, "lost": 0, "wrong": 0}
    flipped = np.zeros(len(a) + 1, np.int64)
    flipped[hit + 1] = 1
    flipped = np.cumsum(flipped)  # flips in data[:i]
    every = np.unique(np.concatenate([r["byte_end"] for r in clean.values()] or [[]]))
    for stream, recs in clean.items():
        ref = _rows(recs)
        ends = np.asarray(sorted(ref), dtype=np.int64)
        k = np.searchsorted(every, ends)
        prev = np.where(k > 0, every[np.maximum(k - 1, 0)], 0).astype(np.int64)
        intact = flipped[ends] == flipped[prev]
        got = _rows(bad.get(stream, {"byte_end": np.zeros(0, np.int64)}))
        # a decoded record is the clean one holding its last byte (a damaged terminator
        # may move its end by a byte or two); right when its values are that one's
        matched = set()
        for e, v in got.items():
            j = int(np.searchsorted(ends, e, side="left"))
            if j < len(ends) and ref[int(ends[j])] == v:
                matched.add(int(ends[j]))
            else:
                out["wrong"] += 1
        for e, ok in zip(ends.tolist(), intact.tolist(), strict=True):
            if ok:
                out["intact"] += 1
                out["recovered" if e in matched else "lost"] += 1
    return out


FUZZ_ALPHABET = np.frombuffer(b"0123456789.-+eE,*\r\n$ \xff\x10\xb5\x62\x75\x65", np.uint8)


def fuzz_decoder(inst: Instrument, base: bytes, n_inputs: int, rng: np.random.Generator,
                 batch: int = 200) -> dict[str, Any]:
    """Feed ``n_inputs`` damaged inputs to fresh decoders of ``inst``, ``batch`` inputs per
    decoder in random chunks of 1-4096 bytes. An input is a window of 1-512 bytes of the
    driver's own stream ``base`` (packets cut anywhere) with 1-5 bytes replaced, half of the
    time by framing characters (digits, signs, separators, sync bytes), else by any byte;
    every tenth is random bytes. Returns ``inputs``, ``bytes``, ``exceptions`` (decodes that
    raised), ``infinite`` (decoded float values that are +-inf) and ``first_error``."""
    a0 = np.frombuffer(base, np.uint8)
    out: dict[str, Any] = {"inputs": 0, "bytes": 0, "exceptions": 0, "infinite": 0,
                           "first_error": ""}
    while out["inputs"] < n_inputs:
        pieces = []
        for _ in range(min(batch, n_inputs - out["inputs"])):
            size = int(rng.integers(1, 513))
            if rng.random() < 0.1:
                pieces.append(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
                continue
            lo = int(rng.integers(0, max(1, len(a0) - size)))
            a = a0[lo:lo + size].copy()
            k = int(rng.integers(1, 6))
            pos = rng.integers(0, len(a), k)
            a[pos] = FUZZ_ALPHABET[rng.integers(0, len(FUZZ_ALPHABET), k)] \
                if rng.random() < 0.5 else rng.integers(0, 256, k, dtype=np.uint8)
            pieces.append(a.tobytes())
        data = b"".join(pieces)
        out["inputs"] += len(pieces)
        out["bytes"] += len(data)
        try:
            recs, _ = decode_all(inst, data, [int(x) for x in rng.integers(
                1, 4097, len(data) // 512 + 1)])
        except Exception as exc:  # counting them is the point
            out["exceptions"] += 1
            out["first_error"] = out["first_error"] or repr(exc)
            continue
        out["infinite"] += sum(int(np.isinf(v).sum()) for r in recs.values()
                               for v in r.values() if v.dtype.kind == "f")
    return out
