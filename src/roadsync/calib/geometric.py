"""Geometric single-image calibration: pitch, roll and focal length from vanishing points.

No training and no network. The steps:

1. line segments (OpenCV's LSD, :mod:`roadsync.calib.segments`);
2. vanishing points by a sequential RANSAC over segment pairs, each refined by least
   squares on its inliers (:mod:`roadsync.calib.vanishing`);
3. the vertical vanishing point (where poles, posts and building edges meet: below the
   image for a camera looking down) and the horizontal ones (road markings, kerbs,
   gantries: on the horizon) chosen as the pair, and further points, that one pinhole
   camera explains: with the principal point p at the image centre (or given), square
   pixels and no lens distortion, a horizontal vanishing point h and the vertical one z
   satisfy (z - p) . (h - p) = -f^2; the strongest such hypotheses are fitted (step 4)
   in turn and the first whose fitted vertical stays within ``horizon_within_deg`` of the
   vertical point its posts give alone is kept (many horizontal segments can otherwise
   outweigh a few posts and bend the vertical to a horizon tilted by wrong points);
4. one least-squares fit of (pitch, roll, focal length, one heading per horizontal
   direction) to every segment that agrees with a vanishing point of the model (the
   residual is the sine of the angle between the segment and the line from its midpoint
   to its vanishing point, weighted by the square root of its length, soft-L1 loss);
5. sigmas: the larger of the fit's own (its Jacobian and residual scatter) and a
   bootstrap over the segments (refits on resampled segments), with the spread of
   leaving out one direction, the model's own error and the angle between the fitted and
   the posts' own vertical in quadrature.

**Refusal.** Where the fitted camera explains less than ``min_explained_share`` of the
line support of all vanishing points found (each weighed by its direction's angle to the
horizontal or the vertical), most line families disagree with it: drawn overlays (boxes
and labels, exactly image-aligned) make a level camera of their own, or too few posts
are left. Then the estimate is refused (``status`` ``failed``, ``reason`` "contested")
rather than given with a sigma that only measures its own segments.

**Lens** (``GeometricConfig.lens = "estimate"``; off by default). One radial parameter,
the division model's lambda about the principal point (an image point p, centred and
scaled by the long side, is seen at p / (1 + lambda |p|^2) undistorted), is estimated from
the segments alone before the camera: the vanishing points are found, lambda and all of
them are fitted together to the segments' angles (:func:`roadsync.calib.vanishing.
fit_division_lens`: straight 3D lines are straight once undistorted, so the segments of one
vanishing point must meet in one point), the points are found again on the undistorted
segments and the fit repeated. Its sigma is the fit's, a bootstrap over segments and
leaving out one vanishing point's segments. Then the camera is fitted as above on the
undistorted segments, and the lens's sigma carried into pitch, roll and focal (the fit
redone at lambda -+ sigma). No distortion is assumed, and ``lens["status"]`` says why,
where the segments cannot tell the lens (fewer than two vanishing points, a 1-sigma over
``lens_max_sigma`` of the farthest corner's radius, or a fit at the bound
``lens_max_corner``: "undetermined"), or where the camera fitted through the lens explains
more than ``lens_max_share_loss`` less of the line support than the pinhole camera does
("contradicted": one bent family, a curved kerb, not the lens). ``lens["k1_equivalent"]``
is the OpenCV k1 that moves the image's points as the fitted lens does (least squares over
the image, at the fitted focal).

Conventions are roadsync's (:class:`roadsync.geometry.camera.PinholeCamera`): pitch
positive looking down, roll positive when the image appears rotated clockwise, both
against gravity (the vertical), vfov from the focal length and the image height.

**Degeneracy.** The focal length follows from the distance of the vertical vanishing
point from p times the distance of the horizon from p. When either is at infinity (a
level camera: the posts stay parallel and the horizon runs through p; or a road seen
only across, its lines parallel to the image) the product is 0 x infinity and the image
does not determine the focal length. Then ``focal_px`` and ``vfov_deg`` are ``None``
(``focal_status`` says why), pitch is computed at a nominal field of view and its sigma
covers the pitches that every plausible field of view gives. A focal length the caller
knows (``focal_px=``) is held fixed instead.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roadsync.calib.segments import detect_segments
from roadsync.calib.vanishing import (
    LensFit,
    Segments,
    VanishingPoint,
    division_distort,
    division_undistort,
    find_vanishing_points,
    fit_division_lens,
    sin_angle_to_vp,
)
from roadsync.geometry.camera import (
    PinholeCamera,
    focal_from_vfov,
    rotation_enu_to_cam,
    vfov_from_focal,
)

__all__ = [
    "GeometricConfig",
    "GeometricEstimate",
    "draw_geometric",
    "estimate_from_segments",
    "estimate_geometric",
]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GeometricConfig:
    """Settings of :func:`estimate_geometric` (defaults used for every measured figure)."""

    min_length_frac: float = 0.015  # shortest segment kept, share of the image diagonal
    max_segments: int = 800  # the longest ones kept
    inlier_deg: float = 1.5  # a segment agrees with a vanishing point within this angle
    ransac_iters: int = 800  # segment pairs tried per vanishing point
    max_vanishing_points: int = 6
    min_inliers: int = 6  # segments a vanishing point needs
    vertical_within_deg: float = 45.0  # the vertical point lies within this of image-down
    vfov_range_deg: tuple[float, float] = (10.0, 130.0)  # plausible fields of view
    nominal_vfov_deg: float = 50.0  # pitch is computed at this field of view when f is unknown
    horizon_within_deg: float = 3.0  # a further point is horizontal within this elevation
    hypotheses_fitted: int = 4  # the strongest (vertical, horizontal) hypotheses fitted
    # below this share of all line support explained by the fitted camera the estimate is
    # refused as contested (fewer than half the line families agree with it)
    min_explained_share: float = 0.5
    max_rel_focal_sigma: float = 0.2  # above this 1-sigma share the focal is undetermined
    n_bootstrap: int = 20  # refits on resampled segments for the sigmas (0: fit's own only)
    seed: int = 0
    # the model's own error, in quadrature with the data's: lens distortion, a road that
    # is not level, "vertical" edges that are not; measured on the three real TUMTraf
    # frames (bench_calib_geometric): pitch and roll 1.3 and 1.2 deg RMS, vfov 1.5 %,
    # while the data's sigmas alone were 0.1-0.2 deg (1-17 x too small)
    model_sigma_deg: float = 1.2
    model_focal_rel: float = 0.02
    # the lens: "none" (a pinhole) or "estimate" (one radial parameter of the division
    # model from the segments' vanishing points, taken out before the camera is fitted)
    lens: str = "none"
    lens_max_corner: float = 0.25  # the lens moves the farthest corner by at most this share
    lens_max_sigma: float = 0.02  # above this 1-sigma share at that corner: not told
    lens_rounds: int = 2  # vanishing points found anew at the last estimate, lam refitted
    # the lens is contradicted (not taken) where the camera fitted through it explains
    # more than this share of the line support less than the pinhole camera does
    lens_max_share_loss: float = 0.05


@dataclass(frozen=True)
class GeometricEstimate:
    """The result: angles in degrees, focal length in pixels (``None`` when undetermined),
    each with its 1-sigma; ``status`` is ``ok`` or ``failed`` (then ``reason`` says why and
    the angles are ``None``)."""

    width: int
    height: int
    principal_point_px: tuple[float, float]
    pitch_deg: float | None
    roll_deg: float | None
    vfov_deg: float | None
    focal_px: float | None
    pitch_sigma_deg: float | None
    roll_sigma_deg: float | None
    vfov_sigma_deg: float | None
    focal_sigma_px: float | None
    focal_status: str  # estimated | given | undetermined
    status: str = "ok"
    reason: str = ""
    focal_used_px: float | None = None  # the focal behind pitch (the nominal one if unknown)
    vanishing_points: list[dict[str, Any]] = field(default_factory=list)
    n_segments: int = 0
    # the share of all vanishing points' line support that the fitted camera explains
    # (each point weighed by its direction's angle to its horizon or vertical)
    explained_share: float | None = None
    # degrees between the fitted vertical and the one the posts alone give
    vertical_disagreement_deg: float | None = None
    # the lens (``GeometricConfig.lens`` "estimate"; None: no lens considered): model,
    # status (estimated | undetermined, with the reason), lambda of the division model in
    # coordinates scaled by the image's long side, about the principal point, with its
    # sigma, the corner's shift, the OpenCV k1 it is to first order, and what its sigma
    # adds to pitch, roll and focal; angles, focal, vanishing points and horizon are then
    # those of the undistorted image (``image_row_of_horizon`` maps through the lens)
    lens: dict[str, Any] | None = None
    segments_px: FloatArray = field(default_factory=lambda: np.zeros((0, 4)), repr=False)
    labels: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, np.intp), repr=False)

    def camera(self, height_m: float = 8.0, heading_deg: float = 0.0) -> PinholeCamera | None:
        """A PinholeCamera with these angles (at the nominal focal when undetermined)."""
        if self.pitch_deg is None or self.roll_deg is None or self.focal_used_px is None:
            return None
        return PinholeCamera(
            width=self.width,
            height=self.height,
            focal_px=self.focal_used_px,
            heading_deg=heading_deg,
            pitch_deg=self.pitch_deg,
            roll_deg=self.roll_deg,
            height_m=height_m,
            cx=self.principal_point_px[0],
            cy=self.principal_point_px[1],
        )

    def horizon_px(self) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """Two points (left and right image border) of the horizon, pixels."""
        cam = self.camera()
        if cam is None:
            return None
        v = cam.horizon_row(np.array([0.0, float(self.width)]))
        return (0.0, float(v[0])), (float(self.width), float(v[1]))

    def image_row_of_horizon(self, x_px: float) -> float | None:
        """The row at which the horizon crosses column ``x_px`` of the image itself: the
        straight horizon of :meth:`horizon_px`, or, where a lens was estimated, that line
        of the undistorted image carried through the lens (a curve)."""
        hz = self.horizon_px()
        if hz is None:
            return None
        (x0, y0), (x1, y1) = hz
        lam = None if self.lens is None else self.lens.get("lambda")
        if not lam:
            return float(y0 + (y1 - y0) * (x_px - x0) / (x1 - x0))
        scale = float(max(self.width, self.height))
        c = np.array(self.principal_point_px, dtype=float)
        t = np.linspace(-3.0, 4.0, 14001)[:, None]  # along the line, image widths
        line = (np.array([x0, y0]) + t * np.array([x1 - x0, y1 - y0]) - c) / scale
        seen = division_distort(line, float(lam)) * scale + c
        ok = np.isfinite(seen).all(axis=1)
        xs, ys = seen[ok, 0], seen[ok, 1]
        if len(xs) < 2 or not xs.min() <= x_px <= xs.max():
            return None
        order = np.argsort(xs)
        return float(np.interp(x_px, xs[order], ys[order]))

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able summary (no segment arrays), figures rounded."""
        out = {
            k: v
            for k, v in asdict(self).items()
            if k not in ("segments_px", "labels", "principal_point_px")
        }
        out = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in out.items()}
        if out["lens"] is None:  # no lens considered: the output as before
            del out["lens"]
        out["method"] = "geometric"
        out["principal_point_px"] = [round(c, 2) for c in self.principal_point_px]
        hz = self.horizon_px()
        out["horizon_px"] = None if hz is None else [[round(c, 2) for c in p] for p in hz]
        return out


