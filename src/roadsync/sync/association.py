"""Association of camera tracks with reference (LiDAR) tracks.

``associate_first_frame`` is the paper's: the cost W = k1 |d_i - d_j| + k2 |omega_i -
omega_j| on the first common frame of the time window, Hungarian assignment (scipy), and
a gate that drops pairs with an implausible cost. ``associate_trajectories`` (roadsync's)
uses the median ground distance over every overlapping frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from roadsync.geometry.geodesy import wrap_deg
from roadsync.sync.prepare import segments

__all__ = [
    "Association",
    "ReferenceTable",
    "associate_first_frame",
    "associate_trajectories",
    "bucket_values",
    "reference_at",
]


@dataclass
class Association:
    """Matched (camera id -> reference id) pairs, with the cost matrix for reports."""

    pairs: dict[str, str] = field(default_factory=dict)
    costs: dict[str, float] = field(default_factory=dict)
    support: dict[str, float] = field(default_factory=dict)  # common samples per pair
    camera_ids: list[str] = field(default_factory=list)
    reference_ids: list[str] = field(default_factory=list)
    matrix: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))


class _RefIndex:
    """Per-track sorted arrays of a reference table, for fast look-ups by time."""

    def __init__(self, ref: pd.DataFrame, columns: tuple[str, ...]) -> None:
        df = ref.sort_values(["track_id", "timestamp"], kind="stable")
        ids = df["track_id"].to_numpy()
        self.t = df["timestamp"].to_numpy(float)
        self.cols = {c: df[c].to_numpy(float) for c in columns if c in df.columns}
        self.span = {str(ids[a]): (a, b) for a, b in zip(*segments(ids), strict=True)}

    def at(self, track: str, times: NDArray, max_gap_s: float) -> dict[str, NDArray]:
        """Values of one track interpolated at ``times`` (NaN outside it or over gaps)."""
        a, b = self.span[track]
        t = self.t[a:b]
        k = np.clip(np.searchsorted(t, times), 1, max(1, len(t) - 1))
        lo, hi = t[k - 1], t[np.minimum(k, len(t) - 1)]
        ok = (times >= t[0]) & (times <= t[-1]) & (hi - lo <= max_gap_s + 1e-9)
        if len(t) == 1:
            ok = np.abs(times - t[0]) <= 1e-6
        out = {}
        for name, values in self.cols.items():
            v = values[a:b]
            if name in ("heading_deg", "bearing_deg"):
                v = np.degrees(np.unwrap(np.radians(v)))
            res = (
                np.interp(times, t, v) % 360.0
                if name in ("heading_deg", "bearing_deg")
                else np.interp(times, t, v)
            )
            out[name] = np.where(ok, res, np.nan)
        return out


_STATE = ("east_m", "north_m", "heading_deg", "speed_mps", "length_m", "width_m", "height_m")


class ReferenceTable:
    """A reference table sorted once for vectorised look-ups by (track, time): build it
    once, query it in every round (``reference_at`` builds one per call)."""

    def __init__(self, ref_local: pd.DataFrame) -> None:
        df = ref_local.sort_values(["track_id", "timestamp"], kind="stable")
        self.codes, uniq = pd.factorize(df["track_id"], sort=True)
        self.index = pd.Index(uniq)
        self.t = df["timestamp"].to_numpy(float)
        self.t_lo = self.t.min() if len(self.t) else 0.0
        self.span = (self.t.max() - self.t_lo + 10.0) if len(self.t) else 10.0
        self.key = self.codes * self.span + (self.t - self.t_lo)
        self.values = {
            c: df[c].to_numpy(float)
            for c in df.columns
            if c != "track_id" and pd.api.types.is_numeric_dtype(df[c])
        }

    def at(
        self,
        track_ids: NDArray,
        times: NDArray,
        max_gap_s: float = 0.5,
        columns: tuple[str, ...] = _STATE,
    ) -> pd.DataFrame:
        """Values of track ``track_ids[k]`` at ``times[k]`` (NaN where absent), linearly
        interpolated (angles on the circle)."""
        q = self.index.get_indexer(np.asarray(track_ids).astype(str))
        return pd.DataFrame(self.at_codes(q, times, max_gap_s, columns))

    def at_codes(
        self,
        q: NDArray,
        times: NDArray,
        max_gap_s: float = 0.5,
        columns: tuple[str, ...] = _STATE,
    ) -> dict[str, NDArray]:
        """``at`` of the tracks' positions in ``index`` (``q``, -1 for none), as arrays."""
        codes, t = self.codes, self.t
        qt = np.asarray(times, dtype=float)
        qkey = np.where(q >= 0, q, 0) * self.span + (qt - self.t_lo)
        k = np.clip(np.searchsorted(self.key, qkey, side="right"), 1, max(1, len(self.key) - 1))
        a, b = k - 1, k
        same = (codes[a] == q) & (codes[b] == q) & (q >= 0)
        exact = (codes[a] == q) & (np.abs(t[a] - qt) < 1e-9)
        ok = (same & (t[a] <= qt) & (qt <= t[b]) & (t[b] - t[a] <= max_gap_s + 1e-9)) | exact
        w = np.where(same, (qt - t[a]) / np.where(t[b] > t[a], t[b] - t[a], 1.0), 0.0)
        w = np.clip(w, 0.0, 1.0)
        out = {}
        for name in columns:
            if name not in self.values:
                continue
            v = self.values[name]
            if name in ("heading_deg", "bearing_deg"):
                diff = (v[b] - v[a] + 180.0) % 360.0 - 180.0
                res = (v[a] + w * diff) % 360.0
            else:
                res = v[a] + w * (v[b] - v[a])
            out[name] = np.where(ok, res, np.nan)
        return out


