"""`ns1002 run` in windows (docs/batch.md#memory) gives what the whole-session path gives.

The windowed path is the one a long session takes: the raw bytes read a block at a time, a
long stream's columns written to the results file as they are decoded and read back by
DR-IMU a chunk at a time (``Spill``, ``DiskColumn``, ``DrImuPropagator._body``). The
reference is the in-memory path (``keep_streams=True``: every stream decoded whole, DR-IMU
integrating the session in one chunk). Here the spill threshold and DR-IMU's chunk are made
small so a short TVInspection (250 k IMU records) takes the windowed path through many windows.
"""

from __future__ import annotations

import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from ns1002_core.nav.decoding import Spill
from ns1002_core.pipeline import run
from ns1002_core.sim import simulate_builtin
from ns1002_plugins.positioning import dr_imu

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("windowed")
    text = (EXAMPLES / "improved.toml").read_text().split("[presenters.")[0]
    # a smoother that reads the filter's stored pass (from the results file under `run`)
    text += '[filters.rts]\nplugin = "rts"\ninputs = ["kalman"]\n\n'
    # TVInspection has no GPS fixes in the sewer: no RTK reference source
    text = re.sub(r'\[sources\.rtk\]\nplugin = "gps_reference"\ninputs = \["gps.grid"\]\n\n',
                  "", text)
    spec = tmp / "improved.toml"
    spec.write_text(text)
    simulate_builtin("DeviationSwing", 1, tmp / "deviation.h5")
    session = simulate_builtin("TVInspection", 1, tmp / "tv.h5")
    whole = run(spec, session, out_dir=tmp / "whole", progress=False, keep_streams=True)
    mp = pytest.MonkeyPatch()
    mp.setattr(Spill, "RECORDS", 5000)  # IMU, compass and odometer spill
    mp.setattr(dr_imu, "CHUNK", 777)    # DR-IMU reads and integrates ~320 windows
    try:
        windowed = run(spec, session, out_dir=tmp / "windowed", progress=False,
                       keep_streams=False)
    finally:
        mp.undo()
    return whole, windowed


def test_the_windowed_run_spills_only_the_long_streams(runs):
    whole, windowed = runs
    with h5py.File(windowed.results_path) as w, h5py.File(whole.results_path) as f:
        assert w["streams/imu/inertial"].attrs.get("spilled")
        assert not f["streams/imu/inertial"].attrs.get("spilled")
        assert w["streams/compass/heading"].attrs.get("spilled")
        assert not w["streams/inclinometer/levelling"].attrs.get("spilled")  # ~3800 records


def test_windowed_decode_stores_the_same_streams(runs):
    whole, windowed = runs
    with h5py.File(windowed.results_path) as w, h5py.File(whole.results_path) as f:
        for inst in f["streams"]:
            for name, g in f["streams"][inst].items():
                assert sorted(g) == sorted(w["streams"][inst][name]), (inst, name)
                for col in g:  # decoding is exact: the same bytes give the same records
                    np.testing.assert_array_equal(g[col][()], w["streams"][inst][name][col][()],
                                                  err_msg=f"{inst}/{name}/{col}")


def test_windowed_dr_imu_and_filter_match_the_whole_session(runs):
    """1e-9 m: the windows integrate the same samples in the same order; what may differ is
    the rounding of the body-frame rotation (a matrix product over a chunk instead of the
    whole array), 1e-16 relative, which the ~400 s dead reckoning grows far less than this."""
    whole, windowed = runs
    a, b = whole.tracks["dr_imu"], windowed.tracks["dr_imu"]
    assert len(a) == len(b) > 1000
    np.testing.assert_array_equal(a.t_s, b.t_s)
    assert np.max(np.abs(a.enu_m - b.enu_m)) <= 1e-9
    assert np.max(np.abs(a.cov_enu_m2 - b.cov_enu_m2)) <= 1e-12
    # the dead reckoning moved: the comparison is not of two start points
    assert np.ptp(a.enu_m[:, 1]) > 50.0
    for name in ("filtered", "smoothed"):
        fa, fb = getattr(whole.fused["kalman"], name), getattr(windowed.fused["kalman"], name)
        assert np.max(np.abs(fa.enu_m - fb.enu_m)) <= 1e-9, name


def test_the_filter_spills_its_pass_and_stores_the_same_extras(runs):
    """Under `run` the Kalman filter stores its forward pass as it goes and smooths over it
    in place (Context.spill): the results file must hold what the in-memory path holds, the
    filtered pass not overwritten by the smoothed one."""
    whole, windowed = runs
    with h5py.File(windowed.results_path) as w, h5py.File(whole.results_path) as f:
        assert w["fused/kalman"].attrs.get("spilled")
        assert not f["fused/kalman"].attrs.get("spilled")
        fe, we = f["fused/kalman/extras"], w["fused/kalman/extras"]
        assert sorted(fe) == sorted(we) == sorted(["anchor_epoch", "cov_filt", "cov_pred",
                                                   "cov_smooth", "observed", "x_filt",
                                                   "x_pred", "x_smooth"])
        for key in fe:
            assert fe[key].attrs["unit"] == we[key].attrs["unit"], key
            assert np.max(np.abs(fe[key][()].astype(float) - we[key][()])) <= 1e-9, key
        # the filtered and the smoothed pass differ (else an in-place bug could hide)
        assert np.max(np.abs(we["x_filt"][()] - we["x_smooth"][()])) > 1e-3
        for name in ("filtered", "smoothed"):
            assert sorted(w[f"fused/kalman/{name}"]) == sorted(f[f"fused/kalman/{name}"])


def test_a_smoother_reads_the_stored_pass_of_a_windowed_run(runs):
    """`rts` after `kalman` under `run`: the pass comes from the results file, and smoothing
    it again gives what the filter's own smoother gave (the same equations, spec 6)."""
    whole, windowed = runs
    for r in (whole, windowed):
        assert np.max(np.abs(r.fused["rts"].smoothed.enu_m
                             - r.fused["kalman"].smoothed.enu_m)) <= 1e-9
    assert windowed.fused["kalman"].extras == {}  # presenters get tracks, not the pass
