"""MicroStrain 3DM-GX1 driver: contract, checksum rule, scales, timer, corruption, EEPROM gains,
emulator over a pty."""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ns1002_core.errors import DeviceError
from ns1002_core.live.emulation import serve_pty
from ns1002_core.live.serialio import open_port, run_commands
from ns1002_core.testing import check_instrument, check_silent_device, decode_all
from ns1002_plugins.instruments.gx1 import GX1, PACKETS, Options, packet_length


def reply(cmd: int, words) -> bytes:
    """Independent encoder of research 2.3: echo, big-endian words, (cmd + sum) mod 65536."""
    w = [int(x) & 0xFFFF for x in words]
    return struct.pack(f">B{len(w) + 1}H", cmd, *w, (cmd + sum(w)) & 0xFFFF)


@pytest.mark.parametrize("mode", sorted(PACKETS), ids=lambda m: f"{m:#04x}")
def test_contract(mode):
    for seed in range(2):
        check_instrument(GX1, Options(mode=mode), seed=seed)


def test_reply_lengths_match_the_command_table():
    # research 2.4: 0x02/0x03/0x31 23 bytes, 0x04/0x05 13, 0x0C/0x12 31, 0x0D/0x0E 11
    assert {c: packet_length(c) for c in PACKETS} == {
        0x02: 23, 0x03: 23, 0x04: 13, 0x05: 13, 0x0C: 31, 0x0D: 11, 0x0E: 11, 0x12: 31,
        0x31: 23}


def test_euler_reply_and_checksum_off_by_one():
    """Research 2.5 test rule: 0E rrrr pppp yyyy tttt cccc, cccc = 0x0E + the four words."""
    good = reply(0x0E, [1000, -2000, 16384, 12345])
    recs, dec = decode_all(GX1(), good)
    a = recs["attitude"]
    # 360 / 65536 deg per count, signed
    np.testing.assert_allclose(np.degrees([a["roll_rad"][0], a["pitch_rad"][0], a["yaw_rad"][0]]),
                               np.array([1000, -2000, 16384]) * 360 / 65536, rtol=1e-12)
    assert a["timer_ticks"][0] == 12345 and dec.counters.bad_checksums == 0
    bad = bytearray(good)
    bad[-1] = (bad[-1] + 1) & 0xFF
    recs, dec = decode_all(GX1(), bytes(bad))
    assert "attitude" not in recs
    assert dec.counters.bad_checksums == 1 and dec.counters.bytes_skipped == 11


def test_scales_from_gains():
    """accel = counts / (32768000 / AccelGainScale) g, rate likewise in rad/s (research 2.5)."""
    inst = GX1(Options(accel_gain=8500, gyro_gain=10000, read_gains=False))
    raw = reply(0x31, [0, 0, 0, 0, 0, 3855, 100, -200, 300, 7])
    r = decode_all(inst, raw)[0]["inertial"]
    np.testing.assert_allclose(r["accel_mps2"][0], [0, 0, 3855 * 8500 / 32768000 * 9.80665],
                               rtol=1e-12)  # 3855 counts at gain 8500: 1.0000 g
    np.testing.assert_allclose(r["gyro_radps"][0], np.array([100, -200, 300]) * 10000 / 32768000)


def test_mag_and_quaternion_from_0x0c():
    inst = GX1(Options(mode=0x0C, mag_gain=2000))
    raw = reply(0x0C, [8192, 0, 0, 0, 1000, -1000, 500, 0, 0, 0, 0, 0, 0, 42])
    recs = decode_all(inst, raw)[0]
    assert recs["quaternion"]["q"][0].tolist() == [1.0, 0.0, 0.0, 0.0]  # counts / 8192
    np.testing.assert_allclose(recs["magnetic"]["mag_T"][0],
                               np.array([1000, -1000, 500]) * 2000 / 32768000 * 1e-4)
    assert set(recs) == {"quaternion", "magnetic", "inertial"}


# 0x0C words: a quaternion (components within +-1 = +-8192 counts), then 9 full-range words
words_st = st.integers(1, 40).flatmap(lambda n: st.lists(
    st.tuples(st.lists(st.integers(-8192, 8192), min_size=4, max_size=4),
              st.lists(st.integers(-32768, 32767), min_size=9, max_size=9)).map(
        lambda qv: qv[0] + qv[1]), min_size=n, max_size=n))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(rows=words_st, ticks0=st.integers(0, 65535), cuts=st.lists(st.integers(1, 60),
                                                                   max_size=40))
