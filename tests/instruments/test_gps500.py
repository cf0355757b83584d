"""gps500: Leica LLK/LLQ test vectors, date order, no-fix records, GGA/RMC, the pty emulator."""

from __future__ import annotations

import logging
from datetime import date

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ns1002_core.testing import check_instrument, decode_all, read_emulated
from ns1002_plugins.instruments import _nmea
from ns1002_plugins.instruments.gps500 import GPS500, LLK, LLQ, DateOrder, Options

# protocols-research.md 4.2 (checksums verified there)
LICON_LLK = b"$GPLLK,153254.00,111414,546628.909,M,5250781.888,M,1,09,1.8,366.582,M*15\r\n"
LICON_LLQ = b"$GPLLQ,154324.00,111414,546629.232,M,5250781.577,M,1,09,3.876,366.549,M*05\r\n"
LICON_GN = b"$GNLLQ,154119.00,111414,546629.181,M,5250782.747,M,1,20,3.890,367.393,M*1D\r\n"
LICON_EMPTY = b"$GPLLQ,154119.00,111414,,,,,,09,,,*44\r\n"
TRIMBLE = b"$GPLLQ,034137.00,210712,,M,,M,3,15,0.011,,M*15\r\n"
DTU_WRONG = (b"$GPLLK,113616.00,041006,764413.024,M,252946.774,M,3,08,0.010,1171.279,M*12"
             b"\r\n")  # the research notes its checksum is wrong (0x1D)


def test_contract():
    check_instrument(GPS500)


def test_leica_vectors():
    recs, dec = decode_all(GPS500(), LICON_LLK + LICON_LLQ + LICON_GN)
    g = recs["grid"]
    np.testing.assert_array_equal(g["e_m"], [546628.909, 546629.232, 546629.181])
    np.testing.assert_array_equal(g["n_m"], [5250781.888, 5250781.577, 5250782.747])
    np.testing.assert_array_equal(g["u_m"], [366.582, 366.549, 367.393])
    assert g["quality"].tolist() == [1, 1, 1] and g["n_sats"].tolist() == [9, 9, 20]
    np.testing.assert_array_equal(g["dop"], [1.8, 3.876, 3.890])  # GDOP, then CQ (m)
    assert g["sentence"].tolist() == [LLK, LLQ, LLQ]
    # Nov 14 2014 (mmddyy): seconds since its midnight
    assert g["t_dev_s"].tolist() == [15 * 3600 + 32 * 60 + 54.0, 15 * 3600 + 43 * 60 + 24.0,
                                     15 * 3600 + 41 * 60 + 19.0]
    assert dec.counters.bad_checksums == 0 and dec.counters.bytes_skipped == 0


def test_wrong_checksum_vector_is_rejected():
    recs, dec = decode_all(GPS500(), DTU_WRONG + LICON_LLK)
    assert len(recs["grid"]["byte_end"]) == 1
    assert dec.counters.bad_checksums == 1 and dec.counters.bytes_skipped == len(DTU_WRONG)


def test_empty_fields_are_no_fix_kept_or_dropped():
    recs, dec = decode_all(GPS500(), LICON_EMPTY)
    g = recs["grid"]
    assert np.isnan(g["e_m"]).all() and np.isnan(g["u_m"]).all()
    assert g["quality"].tolist() == [0] and g["n_sats"].tolist() == [9]
    assert dec.no_fix == 1
    recs, dec = decode_all(GPS500(Options(no_fix="drop")), LICON_EMPTY)
    assert "grid" not in recs and dec.no_fix == 1
    # well-formed but without a fix: not routed to a stream, not corruption
    assert dec.counters.bytes_not_routed == len(LICON_EMPTY) and dec.counters.bytes_skipped == 0


def test_date_order_detection_and_option(caplog):
    with caplog.at_level(logging.WARNING):
        recs, dec = decode_all(GPS500(), TRIMBLE)
    assert "210712" in caplog.text and dec.gnss.date_order == "ddmmyy"
    assert recs["grid"]["t_dev_s"].tolist() == [3 * 3600 + 41 * 60 + 37.0]
    # without detection, an impossible date leaves the time of day on day 0
    recs, dec = decode_all(GPS500(Options(detect_date_order=False)), TRIMBLE)
    assert dec.gnss.date_order == "mmddyy"
    assert recs["grid"]["t_dev_s"].tolist() == [3 * 3600 + 41 * 60 + 37.0]
    # the date decides the day: 111414 then 111514 in mmddyy is one day later
    nxt = _nmea.sentence("GPLLK,000001.00,111514,1.000,M,2.000,M,3,09,1.8,3.000,M")
    recs, _ = decode_all(GPS500(), LICON_LLK + nxt)
    assert recs["grid"]["t_dev_s"].tolist()[1] == 86401.0


def _llk(tod_s: int, date: str) -> bytes:
    hms = f"{tod_s // 3600:02d}{tod_s // 60 % 60:02d}{tod_s % 60:02d}.00"
    return _nmea.sentence(f"GPLLK,{hms},{date},1.000,M,2.000,M,3,09,1.8,3.000,M")


