"""Pixel boxes -> footprint centres on the road, and the ``localize`` step.

Footprint-aware (roadsync): a 2D box is the bounding rectangle of the vehicle's 3D box, so
each of its edges is the projection of one corner: the bottom row the lowest ground
corner, the side columns the outermost corners, not the vehicle's centre. Given the
camera, the vehicle's heading of travel (from its track) and its size (class prior), each
edge is linear in the centre's forward distance F and sideways offset S once the corner is
known, and which corner it is follows from the heading alone:

    S = F g + H h + k            (from the side edges; g, h from the column, k the corner)
    F = max_j F_j(S)             (from the bottom row; F_j linear in S)

so F and S come in closed form, exact for a pinhole camera over a flat road, roll
included (see ``_edge_terms`` and ``_row_depth``). A box cut by the image's left or right
edge is placed from its other side; one cut at the bottom from its top row and its width,
and, in a track, from the track's whole boxes a moment before or after
(``bridge_weak_rows``). Vectorised and chunked: millions of boxes a second. The paper's model
(``model: paper-lphi``) uses L_phi on the box bottom centre instead.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from roadsync.geometry.camera import PinholeCamera, headings_in_frame, ideal_boxes
from roadsync.geometry.geodesy import TangentPlane
from roadsync.geometry.paper import PaperParams, paper_distance_bearing, paper_geodetic
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.sync.lsq_fit import NO_BIAS, project_boxes
from roadsync.sync.prepare import segments

__all__ = [
    "SIZE_PRIORS",
    "SIZE_PRIOR_SD",
    "bridge_weak_rows",
    "footprint_centres",
    "localize_tracks",
    "size_prior",
    "track_footprints",
    "track_headings",
    "with_ideal_boxes",
]

FloatArray = NDArray[np.float64]

# length, width, height in metres of typical vehicles per class
SIZE_PRIORS: dict[str, tuple[float, float, float]] = {
    "car": (4.6, 1.85, 1.55),
    "bus": (12.0, 2.55, 3.2),
    "truck": (9.0, 2.5, 3.3),
    "motorcycle": (2.1, 0.8, 1.4),
    "bicycle": (1.8, 0.6, 1.5),
    "van": (5.5, 2.05, 2.2),
    "trailer": (10.0, 2.55, 3.6),  # a semi-trailer labelled apart from its tractor
}


# a box edge this close to the image border is taken as cut by it (a detector's edges are
# noisy by 1-1.5 px, so a clipped edge can land a few pixels inside)
BORDER_MARGIN_PX = 4.0
# the noise of a box edge, for weighting the depth of boxes cut at the bottom
PIXEL_SIGMA_PX = 1.5
# and the error of a heading of travel taken from a track (degrees)
HEADING_SIGMA_DEG = 3.0

# how much vehicles of a class differ in length, width and height (standard deviations,
# metres): widths are held to a narrow band (lanes, legal limits), heights and the lengths
# of trucks and buses are not
SIZE_PRIOR_SD: dict[str, tuple[float, float, float]] = {
    "car": (0.4, 0.1, 0.15),
    "bus": (1.5, 0.05, 0.15),
    "truck": (2.0, 0.08, 0.4),
    "motorcycle": (0.2, 0.1, 0.1),
    "bicycle": (0.15, 0.1, 0.1),
    "van": (0.5, 0.1, 0.2),
    "trailer": (3.0, 0.1, 0.4),
}
DEFAULT_SIZE_SD = (0.1, 0.05, 0.1)  # relative, where nothing better is known

PRIOR_COLUMNS = ("prior_length_m", "prior_width_m", "prior_height_m")
IDEAL_COLUMNS = ("ideal_x1", "ideal_y1", "ideal_x2", "ideal_y2")


def with_ideal_boxes(cam: PinholeCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    """The tracks with their boxes in ideal pixels (the camera's lens distortion taken
    out) as columns, for callers that localise the same rows many times; a no-op for a
    camera without distortion."""
    if not cam.dist:
        return tracks
    ideal = ideal_boxes(cam, tracks[["x1", "y1", "x2", "y2"]].to_numpy(float))
    return tracks.assign(**{c: ideal[:, k] for k, c in enumerate(IDEAL_COLUMNS)})


PRIOR_SD_COLUMNS = ("prior_length_sd_m", "prior_width_sd_m", "prior_height_sd_m")


def with_size_prior(tracks: pd.DataFrame) -> pd.DataFrame:
    """The tracks with the class size prior and its spread as columns (computed once,
    reused)."""
    if all(c in tracks.columns for c in (*PRIOR_COLUMNS, *PRIOR_SD_COLUMNS)):
        return tracks
    classes = tracks["class"].to_numpy() if "class" in tracks.columns else None
    size = size_prior(classes, len(tracks))
    spread = size_prior(classes, len(tracks), SIZE_PRIOR_SD)
    return tracks.assign(
        **dict(zip(PRIOR_COLUMNS, size, strict=True)),
        **dict(zip(PRIOR_SD_COLUMNS, spread, strict=True)),
    )


def size_prior(
    classes: ArrayLike | None, n: int, table: dict[str, tuple[float, float, float]] | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Length, width, height arrays from class names (unknown classes: car), from
    ``table`` (default ``SIZE_PRIORS``; ``SIZE_PRIOR_SD`` gives their spreads)."""
    table = SIZE_PRIORS if table is None else table
    car = table["car"]
    if classes is None:
        return np.full(n, car[0]), np.full(n, car[1]), np.full(n, car[2])
    names, inv = np.unique(np.asarray(classes, dtype=object).astype(str), return_inverse=True)
    per_name = np.array([table.get(str(name).lower(), car) for name in names], dtype=float)
    rows = per_name.reshape(-1, 3)[inv.reshape(-1)]
    return rows[:, 0].copy(), rows[:, 1].copy(), rows[:, 2].copy()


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
        shift = project_boxes(cam, out, heading, size) - project_boxes(
            cam, out, heading, size, lens=True
        )
        better = b + np.where(np.isfinite(shift), shift, ideal - b)
        out = _solve_level(level, rot, better, left, right, cut, per_row)
    return out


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
    m = BORDER_MARGIN_PX
    bl, bt, br, bb = (float(x) for x in bias)
    free = np.stack(
        [ref[:, 0] > m, ref[:, 1] > m, ref[:, 2] < width - m, ref[:, 3] < height - m], axis=1
    )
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
    w, h = cam.width, cam.height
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
    cam: PinholeCamera,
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
    right or bottom edge is the image border's."""
    fx, fy = cam.fx, cam.fy
    p, r = math.radians(cam.pitch_deg), math.radians(cam.roll_deg)
    cp, sp, cr, sr = math.cos(p), math.sin(p), math.cos(r), math.sin(r)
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
        f_top = _row_depth(
            y1[cut] - cam.cy,
            hc - hv,
            hc,
            fy,
            cp,
            sp,
            cr,
            sr,
            g[cut],
            h[cut],
            k[cut],
            (corners[0][cut], corners[1][cut], corners[2][cut], corners[3][cut]),
            lowest=False,
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            f_w = (k2[cut] - k1[cut] + hc * (h2[cut] - h1[cut])) / (g1[cut] - g2[cut])
        half_d = np.abs(c_[cut]) + np.abs(d_[cut])
        f_cut = _mix_depths(
            f_top,
            f_w,
            ~(left | right)[cut] & (x2[cut] - x1[cut] > 1.0),
            (x2[cut] - x1[cut]),
            cp,
            sp,
            hc,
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
    hd = math.radians(cam.heading_deg)
    ch, sh = math.cos(hd), math.sin(hd)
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


def _straight_headings(codes: NDArray, points_en: FloatArray, min_move_m: float) -> FloatArray:
    """Per track: the principal axis (degrees) of tracks that run straight, else NaN."""
    ok = np.isfinite(points_en).all(axis=1)
    k = codes[ok]
    e, n = points_en[ok, 0], points_en[ok, 1]
    m = int(codes.max()) + 1 if len(codes) else 0
    cnt = np.bincount(k, minlength=m).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        me = np.bincount(k, e, m) / cnt
        mn = np.bincount(k, n, m) / cnt
        de, dn = e - me[k], n - mn[k]
        sxx = np.bincount(k, de * de, m) / cnt
        syy = np.bincount(k, dn * dn, m) / cnt
        sxy = np.bincount(k, de * dn, m) / cnt
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # from east towards north
    # eigenvalues of the 2x2 covariance: a straight track has a tiny minor axis
    half_tr, det = 0.5 * (sxx + syy), sxx * syy - sxy * sxy
    root = np.sqrt(np.clip(half_tr**2 - det, 0, None))
    major, minor = half_tr + root, np.clip(half_tr - root, 0, None)
    straight = (cnt >= 2) & (4.0 * np.sqrt(major) >= min_move_m) & (minor <= 0.01 * major)
    return np.where(straight, np.degrees(np.pi / 2.0 - theta), np.nan)


def _flow_headings(
    points: FloatArray, heading_deg: FloatArray, query: FloatArray, cell_m: float
) -> FloatArray:
    """Mean axis (degrees, sign-free) of the ``heading_deg`` rows at ``points`` in the 3 x 3
    grid cells of ``cell_m`` around each ``query`` point; NaN where there are none. The
    grid is anchored on the points themselves, so a shift of the frame (the camera's pole
    offset, another origin) changes nothing."""
    ok = np.isfinite(points).all(axis=1) & np.isfinite(heading_deg)
    out = np.full(len(query), np.nan)
    if not ok.any():
        return out
    anchor = points[ok].min(axis=0)
    points = points - anchor
    query = query - anchor
    cells = np.floor(points[ok] / cell_m).astype(np.int64)
    key = cells[:, 0] * 1_000_003 + cells[:, 1]
    uniq, inv = np.unique(key, return_inverse=True)
    two = np.radians(2.0 * heading_deg[ok])
    c_sum = np.bincount(inv, np.cos(two), len(uniq))
    s_sum = np.bincount(inv, np.sin(two), len(uniq))
    q_ok: NDArray[np.bool_] = np.asarray(np.isfinite(query).all(axis=1))
    qc = np.floor(np.where(q_ok[:, None], query, 0.0) / cell_m).astype(np.int64)
    c_tot, s_tot = np.zeros(len(query)), np.zeros(len(query))
    for de in (-1, 0, 1):
        for dn in (-1, 0, 1):
            k = (qc[:, 0] + de) * 1_000_003 + (qc[:, 1] + dn)
            i = np.clip(np.searchsorted(uniq, k), 0, len(uniq) - 1)
            hit = uniq[i] == k
            c_tot[hit] += c_sum[i[hit]]
            s_tot[hit] += s_sum[i[hit]]
    some = q_ok & (np.hypot(c_tot, s_tot) > 1e-9)
    out[some] = 0.5 * np.degrees(np.arctan2(s_tot[some], c_tot[some]))
    return out


def _by_track(
    track_ids: ArrayLike, times: ArrayLike
) -> tuple[NDArray, NDArray, FloatArray, NDArray, NDArray]:
    """Rows sorted by (track, time): the order, the sorted track codes and times, and the
    first and last sorted index of each row's track."""
    t = np.asarray(times, dtype=float)
    codes = pd.factorize(np.asarray(track_ids))[0]  # hashing: strings sort slowly
    order = np.lexsort((t, codes))
    sc = codes[order]
    starts, stops = segments(sc)
    seg = np.repeat(np.arange(len(starts)), stops - starts)
    return order, sc, t[order], starts[seg], stops[seg] - 1


def _window(codes: NDArray, t: FloatArray, half_s: float) -> tuple[NDArray, NDArray]:
    """First and last index of the rows of each row's own track within ``half_s`` of it
    (rows sorted by (track, time); tracks are kept apart by a large key offset)."""
    key = codes * 1e7 + (t - (t.min() if len(t) else 0.0))
    ahead = np.searchsorted(key, key + half_s, side="right") - 1
    behind = np.searchsorted(key, key - half_s, side="left")
    return behind, ahead


def _nearest_valid(
    valid: NDArray[np.bool_], lo: NDArray, hi: NDArray
) -> tuple[NDArray, NDArray[np.bool_], NDArray, NDArray[np.bool_]]:
    """Per row, the nearest valid row at or before it and at or after it within its
    segment [lo, hi]: (previous index, has one, next index, has one); indices are 0
    where there is none."""
    n = len(valid)
    idx = np.arange(n)
    prev = np.maximum.accumulate(np.where(valid, idx, -1))
    nxt = np.minimum.accumulate(np.where(valid, idx, n)[::-1])[::-1]
    has_prev = (prev >= lo) & (prev >= 0)
    has_next = (nxt <= hi) & (nxt < n)
    return np.where(has_prev, prev, 0), has_prev, np.where(has_next, nxt, 0), has_next


def _fill_within(values: FloatArray, lo: NDArray, hi: NDArray) -> FloatArray:
    """Forward- then backward-fill NaNs inside each segment [lo, hi] (vectorised)."""
    prev, has_prev, nxt, has_next = _nearest_valid(np.isfinite(values), lo, hi)
    out = np.full(len(values), np.nan)
    out[has_prev] = values[prev[has_prev]]
    use_next = ~has_prev & has_next
    out[use_next] = values[nxt[use_next]]
    return out


def track_headings(
    track_ids: ArrayLike,
    times: ArrayLike,
    points_en: FloatArray,
    default_deg: float,
    *,
    half_window_s: float = 1.5,
    min_move_m: float = 5.0,
    flow_cell_m: float = 4.0,
) -> FloatArray:
    """Direction of travel per row from the track's local motion on the road (vectorised).

    The displacement between the rows ``half_window_s`` before and after (clamped to the
    track); where the vehicle moved less than ``min_move_m`` in that window, the principal
    axis of the track if it runs straight, else the heading of the nearest row in time
    where it moved; for a track that never moves, the mean axis of travel of the moving
    rows within about ``flow_cell_m`` (the lane it stands in), and where nothing moved
    nearby ``default_deg`` (the camera heading: vehicles seen by a roadside camera mostly
    travel along its view). The sign is irrelevant to the footprint model, so no attempt
    is made to orient it.
    """
    order, sc, st, lo_i, hi_i = _by_track(track_ids, times)
    sp = points_en[order]
    behind, ahead = _window(sc, st, half_window_s)
    d = sp[ahead] - sp[behind]
    local = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
    moved = (np.hypot(d[:, 0], d[:, 1]) >= min_move_m) & np.isfinite(local)
    # a standing vehicle keeps the heading it had when it last moved (or will have when
    # it moves off): queued vehicles stand along their lane, whatever they do later
    filled = _fill_within(np.where(moved, local, np.nan), lo_i, hi_i)
    straight = _straight_headings(sc, sp, min_move_m)[sc]
    standing = np.where(np.isfinite(straight), straight, filled)
    best = np.where(moved, local, standing)
    # a track that never moves (a parked or queued vehicle seen only while it stands)
    # stands in a lane: take the way the other vehicles drive there
    alone = ~np.isfinite(best)
    if alone.any() and moved.any():
        best[alone] = _flow_headings(sp[moved], local[moved], sp[alone], flow_cell_m)
    out = np.empty(len(sc))
    out[order] = np.where(np.isfinite(best), best, float(default_deg))
    return out


def track_footprints(
    cam: PinholeCamera,
    tracks: pd.DataFrame,
    passes: int = 1,
    *,
    track_sizes: bool = False,
    box_bias: tuple[float, ...] = NO_BIAS,
    lens_passes: int = 2,
) -> FloatArray:
    """Footprint centres (n, 2) of tracked boxes: the heading of travel from the track
    itself (first from the box bottoms, then from the centres), and the vehicle's size
    from its class prior or, with ``track_sizes``, estimated per track from all its
    whole boxes (``vehicle_size.estimate_track_sizes``, from a generic vehicle's prior)
    for the tracks without a known class (measured on generated scenes: with a known
    class its prior places vehicles better than an estimate from boxes whose heading of
    travel is a few degrees off; without one, the estimate halves the error)."""
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    ids, times = tracks["track_id"].to_numpy(), tracks["timestamp"].to_numpy(float)
    with_prior = with_size_prior(tracks)
    length, width, height = (with_prior[c].to_numpy(float) for c in PRIOR_COLUMNS)
    spread = tuple(with_prior[c].to_numpy(float) for c in PRIOR_SD_COLUMNS)
    if not cam.dist:
        ideal = boxes
    elif all(c in tracks.columns for c in IDEAL_COLUMNS):
        ideal = tracks[list(IDEAL_COLUMNS)].to_numpy(float)
    else:
        ideal = ideal_boxes(cam, boxes)
    points = bottom_centres(
        cam.without_distortion(),
        remove_box_bias(ideal, box_bias, cam.width, cam.height) if any(box_bias) else ideal,
    )
    for _ in range(max(1, passes)):
        heading = track_headings(ids, times, points, cam.heading_deg)
        points = footprint_centres(
            cam,
            boxes,
            heading,
            length,
            width,
            height,
            size_sd_m=spread,
            ideal_px=ideal,
            box_bias=box_bias,
            lens_passes=lens_passes,
        )
    unknown = _unknown_class(tracks) if track_sizes else np.zeros(len(tracks), bool)
    if unknown.any():
        heading = track_headings(ids, times, points, cam.heading_deg)
        plain = remove_box_bias(boxes, box_bias, cam.width, cam.height)
        codes, size, sd = _track_sizes(cam, tracks, plain, heading)
        length, width, height = (
            np.where(unknown, size[codes, k], x) for k, x in enumerate((length, width, height))
        )
        spread = tuple(np.where(unknown, sd[codes, k], x) for k, x in enumerate(spread))
        points = footprint_centres(
            cam,
            boxes,
            heading,
            length,
            width,
            height,
            size_sd_m=spread,
            ideal_px=ideal,
            box_bias=box_bias,
            lens_passes=lens_passes,
        )
        heading = track_headings(ids, times, points, cam.heading_deg)
        points = footprint_centres(
            cam,
            boxes,
            heading,
            length,
            width,
            height,
            size_sd_m=spread,
            ideal_px=ideal,
            box_bias=box_bias,
            lens_passes=lens_passes,
        )
    # a box cut by the image bottom (or wider than the image) is placed through the
    # vehicle's height or size prior, metres off for a truck under a low pole: where the
    # same track has whole boxes a moment before or after, its motion places it better
    # (twice the margin at the bottom: a noisy clipped edge that lands just inside must
    # not anchor its neighbours)
    m = BORDER_MARGIN_PX
    weak = (boxes[:, 3] >= cam.height - 2.0 * m) | (
        (boxes[:, 0] <= m) & (boxes[:, 2] >= cam.width - m)
    )
    if weak.any():
        points = bridge_weak_rows(ids, times, points, ~weak)
    return points


def _unknown_class(tracks: pd.DataFrame) -> NDArray[np.bool_]:
    """Rows whose class is not one of SIZE_PRIORS' (or that have no class at all)."""
    if "class" not in tracks.columns:
        return np.ones(len(tracks), bool)
    names = tracks["class"].astype(str).str.lower()
    return ~names.isin(list(SIZE_PRIORS)).to_numpy()


def _track_sizes(
    cam: PinholeCamera, tracks: pd.DataFrame, boxes: FloatArray, heading: FloatArray
) -> tuple[NDArray, FloatArray, FloatArray]:
    """Track codes per row, and each track's estimated size and its spread."""
    from roadsync.sync.vehicle_size import GENERIC_SIZE, GENERIC_SIZE_SD, estimate_track_sizes

    codes, _ = pd.factorize(tracks["track_id"].to_numpy())
    n = int(codes.max()) + 1
    prior = np.tile(np.array(GENERIC_SIZE), (n, 1))
    prior_sd = np.tile(np.array(GENERIC_SIZE_SD), (n, 1))
    if "class" in tracks.columns:
        first = np.full(n, -1)
        first[codes[::-1]] = np.arange(len(codes))[::-1]
        names = tracks["class"].to_numpy()[first].astype(str)
        for k, name in enumerate(names):
            cls = name.lower()
            if cls in SIZE_PRIORS:  # the class prior with its spread
                prior[k] = SIZE_PRIORS[cls]
                prior_sd[k] = np.array(SIZE_PRIOR_SD[cls])
    size, sd = estimate_track_sizes(cam, boxes, codes, heading, prior, prior_sd)
    return codes, size, sd


def bridge_weak_rows(
    track_ids: ArrayLike,
    times: ArrayLike,
    points_en: FloatArray,
    reliable: NDArray[np.bool_],
    *,
    max_interp_s: float = 2.0,
    max_extrap_s: float = 1.0,
    velocity_window_s: float = 0.5,
) -> FloatArray:
    """Positions (n, 2) with the rows that are not ``reliable`` replaced from the reliable
    rows of their own track (vectorised over all tracks).

    Between reliable rows at most ``max_interp_s`` away on both sides: interpolated
    linearly in time. On one side only, within ``max_extrap_s``: extrapolated with the
    velocity of the reliable rows there (over ``velocity_window_s`` either side). Other
    rows keep their own position.
    """
    out = np.array(points_en, dtype=float, copy=True)
    good = np.asarray(reliable, dtype=bool) & np.isfinite(out).all(axis=1)
    if good.all() or not good.any():
        return out
    order, sc, st, lo, hi = _by_track(track_ids, times)
    sp, sg = out[order], good[order]
    p_i, has_prev, n_i, has_next = _nearest_valid(sg, lo, hi)
    has_prev &= st - st[p_i] <= max_interp_s
    has_next &= st[n_i] - st <= max_interp_s
    # velocity of each reliable row from the reliable rows of its track around it
    g_idx = np.flatnonzero(sg)
    gt, gp = st[g_idx], sp[g_idx]
    behind, ahead = _window(sc[g_idx], gt, velocity_window_s)
    dt = gt[ahead] - gt[behind]
    vel = np.full((len(sc), 2), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        vel[g_idx] = np.where((dt > 0.2)[:, None], (gp[ahead] - gp[behind]) / dt[:, None], np.nan)
    fix = ~sg
    both = fix & has_prev & has_next
    w = np.where(both, (st - st[p_i]) / np.maximum(st[n_i] - st[p_i], 1e-9), 0.0)[:, None]
    inter = sp[p_i] + w * (sp[n_i] - sp[p_i])
    back = sp[p_i] + vel[p_i] * (st - st[p_i])[:, None]
    fwd = sp[n_i] + vel[n_i] * (st - st[n_i])[:, None]
    only_prev = fix & has_prev & ~has_next & (st - st[p_i] <= max_extrap_s)
    only_next = fix & has_next & ~has_prev & (st[n_i] - st <= max_extrap_s)
    new = sp.copy()
    new[both] = inter[both]
    new[only_prev] = back[only_prev]
    new[only_next] = fwd[only_next]
    new = np.where(np.isfinite(new), new, sp)
    out[order] = new
    return out


def localize_tracks(camera: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    """lat/lon of each row's footprint centre, rows in the input's order.

    ``timestamp`` is returned on the site clock (camera time minus time_offset_s). Rows
    that cannot be localised get NaN lat/lon and say why in ``flag``: ``outside_image``
    (a box wholly outside the camera's image: never extrapolated), ``empty_box`` (zero or
    negative size, or not finite), ``above_horizon`` (the box's ground point is not on
    the road); ``flag`` is empty for the others.
    """
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    finite = np.isfinite(boxes).all(axis=1)
    with np.errstate(invalid="ignore"):
        empty = ~finite | (boxes[:, 0] >= boxes[:, 2]) | (boxes[:, 1] >= boxes[:, 3])
        outside = ~empty & (
            (boxes[:, 2] <= 0)
            | (boxes[:, 3] <= 0)
            | (boxes[:, 0] >= camera.width)
            | (boxes[:, 1] >= camera.height)
        )
    ok = ~(empty | outside)
    cam = camera.pinhole()
    plane = TangentPlane(camera.lat, camera.lon)
    en = np.full((len(tracks), 2), np.nan)
    if camera.model == "paper-lphi":
        p = PaperParams(camera.vfov_deg, camera.pitch_deg, camera.height_m, camera.heading_deg)
        d, a = paper_distance_bearing(
            0.5 * (boxes[ok, 0] + boxes[ok, 2]), boxes[ok, 3], camera.width, camera.height, p
        )
        lat_ok, lon_ok = paper_geodetic(d, a, camera.lat, camera.lon)
        en[ok] = np.asarray(plane.enu(lat_ok, lon_ok))[..., :2].reshape(-1, 2)
    elif ok.any():
        en[ok] = track_footprints(cam, tracks[ok], box_bias=camera.box_bias)
    lat, lon = plane.geodetic(en[:, 0], en[:, 1])
    flag = np.where(empty, "empty_box", np.where(outside, "outside_image", ""))
    flag = np.where(ok & ~np.isfinite(en).all(axis=1), "above_horizon", flag)
    out = pd.DataFrame(
        {
            "timestamp": tracks["timestamp"].to_numpy(float) - camera.time_offset_s,
            "track_id": tracks["track_id"].to_numpy(),
            "lat": lat,
            "lon": lon,
            "east_m": en[:, 0],
            "north_m": en[:, 1],
            "flag": flag,
        }
    )
    return out
