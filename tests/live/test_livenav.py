"""The live (causal) forms give the batch numbers: records fed in the order they were received,
chunk by chunk, through LiveNavigator and the plugins' live forms."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ns1002_core.errors import SpecError
from ns1002_core.live.livenav import LiveNavigator, concat_tracks, live_options
from ns1002_core.pipeline import run
from ns1002_core.sim.record import simulate
from ns1002_core.sim.scenario import parse_scenario
from ns1002_core.spec import load_spec
from ns1002_core.streams import concat, select
from ns1002_core.track import Track

SCENARIO = """
name = "LiveTurn"
description = "4 s standstill, 6 m, right turn, 3 m"
seed = 11
route = [{go = 6.0, speed_mps = 1.0}, {turn = 90.0, rate_dps = 30.0}, {go = 3.0, speed_mps = 1.0}]

[site]
crs = "EPSG:25832"
start_e_m = 559000.0
start_n_m = 6319500.0
start_heading_deg = 90.0
# live equals batch is the point here, not the alignment: the operator types in the heading,
# without error, as the simulator used to hand it out
typed_heading = true
typed_heading_sigma_deg = 0.0

[motion]
static_s = 4.0
end_s = 1.0

[instruments.imu]
plugin = "imu400cc"

[instruments.compass]
plugin = "azimuth1000"

[instruments.gps]
plugin = "gps500"
"""

SPEC = """
version = 1
[session]
name = "live"
[instruments.imu]
plugin = "imu400cc"
[instruments.compass]
plugin = "azimuth1000"
[instruments.gps]
plugin = "gps500"
[calibration.imu_bias]
plugin = "imu_static"
inputs = ["imu.inertial"]
options = { min_duration_s = 2.0 }
[sources.dr_imu]
plugin = "dr_imu"
inputs = ["imu.inertial"]
calibration = ["imu_bias"]
options = { attitude_update = "first_order", decimate = 3 }
[sources.dr_ak]
plugin = "dr_ak"
inputs = ["compass.heading", "gps.grid"]
calibration = ["imu_bias"]
[filters.kalman]
plugin = "kalman"
inputs = ["dr_imu", "dr_ak"]
options = { method = 1 }
"""


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("livenav")
    session = folder / "turn.h5"
    simulate(parse_scenario(SCENARIO), session, seed=11)
    (folder / "spec.toml").write_text(SPEC)
    return run(load_spec(folder / "spec.toml"), session, progress=False)


def chunks(result, t_from: float = -math.inf):
    """The decoded records cut at their reception times, in reception order (each stream's
    records stay in time order)."""
    items = []
    for ref, si in result.streams.items():
        r = si.records
        if not len(r["t_s"]):
            continue
        t_rx = np.maximum.accumulate(r["t_rx_s"])
        cuts = [0, *(np.flatnonzero(np.diff(t_rx) > 0) + 1), len(t_rx)]
        for a, b in itertools.pairwise(cuts):
            part = select({k: v[a:b] for k, v in r.items()}, r["t_s"][a:b] >= t_from)
            if len(part["t_s"]):
                items.append((float(t_rx[a]), *ref.split("."), part))
    items.sort(key=lambda x: x[0])
    return items


def feed_all(nav, items):
    """Feed, keeping every live step's output."""
    got = {n: [] for n in nav.steps}
    for t, inst, stream, recs in items:
        if not nav.started:
            nav.feed(inst, {stream: recs}, t)
            continue
        produced = [(f"{inst}.{stream}", recs)]
        for name, entry in nav.steps.items():
            for ref, value in list(produced):
                if ref in entry.inputs:
                    out = nav.live[name].update(ref, value)
                    if out is not None and len(out):
                        produced.append((name, out))
                        got[name].append(out)
    return {n: concat_tracks(v) for n, v in got.items() if v}


