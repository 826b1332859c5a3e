"""Vanishing points of line segments: a sequential RANSAC over segment pairs.

Pure numpy. Points, lines and vanishing points are homogeneous 3-vectors in centred,
scaled image coordinates (``(x - cx) / s``, ``(y - cy) / s``, 1), so a vanishing point
at infinity (parallel segments) is an ordinary vector with a zero third component.
A segment agrees with a vanishing point when the line from its midpoint to the point
runs within a small angle of the segment; each candidate point is refined by least
squares on its inliers (the smallest eigenvector of their weighted line scatter, the
algebraic estimate), and its inliers are taken out before the next is searched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Segments", "VanishingPoint", "find_vanishing_points", "sin_angle_to_vp"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Segments:
    """Segments in centred, scaled coordinates: midpoints (n, 2), unit directions (n, 2),
    lengths in pixels (n,), and homogeneous lines with unit normals (n, 3)."""

    mid: FloatArray
    direction: FloatArray
    length_px: FloatArray
    lines: FloatArray

    @classmethod
    def from_pixels(
        cls, seg_px: FloatArray, centre_px: tuple[float, float], scale_px: float
    ) -> Segments:
        """From segments (n, 4: x1 y1 x2 y2) in pixels."""
        seg = np.asarray(seg_px, dtype=float).reshape(-1, 4)
        c = np.array(centre_px, dtype=float)
        p1, p2 = (seg[:, :2] - c) / scale_px, (seg[:, 2:] - c) / scale_px
        d = p2 - p1
        norm = np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        direction = d / norm
        normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)
        mid = 0.5 * (p1 + p2)
        lines = np.concatenate([normal, -np.sum(normal * mid, axis=1, keepdims=True)], axis=1)
        return cls(mid, direction, norm[:, 0] * scale_px, lines)

    def __len__(self) -> int:
        return len(self.length_px)

    def subset(self, index: NDArray[np.intp] | BoolArray) -> Segments:
        return Segments(
            self.mid[index], self.direction[index], self.length_px[index], self.lines[index]
        )


@dataclass(frozen=True)
class VanishingPoint:
    """A vanishing point (unit homogeneous 3-vector), its inlier mask and support (the
    summed length in pixels of its inliers)."""

    point: FloatArray
    inliers: BoolArray
    support_px: float


def sin_angle_to_vp(segs: Segments, vps: FloatArray, *, signed: bool = False) -> FloatArray:
    """|sin| of the angle between each segment and the line from its midpoint to each
    vanishing point: (n,) for one point (3,), (k, n) for k points (k, 3). ``signed``:
    the sine with its sign (smooth in the point, for least squares)."""
    v = np.asarray(vps, dtype=float)
    # the direction from the midpoint m towards v = (vx, vy, vz): v_xy - m vz
    dx = v[..., 0:1] - segs.mid[:, 0] * v[..., 2:3]
    dy = v[..., 1:2] - segs.mid[:, 1] * v[..., 2:3]
    cross = segs.direction[:, 0] * dy - segs.direction[:, 1] * dx
    norm = np.maximum(np.hypot(dx, dy), 1e-15)
    return np.asarray((cross if signed else np.abs(cross)) / norm)


def _refine(segs: Segments, inliers: BoolArray) -> FloatArray:
    """Least-squares vanishing point of the inliers: minimises sum w (l . v)^2, |v| = 1."""
    lines = segs.lines[inliers]
    w = segs.length_px[inliers]
    scatter = (lines * w[:, None]).T @ lines
    return np.asarray(np.linalg.eigh(scatter)[1][:, 0])


def _ransac(
    segs: Segments, free: BoolArray, rng: np.random.Generator, iters: int, sin_thr: float
) -> VanishingPoint | None:
    idx = np.flatnonzero(free)
    if len(idx) < 2:
        return None
    p = segs.length_px[idx] / segs.length_px[idx].sum()
    pairs = np.stack([rng.choice(idx, size=iters, p=p), rng.choice(idx, size=iters, p=p)], 1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    vps = np.cross(segs.lines[pairs[:, 0]], segs.lines[pairs[:, 1]])
    norm = np.linalg.norm(vps, axis=1)
    vps = vps[norm > 1e-12] / norm[norm > 1e-12, None]
    if len(vps) == 0:
        return None
    agree = (sin_angle_to_vp(segs, vps) < sin_thr) & free
    support = agree.astype(float) @ segs.length_px
    best = agree[int(np.argmax(support))]
    point = _refine(segs, best)
    for _ in range(2):  # re-collect the inliers of the refined point, refine again
        best = (sin_angle_to_vp(segs, point) < sin_thr) & free
        if best.sum() < 2:
            return None
        point = _refine(segs, best)
    return VanishingPoint(point, best, float(segs.length_px[best].sum()))


def find_vanishing_points(
    segs: Segments,
    *,
    max_points: int = 6,
    min_inliers: int = 6,
    sin_thr: float = float(np.sin(np.radians(1.5))),
    iters: int = 800,
    seed: int = 0,
) -> list[VanishingPoint]:
    """Up to ``max_points`` vanishing points, strongest first, each with at least
    ``min_inliers`` segments that no stronger point has taken."""
    rng = np.random.default_rng(seed)
    free = np.ones(len(segs), dtype=bool)
    found: list[VanishingPoint] = []
    while len(found) < max_points and free.sum() >= min_inliers:
        vp = _ransac(segs, free, rng, iters, sin_thr)
        if vp is None or vp.inliers.sum() < min_inliers:
            break
        found.append(vp)
        free &= ~vp.inliers
    return found
