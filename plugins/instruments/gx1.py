"""MicroStrain 3DM-GX1 orientation sensor: binary driver and emulator.

Facts: ``protocols-research.md`` section 2 (tags [C] confirmed, [I] inferred, [?] conflicting)
and spec 2.5. Every reply is the command byte echoed, big-endian 16-bit words, and a 16-bit
checksum = (command byte + sum of the words) mod 65536 (research 2.3 [C2]). The data replies
this driver decodes (research 2.4), each ending with the 16-bit timer word::

    0x02 / 0x03   stabilised / instantaneous vectors: mag(3) accel(3) rate(3)      23 bytes
    0x04 / 0x05   instantaneous / stabilised quaternion: q(4)                       13
    0x0C / 0x12   stabilised quaternion + stabilised / instantaneous vectors        31
    0x0D / 0x0E   instantaneous / gyro-stabilised Euler angles roll pitch yaw       11
    0x31          stabilised Euler + accel(3) + compensated rate(3)                 23

Continuous mode: ``10 00 <cmd>`` streams replies of ``<cmd>``; ``10 00 00`` stops (research 2.4).
Scales (research 2.5): accel, rate, mag = counts * gain / 32768000 (g, rad/s, gauss) with the
per-unit gains read from EEPROM 130 (gyro), 230 (accel), 232 (mag) at open; Euler = counts *
360 / 65536 deg; quaternion = counts / 8192; timer 6.5536 ms per tick [C, one source].
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

import attrs
import numpy as np

from ns1002_core.errors import DeviceError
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
from ns1002_core.streams import Column, Records, StreamSpec, select
from ns1002_plugins.instruments._binframe import (
    FramedDecoder,
    Timer16,
    gather,
    merge_timed,
)
from ns1002_plugins.instruments.models.gx1 import MODEL as SENSOR_MODEL

#: data reply -> its fields in order (research 2.4); each is followed by the timer word
PACKETS: dict[int, tuple[str, ...]] = {
    0x02: ("mag", "accel", "rate"),
    0x03: ("mag", "accel", "rate"),
    0x04: ("quat",),
    0x05: ("quat",),
    0x0C: ("quat", "mag", "accel", "rate"),
    0x0D: ("euler",),
    0x0E: ("euler",),
    0x12: ("quat", "mag", "accel", "rate"),
    0x31: ("euler", "accel", "rate"),
}
_SIZE = {"mag": 3, "accel": 3, "rate": 3, "euler": 3, "quat": 4}
_STREAM_OF = {"euler": "attitude", "accel": "inertial", "rate": "inertial", "mag": "magnetic",
              "quat": "quaternion"}
#: reply used by encode() for a stream when the continuous mode does not carry it
_FALLBACK = {"attitude": 0x0E, "inertial": 0x31, "magnetic": 0x02, "quaternion": 0x05}
EEPROM_GYRO, EEPROM_ACCEL, EEPROM_MAG = 130, 230, 232  # research 2.5 [C] (J1 getScales)
TIMER_MODULUS = 1 << 16


def packet_length(cmd: int) -> int:
    """Header + field words + timer word + checksum word."""
    return 1 + 2 * (sum(_SIZE[f] for f in PACKETS[cmd]) + 1) + 2


def checksum16(cmd: int, words: np.ndarray) -> np.ndarray:
    """Research 2.3: (command byte + sum of the 16-bit words) mod 65536; words (n, k) unsigned."""
    return (cmd + words.astype(np.int64).sum(axis=-1)) % TIMER_MODULUS


def _check(arr: np.ndarray, starts: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Vectorised research 2.3 checksum for candidates of any reply type (uint16 sums wrap)."""
    stop = int((starts + length).max())
    a = arr[:stop].astype(np.uint16)
    w = (a[:-1] << 8) | a[1:]                        # the big-endian word starting at each byte
    c = np.zeros(len(w) + 2, dtype=np.uint16)        # per-parity running sums, 2 leading zeros
    c[2::2] = np.cumsum(w[0::2], dtype=np.uint16)
    c[3::2] = np.cumsum(w[1::2], dtype=np.uint16)
    # words at starts+1, +3, ..., +length-4; c[j + 2] is the sum up to word j of j's parity
    total = c[starts + length - 2] - c[starts + 1] + arr[starts].astype(np.uint16)
    return total == w[starts + length - 2]


