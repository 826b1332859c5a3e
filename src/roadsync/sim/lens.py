"""A simulated camera's lens: OpenCV's distortion, kept to the part where it is a lens.

OpenCV's radial polynomial r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6) is fitted to the image
and turns back beyond it (with k1 < 0 and no higher terms at r = 1 / sqrt(-3 k1)), so a
point far outside the view would land inside the image. The simulator clamps the ideal
radius of a point to the last radius where the polynomial still grows; such a point then
lands outside the image, where it belongs. :func:`check_lens` refuses a lens whose
polynomial turns back inside the image.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roadsync.geometry.camera import PinholeCamera
from roadsync.geometry.distortion import check_coefficients, distort, radius_limit

__all__ = ["check_lens", "project_through_lens", "radius_limit"]

FloatArray = NDArray[np.float64]
_R_MAX = 10.0  # normalised radius (84 deg off axis): nothing beyond matters for the image


def _radial(r: FloatArray, dist: tuple[float, ...]) -> FloatArray:
    k1, k2, _, _, k3 = check_coefficients(dist)
    r2 = r * r
    return np.asarray(r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))))


def _corner_radius(cam: PinholeCamera) -> float:
    """The distorted normalised radius of the image corner farthest from the principal
    point."""
    cx, cy = float(cam.cx or 0.0), float(cam.cy or 0.0)
    return max(
        math.hypot((u - cx) / cam.fx, (v - cy) / cam.fy)
        for u in (0.0, cam.width)
        for v in (0.0, cam.height)
    )


def check_lens(cam: PinholeCamera) -> None:
    """Refuse a lens whose distortion polynomial turns back inside the image."""
    if not cam.dist:
        return
    r_lim = radius_limit(cam.dist)
    reach = float(_radial(np.array([r_lim]), cam.dist)[0])
    if reach < 1.02 * _corner_radius(cam):
        raise ValueError(
            f"dist: {cam.dist} turns back at a distorted radius of {reach:.3g}, inside the "
            f"image (its corners are at {_corner_radius(cam):.3g}): not a lens"
        )


def project_through_lens(cam: PinholeCamera, points_enu: ArrayLike) -> FloatArray:
    """Pixels (..., 2) of ENU points (..., 3) through the lens, NaN behind the camera; a
    point beyond the lens's reach is moved in to it along its ray's image direction (it
    stays outside the image). Without distortion the same as ``cam.project``."""
    if not cam.dist:
        return cam.project(points_enu)
    p = np.asarray(points_enu, dtype=float)
    rel = (p - cam.centre_enu) @ cam.R.T
    z = rel[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = rel[..., :2] / z[..., None]
        r = np.hypot(xy[..., 0], xy[..., 1])
        scale = np.minimum(1.0, radius_limit(cam.dist) / r)
    xy = xy * np.where(np.isfinite(scale), scale, 1.0)[..., None]
    d = distort(xy, cam.dist)
    uv = np.stack(
        [cam.fx * d[..., 0] + float(cam.cx or 0.0), cam.fy * d[..., 1] + float(cam.cy or 0.0)], -1
    )
    uv[z <= 1e-9] = np.nan
    return uv
