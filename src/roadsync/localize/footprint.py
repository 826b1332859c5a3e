"""Pixel boxes -> footprint centres on the road, in closed form.

Footprint-aware: a 2D box is the bounding rectangle of the vehicle's 3D box, so each of
its edges is the projection of one corner: the bottom row the lowest ground corner, the
side columns the outermost corners, not the vehicle's centre. Given the camera, the
vehicle's heading of travel and its size, each edge is linear in the centre's forward
distance F and sideways offset S once the corner is known, and which corner it is
follows from the heading alone:

    S = F g + H h + k            (from the side edges; g, h from the column, k the corner)
    F = max_j F_j(S)             (from the bottom row; F_j linear in S)

so F and S come in closed form, exact for a pinhole camera (fx != fy, any principal
point, roll included) over a road plane (solved in the plane's own frame); through a
lens, the box's edges are refined from the vehicle's own projected box. A box cut by the
image's left or right edge is placed from its other side; one cut at the bottom from its
top row and its width. Vectorised and chunked: millions of boxes a second.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roadsync.geometry.boxes import NO_BIAS, project_boxes_both
from roadsync.geometry.camera import PinholeCamera, headings_in_frame, ideal_boxes
from roadsync.localize.priors import DEFAULT_SIZE_SD

__all__ = [
    "BORDER_MARGIN_PX",
    "bottom_centres",
    "footprint_centres",
    "footprint_centres_cameras",
    "footprint_centres_many",
    "remove_box_bias",
]

FloatArray = NDArray[np.float64]

# a box edge this close to the image border is taken as cut by it (a detector's edges are
# noisy by 1-1.5 px, so a clipped edge can land a few pixels inside)
BORDER_MARGIN_PX = 4.0

# the noise of a box edge, for weighting the depth of boxes cut at the bottom
PIXEL_SIGMA_PX = 1.5

# and the error of a heading of travel taken from a track (degrees)
HEADING_SIGMA_DEG = 3.0

CHUNK_ROWS = 1 << 12  # rows per pass: the temporaries of one chunk stay in the CPU cache


def footprint_centres(
    cam: PinholeCamera,
    boxes_px: ArrayLike,
    heading_deg: ArrayLike,
    length_m: ArrayLike,
    width_m: ArrayLike,
    height_m: ArrayLike,
    *,
    size_sd_m: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    ideal_px: ArrayLike | None = None,
    box_bias: tuple[float, ...] = NO_BIAS,
    lens_passes: int = 2,
) -> FloatArray:
    """Footprint centres (n, 2) in the camera's ENU frame of boxes (n, 4: x1 y1 x2 y2).

    ``ideal_px``: the same boxes with the lens distortion taken out
    (``geometry.camera.ideal_boxes``), when the caller has them already. ``box_bias``:
    the detector's systematic offset of each edge (see ``remove_box_bias``), taken out
    first. ``lens_passes``: refinements of a distorted box's ideal edges from the
    vehicle's projected box (0: the edges' midpoints only, centimetres to decimetres off
    near the image border; for association, where that does not matter).

    ``size_sd_m``: how uncertain the length, width and height are (standard deviations),
    used only to weigh the two depths of a box cut by the image's bottom edge; by default
    ``DEFAULT_SIZE_SD`` times the size. NaN for boxes whose bottom lies at or above the
    horizon.
    """
    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    n = len(b)
    sizes = [np.asarray(x, dtype=float) for x in (length_m, width_m, height_m)]
    spread = (
        [k * x for k, x in zip(DEFAULT_SIZE_SD, sizes, strict=True)]
        if size_sd_m is None
        else list(size_sd_m)
    )
    per_row = [
        np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (heading_deg, *sizes, *spread)
    ]
    # which edges the image border cut, on the pixels as detected (before the lens is
    # taken out)
    m = BORDER_MARGIN_PX
    left = b[:, 0] <= m
    right = b[:, 2] >= cam.width - m
    cut = (b[:, 3] >= cam.height - m) & (b[:, 1] > m)
    ideal = (
        ideal_boxes(cam, b)
        if ideal_px is None
        else np.asarray(ideal_px, dtype=float).reshape(-1, 4)
    )
    if any(box_bias):  # which edges were clipped is judged on the boxes as detected
        raw = b
        b = remove_box_bias(raw, box_bias, cam.width, cam.height)
        ideal = remove_box_bias(ideal, box_bias, cam.width, cam.height, cut_from=raw)
    # a tilted road: solve over the level road of the plane's own frame, then rotate back
    level, q = cam.road_frame()
    if cam.tilted:
        per_row[0] = headings_in_frame(per_row[0], q)
    rot = q if cam.tilted else None
    out = _solve_level(level, rot, ideal, left, right, cut, per_row)
    for _ in range(lens_passes if cam.dist and _lens_bow_px(cam) > 0.05 else 0):
        # a box through a lens is the bounding box of the distorted corners, not the
        # distortion of the ideal box's edge midpoints: move each edge by what the lens
        # does to the box of the vehicle where it now stands, and solve again
        size = np.stack(per_row[1:4], axis=1)
        heading = np.asarray(np.broadcast_to(heading_deg, (n,)), dtype=float)
        ideal_of, lens_of = project_boxes_both(cam, out, heading, size)
        shift = ideal_of - lens_of
        better = b + np.where(np.isfinite(shift), shift, ideal - b)
        out = _solve_level(level, rot, better, left, right, cut, per_row)
    return out


def unclipped_edges(boxes_px: FloatArray, width: int, height: int) -> NDArray[np.bool_]:
    """Which edges (n, 4: left, top, right, bottom) of the boxes lie inside the image,
    beyond ``BORDER_MARGIN_PX`` of its border (the others the border may have clipped)."""
    b, m = boxes_px, BORDER_MARGIN_PX
    return np.stack([b[:, 0] > m, b[:, 1] > m, b[:, 2] < width - m, b[:, 3] < height - m], 1)


def remove_box_bias(
    boxes_px: ArrayLike,
    bias: tuple[float, ...],
    width: int,
    height: int,
    *,
    cut_from: ArrayLike | None = None,
) -> FloatArray:
    """Boxes (n, 4) as the projected 3D box would be, from a detector that moves each
    edge outwards by ``bias`` (left, top, right, bottom) of the box's width or height
    (negative: inwards). An edge on the image border (within the margin, judged on
    ``cut_from`` if given) was clipped, not moved, and is kept."""
    b = np.array(boxes_px, dtype=float).reshape(-1, 4)
    ref = b if cut_from is None else np.asarray(cut_from, dtype=float).reshape(-1, 4)
    bl, bt, br, bb = (float(x) for x in bias)
    free = unclipped_edges(ref, width, height)
    sh = np.where(free, np.array([bl, bt, br, bb]), 0.0)
    # a detector never shrinks a box to nothing (cameras.json refuses such a bias)
    w = (b[:, 2] - b[:, 0]) / np.maximum(1.0 + sh[:, 0] + sh[:, 2], 0.1)
    h = (b[:, 3] - b[:, 1]) / np.maximum(1.0 + sh[:, 1] + sh[:, 3], 0.1)
    b[:, 0] += sh[:, 0] * w
    b[:, 2] -= sh[:, 2] * w
    b[:, 1] += sh[:, 1] * h
    b[:, 3] -= sh[:, 3] * h
    return b


def _lens_bow_px(cam: PinholeCamera) -> float:
    """How far the lens moves the image's corners (pixels): the midpoint undistortion of a
    box's edges is off by a small share of it, so below a pixel or so it needs no
    refinement."""
    return _bow_of_lens(
        cam.width, cam.height, cam.focal_px, cam.aspect, cam.cx, cam.cy, tuple(cam.dist)
    )


@functools.lru_cache(maxsize=64)  # one lens is asked many times (association rounds)
def _bow_of_lens(
    w: int,
    h: int,
    focal_px: float,
    aspect: float,
    cx: float | None,
    cy: float | None,
    dist: tuple[float, ...],
) -> float:
    cam = PinholeCamera(w, h, focal_px, 0.0, 0.0, aspect=aspect, cx=cx, cy=cy, dist=dist)
    corners = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
    ideal = cam.ideal_pixels(corners)
    if not np.isfinite(ideal).all():
        return np.inf
    return 0.05 * float(np.max(np.hypot(*(ideal - corners).T)))


def _solve_level(
    level: PinholeCamera,
    q: FloatArray | None,
    ideal: FloatArray,
    left: NDArray[np.bool_],
    right: NDArray[np.bool_],
    cut: NDArray[np.bool_],
    per_row: list[NDArray],
) -> FloatArray:
    """The closed form in chunks over the level road frame, back in ENU through ``q``
    (None: the road is level)."""
    n = len(ideal)
    out = np.empty((n, 2))
    for a in range(0, n, CHUNK_ROWS):
        z = slice(a, a + CHUNK_ROWS)
        out[z] = _footprint_chunk(
            level, ideal[z], left[z], right[z], cut[z], *(x[z] for x in per_row)
        )
    if q is not None:
        out = (np.column_stack([out, np.zeros(n)]) @ q)[:, :2]  # q^T x, row by row
    return out


def _footprint_chunk(
    cam: PinholeCamera | _RowCameras,
    b: FloatArray,
    left: NDArray[np.bool_],
    right: NDArray[np.bool_],
    cut: NDArray[np.bool_],
    heading_deg: FloatArray,
    length_m: FloatArray,
    width_m: FloatArray,
    height_m: FloatArray,
    length_sd: FloatArray,
    width_sd: FloatArray,
    height_sd: FloatArray,
) -> FloatArray:
    """The closed form on one chunk of rows (ideal pixels, a level road); see
    ``_edge_terms`` and ``_row_depth``. ``left``, ``right``, ``cut``: the box's left,
    right or bottom edge is the image border's. ``cam``: one camera, or one per row."""
    fx, fy = cam.fx, cam.fy
    trig = cam.trig if isinstance(cam, _RowCameras) else None
    if trig is not None:
        cp, sp, cr, sr, ch, sh = trig
    else:
        cp, sp = _cos_sin(cam.pitch_deg)
        cr, sr = _cos_sin(cam.roll_deg)
        ch, sh = _cos_sin(cam.heading_deg)
    assert cam.cx is not None and cam.cy is not None
    n, hc = len(b), cam.height_m
    x1, y1, x2, y2 = (np.ascontiguousarray(b[:, k]) for k in range(4))
    rel = heading_deg - cam.heading_deg
    np.radians(rel, out=rel)
    cd, sd = np.cos(rel), np.sin(rel)
    half_l = 0.5 * length_m
    half_w = 0.5 * width_m
    c_ = half_l * cd  # C = L/2 cos, A = L/2 sin, B = W/2 cos, D = W/2 sin
    a_ = half_l * sd
    b_ = half_w * cd
    d_ = half_w * sd
    corners = (c_ - d_, c_ + d_, a_ + b_, a_ - b_)
    # sideways, from each vertical edge: S = F g + H h + k (columns through fx)
    g1, h1, k1 = _edge_terms(x1 - cam.cx, fx, cp, sp, cr, sr, height_m, *corners, -1.0)
    g2, h2, k2 = _edge_terms(x2 - cam.cx, fx, cp, sp, cr, sr, height_m, *corners, 1.0)
    g = g1 + g2
    g *= 0.5
    h = h1 + h2
    h *= 0.5
    k = k1 + k2
    k *= 0.5
    both = left & right  # wider than the image: the ray through the middle, mid-height
    if both.any():
        k[both] = -0.5 * height_m[both] * h[both]
    one = left ^ right  # cut on one side: the other edge
    if one.any():
        for dst, a, c in ((g, g1, g2), (h, h1, h2), (k, k1, k2)):
            dst[one] = np.where(left[one], c[one], a[one])
    # forward distance: the bottom row is the lowest ground corner (rows through fy)
    f_c = _row_depth(y2 - cam.cy, hc, hc, fy, cp, sp, cr, sr, g, h, k, corners, lowest=True)
    # a box cut by the image's bottom edge has no bottom: its depth from its top (the far
    # roof corner, through the vehicle's height) and from its width (both sides in view,
    # through the vehicle's size), weighted by how well the size prior knows each
    if cut.any():
        hv = height_m[cut]
        at = functools.partial(_rows_of, rows=cut)  # per-row camera values of the cut rows
        f_top = _row_depth(
            y1[cut] - at(cam.cy),
            at(hc) - hv,
            at(hc),
            at(fy),
            at(cp),
            at(sp),
            at(cr),
            at(sr),
            g[cut],
            h[cut],
            k[cut],
            (corners[0][cut], corners[1][cut], corners[2][cut], corners[3][cut]),
            lowest=False,
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            f_w = (k2[cut] - k1[cut] + at(hc) * (h2[cut] - h1[cut])) / (g1[cut] - g2[cut])
        half_d = np.abs(c_[cut]) + np.abs(d_[cut])
        f_cut = _mix_depths(
            f_top,
            f_w,
            ~(left | right)[cut] & (x2[cut] - x1[cut] > 1.0),
            (x2[cut] - x1[cut]),
            at(cp),
            at(sp),
            at(hc),
            hv,
            half_d,
            np.abs(sd[cut]) * length_sd[cut],
            np.abs(cd[cut]) * width_sd[cut],
            height_sd[cut],
            np.abs(a_[cut]) + np.abs(b_[cut]),
        )
        f_c[cut] = np.where(np.isfinite(f_cut), f_cut, f_c[cut])
    s_c = f_c * g
    s_c += hc * h
    s_c += k
    out = np.empty((n, 2))
    e = s_c * ch
    e += cam.east_m
    e += f_c * sh
    out[:, 0] = e
    s_c *= -sh
    s_c += cam.north_m
    f_c *= ch
    s_c += f_c
    out[:, 1] = s_c
    return out


def _cos_sin(angle_deg: float | FloatArray) -> tuple[float | FloatArray, float | FloatArray]:
    """cos and sin of degrees: math's for one camera (as always), numpy's per row."""
    if np.ndim(angle_deg) == 0:
        a = math.radians(angle_deg)
        return math.cos(a), math.sin(a)
    a = np.radians(angle_deg)
    return np.cos(a), np.sin(a)


def _rows_of(x: float | FloatArray, rows: NDArray[np.bool_]) -> float | FloatArray:
    """A camera value of the selected rows: itself for one camera, else those rows'."""
    return x if np.ndim(x) == 0 else x[rows]


@dataclass(frozen=True)
class _RowCameras:
    """Several level cameras, one per row (each row's camera parameters), for the kernel."""

    fx: FloatArray
    fy: FloatArray
    cx: FloatArray
    cy: FloatArray
    pitch_deg: FloatArray
    roll_deg: FloatArray
    height_m: FloatArray
    heading_deg: FloatArray
    east_m: FloatArray
    north_m: FloatArray
    # cos and sin of pitch, roll and heading, each camera's as math gives them (None:
    # numpy's of the angles, per row)
    trig: tuple[FloatArray, ...] | None = None

    def rows(self, z: slice) -> _RowCameras:
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        trig = values.pop("trig")
        return _RowCameras(
            **{k: v[z] for k, v in values.items()},
            trig=None if trig is None else tuple(x[z] for x in trig),
        )

    @classmethod
    def of(cls, cams: list[PinholeCamera], n: int, *, exact: bool = True) -> _RowCameras:
        """``n`` rows of each of ``cams`` (level cameras) in turn; ``exact``: with the
        trigonometry each would have on its own (math's), so that the kernel's answers are
        bitwise those of the cameras one by one (else numpy's, per row)."""
        value = lambda f: np.repeat(np.array([f(c) for c in cams], dtype=float), n)  # noqa: E731
        trig_rows = None
        if exact:
            trig = [
                _cos_sin(float(a)) for c in cams for a in (c.pitch_deg, c.roll_deg, c.heading_deg)
            ]
            trig_rows = tuple(
                np.repeat(np.array([t[j] for t in trig[i::3]], dtype=float), n)
                for i in range(3)
                for j in range(2)
            )
        return cls(
            value(lambda c: c.fx),
            value(lambda c: c.fy),
            value(lambda c: c.principal_point[0]),
            value(lambda c: c.principal_point[1]),
            value(lambda c: c.pitch_deg),
            value(lambda c: c.roll_deg),
            value(lambda c: c.height_m),
            value(lambda c: c.heading_deg),
            value(lambda c: c.east_m),
            value(lambda c: c.north_m),
            trig=trig_rows,
        )


def footprint_centres_many(
    cams: list[PinholeCamera],
    boxes_px: ArrayLike,
    length_m: ArrayLike,
    width_m: ArrayLike,
    height_m: ArrayLike,
    *,
    ideal_px: ArrayLike,
) -> FloatArray | None:
    """``footprint_centres`` of the same boxes through each of several cameras, every
    vehicle heading along its camera's view (a coarse search's question), in one pass:
    (cameras, n, 2). For cameras over a level road without a lens's refinement passes and
    of one image size (else None: the caller asks camera by camera). Equal to the camera
    by camera answer up to the last bits of the trigonometry (numpy's, not math's)."""
    if not cams or any(
        c.tilted
        or (c.dist and _lens_bow_px(c) > 0.05)
        or (c.width, c.height) != (cams[0].width, cams[0].height)
        for c in cams
    ):
        return None
    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    ideal = np.asarray(ideal_px, dtype=float).reshape(-1, 4)
    n, k = len(b), len(cams)
    m = BORDER_MARGIN_PX
    w, h = cams[0].width, cams[0].height
    left, right = b[:, 0] <= m, b[:, 2] >= w - m
    cut = (b[:, 3] >= h - m) & (b[:, 1] > m)
    sizes = [
        np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (length_m, width_m, height_m)
    ]
    spread = [s * x for s, x in zip(DEFAULT_SIZE_SD, sizes, strict=True)]
    rc = _RowCameras.of(cams, n, exact=False)
    tile = lambda x: np.tile(x, k) if x.ndim == 1 else np.tile(x, (k, 1))  # noqa: E731
    ib, lt, rt, ct = tile(ideal), tile(left), tile(right), tile(cut)
    per_row = [rc.heading_deg, *(tile(np.ascontiguousarray(x)) for x in (*sizes, *spread))]
    out = np.empty((n * k, 2))
    for a in range(0, n * k, CHUNK_ROWS):
        z = slice(a, a + CHUNK_ROWS)
        out[z] = _footprint_chunk(rc.rows(z), ib[z], lt[z], rt[z], ct[z], *(x[z] for x in per_row))
    return out.reshape(k, n, 2)


def footprint_centres_cameras(
    cams: list[PinholeCamera],
    boxes_px: ArrayLike,
    heading_deg: ArrayLike,
    length_m: ArrayLike,
    width_m: ArrayLike,
    height_m: ArrayLike,
    *,
    ideal_px: list[FloatArray | None] | None = None,
    lens_passes: int = 2,
) -> FloatArray:
    """``footprint_centres`` of the same boxes (the same headings and sizes) through each
    of several cameras (any road plane, lens and image size): (cameras, n, 2), bitwise
    the answers camera by camera, in one pass of the kernel per lens pass (a caller that
    moves one camera parameter after another, a finite-difference Jacobian, pays the
    kernel's fixed cost once, not once per camera). ``ideal_px``: per camera, its boxes
    without the lens when the caller has them (None: taken out here)."""
    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    n, k = len(b), len(cams)
    if k == 0:
        return np.zeros((0, n, 2))
    sizes = [np.asarray(x, dtype=float) for x in (length_m, width_m, height_m)]
    spread = [s * x for s, x in zip(DEFAULT_SIZE_SD, sizes, strict=True)]
    per_row = [
        np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (heading_deg, *sizes, *spread)
    ]
    m = BORDER_MARGIN_PX
    levels, rots, ideals, flags, headings = [], [], [], [], []
    for i, cam in enumerate(cams):
        given = None if ideal_px is None else ideal_px[i]
        ideals.append(
            ideal_boxes(cam, b) if given is None else np.asarray(given, dtype=float).reshape(-1, 4)
        )
        flags.append(
            (b[:, 0] <= m, b[:, 2] >= cam.width - m, (b[:, 3] >= cam.height - m) & (b[:, 1] > m))
        )
        level, q = cam.road_frame()
        levels.append(level)
        rots.append(q if cam.tilted else None)
        headings.append(headings_in_frame(per_row[0], q) if cam.tilted else per_row[0])
    left, right, cut = (np.concatenate([f[j] for f in flags]) for j in range(3))
    rows = [np.concatenate(headings), *(np.tile(x, k) for x in per_row[1:])]
    rc = _RowCameras.of(levels, n)

    def solve(boxes: list[FloatArray], which: list[int]) -> list[FloatArray]:
        """The kernel on the rows of cameras ``which``, back in ENU per camera."""
        at = np.concatenate([np.arange(i * n, (i + 1) * n) for i in which])
        sub = rc if len(which) == k else _RowCameras.of([levels[i] for i in which], n)
        ib = np.concatenate(boxes)
        out = np.empty((len(at), 2))
        for a in range(0, len(at), CHUNK_ROWS):
            z = slice(a, a + CHUNK_ROWS)
            r = at[z]
            out[z] = _footprint_chunk(
                sub.rows(z), ib[z], left[r], right[r], cut[r], *(x[r] for x in rows)
            )
        parts = np.split(out, len(which))
        return [
            p if rots[i] is None else (np.column_stack([p, np.zeros(n)]) @ rots[i])[:, :2]
            for p, i in zip(parts, which, strict=True)
        ]

    out = solve(ideals, list(range(k)))
    lensed = [i for i, c in enumerate(cams) if c.dist and _lens_bow_px(c) > 0.05]
    if lensed and lens_passes > 0:
        size = np.stack(per_row[1:4], axis=1)
        heading = np.asarray(np.broadcast_to(heading_deg, (n,)), dtype=float)
    for _ in range(lens_passes if lensed else 0):
        # as footprint_centres: each edge moved by what the lens does to the box of the
        # vehicle where it now stands, and solved again
        better = []
        for i in lensed:
            ideal_of, lens_of = project_boxes_both(cams[i], out[i], heading, size)
            shift = ideal_of - lens_of
            better.append(b + np.where(np.isfinite(shift), shift, ideals[i] - b))
        for i, p in zip(lensed, solve(better, lensed), strict=True):
            out[i] = p
    return np.stack(out)


def _edge_terms(
    u: FloatArray,
    f: float,
    cp: float,
    sp: float,
    cr: float,
    sr: float,
    height: FloatArray,
    cmd: FloatArray,
    cpd: FloatArray,
    apb: FloatArray,
    amb: FloatArray,
    side: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(g, h, k) with S_c = F_c g + H h + k: the sideways offset of footprint centres at
    forward distance F_c from one vertical box edge at column offset ``u`` (from the
    principal point), the right edge (``side`` +1, the vehicle's rightmost projected
    corner) or the left one (-1, the leftmost).

    In the camera without roll (x right, y down, z forward) corner j of the vehicle
    (lateral a_j, forward b_j, up z_j from the centre) sits at x = S + a_j,
    y = (H - z_j) cos p - (F + b_j) sin p, z = (F + b_j) cos p + (H - z_j) sin p, and the
    rolled image column is u_j = f (cos r x - sin r y) / z. Every u_j grows with S, so
    the rightmost corner meets ``u`` at S = min_j S_j, the leftmost at the max, where
    S_j = F g + (H - z_j) h + g b_j - a_j with g = (u cos p / f - sin r sin p) / cos r and
    h = (u sin p / f + sin r cos p) / cos r. Over the four ground corners g b_j - a_j takes
    the values +-X and +-Y, X = g (C - D) - (A + B), Y = g (C + D) - (A - B)
    (A = L/2 sin, B = W/2 cos, C = L/2 cos, D = W/2 sin of the heading relative to the
    camera's); the roof adds -Hv h. Closed form and exact, roll included.
    """
    uf = u / f
    g = uf * (cp / cr)
    g -= sr * sp / cr
    h = uf * (sp / cr)
    h += sr * cp / cr
    x = g * cmd
    x -= apb
    np.abs(x, out=x)
    y = g * cpd
    y -= amb
    np.abs(y, out=y)
    np.maximum(x, y, out=x)  # the extreme ground corner's reach
    z = h * -height  # the roof corners' change of S_j
    if side > 0:
        np.minimum(z, 0.0, out=z)
        z -= x
    else:
        np.maximum(z, 0.0, out=z)
        z += x
    return g, h, z


def _row_depth(
    w: FloatArray,
    above: float | FloatArray,
    hc: float,
    f: float,
    cp: float,
    sp: float,
    cr: float,
    sr: float,
    g: FloatArray,
    h: FloatArray,
    k: FloatArray,
    corners: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    *,
    lowest: bool,
) -> FloatArray:
    """Forward distance F_c of footprint centres from a horizontal box edge at row offset
    ``w``: the bottom (``lowest``: the lowest ground corner, ``above`` = H) or the top
    (the highest roof corner, ``above`` = H - Hv), with S_c = F_c g + H h + k (H = ``hc``,
    the camera's height).

    Corner j's rolled row is v_j = f (sin r x + cos r y) / z (see ``_edge_terms``), and
    v_j = w where (F + b_j) Q = f sin r (S + a_j) + P, with Q = w cos p + f cos r sin p
    and P = above (f cos r cos p - w sin p). With S = F g + H h + k this gives
    F_j = (f sin r (H h + k) + P + e_j) / D, D = Q - f sin r g, e_j = f sin r a_j - Q b_j.
    Every v_j falls as F grows, so the lowest corner meets the bottom row at
    F = max_j F_j and the highest the top row at the min; over the four corners e_j is
    +-(f sin r (A + B) - Q (C - D)) and +-(f sin r (A - B) - Q (C + D)). Closed form;
    NaN where D <= 0 (the row is at or above the horizon at that column, roll included).
    """
    cmd, cpd, apb, amb = corners
    fs = f * sr
    q = w * cp
    q += f * cr * sp
    x = q * cmd
    np.subtract(fs * apb, x, out=x)
    np.abs(x, out=x)
    y = q * cpd
    np.subtract(fs * amb, y, out=y)
    np.abs(y, out=y)
    np.maximum(x, y, out=x)  # the extreme corner's e_j
    if not lowest:
        x *= -1.0
    num = h * hc
    num += k
    num *= fs
    pp = w * -sp
    pp += f * cr * cp
    pp *= above
    num += pp
    num += x
    den = q
    den -= fs * g
    return np.divide(num, den, out=np.full(len(num), np.nan), where=den > 1e-9)


def _mix_depths(
    f_top: FloatArray,
    f_w: FloatArray,
    w_ok: NDArray[np.bool_],
    span_px: FloatArray,
    cp: float,
    sp: float,
    hc: float,
    hv: FloatArray,
    half_d: FloatArray,
    sd_length_across: FloatArray,
    sd_width_across: FloatArray,
    sd_height: FloatArray,
    half_across: FloatArray,
) -> FloatArray:
    """Inverse-variance mean of the depth of a bottom-cut box from its top row (error about
    sd(Hv) F / (H - Hv)) and from its width (relative error that of the vehicle's extent
    across the view, L |sin| + W |cos|, from the size prior, the heading and the box
    width); NaN where neither can be had."""
    with np.errstate(divide="ignore", invalid="ignore"):
        var_top = (sd_height * f_top / (hc - hv)) ** 2
        rel_w = (sd_length_across**2 + sd_width_across**2) / (2.0 * half_across) ** 2
        rel_w += 2.0 * (PIXEL_SIGMA_PX / span_px) ** 2
        # a heading error d turns the extent by up to (L |cos| + W |sin|) d = 2 half_d d
        rel_w += (half_d * math.radians(HEADING_SIGMA_DEG) / half_across) ** 2
        var_w = rel_w * (f_w + hc * sp / cp) ** 2
    top_ok = np.isfinite(f_top) & (f_top > 0) & (hc > hv + 0.3)
    w_ok = w_ok & np.isfinite(f_w) & (f_w > 0)
    wt_top = np.where(top_ok, 1.0 / np.maximum(var_top, 1e-6), 0.0)
    wt_w = np.where(w_ok, 1.0 / np.maximum(var_w, 1e-6), 0.0)
    total = wt_top + wt_w
    with np.errstate(divide="ignore", invalid="ignore"):
        mixed = (wt_top * np.where(top_ok, f_top, 0.0) + wt_w * np.where(w_ok, f_w, 0.0)) / total
    return np.where(total > 0, mixed, np.nan)  # the caller keeps the bottom's estimate


def bottom_centres(cam: PinholeCamera, boxes_px: ArrayLike) -> FloatArray:
    """Ground points (n, 2) under the bottom centre of boxes (the paper's input point)."""
    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    uv = np.stack([0.5 * (b[:, 0] + b[:, 2]), b[:, 3]], axis=-1)
    return cam.ground_from_pixel(uv)[:, :2]