def reference_at(
    ref_local: pd.DataFrame | ReferenceTable,
    track_ids: NDArray,
    times: NDArray,
    max_gap_s: float = 0.5,
    columns: tuple[str, ...] = _STATE,
) -> pd.DataFrame:
    """Reference values of track ``track_ids[k]`` at ``times[k]`` (NaN where absent),
    linearly interpolated (angles on the circle), vectorised over all queries."""
    table = ref_local if isinstance(ref_local, ReferenceTable) else ReferenceTable(ref_local)
    return table.at(track_ids, times, max_gap_s, columns)


def _hungarian(cost: NDArray, gate: float, cam_ids: list[str], ref_ids: list[str]) -> Association:
    finite = np.where(np.isfinite(cost), cost, 1e12)
    assoc = Association(camera_ids=cam_ids, reference_ids=ref_ids, matrix=cost)
    if cost.size == 0:
        return assoc
    rows, cols = linear_sum_assignment(finite)
    for r, c in zip(rows, cols, strict=True):
        if cost[r, c] <= gate:
            assoc.pairs[cam_ids[r]] = ref_ids[c]
            assoc.costs[cam_ids[r]] = float(cost[r, c])
    return assoc


def associate_first_frame(
    cam_loc: pd.DataFrame,
    ref_local: pd.DataFrame,
    cam_ids: list[str],
    ref_ids: list[str],
    *,
    k1: float,
    k2: float,
    gate: float,
    max_gap_s: float,
) -> Association:
    """The paper's association.

    ``cam_loc`` has timestamp (site clock), track_id, distance_m, bearing_deg from the
    current camera parameters; ``ref_local`` the same for the reference tracks. Each pair
    is compared at the first camera frame where both tracks exist.
    """
    index = _RefIndex(ref_local, ("distance_m", "bearing_deg"))
    cam = cam_loc[cam_loc["track_id"].isin(cam_ids)].sort_values(["track_id", "timestamp"])
    cost = np.full((len(cam_ids), len(ref_ids)), np.inf)
    groups = {k: g for k, g in cam.groupby("track_id", sort=False)}
    for r, cid in enumerate(cam_ids):
        g = groups.get(cid)
        if g is None:
            continue
        t = g["timestamp"].to_numpy(float)
        d = g["distance_m"].to_numpy(float)
        w = g["bearing_deg"].to_numpy(float)
        for c, rid in enumerate(ref_ids):
            vals = index.at(rid, t, max_gap_s)
            both = np.flatnonzero(np.isfinite(vals["distance_m"]) & np.isfinite(d))
            if len(both) == 0:
                continue
            k = both[0]
            cost[r, c] = k1 * abs(d[k] - vals["distance_m"][k]) + k2 * abs(
                float(wrap_deg(w[k] - vals["bearing_deg"][k]))
            )
    return _hungarian(cost, gate, cam_ids, ref_ids)


