"""Coarse global search of a camera's start values (roadsync method).

Scores a camera by how well its footprint centres land on reference positions at the
same time: the mean distance from each sampled camera box to the nearest reference
object in the same time bucket, truncated at ``tau_m``. No association is needed, so the
search works when the heading, pitch or field of view are unknown. Hierarchical: heading
and pitch first, then field of view and height, then a finer pass.

Clutter (parked vehicles, far fragments, false positives) would dominate such a score,
so it is taken only on boxes of tracks that move in the image, at times when the
reference sees some vehicle, and not tiny; starts are "distinct" by how far apart they
put the image (pixels), not by degrees, and the site's own values are always a start.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.camera import PinholeCamera, ideal_boxes
from roadsync.io.site import CameraEntry
from roadsync.localize import PRIOR_COLUMNS, footprint_centres, with_size_prior
from roadsync.localize.footprint import footprint_centres_many
from roadsync.sync.association import _bucket_grid, scaled_distance
from roadsync.sync.common import StartValues, camera_from
from roadsync.sync.config import SyncConfig
from roadsync.sync.sampling import track_motion

__all__ = ["coarse_search", "estimate_narrowing", "search_rows"]


def search_rows(rows: pd.DataFrame, image_height: int, min_move: float = 0.5) -> pd.DataFrame:
    """The rows the search scores: tracks whose box moves in the image by at least
    ``min_move`` of its own height over the track, and boxes at least 1 % of the image
    height tall (a parked car, a standing fragment near the horizon or a false positive
    that never moves matches a reference vehicle by chance whatever the camera)."""
    if rows.empty:
        return rows
    b = rows[["x1", "y1", "x2", "y2"]].to_numpy(float)
    _, codes, moves, heights = track_motion(rows["track_id"].to_numpy(), b)
    moving = np.append(moves >= min_move * heights, False)  # code -1: no track
    keep = moving[codes] & (b[:, 3] - b[:, 1] >= 0.01 * image_height)
    return rows[keep]


# boxes (cameras x samples) localised in one pass
BATCH_ROWS = 16384
# a sparse reference's vehicle is followed by a camera track over this many samples
SPARSE_MIN_COMMON = 3


class _Scorer:
    def __init__(
        self,
        entry: CameraEntry,
        rows: pd.DataFrame,
        ref_local: pd.DataFrame,
        tau_m: float,
        range_scale_m: float,
        max_range_scale: float = np.inf,
        grid: tuple | None = None,
        sparse: bool = False,
    ) -> None:
        self.range_scale_m = range_scale_m
        self.max_range_scale = max_range_scale
        t0, step, self.pe, self.pn, pid, _, _, _ = (
            grid if grid is not None else _bucket_grid(ref_local)
        )
        b = np.rint((rows["timestamp"].to_numpy(float) - t0) / step).astype(np.int64)
        ok = (b >= 0) & (b < self.pe.shape[0])
        # only times when the reference sees some vehicle: elsewhere every camera scores
        # the cap, which dilutes the differences that matter
        ok[ok] &= np.isfinite(self.pe[b[ok]]).any(axis=1)
        self.b = b[ok]
        # the reference positions each box could match, gathered once for every score
        # (slot by box, so that the nearest is a reduction along whole rows)
        self.ref_e = np.ascontiguousarray(self.pe[self.b].T)
        self.ref_n = np.ascontiguousarray(self.pn[self.b].T)
        self.boxes = rows[["x1", "y1", "x2", "y2"]].to_numpy(float)[ok]
        self.ideal = ideal_boxes(camera_from(entry, 40.0, 0.0, 10.0, 0.0, 8.0), self.boxes)
        sizes = with_size_prior(rows)[list(PRIOR_COLUMNS)].to_numpy(float)[ok]
        self.size = (sizes[:, 0], sizes[:, 1], sizes[:, 2])
        self.entry = entry
        self.tau = tau_m
        self.sparse = sparse
        if sparse:  # which reference track each (slot, box) is, which camera track each box
            ref_of = pid[self.b].T  # slots x boxes, -1 where the slot is empty
            cams = pd.factorize(rows["track_id"].to_numpy()[ok])[0]
            self.pair_at = np.nonzero(ref_of >= 0)
            n_cam = int(cams.max()) + 1 if len(cams) else 1
            key = ref_of[self.pair_at] * n_cam + cams[self.pair_at[1]]
            self.pair_key, self.pair_inv = np.unique(key, return_inverse=True)
            self.pair_ref = self.pair_key // n_cam
            self.n_ref = int(ref_of.max()) + 1 if ref_of.size else 0
            counts = np.bincount(self.pair_inv, minlength=len(self.pair_key))
            self.pair_ok = counts >= SPARSE_MIN_COMMON
            self.pair_n = np.maximum(counts, 1)

    def camera(
        self, heading: float, pitch: float, vfov: float, height: float, roll: float
    ) -> PinholeCamera:
        return camera_from(self.entry, vfov, heading, pitch, roll, height)

    def score(self, cam: PinholeCamera) -> float:
        if len(self.b) == 0:
            return float("inf")
        en = footprint_centres(cam, self.boxes, cam.heading_deg, *self.size, ideal_px=self.ideal)
        return self._capped_mean(en, cam)

    def scores(self, cams: list[PinholeCamera]) -> list[float]:
        """``score`` of each camera, the footprints of all of them in one pass where the
        cameras allow it (see ``footprint_centres_many``), the distances camera by
        camera."""
        if len(self.b) == 0:
            return [float("inf")] * len(cams)
        per_pass = max(1, BATCH_ROWS // len(self.boxes))  # cameras a pass
        if len(cams) > per_pass:
            return [
                x
                for a in range(0, len(cams), per_pass)
                for x in self.scores(cams[a : a + per_pass])
            ]
        en = footprint_centres_many(cams, self.boxes, *self.size, ideal_px=self.ideal)
        if en is None:
            return [self.score(c) for c in cams]
        # the distances camera by camera: a grid of one camera's boxes stays in the cache
        return [self._capped_mean(e, c) for c, e in zip(cams, en, strict=True)]

    def _capped_mean(self, en: NDArray, cam: PinholeCamera) -> float:
        """The mean distance of each box (``en``, the footprints) to its nearest reference
        vehicle, capped at tau (a sparse reference: ``_reference_mean``)."""
        d = scaled_distance(
            self.ref_e,
            self.ref_n,
            np.ascontiguousarray(en[:, 0])[None, :],  # a contiguous row broadcasts faster
            np.ascontiguousarray(en[:, 1])[None, :],
            (cam.east_m, cam.north_m),
            self.range_scale_m,
            self.max_range_scale,
        )
        return self._reference_mean(d) if self.sparse else self._box_mean(d)

    def _box_mean(self, d: NDArray) -> float:
        """The mean over the boxes of the distance to the nearest reference vehicle
        (``d``: slots x boxes), capped at tau."""
        with np.errstate(invalid="ignore"):
            best = np.fmin.reduce(d, axis=0)  # NaN (an empty slot) is no reference
        best = np.where(np.isnan(best), np.inf, best)
        return float(np.mean(np.minimum(best, self.tau)))

    def _reference_mean(self, d: NDArray) -> float:
        """For a reference of a few vehicles among unreported traffic (probe vehicles):
        the mean over the reference's vehicles of how well the best camera track
        follows each (its boxes' mean distance to that vehicle, capped at tau, over at
        least ``SPARSE_MIN_COMMON`` samples in common; tau for a vehicle no track
        follows). The unreported traffic, most of the camera's boxes, has no say: the
        box-side mean rewards a camera that gathers every box near the one probe. Where
        no track follows any vehicle, tau plus the box-side mean (such cameras rank
        after every camera that explains a vehicle, and among themselves as a LiDAR's
        would)."""
        if self.n_ref == 0:
            return float("inf")
        dist = np.nan_to_num(d[self.pair_at], nan=self.tau, posinf=self.tau)
        dist = np.minimum(dist, self.tau)
        mean = np.bincount(self.pair_inv, weights=dist, minlength=len(self.pair_key))
        mean = np.where(self.pair_ok, mean / self.pair_n, self.tau)
        per_ref = np.full(self.n_ref, self.tau)
        np.minimum.at(per_ref, self.pair_ref, mean)
        seen = np.zeros(self.n_ref, bool)
        seen[self.pair_ref] = True  # a vehicle the camera's sampled times overlap
        score = float(np.mean(per_ref[seen]))
        if score < self.tau:
            return score
        # no track follows any reference vehicle (a probe crossing the view in a few
        # seconds): the box-side mean orders these cameras, after any that one follows
        return self.tau + self._box_mean(d)


def _grid(centre: float | None, known: list[float], unknown: list[float]) -> list[float]:
    return unknown if centre is None else [centre + k for k in known]


def coarse_search(
    entry: CameraEntry,
    rows: pd.DataFrame,
    ref_local: pd.DataFrame,
    sv: StartValues,
    heading_deg: float | None,
    cfg: SyncConfig,
    tau_m: float = 8.0,
    n_candidates: int = 3,
    grid: tuple | None = None,
    narrow: frozenset[str] = frozenset(),
) -> tuple[list[PinholeCamera], dict[str, Any]]:
    """Start cameras on a coarse grid around what is known, best first: the best grid
    point, then the best ones that differ clearly from those already taken, then the
    site file's values as they are. ``grid``: ``association._bucket_grid(ref_local)``,
    when the caller keeps it. ``narrow``: start values of ``sv`` that are estimates
    (``estimate_narrowing``) and centre the grid as a site value would; the caller
    verifies what such a search finds (see ``sync_camera_roadsync``)."""
    sc = _Scorer(
        entry,
        rows,
        ref_local,
        tau_m,
        cfg.range_scale_m,
        cfg.max_range_scale,
        grid,
        sparse=cfg.reference_sparse,
    )
    src = sv.source
    # the grid narrows around what the site file (or a lab calibration) says, and
    # around the estimates in ``narrow`` when the caller asks; such a search alone is
    # not trusted: on the default scene, seed 1, without initial: values, traffic
    # estimates 30 degrees off in vfov narrowed the grid of two cameras into a wrong
    # basin (14 and 19 m, degraded, against 0.21-0.23 m from nothing), so the caller
    # keeps it only when its solve is clearly good (there: both rejected)
    given = {n for n, v in src.items() if v in ("site", "intrinsics")} | set(narrow)
    pitch_c = sv.pitch_deg if "pitch_deg" in given else None
    vfov_c = sv.vfov_deg if "vfov_deg" in given else None
    vfov_known = src.get("vfov_deg") == "intrinsics"
    height_c = sv.height_m if "height_m" in given else None
    # angular steps follow the field of view (a twelfth of it): 1 degree is 25 px with a
    # 40-degree lens, 140 px with an 8-degree one, 270 px with a 4-degree one
    step = float(np.clip((vfov_c or cfg.default_vfov_deg) / 12.0, 0.2, 1.5))
    span = np.arange(-3.0, 3.0 + 1e-9, step)
    headings = _grid(heading_deg, [-8, -4, 0, 4, 8], list(np.arange(0.0, 360.0, 6.0)))
    pitches = _grid(pitch_c, list(span), list(np.arange(3.0, 45.0, 3.0)))
    vfovs = [
        v
        for v in _grid(
            vfov_c,
            [0.0] if vfov_known else [-0.15 * (vfov_c or 0), 0, 0.15 * (vfov_c or 0)],
            [6.0, 10.0, 15.0, 22.0, 30.0, 40.0, 55.0, 75.0],
        )
        if v > 1
    ]
    heights = _grid(height_c, [-1, 0, 1], [5.0, 7.0, 9.0, 12.0, 16.0])
    roll = sv.roll_deg
    v0 = vfov_c or cfg.default_vfov_deg
    h0 = height_c or cfg.default_height_m
    best = (np.inf, (headings[0], pitches[0], v0, h0))
    evaluated = 0
    seen: list[tuple[float, tuple[float, float, float, float]]] = []

    def score_all(points: list[tuple[float, float, float, float]]) -> list[float]:
        nonlocal evaluated
        evaluated += len(points)
        return sc.scores([sc.camera(h, p, v, hh, roll) for h, p, v, hh in points])

    # 1) heading x pitch at the start field of view and height
    points = [(h, p, v0, h0) for h, p in itertools.product(headings, pitches)]
    for s, pt in zip(score_all(points), points, strict=True):
        seen.append((s, pt))
        if s < best[0]:
            best = (s, pt)
    # 2) field of view x height x pitch near the best
    h_b, p_b, _, _ = best[1]
    points = [
        (h_b, p_b + dp, v, hh)
        for v, hh, dp in itertools.product(vfovs, heights, (-2 * step, 0.0, 2 * step))
    ]
    for s, pt in zip(score_all(points), points, strict=True):
        seen.append((s, pt))
        if s < best[0]:
            best = (s, pt)
    # 3) a finer pass over heading and pitch
    h_b, p_b, v_b, hh_b = best[1]
    points = [
        (h_b + dh, p_b + dp, v_b, hh_b)
        for dh, dp in itertools.product(
            (-2.0, -1.0, 0.0, 1.0, 2.0), (-step, -step / 2, 0.0, step / 2, step)
        )
    ]
    for s, pt in zip(score_all(points), points, strict=True):
        if s < best[0]:
            best = (s, pt)
    h_b, p_b, v_b, hh_b = best[1]
    focal = sc.camera(h_b, p_b, v_b, hh_b, roll).fy
    chosen = [best[1]]
    # the start values (the site's, else the estimates') are always a start (second:
    # the search's best may be clutter's), unless they put the image within a few
    # pixels of the best
    site = (heading_deg if heading_deg is not None else h_b, sv.pitch_deg, sv.vfov_deg, sv.height_m)
    site_start = 0
    if _distinct(site, best[1], focal, entry.height, min_px=2.0):
        chosen.append(site)
        site_start = 1
    for _, cand in sorted(seen, key=lambda x: x[0]):
        if len(chosen) >= n_candidates + 1:
            break
        if all(_distinct(cand, c, focal, entry.height) for c in chosen):
            chosen.append(cand)
    starts = [sc.camera(h, p, v, hh, roll) for h, p, v, hh in chosen]
    summary = {
        "score_m": best[0],
        "evaluated": evaluated,
        "heading_deg": h_b % 360.0,
        "pitch_deg": p_b,
        "vfov_deg": v_b,
        "height_m": hh_b,
        "samples": len(sc.b),
        "candidates": len(starts),
        "site_start": site_start,  # which start holds the site's own values
    }
    return starts, summary


def estimate_narrowing(sv: StartValues) -> frozenset[str]:
    """The start values (pitch, vfov, height) that are estimates fused from sources with
    a sigma (traffic, geometric; ``sv.priors``) and so centre the coarse search's grid
    as a site value would (pitch +-3 degrees, vfov +-15 %, height +-1 m). Their sigmas
    do not choose: the traffic's are honest but wide (vfov 1-sigma up to about 30
    degrees on the generated intersections), so requiring them to fit the grid's reach
    would narrow few cameras; what the narrowed search finds is verified by its solve
    instead (``sync_camera_roadsync``). The network's values, without a sigma, never
    narrow."""
    return frozenset(n for n in ("pitch_deg", "vfov_deg", "height_m") if n in sv.priors)


def _distinct(
    a: tuple[float, ...],
    b: tuple[float, ...],
    focal_px: float,
    image_height: int,
    min_px: float | None = None,
) -> bool:
    """Two start points (heading, pitch, vfov, height) put the image clearly apart: by
    more than ``min_px`` pixels (default 5 % of the image height) through the heading,
    the pitch or the zoom at the image's edge, or by more than 10 % in height (which
    moves the ground as a scale, whatever the lens)."""
    limit = 0.05 * image_height if min_px is None else min_px
    dh = abs((a[0] - b[0] + 180.0) % 360.0 - 180.0)
    px = focal_px * np.radians(max(dh, abs(a[1] - b[1])))
    zoom = 0.5 * image_height * abs(np.tan(np.radians(a[2] / 2)) / np.tan(np.radians(b[2] / 2)) - 1)
    return bool(px > limit or zoom > limit or abs(a[3] / b[3] - 1.0) > 0.1)
