"""Recording through real pseudo-terminals from the drivers' emulators (no serial mocks)."""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from ns1002_core.errors import DeviceError, SessionError
from ns1002_core.interfaces import Emulator
from ns1002_core.live.emulation import PtyServer
from ns1002_core.live.record import Recorder
from ns1002_core.pipeline import decode_bytes
from ns1002_core.registry import default_registry
from ns1002_core.session import Session
from ns1002_core.spec import load_spec


def spec_for(tmp_path, ports: dict[str, tuple[str, str]], extra: str = "") -> object:
    text = "version = 1\n[session]\nname = \"rec\"\nlive = true\n"
    for name, (plugin, port) in ports.items():
        text += f"[instruments.{name}]\nplugin = \"{plugin}\"\nport = \"{port}\"\n"
    text += extra
    path = tmp_path / "rec.toml"
    path.write_text(text)
    return load_spec(path)


def emulator(plugin: str, **kw) -> Emulator:
    return default_registry().get("instruments", plugin)().emulator(**kw)


@pytest.fixture
def servers():
    started: list[PtyServer] = []

    def start(em, **kw) -> PtyServer:
        srv = PtyServer(em, **kw).start()
        started.append(srv)
        return srv

    yield start
    for srv in started:
        srv.close()


def test_three_instruments_recorded_concurrently(tmp_path, servers):
    imu = servers(emulator("imu400cc"))
    hdg = servers(emulator("azimuth1000"))
    gps = servers(emulator("gps500"))
    spec = spec_for(tmp_path, {"imu": ("imu400cc", imu.port), "compass": ("azimuth1000", hdg.port),
                               "gps": ("gps500", gps.port)})
    seen = []
    report = Recorder(spec, tmp_path / "s.h5", on_status=lambda st, now: seen.append(now)
                      ).record(duration_s=2.5)
    assert report.duration_s >= 2.5 and seen
    with Session.open(tmp_path / "s.h5") as s:
        assert set(s.raw_instruments()) == {"imu", "compass", "gps"}
        for name, entry in spec.instruments.items():
            data, t, end, attrs = s.raw(name)
            assert attrs["plugin"] == entry.plugin and attrs["port"] == entry.port
            assert np.all(np.diff(t) >= 0) and end[-1] == len(data)
            streams, counters, _ = decode_bytes(entry.create(), data, t, end,
                                                baudrate=entry.serial.baudrate)
            assert counters["bad_checksums"] == 0, name
            n = sum(len(r["t_s"]) for r in streams.values())
            # IMU ~134 Hz, compass 10 Hz, GPS 1 Hz for about 2.5 s
            low = {"imu": 250, "compass": 18, "gps": 2}[name]
            assert n >= low, (name, n)
    st = report.status["imu"]
    assert st.records >= 250 and st.rate_records > 50 and not st.gaps


def test_device_that_never_answers_its_start_command(tmp_path, servers):
    class Mute(Emulator):
        def handle(self, data):
            return b""

        def poll(self, t_s):
            return b""

    srv = servers(Mute())
    spec = spec_for(tmp_path, {"imu": ("imu400cc", srv.port)})
    with pytest.raises(DeviceError) as err:
        Recorder(spec, tmp_path / "s.h5").record(duration_s=1)
    msg = str(err.value)
    assert srv.port in msg and "did not answer" in msg and "check power, cable and baud" in msg
    assert not (tmp_path / "s.h5").exists()  # nothing recorded, nothing half-written


def test_an_existing_session_is_refused_before_any_device_is_started(tmp_path, servers):
    """The session exists (a recording from before): refused with the way out, before a
    port is opened (the emulator sees no start command), and nothing of the recorder is
    left held (gc not frozen); the old session's bytes are untouched."""
    class Counting(Emulator):
        commands = 0

        def handle(self, data):
            Counting.commands += 1
            return b""

        def poll(self, t_s):
            return b""

    srv = servers(Counting())
    spec = spec_for(tmp_path, {"imu": ("imu400cc", srv.port)})
    old = tmp_path / "s.h5"
    old.write_bytes(b"an earlier recording")
    with pytest.raises(SessionError, match="exists already; choose another name or pass "
                       r"overwrite \(CLI: --force\)"):
        Recorder(spec, old).record(duration_s=1)
    assert Counting.commands == 0 and gc.get_freeze_count() == 0
    assert old.read_bytes() == b"an earlier recording"


