"""Recording a simulated run: sensor records -> the drivers' encoders -> chunked host
reception -> a session file, exactly as the recorder would have written it.

Serial line: a record leaves the device ``output_delay_s`` after it was sampled, one byte
every ``bits_per_byte / baud`` s, queued behind the previous record when the line is busy.
USB-serial adapter (FTDI-like): bytes are gathered into USB packets of at most
``usb_packet_bytes``; a partly filled packet is sent when the ``latency_timer_s`` window
ends. The host sees each packet ``host_latency_s`` later plus exponential jitter and rare
scheduling spikes; a late packet holds back the ones behind it (reception times never go
backwards). The session clock is the host clock; each device clock drifts against it
(:func:`ns1002_core.nav.sensing.sample_times`).

``/truth`` layout: see ``docs/scenarios.md``.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import zlib
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from ns1002_core.errors import SpecError, UsageError
from ns1002_core.interfaces import Instrument, KnownPoint, Site, StreamOut, known_points_json
from ns1002_core.options import build_options, option
from ns1002_core.sim.scenario import Scenario, _Problems
from ns1002_core.sim.trajectory import Trajectory

log = logging.getLogger(__name__)

TRUTH_SCHEMA = 1


@attrs.frozen
class ReceptionOptions:
    latency_timer_s: float = option(0.016, unit="s",
                                    doc="USB-serial latency timer (FTDI default 16 ms)")
    usb_packet_bytes: int = option(62, unit="byte", doc="Payload of one USB packet (FTDI: 62)",
                                   validator=attrs.validators.ge(1))
    host_latency_s: float = option(0.001, unit="s", doc="USB frame + driver latency")
    jitter_s: float = option(0.0005, unit="s", doc="Mean of the exponential host jitter")
    spike_probability: float = option(0.002, doc="Chance a packet is held up by the scheduler")
    spike_s: float = option(0.03, unit="s", doc="Mean extra delay of a held-up packet")
    baudrate: int = option(0, unit="baud", doc="Line speed; 0 takes the driver's default")
    byte_error_rate: float = option(0.0, doc="Chance per byte of one flipped bit (line noise); "
                                             "0: a clean line",
                                    validator=[attrs.validators.ge(0), attrs.validators.le(1)])


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def _crc(name: str) -> int:
    return zlib.crc32(name.encode())


def receive(ends: np.ndarray, t_emit_s: np.ndarray, byte_time_s: float,
            opts: ReceptionOptions, rng: np.random.Generator, *, block_bytes: int = 1 << 18
            ) -> tuple[np.ndarray, np.ndarray]:
    """Chunk reception times and end offsets (``chunk_t_s``, ``chunk_end``) of a byte stream.

    ends : ndarray, shape (n,), offset after each record (increasing)
    t_emit_s : ndarray, shape (n,), session time each record is ready to send (increasing)

    Works per byte, in blocks of about ``block_bytes`` split where a record opens a new
    latency-timer window (no chunk spans such a split), so memory stays bounded.
    """
    ends = np.asarray(ends, dtype=np.int64)
    if len(ends) == 0:
        return np.zeros(0), np.zeros(0, np.int64)
    length = np.diff(ends, prepend=0)
    bt = byte_time_s
    # line busy: end_i = max_j<=i (emit_j + sum_{k=j..i} L_k bt) = c_i + max_j (emit_j - c_{j-1})
    c = np.cumsum(length) * bt
    rec_end_t = c + np.maximum.accumulate(np.asarray(t_emit_s, float) - (c - length * bt))
    lt = opts.latency_timer_s
    phase = rng.uniform(0, lt) if lt > 0 else 0.0
    first_off = ends - length
    if lt > 0:
        w_first = np.floor((rec_end_t - (length - 1) * bt - phase) / lt)
        w_last = np.floor((rec_end_t - phase) / lt)
        can = np.flatnonzero(w_first[1:] != w_last[:-1]) + 1
    else:
        can = np.arange(1, len(ends))
    targets = np.arange(block_bytes, int(ends[-1]), block_bytes)
    k = np.searchsorted(first_off[can], targets)
    splits = np.unique(np.concatenate([[0], can[k[k < len(can)]], [len(ends)]]))
    t_send, chunk_end = [], []
    for r0, r1 in itertools.pairwise(splits):
        o0, o1 = int(first_off[r0]), int(ends[r1 - 1])
        rec = np.repeat(np.arange(r0, r1), length[r0:r1])
        b = np.arange(o0, o1)
        t_byte = rec_end_t[rec] - (ends[rec] - 1 - b) * bt
        window = np.floor((t_byte - phase) / lt).astype(np.int64) if lt > 0 else b
        new = np.concatenate([[True], window[1:] != window[:-1]])
        first = np.maximum.accumulate(np.where(new, b - o0, 0))
        sub = (b - o0 - first) // opts.usb_packet_bytes
        boundary = new | np.concatenate([[False], sub[1:] != sub[:-1]])
        starts = np.flatnonzero(boundary)
        ce = np.append(starts[1:], len(b))
        last = ce - 1
        full = (ce - starts) == opts.usb_packet_bytes
        t_send.append(np.where(full, t_byte[last], (window[last] + 1) * lt + phase) if lt > 0
                      else t_byte[last])
        chunk_end.append(ce + o0)
    t_send = np.concatenate(t_send)
    n = len(t_send)
    delay = np.full(n, opts.host_latency_s)
    if opts.jitter_s > 0:
        delay += rng.exponential(opts.jitter_s, n)
    if opts.spike_probability > 0:
        delay += (rng.random(n) < opts.spike_probability) * rng.exponential(opts.spike_s, n)
    return np.maximum.accumulate(t_send + delay), np.concatenate(chunk_end).astype(np.int64)


def corrupt(data: bytes, rate: float, rng: np.random.Generator) -> bytes:
    """Flip one random bit in each byte chosen with probability ``rate``."""
    a = np.frombuffer(data, dtype=np.uint8).copy()
    hit = np.flatnonzero(rng.random(len(a)) < rate)
    a[hit] ^= (1 << rng.integers(0, 8, len(hit))).astype(np.uint8)
    return a.tobytes()


def encode_stream(inst: Instrument, stream: str, out: StreamOut, who: str):
    """Records -> (bytes, ends). Only the simulated columns are handed to the encoder, cast
    to the declared dtypes; the driver chooses its own defaults for the rest (e.g. the
    sentence type). Columns of the instrument's other streams pass too (devices whose
    packets carry several streams)."""
    inst.stream(stream)
    n = len(out.t_sample_s)
    recs = {}
    columns = {c.name: c for s in inst.streams for c in s.columns}
    for c in columns.values():
        if c.name in out.values:
            v = np.asarray(out.values[c.name])
            if v.dtype.kind == "f" and np.dtype(c.dtype).kind in "iu":
                v = np.round(v)
            recs[c.name] = v.astype(c.dtype).reshape((n, *c.shape))
    try:
        enc = inst.encode(stream, recs)
    except KeyError as exc:
        raise UsageError(f"{who}: the {inst.name} encoder needs column {exc} of stream "
                         f"{stream!r}, which the error model does not simulate") from None
    ends = np.asarray(enc.ends, dtype=np.int64)
    if len(ends) != n:
        raise UsageError(f"{who}: {inst.name}.encode({stream!r}) returned {len(ends)} record "
                         f"ends for {n} records; the driver's encoder must emit every record")
    return bytes(enc.data), ends


def merge_streams(parts: list[tuple[bytes, np.ndarray, np.ndarray]]
                  ) -> tuple[bytes, np.ndarray, np.ndarray]:
    """Interleave several streams' records by emission time: (data, ends, t_emit_s)."""
    if len(parts) == 1:
        return parts[0]
    base = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    data = np.frombuffer(b"".join(p[0] for p in parts), dtype=np.uint8)
    ends = np.concatenate([p[1] + o for p, o in zip(parts, base, strict=True)])
    lengths = np.concatenate([np.diff(p[1], prepend=0) for p in parts])
    t_emit = np.concatenate([p[2] for p in parts])
    order = np.argsort(t_emit, kind="stable")
    lo = lengths[order]
    new_ends = np.cumsum(lo)
    src_start = (ends - lengths)[order]
    idx = (np.arange(int(new_ends[-1]) if len(lo) else 0)
           + np.repeat(src_start - (new_ends - lo), lo))
    return data[idx].tobytes(), new_ends.astype(np.int64), t_emit[order]


