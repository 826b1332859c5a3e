"""Coarse search of a sensor's heading and position: no start heading is needed.

For each heading on a grid (and a few clock offsets) every sampled sensor row, turned by
that heading, votes for the translations that would put it on a reference position of the
same instant; a histogram of the votes (``search_bin_m`` bins within ``search_radius_m``
of the installer's position) peaks where many rows of many vehicles agree. The best
distinct heading peaks are the starts of the full fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.ndimage import uniform_filter

from roadsync.sensors.config import SensorConfig
from roadsync.sensors.data import SensorData, apparent_table
from roadsync.sensors.model import SensorPose
from roadsync.sync.association import bucket_values

__all__ = ["SearchPeak", "coarse_search"]

_CHUNK = 24  # headings per histogram call (memory: chunk x rows x slots)


@dataclass(frozen=True)
class SearchPeak:
    """A start for the fit and its votes (rows agreeing within a 3x3-bin window)."""

    pose: SensorPose
    votes: float


def _spread(n: int, cap: int) -> NDArray[np.int64]:
    return np.unique(np.linspace(0, n - 1, min(n, cap)).round().astype(np.int64))


def _grid_times(ref_local: pd.DataFrame) -> tuple[float, float]:
    """t0 and step of :func:`bucket_values`' time buckets (the reference's rate)."""
    t = ref_local["timestamp"].to_numpy(float)
    codes = pd.factorize(ref_local["track_id"], sort=True)[0]
    order = np.lexsort((t, codes))
    dt = np.diff(t[order])
    steps = dt[(np.diff(codes[order]) == 0) & (dt > 1e-6)]
    return float(t.min()), float(np.median(steps)) if len(steps) else 0.1


def _votes(xy: NDArray, re_: NDArray, rn: NDArray, headings: NDArray, cfg: SensorConfig) -> NDArray:
    """Smoothed vote histograms (headings, bins, bins) of translations east, north."""
    radius, size = cfg.search_radius_m, cfg.search_bin_m
    nb = math.ceil(2 * radius / size) + 1
    out = np.zeros((len(headings), nb, nb))
    for a in range(0, len(headings), _CHUNK):
        h = headings[a : a + _CHUNK, None, None]
        x, y = xy[None, :, 0:1], xy[None, :, 1:2]
        te = re_[None] - (x * np.sin(h) - y * np.cos(h))
        tn = rn[None] - (x * np.cos(h) + y * np.sin(h))
        with np.errstate(invalid="ignore"):
            ok = (np.abs(te) < radius) & (np.abs(tn) < radius)
        ie = ((te[ok] + radius) / size).astype(np.int64)
        jn = ((tn[ok] + radius) / size).astype(np.int64)
        k = np.broadcast_to(np.arange(h.shape[0])[:, None, None], ok.shape)[ok]
        flat = np.bincount((k * nb + ie) * nb + jn, minlength=h.shape[0] * nb * nb)
        out[a : a + h.shape[0]] = flat.reshape(h.shape[0], nb, nb)
    return np.asarray(uniform_filter(out, size=(1, 3, 3), mode="constant")) * 9.0


def coarse_search(
    data: SensorData, ref_local: pd.DataFrame, start_en: tuple[float, float], cfg: SensorConfig
) -> list[SearchPeak]:
    """The best distinct heading peaks (at most ``search_candidates``), best first."""
    if len(data.t_s) == 0 or ref_local.empty:
        return []
    order = np.argsort(data.t_s, kind="stable")
    rows = order[_spread(len(order), cfg.search_rows)]
    t0, step = _grid_times(ref_local)
    ref_local = apparent_table(ref_local, data.kind, start_en, cfg)
    pe = bucket_values(ref_local, "east_m") - start_en[0]
    pn = bucket_values(ref_local, "north_m") - start_en[1]
    headings = np.radians(np.arange(0.0, 360.0, cfg.search_heading_step_deg))
    radius, size = cfg.search_radius_m, cfg.search_bin_m
    best = np.zeros(len(headings))
    pose_of: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)] * len(headings)
    for offset in cfg.search_offsets_s:
        b = np.rint((data.t_s[rows] - offset - t0) / step).astype(np.int64)
        inside = (b >= 0) & (b < pe.shape[0])
        if not inside.any():
            continue
        hist = _votes(data.xy[rows][inside], pe[b[inside]], pn[b[inside]], headings, cfg)
        peak = hist.reshape(len(headings), -1).max(axis=1)
        for k in np.flatnonzero(peak > best):
            i, j = np.unravel_index(int(np.argmax(hist[k])), hist.shape[1:])
            pose_of[k] = (i * size - radius + size / 2, j * size - radius + size / 2, offset)
            best[k] = peak[k]
    # the clock: every offset within the bounds, at the best headings only
    ks = [int(np.argmin(np.abs(headings - math.radians(p.pose.heading_deg))))
          for p in _peaks(best, pose_of, headings, start_en, cfg)]  # fmt: skip
    for offset in _clock_offsets(cfg):
        b = np.rint((data.t_s[rows] - offset - t0) / step).astype(np.int64)
        inside = (b >= 0) & (b < pe.shape[0])
        if not ks or not inside.any():
            continue
        hist = _votes(data.xy[rows][inside], pe[b[inside]], pn[b[inside]], headings[ks], cfg)
        for slot, kk in enumerate(ks):
            if hist[slot].max() > best[kk]:
                i, j = np.unravel_index(int(np.argmax(hist[slot])), hist.shape[1:])
                pose_of[kk] = (i * size - radius + size / 2, j * size - radius + size / 2, offset)
                best[kk] = float(hist[slot].max())
    return _peaks(best, pose_of, headings, start_en, cfg)


def _clock_offsets(cfg: SensorConfig) -> list[float]:
    """The offsets of the clock search within ``cfg.time_offset_s`` (on
    ``search_clock_step_s``) that the heading search did not already try."""
    lo, hi = cfg.time_offset_s
    step = cfg.search_clock_step_s
    if step <= 0:
        return []
    grid = np.arange(math.ceil(lo / step), math.floor(hi / step) + 1) * step
    done = np.asarray(cfg.search_offsets_s, dtype=float)
    return [float(v) for v in grid if not np.isclose(done, v).any()]


def _peaks(
    votes: NDArray,
    pose_of: list[tuple[float, float, float]],
    headings: NDArray,
    start_en: tuple[float, float],
    cfg: SensorConfig,
) -> list[SearchPeak]:
    """Local maxima of the votes over heading (circular: the most within 10 degrees
    either side, so not the flanks of a peak), at least 10 degrees apart, with at least
    ``search_min_share`` of the best peak's votes."""
    out: list[SearchPeak] = []
    taken: list[float] = []
    half = max(1, round(10.0 / cfg.search_heading_step_deg))
    near = np.stack([np.roll(votes, s) for s in range(-half, half + 1)]).max(axis=0)
    floor = cfg.search_min_share * float(votes.max()) if len(votes) else 0.0
    for k in np.argsort(-votes, kind="stable"):
        if votes[k] <= 0 or votes[k] < floor or len(out) >= cfg.search_candidates:
            break
        if votes[k] < near[k]:
            continue  # the flank of a higher peak
        deg = math.degrees(headings[k])
        if any(abs((deg - d + 180.0) % 360.0 - 180.0) < 10.0 for d in taken):
            continue
        de, dn, offset = pose_of[k]
        pose = SensorPose(start_en[0] + de, start_en[1] + dn, deg, offset)
        out.append(SearchPeak(pose, float(votes[k])))
        taken.append(deg)
    return out
