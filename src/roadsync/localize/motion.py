"""A track's motion on the road: headings of travel and boxes bridged from the track.

Per row: the direction of travel from the track's local motion (a standing vehicle keeps
the heading it had when it moved, one that never moves takes its lane's); rows whose box
is cut by the image border replaced from the track's whole boxes a moment before or
after. Vectorised over all tracks (rows sorted once by track and time).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "NearestDirections",
    "bridge_weak_rows",
    "fill_forward",
    "lane_directions",
    "lane_headings",
    "near_reliable",
    "nearest_directions",
    "segments",
    "sort_by_track",
    "track_headings",
    "travel_directions",
]

FloatArray = NDArray[np.float64]

# a straight track's axis is a standing row's heading only where it is within this
# (degrees, sign-free) of the heading the vehicle had when it last moved (or will have
# when it moves off): the test of a straight track (a minor axis a tenth of the major)
# lets a queued bus's 190 m track pass with the 12 m of its turn at one end, whose axis
# was 90 degrees off while it stood (the default scene, seed 0, cam-south: 73 % of the
# camera's squared heading error); a noisy straight track's two agree within degrees
STRAIGHT_AGREE_DEG = 30.0
# a smoothed track keeps to its line where its rows are within this of its axis (RMS,
# metres): a vehicle keeping its lane; a turn or a lane change takes it metres off
STRAIGHT_SD_M = 0.5
# and whose ends turn from its line by at most this (degrees: the heading target), so that
# a shorter track must keep closer to its line (a 20 m piece of a 30 m radius turn keeps
# within 0.5 m RMS of its chord; see ``straight_axes_sorted``)
STRAIGHT_BEND_DEG = 3.0
# the farthest an arc lies from its least-squares line, per its length L, where its ends
# turn theta from it: y = x^2 / 2R over [-L/2, L/2] is L^2 / 12R off at its ends, and
# theta = L / 2R, so L theta / 6 (a vehicle standing at both ends puts the line on the
# chord, from which the arc's middle lies L theta / 4: judged stricter, never looser)
BEND_PER_LENGTH = math.radians(STRAIGHT_BEND_DEG) / 6.0


def finite_rows(a: FloatArray) -> NDArray[np.bool_]:
    """Rows (n, k) whose every value is finite (``np.isfinite(a).all(axis=1)``, column
    by column)."""
    a = np.asarray(a)
    out = np.isfinite(a[:, 0])
    for k in range(1, a.shape[1]):
        out &= np.isfinite(a[:, k])
    return out


def segments(sorted_ids: NDArray | pd.Series) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Start and stop indices of runs of equal ids in an id array sorted by id."""
    ids = np.asarray(sorted_ids)
    if len(ids) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    starts = np.concatenate([[0], change]).astype(np.int64)
    stops = np.concatenate([change, [len(ids)]]).astype(np.int64)
    return starts, stops


def _straight_headings(
    codes: NDArray,
    points_en: FloatArray,
    min_move_m: float,
    max_sd_m: float | None = None,
) -> FloatArray:
    """Per track: the principal axis (degrees) of tracks that run straight, else NaN
    (``max_sd_m``: and whose rows keep within it of the axis, RMS)."""
    ok = finite_rows(points_en)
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
    if max_sd_m is not None:
        straight &= minor <= max_sd_m**2
    return np.where(straight, np.degrees(np.pi / 2.0 - theta), np.nan)


def straight_axes_sorted(
    index: TrackIndex, points_en: FloatArray, min_move_m: float = 5.0
) -> tuple[FloatArray, FloatArray]:
    """Per row (sorted by (track, time): ``index``): its track's axis (degrees, sign-free)
    where the track runs straight, its rows keep within ``STRAIGHT_SD_M`` of the axis
    (``_straight_headings``) and none of them farther from its line than an arc whose ends
    turn ``STRAIGHT_BEND_DEG`` from it would lie (``BEND_PER_LENGTH`` of the track's extent
    along the axis), else NaN; and the row's signed distance (metres) from the axis's line
    through the track's mean point. The farthest row, not the RMS, and the extent, not the
    spread: a vehicle that stands at a turn's ends puts most rows on its chord, which an
    RMS would call straight."""
    sc = index.codes
    axis = _straight_headings(sc, points_en, min_move_m, STRAIGHT_SD_M)[sc]
    ok = finite_rows(points_en)
    m = int(sc.max()) + 1 if len(sc) else 0
    cnt = np.bincount(sc[ok], minlength=m).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        me = np.bincount(sc[ok], points_en[ok, 0], m) / cnt
        mn = np.bincount(sc[ok], points_en[ok, 1], m) / cnt
    r = np.radians(axis)
    de, dn = points_en[:, 0] - me[sc], points_en[:, 1] - mn[sc]
    off = de * np.cos(r) - dn * np.sin(r)
    if len(sc):
        along = de * np.sin(r) + dn * np.cos(r)
        starts, _ = segments(sc)
        with np.errstate(invalid="ignore"):
            far = np.fmax.reduceat(np.abs(off), starts)
            extent = np.fmax.reduceat(along, starts) - np.fmin.reduceat(along, starts)
            bent = ~(far <= BEND_PER_LENGTH * extent)
        axis = np.where(bent[sc], np.nan, axis)
    return axis, off