def _reply(cmd: int, words: Sequence[int]) -> bytes:
    """A reply frame: echo, words, checksum (research 2.3)."""
    w = [int(x) & 0xFFFF for x in words]
    return bytes([cmd]) + b"".join(x.to_bytes(2, "big") for x in (*w, (cmd + sum(w)) & 0xFFFF))


@attrs.frozen
class Options:
    mode: int = option(0x31, doc="Continuous-mode command (research 2.4): 0x31 Euler + accel "
                       "+ rate (default), 0x0C quaternion + vectors, 0x0E Euler, 0x02 vectors, ...",
                       validator=attrs.validators.in_(tuple(PACKETS)))
    read_gains: bool = option(True, doc="Read the gain scales from EEPROM at open; the *_gain "
                              "options are used only when false or the unit cannot be asked.")
    gyro_gain: float = option(8500.0, doc="GyroGainScale (EEPROM 130) when not read [?] "
                              "(MSH/JAV default; J1 uses 10000).", validator=attrs.validators.gt(0))
    accel_gain: float = option(7000.0, doc="AccelGainScale (EEPROM 230) when not read [?] "
                               "(MSH/JAV; J1 8500).", validator=attrs.validators.gt(0))
    mag_gain: float = option(2000.0, doc="MagGainScale (EEPROM 232) when not read [?].",
                             validator=attrs.validators.gt(0))
    g_mps2: float = option(9.80665, unit="m/s^2", doc="The g of the accelerometer output [I].",
                           validator=attrs.validators.gt(0))
    tick_s: float = option(0.0065536, unit="s", doc="Timer tick (research 2.5, PeRL [C]; J1 "
                           "assumes 10 ms after reprogramming the cycle [?]).",
                           validator=attrs.validators.gt(0))
    negative_specific_force: bool = option(
        False, doc="Set if the unit reports minus specific force (not known for the GX1 [I]).")


_T = Column("timer_ticks", "uint16", "tick", "raw timer word, counts up [I]")
_TD = Column("t_dev_s", "float64", "s", "unwrapped device time, 0 at the first reply")


