"""dr_ak with a speed log as its distance (a velocity input), batch and live."""

from __future__ import annotations

import numpy as np

from ns1002_core.interfaces import Context, Mounting, Site, StreamInput
from ns1002_plugins.instruments.nmea_log import NmeaLog
from ns1002_plugins.positioning.dr_ak import DrAk, DrAkOptions, speed_distance


def _ctx():
    t = np.arange(0.0, 20.01, 0.5)
    n = len(t)
    speed = np.where(t < 10, 2.0, 1.0)  # 2 m/s for 10 s, then 1 m/s
    vel = np.zeros((n, 3))
    vel[:, 0] = speed
    log = NmeaLog()
    heading = StreamInput("c.heading", log.stream("heading"),
                          {"t_s": t, "heading_rad": np.full(n, np.pi / 2)}, Mounting(), "x")
    water = StreamInput("l.water_speed", log.stream("water_speed"),
                        {"t_s": t, "vel_body_mps": vel}, Mounting(), "x")
    return Context(inputs={"heading": [heading], "distance": [water]}, site=Site())


def test_speed_distance_is_the_trapezoid():
    t = np.array([0.0, 1.0, 3.0])
    v = np.array([[1.0, 0, 0], [3.0, 0, 0], [3.0, 4.0, 0]])  # |v| = 1, 3, 5
    np.testing.assert_allclose(speed_distance(t, v), [0.0, 2.0, 10.0])


def test_speed_log_dead_reckoning_batch_and_live():
    ctx = _ctx()
    track = DrAk(DrAkOptions()).compute(ctx)
    # east: 2 m/s up to the 9.5 s sample (19 m), the 9.5-10 s step at the mean 1.5 m/s
    # (0.75 m), 1 m/s to 20 s (10 m)
    np.testing.assert_allclose(track.enu_m[-1], [29.75, 0.0, 0.0], atol=1e-9)
    live = DrAk(DrAkOptions()).live(ctx)
    recs = ctx.inputs["distance"][0].records
    head = ctx.inputs["heading"][0].records
    out = []
    for a, b in ((0, 7), (7, 20), (20, len(recs["t_s"]))):  # batches as they arrive
        live.update("c.heading", {k: v[a:b] for k, v in head.items()})
        tr = live.update("l.water_speed", {k: v[a:b] for k, v in recs.items()})
        if tr is not None:
            out.append(tr.enu_m)
    tr = live.finish()
    if tr is not None:
        out.append(tr.enu_m)
    np.testing.assert_allclose(np.concatenate(out)[-1], track.enu_m[-1], atol=1e-9)


def test_a_speed_record_without_a_speed_or_time_is_skipped_not_spread():
    # (seed 32.) |v| = 1, NaN, 1, 3 m/s at 0, 1, 2, 3 s: the NaN record gets no distance and
    # the trapezoid runs over the others, 0-2 s at 1 m/s (2 m), 2-3 s at the mean 2 m/s (2 m
    # more); likewise a record without a time (NaN at 1 s) is skipped: 0, NaN, 2 m
    t = np.array([0.0, 1.0, 2.0, 3.0])
    v = np.array([[1.0, 0, 0], [np.nan, 0, 0], [0, 1.0, 0], [3.0, 0, 0]])
    np.testing.assert_allclose(speed_distance(t, v), [0.0, np.nan, 2.0, 4.0])
    np.testing.assert_allclose(speed_distance(np.array([0.0, np.nan, 2.0]), np.tile(
        [1.0, 0, 0], (3, 1))), [0.0, np.nan, 2.0])