def _flow_headings(
    points: FloatArray,
    heading_deg: FloatArray,
    query: FloatArray,
    cell_m: float,
    *,
    signed: bool = False,
    min_agreement: float = 0.0,
    times: FloatArray | None = None,
    query_times: FloatArray | None = None,
) -> FloatArray:
    """Mean axis (degrees, sign-free) of the ``heading_deg`` rows at ``points`` in the 3 x 3
    grid cells of ``cell_m`` around each ``query`` point; NaN where there are none. The
    grid is anchored on the points themselves, so a shift of the frame (the camera's pole
    offset, another origin) changes nothing. ``signed``: the mean direction instead (of
    the unit vectors, not of the axes), NaN where the mean vector is shorter than
    ``min_agreement`` (1: every row goes the same way; 0: as many each way).
    ``times`` and ``query_times`` (both or neither): only the rows at or before each
    query's time count (causal: what a live system has seen by then), on a grid anchored
    at the frame's origin (anchored on the points, a later row could move every cell)."""
    ok = finite_rows(points) & np.isfinite(heading_deg)
    past = times is not None and query_times is not None
    if past:
        ok &= np.isfinite(times)
    out = np.full(len(query), np.nan)
    if not ok.any():
        return out
    points = np.compress(ok, points, axis=0)  # rows: faster than points[ok]
    anchor = np.zeros(2) if past else np.array([points[:, 0].min(), points[:, 1].min()])
    points -= anchor
    query = query - anchor
    cells = np.floor(points / cell_m).astype(np.int64)
    key = cells[:, 0] * 1_000_003 + cells[:, 1]
    two = np.radians((1.0 if signed else 2.0) * heading_deg[ok])
    q_ok = finite_rows(query)
    qc = np.floor(np.where(q_ok[:, None], query, 0.0) / cell_m).astype(np.int64)
    if past:
        c_tot, s_tot, n_tot = _past_cell_sums(
            key, np.compress(ok, times), two, qc, np.asarray(query_times, dtype=float)
        )
    else:
        uniq, inv = _unique_inverse(key)
        c_sum = np.bincount(inv, np.cos(two), len(uniq))
        s_sum = np.bincount(inv, np.sin(two), len(uniq))
        n_sum = np.bincount(inv, minlength=len(uniq)).astype(float)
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


def _past_cell_sums(
    key: NDArray[np.int64],
    times: FloatArray,
    angle: FloatArray,
    query_cells: NDArray[np.int64],
    query_times: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per query, the sums of cos, sin and the count of the rows (grid cell ``key``,
    ``times``, ``angle`` in radians) in the 3 x 3 cells around its cell (``query_cells``,
    (m, 2)) at or before its time: the rows sorted once by (cell, time), each query's
    rows a prefix of its cells' runs (found by ``searchsorted`` on complex numbers, which
    numpy orders by real part, then imaginary: the cell, then the time), each summed
    over its own cell's rows only."""
    order = np.lexsort((times, key))
    sorted_key = key[order].astype(np.float64)  # exact: |key| < 2^53
    stamp = _complex(sorted_key, times[order])
    # each cell's own running sums (pandas, cell by cell: a prefix is summed from its
    # cell's rows alone, so the rows of other cells, or later ones, change no bit of it)
    runs = pd.DataFrame({"c": np.cos(angle[order]), "s": np.sin(angle[order])})
    runs = runs.groupby(key[order], sort=False).cumsum()
    zero = np.zeros(1)
    cum_c = np.concatenate([zero, runs["c"].to_numpy()])
    cum_s = np.concatenate([zero, runs["s"].to_numpy()])
    m = len(query_cells)
    c_tot, s_tot, n_tot = np.zeros(m), np.zeros(m), np.zeros(m)
    qt = np.where(np.isnan(query_times), -np.inf, query_times)  # no time: nothing before
    for de in (-1, 0, 1):
        for dn in (-1, 0, 1):
            k = ((query_cells[:, 0] + de) * 1_000_003 + (query_cells[:, 1] + dn)).astype(np.float64)
            lo = np.searchsorted(sorted_key, k, side="left")
            hi = np.searchsorted(stamp, _complex(k, qt), side="right")
            hi = np.maximum(hi, lo)
            some = hi > lo
            c_tot += np.where(some, cum_c[hi], 0.0)  # the cell's sum up to its row hi - 1
            s_tot += np.where(some, cum_s[hi], 0.0)
            n_tot += hi - lo
    return c_tot, s_tot, n_tot


