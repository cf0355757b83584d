"""Where a run's memory goes: resident memory after each step of ``ns1002 run``.

    python benchmarks/bench_memory_stages.py SPEC SESSION OUT

Runs the pipeline as ``ns1002 run SPEC -i SESSION -o OUT`` does (``keep_streams=False``: long
streams decoded in windows into the results file) and prints, after every instrument,
calibration, source, filter, store and presenter, the CPU seconds so far, the resident set
size now and its peak since the previous line (Linux: ``VmRSS`` / ``VmHWM`` of
/proc/self/status; the peak is reset after each line through /proc/self/clear_refs). The
steps whose peak grows with the session's length are the ones to bound (docs/batch.md).
"""

from __future__ import annotations

import contextlib
import sys
import time

import ns1002_core.pipeline as pipeline
import ns1002_core.session as session


def _rss_mb() -> tuple[float, float]:
    with open("/proc/self/status") as f:
        d = dict(line.split(":", 1) for line in f)
    return int(d["VmRSS"].split()[0]) / 1024, int(d["VmHWM"].split()[0]) / 1024


def mark(what: str) -> None:
    now, peak = _rss_mb()
    print(f"{time.process_time():7.1f} s CPU  {what:34s} now {now:6.0f} MB   peak since "
          f"last line {peak:6.0f} MB", flush=True)
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # reset the peak (VmHWM) to the current RSS


def _after(owner, name: str) -> None:
    f = getattr(owner, name)

    def wrapped(*args, **kwargs):
        out = f(*args, **kwargs)
        mark(name if owner is pipeline else f"  store: {name}({args[1]})")
        return out

    setattr(owner, name, wrapped)


def main() -> None:
    spec, session_path, out = sys.argv[1:4]
    for name in ("write_track", "write_fused"):
        _after(session.Session, name)
    _after(pipeline, "_decode_all")
    step = pipeline.plugin_step

    @contextlib.contextmanager
    def marked(section: str, name: str):
        with step(section, name):
            yield
        mark(f"{section}.{name}")

    pipeline.plugin_step = marked
    mark("start")
    pipeline.run(spec, session_path, out_dir=out, keep_streams=False, progress=False)
    mark("end")


if __name__ == "__main__":
    main()
