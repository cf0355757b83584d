"""Streams: the columnar records instruments produce, and the kinds sources consume.

A stream's data are *records*: a ``dict`` of equal-length numpy arrays, one per column
(columns may have a per-record shape, e.g. ``gyro_radps`` is ``(n, 3)``). There are no
per-sample Python objects. Every decoded stream carries ``byte_end`` (int64, the offset just
after the record's last byte in the instrument's raw byte stream), from which the core derives
``t_rx_s`` (host reception time) and then ``t_s`` (session time, see
:mod:`ns1002_core.nav.timebase`).

A stream declares a *kind*: a contract on its columns that lets any source consume any
instrument that provides the kind (a 3DM-GX1 in place of an IMU400CC, an odometer in place
of GPS distances). :data:`KINDS` lists them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import attrs
import numpy as np

Records = dict[str, np.ndarray]

#: kind -> (required columns, meaning). Units are SI in every required column.
KINDS: dict[str, tuple[tuple[str, ...], str]] = {
    "inertial": (("gyro_radps", "accel_mps2"),
                 "angular rate (rad/s) and specific force (m/s^2), (n, 3) each, sensor frame "
                 "X fwd / Y right / Z down, right-handed; specific force at rest level is "
                 "(0, 0, -g)"),
    "heading": (("heading_rad",),
                "heading clockwise from north (rad); the stream's `reference` attribute says "
                "'magnetic' or 'true'"),
    "grid_position": (("e_m", "n_m", "u_m"),
                      "projected grid position (m) in the instrument's CRS; `quality` and "
                      "`sigma_m` columns when known"),
    "geodetic_position": (("lat_rad", "lon_rad", "h_m"), "latitude, longitude (rad), height (m)"),
    "distance": (("distance_m",), "cumulative distance travelled (m)"),
    "attitude": (("roll_rad", "pitch_rad", "yaw_rad"),
                 "Euler angles Z-Y-X of the sensor frame in local level NED (rad)"),
    "levelling": (("bank_rad", "elevation_rad"), "roll and pitch from an inclinometer (rad)"),
    "magnetic": (("mag_T",), "magnetic flux density (T), (n, 3), sensor frame"),
    "velocity": (("vel_body_mps",), "velocity in the body frame (m/s), (n, 3)"),
    "other": ((), "anything else; no source consumes it by kind"),
}


@attrs.frozen
class Column:
    """One column of a stream: name (with its unit), numpy dtype, unit, per-record shape."""

    name: str
    dtype: str
    unit: str = ""
    doc: str = ""
    shape: tuple[int, ...] = ()


BYTE_END = Column("byte_end", "int64", "byte", "offset just after the record's last raw byte")
#: optional: decoders that know where a record starts give it, so the record is timed by its
#: first byte (a 75-byte sentence at 4800 baud takes 0.16 s to arrive)
BYTE_START = Column("byte_start", "int64", "byte", "offset of the record's first raw byte")


@attrs.frozen
class StreamSpec:
    """What an instrument produces on one stream.

    ``frame`` names the axes of vector columns; ``signs`` documents sign conventions (e.g.
    how the device's own convention was converted); ``attrs`` holds constant facts written
    to the stream's HDF5 group (e.g. ``reference = "magnetic"``).
    """

    name: str
    kind: str
    columns: tuple[Column, ...]
    doc: str = ""
    frame: str = ""
    signs: str = ""
    attrs: Mapping[str, str] = attrs.field(factory=dict)

    def __attrs_post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"stream {self.name!r}: unknown kind {self.kind!r}; "
                             f"use one of {', '.join(KINDS)}")
        names = {c.name for c in self.columns}
        missing = [c for c in KINDS[self.kind][0] if c not in names]
        if missing:
            raise ValueError(f"stream {self.name!r} of kind {self.kind!r} lacks the required "
                             f"columns {missing}")

    @property
    def all_columns(self) -> tuple[Column, ...]:
        return (*self.columns, BYTE_END)

    def empty(self) -> Records:
        return {c.name: np.empty((0, *c.shape), dtype=c.dtype) for c in self.all_columns}


def n_records(records: Mapping[str, np.ndarray]) -> int:
    for v in records.values():
        return len(v)
    return 0


def concat(parts: Iterable[Records], spec: StreamSpec | None = None) -> Records:
    """Join record batches column by column (an empty list gives ``spec.empty()``)."""
    parts = [p for p in parts if n_records(p)]
    if not parts:
        return spec.empty() if spec is not None else {}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def select(records: Records, mask_or_index) -> Records:
    return {k: v[mask_or_index] for k, v in records.items()}
