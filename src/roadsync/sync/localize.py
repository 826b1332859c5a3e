"""Pixel boxes -> footprint centres on the road, and the ``localize`` step.

Footprint-aware (roadsync): the bottom row of a box belongs to the vehicle's nearest
ground corner, not its centre. For a camera with no roll, an image row is a line of
constant forward distance F on the road (F measured along the camera heading), so

    F_near = H (f cos p - w sin p) / (w cos p + f sin p),   w = v - cy
    F_c    = F_near + L/2 |cos(psi - h)| + W/2 |sin(psi - h)|
    S_c    = (u_mid - cx) (F_c cos p + (H - Hv/2) sin p) / f

with psi the vehicle's heading and L, W, Hv its size; roll is removed first by rotating
pixels about the principal point. Closed form, vectorised: millions of boxes a second.
The paper's model (``model: paper-lphi``) uses L_phi on the box bottom centre instead.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from roadsync.geometry.camera import PinholeCamera
from roadsync.geometry.geodesy import TangentPlane
from roadsync.geometry.paper import PaperParams, paper_distance_bearing, paper_geodetic
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.sync.prepare import segments

__all__ = [
    "SIZE_PRIORS",
    "SIZE_PRIOR_SD",
    "footprint_centres",
    "localize_tracks",
    "size_prior",
    "track_footprints",
    "track_headings",
]

FloatArray = NDArray[np.float64]

# length, width, height in metres of typical vehicles per class
SIZE_PRIORS: dict[str, tuple[float, float, float]] = {
    "car": (4.6, 1.85, 1.55),
    "bus": (12.0, 2.55, 3.2),
    "truck": (9.0, 2.5, 3.3),
    "motorcycle": (2.1, 0.8, 1.4),
    "bicycle": (1.8, 0.6, 1.5),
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
}
DEFAULT_SIZE_SD = (0.1, 0.05, 0.1)  # relative, where nothing better is known

PRIOR_COLUMNS = ("prior_length_m", "prior_width_m", "prior_height_m")


def with_size_prior(tracks: pd.DataFrame) -> pd.DataFrame:
    """The tracks with the class size prior as columns (computed once, reused)."""
    if all(c in tracks.columns for c in PRIOR_COLUMNS):
        return tracks
    classes = tracks["class"].to_numpy() if "class" in tracks.columns else None
    return tracks.assign(**dict(zip(PRIOR_COLUMNS, size_prior(classes, len(tracks)), strict=True)))


def _sizes(tracks: pd.DataFrame) -> tuple[FloatArray, FloatArray, FloatArray]:
    t = with_size_prior(tracks)
    return tuple(t[c].to_numpy(float) for c in PRIOR_COLUMNS)  # type: ignore[return-value]


def size_prior(
    classes: ArrayLike | None, n: int, table: dict[str, tuple[float, float, float]] | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Length, width, height arrays from class names (unknown classes: car), from
    ``table`` (default ``SIZE_PRIORS``; ``SIZE_PRIOR_SD`` gives their spreads)."""
    table = SIZE_PRIORS if table is None else table
    car = table["car"]
    if classes is None:
        return np.full(n, car[0]), np.full(n, car[1]), np.full(n, car[2])
    cls = pd.Series(np.asarray(classes, dtype=object)).astype(str).str.lower()
    out = []
    for k in range(3):
        column = {name: size[k] for name, size in table.items()}
        out.append(cls.map(column).fillna(car[k]).to_numpy(float))
    return out[0], out[1], out[2]


def _derolled(cam: PinholeCamera, u: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
    r = math.radians(cam.roll_deg)
    assert cam.cx is not None and cam.cy is not None
    du, dv = u - cam.cx, v - cam.cy
    c, s = math.cos(r), math.sin(r)
    return c * du + s * dv, -s * du + c * dv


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
) -> FloatArray:
    """Footprint centres (n, 2) in the camera's ENU frame of boxes (n, 4: x1 y1 x2 y2).

    ``size_sd_m``: how uncertain the length, width and height are (standard deviations),
    used only to weigh the two depths of a box cut by the image's bottom edge; by default
    ``DEFAULT_SIZE_SD`` times the size. NaN for boxes whose bottom lies at or above the
    horizon.
    """
    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    n = len(b)
    sizes = [np.asarray(x, dtype=float) for x in (length_m, width_m, height_m)]
    if size_sd_m is None:
        size_sd_m = tuple(k * x for k, x in zip(DEFAULT_SIZE_SD, sizes, strict=True))  # type: ignore[assignment]
    assert size_sd_m is not None
    per_row = [
        np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (heading_deg, *sizes, *size_sd_m)
    ]
    out = np.empty((n, 2))
    for a in range(0, n, CHUNK_ROWS):
        z = slice(a, a + CHUNK_ROWS)
        out[z] = _footprint_chunk(cam, b[z], *(x[z] for x in per_row))
    return out


