"""Vanishing points of line segments: a sequential RANSAC over segment pairs.

Pure numpy. Points, lines and vanishing points are homogeneous 3-vectors in centred,
scaled image coordinates (``(x - cx) / s``, ``(y - cy) / s``, 1), so a vanishing point
at infinity (parallel segments) is an ordinary vector with a zero third component.
A segment agrees with a vanishing point when the line from its midpoint to the point
runs within a small angle of the segment; each candidate point is refined by least
squares on its inliers (the smallest eigenvector of their weighted line scatter, the
algebraic estimate), and its inliers are taken out before the next is searched.

**Lens.** :func:`fit_division_lens` estimates one radial distortion parameter from the
segments themselves: straight 3D lines are straight after undistortion, so the segments of
one vanishing point must all point at one point once undistorted. Under the division model
(Fitzgibbon 2001) an image point p (centred, scaled) is undistorted to p / (1 + lam |p|^2)
(lam < 0: barrel); lam and every vanishing point are fitted together to the segments'
angles (no camera model: a wrong camera cannot bend the lens), with sigmas from the fit, a
bootstrap over segments and leaving out one vanishing point's segments (one family of
curved lines, e.g. a bending road, cannot pass for a lens unnoticed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

__all__ = [
    "LensFit",
    "Segments",
    "VanishingPoint",
    "division_distort",
    "division_undistort",
    "find_vanishing_points",
    "fit_division_lens",
    "sin_angle_to_vp",
]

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


# ----------------------------------------------------------------------------- lens


def division_undistort(xy: FloatArray, lam: float) -> FloatArray:
    """Points (..., 2) (centred, scaled) undistorted by the division model: p / (1 + lam r^2)."""
    p = np.asarray(xy, dtype=float)
    return p / (1.0 + lam * np.sum(p * p, axis=-1, keepdims=True))


def division_distort(xy: FloatArray, lam: float) -> FloatArray:
    """The inverse of :func:`division_undistort`: the image point (..., 2) of an ideal one
    (NaN where the lens has none: 1 - 4 lam r^2 < 0)."""
    p = np.asarray(xy, dtype=float)
    r2 = np.sum(p * p, axis=-1, keepdims=True)
    disc = 1.0 - 4.0 * lam * r2
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(np.abs(lam * r2) < 1e-12, 1.0, (1.0 - np.sqrt(disc)) / (2.0 * lam * r2))
    return np.where(disc >= 0, p * t, np.nan)


@dataclass(frozen=True)
class LensFit:
    """A division-model lens fitted to segments and their vanishing points: ``lam`` with
    its 1-sigmas (``sigma`` combines them), the refined points (k, 3, in the undistorted
    image), the segments used and the number of vanishing points."""

    lam: float
    sigma: float
    sigma_fit: float
    sigma_bootstrap: float
    sigma_leave_one_out: float
    points: FloatArray
    n_segments: int
    n_points: int
    at_bound: bool


def _sphere(v: FloatArray) -> FloatArray:
    v = v / np.linalg.norm(v)
    v = v if v[2] >= 0 else -v
    return np.array([math.acos(float(np.clip(v[2], -1.0, 1.0))), math.atan2(v[1], v[0])])


def _from_sphere(a: FloatArray) -> FloatArray:
    th, ph = a[:, 0], a[:, 1]
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=1)


def _lens_residuals(
    x: FloatArray, p1: FloatArray, p2: FloatArray, labels: NDArray[np.intp], w: FloatArray
) -> FloatArray:
    u1, u2 = division_undistort(p1, x[0]), division_undistort(p2, x[0])
    mid, d = 0.5 * (u1 + u2), u2 - u1
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-15)
    v = _from_sphere(x[1:].reshape(-1, 2))[labels]
    dx, dy = v[:, 0] - mid[:, 0] * v[:, 2], v[:, 1] - mid[:, 1] * v[:, 2]
    return np.asarray(w * (d[:, 0] * dy - d[:, 1] * dx) / np.maximum(np.hypot(dx, dy), 1e-15))


def _lens_solve(
    x0: FloatArray, p1: FloatArray, p2: FloatArray, labels: NDArray[np.intp], w: FloatArray,
    lam_bounds: tuple[float, float], f_scale: float,
) -> tuple[FloatArray, float]:  # fmt: skip
    """(parameters, the fit's own 1-sigma of lam)."""
    lo, hi = np.full(len(x0), -np.inf), np.full(len(x0), np.inf)
    lo[0], hi[0] = lam_bounds
    x0 = x0.copy()
    x0[0] = float(np.clip(x0[0], lo[0] + 1e-9, hi[0] - 1e-9))
    res = least_squares(
        _lens_residuals, x0, bounds=(lo, hi), loss="soft_l1", f_scale=f_scale,
        args=(p1, p2, labels, w),
    )  # fmt: skip
    dof = max(1, len(res.fun) - len(res.x))
    jtj = res.jac.T @ res.jac
    cov = np.linalg.pinv(jtj) * float(np.sum(res.fun**2)) / dof
    return res.x, math.sqrt(max(0.0, float(cov[0, 0])))


def _lens_labels(x: FloatArray, p1: FloatArray, p2: FloatArray, sin_thr: float) -> NDArray[np.intp]:
    """Each segment to the point it agrees with best once undistorted at x[0] (-1: none)."""
    u1, u2 = division_undistort(p1, x[0]), division_undistort(p2, x[0])
    segs = Segments.from_pixels(np.concatenate([u1, u2], axis=1), (0.0, 0.0), 1.0)
    err = np.atleast_2d(sin_angle_to_vp(segs, _from_sphere(x[1:].reshape(-1, 2))))
    best = np.argmin(err, axis=0)
    return np.where(err[best, np.arange(len(segs))] < sin_thr, best, -1).astype(np.intp)


def fit_division_lens(
    p1: FloatArray,
    p2: FloatArray,
    labels: NDArray[np.intp],
    points: FloatArray,
    *,
    lam0: float = 0.0,
    lam_bounds: tuple[float, float] = (-1.0, 1.0),
    sin_thr: float = math.sin(math.radians(1.5)),
    relabel: int = 4,
    n_bootstrap: int = 20,
    leave_one_out: bool = True,
    seed: int = 0,
    angle_scale: float = math.sin(math.radians(0.5)),
) -> LensFit:
    """lam of the division model and the vanishing points ``points`` (k, 3) refitted to the
    segments (endpoints ``p1``, ``p2``: (n, 2), centred and scaled, as seen through the
    lens) labelled ``labels`` (n,: index into ``points``, -1: none). Residual: the sine of
    the angle between each undistorted segment and the line from its midpoint to its
    point, weighted by the square root of its length, soft-L1 at ``angle_scale``. Up to
    ``relabel`` times every segment is given anew to the point it agrees with within
    ``sin_thr`` once undistorted (segments far from the centre bend most and agree only
    once the lens is out), and the fit redone."""
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    length_all = np.linalg.norm(p2 - p1, axis=1)
    # a segment without a length (or a finite one) has no direction: never used
    real = np.isfinite(length_all) & (length_all > 0)
    labels = np.where(real, labels, -1)
    median = float(np.median(length_all[real])) if real.any() else 1.0
    w_all = np.sqrt(np.where(real, length_all, 0.0) / median)
    x = np.concatenate([[lam0], np.concatenate([_sphere(v) for v in points])])
    for i in range(relabel + 1):
        use = labels >= 0
        x, own = _lens_solve(x, p1[use], p2[use], labels[use], w_all[use], lam_bounds, angle_scale)
        if i == relabel:
            break
        new = np.where(real, _lens_labels(x, p1, p2, sin_thr), -1)
        if np.array_equal(new, labels):
            break
        labels = new
    use = labels >= 0
    p1, p2, lab, w = p1[use], p2[use], labels[use], w_all[use]
    rng = np.random.default_rng(seed)
    boot = []
    for _ in range(n_bootstrap):
        idx = rng.choice(len(lab), size=len(lab), replace=True)
        if len(np.unique(lab[idx])) < len(np.unique(lab)):
            continue
        refit = _lens_solve(x, p1[idx], p2[idx], lab[idx], w[idx], lam_bounds, angle_scale)
        boot.append(refit[0][0])
    sigma_boot = float(np.std(boot, ddof=1)) if len(boot) >= 2 else 0.0
    jack = []
    for k in range(len(points)) if leave_one_out and len(np.unique(lab)) >= 3 else ():
        keep = lab != k
        if keep.all():
            continue
        sub = np.delete(x.reshape(-1), [1 + 2 * k, 2 + 2 * k])
        relabel = np.where(lab[keep] > k, lab[keep] - 1, lab[keep])
        refit = _lens_solve(sub, p1[keep], p2[keep], relabel, w[keep], lam_bounds, angle_scale)
        jack.append(refit[0][0])
    n = len(jack)
    sigma_jack = (
        math.sqrt((n - 1) / n * float(np.sum((np.array(jack) - np.mean(jack)) ** 2)))
        if n >= 2
        else 0.0
    )
    sigma = math.hypot(max(own, sigma_boot), sigma_jack)
    at_bound = min(abs(x[0] - b) for b in lam_bounds) < 1e-3 * (lam_bounds[1] - lam_bounds[0])
    return LensFit(
        lam=float(x[0]),
        sigma=sigma,
        sigma_fit=own,
        sigma_bootstrap=sigma_boot,
        sigma_leave_one_out=sigma_jack,
        points=_from_sphere(x[1:].reshape(-1, 2)),
        n_segments=len(lab),
        n_points=len(points),
        at_bound=bool(at_bound),
    )