# ----------------------------------------------------------------------------- model


def _model_vps(params: FloatArray, n_h: int, focal_n: float | None) -> FloatArray:
    """Homogeneous vanishing points (1 + n_h, 3): the vertical, then one per heading.
    ``params`` = pitch, roll (rad), [log focal], headings (rad)."""
    pitch, roll = params[0], params[1]
    f = math.exp(params[2]) if focal_n is None else focal_n
    headings = params[3:] if focal_n is None else params[2:]
    r = rotation_enu_to_cam(0.0, math.degrees(pitch), math.degrees(roll))
    dirs = np.concatenate(
        [[[0.0, 0.0, 1.0]], np.stack([np.sin(headings), np.cos(headings), 0 * headings], 1)]
    )[: 1 + n_h]
    cam = dirs @ r.T
    return np.stack([f * cam[:, 0], f * cam[:, 1], cam[:, 2]], axis=1)


def _residuals(
    params: FloatArray, segs: Segments, labels: NDArray[np.intp], w: FloatArray, n_h: int,
    focal_n: float | None,
) -> FloatArray:  # fmt: skip
    vps = _model_vps(params, n_h, focal_n)
    dx = vps[labels, 0] - segs.mid[:, 0] * vps[labels, 2]
    dy = vps[labels, 1] - segs.mid[:, 1] * vps[labels, 2]
    cross = segs.direction[:, 0] * dy - segs.direction[:, 1] * dx
    return np.asarray(w * cross / np.maximum(np.hypot(dx, dy), 1e-15))


