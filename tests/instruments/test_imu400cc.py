"""Crossbow IMU400CC driver: contract, test vector, signs, timer, corruption, pty emulator."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ns1002_core.live.emulation import serve_pty
from ns1002_core.live.serialio import open_port, run_commands
from ns1002_core.testing import check_instrument, check_silent_device, decode_all
from ns1002_plugins.instruments.imu400cc import IMU400CC, Options

VECTOR = bytes.fromhex("ff 0064 ff38 012c 4000 c000 2aab 0800 fde8 8a")  # research 1.5

CONFIGS = [Options(), Options(mode="voltage"), Options(family="vg400", mode="angle"),
           Options(family="ahrs400"), Options(family="ahrs400", mode="angle"),
           Options(family="ahrs400", mode="voltage")]


@pytest.mark.parametrize("opts", CONFIGS, ids=lambda o: f"{o.family}-{o.mode}")
def test_contract(opts):
    for seed in range(2):
        check_instrument(IMU400CC, opts, seed=seed)


def test_angle_mode_needs_an_angle_family():
    with pytest.raises(ValueError, match="angle mode needs family"):
        Options(mode="angle")


def test_spec_test_vector():
    recs, dec = decode_all(IMU400CC(), VECTOR)
    r = recs["inertial"]
    # rate = counts * RR * 1.5 / 2^15 deg/s, RR = 100 (research 1.5)
    np.testing.assert_allclose(np.degrees(r["gyro_radps"][0]),
                               np.array([100, -200, 300]) * 150 / 32768, rtol=1e-12)
    # reported accel = counts * GR * 1.5 / 2^15 g = (1.5, -1.5, 1.00003) g; specific force is
    # its negative (spec 2.1), g = 9.80
    np.testing.assert_allclose(r["accel_mps2"][0],
                               -np.array([1.5, -1.5, 10923 * 3 / 32768]) * 9.80, rtol=1e-12)
    assert r["temp_C"][0] == pytest.approx((2048 * 5 / 4096 - 1.375) * 44.44)  # 49.995 C
    assert r["timer_ticks"][0] == 65000 and r["byte_end"][0] == 18
    assert dec.counters.bad_checksums == 0 and dec.counters.records == 1
    assert IMU400CC().encode("inertial", {k: v for k, v in r.items()
                                          if k != "byte_end"}).data == VECTOR


def test_level_unit_at_rest_reports_plus_one_g_on_z():
    """Spec 2.1: the unit shows +1 g on Z (down) at rest; the stream shows (0, 0, -g)."""
    inst = IMU400CC()
    enc = inst.encode("inertial", {"accel_mps2": np.array([[0.0, 0.0, -9.80]]),
                                   "timer_ticks": np.array([100], dtype=np.uint16)})
    counts = np.frombuffer(enc.data[7:13], ">i2")
    assert counts.tolist() == [0, 0, round(32768 / 3)]  # +1 g at GR = 2: 2^15 / 3 counts
    recs, _ = decode_all(inst, enc.data)
    np.testing.assert_allclose(recs["inertial"]["accel_mps2"][0], [0, 0, -9.80],
                               atol=inst.accel_scale / 2)  # within half a count (0.45 mm/s^2)
    flipped = IMU400CC(Options(negative_specific_force=False))
    recs, _ = decode_all(flipped, enc.data)
    assert recs["inertial"]["accel_mps2"][0, 2] > 9.79


def _packets(counts: np.ndarray, ticks: np.ndarray) -> bytes:
    """Independent encoder after research 1.5: struct '>6hHH' after 0xFF, sum mod 256."""
    import struct

    out = bytearray()
    for c, t in zip(counts.tolist(), ticks.tolist(), strict=True):
        body = struct.pack(">6hHH", *c[:6], c[6], t)
        out += b"\xff" + body + bytes([sum(body) % 256])
    return bytes(out)


counts_st = st.integers(1, 60).flatmap(lambda n: st.tuples(
    st.lists(st.tuples(*[st.integers(-32768, 32767)] * 6, st.integers(0, 4095)),
             min_size=n, max_size=n),
    st.lists(st.integers(0, 65535), min_size=n, max_size=n)))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(data=counts_st, cuts=st.lists(st.integers(1, 50), max_size=40))
def test_round_trip_any_chunking(data, cuts):
    counts, ticks = np.array(data[0]), np.array(data[1])
    raw = _packets(counts, ticks)
    inst = IMU400CC()
    recs, dec = decode_all(inst, raw, cuts)
    r = recs["inertial"]
    n = len(ticks)
    assert len(r["byte_end"]) == n and dec.counters.bytes_skipped == 0
    assert np.array_equal(r["byte_end"], 18 * np.arange(1, n + 1))
    assert np.array_equal(r["gyro_counts"], counts[:, :3])
    assert np.array_equal(r["accel_counts"], counts[:, 3:6])
    assert np.array_equal(r["timer_ticks"], ticks)
    np.testing.assert_allclose(r["gyro_radps"], counts[:, :3] * math.radians(150 / 32768),
                               rtol=1e-12)
    np.testing.assert_allclose(r["accel_mps2"], -counts[:, 3:6] * 3 / 32768 * 9.80, rtol=1e-12)
    again = inst.encode("inertial", {k: v for k, v in r.items() if k != "byte_end"})
    assert again.data == raw


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), cuts=st.lists(st.integers(1, 400), max_size=30))
def test_one_percent_corruption(seed, cuts):
    """1 % of the bytes damaged: every intact packet found, no damaged one accepted.

    The device's checksum is one byte: two damaged bytes in one packet cancel once in 256, a
    limit of the protocol, not of the decoder; so damaged bytes are kept at least a packet
    apart (each packet has at most one), which the checksum always detects."""
    rng = np.random.default_rng(seed)
    inst = IMU400CC()
    n = 300
    enc = inst.encode("inertial", inst.example(rng, n)["inertial"])
    data = bytearray(enc.data)
    pos = np.sort(rng.choice(len(data), len(data) // 100, replace=False))
    pos = pos[np.concatenate([[True], np.diff(pos) > 18])]
    for p in pos:
        data[p] ^= int(rng.integers(1, 256))
    recs, dec = decode_all(inst, bytes(data), cuts)
    got = recs.get("inertial", {"byte_end": np.zeros(0, np.int64)})["byte_end"]
    hit = np.zeros(n, dtype=bool)
    hit[np.searchsorted(enc.ends, pos, side="right")] = True  # packets with a damaged byte
    assert set(got.tolist()) <= set(enc.ends.tolist()), "accepted an off-grid window"
    assert set(got.tolist()) == set(enc.ends[~hit].tolist()), (
        f"intact lost or damaged accepted; counters {dec.counters}")
    assert dec.counters.bad_checksums >= 1 and dec.counters.bytes_skipped == 18 * hit.sum()


def test_garbage_and_resync_counters():
    inst = IMU400CC()
    enc = inst.encode("inertial", inst.example(np.random.default_rng(3), 20)["inertial"])
    junk = b"\x01\x02\xff\x03"
    data = junk + enc.data[:18 * 10] + junk + enc.data[18 * 10:]
    recs, dec = decode_all(inst, data, [7] * 200)
    assert len(recs["inertial"]["byte_end"]) == 20
    assert dec.counters.bytes_skipped == 8 and dec.counters.resyncs == 2
    assert dec.counters.bad_checksums == 2  # the 0xFF inside each junk run


def test_timer_wrap_and_dropped_packets():
    """The timer counts down 0.79 us per tick, wrapping every 65536 ticks (51.8 ms)."""
    inst = IMU400CC()
    step = round(1 / (134 * 0.79e-6))  # 9447 ticks between packets at 134 Hz
    k = np.arange(30)
    ticks = (500 - step * k) % 65536        # wraps at once, then every ~7 packets
    keep = np.ones(30, dtype=bool)
    keep[[10, 20, 21, 22]] = False          # drop 1, then 3 consecutive packets
    enc = inst.encode("inertial", {"timer_ticks": ticks[keep].astype(np.uint16)})
    recs, dec = decode_all(inst, enc.data, [5] * 200)
    r = recs["inertial"]
    np.testing.assert_allclose(r["t_dev_s"], step * k[keep] * 0.79e-6, rtol=0, atol=1e-12)
    assert dec.counters.gaps == 4
    assert np.all(np.diff(r["t_dev_s"]) > 0)


def test_example_covers_the_timer_at_the_nominal_rate():
    inst = IMU400CC()
    recs, dec = decode_all(inst, inst.encode("inertial", inst.example(
        np.random.default_rng(0), 200)["inertial"]).data)
    dt = np.diff(recs["inertial"]["t_dev_s"])
    np.testing.assert_allclose(dt, 1 / 134, rtol=0.01)  # +-20 ticks of jitter: < 0.3 %
    assert dec.counters.gaps == 0


def test_emulator_commands():
    inst = IMU400CC()
    emu = inst.emulator()
    assert emu.handle(b"R") == b"H" and emu.handle(b"c") == b"C" and emu.handle(b"r") == b"R"
    assert emu.handle(b"P") == b""
    assert emu.poll(1.0) == b""  # nothing before C
    v = emu.handle(b"v")
    assert v[0] == 0xFF and v[-1] == sum(v[1:-1]) % 256 and b"IMU400" in v
    s = emu.handle(b"S")
    assert len(s) == 6 and int.from_bytes(s[1:5], "big") == 1002 and s[5] == sum(s[1:5]) % 256
    emu.handle(b"c")
    one = emu.handle(b"G")
    assert len(one) == 18
    emu.handle(b"C")
    out = emu.poll(2.0)
    # records k / 134 s: 0..134 passed over before C, 135 sent by G, 136..268 due by t = 2 s
    assert len(out) == 18 * (268 - 136 + 1)
    assert emu.handle(b"G") and emu.poll(3.0) == b""  # G stops streaming


def _pty_records(n=2000, rate=134.0):
    inst = IMU400CC()
    recs = inst.example(np.random.default_rng(7), n)["inertial"]
    del recs["timer_ticks"]  # the emulator derives the timer from t_s
    return inst, {"inertial": {**recs, "t_s": np.arange(n) / rate}}


def test_emulator_through_a_pty():
    serial = pytest.importorskip("serial")
    del serial
    inst, records = _pty_records()
    with serve_pty(inst.emulator(records=records)) as port:
        ser = open_port(port, inst.serial, timeout_s=0.05)
        try:
            replies = run_commands(ser, inst.commands("open"), instrument=inst.name)
            assert replies == [b"H", b"C"]
            run_commands(ser, inst.commands("start"), instrument=inst.name)
            got = b""
            t_end = time.monotonic() + 0.6
            while time.monotonic() < t_end:
                got += ser.read(4096)
            run_commands(ser, inst.commands("stop"), instrument=inst.name)
        finally:
            ser.close()
    recs, dec = decode_all(inst, got)
    r = recs["inertial"]
    # 0.6 s at 134 Hz is 80 packets; the pty and thread scheduling (a loaded machine) may
    # trim the ends
    assert 20 <= len(r["byte_end"]) <= 90, dec.counters
    assert dec.counters.bad_checksums == 0 and dec.counters.gaps == 0
    np.testing.assert_allclose(np.diff(r["t_dev_s"]), 1 / 134, rtol=1e-3)
    np.testing.assert_allclose(r["accel_mps2"][:, 2].mean(), -9.80, atol=0.1)


def test_silent_device_raises_device_error_naming_port_and_reply():
    pytest.importorskip("serial")
    message = check_silent_device(IMU400CC())
    assert "did not answer" in message and "b'H'" in message


def _clean(n=12, seed=5):
    inst = IMU400CC()
    return inst, inst.encode("inertial", inst.example(np.random.default_rng(seed), n)["inertial"])


def test_truncated_last_packet_is_counted_not_lost():
    inst, enc = _clean()
    recs, dec = decode_all(inst, enc.data[:-5], [11] * 30)
    assert len(recs["inertial"]["byte_end"]) == 11
    assert dec.counters.bytes_skipped == 13 and dec.counters.bad_checksums == 0


def test_checksum_off_by_one_is_rejected():
    inst, enc = _clean()
    data = bytearray(enc.data)
    data[18 * 5 + 17] = (data[18 * 5 + 17] + 1) % 256  # packet 5's checksum byte
    recs, dec = decode_all(inst, bytes(data))
    assert 18 * 6 not in recs["inertial"]["byte_end"]
    assert len(recs["inertial"]["byte_end"]) == 11 and dec.counters.bad_checksums >= 1


def test_header_bytes_inside_payloads():
    """Words of -1 are 0xFFFF: every payload byte is a header candidate."""
    inst = IMU400CC()
    n = 40
    cols = {"gyro_radps": np.full((n, 3), -inst.gyro_scale), "accel_mps2": np.zeros((n, 3)),
            "accel_counts": np.full((n, 3), -1, dtype=np.int16),
            "timer_ticks": (65535 - 9447 * np.arange(n)) % 65536}
    cols["accel_mps2"][:] = -1 * inst.force_sign * inst.accel_scale
    enc = inst.encode("inertial", cols)
    assert enc.data.count(b"\xff") > 6 * n
    for cuts in (None, [1] * len(enc.data), [17] * 100):
        recs, dec = decode_all(inst, enc.data, cuts)
        assert np.array_equal(recs["inertial"]["byte_end"], enc.ends), dec.counters
        assert np.all(recs["inertial"]["gyro_counts"] == -1)
        assert dec.counters.bytes_skipped == 0


def test_timer_jump_counts_gaps_and_keeps_time_monotonic():
    inst = IMU400CC()
    ticks = np.array([60000, 50553, 20000, 10553, 1106], dtype=np.int64)  # 30553-tick jump
    enc = inst.encode("inertial", {"timer_ticks": ticks})
    r, dec = decode_all(inst, enc.data)
    assert dec.counters.gaps == 2  # 30553 ticks = 3.2 periods: 2 packets missing
    assert np.all(np.diff(r["inertial"]["t_dev_s"]) > 0)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(data=st.binary(max_size=3000), cuts=st.lists(st.integers(1, 64), max_size=60))
def test_random_bytes_never_raise_and_every_record_checks(data, cuts):
    recs, dec = decode_all(IMU400CC(), data, cuts)
    be = recs.get("inertial", {"byte_end": np.zeros(0, np.int64)})["byte_end"]
    for end in be.tolist():
        pkt = data[end - 18:end]
        assert pkt[0] == 0xFF and sum(pkt[1:17]) % 256 == pkt[17]
    assert dec.counters.bytes_skipped + 18 * len(be) == len(data)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(n=st.integers(0, 12), extra=st.integers(0, 40), final=st.booleans(),
       linked=st.booleans(), seed=st.integers(0, 1000))
def test_clean_run_fast_path_equals_the_general_search(n, extra, final, linked, seed):
    from ns1002_plugins.instruments import _binframe
    from ns1002_plugins.instruments.imu400cc import _check_rows8, _check_sum8

    inst = IMU400CC()
    rng = np.random.default_rng(seed)
    data = inst.encode("inertial", inst.example(rng, n)["inertial"]).data if n else b""
    arr = np.frombuffer(data + bytes(rng.integers(0, 256, extra, dtype=np.uint8)), np.uint8)
    kw = dict(final=final, linked_at_zero=linked)
    fast = _binframe.frame(arr, {0xFF: 18}, _check_sum8, check_rows=_check_rows8, **kw)
    slow = _binframe.frame(arr, {0xFF: 18}, _check_sum8, **kw)
    for f in ("consumed", "skipped", "stretches", "bad", "ends_in_skip"):
        assert getattr(fast, f) == getattr(slow, f), f
    assert np.array_equal(fast.starts, slow.starts) and np.array_equal(fast.lengths, slow.lengths)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(spans=st.lists(st.tuples(st.integers(0, 300), st.integers(1, 40)), max_size=60))
def test_greedy_matches_the_textbook_loop(spans):
    from ns1002_plugins.instruments._binframe import greedy

    spans = sorted(set(spans))
    starts = np.array([a for a, _ in spans], dtype=np.int64)
    ends = np.array([a + w for a, w in spans], dtype=np.int64)
    want, free_from = [], -1
    for a, w in spans:  # earliest start first, skip what overlaps the last pick
        want.append(a >= free_from)
        if a >= free_from:
            free_from = a + w
    assert greedy(starts, ends).tolist() == want


# --- hand-derived words (mutation testing found these untested; docs/testing.md) ----------

def test_angle_words_are_180_deg_over_2_to_the_15():
    # research 1.5: angle = counts * 180 deg / 2^15; AHRS400 angle mode sends roll, pitch,
    # yaw first. 30 deg = 5461.33 counts, -45 deg = -8192, 179.9 deg = 32749.8 (rounded).
    inst = IMU400CC(Options(family="ahrs400", mode="angle"))
    enc = inst.encode("attitude", {"roll_rad": np.radians([30.0]),
                                   "pitch_rad": np.radians([-45.0]),
                                   "yaw_rad": np.radians([179.9]),
                                   "timer_ticks": np.array([7], dtype=np.uint16)})
    assert np.frombuffer(enc.data[1:7], ">i2").tolist() == [5461, -8192, 32750]
    recs, _ = decode_all(inst, enc.data)
    att = recs["attitude"]
    np.testing.assert_allclose([att["roll_rad"][0], att["pitch_rad"][0], att["yaw_rad"][0]],
                               np.array([5461, -8192, 32750]) * math.pi / 32768, rtol=1e-15)


def test_timer_from_times_counts_down_from_65535():
    # encode's contract: without timer_ticks the timer counts down from 65535 at t = 0, one
    # tick per 0.79 us, wrapping every 65536 ticks
    inst = IMU400CC()
    tick = inst.options.tick_s
    enc = inst.encode("inertial", {"t_s": np.array([0.0, 2 * tick, 65536 * tick])})
    recs, _ = decode_all(inst, enc.data)
    assert recs["inertial"]["timer_ticks"].tolist() == [65535, 65533, 65535]


def test_a_late_packet_beyond_the_gap_factor_counts_one_gap():
    # a step of 1.3 periods rounds to 1 period, but above gap_factor = 1.2 it is a gap:
    # at least one packet is counted missing
    inst = IMU400CC(Options(gap_factor=1.2))
    step = 1 / (134 * 0.79e-6)
    ticks = np.rint(60000 - step * np.array([0, 1, 2.3, 3.3])).astype(np.int64)
    r, dec = decode_all(inst, inst.encode("inertial", {"timer_ticks": ticks}).data)
    assert dec.counters.gaps == 1 and len(r["inertial"]["t_dev_s"]) == 4


def test_packets_laid_end_to_end_with_a_wrong_checksum_byte_are_rejected():
    # all-zero payloads: the checksum (research 1.4: sum of bytes 1 .. L-2 mod 256) is 0, and
    # so is the byte before it; a last byte of 1 is wrong in every packet. The rows must be
    # checked against their last byte (not any other zero byte) and all three rejected
    inst = IMU400CC()
    length = inst.packet_length
    raw = (bytes([0xFF]) + bytes(length - 2) + b"\x01") * 3
    recs, dec = decode_all(inst, raw)
    assert len(recs.get("inertial", {}).get("t_dev_s", ())) == 0
    assert dec.counters.records == 0 and dec.counters.bad_checksums >= 1


def test_scaled_mode_encodes_the_temperature_in_degrees():
    # research 1.5: C = (counts * 5 / 4096 - 1.375) * 44.44, so 25.0 C is
    # (25 / 44.44 + 1.375) * 4096 / 5 = 1587.2 -> 1587 counts, decoded 24.99 C (one count
    # is 5 / 4096 * 44.44 = 0.054 C); without the conversion the unit would send 0 counts
    inst = IMU400CC()
    enc = inst.encode("inertial", {"temp_C": np.array([25.0]),
                                   "timer_ticks": np.array([100], dtype=np.uint16)})
    recs, _ = decode_all(inst, enc.data)
    assert recs["inertial"]["temp_C"][0] == pytest.approx(25.0, abs=0.054 / 2)


def test_a_temperature_word_beyond_its_12_bit_adc_is_a_bad_record():
    """Two damaged bytes that cancel in the 8-bit sum pass it; in the temperature word (a
    12-bit ADC count, research 1.5) they leave the ADC's range: refused, counted."""
    counts = np.zeros((6, 7), int)
    counts[:, 6] = 1587  # 25 degC
    counts[3, 6] = 4096
    ticks = (60000 - 9447 * np.arange(6)) % 65536
    recs, dec = decode_all(IMU400CC(), _packets(counts, ticks))
    assert np.array_equal(recs["inertial"]["timer_ticks"], np.delete(ticks, 3))
    assert dec.counters.bad_records == 1