class GX1(Instrument):
    """MicroStrain 3DM-GX1: gyro-stabilised orientation, accelerations, rates, magnetometer."""

    name = "gx1"
    sensor_model = SENSOR_MODEL  # its error model for the simulator (models/gx1.py)
    description = "MicroStrain 3DM-GX1 orientation sensor, binary protocol (38400 8N1)"
    serial = SerialSettings(38400)  # research 2.2 [C2]
    Options = Options
    streams = (
        StreamSpec("attitude", "attitude",
                   (Column("roll_rad", "float64", "rad"), Column("pitch_rad", "float64", "rad"),
                    Column("yaw_rad", "float64", "rad", "heading from magnetic north"), _T, _TD),
                   doc="Gyro-stabilised (0x0E, 0x31) or instantaneous (0x0D) Euler angles.",
                   frame="Z-Y-X Euler angles of the sensor frame in local level NED",
                   attrs={"reference": "magnetic"}),
        StreamSpec("inertial", "inertial",
                   (Column("gyro_radps", "float64", "rad/s", "compensated angular rate", (3,)),
                    Column("accel_mps2", "float64", "m/s^2", "specific force", (3,)), _T, _TD),
                   doc="From 0x31, 0x0C, 0x02 (stabilised) or 0x03, 0x12 (instantaneous).",
                   frame="sensor: X fwd, Y right, Z down (right-handed) [I]",
                   signs="as reported: specific force, (0, 0, -g) level at rest [I]; "
                         "negated when negative_specific_force"),
        StreamSpec("magnetic", "magnetic",
                   (Column("mag_T", "float64", "T", "flux density", (3,)), _T, _TD),
                   doc="From 0x0C, 0x02 (stabilised) or 0x03, 0x12.", frame="sensor"),
        StreamSpec("quaternion", "other",
                   (Column("q", "float64", "", "orientation quaternion q0..q3 (counts / 8192)",
                           (4,)), _T, _TD),
                   doc="From 0x0C, 0x05 (stabilised) or 0x04, 0x12 (instantaneous)."),
    )

    # --- scales (research 2.5) ---------------------------------------------------------------
    def scales(self) -> dict[str, float]:
        """Engineering units per count for each field."""
        o = self.options
        sign = -1.0 if o.negative_specific_force else 1.0
        return {"accel": o.accel_gain / 32768000 * o.g_mps2 * sign,
                "rate": o.gyro_gain / 32768000,
                "mag": o.mag_gain / 32768000 * 1e-4,       # gauss -> T
                "euler": 2 * math.pi / 65536,              # 360 deg / 2^16
                "quat": 1 / 8192}

    def commands(self, phase: Phase) -> tuple[Command, ...]:
        """open: stop streaming, firmware, the three EEPROM gains; start: ``10 00 mode``."""
        stop = Command(b"\x10\x00\x00", rb"\x10\x00\x00.{4}", flush_input=True,
                       doc="continuous mode off (research 2.4)")
        if phase == "open":
            cmds = [stop, Command(b"\xf0", rb"\xf0.{4}", doc="firmware version")]
            if self.options.read_gains:
                cmds += [Command(bytes([0x28, a >> 8, a & 0xFF]), rb"\x28.{6}",
                                 doc=f"read EEPROM {a} ({name} gain scale)")
                         for a, name in ((EEPROM_GYRO, "gyro"), (EEPROM_ACCEL, "accel"),
                                         (EEPROM_MAG, "mag"))]
            return tuple(cmds)
        if phase == "start":
            m = self.options.mode
            return (Command(bytes([0x10, 0x00, m]), rb"\x10\x00" + re.escape(bytes([m])) + rb".{4}",
                            doc=f"continuous mode {m:#04x}"),)
        if phase == "stop":
            return (attrs.evolve(stop, flush_input=False),)
        return ()

    def configured(self, replies: Sequence[bytes]) -> GX1:
        """This driver with the gains the unit gave in the open phase.

        ``replies`` are what :func:`ns1002_core.live.serialio.run_commands` returned for
        ``commands("open")``. Raises :class:`DeviceError` when an EEPROM reply is malformed or
        its checksum is wrong."""
        if not self.options.read_gains:
            return self
        values = []
        for raw in replies[-3:]:
            value = _eeprom_value(raw)
            if value is None:
                raise DeviceError(f"gx1: EEPROM gain reply {raw!r} is malformed or fails its "
                                  f"checksum; check the cable and baud rate, or set "
                                  f"read_gains = false and give the gains as options")
            values.append(float(value))
        if min(values) <= 0:
            raise DeviceError(f"gx1: the unit reports gain scales {values}; a zero gain is not "
                              f"usable: give gyro_gain/accel_gain/mag_gain as options")
        gyro, accel, mag = values
        return GX1(attrs.evolve(self.options, gyro_gain=gyro, accel_gain=accel, mag_gain=mag))

    def clock_wrap_s(self, stream: str) -> float:
        """The 16-bit timer wraps every 65536 ticks."""
        return 65536 * self.options.tick_s

    def decoder(self) -> Decoder:
        return GX1Decoder(self)

    # --- encoding ----------------------------------------------------------------------------
    def encode_packets(self, cmd: int, cols: Records) -> Encoded:
        """Replies ``cmd`` for the columns ``cols`` (any streams' columns; missing fields are
        sent as zero). The timer comes from ``timer_ticks``, else ``t_dev_s``, else ``t_s``."""
        n = len(next(iter(cols.values()))) if cols else 0
        sc = self.scales()
        parts = []
        for f in PACKETS[cmd]:
            if f == "euler":
                v = np.stack([np.asarray(cols.get(k, np.zeros(n)), dtype=np.float64)
                              for k in ("roll_rad", "pitch_rad", "yaw_rad")], axis=1)
                # the unit sends -180..180 deg as int16 (research 2.5): wrap, not clip
                c = np.rint(np.nan_to_num(v) / sc[f]).astype(np.int64)
                parts.append((c + 32768) % 65536 - 32768)
                continue
            name = {"accel": "accel_mps2", "rate": "gyro_radps", "mag": "mag_T", "quat": "q"}[f]
            v = np.asarray(cols.get(name, np.zeros((n, _SIZE[f]))), dtype=np.float64)
            parts.append(np.clip(np.rint(np.nan_to_num(v) / sc[f]), -32768, 32767).astype(np.int64))
        parts.append(_ticks_for(cols, n, self.options.tick_s)[:, None])
        words = np.concatenate(parts, axis=1) & 0xFFFF
        words = np.concatenate([words, checksum16(cmd, words)[:, None]], axis=1)
        L = packet_length(cmd)
        out = np.empty((n, L), dtype=np.uint8)
        out[:, 0] = cmd
        out[:, 1:] = words.astype(">u2").view(np.uint8).reshape(n, L - 1)
        return Encoded(out.tobytes(), np.arange(1, n + 1, dtype=np.int64) * L)

    def encode(self, stream: str, records: Records) -> Encoded:
        """The replies of the continuous mode when it carries ``stream``, else the smallest
        reply that does (attitude 0x0E, inertial 0x31, magnetic 0x02, quaternion 0x05)."""
        self.stream(stream)
        carries = {_STREAM_OF[f] for f in PACKETS[self.options.mode]}
        return self.encode_packets(self.options.mode if stream in carries else _FALLBACK[stream],
                                   records)

    def example(self, rng: np.random.Generator, n: int = 50) -> dict[str, Records]:
        """The streams of the continuous mode: a unit at rest, slightly tilted, 100 Hz."""
        ticks = (int(rng.integers(0, TIMER_MODULUS))
                 + np.rint(np.arange(n) * 0.01 / self.options.tick_s)).astype(np.int64)
        ticks = (ticks % TIMER_MODULUS).astype(np.uint16)
        g = self.options.g_mps2
        fields = PACKETS[self.options.mode]
        out: dict[str, Records] = {}
        if "euler" in fields:
            out["attitude"] = {"roll_rad": rng.normal(0, 0.05, n),
                               "pitch_rad": rng.normal(0, 0.05, n),
                               "yaw_rad": rng.uniform(-math.pi, math.pi - 1e-3, n)}
        if "accel" in fields:
            out["inertial"] = {"gyro_radps": rng.normal(0, 0.02, (n, 3)),
                               "accel_mps2": rng.normal(0, 0.2, (n, 3)) + np.array([0, 0, -g])}
        if "mag" in fields:
            out["magnetic"] = {"mag_T": rng.normal(0, 1e-6, (n, 3))
                               + np.array([1.7e-5, 0.0, 4.6e-5])}
        if "quat" in fields:
            q = rng.normal(0, 1, (n, 4))
            out["quaternion"] = {"q": q / np.linalg.norm(q, axis=1, keepdims=True)}
        return {k: {**v, "timer_ticks": ticks} for k, v in out.items()}

    def emulator(self, records: dict[str, Records] | None = None, *,
                 eeprom: dict[int, int] | None = None, firmware: int = 3104,
                 serial_number: int = 1002, **_: object) -> GX1Emulator:
        """An emulated unit. ``records``: stream -> records with ``t_s`` (emulator seconds),
        all the same length (one reply each); None: a level unit at rest for 60 s at 100 Hz.
        ``eeprom``: address -> value (the gains at 130/230/232 default to the options')."""
        return GX1Emulator(self, records, eeprom=eeprom, firmware=firmware,
                           serial_number=serial_number)


