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


def size_prior(classes: ArrayLike | None, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Length, width, height arrays from class names (unknown classes: car)."""
    car = SIZE_PRIORS["car"]
    if classes is None:
        return np.full(n, car[0]), np.full(n, car[1]), np.full(n, car[2])
    cls = pd.Series(np.asarray(classes, dtype=object)).astype(str).str.lower()
    out = []
    for k in range(3):
        table = {name: size[k] for name, size in SIZE_PRIORS.items()}
        out.append(cls.map(table).fillna(car[k]).to_numpy(float))
    return out[0], out[1], out[2]


def _derolled(cam: PinholeCamera, u: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
    r = math.radians(cam.roll_deg)
    assert cam.cx is not None and cam.cy is not None
    du, dv = u - cam.cx, v - cam.cy
    c, s = math.cos(r), math.sin(r)
    return c * du + s * dv, -s * du + c * dv


def footprint_centres(
    cam: PinholeCamera,
    boxes_px: ArrayLike,
    heading_deg: ArrayLike,
    length_m: ArrayLike,
    width_m: ArrayLike,
    height_m: ArrayLike,
) -> FloatArray:
    """Footprint centres (n, 2) in the camera's ENU frame of boxes (n, 4: x1 y1 x2 y2).

    NaN for boxes whose bottom lies at or above the horizon.
    """
    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    f, p, r = cam.focal_px, math.radians(cam.pitch_deg), math.radians(cam.roll_deg)
    cp, sp, cr, sr = math.cos(p), math.sin(p), math.cos(r), math.sin(r)
    assert cam.cx is not None and cam.cy is not None
    du = b[:, 0] + b[:, 2]
    du *= 0.5
    du -= cam.cx  # u of the box centre, from the principal point
    dv_mid = b[:, 1] + b[:, 3]
    dv_mid *= 0.5
    dv_mid -= cam.cy
    # roll removed: rotate pixel offsets by -roll about the principal point
    du_c = cr * du + sr * dv_mid
    w = b[:, 3] - cam.cy
    w *= cr
    w -= sr * du
    den = w * cp
    den += f * sp
    num = w * (-sp)
    num += f * cp
    num *= cam.height_m
    f_c = np.divide(num, den, out=np.full(len(b), np.nan), where=den > 1e-9)  # F_near
    rel = np.asarray(heading_deg, dtype=float) - cam.heading_deg
    rel = np.radians(rel, out=rel) if rel.ndim and rel.flags.writeable else np.radians(rel)
    half_l = 0.5 * np.asarray(length_m, dtype=float)
    half_w = 0.5 * np.asarray(width_m, dtype=float)
    half_d = half_l * np.abs(np.cos(rel))  # centre to nearest/farthest corner, forward
    half_d += half_w * np.abs(np.sin(rel))
    f_c += half_d
    # a box cut by the image's bottom edge has no bottom: use its top, the far roof corner
    cut = (b[:, 3] >= cam.height - 1.5) & (b[:, 1] > 1.5)
    if cut.any():
        hv = np.broadcast_to(np.asarray(height_m, dtype=float), (len(b),))[cut]
        wt = cr * (b[cut, 1] - cam.cy) - sr * du[cut]
        den_t = wt * cp + f * sp
        f_far = np.where(
            (den_t > 1e-9) & (cam.height_m > hv + 0.3),
            (cam.height_m - hv) * (f * cp - wt * sp) / den_t,
            np.nan,
        )
        alt = f_far - np.broadcast_to(half_d, (len(b),))[cut]
        f_c[cut] = np.where(np.isfinite(alt), alt, f_c[cut])
    depth = f_c * cp
    depth += (cam.height_m - 0.5 * np.asarray(height_m, dtype=float)) * sp
    s_c = du_c
    s_c *= depth
    s_c /= f
    h = math.radians(cam.heading_deg)
    ch, sh = math.cos(h), math.sin(h)
    out = np.empty((len(b), 2))
    out[:, 0] = cam.east_m + s_c * ch + f_c * sh
    out[:, 1] = cam.north_m - s_c * sh + f_c * ch
    return out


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
) -> FloatArray:
    """Direction of travel per row from the track's local motion on the road (vectorised).

    The displacement between the rows ``half_window_s`` before and after (clamped to the
    track); where the vehicle moved less than ``min_move_m`` in that window, the principal
    axis of the track if it runs straight, else the heading of the nearest row in time
    where it moved; for a track that never moves,
    ``default_deg`` (the camera heading: vehicles seen by a roadside camera mostly travel
    along its view). The
    sign is irrelevant to the footprint model, so no attempt is made to orient it.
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
    out = np.empty(len(sc))
    out[order] = np.where(np.isfinite(best), best, float(default_deg))
    return out


def track_footprints(cam: PinholeCamera, tracks: pd.DataFrame, passes: int = 1) -> FloatArray:
    """Footprint centres (n, 2) of tracked boxes: class size priors, and the heading of
    travel from the track itself (first from the box bottoms, then from the centres)."""
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    length, width, height = _sizes(tracks)
    ids, times = tracks["track_id"].to_numpy(), tracks["timestamp"].to_numpy(float)
    points = bottom_centres(cam, boxes)
    for _ in range(max(1, passes)):
        heading = track_headings(ids, times, points, cam.heading_deg)
        points = footprint_centres(cam, boxes, heading, length, width, height)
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
