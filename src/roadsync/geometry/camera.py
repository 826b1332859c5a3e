"""The exact pinhole camera over a flat road, in a local ENU frame (metres, z up).

Conventions (shared/spec/data-format.md): heading clockwise from north, pitch positive
looking down, roll positive when the image appears rotated clockwise to the viewer.
Camera axes follow OpenCV: x right, y down, z forward; ``x_cam = R @ x_enu + t``.
Every function works on the last axis, so batches of points come free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "PinholeCamera",
    "focal_from_vfov",
    "hfov_from_vfov",
    "rotation_enu_to_cam",
    "vfov_from_focal",
]

FloatArray = NDArray[np.float64]


def focal_from_vfov(vfov_deg: ArrayLike, height_px: float) -> FloatArray:
    """Focal length in pixels from the vertical field of view: f = h / (2 tan(vfov / 2))."""
    return np.asarray(height_px / (2.0 * np.tan(np.radians(vfov_deg) / 2.0)), dtype=float)


def vfov_from_focal(focal_px: ArrayLike, height_px: float) -> FloatArray:
    """Vertical field of view in degrees from the focal length in pixels."""
    return np.asarray(np.degrees(2.0 * np.arctan(height_px / (2.0 * np.asarray(focal_px)))))


def hfov_from_vfov(vfov_deg: ArrayLike, width_px: float, height_px: float) -> FloatArray:
    """Horizontal field of view (degrees) of square pixels: tan(h/2) = tan(v/2) * w / h."""
    half = np.arctan(np.tan(np.radians(vfov_deg) / 2.0) * width_px / height_px)
    return np.asarray(np.degrees(2.0 * half))


def rotation_enu_to_cam(heading_deg: float, pitch_deg: float, roll_deg: float) -> FloatArray:
    """Rotation taking ENU vectors into the OpenCV camera frame (rows: right, down, forward)."""
    h, p, r = (math.radians(a) for a in (heading_deg, pitch_deg, roll_deg))
    forward_level = np.array([math.sin(h), math.cos(h), 0.0])
    right = np.array([math.cos(h), -math.sin(h), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    forward = math.cos(p) * forward_level + math.sin(p) * down
    down_p = -math.sin(p) * forward_level + math.cos(p) * down
    right_r = math.cos(r) * right - math.sin(r) * down_p
    down_r = math.sin(r) * right + math.cos(r) * down_p
    return np.stack([right_r, down_r, forward])


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera above a flat road (z = 0) in a local ENU frame.

    ``east_m``/``north_m`` place the optical centre relative to the frame's origin (the
    camera's reported position); ``height_m`` is its height above the road.
    """

    width: int
    height: int
    focal_px: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float = 0.0
    height_m: float = 8.0
    cx: float | None = None
    cy: float | None = None
    east_m: float = 0.0
    north_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(
                    f"{name}: expected a positive image size, got {getattr(self, name)}"
                )
        values = {
            "focal_px": self.focal_px,
            "heading_deg": self.heading_deg,
            "pitch_deg": self.pitch_deg,
            "roll_deg": self.roll_deg,
            "height_m": self.height_m,
            "east_m": self.east_m,
            "north_m": self.north_m,
        }
        for name, value in values.items():
            if not math.isfinite(float(value)):
                raise ValueError(f"{name}: expected a finite number, got {value}")
        if self.focal_px <= 0:
            raise ValueError(f"focal_px: expected > 0, got {self.focal_px}")
        if self.height_m <= 0:
            raise ValueError(f"height_m: expected a height above the road > 0, got {self.height_m}")
        if not -90.0 < self.pitch_deg < 90.0:
            raise ValueError(f"pitch_deg: expected in (-90, 90), got {self.pitch_deg}")
        if self.cx is None:
            object.__setattr__(self, "cx", self.width / 2.0)
        if self.cy is None:
            object.__setattr__(self, "cy", self.height / 2.0)

    # ------------------------------------------------------------------ derived
    @property
    def vfov_deg(self) -> float:
        return float(vfov_from_focal(self.focal_px, self.height))

    @property
    def hfov_deg(self) -> float:
        return float(hfov_from_vfov(self.vfov_deg, self.width, self.height))

    @property
    def K(self) -> FloatArray:
        return np.array(
            [[self.focal_px, 0.0, self.cx], [0.0, self.focal_px, self.cy], [0.0, 0.0, 1.0]]
        )

    @property
    def R(self) -> FloatArray:
        return rotation_enu_to_cam(self.heading_deg, self.pitch_deg, self.roll_deg)

    @property
    def centre_enu(self) -> FloatArray:
        return np.array([self.east_m, self.north_m, self.height_m])

    @property
    def t(self) -> FloatArray:
        return -self.R @ self.centre_enu

    def with_(self, **changes: float) -> PinholeCamera:
        """A copy with some parameters changed."""
        return replace(self, **changes)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ maps
    def project(self, points_enu: ArrayLike) -> FloatArray:
        """Pixels (..., 2) of ENU points (..., 3); NaN for points behind the camera."""
        p = _last_axis(points_enu, 3, "points_enu")
        cam = (p - self.centre_enu) @ self.R.T
        z = cam[..., 2]
        cx, cy = float(self.cx or 0.0), float(self.cy or 0.0)  # set in __post_init__
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.focal_px * cam[..., 0] / z + cx
            v = self.focal_px * cam[..., 1] / z + cy
        uv = np.stack([u, v], axis=-1)
        uv[z <= 1e-9] = np.nan
        return uv

    def rays_enu(self, uv_px: ArrayLike) -> FloatArray:
        """Unnormalised viewing directions (..., 3) in ENU of pixels (..., 2)."""
        uv = _last_axis(uv_px, 2, "uv_px")
        a = self.R.T @ np.linalg.inv(self.K)
        return uv[..., 0:1] * a[:, 0] + uv[..., 1:2] * a[:, 1] + a[:, 2]

    def ground_from_pixel(self, uv_px: ArrayLike, ground_z_m: ArrayLike = 0.0) -> FloatArray:
        """Intersection (..., 3) of pixel rays with the plane z = ground_z_m.

        NaN where the ray does not meet the plane in front of the camera (at or above
        the horizon).
        """
        uv = _last_axis(uv_px, 2, "uv_px")
        a = self.R.T @ np.linalg.inv(self.K)
        u, v = uv[..., 0], uv[..., 1]
        rx = a[0, 0] * u + a[0, 1] * v + a[0, 2]
        ry = a[1, 0] * u + a[1, 1] * v + a[1, 2]
        rz = a[2, 0] * u + a[2, 1] * v + a[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (np.asarray(ground_z_m, dtype=float) - self.height_m) / rz
        lam = np.where(lam > 0, lam, np.nan)
        return np.stack(
            np.broadcast_arrays(
                self.east_m + lam * rx, self.north_m + lam * ry, self.height_m + lam * rz
            ),
            axis=-1,
        )

    def horizon_row(self, u_px: ArrayLike) -> FloatArray:
        """Image row of the horizon (vanishing line of the road plane) at columns u_px."""
        # the horizon is where the ray is level: (R^T K^-1 [u, v, 1])_z = 0
        a = self.R.T @ np.linalg.inv(self.K)
        u = np.asarray(u_px, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray(-(a[2, 0] * u + a[2, 2]) / a[2, 1])


def _last_axis(x: ArrayLike, size: int, name: str) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name}: expected shape (..., {size}), got {arr.shape}")
    return arr