def _footprint_chunk(
    cam: PinholeCamera,
    b: FloatArray,
    heading_deg: FloatArray,
    length_m: FloatArray,
    width_m: FloatArray,
    height_m: FloatArray,
    length_sd: FloatArray,
    width_sd: FloatArray,
    height_sd: FloatArray,
) -> FloatArray:
    f, p, r = cam.focal_px, math.radians(cam.pitch_deg), math.radians(cam.roll_deg)
    cp, sp, cr, sr = math.cos(p), math.sin(p), math.cos(r), math.sin(r)
    assert cam.cx is not None and cam.cy is not None
    n, hc = len(b), cam.height_m
    x1, y1, x2, y2 = (np.ascontiguousarray(b[:, k]) for k in range(4))
    # roll removed: pixel offsets rotated by -roll about the principal point, each edge
    # at the box's middle row or column
    rolled = sr != 0.0
    if rolled:
        du = x1 + x2
        du *= 0.5
        du -= cam.cx  # u of the box centre, from the principal point
        dv_mid = y1 + y2
        dv_mid *= 0.5
        dv_mid -= cam.cy
        dv_mid *= sr
    w = y2 - cam.cy
    if rolled:
        w *= cr
        w -= sr * du
    # forward distance of the nearest ground corner, from the bottom row
    den = w * cp
    den += f * sp
    num = w * (-sp)
    num += f * cp
    num *= hc
    f_c = np.divide(num, den, out=np.full(n, np.nan), where=den > 1e-9)
    rel = heading_deg - cam.heading_deg
    np.radians(rel, out=rel)
    cd, sd = np.cos(rel), np.sin(rel)
    half_l = 0.5 * length_m
    half_w = 0.5 * width_m
    c_ = half_l * cd  # C = L/2 cos, A = L/2 sin, B = W/2 cos, D = W/2 sin
    a_ = half_l * sd
    b_ = half_w * cd
    d_ = half_w * sd
    half_d = np.abs(c_)  # centre to nearest/farthest corner, forward
    half_d += np.abs(d_)
    f_c += half_d
    # sideways: each vertical box edge is the vehicle's extreme projected corner on that
    # side, S = (u / f) d + k with d the depth of the centre's ground point
    roof = height_m * (-sp)  # the roof corners' change of depth
    u1 = x1 - cam.cx
    u2 = x2 - cam.cx
    if rolled:
        u1 *= cr
        u1 += dv_mid
        u2 *= cr
        u2 += dv_mid
    corners = (c_ - d_, c_ + d_, a_ + b_, a_ - b_)
    k1 = _edge_offset(u1, f, cp, roof, *corners, -1.0)
    k2 = _edge_offset(u2, f, cp, roof, *corners, 1.0)
    left = x1 <= BORDER_MARGIN_PX
    right = x2 >= cam.width - BORDER_MARGIN_PX
    # a box cut by the image's bottom edge has no bottom: its depth from its top (the far
    # roof corner, through the vehicle's height) and from its width (both sides in view,
    # through the vehicle's size), weighted by how well the size prior knows each
    cut = (y2 >= cam.height - BORDER_MARGIN_PX) & (y1 > BORDER_MARGIN_PX)
    if cut.any():
        f_cut = _depth_of_cut_boxes(
            cam,
            (y1[cut] - cam.cy) if not rolled else (cr * (y1[cut] - cam.cy) - sr * du[cut]),
            u1[cut],
            u2[cut],
            k1[cut],
            k2[cut],
            ~(left | right)[cut],
            half_d[cut],
            height_m[cut],
            np.abs(sd[cut]) * length_sd[cut],
            np.abs(cd[cut]) * width_sd[cut],
            height_sd[cut],
            np.abs(a_[cut]) + np.abs(b_[cut]),
        )
        f_c[cut] = np.where(np.isfinite(f_cut), f_cut, f_c[cut])
    base = f_c * cp  # depth of the centre's ground point
    base += hc * sp
    s_x1 = u1 / f
    s_x1 *= base
    s_x1 += k1
    s_c = u2 / f
    s_c *= base
    s_c += k2  # from the right edge
    np.copyto(s_c, s_x1, where=right)  # a box cut on one side: placed from the other
    s_c[~(left | right)] += s_x1[~(left | right)]
    s_c[~(left | right)] *= 0.5
    both = left & right  # wider than the image: the centre column, at mid-height depth
    if both.any():
        mid = 0.5 * (u1[both] + u2[both])
        s_c[both] = mid * (base[both] + 0.5 * roof[both]) / f
    h = math.radians(cam.heading_deg)
    ch, sh = math.cos(h), math.sin(h)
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


