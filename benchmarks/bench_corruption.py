"""Byte corruption on every driver's stream: what is recovered, lost and wrongly accepted.

Run: python benchmarks/bench_corruption.py [n_records] [seeds] [driver ...]
For each driver (the gx1 with three reply types mixed, the imu400cc in its three families),
each byte of a clean stream of ``n_records`` (default 20000) is flipped with probability
1 % and 0.1 %, and the stream decoded in 4 KiB chunks. Printed per driver and rate, summed
over the seeds: intact records (no byte of theirs flipped), the share of them recovered,
those lost, and wrong values accepted (decoded records that are no clean record) per 10^5
decoded. Checksummed protocols should recover 100 % and accept at most the checksum's
limit; the line protocols' figures are stated in docs/instruments/*.md.
"""

from __future__ import annotations

import sys

import numpy as np

from ns1002_core.registry import default_registry
from ns1002_core.testing import corruption_figures, mixed_stream


def streams(n: int, rng: np.random.Generator) -> dict[str, tuple[object, bytes]]:
    """Driver label -> (decoding driver, clean bytes)."""
    reg = default_registry()
    out = {}

    def of(name, **options):
        cls = reg.get("instruments", name)
        return cls(cls.Options(**options) if options else None)

    for label, inst in (("imu400cc", of("imu400cc")),
                        ("imu400cc ahrs400 angle", of("imu400cc", family="ahrs400",
                                                      mode="angle")),
                        ("azimuth1000", of("azimuth1000")), ("gps500", of("gps500")),
                        ("inclinometer", of("inclinometer")), ("nmea_log", of("nmea_log")),
                        ("odometer vlw", of("odometer")),
                        ("odometer line", of("odometer", format="line")),
                        ("csv_import", of("csv_import"))):
        parts = [(inst, s, r) for s, r in inst.example(rng, n).items()]
        out[label] = (inst, mixed_stream(parts, rng))
    gx1 = [of("gx1", mode=m) for m in (0x31, 0x0C, 0x0E)]
    parts = [(g, s, r) for g in gx1 for s, r in g.example(rng, n // 3).items()
             if s == next(iter(g.example(rng, 1)))]
    out["gx1 (0x31, 0x0C, 0x0E mixed)"] = (gx1[0], mixed_stream(parts, rng))
    return out


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    seeds = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    print(f"{'driver':32s} {'rate':>6s} {'intact':>8s} {'recovered':>10s} {'lost':>6s} "
          f"{'wrong/1e5':>10s}")
    only = sys.argv[3:]
    for label, (inst, data) in streams(n, np.random.default_rng(0)).items():
        if only and not any(label.startswith(o) for o in only):
            continue
        for rate in (0.01, 0.001):
            tot = dict.fromkeys(("intact", "recovered", "lost", "wrong"), 0)
            decoded = 0
            for seed in range(seeds):
                f = corruption_figures(inst, data, rate, np.random.default_rng(seed))
                for k in tot:
                    tot[k] += f[k]
                decoded += f["recovered"] + f["wrong"]
            share = 100 * tot["recovered"] / max(tot["intact"], 1)
            wrong = 1e5 * tot["wrong"] / max(decoded, 1)
            print(f"{label:32s} {rate:6.1%} {tot['intact']:8d} {share:9.3f}% {tot['lost']:6d} "
                  f"{wrong:10.2f}", flush=True)


if __name__ == "__main__":
    main()
