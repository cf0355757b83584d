"""Tracks: the positions a source or filter produces, with their covariances.

A :class:`Track` is columnar: ``t_s`` (n,), ``enu_m`` (n, 3) in the grid of ``crs`` (east,
north, up; absolute grid coordinates, not offsets), ``cov_enu_m2`` (n, 3, 3). Velocity and
attitude are optional. Persistence is at the edge: :meth:`Track.to_h5` / :meth:`Track.from_h5`.
"""

from __future__ import annotations

import json
from typing import Any

import attrs
import numpy as np


def _as_array(name: str, optional: bool = False):
    def convert(value):
        if value is None and not optional:
            raise ValueError(f"Track.{name} is required")
        return None if value is None else np.asarray(value, dtype=np.float64)

    return convert


_SHAPES = {"enu_m": (3,), "cov_enu_m2": (3, 3), "vel_enu_mps": (3,),
          "cov_vel_m2ps2": (3, 3), "att_rpy_rad": (3,), "cov_att_rad2": (3, 3)}
_UNITS = {"t_s": "s", "enu_m": "m", "cov_enu_m2": "m^2", "vel_enu_mps": "m/s",
         "cov_vel_m2ps2": "m^2/s^2", "att_rpy_rad": "rad", "cov_att_rad2": "rad^2"}
TRACK_COLUMNS = tuple(_UNITS)  # the per-epoch columns


@attrs.frozen(eq=False)
class Track:
    """Positions over time.

    t_s : ndarray, shape (n,), session time (s), strictly increasing
    enu_m : ndarray, shape (n, 3), grid east, north, up (m) in ``crs``
    cov_enu_m2 : ndarray, shape (n, 3, 3), position covariance (m^2)
    vel_enu_mps, cov_vel_m2ps2 : optional (n, 3) and (n, 3, 3)
    att_rpy_rad, cov_att_rad2 : optional roll/pitch/yaw of the body in local NED (n, 3), (n, 3, 3)
    producer : name of the plugin instance that made it; options : its options as plain data
    crs : the CRS of ``enu_m`` (e.g. ``"EPSG:25832"``), or ``"local"`` for offsets from the start
    """

    t_s: np.ndarray = attrs.field(converter=_as_array("t_s"))
    enu_m: np.ndarray = attrs.field(converter=_as_array("enu_m"))
    cov_enu_m2: np.ndarray = attrs.field(converter=_as_array("cov_enu_m2"))
    vel_enu_mps: np.ndarray | None = attrs.field(
        default=None, converter=_as_array("vel_enu_mps", True))
    cov_vel_m2ps2: np.ndarray | None = attrs.field(
        default=None, converter=_as_array("cov_vel_m2ps2", True))
    att_rpy_rad: np.ndarray | None = attrs.field(
        default=None, converter=_as_array("att_rpy_rad", True))
    cov_att_rad2: np.ndarray | None = attrs.field(
        default=None, converter=_as_array("cov_att_rad2", True))
    producer: str = ""
    plugin: str = ""
    options: dict[str, Any] = attrs.field(factory=dict)
    crs: str = "local"

    def __attrs_post_init__(self):
        n = self.t_s.shape[0] if self.t_s.ndim == 1 else -1
        if n < 0:
            raise ValueError(f"Track.t_s must have shape (n,), got {self.t_s.shape}")
        for name, tail in _SHAPES.items():
            value = getattr(self, name)
            if value is not None and value.shape != (n, *tail):
                raise ValueError(f"Track.{name} must have shape {(n, *tail)}, got {value.shape}")
        if n > 1 and not np.all(np.diff(self.t_s) > 0):
            k = int(np.argmax(~(np.diff(self.t_s) > 0)))  # a NaN step too (NaN <= 0 is False)
            raise ValueError(f"Track.t_s must increase strictly; epoch {k + 1} "
                             f"(t={self.t_s[k + 1]:.6f} s) does not")

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def sigma_enu_m(self) -> np.ndarray:
        """Per-axis standard deviations (n, 3), m."""
        return np.sqrt(np.diagonal(self.cov_enu_m2, axis1=1, axis2=2))

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """Positions linearly interpolated at ``t_s`` (m, m, ...), shape (len(t_s), 3)."""
        return np.stack([np.interp(t_s, self.t_s, self.enu_m[:, i]) for i in range(3)], axis=1)

    def select(self, rows) -> Track:
        """The epochs ``rows`` (mask, indices or slice) of every per-epoch column."""
        return attrs.evolve(self, **{k: None if (v := getattr(self, k)) is None else v[rows]
                                     for k in TRACK_COLUMNS})

    # --- persistence -------------------------------------------------------------------
    def to_h5(self, group) -> None:
        """Write into an (empty) h5py group: one dataset per array, units as attributes."""
        for name, unit in _UNITS.items():
            if (value := getattr(self, name)) is None:
                continue
            # uncompressed: float tracks gained 11 % from gzip at 30 % of a 3 h run's time,
            # and lzf would shut out readers other than h5py (MATLAB, HDFView)
            ds = group.create_dataset(name, data=value)
            ds.attrs["unit"] = unit
        group.attrs.update({"kind": "track", "producer": self.producer, "plugin": self.plugin,
                            "options": json.dumps(self.options, default=str),
                            "crs": self.crs, "n": len(self)})

    @classmethod
    def from_h5(cls, group) -> Track:
        kw = {name: group[name][()] for name in _UNITS if name in group}
        a = group.attrs
        return cls(**kw, producer=str(a.get("producer", "")), plugin=str(a.get("plugin", "")),
                   options=json.loads(a.get("options", "{}")), crs=str(a.get("crs", "local")))


@attrs.frozen(eq=False)
class FusedResult:
    """What a filter returns: the forward (filtered) track, the smoothed track where it
    smooths, and any further arrays worth keeping (predicted states, innovations, ...), each
    a ``(array, unit)`` pair."""

    filtered: Track
    smoothed: Track | None = None
    extras: dict[str, tuple[np.ndarray, str]] = attrs.field(factory=dict)

    def to_h5(self, group) -> None:
        self.filtered.to_h5(group.create_group("filtered"))
        if self.smoothed is not None:
            self.smoothed.to_h5(group.create_group("smoothed"))
        for name, (value, unit) in self.extras.items():
            if f"extras/{name}" not in group:  # else spilled there during the run
                group.create_dataset(f"extras/{name}", data=value).attrs["unit"] = unit

    @classmethod
    def from_h5(cls, group) -> FusedResult:
        extras = {}
        if "extras" in group:
            extras = {k: (v[()], str(v.attrs.get("unit", ""))) for k, v in group["extras"].items()}
        smoothed = Track.from_h5(group["smoothed"]) if "smoothed" in group else None
        return cls(Track.from_h5(group["filtered"]), smoothed, extras)
