from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ns1002_core.nav import timebase


def test_reception_time_of_bytes_inside_a_chunk():
    # a 38400-baud chunk of 36 bytes arriving at t=1.0: its first 18-byte record ended
    # 18 character times (18 * 10 / 38400 s) before the chunk's last byte
    t = timebase.reception_times(np.array([18, 36]), np.array([1.0]), np.array([36]), 38400)
    np.testing.assert_allclose(t, [1.0 - 18 * 10 / 38400, 1.0])


def test_two_packets_stamped_at_once_keep_byte_order():
    # the host read two buffered packets in one go and stamped both at t = 2.0: the first
    # packet's bytes arrived no later than 2.0 less the second packet's 19 character times
    bt = 10 / 4800
    t = timebase.reception_times(np.array([20, 39]), np.array([2.0, 2.0]),
                                 np.array([20, 39]), 4800)
    np.testing.assert_allclose(t, [2.0 - 19 * bt, 2.0])
    recs = {"t_rx_s": t, "byte_start": np.array([0, 20]), "byte_end": np.array([20, 39])}
    first = timebase.first_byte_times(recs, 4800)
    np.testing.assert_allclose(first, [2.0 - 39 * bt, 2.0 - 19 * bt])


@given(st.lists(st.tuples(st.integers(1, 62), st.floats(0.0, 0.05)), min_size=1,
                max_size=40), st.sampled_from([4800, 38400, 115200]))
def test_reception_times_never_reverse_byte_order(chunks, baud):
    # whatever the chunk sizes and stamps (non-decreasing, as a host clock gives), a later
    # byte never gets an earlier reception time, nor one after its own chunk's stamp
    ends = np.cumsum([n for n, _ in chunks])
    stamps = np.cumsum([dt for _, dt in chunks]) + 1.0
    byte = np.arange(1, ends[-1] + 1)
    t = timebase.reception_times(byte, stamps, ends, baud)
    assert np.all(np.diff(t) > 0)
    own = stamps[np.searchsorted(ends, byte)]
    assert np.all(t <= own + 1e-9)


def test_lower_envelope_recovers_offset_and_drift_despite_latency():
    rng = np.random.default_rng(3)
    t_dev = np.arange(0, 600, 1 / 134)  # 10 minutes of IMU packets
    drift, offset = 80e-6, 12.345
    latency = rng.exponential(0.004, t_dev.size) + 0.001  # one-sided USB latency
    t_rx = offset + (1 + drift) * t_dev + latency
    fit = timebase.fit_clock(t_dev, t_rx)
    # the envelope sits on the minimum latency (1 ms), not on the mean (5 ms)
    assert fit.offset_s == pytest.approx(offset + 0.001, abs=2e-4)
    assert fit.drift == pytest.approx(drift, abs=2e-6)
    resid = fit.apply(t_dev) - (offset + 0.001 + (1 + drift) * t_dev)
    assert np.max(np.abs(resid)) < 3e-4
    assert np.all(t_rx >= fit.apply(t_dev) - 1e-12)  # never ahead of a reception
    # a least-squares line would be biased by the mean latency
    ls = np.polyfit(t_dev, t_rx, 1)
    assert ls[1] - (offset + 0.001) > 0.003
    assert fit.jitter_s == pytest.approx(np.sqrt(np.mean((latency - 0.001) ** 2)), rel=0.1)


def test_gaps_and_reversals_are_counted():
    t_dev = np.concatenate([np.arange(0, 1, 0.01), np.arange(1.5, 2, 0.01), [1.9]])
    fit = timebase.fit_clock(t_dev, t_dev + 0.002)
    assert fit.gaps == 1
    assert fit.reversals == 1


def test_original_interpolation():
    t = timebase.original_sync(np.array([1.5]), np.array([1.0, 2.0]), np.array([10.0, 10.9]))
    assert t[0] == pytest.approx(10.45)


