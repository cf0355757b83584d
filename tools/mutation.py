"""Mutation testing of the numeric modules with cosmic-ray: the score per module.

    pip install cosmic-ray            # not a dependency: only this script needs it
    nice -n 10 python tools/mutation.py                       # every module, every mutant
    nice -n 10 python tools/mutation.py --sample 30 kalman rts   # 30 random mutants each
    python tools/mutation.py --list                           # modules and their test commands

Each module's mutants run against the tests that cover it (``-x -q -p no:cacheprovider``,
``NS1002_NO_NUMBA=<the mutated module>`` so a mutant inside a compiled loop is seen, no
compile is paid per mutant and the other loops stay compiled from numba's cache). cosmic-ray
mutates files in place; this script never touches the checkout: it copies the tracked
files to a scratch folder, links ``ns1002_plugins`` to ``plugins`` there (the package-dir
mapping of pyproject.toml; docs/testing.md says why not mutmut) and puts that folder first on
``PYTHONPATH``. One worker, module by module; the sessions stay in the scratch
folder (``cosmic-ray dump`` them for each survivor's diff). Killed = a test failed or the
mutant timed out (3x the module's clean run, at least 30 s). ``--sample N`` draws N mutants
per module with a fixed seed, so a sampled figure reproduces.
"""

from __future__ import annotations

import argparse
import ast
import math
import os
import random
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTEST = "python -m pytest -x -q -p no:cacheprovider"


@dataclass(frozen=True)
class Target:
    path: str
    tests: str
    #: only mutants inside these functions (e.g. a decoder's scaling); empty = the whole module
    functions: tuple[str, ...] = ()
    #: the modules whose compiled loops run as Python (``NS1002_NO_NUMBA``); default: the
    #: mutated one. A compiled loop calls only compiled functions, so the INS loop's modules
    #: go together.
    python_only: str = ""

    @property
    def module(self) -> str:
        dotted = self.path.removesuffix(".py").replace("/", ".")
        return dotted.replace("plugins.", "ns1002_plugins.", 1) if dotted.startswith(
            "plugins.") else dotted


# the direct tests of each part first: -x stops a killed mutant at its first failure, and the
# simulated routes of tests/filters/test_ins.py take a minute
_INS_TESTS = ("tests/filters/test_ins_kernel.py tests/filters/test_ins.py "
              "tests/filters/test_ins_loop.py tests/nav/test_errorstate.py")
# the INS loop's own modules run as Python when mutated, 100-600x slower: the routes of
# tests/filters/test_ins.py would take an hour a mutant, so the loop's direct tests run (each
# model, the propagation, the update and the smoother against their matrix forms, the kernel
# against strapdown, and 90 s of a simulated route with every aiding kind against the numpy
# reference: 10 s each as Python), not the live form's record-by-record and long-recording
# runs (minutes as Python); what only those would catch counts as survived
_LOOP_TESTS = ("tests/filters/test_ins_loop.py tests/filters/test_ins_kernel.py "
               "-k 'not record_by_record and not stays_bounded and not stationary_imu "
               "and not store_is_full'")
_ERRORSTATE_TESTS = ("tests/nav/test_errorstate.py tests/filters/test_ins_loop.py "
                     "tests/filters/test_ins.py")
_INS_LOOP = ",".join(f"ns1002_plugins.filters._ins_{m}" for m in ("kernel", "loop", "models"))
TARGETS: dict[str, Target] = {
    "imu400cc": Target("plugins/instruments/imu400cc.py", "tests/instruments/test_imu400cc.py",
                       ("gyro_scale", "accel_scale", "mag_scale", "force_sign", "words",
                        "decode", "_check_sum8", "_check_rows8", "_ticks_for")),
    "timebase": Target("ns1002_core/nav/timebase.py",
                       "tests/nav/test_timebase.py tests/test_time_sync.py"),
    "dr_imu": Target("plugins/positioning/dr_imu.py", "tests/positioning/test_dr_imu.py"),
    "dr_ak": Target("plugins/positioning/dr_ak.py",
                    "tests/positioning/test_dr_ak.py tests/positioning/test_dr_ak_speed.py"),
    # the timing test (method 3 grows linearly) measures speed, not numbers: left out
    "kalman": Target("plugins/filters/kalman.py",
                     "tests/filters/test_kalman.py -k 'not time_grows_linearly'"),
    "rts": Target("plugins/filters/rts.py", "tests/filters/test_rts.py"),
    "compass_deviation": Target("plugins/calibration/compass_deviation.py",
                                "tests/calibration/test_compass_deviation.py"),
    "imu_static": Target("plugins/calibration/imu_static.py",
                         "tests/calibration/test_imu_static.py"),
    "imu_growth": Target("plugins/calibration/imu_growth.py",
                         "tests/calibration/test_imu_growth.py"),
    "gps_static": Target("plugins/calibration/gps_static.py",
                         "tests/calibration/test_gps_static.py"),
    "ins": Target("plugins/filters/ins.py", _INS_TESTS),
    "ins_kernel": Target("plugins/filters/_ins_kernel.py", _LOOP_TESTS, python_only=_INS_LOOP),
    "ins_loop": Target("plugins/filters/_ins_loop.py", _LOOP_TESTS, python_only=_INS_LOOP),
    "ins_models": Target("plugins/filters/_ins_models.py", _LOOP_TESTS, python_only=_INS_LOOP),
    "errorstate": Target("ns1002_core/nav/errorstate.py", _ERRORSTATE_TESTS),
    "strapdown": Target("ns1002_core/nav/strapdown.py",
                        "tests/nav/test_strapdown.py tests/positioning/test_dr_imu.py"),
}