def scaled_distance(
    ref_e: NDArray,
    ref_n: NDArray,
    est_e: NDArray,
    est_n: NDArray,
    origin_en: tuple[float, float],
    range_scale_m: float,
    max_scale: float = np.inf,
) -> NDArray:
    """Distance between reference and estimated positions with the range component (along
    the camera's line of sight) divided by min(max_scale, max(1, range / range_scale_m)).

    A monocular camera's range error grows with the range while its bearing error stays
    small, so gates in plain metres would be too tight far away and too loose near by;
    ``max_scale`` caps the widening (far away, a gate tens of metres long along the line
    of sight would let any fragment match any vehicle).
    """
    re_, rn = est_e - origin_en[0], est_n - origin_en[1]
    rng = np.hypot(re_, rn)
    with np.errstate(invalid="ignore", divide="ignore"):
        ue, un = re_ / rng, rn / rng
    # in place where the arrays are whole grids (the same arithmetic, fewer temporaries):
    # along = de ue + dn un, across = de un - dn ue
    de, dn = np.subtract(ref_e, est_e), np.subtract(ref_n, est_n)
    scale = np.clip(rng / range_scale_m, 1.0, max_scale)
    if np.ndim(de) == 0:  # scalars
        return np.hypot((de * ue + dn * un) / scale, de * un - dn * ue)
    along = de * ue
    t = dn * un
    along += t
    np.multiply(dn, ue, out=t)
    de *= un
    de -= t
    along /= scale
    # sqrt(a^2 + b^2), not np.hypot: libm's hypot guards against overflow that distances
    # in metres never reach, at 40 times the cost (it was most of the coarse search's
    # time); on finite distances the two differ in the last bit at most; an infinite
    # input gives NaN where hypot gave inf, which every caller reads alike (no match)
    along *= along
    de *= de
    along += de
    return np.sqrt(along, out=along)


def _bucket_slots(
    ref_local: pd.DataFrame,
) -> tuple[float, float, NDArray, NDArray, int, int, NDArray, list[str]]:
    """The (time bucket, slot) of every reference row at the sensor's rate: t0, step,
    bucket, slot, number of buckets and slots, track codes, track ids."""
    t = ref_local["timestamp"].to_numpy(float)
    codes, ref_ids = pd.factorize(ref_local["track_id"], sort=True)
    order = np.lexsort((t, codes))
    dt = np.diff(t[order])
    same = np.diff(codes[order]) == 0
    steps = dt[same & (dt > 1e-6)]
    step = float(np.median(steps)) if len(steps) else 0.1
    t0 = float(t.min())
    b = np.rint((t - t0) / step).astype(np.int64)
    slot = pd.Series(b).groupby(b).cumcount().to_numpy()
    return (
        t0,
        step,
        b,
        slot,
        int(b.max()) + 1,
        int(slot.max()) + 1,
        codes,
        [str(x) for x in ref_ids],
    )


