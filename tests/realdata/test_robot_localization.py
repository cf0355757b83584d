"""robot_localization's test bags through examples/robot_localization_test{1,2}.toml, as a
user runs them (`ns1002 import rosbag` + `ns1002 run`), against that package's own expected
EKF end poses (test_ekf_localization_node_bag{1,2}.yaml)."""

from __future__ import annotations

import numpy as np

from ns1002_core.cli import main
from ns1002_core.session import Session

from .conftest import EXAMPLES

# final_x, final_y, final_z, tolerance of robot_localization's EKF tests
EKF_END = {"test1": (np.array([-40.0454, -76.9988, -2.6974]), 1.0452),
           "test2": (np.array([1.0206, 3.4292, 0.7419]), 0.1383)}


def _run(shared, tmp_path, name, spec=None):
    bag = shared / "testdata" / "robot_localization" / f"{name}.bag"
    session = tmp_path / f"{name}.h5"
    assert main(["import", "rosbag", str(bag), "-o", str(session)]) == 0
    assert main(["run", str(spec or EXAMPLES / f"robot_localization_{name}.toml"), "-i",
                 str(session)]) == 0
    with Session.open(tmp_path / f"{name}-out" / f"{name}.results.h5") as s:
        end = {n: s.read_track(n).enu_m[-1] for n in s.tracks()}
        for n in s.fused():
            f = s.read_fused(n)
            end[n] = f.smoothed.enu_m[-1]
            end[f"{n}_cov"] = f.smoothed.cov_enu_m2[-1]
            end[f"{n}_sigma"] = np.sqrt(np.diagonal(f.smoothed.cov_enu_m2[-1]))
            end[f"{n}_counts"] = {k[len("counts_"):]: v[0].tolist()
                                  for k, v in f.extras.items() if k.startswith("counts_")}
        return end


def test_test1_with_the_bags_own_mounting(shared, tmp_path):
    end = _run(shared, tmp_path, "test1")
    ref, tol = EKF_END["test1"]
    # the plan (IMU yaw through the mounting + odometry distance): the bar is 1.0 m
    # after 359 m (measured 0.99 m; the EKF itself is only trusted to 1.05 m in 3-D)
    assert np.linalg.norm(end["plan"][:2] - ref[:2]) < 1.0
    # the 3-D twist through the full attitude, as the EKF fuses it: within its tolerance
    # (measured 0.35 m)
    assert np.linalg.norm(end["odometry3d"] - ref) < tol


    # the INS (IMU + wheel twist + the AHRS's roll and pitch; its yaw left out, see
    # test_test1_ahrs_yaw_against_the_bags_gps) is NOT near the EKF's end pose: the EKF
    # follows the AHRS yaw's 22 deg deviation, the INS the gyro (measured 83.6 m apart,
    # docs/realdata.md); it takes every roll/pitch reading and every twist (measured 371
    # of 371, 2875 of 2875) and holds the EKF's height (measured -2.40 m against -2.70 m;
    # 3 sigma 2.5 m)
    assert np.linalg.norm(end["ins"][:2] - ref[:2]) > 50.0
    assert end["ins_counts"]["attitude"][1:] == [0, 2]  # none refused, 2 rows: roll, pitch
    acc, rej = end["ins_counts"]["velocity"][:2]
    assert rej / (acc + rej) < 0.01
    assert abs(end["ins"][2] - ref[2]) < 3 * end["ins_sigma"][2]
    _the_bags_gps_tells_which_yaw_is_right(tmp_path / "test1-out" / "test1.results.h5")


def _shape_errors_m(t_s, enu_m, fix_t_s, fix_en_m) -> tuple[np.ndarray, np.ndarray]:
    """The fixes' distances (m) from a track after the best 2-D rotation and translation
    (Procrustes, Kabsch's SVD: the odometry frame's heading and origin are not the GPS's,
    so only the path's shape is compared), and the track's epoch index at each fix."""
    m = (fix_t_s >= t_s[0]) & (fix_t_s <= t_s[-1])
    q = np.c_[np.interp(fix_t_s[m], t_s, enu_m[:, 0]), np.interp(fix_t_s[m], t_s, enu_m[:, 1])]
    a, b = q - q.mean(axis=0), fix_en_m[m] - fix_en_m[m].mean(axis=0)
    u, _, vt = np.linalg.svd(a.T @ b)
    r = (u @ vt).T
    k = np.clip(np.searchsorted(t_s, fix_t_s[m]), 0, len(t_s) - 1)
    return np.linalg.norm(b - a @ r.T, axis=1), k