@dataclass
class _Fit:
    params: FloatArray
    n_h: int
    focal_n: float | None  # fixed focal (scaled units), None when fitted
    labels: NDArray[np.intp]  # per segment: 0 vertical, k horizontal k, -1 none
    cov: FloatArray

    @property
    def focal(self) -> float:
        return math.exp(self.params[2]) if self.focal_n is None else self.focal_n


def _solve(fit: _Fit, segs: Segments, f_bounds: tuple[float, float]) -> _Fit:
    """Least squares over the segments labelled with a vanishing point."""
    use = fit.labels >= 0
    sub, lab = segs.subset(use), fit.labels[use]
    w = np.sqrt(sub.length_px / np.median(sub.length_px))
    lo = np.full(len(fit.params), -np.inf)
    hi = np.full(len(fit.params), np.inf)
    lo[:2], hi[:2] = [-1.55, -math.pi], [1.55, math.pi]
    if fit.focal_n is None:
        lo[2], hi[2] = math.log(f_bounds[0]), math.log(f_bounds[1])
    x0 = np.clip(fit.params, lo + 1e-9, hi - 1e-9)
    scale = math.sin(math.radians(0.5))
    res = least_squares(
        _residuals, x0, bounds=(lo, hi), loss="soft_l1", f_scale=scale,
        args=(sub, lab, w, fit.n_h, fit.focal_n),
    )  # fmt: skip
    dof = max(1, len(res.fun) - len(res.x))
    s2 = float(np.sum(res.fun**2)) / dof
    jtj = res.jac.T @ res.jac
    cov = np.linalg.pinv(jtj) * s2 if np.all(np.isfinite(jtj)) else np.full_like(jtj, np.inf)
    return _Fit(res.x, fit.n_h, fit.focal_n, fit.labels, cov)


def _relabel(fit: _Fit, segs: Segments, sin_thr: float) -> NDArray[np.intp]:
    """Each segment to the model vanishing point it agrees with best (-1: none)."""
    err = sin_angle_to_vp(segs, _model_vps(fit.params, fit.n_h, fit.focal_n))
    best = np.argmin(err, axis=0)
    return np.where(err[best, np.arange(len(segs))] < sin_thr, best, -1).astype(np.intp)


# ----------------------------------------------------------------------------- start


@dataclass(frozen=True)
class _Vertical:
    index: int
    point: FloatArray
    down: FloatArray  # unit image direction from the principal point towards image-down
    inv_dist: float  # 1 / signed distance of the point along ``down`` (0: at infinity)


def _as_vertical(vp: VanishingPoint, i: int, cfg: GeometricConfig) -> _Vertical | None:
    """The point as a vertical vanishing point, or None where no camera looking down (or
    up by at most 2-3 degrees) with a roll within ``vertical_within_deg`` would put it."""
    v = vp.point
    xy = np.hypot(v[0], v[1])
    if xy < 1e-9:
        return None  # at the principal point: a camera looking straight down
    down = v[:2] / xy * (1.0 if v[1] >= 0 else -1.0)
    if math.degrees(math.acos(min(1.0, float(down[1])))) > cfg.vertical_within_deg:
        return None
    inv_dist = float(v[2] / (v[:2] @ down))
    if inv_dist < -0.05:  # above the image centre, nearer than 20 x the image's long side:
        return None  # a camera looking up by more than 2-3 degrees (not a roadside camera)
    return _Vertical(i, v, down, inv_dist)


def _horizon_offset(vp: FloatArray, vert: _Vertical) -> tuple[float, float]:
    """(n, w): the point's homogeneous offset along ``down`` and weight, with w >= 0
    (offset = n / w: the horizon's signed distance from the principal point)."""
    sign = 1.0 if vp[2] >= 0 else -1.0
    return float(sign * vp[:2] @ vert.down), float(sign * vp[2])


def _pair_focal(
    vert: _Vertical, vp: FloatArray, f_bounds: tuple[float, float], tol: float
) -> float | None:
    """The focal (scaled units) at which ``vp`` is horizontal for ``vert``: NaN when any
    plausible focal fits (the product is 0 x infinity), None when none does."""
    n, w = _horizon_offset(vp, vert)
    # horizon offset d = -f^2 inv_dist: n = -f^2 inv_dist w for some f in the bounds
    ends = [-(f**2) * vert.inv_dist * w for f in f_bounds]
    if not min(ends) - tol <= n <= max(ends) + tol:
        return None
    denom = -vert.inv_dist * w
    if abs(denom) < 1e-6 or n / denom <= 0:
        return math.nan
    f = math.sqrt(n / denom)
    return f if f_bounds[0] <= f <= f_bounds[1] else math.nan


def _angles_from_vertical(vp: FloatArray, vert: _Vertical, f: float) -> tuple[float, float]:
    """(pitch, roll) in radians of the camera whose image-down vanishing point is ``vp``."""
    ray = np.array([vp[0], vp[1], f * vp[2]])
    ray = ray if ray[:2] @ vert.down >= 0 else -ray
    down = ray / np.linalg.norm(ray)
    return math.asin(float(np.clip(down[2], -1, 1))), math.atan2(-down[0], down[1])


def _heading(vp: FloatArray, pitch: float, roll: float, f: float) -> float:
    r = rotation_enu_to_cam(0.0, math.degrees(pitch), math.degrees(roll))
    enu = r.T @ np.array([vp[0], vp[1], f * vp[2]])
    return math.atan2(enu[0], enu[1])