def bucket_values(ref_local: pd.DataFrame, column: str, slots: tuple | None = None) -> NDArray:
    """A reference column in the (time bucket x slot) layout of ``_bucket_grid``
    (``slots``: ``_bucket_slots(ref_local)``, when the caller keeps it)."""
    _, _, b, slot, nb, ns, _, _ = _bucket_slots(ref_local) if slots is None else slots
    out = np.full((nb, ns), np.nan)
    out[b, slot] = ref_local[column].to_numpy(float)
    return out


def _bucket_grid(
    ref_local: pd.DataFrame, slots: tuple | None = None
) -> tuple[float, float, NDArray, NDArray, NDArray, list[str], NDArray, NDArray]:
    """Reference positions in a padded (time bucket x slot) grid at the sensor's rate
    (``slots``: ``_bucket_slots(ref_local)``, when the caller keeps it)."""
    t0, step, b, slot, nb, ns, codes, ref_ids = _bucket_slots(ref_local) if slots is None else slots
    t = ref_local["timestamp"].to_numpy(float)
    pe = np.full((nb, ns), np.nan)
    pn = np.full((nb, ns), np.nan)
    pid = np.full((nb, ns), -1, np.int64)
    pe[b, slot] = ref_local["east_m"].to_numpy(float)
    pn[b, slot] = ref_local["north_m"].to_numpy(float)
    pid[b, slot] = codes
    first = np.full(len(ref_ids), np.inf)
    last = np.full(len(ref_ids), -np.inf)
    np.minimum.at(first, codes, t)
    np.maximum.at(last, codes, t)
    return t0, step, pe, pn, pid, ref_ids, first, last


def associate_trajectories(
    cam_ground: pd.DataFrame,
    ref_local: pd.DataFrame,
    cam_ids: list[str] | None = None,
    ref_ids: list[str] | None = None,
    *,
    gate_m: float,
    min_common: int = 5,
    min_near_fraction: float = 0.5,
    grid: tuple | None = None,
    origin_en: tuple[float, float] = (0.0, 0.0),
    range_scale_m: float = np.inf,
    max_range_scale: float = np.inf,
    pair_distance: Callable[[NDArray, NDArray], NDArray] | None = None,
    strict_min_common: bool = False,
    distinct_ratio: float | None = None,
) -> Association:
    """Roadsync's association over whole trajectories, vectorised.

    ``cam_ground`` has timestamp (site clock), track_id, east_m, north_m of estimated
    footprint centres. The cost of a pair is the mean ground distance (its range part
    scaled, see ``scaled_distance``; no scaling by default), truncated at ``gate_m``,
    over every camera sample inside the reference track's time span; pairs close in
    fewer than ``min_near_fraction`` of those samples are not candidates.
    Fragments of one vehicle (id switches) that do not overlap in time may share one
    reference track. ``grid`` is ``_bucket_grid(ref_local)``, when the caller keeps it.
    ``pair_distance(rows, buckets)``: instead of the distance of ``cam_ground``'s
    positions, the (rows x slots) scaled distances of each row (index into
    ``cam_ground``) to each reference slot of its time bucket, NaN for none (e.g. the
    footprint the box would have if it were that reference vehicle, with its size).
    ``strict_min_common``: a pair needs ``min_common`` common samples even when the camera
    track is shorter (by default a short track needs all its samples in common).
    ``distinct_ratio``: for a reference of a few vehicles among unreported traffic (probe
    vehicles), whose neighbours have no reference track to be matched to: a pair is
    kept only when every other camera track seen at the same time costs at least this
    many times as much against its reference track (else the probe is ambiguous), and
    no fragments are added.
    """
    cam = cam_ground if cam_ids is None else cam_ground[cam_ground["track_id"].isin(cam_ids)]
    ref = ref_local if ref_ids is None else ref_local[ref_local["track_id"].isin(ref_ids)]
    keep = np.isfinite(cam["east_m"].to_numpy(float))
    cam_index = np.flatnonzero(keep) if cam_ids is None else np.full(keep.sum(), -1)
    cam = cam[keep]
    if pair_distance is not None and cam_ids is not None:
        raise ValueError("pair_distance needs cam_ids=None (rows index cam_ground)")
    if cam.empty or ref.empty:
        return Association(camera_ids=list(cam_ids or []), reference_ids=list(ref_ids or []))
    ccodes, cids_idx = pd.factorize(cam["track_id"], sort=True)
    return _associate_arrays(
        grid if grid is not None else _bucket_grid(ref),
        ccodes,
        [str(x) for x in cids_idx],
        cam["timestamp"].to_numpy(float),
        cam["east_m"].to_numpy(float),
        cam["north_m"].to_numpy(float),
        cam_index,
        gate_m=gate_m,
        min_common=min_common,
        min_near_fraction=min_near_fraction,
        origin_en=origin_en,
        range_scale_m=range_scale_m,
        max_range_scale=max_range_scale,
        pair_distance=pair_distance,
        strict_min_common=strict_min_common,
        distinct_ratio=distinct_ratio,
    )


