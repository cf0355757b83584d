"""10^6 damaged inputs per streaming decoder: no exception, no infinite value (issue 15).

Run: nice -n 10 python benchmarks/fuzz_decoders.py [n_inputs] [label ...]
For every streaming driver (in the forms whose framing differs, as
tests/instruments/test_reliability.py), ``ns1002_core.testing.fuzz_decoder`` feeds
``n_inputs`` (default 10^6) windows of the driver's own stream with bytes replaced, and
random bytes, to fresh decoders in random chunks. Printed per decoder: inputs, megabytes,
decodes that raised, infinite values decoded, CPU seconds. The file importers (ubx_log,
rosbag, csv_import's .mat) have no streaming decoder; csv_import's text decoder is here.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ns1002_core.registry import default_registry
from ns1002_core.testing import fuzz_decoder, mixed_stream

#: label -> (driver, options), every streaming decoder in the forms whose framing differs
DRIVERS = {
    "imu400cc": ("imu400cc", {}),
    "imu400cc-ahrs-angle": ("imu400cc", {"family": "ahrs400", "mode": "angle"}),
    "gx1": ("gx1", {}), "gx1-quat": ("gx1", {"mode": 0x0C}),
    "azimuth1000": ("azimuth1000", {}), "gps500": ("gps500", {}),
    "inclinometer": ("inclinometer", {}), "nmea_log": ("nmea_log", {}),
    "odometer": ("odometer", {}), "odometer-line": ("odometer", {"format": "line"}),
    "csv_import": ("csv_import", {}),
}


def driver_and_stream(label: str, n: int = 40, seed: int = 0):
    name, options = DRIVERS[label]
    cls = default_registry().get("instruments", name)
    inst = cls(cls.Options(**options) if options else None)
    rng = np.random.default_rng(seed)
    return inst, mixed_stream([(inst, s, r) for s, r in inst.example(rng, n).items()], rng)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10**6
    labels = sys.argv[2:] or list(DRIVERS)
    print(f"{'decoder':22s} {'inputs':>9s} {'MB':>7s} {'raised':>7s} {'inf':>5s} {'cpu_s':>7s}")
    for label in labels:
        inst, base = driver_and_stream(label)
        t = time.process_time()
        f = fuzz_decoder(inst, base, n, np.random.default_rng(15))
        print(f"{label:22s} {f['inputs']:9d} {f['bytes'] / 1e6:7.1f} {f['exceptions']:7d} "
              f"{f['infinite']:5d} {time.process_time() - t:7.0f} {f['first_error']}",
              flush=True)


if __name__ == "__main__":
    main()