def _problems_to_error(sc: Scenario, problems) -> None:
    if problems:
        c = _Problems(sc.path, sc.text)
        for p in problems:
            c.add(p.key, p.message, p.fix)
        raise SpecError(c.problems)


def check_models(sc: Scenario, registry=None) -> dict[str, tuple[Any, Any, Any, type]]:
    """Build every instrument's driver, error-model and reception options, reporting every
    problem at once. Returns name -> (errors, reception, driver instance, driver class)."""
    from ns1002_core.errors import PluginError
    from ns1002_core.registry import default_registry

    registry = registry or default_registry()
    problems, out = [], {}
    for name, cfg in sc.instruments.items():
        key = f"instruments.{name}"
        try:
            cls = registry.get("instruments", cfg.plugin)
        except PluginError as exc:
            if cfg.optional:
                log.warning("%s: %s; this optional instrument is left out", key, exc)
                continue
            problems.append(_P(f"{key}.plugin", str(exc), "install the driver"))
            continue
        if cls.sensor_model is None:  # the driver ships no error model (docs/plugin-guide.md)
            problems.append(_P(f"{key}.plugin", f"the driver {cfg.plugin!r} has no sensor "
                               f"model, so it cannot be simulated",
                               "give its Instrument class a `sensor_model` "
                               "(docs/plugin-guide.md), or leave the instrument out"))
            continue
        errors, p1 = build_options(cls.sensor_model.Errors, cfg.errors, f"{key}.errors")
        reception, p2 = build_options(ReceptionOptions, cfg.reception, f"{key}.reception")
        problems += p1 + p2
        dvalues = dict(cfg.options)
        if cls.Options is not None and "start_date" in attrs.fields_dict(cls.Options):
            # drivers that date their records (UTC time of day) start on the scenario's day
            dvalues.setdefault("start_date", sc.site.utc_start[:10])
        dopts, p3 = build_options(cls.Options, dvalues, f"{key}.options")
        problems += p3
        if not (p1 or p2 or p3):
            out[name] = (errors, reception, cls(dopts), cls)
    _problems_to_error(sc, problems)
    return out


