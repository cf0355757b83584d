"""Nothing bad in, nothing lost (issue 15): every decoder against hostile bytes.

Properties for every driver (hypothesis, bounded so the default run stays fast): the round
trip, any chunking decodes alike, any bytes never raise. Then the cases the issue found, one
test each, and the corruption figures the driver docs state. The long fuzz run (10^6 inputs
per decoder) is marked ``slow``.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ns1002_core.errors import UsageError
from ns1002_core.registry import default_registry
from ns1002_core.testing import corruption_figures, decode_all, fuzz_decoder, mixed_stream
from ns1002_plugins.instruments import _nmea

REG = default_registry()


def _driver(name, **options):
    cls = REG.get("instruments", name)
    return cls(cls.Options(**options) if options else None)


#: every streaming decoder, in the forms whose framing differs
DRIVERS = {
    "imu400cc": {}, "imu400cc-ahrs-angle": {"family": "ahrs400", "mode": "angle"},
    "gx1": {}, "gx1-quat": {"mode": 0x0C}, "azimuth1000": {}, "gps500": {},
    "inclinometer": {}, "nmea_log": {}, "odometer": {}, "odometer-line": {"format": "line"},
    "csv_import": {},
}


def _make(label):
    return _driver(label.split("-")[0], **DRIVERS[label])


def _encoded(label, n=30, seed=0):
    inst = _make(label)
    rng = np.random.default_rng(seed)
    return inst, mixed_stream([(inst, s, r) for s, r in inst.example(rng, n).items()], rng)


PROPS = settings(max_examples=25, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("label", DRIVERS)
@PROPS
@given(seed=st.integers(0, 2**16), cuts=st.lists(st.integers(1, 200), max_size=30))
def test_round_trip_and_any_chunking(label, seed, cuts):
    inst, data = _encoded(label, seed=seed)
    whole, dec = decode_all(inst, data)
    assert dec.counters.bad_checksums == 0 and dec.counters.bad_records == 0
    n = sum(len(r["byte_end"]) for r in whole.values())
    assert n > 0
    chunked, _ = decode_all(inst, data, cuts)
    assert whole.keys() == chunked.keys()
    for s in whole:
        for k in whole[s]:
            np.testing.assert_array_equal(whole[s][k], chunked[s][k], err_msg=f"{s}.{k}")


@pytest.mark.parametrize("label", DRIVERS)
@PROPS
@given(data=st.binary(max_size=600), cuts=st.lists(st.integers(1, 64), max_size=12))
def test_any_bytes_never_raise(label, data, cuts):
    out, _ = decode_all(_make(label), data, cuts)
    for recs in out.values():
        for v in recs.values():
            if v.dtype.kind == "f":
                assert not np.isinf(v).any()


@pytest.mark.parametrize("label", DRIVERS)
@PROPS
@given(seed=st.integers(0, 2**16), flips=st.lists(st.tuples(st.integers(0, 10**6),
                                                            st.integers(1, 255)), max_size=8))
def test_damaged_streams_never_raise(label, seed, flips):
    inst, data = _encoded(label, seed=seed)
    a = bytearray(data)
    for pos, x in flips:
        a[pos % len(a)] ^= x
    out, _ = decode_all(inst, bytes(a), [97] * (len(a) // 97 + 1))
    assert all(not np.isinf(v).any() for r in out.values() for v in r.values()
               if v.dtype.kind == "f")


# --- the cases of the issue, one test each -------------------------------------------------

def test_an_odometer_count_beyond_int64_is_a_bad_record_not_an_overflow():
    recs, dec = decode_all(_driver("odometer", format="line"),
                           b"1 0.1\r\n123456789012345678901234567890 4.0\r\n2 0.2\r\n")
    assert recs["distance"]["count"].tolist() == [1, 2]
    assert dec.counters.bad_records == 1


@pytest.mark.parametrize("sentence, stream", [
    ("HCHDM,1e999,M", "heading"),
    ("GPLLK,153254.00,111414,1e999,M,5250781.888,M,1,09,1.8,366.582,M", "grid"),
    ("GPGGA,120000.00,1e999,N,01000.0,E,1,08,1.0,10.0,M,40.0,M,,", "geodetic"),
])
def test_checksum_valid_infinity_is_rejected_and_counted(sentence, stream):
    name = "azimuth1000" if stream == "heading" else "gps500"
    recs, dec = decode_all(_driver(name), _nmea.sentence(sentence))
    assert stream not in recs
    assert dec.counters.bad_records >= 1 or dec.counters.bytes_skipped > 0


def test_inclinometer_infinity_and_impossible_tilt_are_bad_records():
    recs, dec = decode_all(_driver("inclinometer"),
                           b"1 X +1e999 Y +1.0\r\n1 X +95.0 Y +1.0\r\n1 X +1.5 Y -2.0\r\n")
    np.testing.assert_allclose(recs["levelling"]["bank_rad"], [math.radians(1.5)])
    assert dec.counters.bad_records == 2


def test_csv_infinity_is_a_bad_record():
    inst = _driver("csv_import")
    enc = inst.encode("inertial", inst.example(np.random.default_rng(0), 3)["inertial"])
    lines = enc.data.split(b"\n")
    lines[2] = b",".join([lines[2].split(b",")[0], b"1e999", *lines[2].split(b",")[2:]])
    recs, dec = decode_all(inst, b"\n".join(lines))
    assert len(recs["inertial"]["byte_end"]) == 2 and dec.counters.bad_records == 1


def test_llk_with_a_non_numeric_easting_is_rejected_not_kept_as_no_fix():
    body = "GPLLK,153254.00,111414,546628.R09,M,5250781.888,M,3,09,1.8,366.582,M"
    recs, dec = decode_all(_driver("gps500"), _nmea.sentence(body))
    assert "grid" not in recs and dec.counters.bad_records == 1


def test_llk_with_a_field_too_many_is_rejected():
    body = "GPLLK,153254.00,111414,546628.909,M,5250781.888,M,1,09,1.8,366.582,M,7"
    recs, dec = decode_all(_driver("gps500"), _nmea.sentence(body))
    assert "grid" not in recs and dec.counters.bad_records == 1


def test_llk_with_a_wrong_unit_field_is_rejected():
    body = "GPLLK,153254.00,111414,546628.909,X,5250781.888,M,1,09,1.8,366.582,M"
    recs, dec = decode_all(_driver("gps500"), _nmea.sentence(body))
    assert "grid" not in recs and dec.counters.bad_records == 1


@pytest.mark.parametrize("damaged", [b"Q", b"\x00", b"\r"[:0] + b"\xff"])
def test_a_damaged_lf_loses_neither_line(damaged):
    odo = _driver("odometer", format="line")
    recs, _ = decode_all(odo, b"1 0.1\r" + damaged + b"2 0.2\r\n3 0.3\r\n")
    assert recs["distance"]["count"].tolist() == [1, 2, 3]
    one, two = _nmea.sentence("HCHDM,123.4,M"), _nmea.sentence("HCHDM,124.4,M")
    recs, _ = decode_all(_driver("azimuth1000"), one[:-1] + damaged + two)
    assert len(recs["heading"]["byte_end"]) == 2
    recs, _ = decode_all(_driver("inclinometer"),
                         b"1 X +1.0 Y +2.0\r" + damaged + b"1 X +3.0 Y +4.0\r\n")
    assert len(recs["levelling"]["byte_end"]) == 2


def test_one_damaged_header_byte_does_not_skip_the_csv_file(caplog):
    inst = _driver("csv_import")
    enc = inst.encode("inertial", inst.example(np.random.default_rng(0), 20)["inertial"])
    data = enc.data.replace(b",ax,", b",Px,", 1)
    recs, _ = decode_all(inst, data)
    assert len(recs["inertial"]["byte_end"]) == 20
    assert "one damaged byte in a column name" in caplog.text


def test_gx1_keeps_every_intact_reply_in_a_mixed_stream_at_1_percent():
    parts = []
    rng = np.random.default_rng(4)
    for mode in (0x31, 0x0C, 0x0E):
        g = _driver("gx1", mode=mode)
        s, r = next(iter(g.example(rng, 2000).items()))
        parts.append((g, s, r))
    data = mixed_stream(parts, rng)
    f = corruption_figures(parts[0][0], data, 0.01, np.random.default_rng(1))
    # on main 61 of 49,206 were lost (the one-grid rule assumed one packet length)
    assert f["lost"] == 0 and f["wrong"] == 0 and f["intact"] > 4000


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage"])
def test_a_damaged_mat_file_is_a_clear_error(tmp_path, damage):
    scipy_io = pytest.importorskip("scipy.io")
    path = tmp_path / "imu.mat"
    t = np.arange(200) * 0.01
    scipy_io.savemat(path, {"t": t, "gx": np.sin(t)}, do_compression=True)
    raw = bytearray(path.read_bytes())
    if damage == "truncate":
        raw = raw[:len(raw) * 2 // 3]
    elif damage == "flip":
        for k in range(200, len(raw), 37):
            raw[k] ^= 0x5A
    else:
        raw[128:] = zlib.compress(b"no matlab here")
    path.write_bytes(bytes(raw))
    inst = _driver("csv_import", streams={"inertial": {"kind": "inertial", "columns": {
        "gyro_radps": ["gx", "gx", "gx"], "accel_mps2": ["gx", "gx", "gx"]}}})
    with pytest.raises(UsageError, match=r"imu\.mat: (not a readable \.mat file|.*not numeric|"
                       r"no variable|.*differ in length)"):
        inst.read_file(path)


# --- figures: checksummed protocols recover every intact packet ----------------------------

@pytest.mark.parametrize("label", ["imu400cc", "gx1", "azimuth1000", "gps500", "nmea_log",
                                   "odometer"])
def test_checksummed_protocols_recover_every_intact_record_at_1_percent(label):
    inst, data = _encoded(label, n=1500)
    f = corruption_figures(inst, data, 0.01, np.random.default_rng(0))
    assert f["lost"] == 0, f
    # the checksum's own limit (docs/instruments/*.md): two flips that cancel, ~1e-5
    assert f["wrong"] <= max(1, f["intact"] // 10000), f


@pytest.mark.slow
@pytest.mark.parametrize("label", DRIVERS)
def test_fuzz_a_million_inputs(label):
    """10^6 damaged inputs per decoder (``ns1002_core.testing.fuzz_decoder``: windows of the
    driver's own stream with bytes replaced, and random bytes, in random chunks): no
    exception, no infinite value (``NS1002_FUZZ_INPUTS`` sets another count;
    benchmarks/fuzz_decoders.py prints the figures)."""
    import os

    total = int(os.environ.get("NS1002_FUZZ_INPUTS", 10**6))
    inst, base = _encoded(label, n=40)
    f = fuzz_decoder(inst, base, total, np.random.default_rng(15))
    assert f["inputs"] == total and f["exceptions"] == 0 and f["infinite"] == 0, f