def _eeprom_value(raw: bytes) -> int | None:
    """The value of the last well-formed ``28 vvvv tttt cccc`` reply in ``raw`` (research 2.4)."""
    for i in range(len(raw) - 7, -1, -1):
        if raw[i] == 0x28:
            w = np.frombuffer(raw[i + 1:i + 7], ">u2")
            if int(checksum16(0x28, w[:2])) == int(w[2]):
                return int(w[0])
    return None


def _ticks_for(cols: Records, n: int, tick_s: float) -> np.ndarray:
    if "timer_ticks" in cols:
        return np.asarray(cols["timer_ticks"], dtype=np.int64)
    for key in ("t_dev_s", "t_s"):
        if key in cols:
            return np.rint(np.asarray(cols[key], dtype=np.float64) / tick_s).astype(np.int64) \
                % TIMER_MODULUS
    return np.zeros(n, dtype=np.int64)


#: a unit quaternion's components are within +-1 = +-8192 counts; 1 % more for the firmware's
#: normalisation and rounding
QUAT_LIMIT = round(8192 * 1.01)


def _plausible(words: np.ndarray, fields: tuple[str, ...]) -> np.ndarray:
    """Replies whose words can be what the unit sends, (n,) bool: a Z-Y-X Euler pitch is
    within +-90 deg = +-2^14 counts (360 deg / 2^16 per count); a quaternion component within
    +-1 (:data:`QUAT_LIMIT`). Rates, accelerations and fields use their whole range."""
    ok = np.ones(len(words), bool)
    k = 0
    for f in fields:
        w = words[:, k:k + _SIZE[f]].astype(np.int32)
        if f == "euler":
            ok &= np.abs(w[:, 1]) <= 1 << 14
        elif f == "quat":
            ok &= np.all(np.abs(w) <= QUAT_LIMIT, axis=1)
        k += _SIZE[f]
    return ok


