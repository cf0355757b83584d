"""GPS point standard deviation from a static recording (spec 7.4).

The sample standard deviation per axis of the fixes of a receiver standing still, with its
own uncertainty ``sigma / sqrt(2 (m - 1))`` (m fixes, one mean estimated; spec 7.2's
"standard deviation of a standard deviation"). RTK fixes at 1 Hz are correlated in time, so
a few minutes are needed before the spread is representative.
"""

from __future__ import annotations

import attrs
import numpy as np

from ns1002_core.interfaces import Calibration, CalibrationResult, Context, Slot
from ns1002_core.options import option


@attrs.frozen
class Options:
    qualities: tuple[int, ...] | None = option(
        None, doc="Keep only fixes with these `quality` values (e.g. [3] for RTK fixed in "
        "$GPLLK); default all")
    min_fixes: int = option(10, doc="Fewest fixes accepted", validator=attrs.validators.ge(3))


class GpsStatic(Calibration):
    name = "gps_static"
    description = "GPS point standard deviation per axis from a static recording (spec 7.4)"
    inputs = (Slot("gps", ("grid_position",), doc="grid fixes of a receiver standing still"),)
    Options = Options

    def calibrate(self, ctx: Context) -> CalibrationResult:
        o: Options = self.options
        gps = ctx.one("gps")
        if gps is None:
            raise ValueError("gps_static needs a grid_position stream in its `gps` input")
        rec = gps.records
        keep = np.ones(len(rec["e_m"]), bool)
        if o.qualities is not None and "quality" in rec:
            keep &= np.isin(rec["quality"], o.qualities)
        enu = np.stack([rec["e_m"], rec["n_m"], rec["u_m"]], axis=1)[keep]
        enu = enu[np.all(np.isfinite(enu), axis=1)]
        m = len(enu)
        if m < o.min_fixes:
            raise ValueError(f"gps_static: {gps.ref} has {m} usable fixes, fewer than "
                             f"min_fixes={o.min_fixes}; record longer or relax `qualities`")
        sigma = enu.std(axis=0, ddof=1)
        t = rec["t_s"][keep] if "t_s" in rec else None
        values = {f"sigma_{a}_m": (float(s), "m") for a, s in zip("enu", sigma, strict=True)}
        values.update({f"sigma_sigma_{a}_m": (float(s / np.sqrt(2 * (m - 1))), "m")
                       for a, s in zip("enu", sigma, strict=True)})
        values["mean_enu_m"] = (enu.mean(axis=0), "m")
        values["n_fixes"] = (m, "")
        if t is not None and len(t):
            values["duration_s"] = (float(t[-1] - t[0]), "s")
        return CalibrationResult(values, {"stream": gps.ref, "qualities": o.qualities})
