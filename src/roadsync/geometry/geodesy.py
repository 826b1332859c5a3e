"""WGS84 geodetic <-> local east-north-up (ENU), bearings and distances.

Degrees at the edges, metres for lengths. The exact conversions go through pymap3d;
:class:`TangentPlane` is a fast second-order fit of the same mapping around one anchor,
for hot paths (localising millions of boxes), accurate to well under a millimetre within
a few kilometres of the anchor (tested against pymap3d).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TangentPlane",
    "bearing_distance_from_enu",
    "enu_from_geodetic",
    "geodetic_from_enu",
    "wrap_deg",
]

FloatArray = NDArray[np.float64]


def enu_from_geodetic(
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    lat0_deg: float,
    lon0_deg: float,
    alt_m: ArrayLike = 0.0,
    alt0_m: float = 0.0,
) -> FloatArray:
    """East, north, up (metres, last axis of size 3) of points relative to an anchor."""
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, dtype=float),
        np.asarray(lon_deg, dtype=float),
        np.asarray(alt_m, dtype=float),
        lat0_deg,
        lon0_deg,
        alt0_m,
    )
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(float)


def geodetic_from_enu(
    points_enu: ArrayLike, lat0_deg: float, lon0_deg: float, alt0_m: float = 0.0
) -> FloatArray:
    """Latitude, longitude (degrees) and altitude (metres) of ENU points, last axis 3."""
    p = np.asarray(points_enu, dtype=float)
    if p.shape[-1] == 2:
        p = np.concatenate([p, np.zeros((*p.shape[:-1], 1))], axis=-1)
    if p.shape[-1] != 3:
        raise ValueError(f"points_enu: expected shape (..., 2) or (..., 3), got {p.shape}")
    lat, lon, alt = pymap3d.enu2geodetic(
        p[..., 0], p[..., 1], p[..., 2], lat0_deg, lon0_deg, alt0_m
    )
    return np.stack(np.broadcast_arrays(lat, lon, alt), axis=-1).astype(float)


def wrap_deg(angle_deg: ArrayLike, centre_deg: float = 0.0) -> FloatArray:
    """Wrap angles into [centre - 180, centre + 180)."""
    a = np.asarray(angle_deg, dtype=float)
    return (a - centre_deg + 180.0) % 360.0 - 180.0 + centre_deg


def bearing_distance_from_enu(points_enu: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Bearing (degrees clockwise from north, [0, 360)) and horizontal distance (m)."""
    p = np.asarray(points_enu, dtype=float)
    bearing = np.degrees(np.arctan2(p[..., 0], p[..., 1])) % 360.0
    return bearing, np.hypot(p[..., 0], p[..., 1])


def _design(east: FloatArray, north: FloatArray) -> FloatArray:
    return np.stack(
        [
            np.ones_like(east),
            east,
            north,
            east * east,
            east * north,
            north * north,
            east**3,
            east * east * north,
            east * north * north,
            north**3,
        ],
        axis=-1,
    )


@dataclass(frozen=True)
class TangentPlane:
    """Fast ENU (road plane, up = 0) <-> lat/lon around one anchor.

    A cubic polynomial in (east, north) fitted to pymap3d on a grid of +-``radius_m``.
    """

    lat0_deg: float
    lon0_deg: float
    radius_m: float = 3000.0
    _coef: FloatArray = field(init=False, repr=False, compare=False)
    _inv: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not -90.0 <= self.lat0_deg <= 90.0:
            raise ValueError(f"lat0_deg: expected a latitude in [-90, 90], got {self.lat0_deg}")
        g = np.linspace(-self.radius_m, self.radius_m, 21)
        east, north = (a.ravel() for a in np.meshgrid(g, g))
        geo = geodetic_from_enu(np.stack([east, north], axis=-1), self.lat0_deg, self.lon0_deg)
        dlat, dlon = geo[:, 0] - self.lat0_deg, geo[:, 1] - self.lon0_deg
        coef, *_ = np.linalg.lstsq(_design(east, north), np.stack([dlat, dlon], -1), rcond=None)
        # inverse: scale degrees to metres-ish so the fit is well conditioned
        s = 1e5
        inv, *_ = np.linalg.lstsq(
            _design(dlat * s, dlon * s), np.stack([east, north], -1), rcond=None
        )
        object.__setattr__(self, "_coef", coef)
        object.__setattr__(self, "_inv", inv)

    def geodetic(self, east_m: ArrayLike, north_m: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(lat, lon) in degrees of road-plane points."""
        d = _design(np.asarray(east_m, dtype=float), np.asarray(north_m, dtype=float)) @ self._coef
        lat = self.lat0_deg + d[..., 0]
        lon = self.lon0_deg + d[..., 1]
        return lat, lon

    def enu(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> FloatArray:
        """(east, north) in metres, last axis 2."""
        s = 1e5
        a = (np.asarray(lat_deg, dtype=float) - self.lat0_deg) * s
        b = (np.asarray(lon_deg, dtype=float) - self.lon0_deg) * s
        return _design(a, b) @ self._inv
