"""GeoJSON export: one FeatureCollection per track (the route as a LineString, and Points
with the uncertainty of each epoch).

RFC 7946 requires WGS 84 longitude/latitude (sec. 4), so grid coordinates in a real CRS are
transformed with pyproj (the optional extra ``ns1002[geo]``). A track in the ``"local"``
grid (offsets from the start point, no map projection) cannot be placed on the earth: its
file holds the grid E/N in metres and a top-level ``"crs"`` member (the GeoJSON 2008 form)
naming the non-standard grid, which RFC 7946 sec. 6.1 allows as a foreign member but
ordinary GIS software will not understand — see docs/presenters.md.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any, ClassVar

import attrs
import numpy as np
from ns1002_plugins.presenters._common import (
    RESULTS_SLOT,
    ellipse_axes,
    file_stem,
    out_dir,
    select_tracks,
)

from ns1002_core.errors import PluginError
from ns1002_core.interfaces import Context, Presenter, Slot
from ns1002_core.options import option
from ns1002_core.track import Track

log = logging.getLogger(__name__)

WGS84 = "EPSG:4326"


def to_lon_lat(enu_m: np.ndarray, crs: str) -> np.ndarray:
    """Grid E/N/U in ``crs`` -> (lon_deg, lat_deg, u_m), shape (n, 3); the height is kept
    as it is (the grid's height, not transformed to ellipsoidal)."""
    try:
        import pyproj  # optional: only for tracks in a real CRS
    except ImportError:
        raise PluginError(f"geojson: the track is in {crs}; GeoJSON needs WGS 84 lon/lat and "
                          f"the transformation needs pyproj: pip install 'ns1002[geo]'") from None
    try:
        tr = pyproj.Transformer.from_crs(crs, WGS84, always_xy=True)
    except pyproj.exceptions.CRSError as exc:
        raise PluginError(f"geojson: {crs!r} is not a CRS pyproj knows ({exc}); set the site's "
                          f"crs to e.g. 'EPSG:25832', or 'local'") from None
    lon, lat = tr.transform(enu_m[:, 0], enu_m[:, 1])
    return np.column_stack([lon, lat, enu_m[:, 2]])


def _num(x: float, digits: int) -> float | None:
    """A JSON number (NaN and inf are not JSON: null instead)."""
    x = float(x)
    return round(x, digits) if math.isfinite(x) else None


def track_collection(name: str, track: Track, point_interval_s: float = 0.0) -> dict[str, Any]:
    """The FeatureCollection of one track (a plain dict, ready for ``json.dump``).

    point_interval_s : a Point every so many seconds (0: every epoch); the last epoch always.
    """
    local = track.crs == "local"
    xyz = track.enu_m if local else to_lon_lat(track.enu_m, track.crs)
    # 1e-8 deg is 1.1 mm on the ground (RFC 7946 sec. 11.2 suggests no more than needed);
    # grid metres to 0.1 mm
    digits = 4 if local else 8

    def coord(i: int) -> list[float | None]:
        return [_num(xyz[i, 0], digits), _num(xyz[i, 1], digits), _num(xyz[i, 2], 4)]

    n = len(track)
    sigma = track.sigma_enu_m
    major, minor, azimuth = ellipse_axes(track.cov_enu_m2[:, :2, :2])
    if point_interval_s > 0 and n:
        slot = np.floor((track.t_s - track.t_s[0]) / point_interval_s)
        idx = np.flatnonzero(np.concatenate([[True], np.diff(slot) > 0]))
        if idx[-1] != n - 1:
            idx = np.append(idx, n - 1)
    else:
        idx = np.arange(n)
    features: list[dict[str, Any]] = []
    if n >= 2:
        features.append({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": [coord(i) for i in range(n)]},
            "properties": {
                "name": name, "kind": "route", "producer": track.producer,
                "plugin": track.plugin, "grid_crs": track.crs, "epochs": n,
                "t_start_s": _num(track.t_s[0], 4), "t_end_s": _num(track.t_s[-1], 4),
                "final_sigma_e_m": _num(sigma[-1, 0], 4), "final_sigma_n_m": _num(sigma[-1, 1], 4)},
        })
    for i in idx:
        features.append({
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": coord(int(i))},
            "properties": {
                "name": name, "kind": "epoch", "t_s": _num(track.t_s[i], 4),
                "e_m": _num(track.enu_m[i, 0], 4), "n_m": _num(track.enu_m[i, 1], 4),
                "u_m": _num(track.enu_m[i, 2], 4),
                "sigma_e_m": _num(sigma[i, 0], 4), "sigma_n_m": _num(sigma[i, 1], 4),
                "sigma_u_m": _num(sigma[i, 2], 4),
                "cov_en_m2": _num(track.cov_enu_m2[i, 0, 1], 8),
                # 1-sigma horizontal ellipse; azimuth of the major axis from grid north
                "ellipse_major_m": _num(major[i], 4), "ellipse_minor_m": _num(minor[i], 4),
                "ellipse_azimuth_deg": _num(np.degrees(azimuth[i]), 2)},
        })
    out: dict[str, Any] = {"type": "FeatureCollection", "name": name, "features": features}
    if local:
        out["crs"] = {"type": "name", "properties": {
            "name": "local",
            "description": "non-standard: coordinates are grid east/north/up offsets in metres "
                           "from the session's start point, not WGS 84 longitude/latitude"}}
    return out


class GeoJSON(Presenter):
    """One GeoJSON FeatureCollection per track, in WGS 84 when the track's CRS is a real one."""

    name = "geojson"
    description = "Tracks as GeoJSON (RFC 7946, WGS 84 lon/lat via pyproj; sigma per point)"
    inputs: ClassVar[tuple[Slot, ...]] = (RESULTS_SLOT,)

    @attrs.frozen
    class Options:
        point_interval_s: float = option(
            0.0, unit="s", doc="Write a Point feature every so many seconds (0: every epoch)",
            validator=attrs.validators.ge(0))
        prefix: str = option("track_", doc="File names are <prefix><track name>.geojson")

    def present(self, ctx: Context) -> list[Path]:
        folder = out_dir(ctx)
        files = []
        for name, track in select_tracks(ctx).items():
            path = folder / f"{self.options.prefix}{file_stem(name)}.geojson"
            doc = track_collection(name, track, self.options.point_interval_s)
            path.write_text(json.dumps(doc, allow_nan=False, separators=(",", ":")) + "\n")
            log.info("wrote %s (%d features)", path, len(doc["features"]))
            files.append(path)
        return files