def _edge_offset(
    u: FloatArray,
    f: float,
    cos_p: float,
    roof: FloatArray,
    cmd: FloatArray,
    cpd: FloatArray,
    apb: FloatArray,
    amb: FloatArray,
    side: float,
) -> FloatArray:
    """k in S_c = (u / f) d + k: the sideways offset of footprint centres from one vertical
    box edge at derolled column offset ``u``, the right edge (``side`` +1, the vehicle's
    rightmost projected corner) or the left one (-1, the leftmost); d is the depth of the
    centre's ground point.

    Corner k (lateral a_k, forward b_k, up z_k from the centre) projects to
    u_k = f (S + a_k) / d_k with depth d_k = d + b_k cos p - z_k sin p (``roof`` is the
    roof's change of depth). Every u_k grows with S, so the rightmost corner meets ``u``
    at S = min_k (u d_k / f - a_k), the leftmost at the max. With g = u cos p / f the
    four ground corners give u d / f +- X and +- Y, X = g (C - D) - (A + B),
    Y = g (C + D) - (A - B) (A = L/2 sin, B = W/2 cos, C = L/2 cos, D = W/2 sin of the
    heading relative to the camera's): closed form, exact for a camera without roll.
    """
    uf = u / f
    g = uf * cos_p
    x = g * cmd
    x -= apb
    np.abs(x, out=x)
    y = g * cpd
    y -= amb
    np.abs(y, out=y)
    np.maximum(x, y, out=x)  # the extreme ground corner's reach
    z = uf * roof  # the roof corners' change of u d_k / f
    if side > 0:
        np.minimum(z, 0.0, out=z)
        z -= x
    else:
        np.maximum(z, 0.0, out=z)
        z += x
    return z


