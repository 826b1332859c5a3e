"""A track's motion on the road: headings of travel and boxes bridged from the track.

Per row: the direction of travel from the track's local motion (a standing vehicle keeps
the heading it had when it moved, one that never moves takes its lane's); rows whose box
is cut by the image border replaced from the track's whole boxes a moment before or
after. Vectorised over all tracks (rows sorted once by track and time).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "bridge_weak_rows",
    "fill_forward",
    "lane_directions",
    "lane_headings",
    "near_reliable",
    "segments",
    "sort_by_track",
    "track_headings",
    "travel_directions",
]

FloatArray = NDArray[np.float64]


def segments(sorted_ids: NDArray | pd.Series) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Start and stop indices of runs of equal ids in an id array sorted by id."""
    ids = np.asarray(sorted_ids)
    if len(ids) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    starts = np.concatenate([[0], change]).astype(np.int64)
    stops = np.concatenate([change, [len(ids)]]).astype(np.int64)
    return starts, stops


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
    points: FloatArray,
    heading_deg: FloatArray,
    query: FloatArray,
    cell_m: float,
    *,
    signed: bool = False,
    min_agreement: float = 0.0,
) -> FloatArray:
    """Mean axis (degrees, sign-free) of the ``heading_deg`` rows at ``points`` in the 3 x 3
    grid cells of ``cell_m`` around each ``query`` point; NaN where there are none. The
    grid is anchored on the points themselves, so a shift of the frame (the camera's pole
    offset, another origin) changes nothing. ``signed``: the mean direction instead (of
    the unit vectors, not of the axes), NaN where the mean vector is shorter than
    ``min_agreement`` (1: every row goes the same way; 0: as many each way)."""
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
    two = np.radians((1.0 if signed else 2.0) * heading_deg[ok])
    c_sum = np.bincount(inv, np.cos(two), len(uniq))
    s_sum = np.bincount(inv, np.sin(two), len(uniq))
    n_sum = np.bincount(inv, minlength=len(uniq)).astype(float)
    q_ok: NDArray[np.bool_] = np.asarray(np.isfinite(query).all(axis=1))
    qc = np.floor(np.where(q_ok[:, None], query, 0.0) / cell_m).astype(np.int64)
    c_tot, s_tot, n_tot = np.zeros(len(query)), np.zeros(len(query)), np.zeros(len(query))
    for de in (-1, 0, 1):
        for dn in (-1, 0, 1):
            k = (qc[:, 0] + de) * 1_000_003 + (qc[:, 1] + dn)
            i = np.clip(np.searchsorted(uniq, k), 0, len(uniq) - 1)
            hit = uniq[i] == k
            c_tot[hit] += c_sum[i[hit]]
            s_tot[hit] += s_sum[i[hit]]
            n_tot[hit] += n_sum[i[hit]]
    length = np.hypot(c_tot, s_tot)
    some = q_ok & (length > 1e-9)
    if signed:
        some &= length >= min_agreement * n_tot
    out[some] = (1.0 if signed else 0.5) * np.degrees(np.arctan2(s_tot[some], c_tot[some]))
    return out


def lane_headings(
    points_en: FloatArray, heading_deg: FloatArray, query_en: FloatArray, cell_m: float = 4.0
) -> FloatArray:
    """The axis of travel (degrees, sign-free) of the rows with a ``heading_deg`` around
    each query point (within about ``cell_m``): the lane's; NaN where none is near."""
    return _flow_headings(points_en, heading_deg, query_en, cell_m)


def lane_directions(
    points_en: FloatArray,
    heading_deg: FloatArray,
    query_en: FloatArray,
    cell_m: float = 4.0,
    min_agreement: float = 0.8,
) -> FloatArray:
    """The direction (degrees, signed) the traffic goes around each query point: the mean
    direction of the rows with a ``heading_deg`` within about ``cell_m``, where they go
    (nearly) one way (their mean unit vector at least ``min_agreement`` long: 0.8 is
    nine rows in ten one way and one the other, or a Gaussian spread of 38 degrees);
    NaN where none is near or the traffic there goes several ways (a two-way road, an
    intersection)."""
    return _flow_headings(
        points_en, heading_deg, query_en, cell_m, signed=True, min_agreement=min_agreement
    )


def sort_by_track(codes: NDArray, times: FloatArray) -> NDArray:
    """The order of rows by (track code, time); the identity, found in one pass, for
    rows that are in that order already (as the localiser hands them on)."""
    if len(codes) > 1:
        dc = np.diff(codes)
        if (dc >= 0).all() and ((dc > 0) | (np.diff(times) >= 0)).all():
            return np.arange(len(codes))
    return np.lexsort((times, codes))


