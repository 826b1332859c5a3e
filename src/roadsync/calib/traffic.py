"""Camera calibration from the camera's own traffic: no LiDAR, no image.

The classic roadside auto-calibration (Dubska et al. 2014, Sochor et al. 2017,
BrnoCompSpeed) on tracked boxes: each moving, straight track's box bottom centres are
fitted by a line; the lines of the tracks that drive along one road meet at that road's
vanishing point (VP1, robustly: RANSAC over pairs of lines, then a soft-L1 least squares
of every inlier's endpoint offset in pixels). Where the traffic has a second direction
(an intersection's crossing street) the remaining lines give VP2, and two orthogonal
horizontal directions give the focal length, ``f^2 = -(v1 - c) . (v2 - c)`` (principal
point ``c`` at the image centre unless the site gives intrinsics), and the horizon
through them gives pitch and roll. With one direction only (a highway) the focal length
is undetermined: unless the site gives it (intrinsics, or a focal length or field of view
to assume), pitch and roll are not reported either (``degenerate``). With the camera's
angles and focal length known, the camera height follows from the vehicles' sizes: the
scene is only known up to scale, and the height is the scale at which the class size
priors' 3D boxes (heading along VP1's road, placed on the box's bottom centre) are as
wide in the image as the detected boxes (the median over tracks).

Every value has a standard deviation from a bootstrap over tracks (the whole estimate
repeated on tracks drawn with replacement), with a floor for what a bootstrap cannot
see (the box bottom centre is not a fixed point of the vehicle; the size priors are
typical vehicles). Only numpy, scipy and pandas: this is core, not the ``[calib]``
extra. Conventions as :mod:`roadsync.geometry.camera` (pitch positive looking down,
roll positive when the image appears rotated clockwise).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roadsync.geometry.camera import PinholeCamera, vfov_from_focal
from roadsync.localize.priors import size_prior

__all__ = [
    "TrafficCalibration",
    "angles_from_vps",
    "estimate_from_tracks",
    "focal_from_vps",
    "pitch_from_vp",
    "track_lines",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

EDGE_MARGIN_PX = 2.0  # a box this close to the image's side is cut, its bottom centre moved
MIN_TRACKS = 3  # a direction needs this many straight tracks
# floors of the standard deviations (what a bootstrap over tracks cannot see)
SIGMA_FLOOR = {"pitch_deg": 0.5, "roll_deg": 0.5, "vfov_deg": 1.0, "height_m": 0.5}
HEIGHT_FLOOR_REL = 0.08  # vehicle widths differ by ~5 %, detectors pad boxes


@dataclass(frozen=True)
class TrafficCalibration:
    """What the camera's traffic says about the camera (pixels, degrees, metres).

    ``vp1_px`` / ``vp2_px``: the vanishing points (ideal pixels; ``None`` where not
    found; a point far outside the image is still a point). ``focal_source``: "traffic"
    (two orthogonal VPs), "given" (the caller's focal length) or ``None`` (undetermined,
    and then pitch, roll and vfov are ``None``). ``degenerate``: fewer than two
    directions; ``notes`` says what is missing and why.
    """

    width: int
    height: int
    vp1_px: tuple[float, float] | None
    vp2_px: tuple[float, float] | None
    focal_px: float | None
    vfov_deg: float | None
    pitch_deg: float | None
    roll_deg: float | None
    height_m: float | None
    sigma: dict[str, float]
    focal_source: str | None
    degenerate: bool
    tracks_used: int
    tracks_vp1: int
    tracks_vp2: int
    notes: list[str] = field(default_factory=list)

    def values(self) -> dict[str, float]:
        """The estimated values by start-value name (those that were determined)."""
        out = {
            "vfov_deg": self.vfov_deg if self.focal_source == "traffic" else None,
            "pitch_deg": self.pitch_deg,
            "roll_deg": self.roll_deg,
            "height_m": self.height_m,
        }
        return {k: float(v) for k, v in out.items() if v is not None and math.isfinite(v)}

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON (for ``fit.start``)."""
        return {
            "vp1_px": list(self.vp1_px) if self.vp1_px else None,
            "vp2_px": list(self.vp2_px) if self.vp2_px else None,
            "focal_px": self.focal_px,
            "vfov_deg": self.vfov_deg,
            "pitch_deg": self.pitch_deg,
            "roll_deg": self.roll_deg,
            "height_m": self.height_m,
            "sigma": dict(self.sigma),
            "focal_source": self.focal_source,
            "degenerate": self.degenerate,
            "tracks_used": self.tracks_used,
            "tracks_vp1": self.tracks_vp1,
            "tracks_vp2": self.tracks_vp2,
            "notes": list(self.notes),
        }