def test_round_trip_any_chunking(rows, ticks0, cuts):
    inst = GX1(Options(mode=0x0C))
    w = np.array(rows)
    ticks = (ticks0 + 2 * np.arange(len(w))) % 65536
    raw = b"".join(reply(0x0C, [*r, t]) for r, t in zip(w.tolist(), ticks.tolist(), strict=True))
    recs, dec = decode_all(inst, raw, cuts)
    assert dec.counters.bytes_skipped == 0 and dec.counters.records == 3 * len(w)
    sc = inst.scales()
    np.testing.assert_allclose(recs["quaternion"]["q"], w[:, 0:4] / 8192, rtol=1e-12)
    np.testing.assert_allclose(recs["magnetic"]["mag_T"], w[:, 4:7] * sc["mag"], rtol=1e-12)
    np.testing.assert_allclose(recs["inertial"]["accel_mps2"], w[:, 7:10] * sc["accel"],
                               rtol=1e-12)
    np.testing.assert_allclose(recs["inertial"]["gyro_radps"], w[:, 10:13] * sc["rate"],
                               rtol=1e-12)
    np.testing.assert_allclose(recs["inertial"]["t_dev_s"], 2 * np.arange(len(w)) * 0.0065536)
    cols = {**recs["quaternion"], **recs["magnetic"], **recs["inertial"]}
    assert inst.encode_packets(0x0C, {k: v for k, v in cols.items() if k != "byte_end"}
                               ).data == raw


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), cuts=st.lists(st.integers(1, 400), max_size=30))
def test_one_percent_corruption(seed, cuts):
    """1 % of the bytes damaged: every intact reply found, no damaged one accepted.

    The checksum is a plain sum of words: two errors in the same byte lane of one reply cancel
    when one adds what the other takes away (about 1 in 500 double errors), a limit of the
    protocol; so damaged bytes are kept a reply apart, and one error is always detected."""
    rng = np.random.default_rng(seed)
    inst = GX1()
    n = 200
    ex = inst.example(rng, n)
    enc = inst.encode_packets(0x31, {**ex["attitude"], **ex["inertial"]})
    data = bytearray(enc.data)
    pos = np.sort(rng.choice(len(data), len(data) // 100, replace=False))
    pos = pos[np.concatenate([[True], np.diff(pos) > 23])]
    for p in pos:
        data[p] ^= int(rng.integers(1, 256))
    recs, dec = decode_all(inst, bytes(data), cuts)
    got = recs.get("attitude", {"byte_end": np.zeros(0, np.int64)})["byte_end"]
    hit = np.zeros(n, dtype=bool)
    hit[np.searchsorted(enc.ends, pos, side="right")] = True
    assert set(got.tolist()) == set(enc.ends[~hit].tolist()), dec.counters
    assert np.array_equal(recs["inertial"]["byte_end"], got)


def test_open_phase_replies_are_skipped_and_polled_replies_merge_in_order():
    inst = GX1()
    ex = inst.example(np.random.default_rng(1), 6)
    cont = inst.encode_packets(0x31, {**ex["attitude"], **ex["inertial"]}).data
    polled = reply(0x0E, [1, 2, 3, 60000])
    raw = (reply(0x10, [0, 5]) + reply(0xF0, [3104]) + reply(0x28, [8500, 6]) + polled
           + reply(0x10, [0x31, 7]) + cont)
    recs, dec = decode_all(inst, raw, [3] * 100)
    att = recs["attitude"]
    assert len(att["byte_end"]) == 7 and len(recs["inertial"]["byte_end"]) == 6
    assert np.all(np.diff(att["byte_end"]) > 0) and att["timer_ticks"][0] == 60000
    assert dec.counters.bytes_skipped == 7 + 5 + 7 + 7  # the four non-data replies
    assert dec.counters.resyncs == 2                    # before and after the polled reply


def test_timer_counts_up_and_wraps():
    inst = GX1(Options(mode=0x0E))
    ticks = (65530 + 3 * np.arange(10)) % 65536
    enc = inst.encode("attitude", {"roll_rad": np.zeros(10), "timer_ticks": ticks})
    r = decode_all(inst, enc.data, [4] * 40)[0]["attitude"]
    np.testing.assert_allclose(r["t_dev_s"], 3 * np.arange(10) * 0.0065536, atol=1e-12)


def test_emulator_commands():
    inst = GX1()
    emu = inst.emulator(eeprom={130: 10000, 230: 8500})
    assert emu.handle(b"\xf0") == reply(0xF0, [3104])
    assert emu.handle(b"\xf1") == reply(0xF1, [1002])
    assert emu.handle(b"\x28\x00") == b""                       # waits for the address
    assert emu.handle(b"\xe6")[:3] == b"\x28\x21\x34"            # EEPROM 230 = 8500
    assert emu.handle(bytes([0x29, 0x71, 0, 232, 0x07, 0xD0, 0xAA]))[:3] == b"\x29\x07\xd0"
    assert emu.eeprom[232] == 2000
    for cmd in (0x0E, 0x31, 0x0C):
        r = emu.handle(bytes([cmd]))
        assert len(r) == packet_length(cmd) and r[0] == cmd
    assert emu.poll(1.0) == b""                                   # quiet until 0x10
    assert emu.handle(b"\x10\x00\x31")[:3] == b"\x10\x00\x31"
    out = emu.poll(2.0)
    assert len(out) == 23 * 100                                   # 100 Hz default records
    emu.handle(b"\x10\x00\x00")
    assert emu.poll(3.0) == b""


def test_configured_reads_the_gains_and_checks_them():
    inst = GX1()
    replies = [b"", b"", reply(0x28, [10000, 1]), reply(0x28, [8500, 2]), reply(0x28, [2000, 3])]
    got = inst.configured(replies).options
    assert (got.gyro_gain, got.accel_gain, got.mag_gain) == (10000, 8500, 2000)
    broken = [*replies[:4], reply(0x28, [2000, 3])[:-1] + b"\x00"]
    with pytest.raises(DeviceError, match="checksum"):
        inst.configured(broken)


def test_emulator_through_a_pty_with_unit_gains():
    pytest.importorskip("serial")
    inst = GX1()
    g = inst.options.g_mps2
    n = 300
    records = {"inertial": {"t_s": np.arange(n) * 0.01,
                            "accel_mps2": np.tile([0.0, 0.0, -g], (n, 1)),
                            "gyro_radps": np.tile([0.01, 0.0, 0.0], (n, 1))},
               "attitude": {"yaw_rad": np.full(n, math.radians(30))}}
    emu = inst.emulator(records=records, eeprom={130: 10000, 230: 8500, 232: 2000})  # J1 gains
    with serve_pty(emu) as port:
        ser = open_port(port, inst.serial)
        try:
            replies = run_commands(ser, inst.commands("open"), instrument=inst.name)
            unit = inst.configured(replies)
            run_commands(ser, unit.commands("start"), instrument=inst.name)
            got = b""
            t_end = time.monotonic() + 0.5
            while time.monotonic() < t_end:
                got += ser.read(4096)
            run_commands(ser, unit.commands("stop"), instrument=inst.name)
        finally:
            ser.close()
    assert unit.options.accel_gain == 8500
    recs, dec = decode_all(unit, got)
    r = recs["inertial"]
    assert 15 <= len(r["byte_end"]) <= 60, dec.counters  # 0.5 s at 100 Hz, trimmed ends
    # one count of accel at gain 8500 is 2.5 mm/s^2: the default gain 7000 would read 18 % low
    np.testing.assert_allclose(r["accel_mps2"][:, 2], -g, atol=3e-3)
    np.testing.assert_allclose(np.degrees(recs["attitude"]["yaw_rad"]), 30, atol=360 / 65536)
    assert dec.counters.bad_checksums == 0


def test_silent_device_raises_device_error_naming_port_and_reply():
    pytest.importorskip("serial")
    message = check_silent_device(GX1())
    assert "did not answer" in message and 'x10' in message


@settings(max_examples=50, deadline=None, derandomize=True)
@given(data=st.binary(max_size=3000), cuts=st.lists(st.integers(1, 64), max_size=60))
def test_random_bytes_never_raise_and_every_record_checks(data, cuts):
    recs, dec = decode_all(GX1(), data, cuts)
    ends = set()
    for r in recs.values():
        ends |= set(r["byte_end"].tolist())
    used = 0
    for end in sorted(ends):
        # find the reply ending here: its header fixes its length
        cmd = next(c for c in PACKETS if end - packet_length(c) >= 0
                   and data[end - packet_length(c)] == c and _valid(data, end, c))
        used += packet_length(cmd)
    assert dec.counters.bytes_skipped + used == len(data)


def _valid(data: bytes, end: int, cmd: int) -> bool:
    pkt = data[end - packet_length(cmd):end]
    w = struct.unpack(f">{(len(pkt) - 1) // 2}H", pkt[1:])
    return (cmd + sum(w[:-1])) & 0xFFFF == w[-1]


@pytest.mark.parametrize("cmd, words, bad", [
    (0x0E, [100, 16384, -5000], False), (0x0E, [100, -16384, 5000], False),
    (0x0E, [100, 16385, -5000], True),   # pitch beyond 90 deg
    (0x31, [0, -20000, 0, 1, 2, 3, 4, 5, 6], True),
    (0x05, [8192, 0, 0, 0], False), (0x05, [0, 0, -8192, 0], False),
    (0x05, [5793, 5793, 0, 30000], True),  # a component beyond 1
])
def test_impossible_attitude_words_are_bad_records(cmd, words, bad):
    """A reply whose sum passed by an accident of damaged bytes and whose pitch is beyond
    +-90 deg (Z-Y-X Euler) or quaternion component beyond +-1 is counted, not decoded; the
    limits themselves are readings."""
    recs, dec = decode_all(GX1(Options(mode=cmd)), reply(cmd, [*words, 7]))
    assert dec.counters.bad_records == int(bad)
    assert (not recs) == bad
