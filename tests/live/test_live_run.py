"""The live run as the README shows it, end to end on pseudo-terminals: ``ns1002 emulate``
of a scenario with the IMU's cable pulled for 3 s mid-drive (``--silence imu=10+3``),
``ns1002 live`` with the original pipeline and a parcel GeoJSON, then
``ns1002 run`` on the recording. What a user must see: positions throughout, the dropout
shown as such with a growing sigma, one alert per real crossing, a processable recording.

Timing-tolerant: the emulator and the recorder are separate processes on a loaded machine,
so times are asserted to within seconds where the scenario allows it (the parcel edge is
crossed at about 2 m of 10 m, before the pull; the pull ends 1.5 s before the stop).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

SCENARIO = """
name = "LiveParcel"
description = "5 s standstill, 10 m east at 1 m/s, 2 s standstill"
seed = 3
route = [{go = 10.0, speed_mps = 1.0}, {stop = 2.0}]

[site]
crs = "EPSG:25832"
start_e_m = 559000.0
start_n_m = 6319500.0
start_heading_deg = 90.0

[motion]
static_s = 5.0
end_s = 1.0

[instruments.imu]
plugin = "imu400cc"

[instruments.compass]
plugin = "azimuth1000"

[instruments.gps]
plugin = "gps500"
"""

# the original pipeline (examples/original.toml) as it runs live: DR-IMU, DR-AK and the
# Kalman; the RTK reference (gps_reference) has no live form and is left out with a note;
# method 3 runs as method 1 live. Calibrated on the standstill, DR-AK without the deviation
# table of a separate calibration drive (as tests/live/test_live_end_to_end.py)
SPEC = """version = 1
[session]
name = "live-parcel"
[site]
crs = "EPSG:25832"
start_e_m = 559000.0
start_n_m = 6319500.0
start_u_m = 5.0
latitude_deg = 57.015
height_m = 45.0
{ports}
[calibration.imu_bias]
plugin = "imu_static"
inputs = ["imu.inertial"]
options = {{ min_duration_s = 2.0 }}
[sources.dr_imu]
plugin = "dr_imu"
inputs = ["imu.inertial", "compass.heading"]
calibration = ["imu_bias"]
options = {{ attitude_update = "first_order", decimate = 3, growth_model = "noise" }}
[sources.dr_ak]
plugin = "dr_ak"
inputs = ["compass.heading", "gps.grid"]
calibration = ["imu_bias"]
[sources.dr_ak.options]
heading_mode = "mean"
min_distance_m = 0.0
sigma_distance_m = 0.010
sigma_heading_rad = "1.6 deg"
[sources.rtk]
plugin = "gps_reference"
inputs = ["gps.grid"]
[filters.kalman]
plugin = "kalman"
inputs = ["dr_imu", "dr_ak"]
options = {{ method = 3, sigma_w_mps2 = [0.469, 0.596] }}
[live]
standstill_s = 4.0
boundaries = "parcel.geojson"
"""

PLUGINS = {"imu": 'plugin = "imu400cc"', "compass": 'plugin = "azimuth1000"',
           "gps": 'plugin = "gps500"'}
E0, N0 = 559000.0, 6319500.0
EDGE_E = E0 + 2.0  # the parcel's west edge: crossed ~2.5 s into the drive
CUT = (10.0, 3.0)  # emulator seconds: the IMU silent from 10 to 13 s (~4-7 m into the drive)
END_E = E0 + 10.0
RECORD_S = 21.0    # the scenario: 5 + ~11.5 + 2 + 1 s, and the start-up


def _bin(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("liverun")
    (folder / "scenario.toml").write_text(SCENARIO)
    ring = [[EDGE_E, N0 - 10], [E0 + 30, N0 - 10], [E0 + 30, N0 + 10], [EDGE_E, N0 + 10],
            [EDGE_E, N0 - 10]]
    (folder / "parcel.geojson").write_text(json.dumps({
        "type": "FeatureCollection", "crs": {"type": "name", "properties": {"name":
                                                                           "EPSG:25832"}},
        "features": [{"type": "Feature", "id": "12a", "properties": {"name": "Parcel 12a"},
                      "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    emu = subprocess.Popen([_bin("ns1002"), "emulate", str(folder / "scenario.toml"),
                            "--seed", "3", "--silence", f"imu={CUT[0]}+{CUT[1]}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ports, deadline = [], time.monotonic() + 60
        while time.monotonic() < deadline:
            line = emu.stdout.readline()
            if not line or line.startswith("# emulating"):
                break
            ports.append(line.rstrip())
        assert len(ports) == 6, (ports, emu.stderr.read() if emu.poll() is not None else "")
        spec = folder / "live.toml"
        spec.write_text(SPEC.format(ports="\n".join(
            p + ("\n" + PLUGINS[p[13:-1]] if p.startswith("[") else "")
            for p in ports)))
        proc = subprocess.run([_bin("ns1002"), "live", str(spec), "-o", str(folder / "rec.h5"),
                               "--duration", str(RECORD_S)],
                              capture_output=True, text=True, timeout=180)
    finally:
        emu.terminate()
        emu.wait(timeout=10)
        emu.stdout.close()
        emu.stderr.close()
    assert proc.returncode == 0, proc.stderr
    ran = subprocess.run([_bin("ns1002"), "run", str(spec), "-i", str(folder / "rec.h5"),
                          "-o", str(folder / "out")], capture_output=True, text=True,
                         timeout=300)
    with h5py.File(folder / "rec.h5") as f:
        pos = {k: f["live/positions"][k][()] for k in f["live/positions"]}
        alerts = {k: f["live/alerts"][k][()] for k in f["live/alerts"]}
    return proc, ran, pos, alerts


def test_positions_throughout(live_run):
    _, _, pos, _ = live_run
    t = pos["t_s"]
    assert np.all(np.diff(t) > 0)
    # from the standstill's end (4 s) to the end of the recording, never a second without,
    # but where the IMU stops: the INS runs 2 s behind it (InsLive.hold_s) and the coast
    # starts after 1 s of silence
    assert t[0] < 8.0 and t[-1] > RECORD_S - 5.0, (t[0], t[-1])
    step = np.diff(t)
    assert np.sum(step > 1.0) <= 1 and np.max(step) < 3.5, np.sort(step)[-3:]
    # the route's end: 10 m east of the start (DR-AK's GPS distances and compass: a few
    # decimetres; a metre allows for what the dropout leaves in DR-IMU)
    assert abs(pos["enu_m"][-1, 0] - END_E) < 1.0, pos["enu_m"][-1]


def test_the_imu_dropout_is_shown_with_a_growing_sigma(live_run):
    proc, _, pos, _ = live_run
    t, c = pos["t_s"], pos["coasting"].astype(bool)
    sig = np.sqrt(pos["cov_enu_m2"][:, 0, 0] + pos["cov_enu_m2"][:, 1, 1])
    k = np.flatnonzero(c)
    assert len(k) >= 5, "no coasting"
    # the coast lies in the cut (session and emulator clocks differ by the start-up: < 3 s)
    assert CUT[0] - 3.0 < t[k[0]] < CUT[0] + 3.0, t[k[0]]
    # the Kalman goes on with DR-AK's 1 Hz epochs (GPS distance, compass) and the coast is
    # rebased on each: between them the sigma grows (measured 0.07 -> 0.42 m in 0.8 s)
    grow = np.diff(sig[k])[np.diff(k) == 1]
    assert np.mean(grow > 0) >= 0.6, grow
    assert sig[k].max() > 4 * sig[k[0] - 1], (sig[k[0] - 1], sig[k].max())
    # logged when it starts (the status line, redrawn once a second, may miss a 2 s coast
    # under load)
    assert "no data from imu.inertial: kalman coasts on its last velocity" in proc.stderr
    assert "gaps" in proc.stdout  # the recorder's summary lists the IMU's gap
    assert "sources.rtk left out of the live view" in proc.stderr


def test_one_alert_per_real_crossing(live_run):
    proc, _, _, alerts = live_run
    kinds = [k.decode() for k in alerts["kind"]]
    assert kinds.count("enter") == 1 and "exit" not in kinds, kinds
    i = kinds.index("enter")
    assert abs(alerts["en_m"][i][0] - EDGE_E) < 0.5, alerts["en_m"][i]
    assert "enter Parcel 12a" in proc.stderr


def test_the_recording_is_processed_by_ns1002_run(live_run):
    _, ran, _, _ = live_run
    assert ran.returncode == 0, ran.stderr


def test_the_silence_option_is_checked():
    from ns1002_core.errors import UsageError
    from ns1002_core.live.cli import _silences

    servers = {"imu": object(), "gps": object()}
    assert _silences(["imu=9+3", "gps=0+0.5"], servers) == {"imu": (9.0, 12.0),
                                                            "gps": (0.0, 0.5)}
    for bad, message in (("imu=9", "expected NAME=START\\+LENGTH"),
                         ("compass=1+2", "no emulated instrument 'compass'; use one of imu, gps"),
                         ("imu=-1+2", "START must be >= 0 and LENGTH > 0"),
                         ("imu=1+0", "START must be >= 0 and LENGTH > 0")):
        with pytest.raises(UsageError, match=message):
            _silences([bad], servers)