#: survivors judged equivalent (no input can tell them from the original), by module, the
#: mutated line (stripped), the operator and, where the line has other mutants of that
#: operator that are not equivalent, the column, and where the same place has such mutants
#: (a number's + 1 and - 1), the mutant's line; each with its reason (docs/testing.md)
EQUIVALENT: dict[tuple[str, str, str] | tuple[str, str, str, int] | tuple[str, str, str, int, str],
                 str] = {
    ("kalman", "info[0], info[1], info[2] = -1, 0, -1", "core/NumberReplacer"):
        "on success only info[1] (the code) is read; the epoch and observation are unused",
    ("kalman", "info[0], info[1], info[2] = -1, 0, -1", "core/ReplaceUnaryOperator_USub_Invert"):
        "on success only info[1] (the code) is read; the epoch and observation are unused",
    ("kalman", "for i in range(c + 1, 4):", "core/ReplaceBinaryOperator_Add_BitXor"):
        "the PSD check's elimination: c ^ 1 adds rows c - 1 (c = 1: rows 0 and 1) and drops "
        "row c + 1 only where c ^ 1 > c + 1 (never for c < 4); the extra rows are at or above "
        "the pivot, which no later pivot reads, so the check gives the same answer",
    ("kalman", "for j in range(c + 1, 4):", "core/ReplaceBinaryOperator_Add_RShift"):
        "the PSD check's elimination from column c >> 1 (<= c) on: the extra updates are of "
        "columns at or left of the pivot's, which no later pivot reads (pivot c' > c reads "
        "only columns >= c'), so the check gives the same answer",
    ("kalman", "for j in range(i + 1, 4):", "core/NumberReplacer", 31, "for j in range(i + 0, 4):"):
        "the prediction's symmetrisation from the diagonal on: v = 0.5 * (p[i, i] + p[i, i]) "
        "is p[i, i] exactly (a + a and the halving are exact in binary floating point)",
    ("kalman", "r[:, :, 0, 0] = r[:, :, 1, 1] = 1.0  # placeholders where absent (never "
               "read)", "core/NumberReplacer"):
        "placeholders of absent observations: the loop skips them (present False) and never "
        "reads their covariance",
    ("imu400cc", "w[:, sl[key].start + k] = np.clip(np.rint(a), -32768, 32767)",
     "core/ReplaceBinaryOperator_Add_BitOr"):
        "the angle words come first in both angle layouts (start 0), and 0 | k = 0 + k",
    ("imu400cc", "return (TIMER_MODULUS - 1 - np.rint(t / tick_s).astype(np.int64)) % "
                 "TIMER_MODULUS", "core/ReplaceBinaryOperator_Mod_Sub"):
        "the words are cast to big-endian uint16 (astype('>u2')), which wraps modulo 2^16 = "
        "TIMER_MODULUS: x - 65536 and x % 65536 give the same bytes",
    ("imu400cc", "return (TIMER_MODULUS - 1 - np.rint(t / tick_s).astype(np.int64)) % "
                 "TIMER_MODULUS", "core/ReplaceBinaryOperator_Mod_BitXor"):
        "x ^ 65536 flips bit 16 only, and the words are cast to big-endian uint16, which keeps "
        "the low 16 bits: the same bytes (as x - 65536 above)",
    ("imu400cc", "return (TIMER_MODULUS - 1 - np.rint(t / tick_s).astype(np.int64)) % "
                 "TIMER_MODULUS", "core/ReplaceBinaryOperator_Sub_BitXor", 38):
        "(65536 - 1) ^ x (the ^ binds after the -) complements x's low 16 bits and keeps the "
        "others, which % 65536 drops: 65535 - (x mod 2^16) = (65535 - x) mod 2^16 for every "
        "int64 x, negative too (two's complement; checked over -3e5..3e5)",
    ("compass_deviation", "sector = np.floor(((np.asarray(heading_rad) + width / 2) % "
                          "(2 * np.pi)) / width).astype(int)",
     "core/ReplaceBinaryOperator_Div_FloorDiv", 76):
        "floor(x // w) = floor(x / w) for the positive width (numpy's floor_divide is the "
        "floor of the quotient)",
    ("imu_static", "step = max(w // 2, 1)", "core/NumberReplacer", 23):
        "w >= 4 two lines above, so w // 2 >= 2 and the floor of 1 (or 0) never applies",
    ("ins", 'sel = (h["t_s"] >= t0) & (h["t_s"] <= max(t1, t0 + 1.0))',
     "core/ReplaceBinaryOperator_BitAnd_Mul"):
        "the product of two boolean arrays is their logical and, of dtype bool",
    ("ins", "return moving[:1] + k0", "core/NumberReplacer", 31, "return moving[: 2] + k0"):
        "_first_moving's one caller (_align) reads only whether the array is empty and its "
        "first element: [:2] has the same first element and is empty exactly when [:1] is",
    ("ins", "lo = max(a - 1, 0)", "core/NumberReplacer", 21, "lo = max(a - 2, 0)"):
        "the lever-arm force's backward difference at row a uses rows a - 1 and a only; one "
        "more row before them is computed and cut off again by fo[a - lo:] (row for row the "
        "same numbers)",
    ("dr_ak", "len(grid_rad) - 1)", "core/ReplaceBinaryOperator_Sub_Mul", 33):
        "the clip's upper bound never binds: searchsorted over the r reading times returns at "
        "most r, so the index before it is at most r - 1 (t_read_s and grid_rad have the "
        "same length r)",
    ("timebase", "j = int(np.clip(np.searchsorted(xs_h[hull], xm) - 1, 0, len(hull) - 2))",
     "core/ReplaceBinaryOperator_Sub_Add", 70):
        "the clip's upper bound never binds: the hull's last point is the largest abscissa "
        "searched (the last record, or the last block's least-latency one) and the mean xm lies "
        "below it (the points are not all at one abscissa), so searchsorted - 1 <= len - 2",
    ("ins_models", "phi[12 + i, 12 + i] = e", "core/ReplaceBinaryOperator_Add_BitXor"):
        "i runs over 0..2 and 12 = 0b1100 has its two low bits clear: 12 ^ i = 12 + i",
    ("ins", 'if n > len(self._store["t"]):', "core/ReplaceComparisonOperator_Gt_Eq"):
        "_reserve only pre-allocates: without it the loop grows its store and resumes, the "
        "same pass to the bit (test_the_loop_resumes_when_the_store_is_full)",
    ("kalman", "buf = _Buffer(sum(len(t) for t in tracks) + 1, len(tracks))",
     "core/ReplaceBinaryOperator_Add_Mod"):
        "the buffer's first capacity only: _Buffer.window grows it to max(2 x capacity, the "
        "epochs needed) and copies what it holds, so a capacity of 0 gives the same arrays",
    ("rts", "k = int(info[0])", "core/NumberReplacer", 21, "k = int(info[ -1])"):
        "info has one element (np.zeros(1)): info[-1] is info[0]",
    ("rts", "if info[0] >= 0:", "core/NumberReplacer", 12, "if info[ -1] >= 0:"):
        "info has one element (np.zeros(1)): info[-1] is info[0]",
    ("imu_static", "m = min(n, max(16 * w, 1 << 16))", "core/NumberReplacer"):
        "the first prefix's length only: a prefix's windows are the whole's (full windows, "
        "cumulative sums accumulated in order, so bit for bit), and the prefix doubles until a "
        "window moves or it is the whole, so any length of at least one window gives the "
        "same first moving window",
    ("imu_static", "m = min(n, max(16 * w, 1 << 16))", "core/ReplaceBinaryOperator_LShift_Sub"):
        "1 - 16 makes the first prefix 16 windows long: the prefix's length does not change "
        "the answer (see the NumberReplacer entry of this line)",
    ("imu_static", "if m == n:", "core/ReplaceComparisonOperator_Eq_Is"):
        "m = min(n, 2 m) is the very object n once it reaches it (CPython's min returns "
        "an argument), so `is` and `==` agree",
    ("gps_static", 'values = {f"sigma_{a}_m": (float(s), "m") for a, s in zip("enu", sigma, '
                   'strict=True)}', "core/ReplaceTrueWithFalse"):
        "sigma has one entry per column of the (m, 3) array: zip's strict can never fire",
    ("gps_static", 'for a, s in zip("enu", sigma, strict=True)})', "core/ReplaceTrueWithFalse"):
        "sigma of sigma: the same zip over the three columns, strict can never fire",
    ("dr_ak", "if np.any(np.diff(t_d) <= 0):", "core/ReplaceComparisonOperator_LtE_Lt"):
        "equal times are merged before (_distance_epochs keeps the last of each), so a "
        "difference of exactly 0 never reaches this check",
    ("dr_imu", "self._t_ref, self._cov0 = float(self._t[0]), np.zeros((3, 3))  # growth "
               "restart point", "core/NumberReplacer", 63):
        "the start's restart covariance is all zeros, and it is only added where "
        "`self._cov0.any()` (a restart overwrites it with a (3, 3)): zeros of any shape "
        "are never read",
    ("dr_imu", "self._t_ref, self._cov0 = float(self._t[0]), np.zeros((3, 3))  # growth "
               "restart point", "core/NumberReplacer", 66):
        "the start's restart covariance is all zeros, and it is only added where "
        "`self._cov0.any()` (a restart overwrites it with a (3, 3)): zeros of any shape "
        "are never read",
    ("dr_imu", "tilt = self._tilt_at_ref if self._t_ref > self._t[0] else None",
     "core/ReplaceComparisonOperator_Gt_GtE"):
        "at _t_ref == t[0] (no restart, or one at or before the first record: dt = 0) "
        "_tilt_at_ref is growth.tilt_rad (sqrt(x^2 + 0) = |x| in IEEE arithmetic), which is "
        "what the growth model takes for None",
    ("dr_ak", "ok = np.isfinite(t_s) & np.isfinite(speed)",
     "core/ReplaceBinaryOperator_BitAnd_Mul"):
        "the product of two boolean arrays is their logical and, of dtype bool",
    ("dr_ak", "if (np.isfinite(yaw) & ~(np.isfinite(roll) & np.isfinite(pitch))).any():",
     "core/ReplaceBinaryOperator_BitAnd_Mul"):
        "the product of two boolean arrays is their logical and, of dtype bool",
    ("dr_ak", "len(grid_rad) - 1)", "core/ReplaceBinaryOperator_Sub_Add", 33):
        "the clip's upper bound never binds (see its Sub_Mul entry): searchsorted - 1 is at "
        "most r - 1, below r + 1 as well",
    ("dr_ak", "if len(t_h) == 0:", "core/ReplaceComparisonOperator_Eq_LtE"):
        "a length is never negative: len(t_h) <= 0 is len(t_h) == 0",
    ("dr_ak", 'if t0 is None and static is not None and t_d[0] <= float(static["t1_s"]) < '
              't_d[-1]:', "core/ReplaceComparisonOperator_LtE_IsNot"):
        "t_d[0] (a numpy scalar made by the indexing) is never the float just made, so the "
        "mutant also takes a standstill end t1 < t_d[0] as the start: t0 = t1 then keeps "
        "t_d >= t1, every epoch (at least two, _distance_epochs), exactly what t0 = None "
        "does; t0 is read nowhere else (a NaN t1 fails `< t_d[-1]` in both)",
    ("dr_ak", "return idx, step[:, 0]", "core/NumberReplacer", 28, "return idx, step[:, -1]"):
        "the branch is for p.shape[1] == 1: step has one column, so step[:, -1] is step[:, 0] "
        "(step[:, 1] is not equivalent: an IndexError)",
    ("imu400cc", 'voltage = self.options.mode == "voltage"',
     "core/ReplaceComparisonOperator_Eq_GtE"):
        "mode is one of 'scaled', 'voltage', 'angle' (Options refuses others), and only "
        "'voltage' is >= 'voltage' as a string",
    ("imu400cc", 'voltage = opt.mode == "voltage"', "core/ReplaceComparisonOperator_Eq_GtE"):
        "mode is one of 'scaled', 'voltage', 'angle' (Options refuses others), and only "
        "'voltage' is >= 'voltage' as a string",
    ("ins", "moved = (i1 >= 0) & (d[\"distance_m\"][np.maximum(i1, 0)] !=",
     "core/ReplaceComparisonOperator_GtE_Gt"):
        "at i1 = 0 the reading before the window's start is i0 <= i1 = 0, so both sides read "
        "reading 0 (a finite distance: add drops the others) and `moved` is False either way",
    ("imu_static", "m = min(n, max(16 * w, 1 << 16))", "core/ReplaceBinaryOperator_LShift_BitAnd"):
        "1 & 16 = 0 makes the first prefix 16 windows long: the prefix's length does not "
        "change the answer (see the NumberReplacer entry of this line)",
    ("compass_deviation", "a, b = t_g[i0] + (o.settle_s if i0 > 0 else 0.0), t_g[i1 - 1] - 0.5",
     "core/ReplaceComparisonOperator_Gt_NotEq"):
        "i0 runs over the leg bounds, which start at 0 and increase: i0 > 0 is i0 != 0",
    ("compass_deviation", "return h[j][near] % (2 * np.pi), b[near] % (2 * np.pi)",
     "core/ReplaceBinaryOperator_Mod_Add", 49):
        "the reference bearings b of _heading_pairs enter the result only through "
        "wrap_pi(b - h - correction) (the robust fit and pair_deviation_rad; they are not "
        "stored), which is 2 pi periodic: b + 2 pi and b mod 2 pi differ by whole turns, so "
        "the results differ only in the rounding of that one addition (1 ulp of |b| + 2 pi: "
        "2e-15 rad for a bearing within a turn), not in any figure a test can ask for",
    ("compass_deviation", "m_, b, g, t, wsum = (np.array(c) for c in list(zip(*rows, "
                          "strict=True))[:5])", "core/ReplaceTrueWithFalse"):
        "zip(*rows) zips the legs' rows with each other, and every row is the same 6-tuple "
        "(the one rows.append in _joint): strict=True never finds unequal lengths to refuse",
    ("compass_deviation", "table = np.radians(np.asarray(o.pairs_deg, dtype=float).reshape(-1, "
                          "2))", "core/NumberReplacer", 77,
     "table = np.radians(np.asarray(o.pairs_deg, dtype=float).reshape(- 2, 2))"):
        "numpy's reshape takes any negative size as the one unknown dimension, not only -1 "
        "(numpy 2.4.6 here: (-2, 2) gives the same (n, 2) table, an empty one for an empty "
        "list, and the same ValueError 'cannot reshape array of size 3 into shape (2)' for an "
        "odd count, without a warning)",
    ("compass_deviation", 'correction = declination - (conv if o.reference_north == "grid" else '
                          '0.0)', "core/ReplaceComparisonOperator_Eq_LtE"):
        "reference_north is 'grid' or 'true' (its validator refuses others, from a spec or "
        "Python), "
        "and of the two only 'grid' is <= 'grid' as a string ('t' > 'g')",
    ("timebase", "a, b = max(bounds[j], c + 1 - window), c + 1           # the records before "
                 "the step", "core/ReplaceBinaryOperator_Add_BitOr", 49):
        "c | 1 = c + 1 for even c; for odd c it leaves the last record before the step out of "
        "the minimum latency, a change of at most the jitter (ms) that the rounding to whole "
        "wraps (>= 0.49 s) absorbs (an empty window would need two wraps at successive records)",
    ("dr_imu", "d, lo, hi = self.options.decimate, max(a - 1, 0), min(b + 1, len(self._t))",
     "core/NumberReplacer", 66,
     "d, lo, hi = self.options.decimate, max(a - 1, 0), min(b + 2, len(self._t))"):
        "one more record read after row b, which is cut off again (w[a - lo:b - lo]): rows "
        "are turned into the body frame one by one, and the lever arm's w' at the rows kept "
        "is np.gradient's central difference over their neighbours a - 1 .. b only (its "
        "one-sided edge formula falls on row b, not kept); the tracks are the same to the "
        "bit (checked: decimate 1 and 3, with and without a lever arm, chunks of 7 records)",
    ("dr_imu", "if self.options.output_every > 1:", "core/ReplaceComparisonOperator_Gt_NotEq"):
        "Options refuses output_every < 1 (validator ge(1), NaN included), and for x >= 1 "
        "x > 1 is x != 1",
    ("dr_imu", "d, lo, hi = self.options.decimate, max(a - 1, 0), min(b + 1, len(self._t))",
     "core/NumberReplacer", 51,
     "d, lo, hi = self.options.decimate, max(a - 2, 0), min(b + 1, len(self._t))"):
        "one more record read before row a - 1 (from the second chunk on; a = 1 gives lo = 0 "
        "either way), cut off again by w[a - lo:b - lo]: rows are turned into the body frame "
        "one by one, and the lever arm's w' at the rows kept is np.gradient's central "
        "difference over their neighbours a - 1 .. b only (row a - 1, now inside, is not "
        "kept); the tracks are the same to the bit (checked: decimate 1, 2, 3, chunks of 7, "
        "100, 1000 and 2^18, with and without a lever arm and a mounting rotation)",
    ("dr_imu", "rate = (len(tu) - 1) / (tu[-1] - tu[0]) if len(tu) > 1 and tu[-1] > tu[0] "
               "else 1.0", "core/NumberReplacer", 61,
     "rate = (len(tu) - 1) / (tu[-1] - tu[0]) if len(tu) > 0 and tu[-1] > tu[0] else 1.0"):
        "len(tu) >= 1 here (no reading in the window returned None above), and with one "
        "reading tu[-1] > tu[0] compares it with itself, False (NaN too): both give 1.0",
    ("dr_imu", "rate = (len(tu) - 1) / (tu[-1] - tu[0]) if len(tu) > 1 and tu[-1] > tu[0] "
               "else 1.0", "core/ReplaceComparisonOperator_Gt_NotEq", 74):
        "tu is sorted (np.sort of the readings' times in the window [lo, hi], so finite): "
        "tu[-1] >= tu[0], where tu[-1] > tu[0] is tu[-1] != tu[0]",
    ("ins", "if k + 1 - lo < 8:", "core/ReplaceBinaryOperator_Sub_LShift"):
        "k is a Python int (searchsorted wrapped in int, k1 + 1) and lo = max(k - 63, 0): "
        "for k < 63 lo = 0 and (k + 1) << 0 = k + 1 - 0; for k >= 63 both sides are at "
        "least 64 (a Python int shift does not overflow), never < 8",
    ("ins", "acc = np.zeros(11)", "core/NumberReplacer", 23, "acc = np.zeros( 12)"):
        "the block accumulator is read and written by index only: the kernel zeroes and fills "
        "acc[0..10] (for i in range(11); 10 is spare) and _mechanise / _epoch read acc[0..9]; "
        "a 12th element is never touched (np.zeros(10) is not equivalent: acc[10] is written)",
    ("ins", "lo = max(a - 1, 0)", "core/ReplaceBinaryOperator_Sub_RShift"):
        "a >> 1 equals a - 1 for a = 1 and a = 2 (and 0 at a = 0 as max(-1, 0)); for a >= 3 "
        "it is smaller: more rows before a - 1 are computed and cut off again by fo[a - lo:] "
        "(row a's backward difference uses rows a - 1 and a only, elementwise: the same "
        "numbers to the bit, as the a - 2 entry above; only the work grows with a)",
    ("ins", "if k + 1 - lo < 8:", "core/ReplaceBinaryOperator_Sub_BitOr"):
        "k >= 0 is an int and lo = max(k - 63, 0): for k < 63 lo = 0 and (k + 1) | 0 = k + 1 "
        "- 0; for k >= 63 (k + 1) | lo >= k + 1 >= 64 (an or of non-negative ints is at least "
        "each), never < 8, as k + 1 - lo = 64 is not (see the LShift entry of this line)",
    ("ins", "if d > 0:", "core/NumberReplacer", 15, "if d > -1:"):
        "_grow_store's drop of shown epochs: d = min(shown, n - 1) >= -1 (shown, n >= 0) and "
        "-1 > -1 is False, so the mutant differs at d = 0 only, where it copies rows [0, n) "
        "onto themselves, subtracts and adds 0 and sets shown = 0, which it already is: "
        "shown <= n - 1 always (0, or n - 1 as the live form's _emit sets it; n only grows "
        "after that but for a drop, which resets shown to 0), so d = shown; d > 1 is not "
        "equivalent (one shown epoch kept)",
    ("ins", "if k + 1 - lo < 8:", "core/ReplaceBinaryOperator_Sub_BitXor"):
        "(k + 1) ^ lo (the comparison binds last): for k < 63 lo = 0 and (k + 1) ^ 0 = k + 1 "
        "- 0; for k >= 63 k + 1 = lo + 64, and adding 64 to lo changes a bit at 6 or above "
        "(bit 6 or a carry past it), so the xor has such a bit: >= 64, never < 8, as k + 1 - "
        "lo = 64 is not (checked for k up to 2e6; see the LShift entry of this line)",
    ("ins", "table = (np.zeros(2), np.zeros(2)) if table is None else table",
     "core/NumberReplacer"):
        "the placeholder sigma table (any size) is never read: _fixed_config returns no table "
        "only with a constant compass sigma, which it puts in C_COMPASS_SIGMA, and the "
        "compiled loop reads the table only where that is NaN, the sentinel of a table "
        "(compass_updates); its type (two 1-d float64 arrays) does "
        "not change with the size, so no other compilation either",
    ("imu_growth", "left = (np.arange(len(tau_s)) <= max(kmin, 1)) & (tau_s <= tau_s[-1] / 10)",
     "core/ReplaceBinaryOperator_BitAnd_Mul"):
        "the product of two boolean arrays is their logical and, of dtype bool",
    ("timebase", "spans = [float(np.ptp(xs[a:b])) if b > a else 0.0 for a, b in pieces]",
     "core/ReplaceComparisonOperator_Gt_IsNot"):
        "the piece edges increase strictly (0, the cuts: unique indices in 1 .. n - 1, n; "
        "_merge_tiny keeps an increasing subsequence ending at n), so b > a for every piece, "
        "and two different numbers are two objects: `b is not a` is True as well",
    ("timebase", "j = int(np.clip(np.searchsorted(xs_h[hull], xm) - 1, 0, len(hull) - 2))",
     "core/ReplaceBinaryOperator_Sub_BitOr", 70):
        "the clip's upper bound never binds (see its `+ 2` entry): len(hull) | 2 is larger "
        "still",
    ("timebase", "if len(x) < 2 or np.ptp(x) <= 0:", "core/ReplaceComparisonOperator_LtE_Eq"):
        "x holds finite times only here (the pairs with a non-finite time are dropped above), "
        "so np.ptp(x) = max - min is >= 0 (+inf at most, on overflow) and never NaN: "
        "`<= 0` is `== 0`",
    ("timebase", "if len(chunk_end) == 0:", "core/ReplaceComparisonOperator_Eq_LtE"):
        "len() is never negative, so `<= 0` is `== 0`",
    ("kalman", "for j in range(c + 1, 4):", "core/ReplaceBinaryOperator_Add_Mul", 33):
        "the PSD check's elimination from column c on: j = c also sets w[i, c] to "
        "w[i, c] - (w[i, c] / d) d, a column no later pivot reads (pivot c' > c reads rows "
        "and columns > c' only), so the check gives the same answer",
    ("imu_growth", "sig_var = np.sqrt(2 / (m - 1))  # relative standard deviation of each "
                   "variance", "core/NumberReplacer", 26):
        "sig_var only scales the weighted least squares' rows (scale = 1 / (var sig_var)): "
        "sqrt(3 / (m - 1)) or sqrt(1 / (m - 1)) is a common factor of every row, the same "
        "solution (to the solver's round-off)",
    ("imu_growth", "L, m, var_e, var_n = (np.array(c, float) for c in zip(*rows, "
                   "strict=True))", "core/ReplaceTrueWithFalse"):
        "zip(*rows) zips the rows, each a 4-tuple built by the one rows.append above: "
        "its iterables all have length 4, so strict can never fire",
}
# imu_static's first prefix, every other operator of its line (the exhaustive run of 16 Dec
# 2026): 16 * w and 1 << 16 each still meet the other in max(), so the prefix is at least
# min(n, 16 w) long, at least one window, and its length does not change the answer (the
# NumberReplacer entry of the line)
EQUIVALENT.update({
    ("imu_static", "m = min(n, max(16 * w, 1 << 16))", f"core/ReplaceBinaryOperator_{op}"):
        "the first prefix's length only, at least one window long (see the NumberReplacer "
        "entry of this line)"
    for op in ("LShift_Add", "LShift_BitOr", "LShift_BitXor", "LShift_Div", "LShift_FloorDiv",
               "LShift_Mod", "LShift_Mul", "LShift_Pow", "LShift_RShift", "Mul_Add",
               "Mul_BitAnd", "Mul_BitOr", "Mul_BitXor", "Mul_Div", "Mul_FloorDiv", "Mul_LShift",
               "Mul_Mod", "Mul_Pow", "Mul_RShift", "Mul_Sub")})