@pytest.mark.parametrize("seed", range(20))
def test_clock_fit_is_the_least_latency_line_of_a_linear_program(seed):
    # An independent reference for the lower-envelope fit: the line t_rx >= a + b t_dev with
    # the least summed latency is a linear program (minimise sum(y) - n a - b sum(x) subject
    # to a + b x_i <= y_i), solved here by scipy's HiGHS. 1 Hz GPS-like receptions with
    # latency of tens of ms are where a wrong hull edge showed (46 ms errors).
    from scipy.optimize import linprog

    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 40))
    t_dev = np.sort(rng.uniform(0, 60, n))
    t_rx = 3.0 + (1 + 50e-6) * t_dev + rng.exponential(0.03, n) + 0.002
    fit = timebase.fit_clock(t_dev, t_rx)
    lp = linprog(c=[-n, -t_dev.sum()], A_ub=np.column_stack([np.ones(n), t_dev]), b_ub=t_rx,
                 bounds=[(None, None), (None, None)], method="highs")
    assert lp.success
    a, b = lp.x
    ours = np.sum(t_rx - fit.apply(t_dev))
    best = np.sum(t_rx - (a + b * t_dev))
    assert np.all(t_rx - fit.apply(t_dev) >= -1e-9)  # never ahead of a reception
    assert ours == pytest.approx(best, abs=1e-9 * n)  # the same optimum (maybe another edge)


def _imu_across_a_gap(rng, gap_s=3.0, spikes=0):
    """134 Hz packets with a down-counting 16-bit timer (0.79 us ticks: wraps every 51.8 ms),
    ``gap_s`` of them lost in the middle; returns (decoder t_dev, t_rx, true session t)."""
    from ns1002_plugins.instruments._binframe import Timer16

    tick = 0.79e-6
    t_true = np.arange(0, 20, 1 / 134)
    t_true = t_true[(t_true < 8.0) | (t_true > 8.0 + gap_s)]
    drift, offset = 60e-6, 5.0
    ticks = np.mod(40000 - np.floor(t_true * (1 + drift) / tick), 65536).astype(np.uint16)
    total, _ = Timer16(down=True)(ticks)
    latency = 0.001 + rng.exponential(0.002, t_true.size)
    latency[rng.choice(t_true.size, spikes, replace=False)] += 0.04  # 40 ms OS hiccups
    return total * tick, offset + t_true + latency, offset + t_true + 0.001


def test_a_3s_gap_keeps_its_wraps_and_the_times_after_it():
    t_dev, t_rx, t_true = _imu_across_a_gap(np.random.default_rng(1))
    # the decoder alone loses the gap's whole wraps: device time 3 s short by ~58 wraps
    assert np.max(np.diff(t_dev)) < 0.052
    t_s, t_dev_fixed, fit = timebase.sync_clock(t_dev, t_rx, wrap_s=65536 * 0.79e-6)
    # the minimum latency (1 ms) is the envelope: +-0.5 ms is the exponential's low tail
    # and the drift over a piece
    assert np.max(np.abs(t_s - t_true)) < 0.5e-3
    assert fit.gaps == 1 and fit.pieces == 2
    (t_gap, length), = fit.gap_list
    # from the last packet before the cut to the first after it: 3 s plus up to 2 periods
    assert 3.0 < length < 3.0 + 2 / 134 and t_gap == pytest.approx(5.0 + 8.0, abs=0.01)
    assert np.max(np.diff(t_dev_fixed)) == pytest.approx(length, abs=1e-3)


def test_latency_spikes_add_no_wraps():
    t_dev, t_rx, t_true = _imu_across_a_gap(np.random.default_rng(2), spikes=40)
    t_s, t_dev_fixed, fit = timebase.sync_clock(t_dev, t_rx, wrap_s=65536 * 0.79e-6)
    np.testing.assert_allclose(np.diff(t_dev_fixed)[np.diff(t_dev_fixed) < 1],
                               np.diff(t_dev)[np.diff(t_dev_fixed) < 1])
    assert np.max(np.abs(t_s - t_true)) < 0.5e-3 and fit.gaps == 1