def _by_track(
    track_ids: ArrayLike, times: ArrayLike
) -> tuple[NDArray, NDArray, FloatArray, NDArray, NDArray]:
    """Rows sorted by (track, time): the order, the sorted track codes and times, and the
    first and last sorted index of each row's track."""
    t = np.asarray(times, dtype=float)
    codes = pd.factorize(np.asarray(track_ids))[0]  # hashing: strings sort slowly
    order = sort_by_track(codes, t)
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


def fill_forward(
    track_ids: ArrayLike, times: ArrayLike, values: ArrayLike, *, backward: bool = True
) -> FloatArray:
    """``values`` (n,) with each NaN replaced by its track's last finite value before it
    in time (and, with ``backward``, where there is none, the first one after it)."""
    order, _, _, lo, hi = _by_track(track_ids, times)
    v = np.asarray(values, dtype=float)[order]
    prev, has_prev, nxt, has_next = _nearest_valid(np.isfinite(v), lo, hi)
    out = np.full(len(v), np.nan)
    out[has_prev] = v[prev[has_prev]]
    if backward:
        use_next = ~has_prev & has_next
        out[use_next] = v[nxt[use_next]]
    result = np.empty(len(v))
    result[order] = out
    return result


def near_reliable(
    track_ids: ArrayLike,
    times: ArrayLike,
    reliable: NDArray[np.bool_],
    within_s: float,
    *,
    after: bool = True,
) -> NDArray[np.bool_]:
    """Rows that have a ``reliable`` row of their own track within ``within_s`` before
    them (or, with ``after``, after them; a reliable row has itself)."""
    order, _, st, lo, hi = _by_track(track_ids, times)
    good = np.asarray(reliable, dtype=bool)[order]
    prev, has_prev, nxt, has_next = _nearest_valid(good, lo, hi)
    near = has_prev & (st - st[prev] <= within_s)
    if after:
        near |= has_next & (st[nxt] - st <= within_s)
    out = np.empty(len(st), bool)
    out[order] = near
    return out


def travel_directions(
    track_ids: ArrayLike,
    times: ArrayLike,
    points_en: FloatArray,
    *,
    half_window_s: float = 1.5,
    min_move_m: float = 5.0,
    causal: bool = False,
) -> FloatArray:
    """Direction of travel (degrees, signed) per row where its track's displacement over
    the rows ``half_window_s`` before and after it (``causal``: over the last two half
    windows) is at least ``min_move_m``; NaN elsewhere. Which way a vehicle goes, from
    metres of its path rather than from one row's velocity (that a deformed box at a
    track's start can turn by 90 degrees or more while its error seems small)."""
    order, sc, st, _, _ = _by_track(track_ids, times)
    sp = np.asarray(points_en, dtype=float)[order]
    behind, ahead = _window(sc, st, (2.0 if causal else 1.0) * half_window_s)
    if causal:
        ahead = np.arange(len(sc))
    d = sp[ahead] - sp[behind]
    with np.errstate(invalid="ignore"):
        moved = np.hypot(d[:, 0], d[:, 1]) >= min_move_m
    out = np.empty(len(sc))
    out[order] = np.where(moved, np.degrees(np.arctan2(d[:, 0], d[:, 1])), np.nan)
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
    causal: bool = False,
) -> FloatArray:
    """Direction of travel per row from the track's local motion on the road (vectorised).

    The displacement between the rows ``half_window_s`` before and after (clamped to the
    track); where the vehicle moved less than ``min_move_m`` in that window, the principal
    axis of the track if it runs straight, else the heading of the nearest row in time
    where it moved; for a track that never moves, the mean axis of travel of the moving
    rows within about ``flow_cell_m`` (the lane it stands in), and where nothing moved
    nearby ``default_deg`` (the camera heading: vehicles seen by a roadside camera mostly
    travel along its view). The sign is irrelevant to the footprint model, so no attempt
    is made to orient it. ``causal``: from the rows before only (the displacement over
    the last two half windows, the heading the vehicle last moved with; no track axis).
    """
    order, sc, st, lo_i, hi_i = _by_track(track_ids, times)
    sp = points_en[order]
    behind, ahead = _window(sc, st, (2.0 if causal else 1.0) * half_window_s)
    if causal:
        ahead = np.arange(len(sc))
    d = sp[ahead] - sp[behind]
    local = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
    moved = (np.hypot(d[:, 0], d[:, 1]) >= min_move_m) & np.isfinite(local)
    # a standing vehicle keeps the heading it had when it last moved (or will have when
    # it moves off): queued vehicles stand along their lane, whatever they do later
    if causal:
        prev, has_prev, _, _ = _nearest_valid(moved, lo_i, hi_i)
        filled = np.where(has_prev, local[prev], np.nan)
        standing = filled
    else:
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
