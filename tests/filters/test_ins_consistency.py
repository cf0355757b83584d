"""The INS's covariance where the seed example's tuning sets it (docs/estimator.md, Tuning):
at a standstill the position variance grows as the ZUPT's random walk, sigma^2 dt per second
and axis, and nowhere else; with the example's ZUPT and NHC sigmas the filter is not
overconfident (mean NIS not above its degrees of freedom)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ns1002_core.pipeline import run
from ns1002_core.sim.record import simulate
from ns1002_core.sim.scenario import parse_scenario
from tests.filters.test_ins import SPEC
from tests.filters.test_ins_distance import INPUTS

ROOT = Path(__file__).resolve().parents[2]

# 30 s on the start point, a 10 m leg, a turn, 5 m, 5 s stop: the seed's trolley in short
SCENARIO = """name = "ins-consistency"
seed = 3
route = [
  {go = 10.0, speed_mps = 1.0},
  {turn = 90.0, rate_dps = 18.0},
  {go = 5.0, speed_mps = 0.8},
  {stop = 5.0},
]

[motion]
static_s = 30.0
end_s = 1.0

[instruments.imu]
plugin = "imu400cc"

[instruments.compass]
plugin = "azimuth1000"
errors = {deviation_deg = [0.0, 0.0, 0.0, 0.0, 0.0]}

[instruments.odometer]
plugin = "odometer"
options = {format = "line", counts_per_m = 100.0}
"""

# the seed example's ZUPT and NHC sigmas are what is varied
OPTIONS = "declination_rad = {decl!r}, convergence_rad = {conv!r}, zupt_sigma_mps = {zupt!r}, " \
    "nhc_sigma_mps = {nhc!r}"


def _example_sigmas() -> tuple[float, float]:
    doc = tomllib.loads((ROOT / "examples" / "seed_sensors.toml").read_text())
    o = doc["filters"]["ins"]["options"]
    return float(o["zupt_sigma_mps"]), float(o["nhc_sigma_mps"])


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    import h5py

    folder = tmp_path_factory.mktemp("ins-consistency")
    path = simulate(parse_scenario(SCENARIO, "c.toml"), folder / "route.h5", seed=3)
    with h5py.File(path, "r") as f:  # what a surveyor looks up; processing never reads /truth
        corr = (float(f["truth"].attrs["declination_rad"]),
                float(f["truth"].attrs["convergence_rad"]))
    return folder, path, corr


def _run(session, zupt: float, nhc: float):
    folder, path, (decl, conv) = session
    spec = folder / f"z{zupt}-n{nhc}.toml"
    spec.write_text(SPEC.format(inputs=INPUTS, options=OPTIONS.format(decl=decl, conv=conv,
                                                                      zupt=zupt, nhc=nhc)))
    return run(spec, path, out_dir=folder / f"out-{zupt}-{nhc}", progress=False).fused["ins"]


@pytest.mark.parametrize("zupt", [0.01, "example"])
def test_a_standstill_wanders_only_as_the_zupt_random_walk(session, zupt):
    """Across the vehicle, position is seen at rest only through v = 0 each tick (dt = 0.1
    s) with white noise sigma, so its variance grows by sigma^2 dt per second (the Kalman
    steady state of p' = v, z = v + n: Maybeck vol. 1, 5.x; nothing else moves it there).
    The accelerometer's white noise adds about 10 % at 1 mm/s (the same two-state filter
    with VRW 0.1 m/s/sqrt(h): 1.09e-7 against 1e-7 m^2/s), less at 1 cm/s; hence 0.85-1.3.
    Along it the odometer's reading, unchanged, holds the position too (its distance state):
    the variance grows by less there (more so the weaker the ZUPT)."""
    z, n = _example_sigmas()
    sigma = z if zupt == "example" else zupt
    track = _run(session, sigma, n).filtered
    t, cov = track.t_s, track.cov_enu_m2
    i0, i1 = np.searchsorted(t, [5.0, 25.0])  # inside the 30 s standstill
    yaw = track.att_rpy_rad[i0, 2]  # grid yaw: forward is (sin, cos) in E, N
    fwd, side = np.array([math.sin(yaw), math.cos(yaw)]), np.array([math.cos(yaw), -math.sin(yaw)])
    d = cov[i1, :2, :2] - cov[i0, :2, :2]
    expected = sigma ** 2 * 0.1 * (t[i1] - t[i0])
    assert 0.85 * expected < side @ d @ side < 1.3 * expected
    assert fwd @ d @ fwd < side @ d @ side


def test_the_example_sigmas_are_not_overconfident(session):
    """The simulated trolley stands still and does not slip, so ZUPT and NHC innovations
    are the INS's own errors: a consistent filter has mean NIS = dof (3 and 2); an
    overconfident R would give several times that. Mean of hundreds of correlated NIS
    values: 1.5 x dof leaves room for the correlation, far below an overconfident R
    (R 10x too small: NIS ~10x dof)."""
    fused = _run(session, *_example_sigmas())
    for kind, dof in (("zupt", 3), ("nhc", 2)):
        nis = fused.extras[f"nis_{kind}"][0]
        assert len(nis) > 100, kind
        assert np.mean(nis) < 1.5 * dof, kind
        assert fused.extras[f"counts_{kind}"][0][1] == 0, kind  # no rejection