def test_a_loaded_host_reading_late_bursts_adds_no_wraps():
    # seen in `ns1002 record` at load 9: the reader stalled 40 ms three times in a row, so the
    # records after each stall arrived 40-77 ms late together; rounding the envelope's jump
    # (>= 40 ms, over half the 51.8 ms wrap) to the nearest wrap added one, and every record
    # after it was timed 51.8 ms late against the ones before
    t_dev, t_rx, t_true = _imu_across_a_gap(np.random.default_rng(3))
    i = int(np.searchsorted(t_true, 5.0 + 12.0))  # after the gap
    for s in range(3):  # three 6-record bursts, each read 40 ms after its last record
        j = i + 6 * s
        t_rx[j:j + 6] = t_true[j + 5] + 0.040 + np.arange(6) * 1e-5  # t_true: session time
    t_s, _, fit = timebase.sync_clock(t_dev, t_rx, wrap_s=65536 * 0.79e-6)
    assert np.max(np.abs(t_s - t_true)) < 0.5e-3
    assert fit.gaps == 1  # the 3 s cable pull only


def test_one_line_over_a_gap_was_the_old_mistake():
    # the single fit over the decoder's device time: seconds off after the gap
    t_dev, t_rx, t_true = _imu_across_a_gap(np.random.default_rng(1))
    fit = timebase.fit_clock(t_dev, t_rx)
    assert np.max(np.abs(fit.apply(t_dev) - t_true)) > 0.5


def test_without_a_device_time_the_reception_times_are_kept():
    t_rx = np.arange(10.0)
    t_s, _, fit = timebase.sync_clock(np.full(10, np.nan), t_rx)
    np.testing.assert_array_equal(t_s, t_rx)
    assert fit.method == "reception"


def test_a_reset_device_clock_is_fitted_per_piece(caplog):
    # the device restarts its clock at a reconnect: each piece on its own envelope
    t = np.arange(0, 30, 0.01)
    t_dev = np.where(t < 15, t, t - 15 + 1000.0)
    t_rx = t + 0.002
    t_s, _, fit = timebase.sync_clock(t_dev, t_rx, reconnects_s=np.array([15.0]))
    np.testing.assert_allclose(t_s, t_rx, atol=1e-9)
    assert fit.pieces == 2 and "implausible" not in caplog.text


def test_an_implausible_fit_is_warned(caplog):
    t = np.arange(0, 30, 0.01)
    timebase.sync_clock(t * 1.01, t, name="imu.inertial")  # 1 % fast: no crystal
    assert "imu.inertial: implausible clock fit (drift -9901 ppm" in caplog.text


def test_a_device_clock_stepping_back_splits_the_fit(caplog):
    # a replay that loops its GPS: UTC steps back 30 s mid-stream; reception goes on
    t_rx = np.arange(0, 60, 1.0) + 0.05
    t_dev = np.where(t_rx < 30, t_rx, t_rx - 30) + 1000.0
    t_s, _, fit = timebase.sync_clock(t_dev, t_rx, name="gps.grid")
    assert np.all(np.diff(t_s) > 0)  # one line would put the second half 30 s back
    np.testing.assert_allclose(t_s, t_rx, atol=1e-9)
    assert fit.pieces == 2 and "gps.grid: the device clock steps 1 time" in caplog.text


# --- edges found by mutation testing (tools/mutation.py, docs/testing.md) -----------------

def test_a_record_ending_after_the_last_stamped_chunk_takes_the_last_stamp():
    # bytes 37-40 were read but their chunk's stamp is missing (a recording cut mid-read):
    # the latest stamp there is is the best reception time, not an index error
    t = timebase.reception_times(np.array([18, 40]), np.array([0.5, 1.0]),
                                 np.array([18, 36]), None)
    np.testing.assert_array_equal(t, [0.5, 1.0])


