"""How fast the simulator is: seconds to simulate and record a run, per simulated second.

Run: ``python benchmarks/bench_simulate.py [NAME ...]``. The target (issue 4) is a 100 s run
in under 2 s, so Monte Carlo over many seeds is cheap. Prints one line per scenario: the
first (cold: imports, h5py, scipy) and the median of warm runs over a few seeds.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path


def main(names: list[str]) -> None:
    from ns1002_core.sim import simulate_builtin
    from ns1002_core.sim.builtin import builtin_scenario
    from ns1002_core.sim.trajectory import lay_out

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.h5"
        print(f"{'scenario':<16} {'run s':>7} {'cold s':>7} {'warm s':>7} {'s per 100 s':>11} "
              f"{'MB':>6}")
        for name in names:
            duration = lay_out(builtin_scenario(name)).t_end_s
            t0 = time.perf_counter()
            simulate_builtin(name, 0, path)
            cold = time.perf_counter() - t0
            warm = []
            for seed in range(1, 4):
                t0 = time.perf_counter()
                simulate_builtin(name, seed, path)
                warm.append(time.perf_counter() - t0)
            w = statistics.median(warm)
            print(f"{name:<16} {duration:7.1f} {cold:7.2f} {w:7.2f} {100 * w / duration:11.2f} "
                  f"{path.stat().st_size / 1e6:6.1f}")


if __name__ == "__main__":
    main(sys.argv[1:] or ["KloakStik22", "KloakHoved2", "KloakHoved1", "TVInspection"])