def _the_bags_gps_tells_which_yaw_is_right(results) -> None:
    # test1.bag's own GPS (/fix, 0.9 m stated; never given to a filter here) tells which yaw
    # is right: the path through the AHRS yaw (odometry3d, which lands on the EKF's end
    # pose) is the wrong shape, the INS's through the gyro the right one (measured 21.4 m
    # and 3.5 m RMS about the fixes after the best rotation + shift; the wheels through
    # the gyro alone 3.0 m, benchmarks/rosbag_consistency.py). Against its own horizontal
    # sigma the INS holds 93 % of the fixes within 3 sigma (the fit and the GPS's own 0.9 m
    # blur it), odometry3d none (its 0.46 m sigma at the end, 32 m off there)
    with Session.open(results) as s:
        gps, _ = s.read_stream("rosbag", "geodetic")
        tracks = {"odometry3d": s.read_track("odometry3d"), "ins": s.read_fused("ins").smoothed}
    # a sphere of the equatorial radius: scale errors of 0.2 % (0.2 m over the ~100 m
    # site), far below the 6 m and 21 m told apart here
    r_earth = 6378137.0
    fix_en = np.c_[(gps["lon_rad"] - gps["lon_rad"][0]) * r_earth * np.cos(gps["lat_rad"][0]),
                   (gps["lat_rad"] - gps["lat_rad"][0]) * r_earth]
    inside = {}
    for name, tr in tracks.items():
        err, k = _shape_errors_m(tr.t_s, tr.enu_m, gps["t_s"], fix_en)
        sigma_h = np.sqrt(np.trace(tr.cov_enu_m2[k, :2, :2], axis1=1, axis2=2))
        inside[name] = np.mean(err < 3 * sigma_h)
        rms = np.sqrt(np.mean(err ** 2))
        assert rms > 15.0 if name == "odometry3d" else rms < 5.0
    assert inside["ins"] > 0.8
    assert inside["odometry3d"] < 0.05


def test_test1_mounting_matters(shared, tmp_path):
    # without the launch file's transform the IMU's yaw is the yaw of a sensor lying on its
    # side: the plan is rotated by ~90 deg and ends ~120 m off (the bug this fixes)
    text = (EXAMPLES / "robot_localization_test1.toml").read_text()
    spec = tmp_path / "unmounted.toml"
    text = text.split("\n[filters.ins]")[0]  # the plan alone shows it
    spec.write_text("\n".join(line for line in text.splitlines()
                              if not line.startswith("stream_mounting")))
    end = _run(shared, tmp_path, "test1", spec)
    assert np.linalg.norm(end["plan"][:2] - EKF_END["test1"][0][:2]) > 50.0


def test_test2(shared, tmp_path):
    end = _run(shared, tmp_path, "test2")
    ref, tol = EKF_END["test2"]
    assert np.linalg.norm(end["odometry3d"] - ref) < tol  # measured 0.014 m
    # the plan takes the whole 3-D path length of the odometry as horizontal: on test2's
    # 0.74 m climb it overshoots (measured 0.21 m off in plan)
    assert np.linalg.norm(end["plan"][:2] - ref[:2]) < 0.3
    # the INS (IMU noise from the data, the accelerometer/wheel random walk as its velocity
    # random walk): NOT within the EKF's 0.14 m (measured 0.33 m), but inside its own 3
    # sigma (measured Mahalanobis^2 ~8 against 14.2, the chi-square 3-dof 99.73 % point);
    # the twists are taken (measured 538 of 555) and the wheel guard leaves no false ZUPT
    # (measured 20 of 20 taken)
    off = end["ins"] - ref
    assert np.linalg.norm(off) < 0.5
    assert off @ np.linalg.solve(end["ins_cov"], off) < 14.2
    acc, rej = end["ins_counts"]["velocity"][:2]
    assert rej / (acc + rej) < 0.05
    assert end["ins_counts"]["zupt"][1] == 0


def test_a_topic_that_matches_nothing_is_warned(shared, caplog):
    import logging

    from ns1002_plugins.instruments.rosbag import Options, RosBag

    bag = shared / "testdata" / "robot_localization" / "test2.bag"
    with caplog.at_level(logging.WARNING):
        recs = RosBag(Options(imu_topic="/imu/raw")).read_file(bag)
    assert "inertial" not in recs
    assert "no sensor_msgs/msg/Imu topic matches '/imu/raw' (the bag has /imu/data)" in \
        caplog.text
