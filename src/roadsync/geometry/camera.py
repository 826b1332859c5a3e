"""The pinhole camera over a road plane, in a local ENU frame (metres, z up).

Conventions (shared/spec/data-format.md): heading clockwise from north, pitch positive
looking down, roll positive when the image appears rotated clockwise to the viewer, all
against the level (gravity) frame. Camera axes follow OpenCV: x right, y down, z forward;
``x_cam = R @ x_enu + t``, then ``K`` (``fx``, ``fy``, ``cx``, ``cy``: non-square pixels
and an off-centre principal point) and OpenCV's distortion (``dist``: k1 k2 p1 p2 [k3]).
The road is the plane ``z = road_slope_e * e + road_slope_n * n`` through the frame's
origin (level by default); ``height_m`` is the optical centre's height above the road
under it. Every function works on the last axis, so batches of points come free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roadsync.geometry.distortion import (
    check_coefficients,
    distort,
    radius_limit,
    undistort_xy,
)

__all__ = [
    "PinholeCamera",
    "angles_from_rotation",
    "focal_from_vfov",
    "headings_in_frame",
    "hfov_from_vfov",
    "ideal_boxes",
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
    # in plain floats, component by component (a solver asks for thousands of these;
    # the same arithmetic as on 3-vectors: level forward (sin h, cos h, 0), right
    # (cos h, -sin h, 0), down (0, 0, -1), pitched, then rolled)
    ch, sh, cp, sp, cr, sr = (
        math.cos(h),
        math.sin(h),
        math.cos(p),
        math.sin(p),
        math.cos(r),
        math.sin(r),
    )
    level, right, down = (sh, ch, 0.0), (ch, -sh, 0.0), (0.0, 0.0, -1.0)
    forward = [cp * a + sp * d for a, d in zip(level, down, strict=True)]
    down_p = [-sp * a + cp * d for a, d in zip(level, down, strict=True)]
    right_r = [cr * a - sr * d for a, d in zip(right, down_p, strict=True)]
    down_r = [sr * a + cr * d for a, d in zip(right, down_p, strict=True)]
    return np.array([right_r, down_r, forward])


def angles_from_rotation(r: ArrayLike) -> tuple[float, float, float]:
    """(heading, pitch, roll) in degrees of a rotation ENU -> camera (the inverse of
    :func:`rotation_enu_to_cam`)."""
    m = np.asarray(r, dtype=float)
    fwd, right_r = m[2], m[0]
    heading = math.atan2(fwd[0], fwd[1])
    pitch = math.asin(float(np.clip(-fwd[2], -1.0, 1.0)))
    right = np.array([math.cos(heading), -math.sin(heading), 0.0])
    level = np.array([math.sin(heading), math.cos(heading), 0.0])
    down_p = -math.sin(pitch) * level + math.cos(pitch) * np.array([0.0, 0.0, -1.0])
    roll = math.atan2(-float(right_r @ down_p), float(right_r @ right))
    return math.degrees(heading) % 360.0, math.degrees(pitch), math.degrees(roll)


def _rotation_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """The smallest rotation taking unit vector a onto unit vector b (Rodrigues)."""
    v = np.cross(a, b)
    c = float(a @ b)
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        return np.eye(3)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]]) / s
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera above a road plane in a local ENU frame.

    ``east_m``/``north_m`` place the optical centre relative to the frame's origin (the
    camera's reported position); ``height_m`` is its height above the road under it.
    ``focal_px`` is the geometric mean of ``fx`` and ``fy``; ``aspect`` = fx / fy.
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
    aspect: float = 1.0
    dist: tuple[float, ...] = ()
    road_slope_e: float = 0.0
    road_slope_n: float = 0.0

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
            "aspect": self.aspect,
            "road_slope_e": self.road_slope_e,
            "road_slope_n": self.road_slope_n,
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
        if not 0.2 < self.aspect < 5.0:
            raise ValueError(f"aspect: expected fx / fy in (0.2, 5), got {self.aspect}")
        if max(abs(self.road_slope_e), abs(self.road_slope_n)) > 0.5:
            raise ValueError(
                "road_slope_e, road_slope_n: expected a road slope within +-0.5 (27 deg), got "
                f"{self.road_slope_e}, {self.road_slope_n}"
            )
        coeffs = check_coefficients(self.dist)
        object.__setattr__(self, "dist", coeffs if any(coeffs) else ())
        # plain floats (a 0-d array from numpy would make the camera unhashable, and a
        # camera is a cache key: the lens's bow, a solve's footprints)
        for name, value in values.items():
            object.__setattr__(self, name, float(value))
        object.__setattr__(self, "cx", self.width / 2.0 if self.cx is None else float(self.cx))
        object.__setattr__(self, "cy", self.height / 2.0 if self.cy is None else float(self.cy))

    # ------------------------------------------------------------------ derived
    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) in pixels (set in ``__post_init__``: never None)."""
        return float(self.cx or 0.0), float(self.cy or 0.0)

    @property
    def fx(self) -> float:
        return self.focal_px * math.sqrt(self.aspect)

    @property
    def fy(self) -> float:
        return self.focal_px / math.sqrt(self.aspect)

    @property
    def vfov_deg(self) -> float:
        return float(vfov_from_focal(self.fy, self.height))

    @property
    def hfov_deg(self) -> float:
        return float(vfov_from_focal(self.fx, self.width))

    @property
    def K(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def R(self) -> FloatArray:
        return rotation_enu_to_cam(self.heading_deg, self.pitch_deg, self.roll_deg)

    @property
    def tilted(self) -> bool:
        return self.road_slope_e != 0.0 or self.road_slope_n != 0.0

    @property
    def road_normal(self) -> FloatArray:
        """Unit normal (up) of the road plane in ENU."""
        n = np.array([-self.road_slope_e, -self.road_slope_n, 1.0])
        return n / np.linalg.norm(n)

    def road_z(self, east_m: ArrayLike, north_m: ArrayLike) -> FloatArray:
        """Height of the road plane at ENU points."""
        return np.asarray(
            self.road_slope_e * np.asarray(east_m, dtype=float)
            + self.road_slope_n * np.asarray(north_m, dtype=float)
        )

    @property
    def centre_enu(self) -> FloatArray:
        z = float(self.road_z(self.east_m, self.north_m)) + self.height_m
        return np.array([self.east_m, self.north_m, z])

    @property
    def t(self) -> FloatArray:
        return -self.R @ self.centre_enu

    def with_(self, **changes: float) -> PinholeCamera:
        """A copy with some parameters changed."""
        return replace(self, **changes)  # type: ignore[arg-type]

    def without_distortion(self) -> PinholeCamera:
        """The same camera with an ideal lens (pixels as ``ideal_pixels`` gives them)."""
        return replace(self, dist=()) if self.dist else self

    def road_frame(self) -> tuple[PinholeCamera, FloatArray]:
        """The camera over a level road in the road plane's own frame, and the rotation
        Q (ENU -> road frame, x_road = Q x_enu) that defines it. Heading, pitch, roll and
        height are then against the road plane; the lens is kept."""
        if not self.tilted:
            return self, np.eye(3)
        q = _rotation_between(self.road_normal, np.array([0.0, 0.0, 1.0]))
        c = q @ self.centre_enu
        heading, pitch, roll = angles_from_rotation(self.R @ q.T)
        level = replace(
            self,
            heading_deg=heading,
            pitch_deg=pitch,
            roll_deg=roll,
            height_m=float(c[2]),
            east_m=float(c[0]),
            north_m=float(c[1]),
            road_slope_e=0.0,
            road_slope_n=0.0,
        )
        return level, q

    # ------------------------------------------------------------------ lens
    def ideal_pixels(self, uv_px: ArrayLike) -> FloatArray:
        """Pixels (..., 2) with the lens distortion removed (same K); a no-op without it."""
        uv = _last_axis(uv_px, 2, "uv_px")
        if not self.dist:
            return uv
        cx, cy = self.principal_point
        xn = (uv[..., 0] - cx) / self.fx
        yn = (uv[..., 1] - cy) / self.fy
        ux, uy = undistort_xy(xn, yn, self.dist)
        return np.stack([ux * self.fx + cx, uy * self.fy + cy], -1)

    def distorted_pixels(self, uv_ideal_px: ArrayLike) -> FloatArray:
        """Pixels (..., 2) seen through the lens of ideal pinhole pixels (same K)."""
        uv = _last_axis(uv_ideal_px, 2, "uv_ideal_px")
        if not self.dist:
            return uv
        cx, cy = self.principal_point
        xn = (uv[..., 0] - cx) / self.fx
        yn = (uv[..., 1] - cy) / self.fy
        d = distort(np.stack([xn, yn], axis=-1), self.dist)
        return np.stack([d[..., 0] * self.fx + cx, d[..., 1] * self.fy + cy], -1)

    # ------------------------------------------------------------------ maps
    def project(self, points_enu: ArrayLike) -> FloatArray:
        """Pixels (..., 2) of ENU points (..., 3), through the lens; NaN for points behind
        the camera."""
        p = _last_axis(points_enu, 3, "points_enu")
        cam = (p - self.centre_enu) @ self.R.T
        z = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = cam[..., 0] / z
            yn = cam[..., 1] / z
        if self.dist:
            # beyond the radius where OpenCV's polynomial turns back the model is no lens:
            # such a point (far off the view) has no pixel
            far = np.hypot(xn, yn) > radius_limit(self.dist)
            d = distort(np.stack([xn, yn], axis=-1), self.dist)
            xn, yn = np.where(far, np.nan, d[..., 0]), np.where(far, np.nan, d[..., 1])
        uv = np.stack(
            [self.fx * xn + float(self.cx or 0.0), self.fy * yn + float(self.cy or 0.0)], -1
        )
        uv[z <= 1e-9] = np.nan
        return uv

    def rays_enu(self, uv_px: ArrayLike) -> FloatArray:
        """Unnormalised viewing directions (..., 3) in ENU of pixels (..., 2)."""
        uv = self.ideal_pixels(uv_px)
        a = self.R.T @ np.linalg.inv(self.K)
        return uv[..., 0:1] * a[:, 0] + uv[..., 1:2] * a[:, 1] + a[:, 2]

    def ground_from_pixel(self, uv_px: ArrayLike, ground_z_m: ArrayLike = 0.0) -> FloatArray:
        """Intersection (..., 3) of pixel rays with the road plane raised by ground_z_m
        (z = road_z(e, n) + ground_z_m).

        NaN where the ray does not meet the plane in front of the camera (at or above
        the horizon).
        """
        ray = self.rays_enu(uv_px)
        c = self.centre_enu
        normal = np.array([-self.road_slope_e, -self.road_slope_n, 1.0])
        # plane: normal . x = ground_z_m (the plane passes through the origin, raised)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (np.asarray(ground_z_m, dtype=float) - normal @ c) / (ray @ normal)
        lam = np.where(lam > 0, lam, np.nan)
        return np.stack(
            np.broadcast_arrays(
                c[0] + lam * ray[..., 0], c[1] + lam * ray[..., 1], c[2] + lam * ray[..., 2]
            ),
            axis=-1,
        )

    def horizon_row(self, u_px: ArrayLike) -> FloatArray:
        """Image row of the horizon (vanishing line of the road plane) at columns u_px, in
        ideal (undistorted) pixels."""
        # the horizon is where the ray runs along the road: (R^T K^-1 [u, v, 1]) . n = 0
        a = (self.road_normal @ self.R.T) @ np.linalg.inv(self.K)
        u = np.asarray(u_px, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray(-(a[0] * u + a[2]) / a[1])


def headings_in_frame(heading_deg: ArrayLike, q: ArrayLike) -> FloatArray:
    """Compass headings (degrees) of level directions, as headings in the frame x' = q x
    (such as a tilted road's, see ``PinholeCamera.road_frame``)."""
    h = np.radians(np.asarray(heading_deg, dtype=float))
    d = np.stack([np.sin(h), np.cos(h), np.zeros_like(h)], axis=-1) @ np.asarray(q).T
    return np.asarray(np.degrees(np.arctan2(d[..., 0], d[..., 1])))


def ideal_boxes(cam: PinholeCamera, boxes_px: ArrayLike) -> FloatArray:
    """Boxes (n, 4: x1 y1 x2 y2) with the lens distortion taken out: each edge moved as
    its midpoint moves. Exact at the midpoints only: a detected box bounds the distorted
    corners, so on an 8 mm traffic lens this is 0.2-4 px off near the border (worst on
    the top edge); the localiser and the fit refine it from the vehicle's own projected
    box (``footprint_centres``, the fit's box data). A copy of the boxes if no lens."""
    b = np.array(boxes_px, dtype=float).reshape(-1, 4)
    if not cam.dist:
        return b
    xc, yc = 0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3])
    mids = np.stack(
        [
            np.stack([b[:, 0], yc], -1),
            np.stack([xc, b[:, 1]], -1),
            np.stack([b[:, 2], yc], -1),
            np.stack([xc, b[:, 3]], -1),
        ],
        axis=1,
    )
    und = cam.ideal_pixels(mids)
    return np.stack([und[:, 0, 0], und[:, 1, 1], und[:, 2, 0], und[:, 3, 1]], axis=1)


def _last_axis(x: ArrayLike, size: int, name: str) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name}: expected shape (..., {size}), got {arr.shape}")
    return arr
