"""Small but real plugins of every kind, installed by the tests as a throwaway distribution.

"counter": a binary device sending 0xAA, uint16 sequence, int16 distance (cm), checksum
(sum of bytes 1..4 mod 256) at 10 Hz; "northward": a source walking north by the distance;
"mean": a filter averaging tracks; "textfile": a presenter writing one line per track;
"zero_bias": a calibration returning the mean of the distance increments.
"""

from __future__ import annotations

from pathlib import Path

import attrs
import numpy as np

from ns1002_core import (
    Calibration,
    CalibrationResult,
    Column,
    Decoder,
    Encoded,
    Filter,
    FusedResult,
    Instrument,
    PositionSource,
    Presenter,
    SerialSettings,
    Slot,
    StreamSpec,
    Track,
    option,
)

HEADER = 0xAA
SIZE = 6


class CounterDecoder(Decoder):
    def parse(self, buf, offset, final):
        arr = np.frombuffer(buf, dtype=np.uint8)
        i, seq, dist, ends = 0, [], [], []
        c = self.counters
        while i + SIZE <= len(arr):
            if arr[i] != HEADER:
                j = np.flatnonzero(arr[i:] == HEADER)
                skip = int(j[0]) if len(j) else len(arr) - i
                c.bytes_skipped += skip
                c.resyncs += 1
                i += skip
                continue
            if int(arr[i + 1:i + 5].sum()) % 256 != arr[i + 5]:
                c.bad_checksums += 1
                c.bytes_skipped += 1
                i += 1
                continue
            seq.append(int(arr[i + 1]) << 8 | int(arr[i + 2]))
            dist.append(np.int16(int(arr[i + 3]) << 8 | int(arr[i + 4])))
            ends.append(offset + i + SIZE)
            i += SIZE
        recs = {"distance_m": np.asarray(dist, dtype=np.int16) * 0.01,
                "seq": np.asarray(seq, dtype=np.uint16),
                "t_dev_s": np.asarray(seq, dtype=np.float64) * 0.1,
                "byte_end": np.asarray(ends, dtype=np.int64)}
        return {"distance": recs}, i


class Counter(Instrument):
    name = "counter"
    description = "Test device: sequence number and distance in cm"
    serial = SerialSettings(baudrate=9600)
    streams = (StreamSpec("distance", "distance", (
        Column("distance_m", "float64", "m", "cumulative distance"),
        Column("seq", "uint16", "", "sequence number"),
        Column("t_dev_s", "float64", "s", "device time")), doc="distance counter"),)

    @attrs.frozen
    class Options:
        scale: float = option(1.0, doc="Scale factor applied to distances")

    def decoder(self):
        return CounterDecoder(self)

    def encode(self, stream, records):
        n = len(records["distance_m"])
        pkt = np.zeros((n, SIZE), dtype=np.uint8)
        pkt[:, 0] = HEADER
        seq = records["seq"].astype(np.uint16)
        cm = np.round(records["distance_m"] * 100).astype(np.int16).view(np.uint16)
        pkt[:, 1], pkt[:, 2] = seq >> 8, seq & 0xFF
        pkt[:, 3], pkt[:, 4] = cm >> 8, cm & 0xFF
        pkt[:, 5] = pkt[:, 1:5].sum(axis=1) % 256
        return Encoded(pkt.tobytes(), np.arange(1, n + 1, dtype=np.int64) * SIZE)

    def example(self, rng, n=50):
        seq = np.arange(n, dtype=np.uint16)
        return {"distance": {"distance_m": np.round(np.cumsum(rng.uniform(0, 0.3, n)), 2),
                             "seq": seq, "t_dev_s": seq * 0.1}}


class Northward(PositionSource):
    name = "northward"
    description = "Walks north by the distance travelled"
    inputs = (Slot("distance", ("distance",)),)

    @attrs.frozen
    class Options:
        sigma_m: float = option(0.01, unit="m", doc="Distance noise per step",
                                validator=attrs.validators.ge(0))
        min_step_m: float = option(0.0, unit="m", doc="Ignore smaller steps")

    def compute(self, ctx):
        s = ctx.one("distance").records
        t, d = s["t_s"], s["distance_m"]
        n = len(t)
        e0, n0, u0 = ctx.site.start_enu_m
        enu = np.column_stack([np.full(n, e0), n0 + d - d[0], np.full(n, u0)])
        cov = np.zeros((n, 3, 3))
        cov[:, 1, 1] = self.options.sigma_m**2 * np.arange(n)
        cov[:, 0, 0] = cov[:, 2, 2] = 1e-6
        return Track(t, enu, cov, crs=ctx.site.crs)


class Mean(Filter):
    name = "mean"
    description = "Averages tracks that share epochs"
    inputs = (Slot("tracks", ("track",), min=1, max=None),)

    def fuse(self, ctx):
        tracks = ctx.inputs["tracks"]
        enu = np.mean([t.enu_m for t in tracks], axis=0)
        cov = np.mean([t.cov_enu_m2 for t in tracks], axis=0) / len(tracks)
        return FusedResult(Track(tracks[0].t_s, enu, cov, crs=tracks[0].crs),
                           extras={"n_inputs": (np.array(len(tracks)), "")})


class TextFile(Presenter):
    name = "textfile"
    description = "Writes the end point of every track"
    inputs = (Slot("results", ("track",), min=0, max=None),)

    def present(self, ctx):
        ctx.out_dir.mkdir(parents=True, exist_ok=True)
        path = Path(ctx.out_dir) / "ends.txt"
        lines = [f"{n} {t.enu_m[-1, 0]:.3f} {t.enu_m[-1, 1]:.3f}" for n, t in ctx.tracks.items()]
        lines += [f"{n} {f.filtered.enu_m[-1, 1]:.3f}" for n, f in ctx.fused.items()]
        path.write_text("\n".join(lines) + "\n")
        return [path]


class ZeroBias(Calibration):
    name = "zero_bias"
    description = "Mean distance increment while standing"
    inputs = (Slot("distance", ("distance",)),)

    def calibrate(self, ctx):
        d = ctx.one("distance").records["distance_m"]
        return CalibrationResult({"mean_step_m": (float(np.mean(np.diff(d))) if len(d) > 1
                                                  else 0.0, "m")}, {"n": len(d)})