def _ahrs400_packet(mag: list[int]) -> bytes:
    """One AHRS400 packet built after the manual (research 1.5): header, 3 rate, 3 accel,
    3 mag words, temperature, timer, the sum of the body mod 256; rates and forces 0."""
    import struct

    body = struct.pack(">9hHH", 0, 0, 0, 0, 0, 0, *mag, 2048, 500)
    return b"\xff" + body + bytes([sum(body) % 256])


def test_ahrs400_magnetometer_words_are_mr_times_1_5_gauss_over_2_to_the_15():
    # research 1.5: B = counts * MR * 1.5 / 2^15 gauss, 1 gauss = 1e-4 T; MR = 1.25 (the
    # default): 16384 counts = 0.9375 gauss = 9.375e-5 T. The packet is built here after the
    # manual (header, 3 rate, 3 accel, 3 mag, temp, timer, sum of the body mod 256).
    mag = [16384, -8192, 1000]
    recs, dec = decode_all(IMU400CC(Options(family="ahrs400")), _ahrs400_packet(mag))
    assert dec.counters.per_stream == {"inertial": 1, "magnetic": 1}
    np.testing.assert_allclose(recs["magnetic"]["mag_T"][0],
                               np.array(mag) * 1.25 * 1.5 / 32768 * 1e-4, rtol=1e-12)
    assert recs["magnetic"]["mag_T"][0, 0] == pytest.approx(9.375e-5, rel=1e-12)
    # and the encoder writes those words back from the flux density
    enc = IMU400CC(Options(family="ahrs400")).encode(
        "inertial", {"mag_T": np.array([[9.375e-5, -4.6875e-5, 0.0]]),
                     "timer_ticks": np.array([500], dtype=np.uint16)})
    assert np.frombuffer(enc.data[13:19], ">i2").tolist() == [16384, -8192, 0]