def _elevation(vp: FloatArray, vert: _Vertical, f: float) -> float:
    """Elevation (rad, unsigned) above the horizontal plane of the direction whose
    vanishing point is ``vp``, for the camera with vertical point ``vert`` and focal f."""
    z = vert.point
    down = np.array([z[0], z[1], f * z[2]])
    ray = np.array([vp[0], vp[1], f * vp[2]])
    cos = abs(float(down @ ray)) / float(np.linalg.norm(down) * np.linalg.norm(ray))
    return math.asin(min(1.0, cos))


@dataclass(frozen=True)
class _Choice:
    vert: _Vertical
    horiz: list[int]
    focal: float  # start focal (scaled units)
    score: float


def _weight(elevation: float, limit: float) -> float:
    """A point's share of its support in a fitted camera's score: 1 on its horizon (or at
    its vertical), falling to 0 at ``limit`` (a truncated quadratic, as MSAC's)."""
    return max(0.0, 1.0 - (elevation / limit) ** 2)


def _choose(
    vps: list[VanishingPoint],
    cfg: GeometricConfig,
    f_bounds: tuple[float, float],
    f0: float,
    n_best: int = 4,
) -> list[_Choice]:
    """The ``n_best`` strongest hypotheses: a vertical point, the horizontal ones and a
    start focal that explain the most segment length together. Every (vertical,
    horizontal) pair that a plausible focal fits is a hypothesis; it gathers the support of
    every point whose direction is within ``horizon_within_deg`` of horizontal for it."""
    tol = 0.02
    limit = math.radians(cfg.horizon_within_deg)
    found: dict[tuple[int, frozenset[int]], _Choice] = {}

    def consider(vert: _Vertical, j: int, f_start: float, own: float) -> None:
        horiz = [j] + [
            k
            for k in range(len(vps))
            if k not in (vert.index, j) and _elevation(vps[k].point, vert, f_start) < limit
        ]
        score = own + sum(vps[k].support_px for k in horiz)
        key = (vert.index, frozenset(horiz))
        if key not in found or score > found[key].score:
            found[key] = _Choice(vert, horiz, f_start, score)

    for i, vp in enumerate(vps):
        vert = _as_vertical(vp, i, cfg)
        if vert is None:
            continue
        for j, other in enumerate(vps):
            f = None if j == i else _pair_focal(vert, other.point, f_bounds, tol)
            if f is not None:
                consider(vert, j, f0 if math.isnan(f) else f, vp.support_px)
    return sorted(found.values(), key=lambda c: -c.score)[:n_best]


def _fit_score(fit: _Fit, vps: list[VanishingPoint], cfg: GeometricConfig) -> float:
    """The support of the candidate points that the fitted camera explains: each point
    weighed (:func:`_weight`) by its direction's angle to the horizontal plane or to the
    vertical, whichever is nearer."""
    limit = math.radians(cfg.horizon_within_deg)
    z = _model_vps(fit.params, fit.n_h, fit.focal_n)[0]
    vert = _Vertical(-1, z, z[:2], 0.0)
    score = 0.0
    for vp in vps:
        elevation = _elevation(vp.point, vert, fit.focal)
        w = max(_weight(elevation, limit), _weight(0.5 * math.pi - elevation, limit))
        score += vp.support_px * w
    return score


def _start_fit(vps: list[VanishingPoint], choice: _Choice, fixed: float | None) -> _Fit:
    vert, horiz = choice.vert, choice.horiz
    f = fixed if fixed is not None else choice.focal
    pitch, roll = _angles_from_vertical(vert.point, vert, f)
    headings = [_heading(vps[k].point, pitch, roll, f) for k in horiz]
    labels = np.full(len(vps[0].inliers), -1, dtype=np.intp)
    for label, k in enumerate([vert.index, *horiz]):
        labels[vps[k].inliers] = label
    head = [pitch, roll] if fixed is not None else [pitch, roll, math.log(f)]
    params = np.array(head + headings, dtype=float)
    cov = np.zeros((len(params), len(params)))
    return _Fit(params, len(horiz), fixed, labels, cov)


def _with_focal(fit: _Fit, focal_n: float) -> _Fit:
    """The same fit with the focal held at ``focal_n``."""
    params = fit.params if fit.focal_n is not None else np.delete(fit.params, 2)
    return replace(fit, params=params.copy(), focal_n=focal_n)


def _fit_all(fit: _Fit, segs: Segments, f_bounds: tuple[float, float], sin_thr: float) -> _Fit:
    """Alternate least squares and relabelling of every segment, then a last solve."""
    for _ in range(3):
        fit = _solve(fit, segs, f_bounds)
        labels = _relabel(fit, segs, sin_thr)
        if np.array_equal(labels, fit.labels):
            return fit
        fit.labels = labels
    return _solve(fit, segs, f_bounds)


def _first_consistent(
    vps: list[VanishingPoint], choices: list[_Choice], segs: Segments,
    f_bounds: tuple[float, float], sin_thr: float, fixed: float | None, cfg: GeometricConfig,
) -> tuple[_Fit, float]:  # fmt: skip
    """The fit of the strongest hypothesis whose fitted vertical stays within
    ``horizon_within_deg`` of the vertical point its posts give alone (the first one, with
    its disagreement, where none does). The joint fit weighs every segment alike, so a few
    posts among many horizontal segments can be overruled: a horizon tilted by wrong
    horizontal points then drags the vertical point away from the posts (the fit is
    consistent with itself but no longer with them); that hypothesis is passed over."""
    first: tuple[_Fit, float] | None = None
    for choice in choices:
        fit = _fit_all(_start_fit(vps, choice, fixed), segs, f_bounds, sin_thr)
        off = _vertical_disagreement(fit, vps[choice.vert.index])
        if off <= cfg.horizon_within_deg:
            return fit, off
        first = first or (fit, off)
    assert first is not None
    return first


def _vertical_disagreement(fit: _Fit, vertical: VanishingPoint) -> float:
    """Degrees between the fitted camera's vertical and the vertical point its posts give
    alone (the chosen candidate): a joint fit that many horizontal segments have bent away
    from the posts shows here."""
    f = fit.focal
    z = _model_vps(fit.params, fit.n_h, fit.focal_n)[0]
    a = np.array([z[0], z[1], f * z[2]])
    b = np.array([vertical.point[0], vertical.point[1], f * vertical.point[2]])
    cos = abs(float(a @ b)) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, cos)))