def _associate_arrays(
    grid: tuple,
    ccodes: NDArray,
    cids: list[str],
    ct: NDArray,
    ce: NDArray,
    cn: NDArray,
    cam_index: NDArray,
    *,
    gate_m: float,
    min_common: int,
    min_near_fraction: float,
    origin_en: tuple[float, float],
    range_scale_m: float,
    max_range_scale: float,
    pair_distance: Callable[[NDArray, NDArray], NDArray] | None,
    strict_min_common: bool,
    distinct_ratio: float | None,
) -> Association:
    """``associate_trajectories`` of arrays: the camera rows with finite footprints, their
    track codes (``cids``'s positions, ids sorted), site times, east and north, and their
    rows in the caller's ``cam_ground`` (``pair_distance``'s row index)."""
    t0, step, pe, pn, pid, rids, first, last = grid
    b = np.rint((ct - t0) / step).astype(np.int64)
    inside = (b >= 0) & (b < pe.shape[0])
    s = np.flatnonzero(inside)
    if pair_distance is None:
        dist = scaled_distance(
            pe[b[s]], pn[b[s]], ce[s, None], cn[s, None], origin_en, range_scale_m, max_range_scale
        )
    else:
        dist = pair_distance(cam_index[s], b[s])
    with np.errstate(invalid="ignore"):
        near = dist < gate_m
    si, slot = np.nonzero(near)
    pc = ccodes[s[si]]
    pr = pid[b[s[si]], slot]
    nref = len(rids)
    key = pc * nref + pr
    ukey, inv = np.unique(key, return_inverse=True)
    sum_near = np.bincount(inv, weights=dist[si, slot], minlength=len(ukey))
    n_near = np.bincount(inv, minlength=len(ukey)).astype(float)
    uc, ur = ukey // nref, ukey % nref
    # camera samples of track uc inside reference track ur's span
    order = np.lexsort((ct, ccodes))
    skey = ccodes[order] * 1e7 + (ct[order] - ct.min())
    lo = np.searchsorted(skey, uc * 1e7 + (first[ur] - ct.min()) - 1e-6, side="left")
    hi = np.searchsorted(skey, uc * 1e7 + (last[ur] - ct.min()) + 1e-6, side="right")
    n_common = np.maximum(hi - lo, n_near)
    track_len = np.bincount(ccodes, minlength=len(cids))[uc]
    cost_u = (sum_near + (n_common - n_near) * gate_m) / n_common
    need = min_common if strict_min_common else np.minimum(min_common, track_len)
    ok = (n_common >= need) & (n_near >= min_near_fraction * n_common)
    cost = np.full((len(cids), nref), np.inf)
    cost[uc[ok], ur[ok]] = cost_u[ok]
    common = np.zeros((len(cids), nref))
    common[uc[ok], ur[ok]] = n_common[ok]
    assoc = _hungarian(cost, gate_m, cids, rids)
    t_first = np.full(len(cids), np.inf)
    t_last = np.full(len(cids), -np.inf)
    np.minimum.at(t_first, ccodes, ct)
    np.maximum.at(t_last, ccodes, ct)
    lo_t, hi_t = t_first.tolist(), t_last.tolist()
    spans = {cids[k]: (lo_t[k], hi_t[k]) for k in np.flatnonzero(np.isfinite(cost).any(axis=1))}
    if distinct_ratio is None:
        _match_fragments(assoc, cost, gate_m, cids, rids, spans)
    else:  # few reference vehicles: a fragment near one whose own track is hidden is
        # too often its unreported neighbour; tracks are matched on their own merit only
        _drop_ambiguous(assoc, cost, cids, rids, spans, distinct_ratio)
    index = {c: k for k, c in enumerate(cids)}
    rindex = {r: k for k, r in enumerate(rids)}
    assoc.support = {c: float(common[index[c], rindex[r]]) for c, r in assoc.pairs.items()}
    return assoc