def test_ahrs400_voltage_mode_gives_the_magnetometer_words_and_no_flux_density():
    # (seed 27.) in voltage mode the words are the sensors' voltages, 12-bit ADC counts
    # (research 1.5), not scaled readings: the flux density is not known, so each of the
    # three axes is NaN (the column's shape (3,)), and the words are kept as counts
    mag = [2048, 1000, 4095]
    recs, _ = decode_all(IMU400CC(Options(family="ahrs400", mode="voltage")),
                         _ahrs400_packet(mag))
    assert recs["magnetic"]["mag_T"].shape == (1, 3)
    assert np.all(np.isnan(recs["magnetic"]["mag_T"]))
    assert recs["magnetic"]["mag_counts"][0].tolist() == mag


def test_rates_beyond_full_scale_saturate_at_the_words_limits():
    # the device's words are 16-bit two's complement: a rate beyond +-RR * 1.5 deg/s
    # (150 deg/s) is written as the extreme word, -32768 or 32767, never wrapped around
    inst = IMU400CC()
    enc = inst.encode("inertial", {"gyro_radps": np.array([[-100.0, 100.0, 0.0]]),
                                   "timer_ticks": np.array([1], dtype=np.uint16)})
    assert np.frombuffer(enc.data[1:7], ">i2").tolist() == [-32768, 32767, 0]


