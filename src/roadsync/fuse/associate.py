"""Track-to-track association across cameras on the ground (multi-target, multi-camera).

Every source's localised tracks are cut into *tracklets* (a new one at a gap or an
impossible jump) and sampled on one time grid of the site clock. Two tracklets of
different sources are compared over the time both exist: the distance between their
time-aligned positions, normalised by both positions' ``sigma_m``. A pair is a candidate
when it overlaps long enough, its median distance is within ``gate_m`` and its mean
normalised squared distance within the chi-square gate of 2 degrees of freedom.

Per pair of sources the candidates go to the Hungarian algorithm
(``scipy.optimize.linear_sum_assignment``), repeated on what is left so that one long
track can take several fragments of the other source, one after another. The accepted
pairs are merged into global vehicles, cheapest first (union-find), and a merge is
refused when the merged vehicle would hold two tracklets of one source that exist at the
same time (two vehicles one camera sees side by side) or two tracklets of different
sources that overlap but failed the gate.
"""

from __future__ import annotations

import functools
import itertools
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

__all__ = ["AssociationConfig", "Tracklets", "associate", "make_tracklets", "stitch"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class AssociationConfig:
    """Settings of the association (defaults for vehicles seen by roadside cameras)."""

    step_s: float = 0.1  # the time grid of the association and of the fused tracks
    max_gap_s: float = 1.0  # a tracklet ends at a gap longer than this
    max_speed_mps: float = 70.0  # a jump faster than this ends a tracklet (an id switch)
    min_overlap_s: float = 0.3  # pairs that overlap less are not compared
    gate_m: float = 3.0  # median distance of a candidate pair, metres
    gate_p: float = 0.999  # chi-square gate (2 dof) on the mean normalised squared distance
    sigma_floor_m: float = 0.3  # no position is trusted beyond this (the sources' biases)
    # stitching: a vehicle lost and found again (a tracker's new id, a gap between views)
    max_link_gap_s: float = 2.0  # longest gap bridged
    link_gate_m: float = 2.5  # position predicted over the gap: error allowed, plus ...
    link_gate_mps: float = 1.5  # ... this much per second of gap
    link_speed_mps: float = 3.0  # velocities before and after the gap differ at most by this

    def __post_init__(self) -> None:
        for name in ("step_s", "max_gap_s", "max_speed_mps", "min_overlap_s", "gate_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a positive number, got {getattr(self, name)}")
        if not 0.0 < self.gate_p < 1.0:
            raise ValueError(f"gate_p: expected a probability in (0, 1), got {self.gate_p}")

    @functools.cached_property
    def gate_z2(self) -> float:
        return float(chi2.ppf(self.gate_p, 2))


@dataclass
class Tracklets:
    """Tracklets sampled on the grid ``k`` (time ``k * step_s``): per tracklet its source,
    track id and grid span ``k0..k1`` (inclusive); per sample (``start[i]`` onwards) the
    site-ENU position, ``sigma_m`` and the per-row extras (speed, heading, sizes)."""

    source: NDArray[np.str_]
    track_id: NDArray[np.object_]
    k0: IntArray
    k1: IntArray
    start: IntArray  # offset of each tracklet's first sample
    en: FloatArray  # (n, 2)
    sigma_m: FloatArray  # (n,)
    extra: dict[str, FloatArray]

    def __len__(self) -> int:
        return len(self.k0)

    def samples(self, i: int, k_from: int, k_to: int) -> slice:
        """The samples of tracklet ``i`` at grid indices ``k_from..k_to``."""
        s = int(self.start[i] + (k_from - self.k0[i]))
        return slice(s, s + (k_to - k_from + 1))


EXTRA = ("speed_mps", "heading_deg", "length_m", "width_m", "height_m")


def _split(t: FloatArray, en: FloatArray, codes: IntArray, cfg: AssociationConfig) -> IntArray:
    """Tracklet number of each row (rows sorted by track, then time)."""
    new = np.ones(len(t), bool)
    if len(t) > 1:
        dt = np.diff(t)
        jump = np.hypot(*np.diff(en, axis=0).T)
        fast = jump > cfg.max_speed_mps * np.maximum(dt, cfg.step_s) + 3.0
        new[1:] = (codes[1:] != codes[:-1]) | (dt > cfg.max_gap_s) | fast
    return np.cumsum(new) - 1


def make_tracklets(rows: pd.DataFrame, cfg: AssociationConfig) -> Tracklets:
    """Tracklets of ``rows``: source, track_id, timestamp (site clock), east_m, north_m
    (site ENU), sigma_m and optionally the ``EXTRA`` columns; rows without a position
    are left out. Each tracklet is interpolated linearly onto the grid within its span
    (its rows are at most ``max_gap_s`` apart)."""
    d = rows[np.isfinite(rows[["east_m", "north_m"]].to_numpy(float)).all(axis=1)]
    d = d.sort_values(["source", "track_id", "timestamp"], kind="stable")
    d = d.drop_duplicates(["source", "track_id", "timestamp"])
    t = d["timestamp"].to_numpy(float)
    en = d[["east_m", "north_m"]].to_numpy(float)
    key = d["source"].astype(str) + "\x00" + d["track_id"].astype(str)
    codes = pd.factorize(key)[0].astype(np.int64)
    seg = _split(t, en, codes, cfg)
    sig = np.maximum(d["sigma_m"].to_numpy(float), cfg.sigma_floor_m)
    sig = np.where(np.isfinite(sig), sig, 10.0 * cfg.gate_m)
    cols = {c: d[c].to_numpy(float) if c in d else np.full(len(d), np.nan) for c in EXTRA}
    no_heading = (~np.isfinite(cols["heading_deg"])).astype(float)
    cols["heading_deg"] = np.degrees(np.unwrap(np.radians(np.nan_to_num(cols["heading_deg"]))))
    bounds = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1], True]) if len(seg) else seg
    src, tid = d["source"].to_numpy(str), d["track_id"].to_numpy(object)
    k0s, k1s, starts, parts_en, parts_sig = [], [], [], [], []
    parts_nh: list[NDArray[np.bool_]] = []
    parts_x: dict[str, list[FloatArray]] = {c: [] for c in EXTRA}
    keep: list[int] = []
    n = 0
    for a, b in itertools.pairwise(bounds):
        k0 = int(np.ceil(t[a] / cfg.step_s - 1e-6))
        k1 = int(np.floor(t[b - 1] / cfg.step_s + 1e-6))
        if k1 < k0:
            continue
        tg = np.arange(k0, k1 + 1) * cfg.step_s
        tt = t[a:b]
        parts_en.append(np.stack([np.interp(tg, tt, en[a:b, j]) for j in (0, 1)], -1))
        parts_sig.append(np.interp(tg, tt, sig[a:b]))
        for c in EXTRA:
            parts_x[c].append(np.interp(tg, tt, cols[c][a:b]))
        parts_nh.append(np.interp(tg, tt, no_heading[a:b]) > 0.5)
        k0s.append(k0)
        k1s.append(k1)
        starts.append(n)
        keep.append(int(a))
        n += k1 - k0 + 1
    idx = np.asarray(keep, dtype=np.int64)

    def cat(p: list[FloatArray], shape: tuple[int, ...]) -> FloatArray:
        return np.concatenate(p) if p else np.zeros(shape)

    extra = {c: cat(parts_x[c], (0,)) for c in EXTRA}
    extra["heading_deg"] = extra["heading_deg"] % 360.0
    if parts_nh:
        extra["heading_deg"][np.concatenate(parts_nh)] = np.nan
    return Tracklets(
        source=src[idx],
        track_id=tid[idx],
        k0=np.asarray(k0s, dtype=np.int64),
        k1=np.asarray(k1s, dtype=np.int64),
        start=np.asarray(starts, dtype=np.int64),
        en=cat(parts_en, (0, 2)),
        sigma_m=cat(parts_sig, (0,)),
        extra=extra,
    )