@pytest.mark.parametrize(("step_at", "pieces"), [(40, 2), (41, 1)])
def test_a_piece_of_min_points_records_stands_alone_and_one_fewer_joins(step_at, pieces):
    # 60 s of a 1 Hz clock stepping back 30 s at record step_at: the last piece has
    # 60 - step_at records; min_points = 20 (the default) keeps 20 apart and joins 19
    t_rx = np.arange(0, 60, 1.0) + 0.05
    t_dev = np.where(np.arange(60) < step_at, t_rx, t_rx - 30) + 1000.0
    _, _, fit = timebase.sync_clock(t_dev, t_rx, name="gps.grid")
    assert fit.pieces == pieces


def test_clock_fit_problems_name_each_gap_and_the_pieces():
    fit = timebase.ClockFit(0.0, 0.0, 1e-4, 1e-3, 100, gaps=6, reversals=1,
                            gap_list=tuple((10.0 * i + 100.0, 0.5 + i) for i in range(6)),
                            pieces=8)
    gaps, back = fit.problems(t0_s=100.0)
    assert gaps.startswith("6 gaps in the data (0.50 s at t=0.0 s, 1.50 s at t=10.0 s")
    assert "5.50 s" not in gaps and gaps.count(" at t=") == 5 and ", ...)" in gaps
    assert gaps.endswith("fitted in 8 pieces") and "steps back 1 times" in back
    assert timebase.ClockFit(0.0, 0.0, 1e-4, 1e-3, 100).problems() == []


def test_a_single_record_sits_on_its_envelope():
    # one record: the offset is its latency-free time difference, and nothing lies above
    # the envelope: jitter and latency are zero, never negative
    fit = timebase.fit_clock(np.array([5.0]), np.array([7.25]))
    assert (fit.offset_s, fit.drift, fit.jitter_s, fit.latency_p99_s, fit.n) == (
        2.25, 0.0, 0.0, 0.0, 1)


def test_a_short_piece_takes_the_long_pieces_drift():
    # a clock 100 ppm slow: 60 s, then a reconnect and 5 s more (shorter than min_span_s =
    # 10 s) with the device clock restarted and a latency creeping up by 2 ms (a loaded
    # host). The short piece's own envelope would follow that creep (drift 5e-4); with the
    # long piece's drift its times are the true ones (the latency minimum is at its start)
    rng = np.random.default_rng(3)
    drift = 1e-4
    t1 = np.arange(0.0, 60.0, 0.01)
    lat1 = rng.uniform(0.0, 3e-3, len(t1))
    lat1[::50] = 0.0  # the envelope's support: some packets arrive without delay
    t2 = np.arange(62.0, 67.0, 0.01)
    t_true = np.concatenate([t1, t2])
    t_dev = np.concatenate([t1, 1000.0 + (t2 - 62.0)]) / (1 + drift)
    t_rx = t_true + np.concatenate([lat1, 2e-3 * (t2 - 62.0) / 5.0])
    t_s, _, fit = timebase.sync_clock(t_dev, t_rx, reconnects_s=np.array([61.0]))
    assert fit.pieces == 2 and fit.drift == pytest.approx(drift, abs=1e-9)
    np.testing.assert_allclose(t_s, t_true, rtol=0, atol=1e-6)


def test_a_device_clock_stepping_back_less_than_the_cut_splits_the_fit():
    # 10 Hz, the device clock steps back 0.5 s at 30 s: the device difference there is
    # 0.1 - 0.5 = -0.4 s, within cut_s (1 s) of the reception's 0.1 s, so only "dx < 0"
    # marks it; one line would put the second half 0.5 s early and reverse time at the step
    t_rx = np.arange(0, 600) * 0.1 + 0.05
    t_dev = np.where(t_rx < 30, t_rx, t_rx - 0.5) + 1000.0
    t_s, _, fit = timebase.sync_clock(t_dev, t_rx, name="gps.grid")
    assert fit.pieces == 2
    assert np.all(np.diff(t_s) > 0)
    # each piece on its own latency-free envelope: the reception times to round-off
    np.testing.assert_allclose(t_s, t_rx, atol=1e-9)


