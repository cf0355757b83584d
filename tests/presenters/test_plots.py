"""Plots presenter: real PNG/SVG files, the geometry of the ellipses, the calibration curves."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import attrs
import numpy as np

from ns1002_core.interfaces import CalibrationResult
from ns1002_core.options import build_options
from ns1002_core.track import Track
from ns1002_plugins.presenters import _common
from ns1002_plugins.presenters.plots import (
    Plots,
    _bounds,
    allan_figure,
    bias_length_figure,
    compass_figure,
    fourier_deviation,
    growth_figure,
    route_figure,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _rgb(hex_color: str) -> np.ndarray:
    return np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)]) / 255.0


def test_present_writes_every_figure_as_png_and_svg(scene):
    files = Plots().present(scene)
    stems = {f.stem for f in files}
    assert stems == {"route", "route_zoom", "deviation", "sigma", "bias_vs_length_imu_static",
                     "allan_imu_growth", "growth_imu_growth", "compass_deviation"}
    assert {f.suffix for f in files} == {".png", ".svg"}
    for f in files:
        assert f.parent == scene.out_dir and f.stat().st_size > 5000, f
        if f.suffix == ".png":
            assert f.read_bytes()[:8] == PNG_MAGIC
        else:
            assert ET.parse(f).getroot().tag.endswith("svg")


def test_route_png_shows_the_tracks_in_their_colours(scene):
    import matplotlib.image as mpimg

    tracks = _common.select_tracks(scene)
    ref = _common.reference(scene, tracks)
    fig = route_figure(tracks, ref, {"kalman.filtered"},
                       limits=_bounds([ref[1], tracks["kalman.filtered"]]))
    path = scene.out_dir / "route.png"
    scene.out_dir.mkdir()
    fig.savefig(path, dpi=80)
    img = mpimg.imread(path)[..., :3]
    # every track has its own colour of the tab10 cycle: dr_imu is the 2nd (orange), dr_ak
    # the 3rd (green); a line 1.4 pt wide at 80 dpi covers hundreds of pixels
    for colour in ("#ff7f0e", "#2ca02c", "#d62728"):
        near = np.all(np.abs(img - _rgb(colour)) < 0.08, axis=-1)
        assert near.sum() > 100, colour
    assert np.mean(np.all(img > 0.97, axis=-1)) > 0.5  # mostly white paper, not a blank error


def test_route_figure_axes_and_ellipses(scene):
    from matplotlib.collections import EllipseCollection

    tracks = _common.select_tracks(scene)
    ref = _common.reference(scene, tracks)
    assert ref is not None and ref[0] == "truth"
    fig = route_figure(tracks, ref, {"kalman.filtered"}, n_sigma=3.0, ellipse_interval_s=10.0)
    ax = fig.axes[0]
    assert ax.get_aspect() == 1.0  # equal axes: a metre is a metre both ways
    assert "E" in ax.get_xlabel() and "EPSG:25832" in ax.get_xlabel()
    assert "N" in ax.get_ylabel() and ax.get_title()
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"dr_imu", "dr_ak", "kalman.filtered", "truth (simulation)", "start"} <= set(labels)
    (coll,) = [c for c in ax.collections if isinstance(c, EllipseCollection)]
    track = tracks["kalman.filtered"]
    # 0..60 s every 10 s: slots 0,10,...,60 -> 7 ellipses, centred on those epochs
    k = np.flatnonzero(np.isclose(track.t_s[:, None], np.arange(0, 61, 10.0)).any(axis=1))
    np.testing.assert_allclose(coll.get_offsets(), track.enu_m[k, :2])
    a, b, az = _common.ellipse_axes(track.cov_enu_m2[k, :2, :2])
    # full axes of the 3-sigma ellipse: 2 * 3 a and 2 * 3 b; angle counter-clockwise from E
    np.testing.assert_allclose(coll.get_widths(), 6 * a)
    np.testing.assert_allclose(coll.get_heights(), 6 * b)
    np.testing.assert_allclose(coll.get_angles(), 90 - np.degrees(az))


def test_ellipse_axes_known_covariances():
    cov = np.array([[[4.0, 0.0], [0.0, 1.0]],       # major 2 m along east
                    [[1.0, 0.0], [0.0, 9.0]],       # major 3 m along north
                    [[2.5, 1.5], [1.5, 2.5]]])      # eigen 4 and 1 along NE / NW
    major, minor, az = _common.ellipse_axes(cov)
    np.testing.assert_allclose(major, [2, 3, 2], atol=1e-12)
    np.testing.assert_allclose(minor, [1, 1, 1], atol=1e-12)
    np.testing.assert_allclose(np.degrees(az), [90, 0, 45], atol=1e-9)


def test_fourier_deviation_is_the_spec_series():
    c = np.array([0.1, 0.2, -0.3, 0.05, 0.07])
    h = np.linspace(0, 2 * np.pi, 17)
    expected = c[0] + c[1] * np.sin(h) + c[2] * np.cos(h) + c[3] * np.sin(2 * h) \
        + c[4] * np.cos(2 * h)
    np.testing.assert_allclose(fourier_deviation(c, h), expected, atol=1e-15)
    np.testing.assert_allclose(fourier_deviation(c[:3], h), expected - c[3] * np.sin(2 * h)
                               - c[4] * np.cos(2 * h), atol=1e-15)


def test_calibration_figures_draw_the_stored_curves(scene):
    cal = scene.calibration
    fig = allan_figure("g", cal["imu_growth"])
    gyro_ax = fig.axes[0]
    x_line = gyro_ax.lines[0]
    tau = cal["imu_growth"]["allan_tau_s"]
    # drawn in deg/h: rad/s * 180/pi * 3600
    np.testing.assert_allclose(x_line.get_ydata(),
                               cal["imu_growth"]["allan_gyro_radps"][:, 0] * 180 / np.pi
                               * 3600)
    np.testing.assert_allclose(x_line.get_xdata(), tau)
    assert gyro_ax.get_xscale() == "log" and gyro_ax.get_yscale() == "log"
    arw = next(ln for ln in gyro_ax.lines if "ARW" in ln.get_label())
    # the ARW line is N / sqrt(tau); at tau = 1 s it equals N (IEEE 952)
    np.testing.assert_allclose(np.interp(0.0, np.log10(tau), np.log10(arw.get_ydata())),
                               np.log10(1e-3 * 180 / np.pi * 3600), atol=1e-9)

    fig = compass_figure("c", cal["compass_deviation"])
    ax = fig.axes[0]
    curve = ax.lines[0]
    np.testing.assert_allclose(curve.get_ydata()[::180], np.degrees(fourier_deviation(
        cal["compass_deviation"]["coeffs_rad"], np.radians([0, 90, 180, 270, 360]))),
        atol=1e-9)
    assert ax.get_xlim() == (0, 360)

    fig = growth_figure("g", cal["imu_growth"])
    line = fig.axes[0].lines[0]
    t = line.get_xdata()
    np.testing.assert_allclose(line.get_ydata(), np.sqrt(1e-6 * t ** 4 + 1e-4 * t ** 2))

    fig = bias_length_figure("s", cal["imu_static"])
    assert len(fig.axes) == 2  # gyro and accelerometer panels
    static = cal["imu_static"]
    # drawn as the difference from the value used, in deg/s
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(),
                               np.degrees(static["gyro_bias_vs_length_radps"][:, 0]
                                          - static["gyro_bias_radps"][0]))


def test_calibration_figures_skip_results_without_curves():
    only_values = CalibrationResult({"gyro_bias_radps": (np.zeros(3), "rad/s"),
                                     "duration_s": (60.0, "s")})
    for make in (allan_figure, bias_length_figure, compass_figure, growth_figure):
        assert make("x", only_values) is None


def test_inputs_select_tracks_and_no_reference_means_no_deviation_plot(scene, tmp_path):
    ctx = attrs.evolve(scene, inputs={"results": [scene.tracks["dr_ak"]]}, session_path=None,
                       calibration={}, out_dir=tmp_path / "sel")
    # dr_ak against the gps_reference track (the RTK route) when there is no /truth
    files = Plots(Plots.Options(formats=("svg",))).present(ctx)
    assert sorted(f.name for f in files) == ["deviation.svg", "route.svg", "sigma.svg"]
    lone = Track([0.0, 1.0], [[0, 0, 0], [1, 0, 0]], np.zeros((2, 3, 3)))
    ctx = attrs.evolve(ctx, inputs={"results": [lone]}, tracks={}, fused={},
                       out_dir=tmp_path / "lone")
    names = sorted(f.name for f in Plots(Plots.Options(formats=("png",))).present(ctx))
    assert names == ["route.png", "sigma.png"]


def test_options_reject_unknown_formats():
    opts, problems = build_options(Plots.Options, {"formats": ["png", "jpeg"]})
    assert opts is None and problems and "formats" in problems[0].key


def test_plugin_modules_import_no_heavy_packages():
    code = ("import sys\n"
            "import ns1002_plugins.presenters.plots, ns1002_plugins.presenters.csv\n"
            "import ns1002_plugins.presenters.geojson, ns1002_plugins.presenters.summary\n"
            "heavy = [m for m in ('matplotlib', 'h5py', 'scipy', 'pyproj') if m in sys.modules]\n"
            "assert not heavy, heavy\n")
    subprocess.run([sys.executable, "-c", code], check=True)
