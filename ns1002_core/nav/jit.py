"""Compile scalar loops with numba (a dependency of ns1002), cached on disk: nav's own
(strapdown, rotation) and the filter plugins' (``ns1002_plugins.filters._jit``).

The loops are plain Python over scalars, so they also run without numba, 100-600 times
slower (benchmarks/bench_dr_imu.py, bench_kalman.py); ``NS1002_NO_NUMBA=1`` forces that (the
loop tests run both ways). ``NS1002_NO_NUMBA=<module>[,<module>...]`` forces it for the loops
of those modules (and their submodules) only: tools/mutation.py runs the mutated module's loops
as Python, so a mutant there is seen, and keeps numba's disk cache for the rest. numba is
imported only when a loop is first used, so importing nav or listing plugins stays cheap.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable

log = logging.getLogger(__name__)

_compiled: dict[Callable, Callable] = {}


def jit(fn: Callable) -> Callable:
    """``fn`` compiled by numba, or ``fn`` itself when numba is missing or turned off."""
    if fn in _compiled:
        return _compiled[fn]
    out = fn
    if not _python_only(fn):
        try:
            import numba
        except ImportError:
            log.info("numba is not installed: %s runs as plain Python, 100-600x slower "
                     "(reinstall ns1002 to get numba back)", fn.__qualname__)
        else:
            out = numba.njit(cache=True, nogil=True)(fn)
    _compiled[fn] = out
    return out


def _python_only(fn: Callable) -> bool:
    """``NS1002_NO_NUMBA`` set to 1 (everything) or to a list of modules ``fn`` is in."""
    value = os.environ.get("NS1002_NO_NUMBA", "")
    if value in ("", "1"):
        return value == "1"
    return any(fn.__module__ == m or fn.__module__.startswith(m + ".")
               for m in value.split(","))
