"""GeoJSON presenter: RFC 7946 structure, WGS 84 coordinates checked against the geometry of
the UTM projection, the non-standard "local" grid, and the errors when pyproj is missing."""

from __future__ import annotations

import json
import math
import sys

import attrs
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ns1002_core.errors import PluginError
from ns1002_core.track import Track
from ns1002_plugins.presenters.geojson import GeoJSON, to_lon_lat, track_collection

# GRS80 (the ellipsoid of ETRS89 / EPSG:25832)
A_M, F = 6378137.0, 1 / 298.257222101
E2 = F * (2 - F)
K0 = 0.9996  # UTM scale on the central meridian


def meridian_radius_m(lat_rad: float) -> float:
    """M = a (1 - e^2) / (1 - e^2 sin^2 phi)^(3/2) (e.g. Torge, Geodesy, eq. 4.20)."""
    return A_M * (1 - E2) / (1 - E2 * math.sin(lat_rad) ** 2) ** 1.5


def _track(enu, crs="EPSG:25832", sigma=0.1):
    enu = np.asarray(enu, float)
    n = len(enu)
    cov = np.tile(np.diag([sigma ** 2, (2 * sigma) ** 2, sigma ** 2]), (n, 1, 1))
    return Track(np.arange(n, dtype=float), enu, cov, producer="x", plugin="dr_ak", crs=crs)


def test_wgs84_on_the_central_meridian_of_utm32():
    pytest.importorskip("pyproj")
    # E = 500 000 m is the central meridian, 9 deg E, of UTM zone 32: longitude exactly 9
    # (lon first: RFC 7946 sec. 3.1.1); 100 m of northing there is 100 m / (k0 M) of latitude
    enu = np.array([[500000.0, 6323000.0, 12.0], [500000.0, 6323100.0, 12.5]])
    lonlat = to_lon_lat(enu, "EPSG:25832")
    np.testing.assert_allclose(lonlat[:, 0], 9.0, atol=1e-12)
    assert 56.9 < lonlat[0, 1] < 57.1
    mid = math.radians(lonlat[:, 1].mean())
    dlat_deg = math.degrees(100.0 / (K0 * meridian_radius_m(mid)))
    # M varies by 2e-8 relative over 100 m: the mid-latitude M is exact to far below 1e-9
    assert lonlat[1, 1] - lonlat[0, 1] == pytest.approx(dlat_deg, rel=1e-7)
    np.testing.assert_array_equal(lonlat[:, 2], enu[:, 2])  # height passed through


def test_feature_collection_structure_and_properties():
    pytest.importorskip("pyproj")
    track = _track([[555000.0, 6323000.0, 10.0], [555000.0, 6322990.0, 10.0],
                    [554990.0, 6322990.0, 10.0]])
    doc = track_collection("dr_ak", track)
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    line, *points = doc["features"]
    assert line["geometry"]["type"] == "LineString"
    assert len(line["geometry"]["coordinates"]) == 3 and len(points) == 3
    assert line["properties"]["grid_crs"] == "EPSG:25832"
    lon, lat, _ = line["geometry"]["coordinates"][0]
    assert 9.9 < lon < 10.0 and 57.0 < lat < 57.1  # Aalborg
    p = points[1]["properties"]
    assert p["t_s"] == 1.0 and p["e_m"] == 555000.0 and p["n_m"] == 6322990.0
    assert p["sigma_e_m"] == pytest.approx(0.1) and p["sigma_n_m"] == pytest.approx(0.2)
    # diag(0.1, 0.2) m: the 1-sigma ellipse's major axis is 0.2 m and points north
    assert p["ellipse_major_m"] == pytest.approx(0.2) and p["ellipse_minor_m"] == pytest.approx(0.1)
    assert p["ellipse_azimuth_deg"] == pytest.approx(0.0)
    # 10 m grid west, 0.9 deg east of the central meridian: grid north is turned from true
    # north by the meridian convergence gamma ~ dlon sin(lat) (Snyder, Map Projections - A
    # Working Manual, eq. 8-14, first order: good to ~1e-4 relative here, hence 1e-3), so
    # latitude grows by 10 m sin(gamma) / M (unrounded coordinates: the file's 1e-8 deg
    # would be 1 % of this difference)
    assert points[2]["geometry"]["coordinates"][0] < points[1]["geometry"]["coordinates"][0]
    (lon0, lat0, _), (_, lat2, _) = to_lon_lat(track.enu_m[1:], track.crs)
    gamma = math.radians(lon0 - 9.0) * math.sin(math.radians(lat0))
    expected_deg = math.degrees(10.0 * math.sin(gamma) / meridian_radius_m(math.radians(lat0)))
    assert lat2 - lat0 == pytest.approx(expected_deg, rel=1e-3)
    json.dumps(doc, allow_nan=False)


