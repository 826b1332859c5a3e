"""Time-based sampling of camera tracks (association, search and fit all use it).

One box per fixed time step of each track, and only rows inside a time range (the
reference's coverage, widened by the largest clock offset allowed), so that a track
counts by how long it is seen with the reference, not one vote per id: a long real track
that runs beyond the LiDAR's coverage keeps its samples where the LiDAR sees it, and a
short fragment gets only the few samples its duration earns. A cap per track keeps a
parked vehicle seen for the whole video from outweighing the traffic.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

__all__ = [
    "cap_standing_tracks",
    "sample_in_time",
    "standing_tracks",
    "track_durations",
    "track_motion",
]


def sample_in_time(
    tracks: pd.DataFrame,
    step_s: float,
    *,
    t_min: float = -np.inf,
    t_max: float = np.inf,
    max_per_track: int | None = None,
) -> pd.DataFrame:
    """The first row of each track in every ``step_s`` bin of its own time, among rows
    with ``t_min <= timestamp <= t_max``; at most ``max_per_track`` rows per track,
    spread evenly over the track's kept rows. Row order is kept."""
    if step_s <= 0:
        raise ValueError(f"step_s: expected > 0, got {step_s}")
    kept = sample_positions(
        tracks["timestamp"].to_numpy(float),
        tracks["track_id"].to_numpy(),
        step_s,
        t_min=t_min,
        t_max=t_max,
        max_per_track=max_per_track,
    )
    return tracks.iloc[0:0] if len(kept) == 0 else tracks.iloc[kept]


def sample_positions(
    t: NDArray,
    ids: NDArray,
    step_s: float,
    *,
    t_min: float = -np.inf,
    t_max: float = np.inf,
    max_per_track: int | None = None,
) -> NDArray:
    """``sample_in_time`` of arrays: the positions (ascending) of the rows it keeps, from
    the rows' times and track ids (any values that tell the tracks apart, e.g. integer
    codes of the ids)."""
    if step_s <= 0:
        raise ValueError(f"step_s: expected > 0, got {step_s}")
    inside = np.flatnonzero((t >= t_min) & (t <= t_max))
    if len(inside) == 0:
        return inside
    codes = pd.factorize(np.asarray(ids)[inside])[0]
    ti = t[inside]
    first = np.full(codes.max() + 1, np.inf)
    np.minimum.at(first, codes, ti)
    bins = np.floor((ti - first[codes]) / step_s + 1e-9).astype(np.int64)
    # the earliest row of each (track, bin)
    order = np.lexsort((ti, bins, codes))
    key_c, key_b = codes[order], bins[order]
    new = np.ones(len(order), bool)
    new[1:] = (key_c[1:] != key_c[:-1]) | (key_b[1:] != key_b[:-1])
    kept = order[new]
    if max_per_track is not None:
        kept = _cap(kept, codes[kept], ti[kept], max_per_track)
    return np.sort(inside[kept])


def _cap(rows: NDArray, codes: NDArray, t: NDArray, cap: int) -> NDArray:
    """At most ``cap`` of each track's rows, evenly spread in its time order: the ranks
    round(j (n - 1) / (m - 1)), j = 0 .. m - 1, m = min(n, cap)."""
    order = np.lexsort((t, codes))
    rows, codes = rows[order], codes[order]
    counts = np.bincount(codes)
    counts = counts[counts > 0]
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    m = np.minimum(counts, cap)
    step = (counts - 1) / np.maximum(m - 1, 1)
    j = np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)
    pick = np.repeat(start, m) + np.round(j * np.repeat(step, m)).astype(np.int64)
    return rows[pick]