class GX1Decoder(FramedDecoder):
    """Every data reply of the table, in any mix; one timer unwrapped across all of them."""

    def __init__(self, instrument: GX1):
        super().__init__(instrument, {cmd: packet_length(cmd) for cmd in PACKETS}, _check)
        self.timer = Timer16(down=False)  # counts up [I]

    def decode(self, arr: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
               offset: int) -> dict[str, Records]:
        inst: GX1 = self.instrument
        keep = np.ones(len(starts), bool)
        for cmd in np.unique(arr[starts]).tolist():
            idx = np.flatnonzero(arr[starts] == cmd)
            L = packet_length(cmd)
            keep[idx] = _plausible(np.ascontiguousarray(
                gather(arr, starts[idx], L)[:, 1:L - 4]).view(">i2"), PACKETS[cmd])
        if not keep.all():  # damaged replies the 16-bit sum let through (docs: Corruption)
            self.counters.bad_records += int((~keep).sum())
            starts, lengths = starts[keep], lengths[keep]
            if not len(starts):
                return {}
        # the timer word is the last before the checksum
        ticks = (arr[starts + lengths - 4].astype(np.int64) << 8) | arr[starts + lengths - 3]
        total, _ = self.timer(ticks)
        t_dev_s = total * inst.options.tick_s
        byte_end = offset + starts + lengths
        sc = inst.scales()
        parts: dict[str, list[tuple[np.ndarray, Records]]] = {}
        headers = arr[starts]
        for cmd in np.unique(headers).tolist():
            idx = np.flatnonzero(headers == cmd)
            L = packet_length(cmd)
            words = np.ascontiguousarray(gather(arr, starts[idx], L)[:, 1:L - 4]).view(">i2")
            common = {"timer_ticks": ticks[idx].astype(np.uint16), "t_dev_s": t_dev_s[idx],
                      "byte_end": byte_end[idx].astype(np.int64)}
            got: dict[str, Records] = {}
            k = 0
            for f in PACKETS[cmd]:
                v = words[:, k:k + _SIZE[f]] * sc[f]
                k += _SIZE[f]
                rec = got.setdefault(_STREAM_OF[f], {})
                if f == "euler":
                    rec.update(roll_rad=v[:, 0], pitch_rad=v[:, 1], yaw_rad=v[:, 2])
                else:
                    rec[{"accel": "accel_mps2", "rate": "gyro_radps", "mag": "mag_T",
                         "quat": "q"}[f]] = v
            for stream, rec in got.items():
                parts.setdefault(stream, []).append(
                    (idx, {**rec, **{n: a.copy() for n, a in common.items()}}))
        out: dict[str, Records] = {}
        for stream, items in parts.items():
            if len(items) == 1:
                out[stream] = items[0][1]
                continue
            order = np.argsort(np.concatenate([i for i, _ in items]), kind="stable")
            out[stream] = select({k: np.concatenate([r[k] for _, r in items])
                                  for k in items[0][1]}, order)
        return out


#: bytes of each command the emulator understands (research 2.4); the rest are 1 byte
_CMD_LEN = {0x10: 3, 0x28: 3, 0x29: 7, 0x0F: 4, 0x11: 4}


