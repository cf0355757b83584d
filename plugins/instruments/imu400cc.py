"""Crossbow IMU400CC-100 (and the IMU300/400, VG400, AHRS400 family): binary driver and emulator.

Facts: spec ``ns1002-system.md`` 2.1 and ``protocols-research.md`` 1 (tags [C] confirmed,
[I] inferred there). Packets are ``0xFF``, big-endian 16-bit words, and a checksum byte equal to
the sum of the bytes between header and checksum mod 256 (research 1.4). The layout depends on
the family and mode (research 1.5)::

    imu400/vg400 scaled|voltage   rates(3) accels(3) temp timer                  18 bytes [C2]
    vg400 angle                   roll pitch rates(3) accels(3) temp timer        22 bytes [I] order
    ahrs400 scaled|voltage        rates(3) accels(3) mags(3) temp timer           24 bytes [C]
    ahrs400 angle                 roll pitch yaw rates(3) accels(3) mags(3) temp timer  30 [C2]

Sign convention: the unit reports the *negative* of specific force (spec 2.1: a level unit at
rest reads +1 g on its Z axis, which points down); the decoder negates it, so ``accel_mps2`` is
specific force, (0, 0, -g) at rest, in the sensor frame X fwd / Y right / Z down.
"""

from __future__ import annotations

import math
from typing import Literal

import attrs
import numpy as np

from ns1002_core.interfaces import (
    Command,
    Decoder,
    Emulator,
    Encoded,
    Instrument,
    Phase,
    SerialSettings,
)
from ns1002_core.options import option
from ns1002_core.streams import Column, Records, StreamSpec
from ns1002_plugins.instruments._binframe import (
    FramedDecoder,
    Timer16,
    gather,
    merge_timed,
)
from ns1002_plugins.instruments.models.imu400cc import MODEL as SENSOR_MODEL

HEADER = 0xFF
TIMER_MODULUS = 1 << 16

#: (family, mode) -> words after the header, in order; "angle2"/"angle3" = roll pitch (yaw)
LAYOUTS: dict[tuple[str, str], tuple[str, ...]] = {
    ("imu400", "scaled"): ("rate", "accel", "temp", "timer"),
    ("imu400", "voltage"): ("rate", "accel", "temp", "timer"),
    ("vg400", "scaled"): ("rate", "accel", "temp", "timer"),
    ("vg400", "voltage"): ("rate", "accel", "temp", "timer"),
    ("vg400", "angle"): ("angle2", "rate", "accel", "temp", "timer"),
    ("ahrs400", "scaled"): ("rate", "accel", "mag", "temp", "timer"),
    ("ahrs400", "voltage"): ("rate", "accel", "mag", "temp", "timer"),
    ("ahrs400", "angle"): ("angle3", "rate", "accel", "mag", "temp", "timer"),
}
_WORDS = {"rate": 3, "accel": 3, "mag": 3, "angle2": 2, "angle3": 3, "temp": 1, "timer": 1}
_MODE_CMD = {"scaled": (b"c", b"C"), "voltage": (b"r", b"R"), "angle": (b"a", b"A")}


def _word_slices(layout: tuple[str, ...]) -> dict[str, slice]:
    out, i = {}, 0
    for f in layout:
        out[f] = slice(i, i + _WORDS[f])
        i += _WORDS[f]
    return out


