"""OpenCV's lens distortion model (k1, k2, p1, p2[, k3]) on normalised image coordinates.

``distort`` is OpenCV's forward model (``cv2.projectPoints``); ``undistort`` its inverse,
solved by Newton's method on the 2 x 2 Jacobian (exact to 1e-12 for the mild distortion of
traffic cameras, where OpenCV's fixed-point ``undistortPoints`` stops at its iteration
count). Both work on the last axis: ``(..., 2)``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["check_coefficients", "distort", "radius_limit", "undistort", "undistort_xy"]

_R_MAX = 10.0  # normalised radius (84 deg off axis): nothing beyond matters for an image

FloatArray = NDArray[np.float64]


def check_coefficients(dist: ArrayLike) -> tuple[float, float, float, float, float]:
    """(k1, k2, p1, p2, k3) from 4 or 5 OpenCV coefficients (k3 = 0 when 4 are given)."""
    d = [float(x) for x in np.asarray(dist, dtype=float).reshape(-1)]
    if len(d) not in (0, 4, 5):
        raise ValueError(f"dist: expected 4 or 5 OpenCV coefficients (k1 k2 p1 p2 [k3]), got {d}")
    if not all(np.isfinite(d)):
        raise ValueError(f"dist: expected finite numbers, got {d}")
    d = (d + [0.0] * 5)[:5]
    return d[0], d[1], d[2], d[3], d[4]


@lru_cache(maxsize=64)
def _radius_limit(coeffs: tuple[float, float, float, float, float]) -> float:
    k1, k2, _, _, k3 = coeffs
    r = np.linspace(0.0, _R_MAX, 100_001)
    r2 = r * r
    slope = 1.0 + r2 * (3.0 * k1 + r2 * (5.0 * k2 + r2 * 7.0 * k3))
    turn = np.flatnonzero(slope <= 0.02)
    return float(r[max(int(turn[0]) - 1, 0)]) if len(turn) else _R_MAX


def radius_limit(dist: ArrayLike) -> float:
    """The largest ideal normalised radius (at most 10) up to which OpenCV's radial
    polynomial r (1 + k1 r^2 + k2 r^4 + k3 r^6) still grows: beyond it the model is no
    lens (it turns back, and a point far outside the view would land in the image)."""
    c = check_coefficients(dist)
    return _radius_limit(c) if any(c) else _R_MAX


def _terms(x: FloatArray, y: FloatArray, c: tuple[float, ...]) -> tuple[FloatArray, ...]:
    k1, k2, p1, p2, k3 = c
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return r2, radial, xd, yd


def distort(xy: ArrayLike, dist: ArrayLike) -> FloatArray:
    """Distorted normalised coordinates (..., 2) of ideal ones (OpenCV's model)."""
    c = check_coefficients(dist)
    p = np.asarray(xy, dtype=float)
    _, _, xd, yd = _terms(p[..., 0], p[..., 1], c)
    return np.stack([xd, yd], axis=-1)


def undistort(xy_distorted: ArrayLike, dist: ArrayLike, iterations: int = 8) -> FloatArray:
    """Ideal normalised coordinates (..., 2) whose distortion is ``xy_distorted``; NaN
    for a point the lens cannot produce (beyond the radius where it turns back)."""
    target = np.asarray(xy_distorted, dtype=float)
    x, y = undistort_xy(target[..., 0], target[..., 1], dist, iterations)
    return np.stack([x, y], axis=-1)


def undistort_xy(
    tx: ArrayLike, ty: ArrayLike, dist: ArrayLike, iterations: int = 8
) -> tuple[FloatArray, FloatArray]:
    """As ``undistort``, on the coordinates apart (x, y arrays of one shape)."""
    c = check_coefficients(dist)
    k1, k2, p1, p2, k3 = c
    tx, ty = np.array(tx, dtype=float), np.array(ty, dtype=float)  # contiguous copies
    x, y = tx.copy(), ty.copy()
    for _ in range(iterations):
        r2, radial, xd, yd = _terms(x, y, c)
        d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        a = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x  # d xd / dx
        b = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y  # d xd / dy (= d yd / dx)
        d = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x  # d yd / dy
        ex, ey = xd - tx, yd - ty
        det = a * d - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            x = x - (d * ex - b * ey) / det
            y = y - (a * ey - b * ex) / det
    # a pixel the lens cannot produce (beyond the polynomial's turn, or where Newton did
    # not land on it) has no ideal point
    _, _, xd, yd = _terms(x, y, c)
    with np.errstate(invalid="ignore"):
        bad = (np.hypot(xd - tx, yd - ty) > 1e-6 * (1.0 + np.hypot(tx, ty))) | (
            np.hypot(x, y) > radius_limit(c)
        )
    return np.where(bad, np.nan, x), np.where(bad, np.nan, y)