def test_a_stuck_device_clock_and_no_record_give_an_offset_only_fit():
    # a device clock that never advances (five records stamped 3.0 s) gives no drift to
    # fit: the offset is the least reception - device difference (4.1 - 3.0), drift 0;
    # no record at all gives the empty fit, not an error
    fit = timebase.fit_clock(np.full(5, 3.0), np.array([4.3, 4.2, 4.1, 4.5, 4.4]))
    assert (fit.drift, fit.n) == (0.0, 5)
    assert fit.offset_s == pytest.approx(1.1, abs=1e-12)
    empty = timebase.fit_clock(np.zeros(0), np.zeros(0))
    assert (empty.offset_s, empty.drift, empty.n) == (0.0, 0.0, 0)


def test_a_reconnect_outside_the_records_starts_no_piece():
    # reconnects before the first and after the last of 400 records (10 Hz) have no record
    # after them to start a piece; with min_points=0 no empty piece would be merged away
    t_rx = np.arange(400) * 0.1 + 0.05
    t_s, _, fit = timebase.sync_clock(t_rx + 1000.0, t_rx, min_points=0,
                                      reconnects_s=np.array([-1.0, 45.0]))
    assert fit.pieces == 1 and fit.method == "lower-envelope"
    np.testing.assert_allclose(t_s, t_rx, atol=1e-9)


def test_a_wrap_hidden_right_after_the_first_record_is_restored():
    # a 65.536 s timer (1 ms ticks); the first record, then 70 s of silence, then 10 Hz:
    # the decoder sees 70 mod 65.536 = 4.464 s, the reception 70 s, 1 ms latency each. The
    # window before the step is the first record alone: one whole wrap is restored.
    wrap = 65.536
    t_true = np.concatenate([[0.0], 70.0 + 0.1 * np.arange(50)])
    t_dev = np.concatenate([[0.0], 70.0 - wrap + 0.1 * np.arange(50)])
    fixed = timebase.resolve_wraps(t_dev, t_true + 0.001, wrap)
    np.testing.assert_allclose(fixed, t_true, atol=1e-9)


def test_a_long_record_of_an_odd_length_is_fitted_over_its_block_minima():
    # 40001 records (over 20000: the hull runs over block minima, blocks of 2, one record
    # left over): 100 Hz, clock 50 ppm fast, offset 5 s, latency 1 ms at every 1000th record
    # and 1-3 ms elsewhere. The least-latency line passes through the 1 ms records: offset
    # 5.001 s and drift 50 ppm to round-off of ~1e-12 s on 400 s
    k = np.arange(40001)
    t_dev = k * 0.01
    latency = np.where(k % 1000 == 0, 0.001, 0.001 + 0.002 * ((k * 7919) % 1000 + 1) / 1000)
    t_rx = 5.0 + (1 + 50e-6) * t_dev + latency
    fit = timebase.fit_clock(t_dev, t_rx)
    assert fit.offset_s == pytest.approx(5.001, abs=1e-9)
    assert fit.drift == pytest.approx(50e-6, abs=1e-11)


def test_a_tiny_last_piece_joins_the_one_before_it():
    # pieces 0-40, 40-80, 80-95 with min_points = 20: the last (15 records) joins the one
    # before it, 40-95; the others stand
    np.testing.assert_array_equal(timebase._merge_tiny(np.array([0, 40, 80, 95]), 20),
                                  [0, 40, 95])