@dataclass(frozen=True)
class PairCost:
    """How well two tracklets agree over their overlap."""

    within_share: float  # share of the overlap's steps closer than gate_m
    mean_z2: float
    overlap: int

    def gated(self, cfg: AssociationConfig) -> bool:
        """Median distance within gate_m (half the steps or more) and the chi-square gate."""
        return self.within_share >= 0.5 and self.mean_z2 <= cfg.gate_z2


CHUNK_SAMPLES = 4_000_000  # compared steps held in memory at once


def _pair_costs(
    tr: Tracklets, pairs: list[tuple[int, int]], gate_m: float
) -> dict[tuple[int, int], PairCost]:
    """:class:`PairCost` of each pair (i, j) of overlapping tracklets, in chunks of about
    CHUNK_SAMPLES compared steps (a long recording has long overlaps)."""
    out: dict[tuple[int, int], PairCost] = {}
    if not pairs:
        return out
    ij = np.asarray(pairs, dtype=np.int64)
    length = np.minimum(tr.k1[ij[:, 0]], tr.k1[ij[:, 1]]) - np.maximum(
        tr.k0[ij[:, 0]], tr.k0[ij[:, 1]]
    )
    chunk = np.cumsum(length + 1) // CHUNK_SAMPLES
    for c in np.unique(chunk):
        sel = np.flatnonzero(chunk == c)
        out.update(_pair_costs_chunk(tr, [pairs[k] for k in sel], gate_m))
    return out