@attrs.frozen
class _P:
    key: str
    message: str
    fix: str = ""


def write_truth(session, traj: Trajectory, params: dict[str, dict[str, Any]]) -> None:
    """``/truth`` on the session clock (layout in docs/scenarios.md)."""
    sc = traj.scenario
    rate = sc.motion.truth_rate_hz
    t = np.arange(0.0, traj.t_end_s + 0.5 / rate, 1.0 / rate)
    st = traj.state(t)
    g = session.h5.require_group("truth")
    data = {"t_s": (t, "s"), "enu_m": (st["enu_m"] + traj.start_enu_m, "m"),
            "vel_enu_mps": (st["vel_enu_mps"], "m/s"),
            "acc_enu_mps2": (st["acc_enu_mps2"], "m/s^2"),
            "att_rpy_rad": (st["att_rpy_rad"], "rad"),
            "omega_b_radps": (st["omega_b_radps"], "rad/s"),
            "f_b_mps2": (st["f_b_mps2"], "m/s^2"), "distance_m": (st["distance_m"], "m"),
            "path_m": (st["path_m"], "m")}
    for name, (value, unit) in data.items():
        g.create_dataset(name, data=value, compression="gzip" if value.size > 4096 else None)
        g[name].attrs["unit"] = unit
    g.attrs.update({
        "schema_version": TRUTH_SCHEMA, "rate_hz": rate, "crs": sc.site.crs,
        "start_enu_m": traj.start_enu_m, "gravity_mps2": traj.gravity_mps2,
        "t_static_end_s": sc.motion.static_s, "t_motion_start_s": traj.t_motion_start_s,
        "t_end_s": traj.t_end_s, "declination_rad": math.radians(sc.site.declination_deg),
        "convergence_rad": math.radians(sc.site.convergence_deg),
        "frames": "enu_m grid E/N/U of the body origin (the rotation axis); att_rpy_rad "
                  "Z-Y-X roll, pitch, grid yaw of body (X fwd, Y right, Z down) in NED; "
                  "omega_b_radps, f_b_mps2 in body axes"})
    legs = g.create_group("legs")
    for name in ("t0_s", "kind", "sign", "pushed"):
        legs.create_dataset(name, data=getattr(traj.legs, name))
    errs = g.create_group("errors")
    for inst, values in params.items():
        ig = errs.create_group(inst)
        for k, v in values.items():
            ig.create_dataset(k, data=np.asarray(v))