def _depth_of_cut_boxes(
    cam: PinholeCamera,
    w_top: FloatArray,
    u1: FloatArray,
    u2: FloatArray,
    k1: FloatArray,
    k2: FloatArray,
    sides_in_view: NDArray[np.bool_],
    half_d: FloatArray,
    height: FloatArray,
    sd_length_across: FloatArray,
    sd_width_across: FloatArray,
    sd_height: FloatArray,
    half_across: FloatArray,
) -> FloatArray:
    """Forward distance of the centres of boxes whose bottom is cut by the image border.

    From the top row ``w_top`` (derolled, from the principal point): the far roof corner,
    F = (H - Hv)(f cos p - w sin p) / (w cos p + f sin p) - half_d, whose error is about
    sd(Hv) F / (H - Hv). From the two sides where both are in view: the left and right
    edges must give one centre, (u1 / f) d + k1 = (u2 / f) d + k2, so
    d = f (k1 - k2) / (u2 - u1), whose relative error is that of the vehicle's extent
    across the view (L |sin| + W |cos|, from the size prior and the heading) and of the
    box width. The
    two are averaged by inverse variance; NaN where neither can be had.
    """
    f, p = cam.focal_px, math.radians(cam.pitch_deg)
    cp, sp, hc = math.cos(p), math.sin(p), cam.height_m
    den_t = w_top * cp + f * sp
    above = hc - height
    top_ok = (den_t > 1e-9) & (above > 0.3)
    with np.errstate(divide="ignore", invalid="ignore"):
        f_top = np.where(top_ok, above * (f * cp - w_top * sp) / den_t, np.nan) - half_d
        var_top = (sd_height * f_top / above) ** 2
        span = u2 - u1
        d_w = f * (k1 - k2) / span
        f_w = (d_w - hc * sp) / cp
        rel_w = (sd_length_across**2 + sd_width_across**2) / (2.0 * half_across) ** 2
        rel_w += 2.0 * (PIXEL_SIGMA_PX / span) ** 2
        # a heading error d turns the extent by up to (L |cos| + W |sin|) d = 2 half_d d
        rel_w += (half_d * math.radians(HEADING_SIGMA_DEG) / half_across) ** 2
        var_w = rel_w * (d_w / cp) ** 2
    w_ok = sides_in_view & (span > 1.0) & np.isfinite(f_w) & (f_w > 0)
    top_ok &= np.isfinite(f_top) & (f_top > 0)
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
    grid cells of ``cell_m`` around each ``query`` point; NaN where there are none."""
    ok = np.isfinite(points).all(axis=1) & np.isfinite(heading_deg)
    out = np.full(len(query), np.nan)
    if not ok.any():
        return out
    cells = np.floor(points[ok] / cell_m).astype(np.int64)
    key = cells[:, 0] * 1_000_003 + cells[:, 1]
    uniq, inv = np.unique(key, return_inverse=True)
    two = np.radians(2.0 * heading_deg[ok])
    c_sum = np.bincount(inv, np.cos(two), len(uniq))
    s_sum = np.bincount(inv, np.sin(two), len(uniq))
    q_ok = np.isfinite(query).all(axis=1)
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


def _fill_within(values: FloatArray, lo: NDArray, hi: NDArray) -> FloatArray:
    """Forward- then backward-fill NaNs inside each segment [lo, hi] (vectorised)."""
    idx = np.arange(len(values))
    valid = np.isfinite(values)
    last = np.maximum.accumulate(np.where(valid, idx, -1))
    nxt = np.minimum.accumulate(np.where(valid, idx, len(values))[::-1])[::-1]
    out = np.full(len(values), np.nan)
    use_last = (last >= lo) & (last >= 0)
    out[use_last] = values[last[use_last]]
    use_next = ~use_last & (nxt <= hi) & (nxt < len(values))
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
    ids = np.asarray(track_ids)
    t = np.asarray(times, dtype=float)
    _, codes = np.unique(ids, return_inverse=True)
    order = np.lexsort((t, codes))
    sc, st, sp = codes[order], t[order], points_en[order]
    starts, stops = segments(sc)
    seg = np.repeat(np.arange(len(starts)), stops - starts)
    lo_i, hi_i = starts[seg], stops[seg] - 1
    idx = np.arange(len(sc))
    key = sc * 1e7 + (st - (st.min() if len(st) else 0.0))
    ahead = np.clip(np.searchsorted(key, key + half_window_s, side="right") - 1, lo_i, hi_i)
    behind = np.clip(np.searchsorted(key, key - half_window_s, side="left"), lo_i, hi_i)
    ahead = np.maximum(ahead, idx)
    behind = np.minimum(behind, idx)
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


def track_footprints(cam: PinholeCamera, tracks: pd.DataFrame, passes: int = 1) -> FloatArray:
    """Footprint centres (n, 2) of tracked boxes: class size priors, and the heading of
    travel from the track itself (first from the box bottoms, then from the centres)."""
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    length, width, height = _sizes(tracks)
    ids, times = tracks["track_id"].to_numpy(), tracks["timestamp"].to_numpy(float)
    classes = tracks["class"].to_numpy() if "class" in tracks.columns else None
    spread = size_prior(classes, len(tracks), SIZE_PRIOR_SD)
    points = bottom_centres(cam, boxes)
    for _ in range(max(1, passes)):
        heading = track_headings(ids, times, points, cam.heading_deg)
        points = footprint_centres(cam, boxes, heading, length, width, height, size_sd_m=spread)
    return points


def localize_tracks(camera: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    """lat/lon of each row's footprint centre, rows in the input's order.

    ``timestamp`` is returned on the site clock (camera time minus time_offset_s). Rows
    that cannot be localised (at or above the horizon) get NaN lat/lon.
    """
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    cam = camera.pinhole()
    plane = TangentPlane(camera.lat, camera.lon)
    if camera.model == "paper-lphi":
        p = PaperParams(camera.vfov_deg, camera.pitch_deg, camera.height_m, camera.heading_deg)
        d, a = paper_distance_bearing(
            0.5 * (boxes[:, 0] + boxes[:, 2]), boxes[:, 3], camera.width, camera.height, p
        )
        lat, lon = paper_geodetic(d, a, camera.lat, camera.lon)
        en = plane.enu(lat, lon)
    else:
        en = track_footprints(cam, tracks)
        lat, lon = plane.geodetic(en[:, 0], en[:, 1])
    out = pd.DataFrame(
        {
            "timestamp": tracks["timestamp"].to_numpy(float) - camera.time_offset_s,
            "track_id": tracks["track_id"].to_numpy(),
            "lat": lat,
            "lon": lon,
            "east_m": en[:, 0],
            "north_m": en[:, 1],
        }
    )
    return out
