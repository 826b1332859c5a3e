"""The pose of a radar or LiDAR on the road plane and what it measures (pure numpy).

Frames: the sensor frame has x forward along ``heading_deg`` (compass degrees, the radar's
boresight or the LiDAR's x axis), y to the left, z up; ENU is east, north, up anchored at
a point of the site. A radar's (range, azimuth clockwise from the boresight) is the
sensor-frame point (r cos a, -r sin a). The optimiser's parameters are packed and
unpacked here only (:meth:`SensorPose.pack`, :meth:`SensorPose.unpack`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

__all__ = [
    "SensorPose",
    "enu_from_sensor",
    "measured_point",
    "rotation_enu_to_sensor",
    "sensor_from_enu",
    "sensor_xy",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorPose:
    """Position (metres east, north of an ENU anchor), heading (compass degrees) and clock
    offset (sensor clock minus site clock: site time = sensor time - offset)."""

    east_m: float
    north_m: float
    heading_deg: float
    time_offset_s: float = 0.0

    def __post_init__(self) -> None:
        values = (self.east_m, self.north_m, self.heading_deg, self.time_offset_s)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"SensorPose: expected finite values, got {values}")

    def pack(self) -> FloatArray:
        """The optimiser's vector: east m, north m, heading rad, offset s."""
        return np.array(
            [self.east_m, self.north_m, math.radians(self.heading_deg), self.time_offset_s]
        )

    @classmethod
    def unpack(cls, x: ArrayLike) -> SensorPose:
        e, n, h, t = (float(v) for v in np.asarray(x, dtype=float))
        return cls(e, n, math.degrees(h) % 360.0, t)


def _axes(heading_rad: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """ENU unit vectors (..., 2) of the sensor's x (forward) and y (left) axes."""
    h = np.asarray(heading_rad, dtype=float)
    s, c = np.sin(h), np.cos(h)
    return np.stack([s, c], axis=-1), np.stack([-c, s], axis=-1)


def enu_from_sensor(xy: ArrayLike, pose: SensorPose | FloatArray) -> FloatArray:
    """Sensor-frame points (..., 2) as ENU east, north (..., 2) for a pose (or its
    packed vector)."""
    x = pose.pack() if isinstance(pose, SensorPose) else np.asarray(pose, dtype=float)
    p = np.asarray(xy, dtype=float)
    f, left = _axes(x[2])
    return x[:2] + p[..., :1] * f + p[..., 1:2] * left


def sensor_from_enu(en: ArrayLike, pose: SensorPose) -> FloatArray:
    """ENU east, north (..., 2) as sensor-frame x, y (..., 2): the inverse of
    :func:`enu_from_sensor`."""
    d = np.asarray(en, dtype=float) - np.array([pose.east_m, pose.north_m])
    f, left = _axes(math.radians(pose.heading_deg))
    return np.stack([d @ f, d @ left], axis=-1)


def rotation_enu_to_sensor(heading_deg: float) -> FloatArray:
    """R of x_sensor = R x_enu (3x3): rows are the sensor's x, y, z axes in ENU."""
    f, left = _axes(math.radians(heading_deg))
    return np.array([[f[0], f[1], 0.0], [left[0], left[1], 0.0], [0.0, 0.0, 1.0]])


def sensor_xy(tracks: pd.DataFrame, kind: str) -> FloatArray:
    """The sensor-frame points (n, 2) of a radar's or LiDAR's track rows."""
    if kind == "radar":
        r = tracks["range_m"].to_numpy(float)
        a = np.radians(tracks["azimuth_deg"].to_numpy(float))
        return np.stack([r * np.cos(a), -r * np.sin(a)], axis=-1)
    if kind == "lidar":
        return tracks[["x_m", "y_m"]].to_numpy(float)
    raise ValueError(f"kind: expected 'radar' or 'lidar', got {kind!r}")


def measured_point(
    kind: str,
    centre: FloatArray,
    forward: FloatArray,
    length_m: FloatArray,
    width_m: FloatArray,
    sensor_en: ArrayLike,
    full_view: float = 0.5,
    spread_m: float = 0.0,
) -> FloatArray:
    """Where on a vehicle's box (footprint ``centre`` (n, 2), unit ``forward`` axis
    (n, 2), size) a sensor at ``sensor_en`` reports it: a radar the box point nearest to
    it (the face it reflects from), a LiDAR's tracker the centre of the part of the box
    it sees (a face seen at an angle whose cosine is below ``full_view`` shows only that
    share of the extent behind it). A radar's reflections scatter along the faces it
    sees around the nearest point (``spread_m``, 1 sigma, clipped at the visible
    outline's ends): the expected point then lies inside a corner, by about 0.4 sigma
    along each face."""
    right = np.stack([forward[:, 1], -forward[:, 0]], axis=-1)
    p = np.asarray(sensor_en, dtype=float) - centre
    pl, pw = (p * forward).sum(-1), (p * right).sum(-1)
    hl, hw = length_m / 2.0, width_m / 2.0
    if kind == "radar":
        ql, qw = np.clip(pl, -hl, hl), np.clip(pw, -hw, hw)
        if spread_m > 0:
            ql, qw = _spread_along_faces(pl, pw, ql, qw, hl, hw, spread_m)
    else:
        r = np.maximum(np.hypot(pl, pw), 1e-6)
        seen_l = np.minimum(np.abs(pw) / r / full_view, 1.0)
        seen_w = np.minimum(np.abs(pl) / r / full_view, 1.0)
        ql = np.sign(pl) * hl * (1.0 - seen_l)
        qw = np.sign(pw) * hw * (1.0 - seen_w)
    return centre + ql[:, None] * forward + qw[:, None] * right


def _spread_along_faces(
    pl: FloatArray, pw: FloatArray, ql: FloatArray, qw: FloatArray, hl: FloatArray,
    hw: FloatArray, sigma: float,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """The expected box point (vehicle frame) of a reflection at arc position U = u + t,
    t ~ N(0, sigma^2), clipped to the visible outline [lo, hi]: the front/rear face
    (arc 0 to 2 hw) then the side (2 hw to 2 hw + 2 hl) from their shared corner c."""
    sl, sw = np.where(pl >= 0, 1.0, -1.0), np.where(pw >= 0, 1.0, -1.0)
    front, side = np.abs(pl) > hl, np.abs(pw) > hw
    c = 2 * hw
    u = np.where(front, qw * sw + hw, c + hl - ql * sl)
    lo = np.where(front, 0.0, c)
    hi = np.where(side, c + 2 * hl, c)

    def plus(a: FloatArray) -> FloatArray:  # E[(Y - a)+], Y ~ N(u, sigma^2)
        z = (u - a) / sigma
        return (u - a) * ndtr(z) + sigma * np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)

    def minus(a: FloatArray) -> FloatArray:  # E[(a - Y)+]
        z = (a - u) / sigma
        return (a - u) * ndtr(z) + sigma * np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)

    beyond = plus(c) - plus(hi)  # E[(U - c)+]: along the side, away from the corner
    before = minus(c) - minus(lo)  # E[(c - U)+]: along the front face, away from it
    return sl * (hl - beyond), sw * (hw - before)