def operator_inputs(traj: Trajectory, seed: int) -> tuple[dict[str, Any], list[dict]]:
    """What an operator would type in, and the truth behind it.

    The surveyed points the route visits (:meth:`Trajectory.manholes`) get one survey error
    each, N(0, survey_sigma_m) per horizontal axis and N(0, survey_sigma_u_m) in height,
    drawn per name (one manhole, one survey); the start manhole's noisy coordinates become
    ``start_enu_m``, the others ``known_points`` (JSON, the agreed session attribute:
    a stop at a manhole at its session time ``t_s``, the end manhole ``at = "end"``). A start
    heading is typed in only where the scenario says so (``typed_heading``), with an error
    N(0, typed_heading_sigma_deg). Returns ``(session attributes, true points)``.
    """
    site = traj.scenario.site
    holes = traj.manholes()
    at = traj.state(np.array([h[1] for h in holes]))["enu_m"] + traj.start_enu_m
    noisy: dict[str, np.ndarray] = {}
    points, truth = [], []
    for (name, t_s), true in zip(holes, at, strict=True):
        if name not in noisy:
            err = _rng(seed, _crc("survey:" + name)).standard_normal(3)
            noisy[name] = true + err * [site.survey_sigma_m, site.survey_sigma_m,
                                        site.survey_sigma_u_m]
        if t_s == 0.0 and name == site.start_manhole:
            continue
        when = {"at": "end"} if t_s == traj.t_end_s else {"t_s": t_s}
        points.append(KnownPoint(name, noisy[name], site.survey_sigma_m, site.survey_sigma_u_m,
                                 **when))
        truth.append({"name": name, "e_m": float(true[0]), "n_m": float(true[1]),
                      "u_m": float(true[2]), **when})
    out: dict[str, Any] = {"start_enu_m": noisy[site.start_manhole],
                           "start_sigma_m": site.survey_sigma_m}
    if points:
        out["known_points"] = known_points_json(points)
    if site.typed_heading:
        err = _rng(seed, _crc("typed heading")).standard_normal() * site.typed_heading_sigma_deg
        out["start_heading_deg"] = (site.start_heading_deg + err) % 360.0
        out["start_heading_sigma_deg"] = site.typed_heading_sigma_deg
    return out, truth


def simulate(scenario: Scenario, path: str | Path, *, seed: int | None = None,
             registry=None, overwrite: bool = False) -> Path:
    """Simulate ``scenario`` and write the session file at ``path``; returns the path."""
    from ns1002_core.session import Session

    seed = scenario.seed if seed is None else int(seed)
    models = check_models(scenario, registry)
    traj = Trajectory(scenario, seed)
    path = Path(path)
    site = scenario.site
    typed, true_points = operator_inputs(traj, seed)
    raws, params = {}, {}
    for name, cfg in scenario.instruments.items():
        if name not in models:  # an optional instrument without its driver
            continue
        errors, reception, inst, _ = models[name]
        out = inst.sensor_model.simulate(traj, cfg, errors, _rng(seed, _crc(name)))
        params[name] = out.params
        parts = []
        for stream, so in out.streams.items():
            data, ends = encode_stream(inst, stream, so, name)
            parts.append((data, ends, so.t_emit_s))
        data, ends, t_emit = merge_streams(parts)
        ser = inst.serial
        baud = reception.baudrate or ser.baudrate
        bits = 1 + ser.bytesize + ser.stopbits + (ser.parity != "N")
        chunk_t, chunk_end = receive(ends, t_emit, bits / baud, reception,
                                     _rng(seed, _crc(name), 1))
        if reception.byte_error_rate > 0:
            data = corrupt(data, reception.byte_error_rate, _rng(seed, _crc(name), 2))
        raws[name] = (inst, cfg, data, chunk_t, chunk_end)
    # what the operator typed in, written as every recorder writes a site (Site.as_attrs)
    typed_site = Site.from_attrs({"crs": site.crs, "latitude_deg": site.latitude_deg,
                                  "height_m": site.height_m, **typed})
    with Session.create(path, name=scenario.name, site=typed_site, spec_text="",
                        overwrite=overwrite, extra={"simulated": True, "seed": seed,
                                                    "utc_start": site.utc_start}) as s:
        s.h5["session"].attrs.update(scenario=scenario.text, scenario_name=scenario.name)
        for name, (inst, cfg, data, chunk_t, chunk_end) in raws.items():
            w = s.add_raw(name, plugin=cfg.plugin, serial=inst.serial, mounting=cfg.mounting,
                          options=inst.options, port=f"sim:{name}")
            w.append_many(data, chunk_t, chunk_end)
        write_truth(s, traj, params)
        s.h5["truth"].attrs.update(start_heading_rad=math.radians(site.start_heading_deg),
                                   known_points=json.dumps(true_points))
    log.info("simulated %s (seed %d, %.1f s) -> %s", scenario.name, seed, traj.t_end_s, path)
    return path
