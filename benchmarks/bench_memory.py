"""`ns1002 run examples/improved.toml` on long sessions: CPU seconds and peak memory per length.

    python benchmarks/bench_memory.py [--hours 0.25 1 6] [--keep DIR]

Simulates, for each length, the shuttle of ``bench_method3.py`` (100 m out and back at
0.5 m/s, stops and on-the-spot turns, all five instruments of the improved set-up, the IMU
at 134 Hz) plus the compass calibration drive beside it, then runs the command a user runs,
``ns1002 run examples/improved.toml -i SESSION -o OUT`` (plots and summary included), as a
child process, and prints its CPU time (user + system) and peak resident memory
(``ru_maxrss`` of the child, what ``/usr/bin/time -v`` calls "Maximum resident set size"),
the session's and the results file's size, and whether the session's SHA-256 is unchanged.
The issue's targets: 6 h <= 40 s CPU and <= 1.0 GB, 24 h <= 1.5 GB. ``--keep DIR`` keeps the
simulated sessions there and reuses them (a 24 h session takes about 15 min to simulate).
The machine's load average is printed with each row: CPU seconds are the child's own, but a
loaded machine still slows them (caches, memory bandwidth). Sessions are simulated in a
child process of their own, so the bench stays small and the run's ``ru_maxrss`` is its own
(it starts from the parent's resident size at the fork). The bench's own resident size is
printed beside it as the figure's floor.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_method3 import scenario_text

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _sha256(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _simulate(folder: Path, hours: float) -> None:
    from ns1002_core.sim import simulate_builtin
    from ns1002_core.sim.record import simulate
    from ns1002_core.sim.scenario import parse_scenario

    if not (folder / "deviation.h5").exists():  # the spec's compass calibration session
        simulate_builtin("DeviationSwing", None, folder / "deviation.h5")
    simulate(parse_scenario(scenario_text(hours), f"{hours}.toml"),
             folder / f"shuttle{hours:g}h.h5", seed=1)


def _session(folder: Path, hours: float) -> Path:
    path = folder / f"shuttle{hours:g}h.h5"
    if not path.exists():
        # in a child of its own: a child's ru_maxrss starts from its parent's resident size
        # at the fork (Linux keeps the pre-exec high-water mark), so a bench that had held a
        # simulated day (7.8 GB) reported 8.6 GB for a run that peaked at about 3 GB
        t0 = time.perf_counter()
        subprocess.run([sys.executable, __file__, "--simulate", str(hours), str(folder)],
                       check=True)
        print(f"  simulated {path.name} in {time.perf_counter() - t0:.0f} s", flush=True)
    return path


def _own_mb() -> float:
    """This bench's own peak resident size, the floor of the child's figure."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _run(session: Path, out: Path) -> tuple[float, float, float]:
    """(CPU s, wall s, peak RSS in MB) of `ns1002 run examples/improved.toml` on it."""
    exe = shutil.which("ns1002", path=str(Path(sys.executable).parent)) or "ns1002"
    t0 = time.perf_counter()
    child = subprocess.Popen([exe, "run", str(EXAMPLES / "improved.toml"), "-i", str(session),
                              "-o", str(out)], stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"ns1002 run failed on {session}")
    return usage.ru_utime + usage.ru_stime, wall, usage.ru_maxrss / 1024.0  # KiB -> MiB


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, nargs="+", default=[0.25, 1.0, 6.0])
    ap.add_argument("--keep", type=Path, help="folder to keep (and reuse) the sessions in")
    ap.add_argument("--simulate", nargs=2, metavar=("HOURS", "FOLDER"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.simulate:
        _simulate(Path(args.simulate[1]), float(args.simulate[0]))
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        print(f"{'hours':>6} {'session MB':>10} {'results MB':>10} {'CPU s':>7} {'wall s':>7} "
              f"{'peak MB':>8} {'CPU s/h':>8} {'raw unchanged':>13} {'bench MB':>8}  load (1 min)")
        for hours in args.hours:
            session = _session(folder, hours)
            before = _sha256(session)
            out = Path(tmp) / f"out{hours:g}"
            cpu, wall, rss = _run(session, out)
            results = out / f"{session.stem}.results.h5"
            same = _sha256(session) == before
            print(f"{hours:6g} {session.stat().st_size / 1e6:10.0f} "
                  f"{results.stat().st_size / 1e6:10.0f} {cpu:7.1f} {wall:7.1f} {rss:8.0f} "
                  f"{cpu / hours:8.1f} {same!s:>13} {_own_mb():8.0f}  {os.getloadavg()[0]:.1f}",
                  flush=True)
            shutil.rmtree(out)


if __name__ == "__main__":
    main()