def _pair_costs_chunk(
    tr: Tracklets, pairs: list[tuple[int, int]], gate_m: float
) -> dict[tuple[int, int], PairCost]:
    ij = np.asarray(pairs, dtype=np.int64)
    i, j = ij[:, 0], ij[:, 1]
    lo, hi = np.maximum(tr.k0[i], tr.k0[j]), np.minimum(tr.k1[i], tr.k1[j])
    length = hi - lo + 1
    pid = np.repeat(np.arange(len(ij)), length)
    offset = np.cumsum(length) - length
    step = np.arange(len(pid)) - offset[pid]
    si = tr.start[i][pid] + (lo - tr.k0[i])[pid] + step
    sj = tr.start[j][pid] + (lo - tr.k0[j])[pid] + step
    d2 = ((tr.en[si] - tr.en[sj]) ** 2).sum(axis=1)
    z2 = d2 / (tr.sigma_m[si] ** 2 + tr.sigma_m[sj] ** 2)
    mean_z2 = np.add.reduceat(z2, offset) / length
    within = np.add.reduceat((d2 <= gate_m**2).astype(float), offset) / length
    return {
        p: PairCost(float(w), float(z), int(n))
        for p, w, z, n in zip(pairs, within, mean_z2, length, strict=True)
    }


def _overlapping(tr: Tracklets, min_overlap: int) -> list[tuple[int, int]]:
    """Pairs (i < j) of tracklets of different sources overlapping >= min_overlap steps."""
    order = np.argsort(tr.k0, kind="stable")
    pairs: list[tuple[int, int]] = []
    active: list[int] = []
    for i in order:
        active = [a for a in active if tr.k1[a] - tr.k0[i] + 1 >= min_overlap]
        for a in active:
            if tr.source[a] != tr.source[i] and min(tr.k1[a], tr.k1[i]) - tr.k0[i] + 1 >= (
                min_overlap
            ):
                pairs.append((min(a, i), max(a, i)))
        active.append(int(i))
    return pairs


def _coexist(tr: Tracklets, i: int, j: int) -> bool:
    return bool(min(tr.k1[i], tr.k1[j]) >= max(tr.k0[i], tr.k0[j]))


def _hungarian_rounds(
    tr: Tracklets, cand: dict[tuple[int, int], PairCost], cfg: AssociationConfig
) -> list[tuple[float, int, int]]:
    """One pair of sources: repeated assignments of its candidate pairs; a tracklet takes
    a second partner only where that partner does not coexist with its first."""
    partners: dict[int, list[int]] = defaultdict(list)
    left = dict(cand)
    out: list[tuple[float, int, int]] = []
    while left:
        rows = sorted({i for i, _ in left})
        cols = sorted({j for _, j in left})
        big = 1e9
        cost = np.full((len(rows), len(cols)), big)
        ri, ci = {v: n for n, v in enumerate(rows)}, {v: n for n, v in enumerate(cols)}
        for (i, j), c in left.items():
            cost[ri[i], ci[j]] = c.mean_z2
        r, c = linear_sum_assignment(cost)
        took = [(rows[a], cols[b]) for a, b in zip(r, c, strict=True) if cost[a, b] < big]
        if not took:
            break
        for i, j in took:
            out.append((left[(i, j)].mean_z2, i, j))
            partners[i].append(j)
            partners[j].append(i)
        left = {
            (i, j): c
            for (i, j), c in left.items()
            if (i, j) not in took
            and not any(_coexist(tr, j, p) for p in partners[i])
            and not any(_coexist(tr, i, p) for p in partners[j])
        }
    return out


def associate(tr: Tracklets, cfg: AssociationConfig) -> IntArray:
    """Global vehicle number (0, 1, ...) of each tracklet."""
    min_overlap = max(1, round(cfg.min_overlap_s / cfg.step_s))
    costs = _pair_costs(tr, _overlapping(tr, min_overlap), cfg.gate_m)
    by_sources: dict[tuple[str, str], dict[tuple[int, int], PairCost]] = defaultdict(dict)
    for (i, j), c in costs.items():
        if c.gated(cfg):
            a, b = (i, j) if tr.source[i] < tr.source[j] else (j, i)
            by_sources[(str(tr.source[a]), str(tr.source[b]))][(a, b)] = c
    edges: list[tuple[float, int, int]] = []
    for cand in by_sources.values():
        edges += _hungarian_rounds(tr, cand, cfg)
    return stitch(tr, _merge(tr, sorted(edges), costs, cfg), cfg)