def _drop_ambiguous(
    assoc: Association,
    cost: NDArray,
    cam_ids: list[str],
    ref_ids: list[str],
    spans: dict[str, tuple[float, float]],
    ratio: float,
) -> None:
    """Drop pairs (camera track c, reference track r) for which another camera track,
    seen while c is (overlapping c in time), lies within ``ratio`` times c's cost of r:
    a neighbour that the reference does not report could be the vehicle as well."""
    cam_index = {c: k for k, c in enumerate(cam_ids)}
    ref_index = {r: k for k, r in enumerate(ref_ids)}
    lo = np.array([spans.get(c, (np.inf, -np.inf))[0] for c in cam_ids])
    hi = np.array([spans.get(c, (np.inf, -np.inf))[1] for c in cam_ids])
    for c, r in list(assoc.pairs.items()):
        k, j = cam_index[c], ref_index[r]
        others = (lo <= hi[k]) & (lo[k] <= hi) & np.isfinite(cost[:, j])
        others[k] = False
        if others.any() and float(cost[others, j].min()) < ratio * cost[k, j]:
            del assoc.pairs[c]
            assoc.costs.pop(c, None)


def _match_fragments(
    assoc: Association,
    cost: NDArray,
    gate: float,
    cam_ids: list[str],
    ref_ids: list[str],
    spans: dict[str, tuple[float, float]],
) -> None:
    """Give unmatched camera tracks their best reference track when times do not clash."""
    taken: dict[str, list[tuple[float, float]]] = {}
    for cid, rid in assoc.pairs.items():
        taken.setdefault(rid, []).append(spans.get(cid, (np.inf, -np.inf)))
    finite = np.isfinite(cost)
    seen = finite.any(axis=1)
    rows = np.array(
        [r for r, cid in enumerate(cam_ids) if seen[r] and cid not in assoc.pairs and cid in spans],
        dtype=np.intp,
    )
    if len(rows) == 0:
        return
    # each candidate's best reference track and its two smallest finite costs (the
    # infinite ones sort last), all candidates at once; the clashes in time in turn
    masked = np.where(finite[rows], cost[rows], np.inf)
    best = np.argmin(masked, axis=1)
    two = np.sort(masked, axis=1)[:, :2]
    several = finite[rows].sum(axis=1) > 1
    for k, r in enumerate(rows):
        cid, c = cam_ids[r], int(best[k])
        if cost[r, c] > gate:
            continue
        if several[k] and two[k, 1] < 1.5 * two[k, 0]:
            continue  # ambiguous
        lo, hi = spans[cid]
        if any(lo <= end and begin <= hi for begin, end in taken.get(ref_ids[c], [])):
            continue
        assoc.pairs[cid] = ref_ids[c]
        assoc.costs[cid] = float(cost[r, c])
        taken.setdefault(ref_ids[c], []).append(spans[cid])
