"""Do a ROS bag's sensors agree with each other? The checks behind docs/realdata.md's INS
figures on robot_localization's test1.bag and test2.bag.

Run: ``python benchmarks/rosbag_consistency.py BAG [--mount YAW PITCH ROLL]`` with the IMU's
static transform base_link -> imu frame in radians as the launch file gives it
(test1: ``--mount -1.570796327 0 1.570796327``). Reads the bag with rosbags (header
stamps), the IMU's ``/imu/data`` and the one ``*/odom`` topic (and ``/fix`` where there is
one); it never runs a filter. Prints:

- the IMU samples' scatter (RMS of successive differences / sqrt 2: white noise plus
  vibration) against the messages' stated sigma;
- the yaw turned by the AHRS (orientation through the mounting), by the gyro (its rates
  through the AHRS's tilt, integrated) and by the wheels (the odometry's pose yaw), and the
  AHRS-minus-gyro yaw fitted by c + d t + a cos(psi) + b sin(psi) (psi the gyro's yaw): a
  one-cycle term is a magnetic deviation (hard iron; Gebre-Egziabher et al., J. Guid.
  Control Dyn. 29(6), 2006), d the gyro's residual drift;
- with a GPS topic: the 2-D wheel dead reckoning through each yaw against the fixes after
  the best rotation + shift (Kabsch), and the best scale: which yaw has the real shape;
- the wheels' twist against rolling means of the accelerometers' velocity over W s (ROS
  diff_drive_controller averages its twist over velocity_rolling_window_size samples): the
  best W is the twist's own averaging, and its readings W apart are the independent ones;
- with that W, the accelerometers' and the wheels' velocity changes over T (both rotated
  into the level frame by the AHRS; gravity 9.80665 removed), horizontal RMS per axis and
  divided by sqrt(T): flat in T is a random walk, the velocity random walk an INS must
  carry.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation


def _stamp(m) -> float:
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def _read(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with AnyReader([path]) as r:
        for c, _, raw in r.messages():
            out.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))
    return out


def _xyz(vs) -> np.ndarray:
    return np.array([(v.x, v.y, v.z) for v in vs])


def _quat(qs) -> np.ndarray:
    return np.array([(q.x, q.y, q.z, q.w) for q in qs])


def _shape(t_s, en_m, ft_s, fen_m, scale: bool = False) -> tuple[float, float]:
    """(RMS m of the fixes about the path after the best rotation + shift, best scale)."""
    m = (ft_s >= t_s[0]) & (ft_s <= t_s[-1])
    q = np.c_[np.interp(ft_s[m], t_s, en_m[:, 0]), np.interp(ft_s[m], t_s, en_m[:, 1])]
    a, b = q - q.mean(axis=0), fen_m[m] - fen_m[m].mean(axis=0)
    u, s, vt = np.linalg.svd(a.T @ b)
    r = (u @ vt).T
    k = s.sum() / np.sum(a * a) if scale else 1.0
    return float(np.sqrt(np.mean(np.sum((b - k * a @ r.T) ** 2, axis=1)))), float(k)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path)
    ap.add_argument("--mount", type=float, nargs=3, default=(0.0, 0.0, 0.0),
                    metavar=("YAW", "PITCH", "ROLL"))
    o = ap.parse_args()
    d = _read(o.bag)
    imu = d["/imu/data"]
    odom = d[next(k for k in d if k.endswith("/odom"))]
    t = np.array([_stamp(m) for m in imu])
    t0, t = t[0], t - t[0]
    gyro = _xyz(m.angular_velocity for m in imu)
    acc = _xyz(m.linear_acceleration for m in imu)
    c_wi = Rotation.from_quat(_quat(m.orientation for m in imu))
    c_bi = Rotation.from_euler("ZYX", o.mount)  # tf: yaw, pitch, roll of imu in base_link
    c_wb = c_wi * c_bi.inv()
    rate = 1 / np.median(np.diff(t))
    print(f"{o.bag.name}: {len(imu)} IMU samples at {rate:.0f} Hz, {t[-1]:.0f} s")
    for name, x, cov in (("gyro rad/s", gyro, imu[0].angular_velocity_covariance[0]),
                         ("accel m/s^2", acc, imu[0].linear_acceleration_covariance[0])):
        scatter = np.diff(x, axis=0).std(axis=0) / np.sqrt(2)
        print(f"  {name}: samples scatter {np.round(scatter, 3)}, stated {np.sqrt(cov):.3f}")

    yaw_ahrs = np.unwrap(c_wb.as_euler("ZYX")[:, 0])
    w_level = c_wb.apply(c_bi.apply(gyro))  # the body rates in the level frame
    yaw_gyro = yaw_ahrs[0] + np.concatenate([[0], np.cumsum(w_level[:-1, 2] * np.diff(t))])
    to = np.array([_stamp(m) for m in odom]) - t0
    yaw_wheel = np.unwrap(Rotation.from_quat(_quat(m.pose.pose.orientation for m in odom))
                          .as_euler("ZYX")[:, 0])
    turned = np.degrees([yaw_ahrs[-1] - yaw_ahrs[0], yaw_gyro[-1] - yaw_gyro[0],
                         yaw_wheel[-1] - yaw_wheel[0]])
    print(f"  yaw turned (deg): AHRS {turned[0]:.1f}, gyro {turned[1]:.1f}, "
          f"wheels {turned[2]:.1f}")
    diff = yaw_ahrs - yaw_gyro
    basis = np.c_[np.ones_like(t), t, np.cos(yaw_gyro), np.sin(yaw_gyro)]
    coef = np.linalg.lstsq(basis, diff, rcond=None)[0]
    amp, drift = np.degrees(np.hypot(*coef[2:])), np.degrees(coef[1]) * 100
    print(f"  AHRS - gyro yaw: RMS {np.degrees(diff.std()):.1f} deg about its mean; fit: "
          f"one-cycle amplitude {amp:.1f} deg, gyro drift {drift:.2f} deg/100 s, residual "
          f"{np.degrees((diff - basis @ coef).std()):.1f} deg")

    v_body = _xyz(m.twist.twist.linear for m in odom)
    if "/fix" in d:
        fix = d["/fix"]
        ft = np.array([_stamp(m) for m in fix]) - t0
        lat, lon = np.radians([[m.latitude, m.longitude] for m in fix]).T
        fen = np.c_[(lon - lon[0]) * 6378137.0 * np.cos(lat[0]), (lat - lat[0]) * 6378137.0]
        dt = np.diff(to, prepend=to[0])
        for name, yaw in (("AHRS", np.interp(to, t, yaw_ahrs)),
                          ("gyro", np.interp(to, t, yaw_gyro))):
            en = np.cumsum(v_body[:, :1] * dt[:, None] * np.c_[np.cos(yaw), np.sin(yaw)],
                           axis=0)
            rms, _ = _shape(to, en, ft, fen)
            rms_s, k = _shape(to, en, ft, fen, scale=True)
            print(f"  wheels through the {name} yaw against the GPS: {rms:.2f} m RMS "
                  f"(best scale {k:.3f}: {rms_s:.2f} m)")

    f_level = c_wi.apply(acc) - [0.0, 0.0, 9.80665]
    dt_imu = np.diff(t, append=t[-1] + 1 / rate)[:, None]
    v_acc = np.cumsum(f_level * dt_imu, axis=0)  # the accelerometers' velocity (+ a constant)
    s_acc = np.cumsum(v_acc * dt_imu, axis=0)    # its integral, for rolling means

    def v_acc_mean(window_s: float) -> np.ndarray:
        """The accelerometers' velocity at the twists' stamps, as a rolling mean over the
        last window_s (0: the value itself)."""
        def at(x, tt):
            return np.c_[[np.interp(tt, t, x[:, j]) for j in range(3)]].T

        if window_s == 0:
            return at(v_acc, to)
        return (at(s_acc, to) - at(s_acc, to - window_s)) / window_s

    v_wheel = c_wb[np.clip(np.searchsorted(t, to), 0, len(t) - 1)].apply(v_body)
    rate_o = 1 / np.median(np.diff(to))

    def mismatch(window: float, mean_s: float) -> float:
        n = round(window * rate_o)
        va = v_acc_mean(mean_s)
        dd = (v_wheel[n:] - v_wheel[:-n]) - (va[n:] - va[:-n])
        return float(np.sqrt(np.mean(dd[:, :2] ** 2)))

    fits = {w: mismatch(1.0, w) for w in (0.0, 0.2, 0.5, 1.0, 1.5)}
    best = min(fits, key=fits.get)
    print("  the wheels as a rolling mean of the accelerometers' velocity over W s, 1-s "
          "mismatch: " + ", ".join(f"W {w}: {m:.3f}" for w, m in fits.items())
          + f" m/s (best W {best})")
    for window in (0.5, 1.0, 2.0, 4.0):
        h = mismatch(window, best)
        print(f"  accel vs wheel velocity change over {window:.1f} s (W {best}): {h:.3f} m/s "
              f"RMS, /sqrt(T) {h / np.sqrt(window):.3f} m/s/sqrt(s)")


if __name__ == "__main__":
    main()