def _merge(
    tr: Tracklets,
    edges: list[tuple[float, int, int]],
    costs: dict[tuple[int, int], PairCost],
    cfg: AssociationConfig,
) -> IntArray:
    """Union-find over the accepted pairs, cheapest first, refusing merges that would put
    two coexisting tracklets of one source, or two overlapping tracklets of different
    sources that failed the gate, into one vehicle."""
    members: dict[int, list[int]] = {i: [i] for i in range(len(tr))}
    root = np.arange(len(tr))
    for _, i, j in edges:
        a, b = int(root[i]), int(root[j])
        if a == b or not _compatible(tr, members[a], members[b], costs, cfg):
            continue
        if len(members[a]) < len(members[b]):
            a, b = b, a
        members[a] += members.pop(b)
        root[members[a]] = a
    return np.unique(root, return_inverse=True)[1].astype(np.int64)


def _compatible(
    tr: Tracklets,
    xs: list[int],
    ys: list[int],
    costs: dict[tuple[int, int], PairCost],
    cfg: AssociationConfig,
) -> bool:
    for x in xs:
        for y in ys:
            if not _coexist(tr, x, y):
                continue
            if tr.source[x] == tr.source[y]:
                return False
            c = costs.get((min(x, y), max(x, y)))
            if c is not None and not c.gated(cfg):
                return False
    return True


def _ends(
    tr: Tracklets, labels: IntArray, tail: bool, cfg: AssociationConfig
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Per vehicle: its last (``tail``) or first step, the position there and the
    velocity over the last (first) second, from its tracklet that ends (starts) there."""
    n = int(labels.max()) + 1 if len(labels) else 0
    k = np.full(n, -(2**62) if tail else 2**62, dtype=np.int64)
    pick = np.full(n, -1, dtype=np.int64)
    for i in range(len(tr)):
        v, ki = labels[i], (tr.k1[i] if tail else tr.k0[i])
        if (ki > k[v]) if tail else (ki < k[v]):
            k[v], pick[v] = ki, i
    pos, vel = np.zeros((n, 2)), np.zeros((n, 2))
    m = max(2, round(1.0 / cfg.step_s))
    for v, i in enumerate(pick.tolist()):
        length = int(tr.k1[i] - tr.k0[i] + 1)
        w = min(m, length)
        s = (
            tr.samples(i, tr.k1[i] - w + 1, tr.k1[i])
            if tail
            else tr.samples(i, tr.k0[i], tr.k0[i] + w - 1)
        )
        p = tr.en[s]
        pos[v] = p[-1] if tail else p[0]
        vel[v] = (p[-1] - p[0]) / (max(w - 1, 1) * cfg.step_s)
    return k, pos, vel


def stitch(tr: Tracklets, labels: IntArray, cfg: AssociationConfig) -> IntArray:
    """Join vehicles that end where another starts a moment later (at most
    ``max_link_gap_s``), the positions predicted over the gap from both sides within
    ``link_gate_m + link_gate_mps * gap`` and the velocities alike: one end to one start
    (Hungarian), never two vehicles that exist at the same time."""
    if len(labels) == 0:
        return labels
    k_end, p_end, v_end = _ends(tr, labels, True, cfg)
    k_start, p_start, v_start = _ends(tr, labels, False, cfg)
    gap = (k_start[None, :] - k_end[:, None]) * cfg.step_s  # [ending a, starting b]
    ok = (gap > 0) & (gap <= cfg.max_link_gap_s + 1e-9)
    if not ok.any():
        return labels
    a, b = np.nonzero(ok)
    dt = gap[a, b]
    fwd = np.hypot(*(p_end[a] + v_end[a] * dt[:, None] - p_start[b]).T)
    back = np.hypot(*(p_start[b] - v_start[b] * dt[:, None] - p_end[a]).T)
    err = 0.5 * (fwd + back)
    dv = np.hypot(*(v_end[a] - v_start[b]).T)
    good = (err <= cfg.link_gate_m + cfg.link_gate_mps * dt) & (dv <= cfg.link_speed_mps)
    if not good.any():
        return labels
    a, b, err = a[good], b[good], err[good]
    ua, ia = np.unique(a, return_inverse=True)
    ub, ib = np.unique(b, return_inverse=True)
    cost = np.full((len(ua), len(ub)), 1e9)
    cost[ia, ib] = err
    r, c = linear_sum_assignment(cost)
    parent = np.arange(int(labels.max()) + 1)

    def find(x: int) -> int:
        while parent[x] != x:
            x = int(parent[x])
        return x

    for x, y in zip(r, c, strict=True):
        if cost[x, y] < 1e9:
            parent[find(int(ub[y]))] = find(int(ua[x]))
    roots = np.array([find(v) for v in range(len(parent))])
    return np.unique(roots[labels], return_inverse=True)[1].astype(np.int64)
