"""What a real detector and tracker do to a camera's boxes (see :class:`TrackerSpec`).

Every function works on parallel arrays of the camera's rows (one per box) and draws from
the generator it is given, so a scene stays the same for the same seed, and a scene with
every option off draws nothing here. Vehicles are keyed by ``vehicle_id``; false
positives are phantom objects with negative ids that no sensor but this camera reports.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.camera import PinholeCamera
from roadsync.sim.scenario import ScenarioConfig, TrackerSpec

__all__ = ["degenerate_rows", "extra_jitter", "false_positive_objects", "far_misses", "fragments"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


def far_misses(height_px: FloatArray, spec: TrackerSpec, rng: np.random.Generator) -> BoolArray:
    """Which rows the detector finds: a far box (shorter than far_box_px) is missed with
    far_miss_prob in each frame."""
    if spec.far_miss_prob <= 0:
        return np.ones(len(height_px), bool)
    far = height_px < spec.far_box_px
    return ~(far & (rng.random(len(height_px)) < spec.far_miss_prob))


def fragments(
    key: IntArray,
    t_s: FloatArray,
    height_px: FloatArray,
    spec: TrackerSpec,
    rng: np.random.Generator,
) -> tuple[BoolArray, IntArray]:
    """Id fragments: (which rows the tracker reports, the fragment number of each row
    within its key).

    Between two consecutive rows of a key the track breaks with the hazard
    fragment_rate_hz (plus far_fragment_rate_hz for far boxes) over their time step; a
    break hides the next fragment_gap_s seconds (uniform) and starts a new fragment.
    """
    n = len(key)
    if not spec.fragments or n == 0:
        return np.ones(n, bool), np.zeros(n, np.int64)
    order = np.lexsort((t_s, key))
    k, t, h = key[order], t_s[order], height_px[order]
    first = np.r_[True, k[1:] != k[:-1]]
    step = np.where(first, 0.0, np.r_[0.0, np.diff(t)])
    rate = spec.fragment_rate_hz + spec.far_fragment_rate_hz * (h < spec.far_box_px)
    brk = ~first & (rng.random(n) < -np.expm1(-rate * step))
    gap = rng.uniform(*spec.fragment_gap_s, n)
    starts = first | brk
    seg = np.cumsum(starts) - 1
    seg_t0, seg_gap = t[starts], np.where(brk, gap, 0.0)[starts]
    shown = t - seg_t0[seg] >= seg_gap[seg] - 1e-9
    run = np.cumsum(first) - 1
    frag = seg - seg[first][run]
    keep, number = np.empty(n, bool), np.empty(n, np.int64)
    keep[order], number[order] = shown, frag
    return keep, number


def extra_jitter(
    boxes_px: FloatArray, spec: TrackerSpec, rng: np.random.Generator
) -> FloatArray | None:
    """Edge noise (n, 4) beyond the pixel noise: jitter_rel of the box's width (x edges)
    or height (y edges), and far_jitter_px more on far boxes; None when both are off."""
    if spec.jitter_rel <= 0 and spec.far_jitter_px <= 0:
        return None
    w = boxes_px[:, 2] - boxes_px[:, 0]
    h = boxes_px[:, 3] - boxes_px[:, 1]
    far = spec.far_jitter_px * (h < spec.far_box_px)
    sd = np.stack([w, h, w, h], axis=1) * spec.jitter_rel + far[:, None]
    return np.asarray(rng.normal(0.0, 1.0, boxes_px.shape) * sd)


def false_positive_objects(
    cam: PinholeCamera, config: ScenarioConfig, rng: np.random.Generator
) -> pd.DataFrame | None:
    """Phantom objects (vehicle_id -1, -2, ...) that a detector reports on no vehicle: short
    lives (false_positive_s), anywhere below the horizon within the camera's range, of
    vehicle-like sizes, standing or drifting slowly; rows every camera frame, in the
    columns of the vehicle states. None when the rate is 0 or none lands in view."""
    spec = config.tracker
    n = rng.poisson(spec.false_positive_rate_hz * config.duration_s)
    if n == 0:
        return None
    t0 = rng.uniform(0.0, config.duration_s, n)
    life = rng.uniform(*spec.false_positive_s, n)
    u = rng.uniform(0.0, cam.width, n)
    top = np.clip(np.nan_to_num(cam.horizon_row(u), nan=0.0) + 20.0, 0.0, cam.height - 1.0)
    v = top + rng.random(n) * (cam.height - top)
    ground = cam.without_distortion().ground_from_pixel(np.stack([u, v], axis=-1))
    size = np.stack(
        [rng.uniform(1.0, 5.0, n), rng.uniform(0.8, 2.2, n), rng.uniform(0.6, 2.2, n)], axis=1
    )
    heading = rng.uniform(0.0, 360.0, n)
    drift = rng.normal(0.0, 0.3, (n, 2))
    dist = np.hypot(ground[:, 0] - cam.east_m, ground[:, 1] - cam.north_m)
    ok = np.isfinite(ground).all(axis=1) & (dist < config.max_camera_range_m)
    fps = config.camera_fps
    first = np.ceil(t0 * fps)
    count = np.maximum(np.floor((t0 + life) * fps) - first + 1, 0).astype(np.int64)
    idx = np.repeat(np.arange(n), count)
    frame = first[idx] + np.arange(len(idx)) - np.repeat(np.cumsum(count) - count, count)
    t = np.round(frame / fps, 6)
    sel = ok[idx] & (t <= config.duration_s + 1e-9)
    idx, t = idx[sel], t[sel]
    if not len(idx):
        return None
    age = t - t0[idx]
    labels = np.array([c.camera_label for c in config.classes], dtype=object)
    shares = np.array([c.share for c in config.classes])
    label = labels[rng.choice(len(labels), size=n, p=shares / shares.sum())]
    return pd.DataFrame(
        {
            "timestamp": t,
            "vehicle_id": -(idx + 1),
            "east_m": ground[idx, 0] + drift[idx, 0] * age,
            "north_m": ground[idx, 1] + drift[idx, 1] * age,
            "heading_deg": heading[idx],
            "speed_mps": np.hypot(drift[idx, 0], drift[idx, 1]),
            "length_m": size[idx, 0],
            "width_m": size[idx, 1],
            "height_m": size[idx, 2],
            "class": label[idx],
            "kind": "false_positive",
        }
    )


def degenerate_rows(
    boxes_px: FloatArray, fraction: float, rng: np.random.Generator
) -> tuple[FloatArray, BoolArray]:
    """A copy of the boxes with round(fraction * n) of them made degenerate (zero width,
    negative width, zero height or negative height, a quarter each on average), and which
    ones."""
    n = len(boxes_px)
    out, bad = boxes_px.copy(), np.zeros(n, bool)
    k = round(fraction * n)
    if k == 0:
        return out, bad
    idx = rng.choice(n, size=k, replace=False)
    mode = rng.integers(0, 4, k)
    bad[idx] = True
    for m, (lo, hi) in enumerate(((0, 2), (0, 2), (1, 3), (1, 3))):
        sel = idx[mode == m]
        if m % 2 == 0:  # zero size: the far edge on the near one
            out[sel, hi] = out[sel, lo]
        else:  # negative size: the two edges swapped
            out[sel, lo], out[sel, hi] = boxes_px[sel, hi], boxes_px[sel, lo]
    return out, bad