def test_damaged_dates_do_not_flip_the_learned_order(caplog):
    """June 1 2009 (060109) reads in both orders. A checksum-valid damaged date 160109
    (impossible as mmddyy, 16 Jan as ddmmyy) used to switch the stream to ddmmyy, and every
    later 060109 was then 6 Jan: each damaged record flipped the order and logged a warning.
    Now the learned order stays and a sentence with an impossible date is dropped as damaged
    (counted in bad_records); a single or short burst logs nothing, a run of CONFIRM or more
    logs once as it starts and once as it clears."""
    dates = ["060109"] * 20
    dates[3], dates[4], dates[8] = "160109", "999999", "130109"
    damaged = {3, 4, 8, 12, 13, 14, 15}
    dates[12:16] = ["320109", "999999", "000109", "999999"]  # impossible in either order
    data = b"".join(_llk(36000 + k, d) for k, d in enumerate(dates))
    with caplog.at_level(logging.WARNING):
        recs, dec = decode_all(GPS500(), data, [7] * (len(data) // 7 + 1))
    assert dec.gnss.date_order == "mmddyy"
    assert recs["grid"]["t_dev_s"].tolist() == [36000.0 + k for k in range(20)
                                                if k not in damaged]
    assert dec.counters.bad_records == len(damaged)
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 2, warned  # the burst 12-15: once as it starts, once cleared
    assert "impossible as mmddyy" in warned[0] and "3 in a row" in warned[0]
    assert "again, after 4" in warned[1]


def test_dates_confirmed_in_a_row_switch_a_learned_order(caplog):
    """A ddmmyy receiver on Jan 12 (120109, read as mmddyy Dec 1) passes midnight to 130109:
    two such dates are not enough, the third switches, and the dates of its batch read as
    13 Jan (the earlier batch's records are out already)."""
    d = DateOrder("mmddyy", detect=True)
    col = np.array([b"120109", b"130109", b"130109", b"130109"], "S6")
    with caplog.at_level(logging.WARNING):
        got, _ = d(col[:2])
        assert d.order == "mmddyy" and np.isnan(got[1])
        got, unreadable = d(col[2:])
    assert d.order == "ddmmyy" and "reading dates as ddmmyy" in caplog.text
    assert got.tolist() == [float(date(2009, 1, 13).toordinal())] * 2
    assert not unreadable.any()
    # dates that disagree with each other (damage) do not add up to a switch
    d = DateOrder("mmddyy", detect=True)
    _, unreadable = d(np.array([b"060109", b"160109", b"170209", b"180309", b"060109"], "S6"))
    assert d.order == "mmddyy" and unreadable.tolist() == [False, True, True, True, False]
    # without a learned order the first decisive date switches (a Trimble log's first LLQ)
    d = DateOrder("mmddyy", detect=True)
    assert d(np.array([b"", b"210712"], "S6"))[0][1] == date(2012, 7, 21).toordinal()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 12000), st.lists(st.tuples(st.booleans(), st.text("0123456789", min_size=6,
                                                                   max_size=6)),
                                      min_size=1, max_size=40),
       st.lists(st.integers(1, 8), max_size=20))
def test_isolated_damaged_dates_never_flip_the_order(day, items, cuts):
    """A stream of true mmddyy dates with any damaged date between them, never two damaged
    in a row: the order never changes, every true date reads as itself, and the warnings
    never add up to a logged problem."""
    true = date.fromordinal(date(1990, 1, 1).toordinal() + day)
    good = f"{true.month:02d}{true.day:02d}{true.year % 100:02d}".encode()
    col, damaged = [], []
    for bad, text in items:
        col.append(good)
        damaged.append(False)
        if bad:
            col.append(text.encode())
            damaged.append(True)
    col.append(good)
    damaged.append(False)
    col = np.array(col, "S6")
    d = DateOrder("mmddyy", detect=True)
    out, k = [], 0
    for c in [*cuts, len(col)]:
        out.extend(d(col[k:k + c])[0].tolist())
        k += c
        if k >= len(col):
            break
    assert d.order == "mmddyy"
    ok = ~np.array(damaged)
    assert np.array(out)[ok].tolist() == [float(true.toordinal())] * int(ok.sum())
    assert d.in_a_row == 0 and not d.warned


def test_midnight_without_dates_unwraps():
    gga = [_nmea.sentence(f"GPGGA,{t},5530.00000,N,01218.00000,E,4,09,0.9,10.000,M,40.000,M,,")
           for t in ("235959.00", "000000.00", "000001.00")]
    recs, _ = decode_all(GPS500(), b"".join(gga))
    geo = recs["geodetic"]
    assert geo["t_dev_s"].tolist() == [86399.0, 86400.0, 86401.0]
    np.testing.assert_allclose(np.rad2deg(geo["lat_rad"]), 55.5, atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(geo["lon_rad"]), 12.3, atol=1e-12)
    np.testing.assert_array_equal(geo["h_m"], 50.0)  # altitude 10 + geoid separation 40