@pytest.mark.parametrize(("gaps", "more"), [(5, False), (6, True)])
def test_the_gap_report_lists_five_gaps_and_marks_more(gaps, more):
    # (seed 26.) the first five gaps are listed; ", ..." says there are more than five
    fit = timebase.ClockFit(0.0, 0.0, 0.0, 0.0, 100, gaps=gaps, pieces=gaps + 1,
                            gap_list=tuple((10.0 * k, 1.5) for k in range(gaps)))
    (text,) = fit.problems()
    assert text.count(" s at t=") == 5
    assert (", ..." in text) == more


def test_a_reception_dropped_by_the_block_minima_still_lowers_the_line():
    # (seed 27.) 40001 records from device time 0 (over 20000: the hull runs over block
    # minima, blocks of 2), clock 50 ppm fast, offset 5 s; latency 1 ms at the first and the
    # last record, 3 ms elsewhere but for records 20000 and 20001 (200 s): 1 ms + 0.1 us and
    # 1 ms - 0.2 us. A block keeps its record of smaller t_rx - t_dev: the second's is
    # 10 ms x 50 ppm - 0.3 us = 0.2 us larger, so it is dropped. The hull of the kept records
    # is the chord of the first and the last (every other one 0.1 us or more above it),
    # offset 5.001 s; the dropped record lies 0.2 us below that line, so the line comes down
    # 0.2 us to keep every reception at or after it: offset 5.001 s - 0.2 us, drift 50 ppm.
    # Round-off on 400 s is ~1e-13 s, far under the 1e-9 s asked and the 0.2 us tested.
    k = np.arange(40001)
    t_dev = k * 0.01
    latency = np.full(k.size, 0.003)
    latency[[0, -1]] = 0.001
    latency[20000], latency[20001] = 0.001 + 1e-7, 0.001 - 2e-7
    t_rx = 5.0 + (1 + 50e-6) * t_dev + latency
    fit = timebase.fit_clock(t_dev, t_rx)
    assert fit.offset_s == pytest.approx(5.001 - 2e-7, abs=1e-9)
    assert fit.drift == pytest.approx(50e-6, abs=1e-12)
    assert np.min(t_rx - fit.apply(t_dev)) == pytest.approx(0.0, abs=1e-9)


# --- sample 8's survivors (seed 28; tools/mutation.py, docs/testing.md) --------------------

def test_a_record_without_a_reception_time_is_left_out_of_the_fit():
    # 100 records at 10 Hz, clock 50 ppm fast, offset 2 s, latency 1 ms, one reception lost
    # (NaN): the fit is over the other 99, so the line of the 1 ms receptions, offset
    # 2.001 s and drift 50 ppm, no jitter (round-off on 10 s: ~1e-15 s, asked 1e-12 s)
    t_dev = np.arange(100) * 0.1
    t_rx = 2.0 + (1 + 50e-6) * t_dev + 0.001
    t_rx[37] = np.nan
    fit = timebase.fit_clock(t_dev, t_rx)
    assert fit.n == 99
    assert fit.offset_s == pytest.approx(2.001, abs=1e-12)
    assert fit.drift == pytest.approx(50e-6, abs=1e-12)
    assert fit.jitter_s == pytest.approx(0.0, abs=1e-12)


def test_the_least_latency_after_a_hidden_wrap_is_read_up_to_the_windows_last_record():
    # 100 Hz records, 3 s lost after record 99: the decoder's device time misses the 57
    # whole wraps of the gap (3 s / 51.8 ms = 57.9). After it the reader stalls: records
    # 100-162 arrive 0.95 wrap (49 ms) late, record 163 on time (1 ms), the 64th record after
    # the step, the last of the window of 64. The least latency after the step is that
    # record's, so the jump of min(t_rx - t_dev) is 57 wraps (+ 0.1 wrap tol, rounded down),
    # not 57.95 + 0.1 (58): the device time is restored exactly (round-off ~1e-15 s)
    wrap = 65536 * 0.79e-6
    r = np.arange(200)
    t_true = np.where(r < 100, 0.01 * r, 3.0 + 0.01 * r)
    t_dev = t_true - np.where(r < 100, 0, 57) * wrap
    late = np.where((r >= 100) & (r <= 162), 0.95 * wrap, 0.0)
    fixed = timebase.resolve_wraps(t_dev, t_true + 0.001 + late, wrap, window=64)
    np.testing.assert_allclose(fixed, t_true, rtol=0, atol=1e-9)