def _focal_determined(
    fit: _Fit, f_bounds: tuple[float, float], cfg: GeometricConfig, drop: int = -1
) -> str:
    """'' when the fitted focal is determined, else the reason it is not (``drop``: a
    horizontal direction left out of the fit)."""
    if fit.n_h - (drop > 0) == 0 or not np.any(fit.labels == 0):
        return "no vertical and horizontal vanishing points together"
    rel = math.sqrt(max(0.0, float(fit.cov[2, 2])))
    log_f = float(fit.params[2])
    if min(abs(log_f - math.log(b)) for b in f_bounds) < 0.01:
        return "the fitted focal length runs to the end of the plausible range"
    if not rel <= cfg.max_rel_focal_sigma:
        return (
            f"a vanishing point near infinity leaves the focal length free (1-sigma "
            f"{100 * rel:.0f} % of it): a level camera, or lines parallel to the image plane"
        )
    return ""


def _leave_one_direction_out(
    fit: _Fit, segs: Segments, f_bounds: tuple[float, float], cfg: GeometricConfig
) -> FloatArray:
    """(m, 3): pitch, roll, focal refitted without each horizontal direction's segments
    in turn, where what is left still determines the fit (empty with fewer than two
    such): how much the line families disagree, e.g. a road that is not level, which
    resampling segments cannot show."""
    out = []
    for k in range(1, fit.n_h + 1) if fit.n_h >= 2 else ():
        labels = np.where(fit.labels == k, -1, fit.labels)
        res = _solve(replace(fit, params=fit.params.copy(), labels=labels), segs, f_bounds)
        if fit.focal_n is None and _focal_determined(res, f_bounds, cfg, drop=k):
            continue  # the rest is degenerate (e.g. only a point at infinity is left)
        out.append([res.params[0], res.params[1], res.focal])
    return np.array(out).reshape(-1, 3)


def _bootstrap(
    fit: _Fit, segs: Segments, f_bounds: tuple[float, float], n: int, seed: int
) -> FloatArray:
    """(n, 3): pitch, roll (rad) and focal (scaled) of refits on resampled segments."""
    used = np.flatnonzero(fit.labels >= 0)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        idx = rng.choice(used, size=len(used), replace=True)
        sub = replace(fit, params=fit.params.copy(), labels=fit.labels[idx])
        res = _solve(sub, segs.subset(idx), f_bounds)
        out.append([res.params[0], res.params[1], res.focal])
    return np.array(out).reshape(-1, 3)


# ----------------------------------------------------------------------------- public


def estimate_from_segments(
    segments_px: FloatArray,
    width: int,
    height: int,
    *,
    principal_point_px: tuple[float, float] | None = None,
    focal_px: float | None = None,
    config: GeometricConfig | None = None,
) -> GeometricEstimate:
    """Pitch, roll, focal length and their sigmas from line segments (n, 4: x1 y1 x2 y2,
    pixels) of a ``width`` x ``height`` image. ``principal_point_px``: (cx, cy), default
    the image centre; ``focal_px``: a known focal length to hold fixed. With
    ``config.lens == "estimate"`` a one-parameter radial lens is estimated from the
    segments first (see the module's docstring)."""
    cfg = config or GeometricConfig()
    if int(width) <= 0 or int(height) <= 0:
        raise ValueError(f"width, height: expected a positive image size, got {width}x{height}")
    if focal_px is not None and not (math.isfinite(focal_px) and focal_px > 0):
        raise ValueError(f"focal_px: expected a focal length > 0 in pixels, got {focal_px}")
    if cfg.lens not in ("none", "estimate"):
        raise ValueError(f"lens: expected 'none' or 'estimate', got {cfg.lens!r}")
    pp = principal_point_px or (width / 2.0, height / 2.0)
    seg = np.asarray(segments_px, dtype=float).reshape(-1, 4)
    seg = seg[np.isfinite(seg).all(axis=1)]  # a segment with a NaN end has no line
    if cfg.lens == "none":
        return _pinhole(seg, int(width), int(height), pp, focal_px, cfg)[0]
    return _with_lens(seg, int(width), int(height), pp, focal_px, cfg)


@dataclass
class _Context:
    segs: Segments
    scale: float
    f_bounds: tuple[float, float]
    sin_thr: float
    fit: _Fit | None = None


def _pinhole(
    segments_px: FloatArray, width: int, height: int, pp: tuple[float, float],
    focal_px: float | None, cfg: GeometricConfig,
) -> tuple[GeometricEstimate, _Context]:  # fmt: skip
    """The estimate of a pinhole camera (segments already free of any lens)."""
    scale = float(max(width, height))
    segs = Segments.from_pixels(segments_px, pp, scale)
    lo, hi = (float(focal_from_vfov(v, height)) / scale for v in sorted(cfg.vfov_range_deg)[::-1])
    f_bounds = (lo, hi)
    f_nominal = float(focal_from_vfov(cfg.nominal_vfov_deg, height)) / scale
    fixed = None if focal_px is None else focal_px / scale
    sin_thr = math.sin(math.radians(cfg.inlier_deg))
    ctx = _Context(segs, scale, f_bounds, sin_thr)
    vps = _candidates(segs, cfg, sin_thr)
    choices = _choose(
        vps, cfg, f_bounds, fixed if fixed is not None else f_nominal, cfg.hypotheses_fitted
    )
    base = {"width": width, "height": height, "principal_point_px": pp}
    if not choices:
        why = f"{len(vps)} vanishing points among {len(segs)} segments"
        return _failed(base, len(segs), f"no vertical vanishing point that explains ({why})"), ctx
    # the strongest hypotheses fitted in turn until one agrees with its own posts; then
    # how much of all the line support that camera explains
    fit, disagreement = _first_consistent(vps, choices, segs, f_bounds, sin_thr, fixed, cfg)
    share = _fit_score(fit, vps, cfg) / sum(v.support_px for v in vps)
    base.update(explained_share=share, vertical_disagreement_deg=disagreement)
    if share < cfg.min_explained_share:
        return _failed(
            base, len(segs),
            f"contested: the best camera explains {100 * share:.0f} % of the line support "
            f"(under {100 * cfg.min_explained_share:.0f} %); the strongest line families "
            f"agree with neither its vertical nor its horizon (drawn overlays, a view "
            f"without posts)",
        ), ctx  # fmt: skip
    focal_status, reason, spread = ("given" if fixed is not None else "estimated"), "", 0.0
    if fixed is None:
        reason = _focal_determined(fit, f_bounds, cfg)
        if reason:
            focal_status = "undetermined"
            ends = [_fit_all(_with_focal(fit, f), segs, f_bounds, sin_thr) for f in f_bounds]
            spread = 0.5 * abs(float(ends[0].params[0] - ends[1].params[0]))
            fit = _fit_all(_with_focal(fit, f_nominal), segs, f_bounds, sin_thr)
    ctx.fit = fit
    boot = _bootstrap(fit, segs, f_bounds, cfg.n_bootstrap, cfg.seed) if cfg.n_bootstrap else None
    spreads = (boot, _leave_one_direction_out(fit, segs, f_bounds, cfg))
    est = _estimate(base, fit, segs, scale, focal_status, reason, spread, spreads, segments_px, cfg)
    return est, ctx


