"""The INS options the real recordings needed (docs/realdata.md), on a simulated session
with GNSS: the start at the first fix and a GNSS outage window."""

from __future__ import annotations

import numpy as np
import pytest

from ns1002_core.pipeline import run
from ns1002_core.session import Session
from ns1002_core.sim import simulate_builtin

SPEC = """version = 1
[instruments.imu]
plugin = "imu400cc"
[instruments.gps]
plugin = "gps500"
[calibration.imu_bias]
plugin = "imu_static"
inputs = ["imu.inertial"]
[filters.ins]
plugin = "ins"
inputs = ["imu.inertial", "gps.grid"]
calibration = ["imu_bias"]
options = {{ start = "first_fix", fix_sigma_m = 0.02, fix_outage_s = [{t0}, {t1}] }}
"""


@pytest.fixture(scope="module")
def outage(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ins_options")
    session = simulate_builtin("KloakHoved2", 4, folder / "hoved2.h5")
    spec = folder / "outage.toml"
    spec.write_text(SPEC.format(t0=60.0, t1=75.0))
    result = run(spec, session, progress=False)
    with Session.open(result.results_path) as s:
        fixes, _ = s.read_stream("gps", "grid")
    return result.fused["ins"], fixes


def test_the_track_starts_at_the_first_fix(outage):
    fused, fixes = outage
    first = np.array([fixes["e_m"][0], fixes["n_m"][0], fixes["u_m"][0]])
    # the origin is the first fix itself: before any fix update the position error is 0
    np.testing.assert_allclose(fused.filtered.enu_m[0], first, atol=1e-9)
    # and its sigma is the fix's (0.02 m per horizontal axis)
    assert np.sqrt(fused.filtered.cov_enu_m2[0, 0, 0]) == pytest.approx(0.02, rel=1e-6)


def test_no_fix_of_the_outage_window_is_used(outage):
    fused, fixes = outage
    t = fixes["t_s"]
    outside = int(np.sum((t < 60.0) | (t > 75.0)))
    acc, rej = fused.extras["counts_gnss"][0][:2]
    # every fix outside the window is decided once; the window's 15 s of 1 Hz fixes are
    # not (a fix after the last IMU sample may be left over: at most one)
    assert outside - 1 <= acc + rej <= outside
    assert outside < len(t) - 10


def _forward_stub(**options):
    """The buffers and options that :meth:`InsForward.add` and the standstill's wheel
    guard read, without a session (the level sensor frame: no mounting)."""
    from types import SimpleNamespace

    from ns1002_plugins.filters.ins import InsOptions

    return SimpleNamespace(o=InsOptions(**options), buf={}, _room={}, name="ins",
                           _att_c_bs=np.eye(3), _vel_c_bs=np.eye(3), _c_bs=np.eye(3))


def _attitude_records(n: int, cov_deg: float = 2.0) -> dict[str, np.ndarray]:
    t = np.arange(n, dtype=float)
    return {"t_s": t, "roll_rad": np.full(n, 0.01), "pitch_rad": np.full(n, -0.02),
            "yaw_rad": np.linspace(0.0, 1.0, n),
            "cov_att_rad2": np.tile(np.eye(3) * np.radians(cov_deg) ** 2, (n, 1, 1))}


@pytest.mark.parametrize("use_yaw", [True, False])
def test_attitude_yaw_false_leaves_the_yaw_row_out_and_keeps_the_readings(use_yaw):
    from ns1002_plugins.filters.ins import InsForward

    fwd = _forward_stub(attitude_yaw=use_yaw)
    InsForward.add(fwd, "attitude", _attitude_records(5))
    a = fwd.buf["attitude"]
    assert len(a["t_s"]) == 5  # an infinite yaw sigma drops no reading (roll/pitch stay)
    np.testing.assert_allclose(a["var"][:, :2], np.radians(2.0) ** 2)  # the stated 2 deg
    assert np.all(np.isinf(a["var"][:, 2]) != use_yaw)
    np.testing.assert_allclose(a["rpy"][:, 2], np.linspace(0.0, 1.0, 5))  # yaw kept for the start


def test_a_wheel_twist_over_three_sigma_vetoes_a_standstill():
    from ns1002_plugins.filters.ins import InsForward

    fwd = _forward_stub(velocity_sigma_mps=0.05, zupt_window_s=0.5)
    t = np.arange(0.0, 10.0, 0.1)
    speed = np.where((t >= 4.0) & (t < 5.0), 0.2, 0.1)  # 0.1 m/s < 3 sigma = 0.15 m/s
    fwd.buf["velocity"] = {"t_s": t, "vel_body_mps": np.c_[speed, 0 * t, 0 * t]}
    tt = np.array([2.0, 3.45, 3.55, 4.5, 5.35, 5.45, 8.0])
    # turning within 0.5 s either side of [4.0, 4.9] -> [3.5, 5.4] (the samples at 0.1 s)
    np.testing.assert_array_equal(InsForward._wheels_turning(fwd, tt),
                                  [False, False, True, True, True, False, False])