def track_motion(ids: NDArray, boxes_px: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """How far each track's box centre moves in the image over the whole track (the
    diagonal of the range of its centres, pixels) and the median height of its boxes:
    the tracks (in order of first appearance), each row's track code, the moves and
    the heights. Boxes with a non-finite edge are left out of their track's figures."""
    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    codes, uniques = pd.factorize(np.asarray(ids))
    k = len(uniques)
    ok = np.flatnonzero((codes >= 0) & np.isfinite(b).all(axis=1))
    order = ok[np.argsort(codes[ok], kind="stable")]
    c = codes[order]
    cx = 0.5 * (b[order, 0] + b[order, 2])
    cy = 0.5 * (b[order, 1] + b[order, 3])
    counts = np.bincount(c, minlength=k)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    seen = counts > 0
    moves, heights = np.full(k, np.nan), np.full(k, np.nan)
    at = start[seen]
    moves[seen] = np.hypot(
        np.maximum.reduceat(cx, at) - np.minimum.reduceat(cx, at),
        np.maximum.reduceat(cy, at) - np.minimum.reduceat(cy, at),
    )
    h = (b[:, 3] - b[:, 1])[order]
    h = h[np.lexsort((h, c))]  # each track's heights in order
    n = counts[seen]
    heights[seen] = 0.5 * (h[at + (n - 1) // 2] + h[at + n // 2])
    return uniques, codes, moves, heights


def standing_tracks(tracks: pd.DataFrame, min_move: float = 0.5, key: str = "track_id") -> pd.Index:
    """Ids (``key``) of tracks whose box centre moves in the image by less than
    ``min_move`` of the box's own height over the whole track (parked vehicles, standing
    fragments)."""
    if tracks.empty:
        return pd.Index([])
    uniques, _, moves, heights = track_motion(
        tracks[key].to_numpy(), tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    )
    return pd.Index(uniques[moves < min_move * heights])


def cap_standing_tracks(
    tracks: pd.DataFrame, max_per_track: int, key: str = "track_id"
) -> pd.DataFrame:
    """At most ``max_per_track`` rows of each standing track (evenly spread in time); a
    vehicle that stands for the whole video repeats one box, a moving one does not, so
    only standing tracks are thinned (moving tracks keep one row per step where the
    reference sees them). ``key``: the column that says which rows are one vehicle (the
    matched reference id, so that a parked car's fragments share one cap). Row order is
    kept."""
    standing = standing_tracks(tracks, key=key)
    if len(standing) == 0:
        return tracks
    sel = tracks[key].isin(standing).to_numpy()
    idx = np.flatnonzero(sel)
    sub = tracks.iloc[idx]
    codes = pd.factorize(sub[key].to_numpy())[0]
    kept = _cap(np.arange(len(sub)), codes, sub["timestamp"].to_numpy(float), max_per_track)
    keep = ~sel
    keep[idx[kept]] = True
    return tracks[keep]


def standing_codes(codes: NDArray, boxes_px: NDArray, min_move: float = 0.5) -> NDArray:
    """``standing_tracks`` of arrays: per row, whether its track stands (``codes``: the
    rows' track codes, any values that tell the tracks apart)."""
    if len(codes) == 0:
        return np.zeros(0, bool)
    _, row_codes, moves, heights = track_motion(codes, boxes_px)
    stands = np.append(moves < min_move * heights, False)  # code -1: no track
    return stands[row_codes]


def cap_standing_positions(
    codes: NDArray, t: NDArray, boxes_px: NDArray, max_per_track: int
) -> NDArray:
    """``cap_standing_tracks`` of arrays (the rows' track codes, times and boxes): the
    positions (ascending) of the rows it keeps."""
    sel = standing_codes(codes, boxes_px)
    if not sel.any():
        return np.arange(len(codes))
    idx = np.flatnonzero(sel)
    kept = _cap(np.arange(len(idx)), pd.factorize(codes[idx])[0], t[idx], max_per_track)
    keep = ~sel
    keep[idx[kept]] = True
    return np.flatnonzero(keep)


def track_durations(tracks: pd.DataFrame) -> pd.Series:
    """Seconds between each track's first and last row, by track id."""
    g = tracks.groupby("track_id", sort=False)["timestamp"]
    return g.max() - g.min()