def test_silent_device_is_a_gap_and_reconnects(tmp_path, servers):
    hdg = servers(emulator("azimuth1000"))
    gps = servers(emulator("gps500"))
    spec = spec_for(tmp_path, {"compass": ("azimuth1000", hdg.port), "gps": ("gps500", gps.port)})
    rec = Recorder(spec, tmp_path / "s.h5", silence_s=0.6, reconnect_s=0.2)

    def cut_cable():
        time.sleep(1.0)
        hdg.silent.set()
        time.sleep(1.5)
        hdg.silent.clear()

    import threading

    threading.Thread(target=cut_cable, daemon=True).start()
    report = rec.record(duration_s=5.5)
    st = report.status["compass"]
    assert len(st.gaps) == 1 and st.reconnects == 1
    a, b = st.gaps[0]
    # silent from 1.0 s to 2.5 s; detected after 0.6 s, reopened within 0.2 s (+ load)
    assert 0.8 < a < 1.6 and 2.4 < b < 4.5, st.gaps
    assert not report.status["gps"].gaps  # the others went on
    with h5py.File(tmp_path / "s.h5") as f:
        assert f["events/gaps/instrument"][()].tolist() == [b"compass"]
        t = f["raw/compass/chunk_t_s"][()]
        assert t.max() > 3.5  # data after the gap were recorded
        assert np.max(np.diff(t)) > 1.0


def test_wrong_baud_rate_reports_checksum_failures_with_a_hint(tmp_path, servers):
    hdg = servers(emulator("azimuth1000"), baudrate=4800)
    spec = spec_for(tmp_path, {"compass": ("azimuth1000", hdg.port)})
    path = spec.path
    path.write_text(path.read_text().replace('port = ', 'serial = { baudrate = 9600 }\nport = '))
    spec = load_spec(path)
    assert spec.instruments["compass"].serial.baudrate == 9600
    report = Recorder(spec, tmp_path / "s.h5").record(duration_s=3.0)
    st = report.status["compass"]
    assert st.records == 0
    assert "check the baud rate (set 9600)" in st.hint
    with h5py.File(tmp_path / "s.h5") as f:
        assert "check the baud rate" in f["events"].attrs["hint_compass"]