def test_rmc_void_and_south_west():
    s = _nmea.sentence("GPRMC,120000.00,V,3345.00000,S,07030.00000,W,10.00,90.0,200818,,,N")
    recs, _ = decode_all(GPS500(), s)
    geo = recs["geodetic"]
    assert geo["quality"].tolist() == [0]
    np.testing.assert_allclose(np.rad2deg(geo["lat_rad"]), -33.75, atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(geo["lon_rad"]), -70.5, atol=1e-12)
    np.testing.assert_allclose(geo["speed_mps"], 10 * 1852 / 3600)  # knots
    np.testing.assert_allclose(geo["course_rad"], np.pi / 2)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.integers(1, 90), max_size=40))
def test_round_trip_any_chunking(seed, cuts):
    inst = GPS500()
    for stream, recs in inst.example(np.random.default_rng(seed), 30).items():
        recs = {k: v for k, v in recs.items() if k != "t_s"}
        enc = inst.encode(stream, recs)
        got, _ = decode_all(inst, enc.data, cuts)
        r = got[stream]
        assert r["byte_end"].tolist() == enc.ends.tolist()
        for k, v in recs.items():
            # metres with 3 decimals, minutes with 5: equal to double rounding
            np.testing.assert_allclose(r[k], v, rtol=0, atol=1e-9, equal_nan=True, err_msg=k)


def test_emulator_through_a_pty():
    pytest.importorskip("serial")
    inst = GPS500()
    records = inst.example(np.random.default_rng(5), 100)["grid"]
    got = read_emulated(inst, inst.emulator(records=records, loop=False), 0.5, speed=40.0)
    recs, dec = decode_all(inst, got)
    g = recs["grid"]
    n = len(g["byte_end"])
    assert 3 <= n <= 25, dec.counters  # 0.5 s x 40 at 1 Hz = 20 fixes, less start-up
    k = _start_in(g["e_m"], records["e_m"])
    np.testing.assert_array_equal(g["t_dev_s"] % 86400, records["t_dev_s"][k:k + n] % 86400)
    assert np.all(np.diff(g["t_dev_s"]) == 1.0)  # 1 Hz, continuous across midnight


def _start_in(got: np.ndarray, want: np.ndarray) -> int:
    """Where the received run starts in what the emulator sent: bytes written before pyserial
    opened the port (it flushes its input on open) are lost, so it may start late."""
    for k in range(min(5, len(want))):
        if np.array_equal(got, want[k:k + len(got)]):
            return k
    raise AssertionError(f"received {got[:3]}... is no run of the sent {want[:5]}...")


GOOD_GGA = "GPGGA,120000.00,5530.00000,N,01218.00000,E,4,09,0.9,10.000,M,40.000,M,,"
GOOD_RMC = "GPRMC,120001.00,A,5530.00000,N,01218.00000,E,1.00,82.8,010609,,,A"
GOOD_GLL = "GPGLL,5530.00000,N,01218.00000,E,120002.00,A,A"


def _damaged(body: str, field: int, value: str) -> str:
    parts = body.split(",")
    parts[field + 1] = value
    return ",".join(parts)


@pytest.mark.parametrize("body, field, value", [
    (GOOD_GGA, 1, "5561.00000"),   # 61 minutes
    (GOOD_GGA, 1, "9100.00000"),   # latitude 91 deg
    (GOOD_GGA, 3, "18100.00000"),  # longitude 181 deg
    (GOOD_GGA, 2, "X"), (GOOD_GGA, 4, "Q"),  # no hemisphere
    (GOOD_GGA, 5, "-4"), (GOOD_GGA, 6, "-9"), (GOOD_GGA, 7, "-0.9"),
    (GOOD_RMC, 1, "B"), (GOOD_RMC, 6, "-1.00"), (GOOD_RMC, 7, "382.8"),
    (GOOD_RMC, 8, "320609"),       # day 32
    (GOOD_GLL, 5, "Z"), (GOOD_GLL, 0, "5599.00000"),
    ("GPLLK,153254.00,111414,546628.909,M,5250781.888,M,7,09,1.8,366.582,M", 6, "7"),
    ("GPLLK,153254.00,111414,546628.909,M,5250781.888,M,1,09,1.8,366.582,M", 8, "-1.8"),
])
def test_fields_the_protocol_cannot_send_are_bad_records(body, field, value):
    """A checksum-valid sentence (two flips can cancel in an 8-bit XOR) with a field NMEA 0183
    or the Leica LLK/LLQ definition does not allow is dropped and counted; the same sentence
    undamaged is kept (the check refuses only the damage)."""
    stream = "grid" if "LLK" in body else "geodetic"
    intact = body.replace(",7,09,", ",1,09,")
    recs, dec = decode_all(GPS500(), _nmea.sentence(intact))
    assert len(recs[stream]["byte_end"]) == 1 and dec.counters.bad_records == 0
    recs, dec = decode_all(GPS500(), _nmea.sentence(_damaged(intact, field, value)))
    assert stream not in recs and dec.counters.bad_records == 1