# ----------------------------------------------------------------------------- lens


def _corner_r2(width: int, height: int, pp: tuple[float, float], scale: float) -> float:
    """Squared distance (scaled units) of the farthest image corner from ``pp``."""
    cx, cy = pp
    return max((x - cx) ** 2 + (y - cy) ** 2 for x in (0, width) for y in (0, height)) / scale**2


def _undistort_px(seg: FloatArray, lam: float, pp: tuple[float, float], scale: float) -> FloatArray:
    """Segments (n, 4, pixels) with the division-model lens ``lam`` taken out."""
    c = np.array(pp, dtype=float)
    ends = (seg.reshape(-1, 2, 2) - c) / scale
    return np.asarray((division_undistort(ends, lam) * scale + c).reshape(-1, 4))


def _lens_labels(vps: list[VanishingPoint], n: int) -> NDArray[np.intp]:
    """Per segment the first vanishing point that has it among its inliers (-1: none)."""
    labels = np.full(n, -1, dtype=np.intp)
    for k, vp in enumerate(vps):
        labels[vp.inliers & (labels < 0)] = k
    return labels


def _fit_lens(
    seg: FloatArray, width: int, height: int, pp: tuple[float, float], cfg: GeometricConfig
) -> tuple[LensFit | None, str]:
    """The division-model lens of the segments: the vanishing points found (at no lens,
    then again at the first estimate's) and lam fitted with them; (None, why) where fewer
    than two vanishing points are found."""
    scale = float(max(width, height))
    rc2 = _corner_r2(width, height, pp, scale)
    bound = cfg.lens_max_corner / rc2
    c = np.array(pp, dtype=float)
    ends = (seg.reshape(-1, 2, 2) - c) / scale
    sin_thr = math.sin(math.radians(cfg.inlier_deg))
    lam, found = 0.0, None
    for i in range(cfg.lens_rounds):
        segs = Segments.from_pixels(_undistort_px(seg, lam, pp, scale), pp, scale)
        vps = _candidates(segs, cfg, sin_thr)
        if len(vps) < 2:
            return None, f"{len(vps)} vanishing points among {len(seg)} segments (2 needed)"
        last = i == cfg.lens_rounds - 1
        found = fit_division_lens(
            ends[:, 0], ends[:, 1], _lens_labels(vps, len(seg)),
            np.array([v.point for v in vps]), lam0=lam, lam_bounds=(-bound, bound),
            sin_thr=sin_thr, n_bootstrap=cfg.n_bootstrap if last else 0, leave_one_out=last,
            seed=cfg.seed,
        )  # fmt: skip
        lam = found.lam
    return found, ""


def _with_lens(
    seg: FloatArray, width: int, height: int, pp: tuple[float, float], focal_px: float | None,
    cfg: GeometricConfig,
) -> GeometricEstimate:  # fmt: skip
    """The estimate with the lens that the segments tell taken out first; where they
    cannot tell it, the pinhole's, saying so (``lens`` ``status`` undetermined)."""
    scale = float(max(width, height))
    rc2 = _corner_r2(width, height, pp, scale)
    lens, why = _fit_lens(seg, width, height, pp, cfg)
    info: dict[str, Any] = {"model": "division", "status": "undetermined", "lambda": None}
    if lens is not None:
        info.update(
            lambda_fitted=lens.lam,
            lambda_sigma=lens.sigma,
            corner_shift_fitted=lens.lam * rc2,
            corner_shift_sigma=lens.sigma * rc2,
            sigma_parts={
                "fit": lens.sigma_fit,
                "bootstrap": lens.sigma_bootstrap,
                "leave_one_point_out": lens.sigma_leave_one_out,
            },
            n_vanishing_points=lens.n_points,
            n_segments=lens.n_segments,
        )
        if lens.at_bound:
            bound_pct = 100 * cfg.lens_max_corner
            why = f"the fitted lens runs to the bound ({bound_pct:.0f} % at the corner)"
        elif lens.sigma * rc2 > cfg.lens_max_sigma:
            why = (
                f"the segments cannot tell the lens: 1-sigma {100 * lens.sigma * rc2:.1f} % "
                f"at the image corner (over {100 * cfg.lens_max_sigma:.1f} %)"
            )
    pinhole = _pinhole(seg, width, height, pp, focal_px, cfg)[0]
    if lens is None or why:
        info["reason"] = f"no distortion assumed: {why}"
        return replace(pinhole, lens=_rounded(info))
    lam = lens.lam
    est, ctx = _pinhole(_undistort_px(seg, lam, pp, scale), width, height, pp, focal_px, cfg)
    with_lens, without = est.explained_share or 0.0, pinhole.explained_share or 0.0
    info.update(explained_share_with=with_lens, explained_share_without=without)
    if with_lens < without - cfg.lens_max_share_loss:
        # the lens straightens the segments' families but the one camera fitted through
        # it explains less of them than without: a bent family (a curved kerb, a lane
        # that turns), not the lens, made it; the camera contradicts it
        info.update(
            status="contradicted",
            reason=f"no distortion assumed: the camera fitted through this lens explains "
            f"{100 * with_lens:.0f} % of the line support, without it {100 * without:.0f} %",
        )
        return replace(pinhole, lens=_rounded(info))
    if est.status != "ok" or ctx.fit is None:
        # no camera through the lens either: nothing vouches for it
        info["reason"] = "no distortion assumed: no camera fits the segments through the lens"
        return replace(pinhole, lens=_rounded(info))
    info.update(status="estimated", **{"lambda": lam}, reason="")
    # the lens's own uncertainty carried into pitch, roll and focal: the final fit redone
    # (same labels) on the segments undistorted at lam -+ its sigma
    ends = []
    for sign in (-1.0, 1.0):
        shifted = _undistort_px(seg, lam + sign * lens.sigma, pp, scale)
        moved = Segments.from_pixels(shifted, pp, scale)
        ends.append(_solve(replace(ctx.fit, params=ctx.fit.params.copy()), moved, ctx.f_bounds))
    d_pitch = 0.5 * math.degrees(abs(ends[1].params[0] - ends[0].params[0]))
    d_roll = 0.5 * math.degrees(abs(ends[1].params[1] - ends[0].params[1]))
    d_focal = 0.5 * abs(ends[1].focal - ends[0].focal) * scale
    info["sigma_carried"] = {"pitch_deg": d_pitch, "roll_deg": d_roll, "focal_px": d_focal}
    if est.focal_px is not None:
        f_s = est.focal_px / scale
        k1 = [
            _k1_equivalent(v, f_s, width, height, pp)
            for v in (lam, lam - lens.sigma, lam + lens.sigma)
        ]
        info.update(k1_equivalent=k1[0], k1_equivalent_sigma=0.5 * abs(k1[2] - k1[1]))
    out = replace(
        est,
        pitch_sigma_deg=math.hypot(est.pitch_sigma_deg or 0.0, d_pitch),
        roll_sigma_deg=math.hypot(est.roll_sigma_deg or 0.0, d_roll),
        lens=_rounded(info),
        segments_px=seg,
    )
    if est.focal_px is not None and est.focal_sigma_px is not None:
        focal_sigma = math.hypot(est.focal_sigma_px, d_focal)
        vfov_sigma = math.degrees(4.0 * height / (4.0 * est.focal_px**2 + height**2)) * focal_sigma
        out = replace(out, focal_sigma_px=focal_sigma, vfov_sigma_deg=vfov_sigma)
    return out