# --- sample 12's survivors (seed 32; tools/mutation.py, docs/testing.md) -------------------

def test_a_device_clock_jumping_ahead_twice_is_fitted_in_three_pieces_and_warned(caplog):
    # 10 Hz for 60 s, reception steady; the device clock jumps 5 s ahead at 20 s and again at
    # 40 s (a GPS re-acquiring): the device step there is 5.1 s against the reception's 0.1 s,
    # 5 s more than cut_s (1 s), the only rule that marks a step forward without a pause. Each
    # of the three 20 s pieces on its own latency-free envelope gives the reception times to
    # round-off; one line over all would be seconds off. Two steps: "2 times", plural
    t_rx = np.arange(600) * 0.1 + 0.05
    t_dev = t_rx + 5.0 * (t_rx > 20.0) + 5.0 * (t_rx > 40.0) + 1000.0
    t_s, _, fit = timebase.sync_clock(t_dev, t_rx, name="gps.grid")
    assert fit.pieces == 3
    np.testing.assert_allclose(t_s, t_rx, rtol=0, atol=1e-9)
    assert "gps.grid: the device clock steps 2 times (back" in caplog.text


def test_a_reconnect_alone_starts_a_new_piece():
    # 10 Hz for 60 s, no reception pause; the recorder reconnects at 30.02 s, where the
    # device clock's offset moves 0.5 s ahead (less than cut_s, so only the reconnect marks
    # it): the first record received after it (30.05 s, index 300) starts a second piece,
    # each piece on its own envelope, so the times are the reception times to round-off;
    # one line over both would put one half up to 0.25 s off
    t_rx = np.arange(600) * 0.1 + 0.05
    t_dev = t_rx + 0.5 * (t_rx > 30.0) + 1000.0
    t_s, _, fit = timebase.sync_clock(t_dev, t_rx, reconnects_s=np.array([30.02]))
    assert fit.pieces == 2
    np.testing.assert_allclose(t_s, t_rx, rtol=0, atol=1e-9)


# --- sample 13's survivors (seed 33; tools/mutation.py, docs/testing.md) -------------------

def test_a_stream_of_fewer_than_min_points_records_is_fitted_as_one_piece():
    # ten records at 1 Hz (fewer than min_points = 20, the default): no piece can stand, so
    # the whole stream is one piece, not none. Its span (9 s) is under min_span_s (10 s), so
    # it takes no drift and only its offset: the least reception - device difference, the
    # 1 ms of record 3 (others 2-5 ms late), so t_s = t_dev - 1000 + 0.05 + 0.001
    k = np.arange(10.0)
    latency = np.array([3, 2, 4, 1, 5, 2, 3, 4, 2, 3]) * 1e-3
    t_dev = 1000.0 + k
    t_s, _, fit = timebase.sync_clock(t_dev, k + 0.05 + latency)
    assert (fit.pieces, fit.n) == (1, 10)
    np.testing.assert_allclose(t_s, k + 0.051, rtol=0, atol=1e-9)
    # the piece edges themselves: a cut at 4 of 10 records is merged away, one piece is kept
    np.testing.assert_array_equal(timebase._merge_tiny(np.array([0, 4, 10]), 20), [0, 10])
    np.testing.assert_array_equal(timebase._merge_tiny(np.array([0, 10]), 20), [0, 10])


