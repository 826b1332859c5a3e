"""Algorithm 1 of the paper: the camera heading from the LiDAR trajectories.

A trajectory counts when it is straight, its vehicle stood still for more than T_t
seconds, and it stood within T_hd metres of the camera: such vehicles queue in the lanes
the camera looks along. Its heading is the bearing from its first to its last position;
the camera heading is the mode of those headings (bins of ``heading_bin_deg``, refined
by the circular mean of the headings in the modal bin and its two neighbours).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.geodesy import wrap_deg
from roadsync.sync.config import SyncConfig
from roadsync.sync.prepare import segments

__all__ = ["HeadingEstimate", "estimate_heading", "longest_run"]


@dataclass(frozen=True)
class HeadingEstimate:
    """The result of Algorithm 1 for one camera."""

    heading_deg: float | None
    track_ids: list[str] = field(default_factory=list)  # the retained vehicles R
    headings_deg: list[float] = field(default_factory=list)  # the list H
    startup_times: list[float] = field(default_factory=list)  # end of each standstill


def longest_run(mask: NDArray[np.bool_], t: NDArray[np.float64]) -> tuple[float, int, int]:
    """Duration, first and last index of the longest run of True in a time series."""
    if not mask.any():
        return 0.0, -1, -1
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1) - 1
    durations = t[stops] - t[starts]
    k = int(np.argmax(durations))
    return float(durations[k]), int(starts[k]), int(stops[k])


def _is_straight(e: NDArray, n: NDArray, cfg: SyncConfig) -> bool:
    chord = np.array([e[-1] - e[0], n[-1] - n[0]])
    length = float(np.hypot(*chord))
    if length < cfg.straight_min_len_m:
        return False
    normal = np.array([-chord[1], chord[0]]) / length
    dev = np.abs((e - e[0]) * normal[0] + (n - n[0]) * normal[1])
    return float(dev.max()) <= cfg.straight_max_dev_m


def circular_mode(headings_deg: NDArray, bin_deg: float) -> float:
    """Mode of angles with bins of ``bin_deg``, refined by a local circular mean."""
    nbins = max(1, round(360.0 / bin_deg))
    width = 360.0 / nbins
    idx = np.floor((headings_deg % 360.0) / width).astype(int) % nbins
    counts = np.bincount(idx, minlength=nbins)
    smoothed = counts + np.roll(counts, 1) + np.roll(counts, -1)
    best = int(np.argmax(smoothed))
    near = np.abs(wrap_deg(headings_deg - (best + 0.5) * width)) <= 1.5 * width
    a = np.radians(headings_deg[near])
    return float(np.degrees(np.arctan2(np.sin(a).mean(), np.cos(a).mean())) % 360.0)


def estimate_heading(ref_local: pd.DataFrame, cfg: SyncConfig) -> HeadingEstimate:
    """Run Algorithm 1 on reference tracks in the camera's local frame (see prepare)."""
    df = ref_local.sort_values(["track_id", "timestamp"], kind="stable")
    ids = df["track_id"].to_numpy()
    t = df["timestamp"].to_numpy(float)
    e, n = df["east_m"].to_numpy(float), df["north_m"].to_numpy(float)
    speed = df["speed_mps"].to_numpy(float)
    kept, headings, startups = [], [], []
    for a, b in zip(*segments(ids), strict=True):
        if b - a < 3 or not _is_straight(e[a:b], n[a:b], cfg):
            continue
        duration, s0, s1 = longest_run(speed[a:b] < cfg.static_speed_mps, t[a:b])
        if duration <= cfg.static_min_s:
            continue
        dist = float(np.hypot(e[a + s0 : a + s1 + 1].mean(), n[a + s0 : a + s1 + 1].mean()))
        if dist > cfg.heading_max_dist_m:
            continue
        kept.append(str(ids[a]))
        headings.append(float(np.degrees(np.arctan2(e[b - 1] - e[a], n[b - 1] - n[a])) % 360.0))
        startups.append(float(t[a + s1]))
    if not headings:
        return HeadingEstimate(None)
    mode = circular_mode(np.asarray(headings), cfg.heading_bin_deg)
    return HeadingEstimate(mode, kept, headings, startups)