def _complex(real: FloatArray, imag: FloatArray) -> NDArray[np.complex128]:
    """real + i imag, infinite parts kept (``1j * -inf`` would make the real part NaN)."""
    out = np.empty(len(real), np.complex128)
    out.real, out.imag = real, imag
    return out


def _unique_inverse(key: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.intp]]:
    """``np.unique(key, return_inverse=True)``, by hashing (only the distinct keys are
    sorted)."""
    codes, first = pd.factorize(key, sort=False)
    uniq = np.asarray(first)
    srt = np.argsort(uniq, kind="stable")
    rank = np.empty(len(srt), np.intp)
    rank[srt] = np.arange(len(srt))
    return uniq[srt], rank[codes]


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
    *,
    times: FloatArray | None = None,
    query_times: FloatArray | None = None,
) -> FloatArray:
    """The direction (degrees, signed) the traffic goes around each query point: the mean
    direction of the rows with a ``heading_deg`` within about ``cell_m``, where they go
    (nearly) one way (their mean unit vector at least ``min_agreement`` long: 0.8 is
    nine rows in ten one way and one the other, or a Gaussian spread of 38 degrees);
    NaN where none is near or the traffic there goes several ways (a two-way road, an
    intersection). ``times``, ``query_times``: only the rows at or before each query's
    time (causal)."""
    return _flow_headings(
        points_en,
        heading_deg,
        query_en,
        cell_m,
        signed=True,
        min_agreement=min_agreement,
        times=times,
        query_times=query_times,
    )