def _function_lines(source: str, names: tuple[str, ...]) -> list[tuple[int, int]]:
    """The (first, last) line of every function or property called one of ``names``."""
    return [(node.lineno, node.end_lineno) for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name in names]


def _annotation_spans(source: str) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """(start, end) (line, column) of every annotation: with ``from __future__ import
    annotations`` they are never evaluated, so a mutant there (``float | None`` ->
    ``float ^ None``) is equivalent by construction and left out of the score."""
    tree = ast.parse(source)
    if "from __future__ import annotations" not in source:
        return []
    nodes = []
    for node in ast.walk(tree):
        if isinstance(node, ast.arg | ast.AnnAssign) and node.annotation is not None:
            nodes.append(node.annotation)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.returns:
            nodes.append(node.returns)
    return [((a.lineno, a.col_offset), (a.end_lineno, a.end_col_offset)) for a in nodes]


def _scratch_copy(dest: Path) -> None:
    files = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], check=True,
                           capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file() and not src.is_symlink():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
        elif src.is_symlink():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            (dest / rel).symlink_to(os.readlink(src))
    (dest / "ns1002_plugins").symlink_to("plugins")


def _env(work: Path, target: Target) -> dict[str, str]:
    env = dict(os.environ, NS1002_NO_NUMBA=target.python_only or target.module,
               PYTHONPATH=str(work))
    # the real-data tests look for ../shared beside the checkout, not beside the scratch copy
    shared = ROOT.parent / "shared"
    if "NS1002_SHARED" not in env and shared.is_dir():
        env["NS1002_SHARED"] = str(shared.resolve())
    return env