def test_the_row_checksum_covers_every_body_byte_up_to_the_last():
    # research 1.4 on packets laid end to end: the sum of bytes 1 .. length-2 mod 256. A row
    # whose last body byte differs (3 -> 4, the timer's low byte) no longer sums to its
    # checksum; a body summing past 255 wraps (200 + 100 = 300 = 44 mod 256)
    from ns1002_plugins.instruments.imu400cc import _check_rows8

    rows = np.array([[0xFF, 1, 2, 3, 6], [0xFF, 1, 2, 4, 6], [0xFF, 200, 0, 100, 44]],
                    dtype=np.uint8)
    np.testing.assert_array_equal(_check_rows8(rows), [True, False, True])


def test_an_off_grid_window_is_refused_at_every_chunk_boundary():
    """Two damaged AHRS400 angle packets (30 bytes) around a window that passes the 8-bit sum
    by accident (a 0xFF inside the first, its checksum byte inside the second): decoded in one
    buffer the window is refused, as it is off the grid of the packets on both sides. Cut
    anywhere, the framing used to forget the previous packet's grid at the boundary, or to
    decide the window before the packets after it had come, and took it (bench_corruption's
    one off-grid wrong packet). Now every cut gives the one-buffer result."""
    inst = IMU400CC(Options(family="ahrs400", mode="angle"))
    L = inst.packet_length
    data = bytearray(inst.encode("attitude", inst.example(np.random.default_rng(1), 8)
                                 ["attitude"]).data)
    w = 2 * L + 15  # inside packet 2; its last byte inside packet 3
    data[w] = 0xFF
    data[w + L - 1] = sum(data[w + 1:w + L - 1]) % 256
    for k in (2, 3):  # both real packets fail their sum now
        assert sum(data[k * L + 1:(k + 1) * L - 1]) % 256 != data[(k + 1) * L - 1]
    want = [L * k for k in (1, 2, 5, 6, 7, 8)]
    recs, _ = decode_all(inst, bytes(data))
    assert recs["attitude"]["byte_end"].tolist() == want
    for cut in range(1, len(data)):
        recs, _ = decode_all(inst, bytes(data), [cut, len(data)])
        assert recs["attitude"]["byte_end"].tolist() == want, cut


def test_an_angle_mode_pitch_beyond_90_deg_is_a_bad_record():
    """Z-Y-X Euler pitch is within +-90 deg = +-2^14 counts: a packet with more passed its
    sum by an accident of two damaged bytes, and is counted, not decoded."""
    inst = IMU400CC(Options(family="vg400", mode="angle"))
    att = {"roll_rad": np.radians([10.0, 10.0, 10.0]),
           "pitch_rad": np.radians([90.0, 5.0, -90.0]),
           "timer_ticks": np.array([3000, 2000, 1000], np.uint16)}
    data = bytearray(inst.encode("attitude", att).data)
    L = inst.packet_length
    delta = 0x50 - data[L + 3]
    data[L + 3] = 0x50  # pitch high byte of packet 1: 5 deg -> 112.7 deg
    data[L + 2] = (data[L + 2] - delta) % 256  # the roll's low byte cancels it in the sum
    assert sum(data[L + 1:2 * L - 1]) % 256 == data[2 * L - 1]
    recs, dec = decode_all(inst, bytes(data))
    np.testing.assert_allclose(np.degrees(recs["attitude"]["pitch_rad"]), [90.0, -90.0])
    assert dec.counters.bad_records == 1