class GX1Emulator(Emulator):
    """A 3DM-GX1: answers the data commands of :data:`PACKETS` (0x02..0x0E, 0x12, 0x31) with
    one reply from the current record, 0x10 continuous mode (streams the records as their
    ``t_s`` comes), 0x28/0x29 EEPROM read/write, 0xF0 firmware, 0xF1 serial number, 0x06 gyro
    bias capture. Sends nothing on its own before ``10 00 <cmd>``."""

    def __init__(self, inst: GX1, records: dict[str, Records] | None, *,
                 eeprom: dict[int, int] | None, firmware: int, serial_number: int):
        o = inst.options
        self.eeprom = {EEPROM_GYRO: round(o.gyro_gain), EEPROM_ACCEL: round(o.accel_gain),
                       EEPROM_MAG: round(o.mag_gain), **(eeprom or {})}
        # encode with the gains the emulated unit holds
        self.inst = GX1(attrs.evolve(o, gyro_gain=float(self.eeprom[EEPROM_GYRO]),
                                     accel_gain=float(self.eeprom[EEPROM_ACCEL]),
                                     mag_gain=float(self.eeprom[EEPROM_MAG])))
        if records is None:
            n = 6000
            records = {"inertial": {"t_s": np.arange(n) * 0.01,
                                    "accel_mps2": np.tile([0.0, 0.0, -o.g_mps2], (n, 1))}}
        self.cols, self.t_s = merge_timed(records, "gx1")
        self.firmware, self.serial_number = firmware, serial_number
        self.continuous = 0
        self._now = 0.0
        self._next = 0
        self._pending = b""
        self._encoded: dict[int, Encoded] = {}

    def _ticks(self) -> int:
        return round(self._now / self.inst.options.tick_s) % TIMER_MODULUS

    def _span(self, cmd: int, i: int, j: int) -> bytes:
        if j <= i:
            return b""
        if cmd not in self._encoded:
            self._encoded[cmd] = self.inst.encode_packets(cmd, self.cols)
        enc = self._encoded[cmd]
        a = int(enc.ends[i - 1]) if i else 0
        return enc.data[a:int(enc.ends[j - 1])]

    def handle(self, data: bytes) -> bytes:
        buf = self._pending + bytes(data)
        out = bytearray()
        while buf:
            cmd = buf[0]
            n = _CMD_LEN.get(cmd, 1)
            if len(buf) < n:
                break
            msg, buf = buf[:n], buf[n:]
            out += self._answer(cmd, msg)
        self._pending = buf
        return bytes(out)

    def _answer(self, cmd: int, msg: bytes) -> bytes:
        if cmd in PACKETS:  # polled: the current record (the last due, else the first)
            i = max(int(np.searchsorted(self.t_s, self._now, side="right")) - 1, 0)
            return self._span(cmd, i, min(i + 1, len(self.t_s)))
        if cmd == 0x10 and msg[1] == 0 and (msg[2] == 0 or msg[2] in PACKETS):
            self.continuous = msg[2]
            self._next = int(np.searchsorted(self.t_s, self._now, side="right"))
            return _reply(0x10, [msg[2], self._ticks()])
        if cmd == 0x28:
            addr = int.from_bytes(msg[1:3], "big")
            return _reply(0x28, [self.eeprom.get(addr, 0), self._ticks()])
        if cmd == 0x29 and msg[1] == 0x71 and msg[6] == 0xAA:
            addr, value = int.from_bytes(msg[2:4], "big"), int.from_bytes(msg[4:6], "big")
            self.eeprom[addr] = value
            return _reply(0x29, [value, self._ticks()])
        if cmd == 0xF0:
            return _reply(0xF0, [self.firmware])
        if cmd == 0xF1:
            return _reply(0xF1, [self.serial_number])
        if cmd == 0x06:
            return _reply(0x06, [self._ticks()])
        return b""  # unknown byte: the unit ignores it

    def poll(self, t_s: float) -> bytes:
        self._now = t_s
        j = int(np.searchsorted(self.t_s, t_s, side="right"))
        i, self._next = self._next, max(self._next, j)
        return self._span(self.continuous, i, j) if self.continuous else b""