def _place(lines: list[str], row: int, col: int, operator: str) -> tuple[str, int, str]:
    """A mutant's place by content: the stripped line, the column from its first character
    and the operator, so it is found again after edits elsewhere in the file moved it (the
    + 1 and - 1 of a number share their place)."""
    line = lines[row - 1]
    return line.strip(), col - (len(line) - len(line.lstrip())), operator


def ran_before(folders: list[Path], name: str, target: Target) -> set[tuple[str, int, str]]:
    """The places (``_place``) of every mutant of ``name`` that ran in the kept sessions of
    ``folders``, read against the source each session mutated (its scratch copy)."""
    places = set()
    for folder in folders:
        db = folder / f"{name}.sqlite"
        if not db.exists():
            continue
        lines = (folder / target.path).read_text().splitlines()
        con = sqlite3.connect(db)
        rows = con.execute("SELECT m.start_pos_row, m.start_pos_col, m.operator_name FROM "
                           "work_results r JOIN mutation_specs m ON r.job_id = m.job_id"
                           ).fetchall()
        con.close()
        places.update(_place(lines, *r) for r in rows)
    return places


def _prune(db: Path, source: str, functions: tuple[str, ...], sample: int | None,
           seed: int, fresh_after: tuple[int, ...] = (), fresh_size: int | None = None,
           fresh_drawn: tuple[int, ...] = (), fresh_from: set = frozenset()) -> int:
    """Drop the mutants outside ``functions`` (if given) or inside annotations, then all but
    ``sample`` of the rest; returns how many were in scope before sampling. The draw is over
    the mutants sorted by place and operator (cosmic-ray's job ids are random), so a seed
    draws the same mutants from the same source; ``fresh_after`` first leaves out what those
    seeds drew (with ``fresh_size`` mutants each, default ``sample``), so a second sample
    shares no mutant with the first (random.sample's draws are prefix-consistent: a larger
    ``fresh_size`` leaves out a superset of a smaller draw's mutants). ``fresh_drawn``, one
    number per earlier seed: only the first that many of each seed's draw (what it ran) are
    left out, the rest of those draws stay in (a small module that supersets exhaust). Each
    earlier seed is redrawn as if drawn from the pool of the whole draws before it: a seed
    that itself ran with ``fresh_drawn`` drew from the mutants not run instead, so its
    redraw here is not what it ran (docs/testing.md, sample 10). ``fresh_from`` (places, see
    ``ran_before``) leaves out by content what kept sessions ran, after those redraws."""
    keep_lines = _function_lines(source, functions)
    spans = _annotation_spans(source)
    con = sqlite3.connect(db)
    rows = con.execute("SELECT job_id, start_pos_row, start_pos_col, end_pos_row, end_pos_col, "
                       "operator_name, occurrence FROM mutation_specs").fetchall()
    jobs = sorted((r[1:], r[0]) for r in rows
                  if (not keep_lines or any(a <= r[1] <= b for a, b in keep_lines))
                  and not any(a <= (r[1], r[2]) < b for a, b in spans))
    total = len(jobs)
    if sample is not None:
        pool, ran = jobs, set()
        for i, earlier in enumerate(fresh_after):
            size = fresh_size or sample
            draw = random.Random(earlier).sample(pool, min(size, len(pool)))
            ran.update(draw[:fresh_drawn[i]] if fresh_drawn else draw)
            drawn = set(draw)
            pool = [j for j in pool if j not in drawn]
        jobs = [j for j in jobs if j not in ran] if fresh_drawn else pool
        if fresh_from:
            lines = source.splitlines()
            jobs = [j for j in jobs if _place(lines, j[0][0], j[0][1], j[0][4]) not in fresh_from]
        jobs = random.Random(seed).sample(jobs, min(sample, len(jobs)))
    keep = {j for _, j in jobs}
    drop = [(j,) for j, *_ in rows if j not in keep]
    con.executemany("DELETE FROM mutation_specs WHERE job_id = ?", drop)
    con.executemany("DELETE FROM work_items WHERE job_id = ?", drop)
    con.commit()
    con.close()
    return total