class NearestDirections:
    """The oriented rows (``points_en`` with a ``heading_deg``) for the questions a pass
    asks of them (see ``nearest_directions``): each question builds a k-d tree over the
    rows that lie in the grid cells (``within_m`` wide) around its query points only,
    where every row within ``within_m`` of a query lies (the same answer as a tree over
    all of them, far cheaper where the questions are few: a call's traffic holds
    hundreds of thousands of rows, its questions a few thousand)."""

    def __init__(self, points_en: FloatArray, heading_deg: FloatArray) -> None:
        ok = finite_rows(points_en) & np.isfinite(heading_deg)
        self.points = np.compress(ok, points_en, axis=0)
        # the same cells and tree wherever the frame's origin is
        self.anchor = self.points.min(axis=0) if len(self.points) else np.zeros(2)
        self.points = self.points - self.anchor
        h = np.radians(heading_deg[ok])
        self.cos, self.sin = np.cos(h), np.sin(h)
        self._cells: tuple[float, NDArray] | None = None

    def _near(self, query: FloatArray, within_m: float) -> NDArray[np.intp]:
        """The rows in the 3 x 3 cells of ``within_m`` around the query points."""
        if self._cells is None or self._cells[0] != within_m:
            c = np.floor(self.points / within_m).astype(np.int64)
            self._cells = (within_m, c[:, 0] * 2_000_003 + c[:, 1])
        cq = np.floor(query / within_m).astype(np.int64)
        around = [
            (cq[:, 0] + dx) * 2_000_003 + (cq[:, 1] + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
        ]
        wanted = np.unique(np.concatenate(around))
        return np.flatnonzero(np.isin(self._cells[1], wanted))

    def __call__(
        self,
        query_en: FloatArray,
        groups: NDArray | None = None,
        *,
        rows: int = 50,
        within_m: float = 2.0,
        min_rows: int = 5,
        min_agreement: float = 0.8,
        chunk_rows: int = 1 << 15,
    ) -> FloatArray:
        from scipy.spatial import cKDTree

        out = np.full(len(query_en), np.nan)
        q_ok = finite_rows(query_en)
        if len(self.points) < min_rows or not q_ok.any():
            return out
        q = np.compress(q_ok, query_en, axis=0) - self.anchor
        near = self._near(q, within_m)
        c, s, count = np.zeros(len(q)), np.zeros(len(q)), np.zeros(len(q))
        if len(near):
            tree = cKDTree(self.points[near])
            # as many columns as a tree over all the rows gives (the same sums, bitwise)
            k = min(rows, len(self.points))
            cos, sin = self.cos[near], self.sin[near]
            for a in range(0, len(q), chunk_rows):  # the (queries, k) indices in chunks
                z = slice(a, a + chunk_rows)
                _, idx = tree.query(q[z], k=k, distance_upper_bound=within_m)
                idx = np.asarray(idx).reshape(-1, k)
                hit = idx < len(near)
                safe = np.where(hit, idx, 0)
                c[z] = np.where(hit, cos[safe], 0.0).sum(axis=1)
                s[z] = np.where(hit, sin[safe], 0.0).sum(axis=1)
                count[z] = hit.sum(axis=1)
        at: NDArray | slice = q_ok
        if groups is not None:
            _, inv = np.unique(np.asarray(groups), return_inverse=True)
            c, s, count = (np.bincount(inv[q_ok], x, inv.max() + 1)[inv] for x in (c, s, count))
            at = slice(None)
        length = np.hypot(c, s)
        good = (count >= min_rows) & (length > 1e-9) & (length >= min_agreement * count)
        vals = np.full(len(count), np.nan)
        vals[good] = np.degrees(np.arctan2(s[good], c[good]))
        out[at] = vals
        return out


def nearest_directions(
    points_en: FloatArray,
    heading_deg: FloatArray,
    query_en: FloatArray,
    groups: NDArray | None = None,
    *,
    rows: int = 50,
    within_m: float = 2.0,
    min_rows: int = 5,
    min_agreement: float = 0.8,
) -> FloatArray:
    """The direction (degrees, signed) the nearest rows with a ``heading_deg`` go around
    the query points: the mean direction of the ``rows`` nearest each within
    ``within_m``, pooled over each query point's group (``groups``, e.g. its track:
    one way for all its rows, those without a point too; None: each point alone),
    where there are at least ``min_rows`` of them and their mean unit vector is at least
    ``min_agreement`` long (as ``lane_directions``); NaN elsewhere. Half a lane's width
    keeps the opposite lane of a two-way road out, which the grid cells of
    ``lane_directions`` (metres wide, to hold many vehicles) take in. (A caller asking
    several questions of the same rows builds ``NearestDirections`` once.)"""
    return NearestDirections(points_en, heading_deg)(
        query_en,
        groups,
        rows=rows,
        within_m=within_m,
        min_rows=min_rows,
        min_agreement=min_agreement,
    )


def sort_by_track(codes: NDArray, times: FloatArray) -> NDArray:
    """The order of rows by (track code, time); the identity, found in one pass, for
    rows that are in that order already (as the localiser hands them on)."""
    if len(codes) > 1 and _in_track_order(codes, times):
        return np.arange(len(codes))
    return np.lexsort((times, codes))


def _in_track_order(codes: NDArray, times: FloatArray) -> bool:
    """Whether rows are sorted by (track code, time) already (one pass)."""
    if len(codes) < 2:
        return True
    dc = np.diff(codes)
    return bool((dc >= 0).all() and ((dc > 0) | (np.diff(times) >= 0)).all())


def factorize_ids(track_ids: ArrayLike) -> NDArray[np.intp]:
    """Track codes 0..k-1 numbered by first appearance (``pandas.factorize``'s), in one
    pass for integer ids already sorted (the localiser's rows sorted by track)."""
    ids = np.asarray(track_ids)
    if len(ids) and ids.dtype.kind in "iu" and (ids[1:] >= ids[:-1]).all():
        codes = np.empty(len(ids), np.intp)
        codes[0] = 0
        np.cumsum(ids[1:] != ids[:-1], dtype=np.intp, out=codes[1:])
        return codes
    return np.asarray(pd.factorize(ids)[0], dtype=np.intp)


class TrackIndex:
    """Rows sorted by (track, time): their track codes (0..k-1 in order, as
    ``factorize_ids`` numbers them) and times, and each row's track's first and last
    row (``lo``, ``hi``). The windows of ``window`` and the indices of ``subset`` are
    kept, for callers that ask of the same rows again (the localiser: every heading and
    direction of a call on one index)."""

    def __init__(self, codes: NDArray, times: FloatArray) -> None:
        self.codes = codes
        self.times = times
        starts, stops = segments(codes)
        self.lo = np.repeat(starts, stops - starts)
        self.hi = np.repeat(stops - 1, stops - starts)
        self._windows: dict[float, tuple[NDArray, NDArray]] = {}
        self._subsets: dict[bytes, TrackIndex] = {}

    def __len__(self) -> int:
        return len(self.codes)

    def window(self, half_s: float) -> tuple[NDArray, NDArray]:
        """``_window`` of these rows (kept)."""
        if half_s not in self._windows:
            self._windows[half_s] = _window(self.codes, self.times, half_s)
        return self._windows[half_s]

    def subset(self, rows: NDArray[np.bool_]) -> TrackIndex:
        """The index of the ``rows`` (a mask) alone, its tracks numbered again (kept)."""
        key = np.packbits(rows).tobytes()
        if key not in self._subsets:
            self._subsets[key] = TrackIndex(factorize_ids(self.codes[rows]), self.times[rows])
        return self._subsets[key]


class TrackRows:
    """Rows in any order (a caller's) with their track ids and times: their order by
    (track, time) (None where they are in it already) and the ``TrackIndex`` of the
    sorted rows. Its methods take and give values in the caller's order."""

    def __init__(self, track_ids: ArrayLike, times: ArrayLike) -> None:
        t = np.asarray(times, dtype=float)
        codes = factorize_ids(track_ids)  # hashing: strings sort slowly
        self.codes, self.times = codes, t
        if _in_track_order(codes, t):
            self.order: NDArray | None = None
            self.index = TrackIndex(codes, t)
        else:
            self.order = np.lexsort((t, codes))
            self.back = np.empty(len(codes), np.intp)  # the rows' places in that order
            self.back[self.order] = np.arange(len(codes))
            self.index = TrackIndex(codes[self.order], t[self.order])
        self._subsets: dict[bytes, TrackRows] = {}

    def __len__(self) -> int:
        return len(self.codes)

    def sort(self, values: ArrayLike) -> NDArray:
        """``values`` (per row, the caller's order) in the sorted order."""
        values = np.asarray(values)
        return values if self.order is None else np.take(values, self.order, axis=0)

    def unsort(self, values: NDArray) -> NDArray:
        """Sorted ``values`` back in the caller's order."""
        return values if self.order is None else np.take(values, self.back, axis=0)

    def headings(self, points_en: FloatArray, default_deg: float, **options: Any) -> FloatArray:
        """``track_headings`` of these rows (``noise_m``, per row, in their order too)."""
        sp = self.sort(points_en)
        if options.get("noise_m") is not None:  # one per row, or one for all
            noise = np.broadcast_to(np.asarray(options["noise_m"], dtype=float), (len(self),))
            options["noise_m"] = self.sort(noise)
        return self.unsort(track_headings_sorted(self.index, sp, default_deg, **options))

    def straight(self, points_en: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``straight_axes_sorted`` of these rows."""
        sp = self.sort(np.asarray(points_en, dtype=float))
        axis, off = straight_axes_sorted(self.index, sp)
        return self.unsort(axis), self.unsort(off)

    def directions(self, points_en: FloatArray, **options: Any) -> FloatArray:
        """``travel_directions`` of these rows."""
        sp = self.sort(np.asarray(points_en, dtype=float))
        return self.unsort(travel_directions_sorted(self.index, sp, **options))

    def fill_forward(self, values: ArrayLike, *, backward: bool = True) -> FloatArray:
        """``fill_forward`` of these rows."""
        v = self.sort(np.asarray(values, dtype=float))
        return self.unsort(fill_forward_sorted(self.index, v, backward))

    def near_reliable(
        self, reliable: NDArray[np.bool_], within_s: float, *, after: bool = True
    ) -> NDArray[np.bool_]:
        """``near_reliable`` of these rows."""
        good = self.sort(np.asarray(reliable, dtype=bool))
        return self.unsort(near_reliable_sorted(self.index, good, within_s, after))

    def bridge(
        self, points_en: FloatArray, reliable: NDArray[np.bool_], **options: Any
    ) -> FloatArray:
        """``bridge_weak_rows`` of these rows."""
        sp = self.sort(np.asarray(points_en, dtype=float))
        good = self.sort(np.asarray(reliable, dtype=bool))
        return self.unsort(bridge_weak_rows_sorted(self.index, sp, good, **options))

    def subset(self, rows: NDArray[np.bool_]) -> TrackRows:
        """The ``rows`` (a mask) alone, their tracks numbered again (kept)."""
        if self.order is None:
            sub = TrackRows.__new__(TrackRows)
            sub.index = self.index.subset(rows)
            sub.codes, sub.times, sub.order = sub.index.codes, sub.index.times, None
            sub._subsets = {}
            return sub
        key = np.packbits(rows).tobytes()
        if key not in self._subsets:
            self._subsets[key] = TrackRows(self.codes[rows], self.times[rows])
        return self._subsets[key]


def _window(codes: NDArray, t: FloatArray, half_s: float) -> tuple[NDArray, NDArray]:
    """First and last index of the rows of each row's own track within ``half_s`` of it
    (rows sorted by (track, time), a NaN time last): exact, on complex keys (track, time)
    that numpy orders by track, then time (a float key of track * 1e7 + time rounded the
    times of later tracks, so a window's end depended on the track's number, that is on
    the other tracks, and a NaN time or a span over 1e7 s mixed tracks)."""
    tt = np.where(np.isnan(t), np.inf, t)
    c = np.asarray(codes, dtype=np.float64)
    key = _complex(c, tt)
    ahead = np.searchsorted(key, _complex(c, tt + half_s), side="right") - 1
    behind = np.searchsorted(key, _complex(c, tt - half_s), side="left")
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
    return TrackRows(track_ids, times).fill_forward(values, backward=backward)


def fill_forward_sorted(index: TrackIndex, values: FloatArray, backward: bool) -> FloatArray:
    """``fill_forward`` of rows sorted by (track, time) (``index``), in that order."""
    prev, has_prev, nxt, has_next = _nearest_valid(np.isfinite(values), index.lo, index.hi)
    out = np.full(len(values), np.nan)
    out[has_prev] = values[prev[has_prev]]
    if backward:
        use_next = ~has_prev & has_next
        out[use_next] = values[nxt[use_next]]
    return out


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
    return TrackRows(track_ids, times).near_reliable(reliable, within_s, after=after)


def near_reliable_sorted(
    index: TrackIndex, reliable: NDArray[np.bool_], within_s: float, after: bool
) -> NDArray[np.bool_]:
    """``near_reliable`` of rows sorted by (track, time) (``index``), in that order."""
    st = index.times
    prev, has_prev, nxt, has_next = _nearest_valid(reliable, index.lo, index.hi)
    near = has_prev & (st - st[prev] <= within_s)
    if after:
        near |= has_next & (st[nxt] - st <= within_s)
    return near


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
    return TrackRows(track_ids, times).directions(
        points_en, half_window_s=half_window_s, min_move_m=min_move_m, causal=causal
    )


def _displacement(
    index: TrackIndex, points_en: FloatArray, half_window_s: float, causal: bool
) -> FloatArray:
    """Each row's displacement (n, 2) along its track between the rows ``half_window_s``
    before and after it (``causal``: from the row two half windows before to it), rows
    sorted by (track, time) (``index``)."""
    behind, ahead = index.window((2.0 if causal else 1.0) * half_window_s)
    d = np.take(points_en, behind, axis=0)  # rows: faster than points_en[behind]
    if causal:
        np.subtract(points_en, d, out=d)
    else:
        np.subtract(np.take(points_en, ahead, axis=0), d, out=d)
    return d


# a causal heading's chord: at least this long, and this many times the 1-sigma of the
# two positions' difference (an angle of at most 1/CHORD_SIGMAS radian, ~10 degrees)
CHORD_MIN_M = 2.0
CHORD_SIGMAS = 6.0


def _past_chord(
    index: TrackIndex, points_en: FloatArray, back_s: float, noise_m: FloatArray | None
) -> FloatArray:
    """Each row's displacement (n, 2) from the latest earlier row of its track within
    ``back_s`` that lies at least ``CHORD_MIN_M`` and ``CHORD_SIGMAS`` times the two
    rows' noise (``noise_m``, 1-sigma per row; none: the length alone) away; NaN where
    none does (rows sorted by (track, time), ``index``). Only rows before: causal."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    n = len(points_en)
    out = np.full((n, 2), np.nan)
    behind, _ = index.window(back_s)
    idx = np.arange(n)
    todo = np.flatnonzero(idx - behind >= 1)
    if len(todo) == 0:
        return out
    # a row whose look-back lies within a box smaller than the chord it needs has none
    # (a standing or slow vehicle: without this it would be visited once per row of its
    # look-back): the box of the last w rows (w its longest look-back; rows of the track
    # before, or of another, only widen it), scipy's running extremes
    w = int((idx - behind).max()) + 1
    span = np.zeros(n)
    for k in (0, 1):
        col = np.ascontiguousarray(points_en[:, k])
        hi = maximum_filter1d(col, w, origin=(w - 1) // 2, mode="nearest")
        lo = minimum_filter1d(col, w, origin=(w - 1) // 2, mode="nearest")
        span += (hi - lo) ** 2
    least = np.full(n, CHORD_MIN_M)
    if noise_m is not None:
        least = np.fmax(least, CHORD_SIGMAS * noise_m)
    with np.errstate(invalid="ignore"):
        todo = todo[~(np.sqrt(span[todo]) < least[todo])]
    lag = 1
    while len(todo):
        j = todo - lag
        dv = points_en[todo] - points_en[j]
        need = np.full(len(todo), CHORD_MIN_M)
        if noise_m is not None:
            need = np.fmax(need, CHORD_SIGMAS * np.hypot(noise_m[todo], noise_m[j]))
        with np.errstate(invalid="ignore"):
            hit = np.hypot(dv[:, 0], dv[:, 1]) >= need
        out[todo[hit]] = dv[hit]
        lag += 1
        todo = todo[~hit & (todo - behind[todo] >= lag)]
    return out


def travel_directions_sorted(
    index: TrackIndex,
    points_en: FloatArray,
    *,
    half_window_s: float = 1.5,
    min_move_m: float = 5.0,
    causal: bool = False,
) -> FloatArray:
    """``travel_directions`` of rows sorted by (track, time) (``index``), in that
    order."""
    d = _displacement(index, points_en, half_window_s, causal)
    with np.errstate(invalid="ignore"):
        moved = np.hypot(d[:, 0], d[:, 1]) >= min_move_m
    return np.where(moved, np.degrees(np.arctan2(d[:, 0], d[:, 1])), np.nan)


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
    noise_m: ArrayLike | None = None,
) -> FloatArray:
    """Direction of travel per row from the track's local motion on the road (vectorised).

    The displacement between the rows ``half_window_s`` before and after (clamped to the
    track); where the vehicle moved less than ``min_move_m`` in that window, the principal
    axis of the track if it runs straight and agrees (within ``STRAIGHT_AGREE_DEG``) with
    the heading of the nearest row in time where it moved, else that heading; for a
    track that never moves, the mean axis of travel of the moving rows within about
    ``flow_cell_m`` (the lane it stands in), and where nothing moved nearby
    ``default_deg`` (the camera heading: vehicles seen by a roadside camera mostly
    travel along its view). The sign is irrelevant to the footprint model, so no attempt
    is made to orient it. ``causal``: from the rows before only: the displacement from
    the latest row within the last two half windows that lies ``CHORD_MIN_M`` and
    ``CHORD_SIGMAS`` times the rows' ``noise_m`` (1-sigma per row, optional) away (the
    way it came, over the shortest chord the noise allows), else the heading the vehicle
    last moved with, else the lane's axis from the rows at or before the row's time; no
    track axis.
    """
    return TrackRows(track_ids, times).headings(
        points_en,
        default_deg,
        half_window_s=half_window_s,
        min_move_m=min_move_m,
        flow_cell_m=flow_cell_m,
        causal=causal,
        noise_m=noise_m,
    )


def track_headings_sorted(
    index: TrackIndex,
    points_en: FloatArray,
    default_deg: float,
    *,
    half_window_s: float = 1.5,
    min_move_m: float = 5.0,
    flow_cell_m: float = 4.0,
    causal: bool = False,
    noise_m: FloatArray | None = None,
) -> FloatArray:
    """``track_headings`` of rows sorted by (track, time) (``index``), in that order."""
    sp, sc = points_en, index.codes
    if causal:
        # the way it came: from the latest earlier row far enough back to tell (a chord
        # of a turn lags by half the turn it spans: the shortest sure one)
        d = _past_chord(index, sp, 2.0 * half_window_s, noise_m)
        local = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
        moved = np.isfinite(local)
    else:
        d = _displacement(index, sp, half_window_s, False)
        local = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
        moved = (np.hypot(d[:, 0], d[:, 1]) >= min_move_m) & np.isfinite(local)
    # a standing vehicle keeps the heading it had when it last moved (or will have when
    # it moves off): queued vehicles stand along their lane, whatever they do later
    if causal:
        prev, has_prev, _, _ = _nearest_valid(moved, index.lo, index.hi)
        filled = np.where(has_prev, local[prev], np.nan)
        standing = filled
    else:
        filled = _fill_within(np.where(moved, local, np.nan), index.lo, index.hi)
        straight = _straight_headings(sc, sp, min_move_m)[sc]
        with np.errstate(invalid="ignore"):
            bent = np.isfinite(filled) & (
                np.abs(np.sin(np.radians(straight - filled)))
                > np.sin(np.radians(STRAIGHT_AGREE_DEG))
            )
        straight = np.where(bent, np.nan, straight)
        standing = np.where(np.isfinite(straight), straight, filled)
    best = np.where(moved, local, standing)
    # a track that never moves (a parked or queued vehicle seen only while it stands)
    # stands in a lane: take the way the other vehicles drive there
    alone = ~np.isfinite(best)
    if alone.any() and moved.any():
        # causal: the traffic seen there by then (a live row cannot read later ones)
        best[alone] = _flow_headings(
            np.compress(moved, sp, axis=0),
            local[moved],
            np.compress(alone, sp, axis=0),
            flow_cell_m,
            times=index.times[moved] if causal else None,
            query_times=index.times[alone] if causal else None,
        )
    return np.where(np.isfinite(best), best, float(default_deg))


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
    return TrackRows(track_ids, times).bridge(
        points_en,
        reliable,
        max_interp_s=max_interp_s,
        max_extrap_s=max_extrap_s,
        velocity_window_s=velocity_window_s,
    )


def bridge_weak_rows_sorted(
    index: TrackIndex,
    points_en: FloatArray,
    reliable: NDArray[np.bool_],
    *,
    max_interp_s: float = 2.0,
    max_extrap_s: float = 1.0,
    velocity_window_s: float = 0.5,
) -> FloatArray:
    """``bridge_weak_rows`` of rows sorted by (track, time) (``index``), in that order."""
    out = np.array(points_en, dtype=float, copy=True)
    good = np.asarray(reliable, dtype=bool) & finite_rows(out)
    if good.all() or not good.any():
        return out
    return _bridge_sorted(index, out, good, max_interp_s, max_extrap_s, velocity_window_s)


def _bridge_sorted(
    index: TrackIndex,
    sp: FloatArray,
    sg: NDArray[np.bool_],
    max_interp_s: float,
    max_extrap_s: float,
    velocity_window_s: float,
) -> FloatArray:
    """The bridged positions of sorted rows (some reliable, some not)."""
    sc, st = index.codes, index.times
    p_i, has_prev, n_i, has_next = _nearest_valid(sg, index.lo, index.hi)
    has_prev &= st - st[p_i] <= max_interp_s
    has_next &= st[n_i] - st <= max_interp_s
    # velocity of each reliable row from the reliable rows of its track around it
    g_idx = np.flatnonzero(sg)
    gt, gp = st[g_idx], np.take(sp, g_idx, axis=0)
    behind, ahead = _window(sc[g_idx], gt, velocity_window_s)
    dt = gt[ahead] - gt[behind]
    vel = np.full((len(sc), 2), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        step = np.take(gp, ahead, axis=0) - np.take(gp, behind, axis=0)
        vel[g_idx] = np.where((dt > 0.2)[:, None], step / dt[:, None], np.nan)
    fix = ~sg
    both = fix & has_prev & has_next
    w = np.where(both, (st - st[p_i]) / np.maximum(st[n_i] - st[p_i], 1e-9), 0.0)[:, None]
    sp_p, sp_n = np.take(sp, p_i, axis=0), np.take(sp, n_i, axis=0)
    inter = sp_p + w * (sp_n - sp_p)
    back = sp_p + np.take(vel, p_i, axis=0) * (st - st[p_i])[:, None]
    fwd = sp_n + np.take(vel, n_i, axis=0) * (st - st[n_i])[:, None]
    only_prev = fix & has_prev & ~has_next & (st - st[p_i] <= max_extrap_s)
    only_next = fix & has_next & ~has_prev & (st[n_i] - st <= max_extrap_s)
    new = sp.copy()
    new[both] = inter[both]
    new[only_prev] = back[only_prev]
    new[only_next] = fwd[only_next]
    return np.where(np.isfinite(new), new, sp)