def _k1_equivalent(
    lam: float, focal_s: float, width: int, height: int, pp: tuple[float, float]
) -> float:
    """The OpenCV k1 (normalised by the focal length) whose lens moves the image's points
    as the division lens ``lam`` does, least squares over a grid of the image: the two
    models agree to first order only (lam = k1 / (1 + k1 r^2)^2 at radius r)."""
    scale = float(max(width, height))
    xs, ys = np.meshgrid(np.linspace(0, width, 33), np.linspace(0, height, 21))
    r_d = np.hypot(xs - pp[0], ys - pp[1]).ravel() / scale
    r_u = r_d / (1.0 + lam * r_d**2)
    # in focal units: r_d = r_u (1 + k1 r_u^2)
    a, b = r_u / focal_s, r_d / focal_s
    return float(np.sum(a**3 * (b - a)) / max(np.sum(a**6), 1e-300))


def _rounded(d: dict[str, Any]) -> dict[str, Any]:
    return {
        k: _rounded(v) if isinstance(v, dict) else (round(v, 5) if isinstance(v, float) else v)
        for k, v in d.items()
    }


def _candidates(segs: Segments, cfg: GeometricConfig, sin_thr: float) -> list[VanishingPoint]:
    """Vanishing points of all segments, and (posts are few beside road markings) up to
    three more of the near-vertical ones alone, where not already found."""

    def find(sub: Segments, n: int, seed: int) -> list[VanishingPoint]:
        return find_vanishing_points(
            sub, max_points=n, min_inliers=cfg.min_inliers, sin_thr=sin_thr,
            iters=cfg.ransac_iters, seed=seed,
        )  # fmt: skip

    vps = find(segs, cfg.max_vanishing_points, cfg.seed)
    steep = np.abs(segs.direction[:, 1]) > math.cos(math.radians(cfg.vertical_within_deg))
    index = np.flatnonzero(steep)
    for vp in find(segs.subset(index), 3, cfg.seed + 1):
        if all(abs(float(vp.point @ other.point)) < 0.9999 for other in vps):
            inliers = np.zeros(len(segs), dtype=bool)
            inliers[index[vp.inliers]] = True
            vps.append(VanishingPoint(vp.point, inliers, vp.support_px))
    return vps


def _failed(base: dict[str, Any], n_segments: int, reason: str) -> GeometricEstimate:
    log.warning("geometric calibration failed: %s", reason)
    return GeometricEstimate(
        width=base["width"],
        height=base["height"],
        principal_point_px=base["principal_point_px"],
        pitch_deg=None,
        roll_deg=None,
        vfov_deg=None,
        focal_px=None,
        pitch_sigma_deg=None,
        roll_sigma_deg=None,
        vfov_sigma_deg=None,
        focal_sigma_px=None,
        focal_status="undetermined",
        status="failed",
        reason=reason,
        n_segments=n_segments,
        explained_share=base.get("explained_share"),
        vertical_disagreement_deg=base.get("vertical_disagreement_deg"),
    )


def _sigma(own_var: float, boot: FloatArray | None, jack: FloatArray, col: int) -> float:
    """The larger of the fit's own 1-sigma and the bootstrap's spread, and in quadrature
    the leave-one-direction-out (jackknife) spread."""
    own = math.sqrt(max(0.0, own_var))
    if boot is not None and len(boot) >= 2:
        own = max(own, float(np.std(boot[:, col], ddof=1)))
    n = len(jack)
    if n < 2:
        return own
    jack_var = (n - 1) / n * float(np.sum((jack[:, col] - jack[:, col].mean()) ** 2))
    return math.sqrt(own**2 + jack_var)


