"""Decoding speed of the IMU400CC driver: vectorised decoder vs a naive per-packet loop.

Run: /tmp/dev/bin/python benchmarks/bench_decode_imu.py [n_packets]
Prints packets/s of the driver's decoder (whole buffer, and fed in 64 KiB chunks as a recorder
would), of a naive ``struct.unpack`` loop over the same bytes, and their ratio (issue 3 target:
>= 2,000,000 packets/s on one core).
"""

from __future__ import annotations

import struct
import sys
import time

import numpy as np
from ns1002_plugins.instruments.imu400cc import IMU400CC


def naive(data: bytes) -> int:
    """The textbook reader: scan for 0xFF, check the sum, struct.unpack one packet at a time."""
    n, i, end = 0, 0, len(data) - 18
    unpack = struct.Struct(">6hHH").unpack_from
    out = []
    while i <= end:
        if data[i] == 0xFF and sum(data[i + 1:i + 17]) & 0xFF == data[i + 17]:
            out.append(unpack(data, i + 1))
            n += 1
            i += 18
        else:
            i += 1
    return n


def best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2_000_000
    inst = IMU400CC()
    rng = np.random.default_rng(1)
    recs = inst.example(rng, n)["inertial"]
    data = inst.encode("inertial", recs).data
    print(f"{n} packets, {len(data) / 1e6:.1f} MB")

    def whole():
        dec = inst.decoder()
        k = len(dec.feed(data)["inertial"]["byte_end"])
        k += len(dec.finish().get("inertial", {"byte_end": ()})["byte_end"])
        assert k == n, k

    def chunked(size=1 << 16):
        dec = inst.decoder()
        k = 0
        for a in range(0, len(data), size):
            k += len(dec.feed(data[a:a + size]).get("inertial", {"byte_end": ()})["byte_end"])
        k += len(dec.finish().get("inertial", {"byte_end": ()})["byte_end"])
        assert k == n, k

    t_whole = best(whole)
    t_chunk = best(chunked)
    m = min(n, 200_000)
    t_naive = best(lambda: naive(data[:m * 18]), repeat=1) * n / m
    print(f"vectorised, one buffer : {n / t_whole:12,.0f} packets/s")
    print(f"vectorised, 64 KiB feed: {n / t_chunk:12,.0f} packets/s")
    print(f"naive struct loop      : {n / t_naive:12,.0f} packets/s")
    print(f"ratio (one buffer / naive): {t_naive / t_whole:.0f}x")


if __name__ == "__main__":
    main()
