"""The paper's localisation function L_phi, exactly as written (Li et al., section
"Geolocation Estimation"), vectorised over boxes, with its analytic Jacobian.

Parameters phi = (vfov, pitch, H, omega_h); the bottom centre (x, y) of a box maps to

    omega_c = hfov / w * (x - w / 2)                      (bearing linear in x)
    Y       = H * tan(pi/2 - pitch + atan((h/2 - y) / f)) (f = h / (2 tan(vfov / 2)))
    D       = Y / cos(omega_c)
    omega_d = omega_h + omega_c
    lat_v   = lat_c + D cos(omega_d) / (arc * 2 pi / 360)
    lon_v   = lon_c + D sin(omega_d) / (arc * cos(lat_v) * 2 pi / 360),  arc = 6371.393 km

Roll and the principal point are ignored, as in the paper. Angles in degrees at the edges.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roadsync.geometry.camera import hfov_from_vfov

__all__ = ["EARTH_ARC_M", "PaperParams", "paper_distance_bearing", "paper_geodetic"]

FloatArray = NDArray[np.float64]
EARTH_ARC_M = 6371.393 * 1000.0


@dataclass(frozen=True)
class PaperParams:
    """phi = {vfov, pitch, H, omega_h} of one camera (degrees and metres)."""

    vfov_deg: float
    pitch_deg: float
    height_m: float
    heading_deg: float

    def __post_init__(self) -> None:
        for name in ("vfov_deg", "pitch_deg", "height_m", "heading_deg"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value}")
            object.__setattr__(self, name, value)
        if not 0.0 < self.vfov_deg < 180.0:
            raise ValueError(f"vfov_deg: expected in (0, 180), got {self.vfov_deg}")
        if self.height_m <= 0.0:
            raise ValueError(f"height_m: expected > 0, got {self.height_m}")

    def as_array(self) -> FloatArray:
        return np.array(
            [self.vfov_deg, self.pitch_deg, self.height_m, self.heading_deg], dtype=float
        )

    @classmethod
    def from_array(cls, x: ArrayLike) -> PaperParams:
        v = np.asarray(x, dtype=float)
        return cls(float(v[0]), float(v[1]), float(v[2]), float(v[3]))


@overload
def paper_distance_bearing(
    x_px: ArrayLike,
    y_px: ArrayLike,
    width: int,
    height: int,
    params: PaperParams,
    *,
    jacobian: Literal[False] = ...,
) -> tuple[FloatArray, FloatArray]: ...


@overload
def paper_distance_bearing(
    x_px: ArrayLike,
    y_px: ArrayLike,
    width: int,
    height: int,
    params: PaperParams,
    *,
    jacobian: Literal[True],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]: ...


def paper_distance_bearing(
    x_px: ArrayLike,
    y_px: ArrayLike,
    width: int,
    height: int,
    params: PaperParams,
    *,
    jacobian: bool = False,
) -> tuple[FloatArray, FloatArray] | tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Distance D (m) and bearing omega_d (deg, unwrapped) of box bottoms.

    NaN where the pixel lies at or above the paper model's horizon. With ``jacobian``,
    also the derivatives (n, 4) of D and omega_d with respect to (vfov, pitch, H, heading).
    """
    x = np.asarray(x_px, dtype=float)
    y = np.asarray(y_px, dtype=float)
    alpha = np.radians(params.vfov_deg)
    theta = np.radians(params.pitch_deg)
    ratio = width / height
    tan_half = np.tan(alpha / 2.0)
    f = height / (2.0 * tan_half)
    hfov = np.radians(hfov_from_vfov(params.vfov_deg, width, height))
    xc = (x - width / 2.0) / width
    omega_c = hfov * xc
    c = height / 2.0 - y
    beta = np.pi / 2.0 - theta + np.arctan(c / f)
    valid = (beta > 0) & (beta < np.pi / 2.0)
    tan_b = np.where(valid, np.tan(beta), np.nan)
    Y = params.height_m * tan_b
    cos_c = np.cos(omega_c)
    D = Y / cos_c
    bearing = params.heading_deg + np.degrees(omega_c)
    if not jacobian:
        return D, bearing
    # d/dalpha of f, hfov, then chain through beta and omega_c
    df_da = -height / (4.0 * np.sin(alpha / 2.0) ** 2)
    dhfov_da = ratio / np.cos(alpha / 2.0) ** 2 / (1.0 + (ratio * tan_half) ** 2)
    domc_da = xc * dhfov_da
    dbeta_df = -c / (f * f + c * c)
    dY_dbeta = params.height_m / np.cos(beta) ** 2
    dD_dY = 1.0 / cos_c
    dD_domc = Y * np.sin(omega_c) / cos_c**2
    deg = np.pi / 180.0
    jd = np.stack(
        [
            (dD_dY * dY_dbeta * dbeta_df * df_da + dD_domc * domc_da) * deg,
            dD_dY * dY_dbeta * (-1.0) * deg,
            dD_dY * tan_b,
            np.zeros_like(D),
        ],
        axis=-1,
    )
    ja = np.stack(
        [
            np.degrees(domc_da) * deg * np.ones_like(D),
            np.zeros_like(D),
            np.zeros_like(D),
            np.ones_like(D),
        ],
        axis=-1,
    )
    return D, bearing, jd, ja


def paper_geodetic(
    distance_m: ArrayLike, bearing_deg: ArrayLike, lat_c_deg: float, lon_c_deg: float
) -> tuple[FloatArray, FloatArray]:
    """The paper's simplified lat/lon update (spherical Earth, arc = 6371.393 km)."""
    d = np.asarray(distance_m, dtype=float)
    w = np.radians(np.asarray(bearing_deg, dtype=float))
    metres_per_deg = EARTH_ARC_M * 2.0 * np.pi / 360.0
    lat = lat_c_deg + d * np.cos(w) / metres_per_deg
    lon = lon_c_deg + d * np.sin(w) / (metres_per_deg * np.cos(lat * np.pi / 180.0))
    return lat, lon