def _mutated_line(diff: str | None) -> str:
    """The mutant's version of the mutated line (the diff's first added line, stripped)."""
    return next((ln[1:].strip() for ln in (diff or "").splitlines()
                 if ln.startswith("+") and not ln.startswith("+++")), "")


def _outcomes(db: Path, source: str, name: str = "") -> tuple[int, int, int, list[str]]:
    """(mutants run, killed, equivalent left out, the survivors' descriptions)."""
    con = sqlite3.connect(db)
    rows = con.execute(
        "SELECT r.test_outcome, m.start_pos_row, m.start_pos_col, m.operator_name, "
        "m.occurrence, r.diff FROM work_results r JOIN mutation_specs m ON r.job_id = m.job_id"
    ).fetchall()
    con.close()
    spans = _annotation_spans(source)
    lines = source.splitlines()

    def judged(r) -> bool:
        line = lines[r[1] - 1].strip()
        return ((name, line, r[3]) in EQUIVALENT or (name, line, r[3], r[2]) in EQUIVALENT
                or (name, line, r[3], r[2], _mutated_line(r[5])) in EQUIVALENT)

    equivalent = [r for r in rows if any(a <= (r[1], r[2]) < b for a, b in spans)
                  or (r[0] == "SURVIVED" and judged(r))]
    rows = [r for r in rows if r not in equivalent]
    survived = sorted((row, op, occ) for out, row, _, op, occ, _ in rows if out == "SURVIVED")
    return len(rows), len(rows) - len(survived), len(equivalent), [
        f"line {r}: {op} #{o}: {lines[r - 1].strip()[:70]}" for r, op, o in survived]