def test_a_fit_without_stats_is_the_same_line_with_zero_jitter_and_latency():
    # 100 records at 10 Hz, clock 50 ppm fast, offset 2 s; every third record (k % 3 == 0,
    # 34 of them) 1 ms late, the other 66 3 ms: the envelope is the line of the 1 ms ones,
    # offset 2.001 s, drift 50 ppm. With stats the jitter is the RMS of the 2 ms excess,
    # 2 ms x sqrt(66 / 100), and the 99th percentile is 2 ms; without stats (sync_clock's
    # per-piece fits) both are 0, as the docstring says, and the line is the same
    k = np.arange(100)
    t_dev = k * 0.1
    t_rx = 2.0 + (1 + 50e-6) * t_dev + np.where(k % 3 == 0, 0.001, 0.003)
    full = timebase.fit_clock(t_dev, t_rx)
    bare = timebase.fit_clock(t_dev, t_rx, stats=False)
    for fit in (full, bare):
        assert fit.offset_s == pytest.approx(2.001, abs=1e-12)
        assert fit.drift == pytest.approx(50e-6, abs=1e-12)
        assert fit.n == 100
    assert full.jitter_s == pytest.approx(0.002 * np.sqrt(0.66), abs=1e-12)
    assert full.latency_p99_s == pytest.approx(0.002, abs=1e-12)
    assert (bare.jitter_s, bare.latency_p99_s) == (0.0, 0.0)


def test_a_lost_record_is_a_gap_at_the_default_gap_factor_and_a_late_one_is_not():
    # 10 Hz for 60 s, 1 ms latency; one record lost after 20 s (a device step of 0.2 s, two
    # periods), two after 40 s (0.3 s), and the record of 50 s sent 0.04 s late (device and
    # reception steps of 0.14 and 0.06 s). A gap is a step above gap_factor = 1.5 periods (the
    # default, as the IMU400CC decoder's documented one, docs/instruments/imu400cc.md, so a
    # single lost packet counts in both): 0.2 and 0.3 s are gaps, 0.14 s is not; no step
    # reaches cut_s, so one piece, and the gap lengths are the device steps
    t = np.round(np.arange(600) * 0.1, 10)
    t = t[(t != 20.1) & (t != 40.1) & (t != 40.2)]
    t = t + np.where(t == 50.0, 0.04, 0.0)
    t_dev = t + 1000.0
    _, _, fit = timebase.sync_clock(t_dev, t + 0.001)
    assert (fit.gaps, fit.pieces) == (2, 1)
    np.testing.assert_allclose([d for _, d in fit.gap_list], [0.2, 0.3], rtol=0, atol=1e-6)
    np.testing.assert_allclose([s for s, _ in fit.gap_list], [20.001, 40.001], rtol=0,
                               atol=1e-6)
    assert timebase.fit_clock(t_dev, t + 0.001).gaps == 2


def test_the_wraps_across_a_gap_are_read_on_the_records_next_to_it_not_the_whole_run():
    # (seed 34.) a device clock 100 ppm slow against the host (x = 0.9999 t), a 0.5 s timer,
    # 10 Hz for 5000 s, then a 5.05 s gap and 10 s more; 1 ms latency throughout. Over the
    # run the offset t_rx - t_dev grows by 0.5 s, one whole wrap: only the window of
    # records next to the gap (64 each side) gives the offset's jump across it, 5.05e-4 s,
    # so the 10 wraps hidden in it (0.9999 x 5.05 = 5.0495 s, seen as 0.0495 s) are restored
    # and not 11
    wrap = 0.5
    t = np.concatenate([0.1 * np.arange(50_000), 5000.0 - 0.1 + 5.05 + 0.1 * np.arange(100)])
    x_true = 0.9999 * t
    seen = np.concatenate([[0.0], np.cumsum(np.diff(x_true) % wrap)])  # < a wrap a step
    fixed = timebase.resolve_wraps(seen, t + 0.001, wrap, window=64)
    np.testing.assert_allclose(fixed, x_true, rtol=0, atol=1e-6)