def test_local_grid_keeps_metres_and_says_so():
    track = _track([[0.0, 0.0, 0.0], [1.23456, -7.5, 0.1]], crs="local")
    doc = track_collection("dr_imu", track)
    assert doc["crs"]["properties"]["name"] == "local"
    assert "not WGS 84" in doc["crs"]["properties"]["description"]
    assert doc["features"][0]["geometry"]["coordinates"] == [[0.0, 0.0, 0.0],
                                                             [1.2346, -7.5, 0.1]]


def test_nan_is_written_as_null():
    track = Track([0.0, 1.0], [[0, 0, 0], [1, 1, 0]],
                  np.array([np.eye(3), np.full((3, 3), np.nan)]), crs="local")
    doc = track_collection("t", track)
    assert doc["features"][-1]["properties"]["sigma_e_m"] is None
    json.dumps(doc, allow_nan=False)


def test_point_interval_keeps_the_last_epoch():
    t = np.arange(0.0, 10.01, 0.5)
    track = Track(t, np.column_stack([t, t, 0 * t]), np.tile(np.eye(3), (len(t), 1, 1)))
    doc = track_collection("t", track, point_interval_s=3.0)
    times = [f["properties"]["t_s"] for f in doc["features"] if f["geometry"]["type"] == "Point"]
    assert times == [0.0, 3.0, 6.0, 9.0, 10.0]


def test_present_one_file_per_track(scene):
    pytest.importorskip("pyproj")
    files = GeoJSON(GeoJSON.Options(point_interval_s=5.0)).present(scene)
    assert len(files) == 5 and all(f.suffix == ".geojson" for f in files)
    doc = json.loads((scene.out_dir / "track_kalman.filtered.geojson").read_text())
    assert doc["name"] == "kalman.filtered" and doc["features"][0]["properties"]["epochs"] == 601
    assert sum(f["geometry"]["type"] == "Point" for f in doc["features"]) == 13  # 0,5,..,60 s


def test_missing_pyproj_is_an_error_saying_how_to_fix(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyproj", None)  # import pyproj now raises ImportError
    with pytest.raises(PluginError, match=r"needs pyproj, a dependency of ns1002: reinstall"):
        track_collection("t", _track([[555000.0, 6323000.0, 0.0]]))
    track_collection("t", _track([[0.0, 0.0, 0.0]], crs="local"))  # needs no pyproj


def test_unknown_crs_is_an_error_naming_it(scene, tmp_path):
    pytest.importorskip("pyproj")
    bad = _track([[1.0, 2.0, 3.0]], crs="EPSG:999999")
    ctx = attrs.evolve(scene, inputs={"results": [bad]}, out_dir=tmp_path / "g")
    with pytest.raises(PluginError, match="EPSG:999999"):
        GeoJSON().present(ctx)


coord = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(enu=hnp.arrays(np.float64, st.tuples(st.integers(1, 8), st.just(3)), elements=coord),
       var=hnp.arrays(np.float64, 3, elements=st.floats(0, 1e4) | st.just(np.nan)),
       interval=st.sampled_from([0.0, 0.3, 2.0]))
def test_any_local_track_gives_valid_json(enu, var, interval):
    n = len(enu)
    track = Track(np.arange(n) * 0.5, enu, np.tile(np.diag(var), (n, 1, 1)), crs="local")
    doc = json.loads(json.dumps(track_collection("t", track, interval), allow_nan=False))
    points = [f for f in doc["features"] if f["geometry"]["type"] == "Point"]
    lines = [f for f in doc["features"] if f["geometry"]["type"] == "LineString"]
    assert len(lines) == (1 if n >= 2 else 0) and 1 <= len(points) <= n
    assert points[-1]["properties"]["t_s"] == pytest.approx(track.t_s[-1])
    for p in points:
        i = round(p["properties"]["t_s"] / 0.5)
        assert p["geometry"]["coordinates"][:2] == pytest.approx(enu[i, :2], abs=5e-5)