def _check_sum8(arr: np.ndarray, starts: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Research 1.4: checksum = sum of bytes 1 .. length-2 mod 256 (uint8 cumsum wraps mod 256)."""
    cs = np.cumsum(arr[:int(starts[-1] + length[-1])], dtype=np.uint8)
    return (cs[starts + length - 2] - cs[starts]) == arr[starts + length - 1]


def _check_rows8(rows: np.ndarray) -> np.ndarray:
    """The same rule on packets laid end to end, one per row."""
    return rows[:, 1:-1].sum(axis=1, dtype=np.uint8) == rows[:, -1]


@attrs.frozen
class Options:
    family: Literal["imu400", "vg400", "ahrs400"] = option(
        "imu400", doc="Packet family: imu400 (also IMU300, DMU-6X), vg400 or ahrs400; the "
                      "VG400 angle field order is inferred [I].")
    mode: Literal["scaled", "voltage", "angle"] = option(
        "scaled", doc="Measurement mode set at open: scaled (c), voltage (r) or angle (a, "
                      "VG400/AHRS400 only). Voltage mode gives raw counts (volts = counts*5/4096) "
                      "and NaN engineering values: converting needs the unit's calibration sheet.")
    gyro_range_dps: float = option(100.0, unit="deg/s", doc="Gyro range RR (IMU400CC-100: 100).",
                                   validator=attrs.validators.gt(0))
    accel_range_g: float = option(2.0, doc="Accelerometer range GR in g (IMU400CC-100: 2).",
                                  validator=attrs.validators.gt(0))
    mag_range_gauss: float = option(1.25, unit="gauss", doc="Magnetometer range MR (AHRS400).",
                                    validator=attrs.validators.gt(0))
    g_mps2: float = option(9.80, unit="m/s^2", doc="The g the unit is configured with (spec 2.1).",
                           validator=attrs.validators.gt(0))
    tick_s: float = option(0.79e-6, unit="s", doc="Timer tick; the timer counts down [I].",
                           validator=attrs.validators.gt(0))
    nominal_rate_hz: float = option(134.0, unit="Hz", doc="Continuous packet rate (spec 2: about "
                                    "134 Hz seen); used to detect dropped packets.",
                                    validator=attrs.validators.gt(0))
    gap_factor: float = option(1.5, doc="A timer step above this many nominal periods counts "
                               "as dropped packets.", validator=attrs.validators.gt(1))
    negative_specific_force: bool = option(
        True, doc="The unit reports minus specific force (spec 2.1); the decoder negates it.")

    def __attrs_post_init__(self):
        if (self.family, self.mode) not in LAYOUTS:
            raise ValueError(f"imu400cc: family {self.family!r} has no {self.mode!r} mode; "
                             f"angle mode needs family = 'vg400' or 'ahrs400'")


_T = ("timer_ticks", "uint16", "tick", "raw timer, counts down")
_TD = ("t_dev_s", "float64", "s", "device time unwrapped from the timer, 0 at the first packet")


def _c(name, dtype, unit="", doc="", shape=()):
    return Column(name, dtype, unit, doc, shape)


class IMU400CC(Instrument):
    """Crossbow IMU400CC-100 strapdown IMU (18-byte scaled packets at about 134 Hz)."""

    name = "imu400cc"
    sensor_model = SENSOR_MODEL  # its error model for the simulator (models/imu400cc.py)
    description = "Crossbow IMU400CC-100 / IMU300 / VG400 / AHRS400 binary IMU (38400 8N1)"
    serial = SerialSettings(38400)  # research 1.2 [C2]; 8N1 [I]
    Options = Options
    streams = (
        StreamSpec(
            "inertial", "inertial",
            (_c("gyro_radps", "float64", "rad/s", "angular rate", (3,)),
             _c("accel_mps2", "float64", "m/s^2", "specific force", (3,)),
             _c("temp_C", "float64", "degC", "sensor temperature"),
             _c(*_T), _c(*_TD),
             _c("gyro_counts", "int16", "count", "raw rate words (±32767: saturated)", (3,)),
             _c("accel_counts", "int16", "count", "raw accel words, device sign", (3,)),
             _c("temp_counts", "uint16", "count", "raw temperature ADC word")),
            doc="Every packet (about 134 Hz). In voltage mode the engineering columns are NaN "
                "and the counts are 12-bit ADC values (volts = counts * 5 / 4096).",
            frame="sensor: X fwd, Y right, Z down (right-handed)",
            signs="gyro_radps: as reported (right-hand rule about each axis). accel_mps2: "
                  "specific force = -(reported acceleration) when negative_specific_force "
                  "(default, spec 2.1), so a level unit at rest gives (0, 0, -g); accel_counts "
                  "keep the device's own sign."),
        StreamSpec(
            "attitude", "attitude",
            (_c("roll_rad", "float64", "rad"), _c("pitch_rad", "float64", "rad"),
             _c("yaw_rad", "float64", "rad", "NaN on the VG400 (no heading)"), _c(*_T), _c(*_TD)),
            doc="Angle mode of the VG400/AHRS400 only (180 deg / 2^15 per count, research 1.5).",
            frame="Z-Y-X Euler angles of the sensor frame in local level NED"),
        StreamSpec(
            "magnetic", "magnetic",
            (_c("mag_T", "float64", "T", "flux density", (3,)),
             _c("mag_counts", "int16", "count", "raw words", (3,)), _c(*_T), _c(*_TD)),
            doc="AHRS400 only (gauss = counts * MR * 1.5 / 2^15, research 1.5 [C]).",
            frame="sensor: X fwd, Y right, Z down"),
    )

    # --- scale factors (research 1.5; spec 2.1) --------------------------------------------
    @property
    def layout(self) -> tuple[str, ...]:
        return LAYOUTS[(self.options.family, self.options.mode)]

    @property
    def packet_length(self) -> int:
        return 2 + 2 * sum(_WORDS[f] for f in self.layout)

    @property
    def gyro_scale(self) -> float:
        """rad/s per count: RR * 1.5 / 2^15 deg/s (research 1.5, 2^15 not 32767)."""
        return math.radians(self.options.gyro_range_dps * 1.5 / 32768)

    @property
    def accel_scale(self) -> float:
        """m/s^2 of reported acceleration per count: GR * 1.5 / 2^15 g (research 1.5)."""
        return self.options.accel_range_g * 1.5 / 32768 * self.options.g_mps2

    @property
    def mag_scale(self) -> float:
        """T per count: MR * 1.5 / 2^15 gauss, 1 gauss = 1e-4 T (research 1.5)."""
        return self.options.mag_range_gauss * 1.5 / 32768 * 1e-4

    @property
    def force_sign(self) -> float:
        return -1.0 if self.options.negative_specific_force else 1.0

    def commands(self, phase: Phase) -> tuple[Command, ...]:
        """open: R -> H (reset, stops streaming), mode char -> echo; start: C; stop: G, R -> H."""
        if phase == "open":
            send, reply = _MODE_CMD[self.options.mode]
            return (Command(b"R", b"H", flush_input=True, retries=5,
                            doc="reset: stops streaming, polled mode (research 1.3)"),
                    Command(send, reply, flush_input=True, doc=f"{self.options.mode} mode"))
        if phase == "start":
            return (Command(b"C", doc="continuous mode: packets stream at once"),)
        if phase == "stop":
            return (Command(b"G", doc="get one packet; stops continuous output"),
                    Command(b"R", b"H", flush_input=True, doc="reset to polled mode"))
        return ()

    def clock_wrap_s(self, stream: str) -> float:
        """The 16-bit timer wraps every 65536 ticks."""
        return 65536 * self.options.tick_s

    def decoder(self) -> Decoder:
        return IMU400Decoder(self)

    # --- encoding ----------------------------------------------------------------------------
    def words(self, cols: Records, n: int) -> np.ndarray:
        """The ``(n, words)`` int64 words (before wrapping to 16 bits) for ``cols``."""
        sl = _word_slices(self.layout)
        w = np.zeros((n, sl["timer"].stop), dtype=np.int64)
        voltage = self.options.mode == "voltage"

        def counts(name, eng, scale, lo=-32768, hi=32767):
            if voltage or eng not in cols:
                return np.asarray(cols.get(name, 0), dtype=np.int64)
            v = np.nan_to_num(np.asarray(cols[eng], dtype=np.float64) / scale)
            return np.clip(np.rint(v), lo, hi).astype(np.int64)

        w[:, sl["rate"]] = counts("gyro_counts", "gyro_radps", self.gyro_scale)
        w[:, sl["accel"]] = counts("accel_counts", "accel_mps2", self.force_sign * self.accel_scale)
        if "mag" in sl:
            w[:, sl["mag"]] = counts("mag_counts", "mag_T", self.mag_scale)
        if "temp_C" in cols and not voltage:
            # inverse of C = (counts * 5 / 4096 - 1.375) * 44.44 (research 1.5)
            c = (np.nan_to_num(np.asarray(cols["temp_C"], dtype=np.float64)) / 44.44 + 1.375)
            w[:, sl["temp"]] = np.clip(np.rint(c * 4096 / 5), 0, 65535)[:, None]
        else:
            w[:, sl["temp"]] = np.asarray(cols.get("temp_counts", 0), dtype=np.int64)[..., None]
        for key, names in (("angle2", ("roll_rad", "pitch_rad")),
                           ("angle3", ("roll_rad", "pitch_rad", "yaw_rad"))):
            if key in sl:
                for k, nm in enumerate(names):
                    if nm in cols:
                        a = np.nan_to_num(np.asarray(cols[nm], dtype=np.float64)) * 32768 / math.pi
                        w[:, sl[key].start + k] = np.clip(np.rint(a), -32768, 32767)
        w[:, sl["timer"]] = _ticks_for(cols, n, self.options.tick_s)[:, None]
        return w

    def encode(self, stream: str, records: Records) -> Encoded:
        """The device's bytes for ``records`` (columns of any of the streams; missing ones are
        sent as zero). Scaled/angle modes encode the engineering columns, voltage mode the
        ``*_counts`` columns. The timer comes from ``timer_ticks``, else ``t_dev_s``, else
        ``t_s`` (counting down from 65535)."""
        self.stream(stream)
        n = len(next(iter(records.values()))) if records else 0
        w = self.words(records, n) & 0xFFFF
        L = self.packet_length
        out = np.empty((n, L), dtype=np.uint8)
        out[:, 0] = HEADER
        out[:, 1:L - 1] = w.astype(">u2").view(np.uint8).reshape(n, L - 2)
        out[:, L - 1] = out[:, 1:L - 1].sum(axis=1, dtype=np.int64) % 256
        return Encoded(out.tobytes(), np.arange(1, n + 1, dtype=np.int64) * L)

    def example(self, rng: np.random.Generator, n: int = 50) -> dict[str, Records]:
        """A level unit at rest with sensor noise, timer stepping at the nominal rate."""
        step = round(1 / (self.options.nominal_rate_hz * self.options.tick_s))
        ticks = ((int(rng.integers(0, TIMER_MODULUS)) - step * np.arange(n)
                  - rng.integers(-20, 20, n)) % TIMER_MODULUS).astype(np.uint16)
        g = self.options.g_mps2
        out: dict[str, Records] = {}
        if self.options.mode == "voltage":
            inertial = {"gyro_counts": rng.integers(0, 4096, (n, 3)).astype(np.int16),
                        "accel_counts": rng.integers(0, 4096, (n, 3)).astype(np.int16),
                        "temp_counts": rng.integers(0, 4096, n).astype(np.uint16)}
        else:
            inertial = {"gyro_radps": rng.normal(0, 0.05, (n, 3)),
                        "accel_mps2": rng.normal(0, 0.3, (n, 3)) + np.array([0.0, 0.0, -g]),
                        "temp_C": rng.normal(25, 3, n)}
        out["inertial"] = {**inertial, "timer_ticks": ticks}
        if self.options.mode == "angle":
            ahrs = self.options.family == "ahrs400"
            out["attitude"] = {"roll_rad": rng.normal(0, 0.1, n),
                               "pitch_rad": rng.normal(0, 0.1, n),
                               "yaw_rad": rng.uniform(-3, 3, n) if ahrs else np.full(n, np.nan),
                               "timer_ticks": ticks}
        if self.options.family == "ahrs400":
            mag = ({"mag_counts": rng.integers(0, 4096, (n, 3)).astype(np.int16)}
                   if self.options.mode == "voltage"
                   else {"mag_T": rng.normal(0, 2e-5, (n, 3)) + np.array([1.8e-5, 0.0, 4.5e-5])})
            out["magnetic"] = {**mag, "timer_ticks": ticks}
        return out

    def emulator(self, records: dict[str, Records] | None = None, *,
                 serial_number: int = 1002, version: str = "IMU400CC-100  ns1002 emu",
                 **_: object) -> IMU400Emulator:
        """An emulated unit. ``records``: stream -> records with ``t_s`` (emulator seconds of
        emission), all streams the same length; None: a level unit at rest for 60 s."""
        return IMU400Emulator(self, records, serial_number=serial_number, version=version)


def _ticks_for(cols: Records, n: int, tick_s: float) -> np.ndarray:
    if "timer_ticks" in cols:
        return np.asarray(cols["timer_ticks"], dtype=np.int64)
    for key in ("t_dev_s", "t_s"):
        if key in cols:
            t = np.asarray(cols[key], dtype=np.float64)
            return (TIMER_MODULUS - 1 - np.rint(t / tick_s).astype(np.int64)) % TIMER_MODULUS
    return np.zeros(n, dtype=np.int64)


class IMU400Decoder(FramedDecoder):
    """Vectorised decoder; the down-counting timer is unwrapped across calls into ``t_dev_s``."""

    def __init__(self, instrument: IMU400CC):
        super().__init__(instrument, {HEADER: instrument.packet_length}, _check_sum8,
                         _check_rows8)
        self.timer = Timer16(down=True)  # counts down (research 1.5)

    def _plausible(self, raw: np.ndarray, sl: dict[str, slice]) -> np.ndarray:
        """Packets whose words can be what the unit sends, (n,) bool: the temperature word,
        and in voltage mode every sensor word, is a 12-bit ADC count (research 1.5:
        volts = counts * 5 / 4096), so its top 4 bits are 0; in angle mode the pitch is a
        Z-Y-X Euler pitch, within +-90 deg = +-2^14 counts (180 deg / 2^15 per count)."""
        adc = raw[:, sl["temp"]] if self.instrument.options.mode != "voltage" \
            else raw[:, :sl["timer"].start]
        ok = np.all((adc.view(">u2") >> 12) == 0, axis=1)
        for key in ("angle2", "angle3"):
            if key in sl:
                ok &= np.abs(raw[:, sl[key].start + 1].astype(np.int32)) <= 1 << 14
        return ok

    def decode(self, arr: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
               offset: int) -> dict[str, Records]:
        inst: IMU400CC = self.instrument
        opt = inst.options
        L = inst.packet_length
        rows = gather(arr, starts, L)
        n = len(rows)
        byte_end = offset + starts + L
        raw = np.ascontiguousarray(rows[:, 1:L - 1]).view(">i2")  # (n, words), big-endian
        sl = _word_slices(inst.layout)
        keep = self._plausible(raw, sl)
        if not keep.all():  # a damaged packet the 8-bit sum let through (docs: Corruption)
            self.counters.bad_records += int((~keep).sum())
            raw, byte_end, n = raw[keep], byte_end[keep], int(keep.sum())
            if not n:
                return {}
        ticks = raw[:, sl["timer"].start].view(">u2")
        total, step = self.timer(ticks)
        nominal = 1.0 / (opt.nominal_rate_hz * opt.tick_s)
        big = step > opt.gap_factor * nominal
        if big.any():
            self.counters.gaps += int(np.maximum(np.rint(step[big] / nominal) - 1, 1).sum())
        timer = {"timer_ticks": ticks.astype(np.uint16), "t_dev_s": total * opt.tick_s,
                 "byte_end": byte_end.astype(np.int64)}

        voltage = opt.mode == "voltage"
        nan3 = np.full((n, 3), np.nan)
        gyro_c = raw[:, sl["rate"]].astype(np.int16)
        accel_c = raw[:, sl["accel"]].astype(np.int16)
        temp_c = raw[:, sl["temp"].start].view(">u2").astype(np.uint16)
        f_scale = inst.force_sign * inst.accel_scale
        inertial = {
            "gyro_radps": nan3 if voltage else gyro_c * inst.gyro_scale,
            "accel_mps2": nan3.copy() if voltage else accel_c * f_scale,
            # research 1.5: C = (counts * 5 / 4096 - 1.375) * 44.44
            "temp_C": (temp_c * (5 / 4096) - 1.375) * 44.44,
            **timer, "gyro_counts": gyro_c, "accel_counts": accel_c, "temp_counts": temp_c}
        out = {"inertial": inertial}
        for key in ("angle2", "angle3"):
            if key in sl:
                ang = raw[:, sl[key]] * (math.pi / 32768)  # 180 deg / 2^15 (research 1.5)
                yaw = ang[:, 2] if key == "angle3" else np.full(n, np.nan)
                out["attitude"] = {"roll_rad": ang[:, 0], "pitch_rad": ang[:, 1], "yaw_rad": yaw,
                                   **{k: v.copy() for k, v in timer.items()}}
        if "mag" in sl:
            mag_c = raw[:, sl["mag"]].astype(np.int16)
            mag = np.full((n, 3), np.nan) if voltage else mag_c * inst.mag_scale
            out["magnetic"] = {"mag_T": mag, "mag_counts": mag_c,
                               **{k: v.copy() for k, v in timer.items()}}
        return out


class IMU400Emulator(Emulator):
    """An IMU400-family unit: answers R/r/c/a/P/G/C/v/S like the device (research 1.3), sends
    nothing before ``C``, then the packets of the records whose ``t_s`` has come."""

    def __init__(self, inst: IMU400CC, records: dict[str, Records] | None, *,
                 serial_number: int, version: str):
        self.inst = inst
        if records is None:
            n = int(60 * inst.options.nominal_rate_hz)
            t = np.arange(n) / inst.options.nominal_rate_hz
            records = {"inertial": {"t_s": t, "gyro_radps": np.zeros((n, 3)),
                                    "accel_mps2": np.tile([0.0, 0.0, -inst.options.g_mps2], (n, 1)),
                                    "temp_C": np.full(n, 25.0)}}
        self.cols, self.t_s = merge_timed(records, "imu400cc")
        self.mode = inst.options.mode
        self.streaming = False
        self.serial_number = serial_number
        self.version = version
        self._next = 0            # first record not yet sent or passed over
        self._encoded: dict[str, Encoded] = {}

    def _packets(self) -> Encoded:
        if self.mode not in self._encoded:
            inst = IMU400CC(attrs.evolve(self.inst.options, mode=self.mode))
            cols = dict(self.cols)
            if self.mode == "voltage":
                cols.update(_nominal_voltage_counts(inst, cols))
            self._encoded[self.mode] = inst.encode("inertial", cols)
        return self._encoded[self.mode]

    def _span(self, i: int, j: int) -> bytes:
        enc = self._packets()
        if j <= i:
            return b""
        a = int(enc.ends[i - 1]) if i else 0
        return enc.data[a:int(enc.ends[j - 1])]

    def handle(self, data: bytes) -> bytes:
        out = bytearray()
        for ch in bytes(data):
            c = chr(ch)
            if c == "R":
                self.streaming = False
                out += b"H"
            elif c in "rca" and (c != "a" or self.inst.options.family != "imu400"):
                self.mode = {"r": "voltage", "c": "scaled", "a": "angle"}[c]
                out += c.upper().encode()
            elif c == "P":
                self.streaming = False
            elif c == "G":
                self.streaming = False
                if len(self.t_s):  # the next sample; the last one again once they run out
                    i = min(self._next, len(self.t_s) - 1)
                    out += self._span(i, i + 1)
                    self._next = i + 1
            elif c == "C":
                self.streaming = True
            elif c == "v":
                text = self.version.encode("ascii")
                out += bytes([HEADER]) + text + bytes([sum(text) % 256])
            elif c == "S":
                body = int(self.serial_number).to_bytes(4, "big")
                out += bytes([HEADER]) + body + bytes([sum(body) % 256])
        return bytes(out)

    def poll(self, t_s: float) -> bytes:
        j = int(np.searchsorted(self.t_s, t_s, side="right"))
        i, self._next = self._next, max(self._next, j)
        return self._span(i, j) if self.streaming else b""


def _nominal_voltage_counts(inst: IMU400CC, cols: Records) -> Records:
    """Emulator only: 12-bit counts 2048 +- 2047 over the scaled range, when records carry no
    counts (a real unit's voltages follow its calibration sheet)."""
    out: Records = {}
    n = len(next(iter(cols.values())))
    f_scale = inst.force_sign * inst.accel_scale
    for name, eng, full in (("gyro_counts", "gyro_radps", inst.gyro_scale * 32768),
                            ("accel_counts", "accel_mps2", f_scale * 32768),
                            ("mag_counts", "mag_T", inst.mag_scale * 32768)):
        if name not in cols:
            v = np.nan_to_num(np.asarray(cols.get(eng, np.zeros((n, 3))), dtype=np.float64))
            out[name] = np.clip(np.rint(2048 + 2047 * v / full), 0, 4095).astype(np.int16)
    if "temp_counts" not in cols:
        c = np.asarray(cols.get("temp_C", np.full(n, 25.0)), dtype=np.float64) / 44.44 + 1.375
        out["temp_counts"] = np.clip(np.rint(c * 4096 / 5), 0, 4095).astype(np.uint16)
    return out