# ----------------------------------------------------------------------------- lines
def track_lines(
    tracks: pd.DataFrame,
    width: int,
    height: int,
    *,
    min_move: float = 0.06,
    max_rms_px: float = 1.5,
    max_rms_share: float = 0.012,
    ideal: Any = None,
) -> pd.DataFrame:
    """One line per moving, straight track, through its boxes' bottom centres.

    Boxes touching the image's sides or bottom are left out (their bottom centre is the
    cut's, not the vehicle's). A track counts when its points span at least ``min_move``
    of the image's diagonal and lie within ``max(max_rms_px, max_rms_share * span)`` RMS
    of their total-least-squares line. ``ideal``: a function taking (n, 2) pixels to
    ideal (undistorted) pixels. Returns track_id, mid_u, mid_v (pixels), dir_u, dir_v
    (unit), length_px, rms_px, n, box rows kept (``rows``: indices into ``tracks``).
    """
    cols = ["track_id", "mid_u", "mid_v", "dir_u", "dir_v", "length_px", "rms_px", "n"]
    if tracks.empty:
        return pd.DataFrame(columns=cols)
    b = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    inside = (
        (b[:, 0] > EDGE_MARGIN_PX)
        & (b[:, 2] < width - EDGE_MARGIN_PX)
        & (b[:, 3] < height - EDGE_MARGIN_PX)
        & (b[:, 1] > EDGE_MARGIN_PX)
    )
    uv = np.stack([0.5 * (b[:, 0] + b[:, 2]), b[:, 3]], axis=1)
    if ideal is not None:
        uv = np.asarray(ideal(uv), float)
    inside &= np.isfinite(uv).all(axis=1)
    ids = tracks["track_id"].to_numpy()[inside]
    uv = uv[inside]
    diag = math.hypot(width, height)
    rows = []
    codes, names = pd.factorize(pd.Series(ids))
    order = np.argsort(codes, kind="stable")
    bounds = np.flatnonzero(np.diff(codes[order])) + 1
    for grp in np.split(order, bounds):
        if len(grp) < 5:
            continue
        p = uv[grp]
        mid = p.mean(axis=0)
        _, s, vt = np.linalg.svd(p - mid, full_matrices=False)
        d = vt[0]
        along = (p - mid) @ d
        span = float(along.max() - along.min())
        rms = float(s[1] / math.sqrt(len(p)))
        if span < min_move * diag or rms > max(max_rms_px, max_rms_share * span):
            continue
        centre = mid + d * 0.5 * (along.max() + along.min())
        rows.append((names[codes[grp[0]]], *centre, *d, span, rms, len(p)))
    return pd.DataFrame(rows, columns=cols)


# ----------------------------------------------------------------------------- VPs
def _homog(uv: FloatArray, pp: tuple[float, float], scale: float) -> FloatArray:
    return np.column_stack(
        [(uv[:, 0] - pp[0]) / scale, (uv[:, 1] - pp[1]) / scale, np.ones(len(uv))]
    )


