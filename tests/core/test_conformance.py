"""Every built-in plugin passes the conformance check of its kind (ns1002_core.testing), on
the contexts the batch runner builds for a short simulated drive; and the live runner times
records as the batch runner does, latency_s included."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

from ns1002_core import testing
from ns1002_core.interfaces import Context
from ns1002_core.pipeline import run, step_context, window
from ns1002_core.sim.record import simulate
from ns1002_core.sim.scenario import parse_scenario
from ns1002_core.spec import assign_inputs, load_spec

SCENARIO = """
name = "Conformance"
seed = 5
route = [{go = 6.0, speed_mps = 1.0}, {turn = 90.0, rate_dps = 30.0}, {go = 3.0, speed_mps = 1.0}]
[site]
crs = "EPSG:25832"
start_e_m = 559000.0
start_n_m = 6319500.0
start_heading_deg = 90.0
[motion]
static_s = 4.0
end_s = 1.0
[instruments.imu]
plugin = "imu400cc"
[instruments.compass]
plugin = "azimuth1000"
[instruments.gps]
plugin = "gps500"
[instruments.odometer]
plugin = "odometer"
options = { format = "line", counts_per_m = 100.0 }
[instruments.inclinometer]
plugin = "inclinometer"
"""

# a deviation table (compass, reference) in degrees: 1.5 sin h + 0.5 cos 2h
PAIRS = [[h, h + 1.5 * math.sin(math.radians(h)) + 0.5 * math.cos(math.radians(2 * h))]
         for h in range(0, 360, 30)]

SPEC = f"""
version = 1
[session]
name = "conformance"
[instruments.imu]
plugin = "imu400cc"
[instruments.compass]
plugin = "azimuth1000"
latency_s = 0.05
[instruments.gps]
plugin = "gps500"
[instruments.odometer]
plugin = "odometer"
options = {{ format = "line", counts_per_m = 100.0 }}
[instruments.inclinometer]
plugin = "inclinometer"
[calibration.imu_bias]
plugin = "imu_static"
inputs = ["imu.inertial", "inclinometer.levelling"]
options = {{ min_duration_s = 2.0 }}
[calibration.gps_still]
plugin = "gps_static"
inputs = ["gps.grid"]
window_s = [0, 4]
options = {{ min_fixes = 3 }}   # 1 Hz fixes over the 4 s standstill
[calibration.compass]
plugin = "compass_deviation"
options = {{ pairs_deg = {PAIRS!r} }}
[sources.dr_imu]
plugin = "dr_imu"
inputs = ["imu.inertial"]
calibration = ["imu_bias"]
[sources.dr_ak]
plugin = "dr_ak"
inputs = ["compass.heading", "odometer.distance"]
calibration = ["compass", "imu_bias"]
[sources.rtk]
plugin = "gps_reference"
inputs = ["gps.grid"]
[filters.kalman]
plugin = "kalman"
inputs = ["dr_imu", "dr_ak"]
options = {{ method = 1, smooth = true }}
[filters.rts]
plugin = "rts"
inputs = ["kalman"]
[presenters.csv]
plugin = "csv"
[presenters.geojson]
plugin = "geojson"
[presenters.summary]
plugin = "summary"
[presenters.plots]
plugin = "plots"
options = {{ formats = ["png"] }}
"""


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("conformance")
    session = folder / "drive.h5"
    simulate(parse_scenario(SCENARIO), session)
    (folder / "spec.toml").write_text(SPEC)
    return run(load_spec(folder / "spec.toml"), session, out_dir=folder / "out",
               progress=False)


def calibration_context(result, entry) -> Context:
    """What the batch runner gives a calibration (pipeline._calibrate_all)."""
    assigned, _ = assign_inputs(entry.cls.inputs, entry.inputs, result.spec.kinds)
    inputs = {slot: [attrs.evolve(result.streams[r], records=window(
        result.streams[r].records, entry.window_s, result.t0_s)) for r in refs]
        for slot, refs in assigned.items()}
    return Context(inputs=inputs, site=result.spec.site, name=entry.name)


@pytest.mark.parametrize("name", ["imu_bias", "gps_still", "compass"])
def test_builtin_calibrations_conform(batch, name):
    entry = batch.spec.calibration[name]
    testing.check_calibration(entry.cls, calibration_context(batch, entry), entry.options)


@pytest.mark.parametrize("name", ["dr_imu", "dr_ak", "rtk"])
def test_builtin_sources_conform_and_live_equals_batch(batch, name):
    entry = batch.spec.sources[name]
    # the live runner starts the sources when the standstill calibration ends (docs/live.md)
    t1 = float(batch.calibration["imu_bias"]["t1_s"])
    # 1e-6 m: live adds step by step where batch sums with cumsum; rounding of 6e6 m
    # coordinates over ~1000 epochs stays below 1e-8 m
    testing.check_position_source(entry.cls, step_context(batch.spec, entry, batch),
                                  entry.options, start_s=t1, atol_m=1e-6)


@pytest.mark.parametrize("name", ["kalman", "rts"])
def test_builtin_filters_conform(batch, name):
    entry = batch.spec.filters[name]
    # the Kalman filter's live form, fed the source epochs in time order, runs the batch
    # equations epoch by epoch: the same positions to the rounding of 6e6 m coordinates
    # (an observation arriving late would change the epochs emitted before it: by design)
    testing.check_filter(entry.cls, step_context(batch.spec, entry, batch), entry.options,
                         live_atol_m=1e-6 if name == "kalman" else None)


@pytest.mark.parametrize("name", ["csv", "geojson", "summary", "plots"])
def test_builtin_presenters_conform(batch, name, tmp_path):
    entry = batch.spec.presenters[name]
    ctx = step_context(batch.spec, entry, batch, session_path=batch.session_path)
    testing.check_presenter(entry.cls, ctx, tmp_path / name, entry.options)


def test_live_runner_times_records_as_the_batch_runner(batch):
    # the compass (no device clock) has latency_s = 0.05 in the spec: batch subtracts it,
    # and so must the live runner
    testing.check_live_timing(batch.spec.path, batch.session_path)


def test_check_live_timing_catches_a_live_runner_without_latency(batch, monkeypatch):
    from ns1002_core import pipeline

    feed = pipeline.LivePipeline.feed

    def no_latency(self, instrument, data, t_s):
        out = feed(self, instrument, data, t_s)
        for recs in out.values():
            recs["t_s"] = recs["t_s"] + self.spec.instruments[instrument].latency_s
        return out

    monkeypatch.setattr(pipeline.LivePipeline, "feed", no_latency)
    with pytest.raises(AssertionError, match=r"compass\.heading: live and batch times differ"):
        testing.check_live_timing(batch.spec.path, batch.session_path)


def test_check_live_timing_catches_a_live_runner_that_produces_nothing(batch, monkeypatch):
    from ns1002_core import pipeline

    monkeypatch.setattr(pipeline.LivePipeline, "feed", lambda self, instrument, data, t_s: {})
    with pytest.raises(AssertionError, match=r"compass\.heading: the batch run decoded \d+ "
                       r"records, the live runner none"):
        testing.check_live_timing(batch.spec.path, batch.session_path)


def test_the_checks_fail_on_a_broken_source(batch):
    entry = batch.spec.sources["rtk"]
    ctx = step_context(batch.spec, entry, batch)

    class Skewed(entry.cls):
        def compute(self, ctx):
            track = super().compute(ctx)
            cov = track.cov_enu_m2.copy()
            cov[:, 0, 1] += 0.01  # E-N covariance without its N-E mirror
            return attrs.evolve(track, cov_enu_m2=cov)

    with pytest.raises(AssertionError, match="Skewed: cov_enu_m2 must be symmetric"):
        testing.check_position_source(Skewed, ctx, entry.options)
    assert np.all(np.diff(batch.tracks["rtk"].t_s) > 0)