def _estimate(
    base: dict[str, Any], fit: _Fit, segs: Segments, scale: float, focal_status: str,
    reason: str, pitch_spread: float, spreads: tuple[FloatArray | None, FloatArray],
    segments_px: FloatArray, cfg: GeometricConfig,
) -> GeometricEstimate:  # fmt: skip
    boot, jack = spreads
    f_px = fit.focal * scale
    height = base["height"]
    # the model's own error and, where the fit's vertical and the posts' own differ, that
    model = math.hypot(
        math.radians(cfg.model_sigma_deg), math.radians(base.get("vertical_disagreement_deg", 0.0))
    )
    pitch_sigma = math.hypot(_sigma(float(fit.cov[0, 0]), boot, jack, 0), pitch_spread, model)
    roll_sigma = math.hypot(_sigma(float(fit.cov[1, 1]), boot, jack, 1), model)
    focal: float | None = f_px if focal_status == "estimated" else None
    focal_sigma = vfov = vfov_sigma = None
    if focal is not None:
        focal_sigma = _sigma(float(fit.cov[2, 2]) * fit.focal**2, boot, jack, 2) * scale
        focal_sigma = math.hypot(focal_sigma, cfg.model_focal_rel * f_px)
        vfov = float(vfov_from_focal(f_px, height))
        vfov_sigma = math.degrees(4.0 * height / (4.0 * f_px**2 + height**2)) * focal_sigma
    elif focal_status == "given":
        focal, focal_sigma, vfov, vfov_sigma = f_px, 0.0, float(vfov_from_focal(f_px, height)), 0.0
    return GeometricEstimate(
        **base,
        pitch_deg=math.degrees(fit.params[0]),
        roll_deg=math.degrees(fit.params[1]),
        vfov_deg=vfov,
        focal_px=focal,
        pitch_sigma_deg=math.degrees(pitch_sigma),
        roll_sigma_deg=math.degrees(roll_sigma),
        vfov_sigma_deg=vfov_sigma,
        focal_sigma_px=focal_sigma,
        focal_status=focal_status,
        reason=reason,
        focal_used_px=f_px,
        vanishing_points=_vp_summary(fit, scale, base["principal_point_px"]),
        n_segments=len(segs),
        segments_px=np.asarray(segments_px, dtype=float).reshape(-1, 4),
        labels=fit.labels,
    )


def _vp_summary(fit: _Fit, scale: float, pp: tuple[float, float]) -> list[dict[str, Any]]:
    out = []
    for k, v in enumerate(_model_vps(fit.params, fit.n_h, fit.focal_n)):
        finite = abs(v[2]) > 1e-9 * np.linalg.norm(v)
        xy = [v[0] / v[2] * scale + pp[0], v[1] / v[2] * scale + pp[1]] if finite else None
        out.append({
            "kind": "vertical" if k == 0 else "horizontal",
            "point_px": None if xy is None else [round(float(c), 1) for c in xy],
            "segments": int(np.sum(fit.labels == k)),
        })  # fmt: skip
    return out


def read_rgb(image: str | Path | NDArray[np.uint8]) -> NDArray[np.uint8]:
    """An RGB uint8 array from a file path or an array (H, W, 3) / (H, W)."""
    import cv2

    if isinstance(image, (str, Path)):
        bgr = cv2.imread(str(image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"{image}: cannot be read as an image")
        return np.ascontiguousarray(bgr[..., ::-1])
    arr = np.asarray(image)
    if arr.dtype != np.uint8 or not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(
            f"image: expected a uint8 RGB (H, W, 3) or grey (H, W) array, got {arr.dtype} "
            f"{arr.shape}"
        )
    return np.ascontiguousarray(np.repeat(arr[..., None], 3, 2) if arr.ndim == 2 else arr)


def estimate_geometric(
    image: str | Path | NDArray[np.uint8],
    *,
    principal_point_px: tuple[float, float] | None = None,
    focal_px: float | None = None,
    config: GeometricConfig | None = None,
) -> GeometricEstimate:
    """Pitch, roll, vfov and focal length (with sigmas) of one image, from its vanishing
    points (see the module's docstring). ``image``: a path or a uint8 RGB / grey array."""
    import cv2

    cfg = config or GeometricConfig()
    rgb = read_rgb(image)
    h, w = rgb.shape[:2]
    gray = np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), dtype=np.uint8)
    seg = detect_segments(gray, cfg.min_length_frac * math.hypot(w, h), cfg.max_segments)
    return estimate_from_segments(
        seg, w, h, principal_point_px=principal_point_px, focal_px=focal_px, config=cfg
    )


_COLOURS = [(40, 220, 40), (255, 170, 0), (0, 160, 255), (230, 0, 230), (0, 230, 230)]


def draw_geometric(image: NDArray[np.uint8], est: GeometricEstimate) -> NDArray[np.uint8]:
    """A copy of the RGB image with the segments (coloured by vanishing point, grey: none),
    the vanishing points inside the image, the horizon (red) and the figures drawn."""
    import cv2

    out = np.ascontiguousarray(read_rgb(image).copy())
    thick = max(1, est.height // 500)
    for seg, label in zip(est.segments_px, est.labels, strict=False):
        colour = (150, 150, 150) if label < 0 else _COLOURS[int(label) % len(_COLOURS)]
        p0, p1 = (int(seg[0]), int(seg[1])), (int(seg[2]), int(seg[3]))
        cv2.line(out, p0, p1, colour, thick + (label >= 0), cv2.LINE_AA)
    for k, vp in enumerate(est.vanishing_points):
        xy = vp["point_px"]
        if xy is not None and 0 <= xy[0] < est.width and 0 <= xy[1] < est.height:
            cv2.circle(out, (int(xy[0]), int(xy[1])), 6 * thick + 4, _COLOURS[k % 5], 2 * thick)
    hz = est.horizon_px()
    if hz is not None and np.isfinite([hz[0][1], hz[1][1]]).all():
        clip = 1e6
        p0 = (0, int(np.clip(hz[0][1], -clip, clip)))
        p1 = (est.width, int(np.clip(hz[1][1], -clip, clip)))
        cv2.line(out, p0, p1, (255, 40, 40), 2 * thick, cv2.LINE_AA)
    scale = max(0.5, est.height / 1000)
    cv2.putText(out, _caption(est), (10, int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, scale,
                (255, 40, 40), max(1, thick), cv2.LINE_AA)  # fmt: skip
    return out


def _caption(est: GeometricEstimate) -> str:
    if est.status != "ok":
        return f"geometric: failed ({est.reason[:60]})"
    vfov = "undetermined" if est.vfov_deg is None else f"{est.vfov_deg:.1f}"
    return f"pitch {est.pitch_deg:.1f} roll {est.roll_deg:.1f} vfov {vfov} deg"