def _offsets_px(
    vp: FloatArray, mid: FloatArray, d: FloatArray, half: FloatArray, scale: float
) -> FloatArray:
    """Each track's endpoint offset (pixels) from the line through its midpoint and the
    VP (homogeneous, normalised coordinates): half its length times the sine of the
    angle between its direction and the direction to the VP."""
    to_vp = vp[:2][None, :] - vp[2] * mid[:, :2]  # direction from the midpoint to the VP
    norm = np.hypot(to_vp[:, 0], to_vp[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        sin = (d[:, 0] * to_vp[:, 1] - d[:, 1] * to_vp[:, 0]) / norm
    return np.nan_to_num(sin, nan=1.0) * half


def _ransac(
    mid: FloatArray,
    d: FloatArray,
    half: FloatArray,
    thr_px: float,
    rng: np.random.Generator,
    iters: int = 400,
) -> tuple[FloatArray | None, NDArray[np.bool_]]:
    n = len(mid)
    if n < 2:
        return None, np.zeros(n, bool)
    lines = np.cross(mid, np.column_stack([mid[:, :2] + d, np.ones(n)]))
    pairs = (
        np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
        if n * (n - 1) // 2 <= iters
        else rng.integers(0, n, size=(iters, 2))
    )
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    best, best_score = None, -1.0
    for i, j in pairs:
        vp = np.cross(lines[i], lines[j])
        nv = np.linalg.norm(vp)
        if nv < 1e-12:
            continue
        vp = vp / nv
        r = _offsets_px(vp, mid, d, half, 1.0)
        score = float(np.sum(np.clip(1.0 - (r / thr_px) ** 2, 0.0, None) * half))  # MSAC
        if score > best_score:
            best, best_score = vp, score
    if best is None:
        return None, np.zeros(n, bool)
    return best, np.abs(_offsets_px(best, mid, d, half, 1.0)) < thr_px


def _refine(
    vp0: FloatArray, mid: FloatArray, d: FloatArray, half: FloatArray, f_scale: float
) -> FloatArray:
    """Soft-L1 least squares of the endpoint offsets over the VP on the unit sphere."""
    vp0 = vp0 * (1.0 if vp0[2] >= 0 else -1.0)
    theta0 = math.acos(float(np.clip(vp0[2], -1, 1)))
    phi0 = math.atan2(vp0[1], vp0[0])

    def unit(x: FloatArray) -> FloatArray:
        return np.array(
            [math.sin(x[0]) * math.cos(x[1]), math.sin(x[0]) * math.sin(x[1]), math.cos(x[0])]
        )

    res = least_squares(
        lambda x: _offsets_px(unit(x), mid, d, half, 1.0),
        np.array([theta0, phi0]),
        loss="soft_l1",
        f_scale=f_scale,
        x_scale=1e-3,
    )
    return unit(res.x)


def _pixel(vp: FloatArray, pp: tuple[float, float], scale: float) -> tuple[float, float]:
    if abs(vp[2]) < 1e-12:
        return (
            math.copysign(1e12, vp[0]) if vp[0] else pp[0],
            math.copysign(1e12, vp[1]) if vp[1] else pp[1],
        )
    return (float(vp[0] / vp[2] * scale + pp[0]), float(vp[1] / vp[2] * scale + pp[1]))


def focal_from_vps(
    v1_px: tuple[float, float], v2_px: tuple[float, float], pp: tuple[float, float]
) -> float:
    """Focal length (pixels) from the VPs of two orthogonal directions: sqrt(-(v1-c).(v2-c));
    NaN where the product is not negative (the directions are not orthogonal for any
    camera with this principal point)."""
    prod = (v1_px[0] - pp[0]) * (v2_px[0] - pp[0]) + (v1_px[1] - pp[1]) * (v2_px[1] - pp[1])
    return math.sqrt(-prod) if prod < 0 else float("nan")


def _up_from_rays(d1: FloatArray, d2: FloatArray) -> FloatArray:
    up = np.cross(d1, d2)
    up /= np.linalg.norm(up)
    return up if up[1] < 0 else -up  # up points to negative image y (camera y is down)


def _angles_from_up(up: FloatArray) -> tuple[float, float]:
    """(pitch, roll) in degrees of the camera whose frame sees the world's up as ``up``
    (see rotation_enu_to_cam: up = (sin r cos p, -cos r cos p, -sin p))."""
    pitch = math.degrees(math.asin(float(np.clip(-up[2], -1.0, 1.0))))
    roll = math.degrees(math.atan2(up[0], -up[1]))
    return pitch, roll


def angles_from_vps(
    v1_px: tuple[float, float], v2_px: tuple[float, float], focal_px: float, pp: tuple[float, float]
) -> tuple[float, float]:
    """(pitch, roll) in degrees from the VPs of two horizontal directions: the world's
    up is perpendicular to both rays."""
    d1 = np.array([v1_px[0] - pp[0], v1_px[1] - pp[1], focal_px])
    d2 = np.array([v2_px[0] - pp[0], v2_px[1] - pp[1], focal_px])
    return _angles_from_up(_up_from_rays(d1, d2))


def pitch_from_vp(
    v1_px: tuple[float, float], focal_px: float, pp: tuple[float, float], roll_deg: float = 0.0
) -> float:
    """Pitch (degrees) from one horizontal direction's VP, given the focal length and the
    roll (the horizon through the VP at that roll)."""
    r = math.radians(roll_deg)
    x, y = v1_px[0] - pp[0], v1_px[1] - pp[1]
    # up . (x, y, f) = 0 with up = (sin r cos p, -cos r cos p, -sin p)
    return math.degrees(math.atan2(x * math.sin(r) - y * math.cos(r), focal_px))


# ----------------------------------------------------------------------------- height
def _road_heading(cam: PinholeCamera, vp1_px: tuple[float, float]) -> float:
    ray = cam.rays_enu(np.array(vp1_px, float))
    return math.degrees(math.atan2(ray[0], ray[1]))


def _box_widths(
    cam: PinholeCamera, uv: FloatArray, heading_deg: float, size: FloatArray
) -> FloatArray:
    """Predicted box widths (pixels) of vehicles of ``size`` (n, 3: length, width, height,
    metres) heading ``heading_deg``, placed so that their box's bottom centre is ``uv``
    (ideal pixels) on the road under ``cam``; two fixed-point passes of the placement."""
    h = math.radians(heading_deg)
    along = np.array([math.sin(h), math.cos(h), 0.0])
    across = np.array([math.cos(h), -math.sin(h), 0.0])
    signs = np.array([(a, c, z) for a in (-0.5, 0.5) for c in (-0.5, 0.5) for z in (0.0, 1.0)])
    offs = (
        signs[None, :, 0:1] * size[:, None, 0:1] * along
        + signs[None, :, 1:2] * size[:, None, 1:2] * across
        + signs[None, :, 2:3] * size[:, None, 2:3] * np.array([0.0, 0.0, 1.0])
    )
    target = cam.ground_from_pixel(uv)
    centre = target
    for _ in range(3):
        px = cam.project(centre[:, None, :] + offs)
        box_uv = np.stack([0.5 * (px[..., 0].min(1) + px[..., 0].max(1)), px[..., 1].max(1)], 1)
        shift = target - cam.ground_from_pixel(box_uv)
        centre = centre + shift
    px = cam.project(centre[:, None, :] + offs)
    return px[..., 0].max(1) - px[..., 0].min(1)


def _height_from_sizes(
    pitch: float,
    roll: float,
    focal: float,
    pp: tuple[float, float],
    size_wh: tuple[int, int],
    vp1_px: tuple[float, float],
    uv: FloatArray,
    width_px: FloatArray,
    size: FloatArray,
    track: NDArray,
    scale_range: tuple[float, float] = (1.5, 80.0),
    max_steps: int = 30,
    tol: float = 1e-4,
) -> tuple[float, FloatArray]:
    """Camera height (m) at which the priors' boxes are as wide as the detected ones:
    per box the scale (the camera 1 m up, the vehicles shrunk by the height) solved by
    fixed-point steps on width ~ 1 / scale, each box until its width matches to ``tol``
    (far boxes in two or three steps; a near truck's own depth makes it a contraction of
    about 0.3 a step, a dozen steps), boxes whose scale leaves ``scale_range`` or that do
    not converge in ``max_steps`` dropped; the median per track, the median of the
    tracks."""
    cam = PinholeCamera(size_wh[0], size_wh[1], focal, 0.0, pitch, roll, 1.0, cx=pp[0], cy=pp[1])
    heading = _road_heading(cam, vp1_px)
    lo, hi = scale_range
    n = len(uv)
    g = np.full(n, math.sqrt(lo * hi))
    done = np.zeros(n, bool)
    active = np.flatnonzero(np.isfinite(width_px) & (width_px > 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(max_steps):
            if not len(active):
                break
            ga = g[active]
            ratio = (
                _box_widths(cam, uv[active], heading, size[active] / ga[:, None]) / width_px[active]
            )
            conv = np.abs(ratio - 1.0) < tol
            done[active[conv]] = True
            g[active] = np.where(conv, ga, np.clip(ga * ratio, 0.5 * lo, 2.0 * hi))
            # a box whose scale is pinned beyond the range, or whose width is not finite
            # there, never comes back
            gone = (
                ~np.isfinite(ratio)
                | ((ga <= 0.5 * lo) & (ratio < 1))
                | ((ga >= 2 * hi) & (ratio > 1))
            )
            active = active[~conv & ~gone]
    est = np.where(done & (g >= lo) & (g <= hi), g, np.nan)
    per_track = pd.Series(est).groupby(track).median().dropna()
    return (float(per_track.median()) if len(per_track) else float("nan")), per_track.to_numpy(
        float
    )


# ----------------------------------------------------------------------------- estimate
@dataclass
class _Lines:
    mid: FloatArray  # homogeneous, normalised coordinates
    d: FloatArray  # unit directions (pixels)
    half: FloatArray  # half lengths (pixels)
    ids: NDArray

    def take(self, idx: NDArray) -> _Lines:
        return _Lines(self.mid[idx], self.d[idx], self.half[idx], self.ids[idx])


def _find_vp(
    lines: _Lines, thr_px: float, rng: np.random.Generator
) -> tuple[FloatArray | None, NDArray[np.bool_]]:
    vp, inl = _ransac(lines.mid, lines.d, lines.half, thr_px, rng)
    if vp is None or inl.sum() < MIN_TRACKS:
        return None, np.zeros(len(lines.mid), bool)
    vp = _refine(vp, lines.mid[inl], lines.d[inl], lines.half[inl], 0.5 * thr_px)
    inl = np.abs(_offsets_px(vp, lines.mid, lines.d, lines.half, 1.0)) < thr_px
    if inl.sum() < MIN_TRACKS:
        return None, inl
    return _refine(vp, lines.mid[inl], lines.d[inl], lines.half[inl], 0.5 * thr_px), inl


def _solve(
    vp1: FloatArray,
    vp2: FloatArray | None,
    given_f: float | None,
    pp: tuple[float, float],
    scale: float,
) -> tuple[float, float, float, str | None]:
    """(focal, pitch, roll, focal source) from the VPs; NaN where undetermined."""
    v1 = _pixel(vp1, pp, scale)
    f = float("nan")
    src: str | None = None
    if given_f is not None:
        f, src = given_f, "given"
    elif vp2 is not None:
        f = focal_from_vps(v1, _pixel(vp2, pp, scale), pp)
        src = "traffic" if math.isfinite(f) else None
    if not math.isfinite(f):
        return float("nan"), float("nan"), float("nan"), None
    if vp2 is not None:
        d1 = np.array([vp1[0] * scale, vp1[1] * scale, vp1[2] * f])
        d2 = np.array([vp2[0] * scale, vp2[1] * scale, vp2[2] * f])
        pitch, roll = _angles_from_up(_up_from_rays(d1, d2))
        return f, pitch, roll, src
    d1 = np.array([vp1[0] * scale, vp1[1] * scale, vp1[2] * f])
    pitch = math.degrees(math.atan2(-d1[1] * math.copysign(1.0, d1[2] or 1.0), abs(d1[2])))
    return f, pitch, float("nan"), src


def estimate_from_tracks(
    tracks: pd.DataFrame,
    width: int,
    height: int,
    *,
    focal_px: float | None = None,
    principal_point: tuple[float, float] | None = None,
    ideal: Any = None,
    n_boot: int = 30,
    seed: int = 0,
    max_vfov_deg: float = 120.0,
    min_vfov_deg: float = 1.0,
) -> TrafficCalibration:
    """Focal length, pitch, roll and camera height of a camera from its tracks (a table
    as :func:`roadsync.io.tracks.read_camera_tracks` returns: timestamp, track_id, x1,
    y1, x2, y2, optional class), each with a bootstrap standard deviation.

    ``focal_px``, ``principal_point``, ``ideal`` (pixels -> undistorted pixels): what
    the site knows of the lens (a lab calibration); without them the principal point is
    the image centre and the focal length comes from two orthogonal directions or stays
    undetermined.
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"width, height: expected a positive image size, got {width}x{height}")
    missing = [c for c in ("track_id", "x1", "y1", "x2", "y2") if c not in tracks.columns]
    if missing:
        raise ValueError(f"tracks: missing columns {missing}")
    pp = principal_point or (width / 2.0, height / 2.0)
    scale = float(max(width, height))
    notes: list[str] = []
    table = track_lines(tracks, width, height, ideal=ideal)
    uv_mid = table[["mid_u", "mid_v"]].to_numpy(float)
    lines = _Lines(
        _homog(uv_mid, pp, scale),
        table[["dir_u", "dir_v"]].to_numpy(float),
        0.5 * table["length_px"].to_numpy(float),
        table["track_id"].to_numpy(),
    )
    thr = max(3.0, 0.003 * math.hypot(width, height))
    rng = np.random.default_rng(seed)
    vp1, in1 = _find_vp(lines, thr, rng)
    empty = TrafficCalibration(
        width,
        height,
        None,
        None,
        None,
        None,
        None,
        None,
        None,
        {},
        None,
        True,
        len(table),
        0,
        0,
        notes,
    )
    if vp1 is None:
        notes.append(
            f"no road direction: {len(table)} straight moving tracks, {MIN_TRACKS} agreeing needed"
        )
        return empty
    rest = lines.take(np.flatnonzero(~in1))
    vp2, in2 = _find_vp(rest, thr, rng)
    if vp2 is not None and focal_px is None:
        f2 = focal_from_vps(_pixel(vp1, pp, scale), _pixel(vp2, pp, scale), pp)
        vf = float(vfov_from_focal(f2, height)) if math.isfinite(f2) else float("nan")
        if not (min_vfov_deg <= vf <= max_vfov_deg):
            notes.append(
                f"a second direction ({int(in2.sum())} tracks) is not orthogonal to the road's "
                f"for any field of view in {min_vfov_deg:g}-{max_vfov_deg:g} deg: not used"
            )
            vp2, in2 = None, np.zeros(len(rest.mid), bool)
    if vp2 is None:
        notes.append(
            "one traffic direction only: focal length "
            + ("given" if focal_px is not None else "undetermined (pitch and roll too)")
            + "; roll not determined"
        )
    l1, l2 = lines.take(np.flatnonzero(in1)), rest.take(np.flatnonzero(in2))
    f, pitch, roll, src = _solve(vp1, vp2, focal_px, pp, scale)
    boxes = _height_rows(tracks, set(l1.ids), width, height, ideal, rng)
    hgt = float("nan")
    if math.isfinite(pitch) and math.isfinite(roll) and boxes is not None:
        hgt, _ = _height_from_sizes(
            pitch, roll, f, pp, (width, height), _pixel(vp1, pp, scale), *boxes
        )
    elif math.isfinite(pitch):
        notes.append("camera height needs the roll: not estimated")
    boot = _bootstrap(
        l1, l2, vp1, vp2, focal_px, pp, scale, (width, height), boxes, thr, n_boot, rng
    )
    sig = {}
    for name, value in (
        ("focal_px", f),
        ("pitch_deg", pitch),
        ("roll_deg", roll),
        ("height_m", hgt),
    ):
        col = boot[name]
        if math.isfinite(value) and np.isfinite(col).sum() >= 3:
            sig[name] = float(np.nanstd(col))
    vfov = float(vfov_from_focal(f, height)) if math.isfinite(f) else float("nan")
    if "focal_px" in sig and src == "traffic":
        sig["vfov_deg"] = math.hypot(
            sig["focal_px"] * float(np.degrees(np.sin(np.radians(vfov)))) / f,
            SIGMA_FLOOR["vfov_deg"],
        )
    for name in ("pitch_deg", "roll_deg"):
        if name in sig:
            sig[name] = math.hypot(sig[name], SIGMA_FLOOR[name])
    if "height_m" in sig:
        sig["height_m"] = math.hypot(
            sig["height_m"], HEIGHT_FLOOR_REL * hgt, SIGMA_FLOOR["height_m"]
        )

    def ok(x: float) -> float | None:
        return x if math.isfinite(x) else None

    return TrafficCalibration(
        width,
        height,
        _pixel(vp1, pp, scale),
        _pixel(vp2, pp, scale) if vp2 is not None else None,
        ok(f),
        ok(vfov),
        ok(pitch),
        ok(roll),
        ok(hgt),
        sig,
        src,
        vp2 is None,
        len(table),
        len(l1.mid),
        len(l2.mid),
        notes,
    )


def _height_rows(
    tracks: pd.DataFrame,
    ids: set[Any],
    width: int,
    height: int,
    ideal: Any,
    rng: np.random.Generator,
    per_track: int = 12,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray] | None:
    """Boxes of the road's tracks for the height: whole boxes (not at the image's edges),
    up to ``per_track`` of each track: (bottom centres, widths, prior sizes, track ids)."""
    sel = tracks[tracks["track_id"].isin(ids)]
    b = sel[["x1", "y1", "x2", "y2"]].to_numpy(float)
    m = 0.02 * min(width, height)
    keep = (
        (b[:, 0] > m) & (b[:, 2] < width - m) & (b[:, 3] < height - m) & (b[:, 1] > EDGE_MARGIN_PX)
    )
    sel, b = sel[keep], b[keep]
    if sel.empty:
        return None
    pick = (
        pd.Series(np.arange(len(sel)))
        .groupby(sel["track_id"].to_numpy())
        .apply(lambda s: s.iloc[np.linspace(0, len(s) - 1, min(len(s), per_track)).astype(int)])
        .to_numpy(int)
    )
    sel, b = sel.iloc[pick], b[pick]
    left = np.column_stack([b[:, 0], b[:, 3]])
    right = np.column_stack([b[:, 2], b[:, 3]])
    if ideal is not None:
        left, right = np.asarray(ideal(left), float), np.asarray(ideal(right), float)
    uv = 0.5 * (left + right)
    w = right[:, 0] - left[:, 0]
    classes = sel["class"].to_numpy() if "class" in sel.columns else None
    size = np.column_stack(size_prior(classes, len(sel)))
    return uv, w, size, sel["track_id"].to_numpy()


def _bootstrap(
    l1: _Lines,
    l2: _Lines,
    vp1: FloatArray,
    vp2: FloatArray | None,
    given_f: float | None,
    pp: tuple[float, float],
    scale: float,
    size_wh: tuple[int, int],
    boxes: tuple[FloatArray, FloatArray, FloatArray, NDArray] | None,
    thr: float,
    n_boot: int,
    rng: np.random.Generator,
) -> dict[str, FloatArray]:
    out = {k: np.full(n_boot, np.nan) for k in ("focal_px", "pitch_deg", "roll_deg", "height_m")}
    for k in range(n_boot):
        s1 = l1.take(rng.integers(0, len(l1.mid), len(l1.mid)))
        b1 = _refine(vp1, s1.mid, s1.d, s1.half, 0.5 * thr)
        b2 = None
        if vp2 is not None:
            s2 = l2.take(rng.integers(0, len(l2.mid), len(l2.mid)))
            b2 = _refine(vp2, s2.mid, s2.d, s2.half, 0.5 * thr)
        f, pitch, roll, _ = _solve(b1, b2, given_f, pp, scale)
        out["focal_px"][k], out["pitch_deg"][k], out["roll_deg"][k] = f, pitch, roll
        if boxes is not None and math.isfinite(roll):
            chosen = set(s1.ids)
            m = np.isin(boxes[3], list(chosen))
            if m.any():
                out["height_m"][k] = _height_from_sizes(
                    pitch, roll, f, pp, size_wh, _pixel(b1, pp, scale), *(x[m] for x in boxes)
                )[0]
    return out