def run_module(name: str, target: Target, work: Path, sample: int | None, seed: int,
               retry: bool = False, fresh_after: tuple[int, ...] = (),
               fresh_size: int | None = None, fresh_drawn: tuple[int, ...] = (),
               fresh_from: tuple[Path, ...] = ()) -> dict:
    """Mutate one module in ``work``; ``retry`` re-runs only the survivors of its last session
    (after new tests were copied in)."""
    env = _env(work, target)
    command = f"{PYTEST} {target.tests}"
    t0 = time.perf_counter()
    clean = subprocess.run(command, shell=True, cwd=work, env=env, capture_output=True)
    clean_s = time.perf_counter() - t0
    if clean.returncode != 0:
        tail = clean.stdout.decode()[-2000:]
        raise SystemExit(f"{name}: the tests fail before mutation:\n{tail}")
    config = work / f"{name}.toml"
    config.write_text(
        "[cosmic-ray]\n"
        f"module-path = {target.path!r}\n"
        f"timeout = {max(30.0, 3 * clean_s):.0f}\n"
        "excluded-modules = []\n"
        f"test-command = {command!r}\n"
        "[cosmic-ray.distributor]\nname = \"local\"\n")
    db = work / f"{name}.sqlite"
    source = (work / target.path).read_text()
    if retry and db.exists():
        con = sqlite3.connect(db)
        con.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED'")
        con.commit()
        total = int(con.execute("SELECT value FROM meta WHERE key = 'in_scope'").fetchone()[0])
        con.close()
    else:
        db.unlink(missing_ok=True)
        subprocess.run(["cosmic-ray", "init", str(config), str(db)], cwd=work, env=env,
                       check=True)
        places = ran_before(list(fresh_from), name, target)
        total = _prune(db, source, target.functions, sample, seed, fresh_after, fresh_size,
                       fresh_drawn, places)
        if fresh_from:
            print(f"{name}: {len(places)} places ran in the kept sessions, left out", flush=True)
        con = sqlite3.connect(db)
        con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
        con.execute("INSERT INTO meta VALUES ('in_scope', ?)", (str(total),))
        con.commit()
        con.close()
    subprocess.run(["cosmic-ray", "exec", str(config), str(db)], cwd=work, env=env, check=True)
    return summarise(name, target, work, clean_s)