def test_live_sources_equal_batch(batch):
    # the batch calibration, records from its end on: batch sources start there too
    t1 = float(batch.calibration["imu_bias"]["t1_s"])
    nav = LiveNavigator(batch.spec, calibration=batch.calibration)
    live = feed_all(nav, chunks(batch, t1))
    for name in ("dr_imu", "dr_ak"):
        a, b = live[name], batch.tracks[name]
        assert len(a) == len(b), name
        np.testing.assert_array_equal(a.t_s, b.t_s)
        # the same equations on the same samples; only summation order differs (sequential
        # adds live, cumsum in batch): rounding of 6e6 m coordinates, ~1e-9 m
        np.testing.assert_allclose(a.enu_m, b.enu_m, rtol=0, atol=1e-8)
        np.testing.assert_allclose(a.cov_enu_m2, b.cov_enu_m2, rtol=1e-9, atol=1e-15)
    assert len(live["dr_ak"]) >= 8  # ~1 Hz GPS over the drive


def test_live_kalman_state_equals_batch_and_emits_each_epoch_once(batch):
    t1 = float(batch.calibration["imu_bias"]["t1_s"])
    nav = LiveNavigator(batch.spec, calibration=batch.calibration)
    live = feed_all(nav, chunks(batch, t1))
    kf = nav.live["kalman"]
    fused = batch.fused["kalman"].filtered
    # after reprocessing the late DR-AK epochs, the kept history is batch's forward pass
    t, x, p = kf.state()
    k = np.searchsorted(fused.t_s, t)
    np.testing.assert_array_equal(fused.t_s[k], t)
    np.testing.assert_allclose(x[:, :2], fused.enu_m[k, :2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(p[:, :2, :2], fused.cov_enu_m2[k, :2, :2], rtol=1e-9,
                               atol=1e-15)
    # the emitted (causal) track: every epoch once, in order; those filtered before a late
    # GPS fix came differ from batch, by at most what the fix corrects (DR-IMU drift in
    # the ~0.1 s a fix is late), the others are batch's
    out = live["kalman"]
    assert np.all(np.diff(out.t_s) > 0) and len(out) >= len(batch.tracks["dr_imu"]) - 1
    k = np.searchsorted(fused.t_s, out.t_s)
    d = np.hypot(*(fused.enu_m[k, :2] - out.enu_m[:, :2]).T)
    assert np.median(d) < 1e-6 and np.max(d) < 1.0


def test_kalman_fed_in_time_order_is_the_batch_pass(batch):
    """Without late observations the live filter's output is batch's, epoch by epoch."""
    spec = batch.spec
    nav = LiveNavigator(spec, calibration=batch.calibration)
    kf = nav.live["kalman"]
    tracks = [batch.tracks["dr_imu"], batch.tracks["dr_ak"]]
    rows = sorted((float(t), j, i) for j, tr in enumerate(tracks) for i, t in enumerate(tr.t_s))
    outs = []
    for _, j, i in rows:
        tr = tracks[j]
        one = Track(tr.t_s[i:i + 1], tr.enu_m[i:i + 1], tr.cov_enu_m2[i:i + 1],
                    producer=tr.producer)
        out = kf.update(("dr_imu", "dr_ak")[j], one)
        if out is not None:
            outs.append(out)
    out, fused = concat_tracks(outs), batch.fused["kalman"].filtered
    np.testing.assert_array_equal(out.t_s, fused.t_s)
    np.testing.assert_allclose(out.enu_m[:, :2], fused.enu_m[:, :2], rtol=0, atol=1e-8)


def test_standstill_at_the_start_calibrates_then_navigates(batch):
    nav = LiveNavigator(batch.spec, options=live_options(batch.spec, standstill_s=3.5))
    assert not nav.started and "calibrating" in nav.status_line()
    items = chunks(batch)
    last, updates, epochs = None, 0, 0
    for t, inst, stream, recs in items[:-60]:
        out = nav.feed(inst, {stream: recs}, t, clock=lambda t=t: t + 0.001)
        last = out if out is not None else last
        updates, epochs = updates + (out is not None), epochs + (len(out) if out else 0)
    # the last 60 packets' IMU records in one chunk: one update of several epochs. The
    # latency figures count updates; each position keeps its own in positions()
    tail = [it for it in items[-60:] if it[1] == "imu"]
    out = nav.feed("imu", {"inertial": concat([it[3] for it in tail])}, tail[-1][0],
                   clock=lambda: tail[-1][0] + 0.001)
    assert len(out) > 5 and nav.latency()["n"] == updates + 1
    assert len(nav.positions()["t_s"]) == epochs + len(out)
    assert nav.started and "imu_bias" in nav.calibration
    cal = nav.calibration["imu_bias"]
    assert 2.0 <= float(cal["t1_s"]) <= 3.6  # from the 3.5 s it waited for
    # biases of 3.5 s against batch's 4 s: equal within their own sigma
    np.testing.assert_allclose(cal["gyro_bias_radps"], batch.calibration["imu_bias"][
        "gyro_bias_radps"], atol=3 * float(np.max(cal["sigma_gyro_bias_radps"])))
    pos = nav.positions()
    assert len(pos["t_s"]) > 100 and np.all(np.diff(pos["t_s"]) > 0)
    np.testing.assert_allclose(pos["latency_s"][np.isfinite(pos["latency_s"])], 0.001,
                               atol=1e-9)
    # 6 m + 3 m (the turn is on the spot): the shown distance sums the filtered steps
    assert 8.0 < nav.distance_m < 11.0
    assert "E=" in nav.status_line() and "latency" in nav.status_line()


def test_the_standstills_records_joined_as_they_come_are_the_records_fed(batch):
    """Before navigation starts the navigator buffers every record (joined every 64
    parts): fed one packet per call (hundreds of parts a stream) or each stream's
    standstill at once (one part), it calibrates on the same records, to the bit, and
    navigates the same."""
    standstill_s = 3.5
    items = chunks(batch)
    t_cut = items[0][0] + standstill_s - 0.5  # before the standstill's end
    before = [it for it in items if it[0] < t_cut]
    after = [it for it in items if it[0] >= t_cut]  # these end it, one by one in both
    joined: dict[tuple[str, str], list] = {}
    for _, inst, stream, recs in before:
        joined.setdefault((inst, stream), []).append(recs)
    assert max(len(v) for v in joined.values()) > 3 * 64  # the joining happens, many times
    navs = []
    for one_by_one in (True, False):
        nav = LiveNavigator(batch.spec, options=live_options(batch.spec,
                                                             standstill_s=standstill_s))
        if one_by_one:
            for t, inst, stream, recs in before:
                nav.feed(inst, {stream: recs}, t)
        else:
            for (inst, stream), parts in joined.items():
                nav.feed(inst, {stream: concat(parts)}, t_cut)
        assert not nav.started
        for t, inst, stream, recs in after:
            nav.feed(inst, {stream: recs}, t)
        assert nav.started
        navs.append(nav)
    a, b = (n.calibration["imu_bias"] for n in navs)
    for key in ("gyro_bias_radps", "accel_bias_mps2", "t1_s"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    pa, pb = (n.positions() for n in navs)
    assert len(pa["t_s"]) > 100
    np.testing.assert_array_equal(pa["enu_m"][-50:], pb["enu_m"][-50:])


def test_navigation_waits_for_a_calibrations_silent_instrument(batch):
    """The IMU sends nothing while the other instruments' records cover the standstill
    (its cable not yet in): the navigator does not calibrate without it, it waits and says
    what for; once the IMU's records come it calibrates on them and navigates."""
    nav = LiveNavigator(batch.spec, options=live_options(batch.spec, standstill_s=3.5))
    items = chunks(batch)
    imu = [it for it in items if it[1] == "imu"]
    for t, inst, stream, recs in items:
        if inst != "imu" and t < items[0][0] + 6.0:
            nav.feed(inst, {stream: recs}, t)
    assert not nav.started
    assert "waiting for imu.inertial (no data yet)" in nav.status_line()
    for t, inst, stream, recs in imu:
        nav.feed(inst, {stream: recs}, t)
    assert nav.started and "gyro_bias_radps" in nav.calibration["imu_bias"].values
    assert "waiting for" not in nav.status_line()


def test_bad_live_table_is_a_spec_error(batch, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SPEC + "[live]\nconfirm_probability = 1.5\nstandstill = 3\n")
    with pytest.raises(SpecError) as err:
        LiveNavigator(load_spec(path))
    msg = str(err.value)
    assert "live.confirm_probability" in msg and "live.standstill" in msg


def test_calibration_from_a_session_starts_at_once(batch, tmp_path):
    """`ns1002 live --use-calibration SESSION`: the calibrations stored by an earlier run
    (as `record --calibration` stores them); a missing one is a clear error."""
    import argparse

    from ns1002_core.errors import UsageError
    from ns1002_core.live.cli import _navigator

    args = argparse.Namespace(use_calibration=str(batch.session_path), boundaries=None)
    nav = _navigator(batch.spec, args)
    assert nav.started
    np.testing.assert_array_equal(nav.calibration["imu_bias"]["gyro_bias_radps"],
                                  batch.calibration["imu_bias"]["gyro_bias_radps"])
    path = tmp_path / "more.toml"
    path.write_text(SPEC.replace("[sources.dr_imu]", "[calibration.other]\nplugin = "
                                 "\"imu_static\"\ninputs = [\"imu.inertial\"]\n"
                                 "[sources.dr_imu]"))
    with pytest.raises(UsageError, match="holds no calibration other"):
        _navigator(load_spec(path), args)


def test_a_source_without_a_live_form_is_left_out_with_a_note(batch, tmp_path, caplog):
    # the example specs' RTK reference (gps_reference) has no causal form: on main the
    # live view stopped at once ("sources.rtk: gps_reference has no live (causal) form")
    spec_path = tmp_path / "spec.toml"
    spec_path.write_text(SPEC + '\n[sources.rtk]\nplugin = "gps_reference"\n'
                                'inputs = ["gps.grid"]\n')
    spec = load_spec(spec_path)
    nav = LiveNavigator(spec, calibration=batch.calibration, site=batch.spec.site)
    for t, inst, stream, recs in chunks(batch):
        nav.feed(inst, {stream: recs}, t)
    nav.finish()
    assert "rtk" in nav.left_out and "rtk" not in nav.steps
    assert "live: sources.rtk left out of the live view" in caplog.text
    assert len(nav.positions()["t_s"]) > 100  # positions throughout


def test_an_imu_dropout_is_shown_in_the_status_line(batch):
    nav = LiveNavigator(batch.spec, calibration=batch.calibration)
    checked = 0
    for t, inst, stream, recs in chunks(batch):
        if inst == "imu" and 6.0 < t < 9.0:  # the cable pulled for 3 s
            continue
        nav.feed(inst, {stream: recs}, t)
        if inst != "imu" and 8.0 < t < 9.0:
            checked += 1
            gap = nav.dropouts()
            assert set(gap) == {"imu.inertial"} and 1.0 <= gap["imu.inertial"] <= 3.0
            assert "NO DATA from imu.inertial for" in nav.status_line()
    assert checked >= 5  # the compass (10 Hz) spoke during the last second of the cut
    assert "imu.inertial" not in nav.dropouts()  # back afterwards


def _fed_with_imu_cut(batch, **live):
    nav = LiveNavigator(batch.spec, calibration=batch.calibration,
                        options=live_options(batch.spec, **live))
    for t, inst, stream, recs in chunks(batch):
        if inst == "imu" and 6.0 < t < 9.0:  # the cable pulled for 3 s mid-drive
            continue
        nav.feed(inst, {stream: recs}, t)
    nav.finish()
    pos = nav.positions()
    assert np.all(np.diff(pos["t_s"]) > 0)  # never back in time
    return nav, pos, np.sqrt(pos["cov_enu_m2"][:, 0, 0] + pos["cov_enu_m2"][:, 1, 1])


def test_an_imu_dropout_coasts_with_a_growing_sigma(batch):
    """DR-IMU shown: its IMU stops, so its view would stand still at the sigma of its last
    epoch. The shown position coasts on the last velocity, the sigma growing by the
    velocity's and an unknown 0.5 m/s^2 ([live] coast_accel_mps2: 0.5 dt^2 / 2 per axis)."""
    nav, pos, sig = _fed_with_imu_cut(batch, output="dr_imu")
    t, c = pos["t_s"], pos["coasting"]
    k = np.flatnonzero(c)
    assert nav.coasted == len(k) >= 8  # ~2 s of coasting (1 s to notice) every 0.2 s
    assert 6.5 < t[k[0]] < 7.5 and 8.5 < t[k[-1]] < 9.5, (t[k[0]], t[k[-1]])
    assert np.all(np.diff(k) == 1) and np.all(np.diff(sig[k]) > 0)  # one coast, growing
    dt = t[k] - t[k[0] - 1]  # from the last epoch of DR-IMU's own
    # E and N each grow by at least (0.5 dt^2 / 2)^2 (plus the velocity's, not bounded here)
    np.testing.assert_array_less(sig[k[0] - 1] ** 2 + 2 * (0.5 * dt**2 / 2) ** 2 * 0.999,
                                 sig[k] ** 2)
    assert (~c[k[-1]:]).sum() > 100  # DR-IMU's own epochs again after it


def test_the_kalman_coasts_between_its_epochs_on_dr_ak(batch):
    """The Kalman goes on with DR-AK's 1 Hz epochs (GPS distance and compass) during the
    cut; between them the view coasts, from the newest epoch the filter computed."""
    nav, pos, sig = _fed_with_imu_cut(batch)
    t, c = pos["t_s"], pos["coasting"]
    assert nav.coasted == c.sum() >= 5
    gap = (t > 7.0) & (t < 9.0)
    assert c[gap].mean() > 0.5
    assert sig[gap].max() > 2 * sig[t < 6.0][-1]


def test_the_coasting_sigma_grows_with_the_filters_velocity_uncertainty(batch):
    """A coast of dt from the Kalman's last epoch moves the position by v dt, so its error by
    e_p + e_v dt + the unknown acceleration's a dt^2 / 2: per axis
    var >= P_pp + P_vv dt^2 + (a dt^2 / 2)^2 (nav.growth.unknown_motion_m2; the cross term
    2 P_pv dt is not in a Track and is left out, which a constant-velocity filter's
    positive P_pv makes conservative). P_vv is the filter's own (its state covariance, not
    the track's column): a track that drops its velocity covariance coasts too confident."""
    nav = LiveNavigator(batch.spec, calibration=batch.calibration)
    a = nav.options.coast_accel_mps2
    checked, ratio = 0, []
    for t, inst, stream, recs in chunks(batch):
        if inst == "imu" and 6.0 < t < 9.0:  # the cable pulled for 3 s mid-drive
            continue
        out = nav.feed(inst, {stream: recs}, t)
        if out is None or nav._t_coast is None:
            continue
        t_ref = float(nav._real.t_s[-1])
        tk, _, pk = nav.live["kalman"].state()
        p = pk[np.flatnonzero(tk == t_ref)[0]]
        dt = float(out.t_s[-1]) - t_ref
        bound = (np.trace(p[:2, :2]) + np.trace(p[2:, 2:]) * dt**2
                 + 2 * (a * dt**2 / 2) ** 2)
        got = np.trace(out.cov_enu_m2[-1][:2, :2])
        assert got >= bound * (1 - 1e-9), (dt, got, bound)
        ratio.append(np.trace(p[2:, 2:]) * dt**2 / bound)
        checked += 1
    assert checked >= 5
    # the velocity's share is no rounding error here: the test would fail without it
    assert max(ratio) > 0.1, ratio