def test_kill_9_mid_recording_keeps_everything_up_to_the_last_flush(tmp_path, servers):
    hdg = servers(emulator("azimuth1000"))
    spec = spec_for(tmp_path, {"compass": ("azimuth1000", hdg.port)})
    code = textwrap.dedent(f"""
        from ns1002_core.live.record import Recorder
        from ns1002_core.spec import load_spec
        Recorder(load_spec({str(spec.path)!r}), {str(tmp_path / 's.h5')!r},
                 flush_s=0.5).record(duration_s=60)
        """)
    proc = subprocess.Popen([sys.executable, "-c", code])
    time.sleep(4.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with Session.open(tmp_path / "s.h5") as s:  # read-only: SWMR view of the flushed data
        data, t, end, _ = s.raw("compass")
    assert len(t) > 0 and end[-1] == len(data)
    # recorded for ~3 s after start-up, flushed every 0.5 s: at least 1.5 s of 10 Hz
    streams, counters, _ = decode_bytes(spec.instruments["compass"].create(), data, t, end)
    assert len(streams["heading"]["t_s"]) >= 15
    assert counters["bad_checksums"] == 0
    with Session.open(tmp_path / "s.h5", "a") as s:  # recovered for processing
        assert s.raw("compass")[0] == data


def test_gains_the_unit_reports_at_open_are_stored_with_the_raw_data(tmp_path, servers):
    import json

    gx1 = servers(emulator("gx1", eeprom={130: 9100, 230: 7300, 232: 2100}))
    spec = spec_for(tmp_path, {"ahrs": ("gx1", gx1.port)})
    Recorder(spec, tmp_path / "s.h5").record(duration_s=1.0)
    with Session.open(tmp_path / "s.h5") as s:
        opts = json.loads(s.raw("ahrs")[3]["options"])
    assert (opts["gyro_gain"], opts["accel_gain"], opts["mag_gain"]) == (9100, 7300, 2100)


def test_a_polled_instrument_is_polled_while_recording(tmp_path, servers):
    inc = servers(emulator("inclinometer"))
    spec = spec_for(tmp_path, {"tilt": ("inclinometer", inc.port)})
    report = Recorder(spec, tmp_path / "s.h5").record(duration_s=2.2)
    # one reading at open, then one every 0.5 s (the driver's poll interval)
    assert 4 <= report.status["tilt"].records <= 7


def test_imu_times_after_a_3s_cable_pull_match_the_emulator(tmp_path, servers):
    import math
    import threading

    n = int(9.0 * 134)
    t_send = np.arange(n) / 134.0
    gyro = np.zeros((n, 3))
    # the packet's index in its x rate word, so each decoded packet names its send time
    gyro[:, 0] = np.arange(n) * math.radians(100 * 1.5 / 32768)
    em = emulator("imu400cc", records={"inertial": {"t_s": t_send, "gyro_radps": gyro}})
    imu = servers(em, baudrate=38400)
    spec = spec_for(tmp_path, {"imu": ("imu400cc", imu.port)})
    rec = Recorder(spec, tmp_path / "s.h5", silence_s=0.5, reconnect_s=0.2)

    def pull_cable():
        time.sleep(2.0)
        imu.silent.set()
        time.sleep(3.0)
        imu.silent.clear()

    threading.Thread(target=pull_cable, daemon=True).start()
    report = rec.record(duration_s=8.0)
    (a, b), = report.status["imu"].gaps  # reported, whether or not the port was reopened
    assert 1.8 < a < 2.6 and 4.8 < b < 6.5, (a, b)
    with Session.open(tmp_path / "s.h5") as s:
        data, t, end, _ = s.raw("imu")
        reconnects = s.reconnects()["imu"]
        assert b"dropout" in b"".join(s.h5["events/log/message"][()]) or \
            b"gap begins" in b"".join(s.h5["events/log/message"][()])
    streams, _, clocks = decode_bytes(spec.instruments["imu"].create(), data, t, end,
                                      baudrate=38400, reconnects_s=reconnects)
    recs = streams["inertial"]
    k = recs["gyro_counts"][:, 0].astype(int)
    # emulator seconds -> session seconds: the two clocks started at different instants
    sent = t_send[k] + (imu.t0 - rec.t0_monotonic)
    after = recs["t_s"] > reconnects[0]
    assert after.sum() > 134  # more than a second of packets after the gap
    # within 10 ms of the send times (the brief); the envelope is the pty's least latency
    # plus the 2 ms poll period of the emulator
    err = recs["t_s"] - sent
    assert np.max(np.abs(err[after])) < 0.010, np.max(np.abs(err[after]))
    assert np.max(np.abs(err[~after])) < 0.010
    fit = clocks["inertial"]
    assert fit.gaps >= 1
    length = max(d for _, d in fit.gap_list)
    # 3 s silent, plus the 0.5 s silence detection and the reopen (start sequence) under load
    assert 2.9 < length < 6.0, fit.gap_list


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_stops_like_sigterm_with_the_summary_and_rc_0(tmp_path, servers, sig):
    hdg = servers(emulator("azimuth1000"))
    spec = spec_for(tmp_path, {"compass": ("azimuth1000", hdg.port)})
    proc = subprocess.Popen([sys.executable, "-m", "ns1002_core.cli", "record", str(spec.path),
                             "-o", str(tmp_path / "s.h5")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not (tmp_path / "s.h5").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "compass (" in out and "records" in out and "recorded" in out, out


def test_the_low_latency_request_writes_a_zero_wakeup_latency_and_holds_it(tmp_path, caplog):
    """PM QoS: the request is an int32 in microseconds, kept while the file is open."""
    from ns1002_core.live.record import hold_wakeup_latency

    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"\xff" * 4)
    fd = hold_wakeup_latency(str(dev))
    assert fd is not None
    os.close(fd)
    assert int.from_bytes(dev.read_bytes(), sys.byteorder, signed=True) == 0
    assert hold_wakeup_latency(str(tmp_path / "missing")) is None
    assert "recording without the low-latency request" in caplog.text