def summarise(name: str, target: Target, work: Path, clean_s: float = math.nan) -> dict:
    """The figures of the module's session in ``work``."""
    db = work / f"{name}.sqlite"
    con = sqlite3.connect(db)
    total = int(con.execute("SELECT value FROM meta WHERE key = 'in_scope'").fetchone()[0])
    con.close()
    done, killed, equivalent, survivors = _outcomes(db, (work / target.path).read_text(), name)
    return {"module": name, "path": target.path, "mutants": total, "run": done,
            "killed": killed, "equivalent": equivalent, "survivors": survivors,
            "clean_s": clean_s}


def interval(killed: int, run: int, level: float = 0.95) -> tuple[float, float]:
    """Clopper-Pearson interval of the true kill rate (%) from ``killed`` of ``run``."""
    from scipy.stats import beta

    a = (1 - level) / 2
    lo = beta.ppf(a, killed, run - killed + 1) if killed else 0.0
    hi = beta.ppf(1 - a, killed + 1, run - killed) if killed < run else 1.0
    return 100 * float(lo), 100 * float(hi)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"default: all of {', '.join(TARGETS)}")
    ap.add_argument("--sample", type=int, help="mutants drawn per module (default: all)")
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--fresh-after", type=int, nargs="*", default=(), metavar="SEED",
                    help="with --sample: leave out the mutants these seeds draw first, so the "
                         "sample is fresh")
    ap.add_argument("--fresh-size", type=int, metavar="N",
                    help="with --fresh-after: how many mutants those seeds drew per module "
                         "(default: --sample; give the earlier samples' size when this one "
                         "is smaller)")
    ap.add_argument("--fresh-drawn", type=int, nargs="+", metavar="N",
                    help="with --fresh-after: how many of each seed's draw it ran (one per "
                         "seed); only those are left out")
    ap.add_argument("--fresh-from", type=Path, nargs="+", default=(), metavar="DIR",
                    help="with --sample: leave out every mutant whose place (line, column, "
                         "operator) ran in the kept sessions of these folders")
    ap.add_argument("--keep", type=Path, help="scratch folder to keep (default: a temporary one)")
    ap.add_argument("--retry-survivors", action="store_true",
                    help="with --keep: copy the checkout's tests and docs in again and re-run "
                         "only the survivors of the kept sessions")
    ap.add_argument("--report", action="store_true",
                    help="with --keep: print the figures of the kept sessions, run nothing")
    ap.add_argument("--list", action="store_true", help="print modules and test commands")
    args = ap.parse_args(argv)
    names = args.modules or list(TARGETS)
    if args.fresh_drawn and len(args.fresh_drawn) != len(args.fresh_after):
        ap.error(f"--fresh-drawn: one number per --fresh-after seed "
                 f"({len(args.fresh_after)}), not {len(args.fresh_drawn)}")
    if missing := [str(d) for d in args.fresh_from if not d.is_dir()]:
        ap.error(f"--fresh-from: no kept session folder {', '.join(missing)}")
    if unknown := sorted(set(names) - set(TARGETS)):
        ap.error(f"unknown module {', '.join(unknown)}; choose from {', '.join(TARGETS)}")
    if args.list:
        for n in names:
            print(f"{n:18s} {TARGETS[n].path:45s} {PYTEST} {TARGETS[n].tests}")
        return 0
    if shutil.which("cosmic-ray") is None:
        raise SystemExit("cosmic-ray is not installed: pip install cosmic-ray")
    work = args.keep or Path(tempfile.mkdtemp(prefix="ns1002-mutation-"))
    work.mkdir(parents=True, exist_ok=True)
    if args.report:
        pass
    elif args.retry_survivors and (work / "tests").is_dir():
        # the new tests, and the docs whose figures tests read back (tests/docfigures.py)
        for folder in ("tests", "docs"):
            shutil.rmtree(work / folder)
            shutil.copytree(ROOT / folder, work / folder,
                            ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copy2(ROOT / "README.md", work / "README.md")
    elif not (work / "pyproject.toml").exists():
        _scratch_copy(work)
    if args.retry_survivors:
        print(f"scratch copy: {work}; re-running the survivors of its sessions")
    elif not args.report:
        print(f"scratch copy: {work}; sample: {args.sample or 'all'} per module, "
              f"seed {args.seed}")
    worst, pooled = 100.0, [0, 0]
    for n in names:
        if args.report:
            if not (work / f"{n}.sqlite").exists():
                continue
            r = summarise(n, TARGETS[n], work)
        else:
            r = run_module(n, TARGETS[n], work, args.sample, args.seed, args.retry_survivors,
                           tuple(args.fresh_after), args.fresh_size,
                           tuple(args.fresh_drawn or ()), tuple(args.fresh_from))
        score = 100.0 * r["killed"] / r["run"] if r["run"] else float("nan")
        pooled[0] += r["killed"]
        pooled[1] += r["run"]
        worst = min(worst, score)
        lo, hi = interval(r["killed"], r["run"]) if r["run"] else (math.nan, math.nan)
        print(f"{n:18s} {r['killed']:4d}/{r['run']:<4d} killed = {score:5.1f} % "
              f"[95 %: {lo:.0f}-{hi:.0f} %] "
              f"({r['mutants']} mutants in scope; {r['equivalent']} equivalent left out"
              + (f"; clean tests {r['clean_s']:.0f} s" if r["clean_s"] == r["clean_s"] else "")
              + ")", flush=True)
        for s in r["survivors"]:
            print(f"    survived {s}", flush=True)
    if pooled[1]:
        lo, hi = interval(*pooled)
        print(f"{'all':18s} {pooled[0]:4d}/{pooled[1]:<4d} killed = "
              f"{100.0 * pooled[0] / pooled[1]:5.1f} % [95 %: {lo:.0f}-{hi:.0f} %]")
    return 0 if worst >= 90.0 else 1


if __name__ == "__main__":
    sys.exit(main())
