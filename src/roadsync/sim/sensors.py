"""What the sensors report about the true vehicle states: the LiDAR and the cameras.

The LiDAR reports noisy footprint centres (as lat/lon), heading, speed and box size of the
vehicles within its range, under its own track ids. A camera projects the 8 corners of
each vehicle's 3D box (bottom on the road) through its true pinhole model, keeps the
bounding rectangle clipped to the image, and drops boxes that are behind it, mostly outside
the image, tiny, or mostly hidden by nearer vehicles; then it adds pixel noise and the id
switches of a real tracker, and stamps rows with its own clock.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.geodesy import geodetic_from_enu
from roadsync.sim.scenario import CameraSpec, LidarSpec, ScenarioConfig

__all__ = ["box_corners_enu", "observe_camera", "observe_lidar", "occluded_fraction"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

LIDAR_COLUMNS = [
    "timestamp",
    "track_id",
    "lat",
    "lon",
    "heading_deg",
    "speed_mps",
    "length_m",
    "width_m",
    "height_m",
    "class",
]
CAMERA_COLUMNS = ["timestamp", "track_id", "x1", "y1", "x2", "y2", "score", "class"]
_MIN_DEPTH_M = 0.5
_GRID = 6  # occlusion is measured on a GRID x GRID lattice of points in each box


def _on_rate(t_s: FloatArray, rate_hz: float) -> NDArray[np.bool_]:
    """Which timestamps fall on a sensor running at rate_hz (frames at k / rate_hz)."""
    x = t_s * rate_hz
    return np.abs(x - np.round(x)) < 1e-6


def _track_ids(
    vehicle_id: IntArray,
    t_s: FloatArray,
    gap_s: float,
    switch_prob: float,
    first_id: int,
    rng: np.random.Generator,
) -> IntArray:
    """Tracker ids: a new id when a vehicle is lost > gap_s or at a random switch.

    Ids count from first_id in order of first appearance, like a real tracker's.
    """
    n = len(t_s)
    if n == 0:
        return np.zeros(0, np.int64)
    order = np.lexsort((t_s, vehicle_id))
    vid, t = vehicle_id[order], t_s[order]
    new = np.ones(n, bool)
    new[1:] = (
        (vid[1:] != vid[:-1]) | (t[1:] - t[:-1] > gap_s + 1e-6) | (rng.random(n - 1) < switch_prob)
    )
    seg = np.cumsum(new) - 1
    first_t = t[new]
    rank = np.empty(len(first_t), np.int64)
    rank[np.lexsort((np.arange(len(first_t)), first_t))] = np.arange(len(first_t))
    out = np.empty(n, np.int64)
    out[order] = rank[seg] + first_id
    return out


def observe_lidar(
    truth: pd.DataFrame, spec: LidarSpec, config: ScenarioConfig, rng: np.random.Generator
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """LiDAR tracks in the contract's reference columns, and (track_id, vehicle_id) truth."""
    t = truth["timestamp"].to_numpy()
    rel_m = np.hypot(
        truth["east_m"].to_numpy() - spec.east_m, truth["north_m"].to_numpy() - spec.north_m
    )
    frames = np.unique(t[_on_rate(t, spec.rate_hz)])
    kept = frames[rng.random(len(frames)) >= spec.drop_frame_prob]
    keep = np.isin(t, kept) & (rel_m <= spec.range_m) & (rng.random(len(t)) >= spec.miss_prob)
    obs = truth[keep].reset_index(drop=True)
    n, rel_m = len(obs), rel_m[keep]
    vid = obs["vehicle_id"].to_numpy()
    track = _track_ids(vid, obs["timestamp"].to_numpy(), 1.0, 0.0, spec.first_track_id, rng)
    sigma = spec.position_sigma_m * (1.0 + spec.range_growth * rel_m / 100.0)
    east = obs["east_m"].to_numpy() + rng.normal(0.0, 1.0, n) * sigma
    north = obs["north_m"].to_numpy() + rng.normal(0.0, 1.0, n) * sigma
    geo = geodetic_from_enu(
        np.stack([east, north], -1), config.origin_lat_deg, config.origin_lon_deg
    )
    out = pd.DataFrame(
        {
            "timestamp": obs["timestamp"].to_numpy(),
            "track_id": track,
            "lat": geo[:, 0],
            "lon": geo[:, 1],
            "heading_deg": (
                obs["heading_deg"].to_numpy() + rng.normal(0.0, spec.heading_sigma_deg, n)
            )
            % 360.0,
            "speed_mps": np.maximum(
                obs["speed_mps"].to_numpy() + rng.normal(0.0, spec.speed_sigma_mps, n), 0.0
            ),
        }
    )
    for col in ("length_m", "width_m", "height_m"):
        bias = rng.normal(0.0, spec.size_sigma_m, track.max() + 1 if n else 1)[track]
        out[col] = np.maximum(obs[col].to_numpy() + bias + rng.normal(0.0, 0.03, n), 0.5)
    out["class"] = obs["class"].to_numpy()
    order = np.lexsort((out["track_id"].to_numpy(), out["timestamp"].to_numpy()))
    out = out.iloc[order].reset_index(drop=True)
    ids = (
        pd.DataFrame({"track_id": track, "vehicle_id": vid})
        .drop_duplicates()
        .sort_values("track_id")
        .reset_index(drop=True)
    )
    return out[LIDAR_COLUMNS], ids


def box_corners_enu(
    east_m: FloatArray,
    north_m: FloatArray,
    heading_deg: FloatArray,
    length_m: FloatArray,
    width_m: FloatArray,
    height_m: FloatArray,
) -> FloatArray:
    """The 8 corners (n, 8, 3) of vehicle boxes standing on the road (z from 0 to height)."""
    h = np.radians(heading_deg)
    fwd = np.stack([np.sin(h), np.cos(h)], -1) * (length_m / 2)[:, None]
    right = np.stack([np.cos(h), -np.sin(h)], -1) * (width_m / 2)[:, None]
    sl = np.array([1, 1, -1, -1, 1, 1, -1, -1], float)
    sw = np.array([1, -1, -1, 1, 1, -1, -1, 1], float)
    sz = np.array([0, 0, 0, 0, 1, 1, 1, 1], float)
    centre = np.stack([east_m, north_m], -1)[:, None, :]
    xy = centre + sl[None, :, None] * fwd[:, None, :] + sw[None, :, None] * right[:, None, :]
    z = sz[None, :] * height_m[:, None]
    return np.concatenate([xy, z[..., None]], axis=-1)


def occluded_fraction(
    boxes_px: FloatArray, depth_m: FloatArray, frame: IntArray | None = None
) -> FloatArray:
    """Share of each box (n, 4: x1, y1, x2, y2) covered by the union of nearer boxes.

    Boxes occlude each other only within one ``frame`` (all in one frame when None); the
    cover is measured on a lattice of points in each box, over all frames at once.
    """
    n = len(boxes_px)
    frame = np.zeros(n, np.int64) if frame is None else np.asarray(frame)
    i, j = _pairs_within_frames(frame)
    b = boxes_px
    hit = (
        (depth_m[j] < depth_m[i])
        & (b[j, 0] < b[i, 2])
        & (b[i, 0] < b[j, 2])
        & (b[j, 1] < b[i, 3])
        & (b[i, 1] < b[j, 3])
    )
    i, j = i[hit], j[hit]
    occ = np.zeros(n)
    if not len(i):
        return occ
    f = (np.arange(_GRID) + 0.5) / _GRID
    x = np.repeat(b[i, 0:1] + f * (b[i, 2:3] - b[i, 0:1]), _GRID, axis=1)  # (pairs, GRID^2)
    y = np.tile(b[i, 1:2] + f * (b[i, 3:4] - b[i, 1:2]), (1, _GRID))
    cover = (x >= b[j, 0:1]) & (x <= b[j, 2:3]) & (y >= b[j, 1:2]) & (y <= b[j, 3:4])
    first = np.flatnonzero(np.r_[True, i[1:] != i[:-1]])  # pairs are sorted by i
    occ[i[first]] = np.logical_or.reduceat(cover, first, axis=0).mean(axis=1)
    return occ


def _pairs_within_frames(frame: IntArray) -> tuple[IntArray, IntArray]:
    """All ordered pairs (i, j), i != j, of rows in the same frame; rows sorted by frame."""
    n = len(frame)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    starts = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
    sizes = np.diff(np.r_[starts, n])
    row_start = np.repeat(starts, sizes)
    row_size = np.repeat(sizes, sizes)
    i = np.repeat(np.arange(n), row_size)
    j = np.repeat(row_start, row_size) + (
        np.arange(len(i)) - np.repeat(np.cumsum(row_size) - row_size, row_size)
    )
    keep = i != j
    return i[keep], j[keep]


def _project_boxes(
    truth: pd.DataFrame, spec: CameraSpec
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Unclipped boxes (n, 4), box-centre depth (n,) and which rows are in front."""
    cam = spec.camera()
    corners = box_corners_enu(
        *(
            truth[c].to_numpy()
            for c in ("east_m", "north_m", "heading_deg", "length_m", "width_m", "height_m")
        )
    )
    depth: FloatArray = ((corners - cam.centre_enu) @ cam.R.T)[..., 2]
    front = np.asarray((depth > _MIN_DEPTH_M).all(axis=1), dtype=bool)
    uv = cam.project(corners[front])
    boxes: FloatArray = np.full((len(truth), 4), np.nan)
    boxes[front] = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)
    return boxes, np.asarray(depth.mean(axis=1), dtype=float), front


def _in_view(truth: pd.DataFrame, spec: CameraSpec, config: ScenarioConfig) -> NDArray[np.bool_]:
    """Cheap first cut on footprint centres: on a frame, in range, in front, near the image."""
    cam = spec.camera()
    ground = np.stack(
        [truth["east_m"].to_numpy(), truth["north_m"].to_numpy(), np.zeros(len(truth))], -1
    )
    local = (ground - cam.centre_enu) @ cam.R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        du = cam.focal_px * local[:, 0] / local[:, 2]  # pixels from the image centre
        dv = cam.focal_px * local[:, 1] / local[:, 2]
    near = np.hypot(local[:, 0], local[:, 2]) < config.max_camera_range_m
    return (
        near
        & (local[:, 2] > _MIN_DEPTH_M)
        & (np.abs(du) < 1.5 * spec.width)
        & (np.abs(dv) < 1.5 * spec.height)
        & _on_rate(truth["timestamp"].to_numpy(), config.camera_fps)
    )


def _visible(
    truth: pd.DataFrame, spec: CameraSpec, config: ScenarioConfig
) -> tuple[pd.DataFrame, FloatArray, FloatArray]:
    """Rows whose box is in front, mostly inside the image and not tiny: clipped boxes."""
    rows = truth[_in_view(truth, spec, config)]
    boxes, depth, front = _project_boxes(rows, spec)
    clipped = np.clip(boxes, 0.0, [spec.width, spec.height, spec.width, spec.height])
    with np.errstate(invalid="ignore"):
        area = np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)
        inside = np.prod(clipped[:, 2:] - clipped[:, :2], axis=1)
        ok = front & (inside >= config.min_visible_fraction * area)
        ok &= ((clipped[:, 2:] - clipped[:, :2]) >= config.min_box_px).all(axis=1)
    return rows[ok].reset_index(drop=True), clipped[ok], depth[ok]


def observe_camera(
    truth: pd.DataFrame, spec: CameraSpec, config: ScenarioConfig, rng: np.random.Generator
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Camera tracks in the contract's columns, and (timestamp, track_id, vehicle_id) truth."""
    rows, boxes, depth = _visible(truth.sort_values(["timestamp", "vehicle_id"]), spec, config)
    t = rows["timestamp"].to_numpy()
    occ = occluded_fraction(boxes, depth, np.unique(t, return_inverse=True)[1])
    keep = occ <= config.occlusion_max
    rows, boxes, occ, t = rows[keep].reset_index(drop=True), boxes[keep], occ[keep], t[keep]
    noisy = boxes + rng.normal(0.0, config.pixel_sigma_px, boxes.shape)
    noisy = np.clip(noisy, 0.0, [spec.width, spec.height, spec.width, spec.height])
    good = ((noisy[:, 2:] - noisy[:, :2]) >= 1.0).all(axis=1)
    rows, noisy, occ, t = rows[good].reset_index(drop=True), noisy[good], occ[good], t[good]
    vid = rows["vehicle_id"].to_numpy()
    track = _track_ids(vid, t, config.track_gap_s, config.id_switch_prob, 1, rng)
    score = np.clip(0.92 - 0.4 * occ + rng.normal(0.0, 0.03, len(t)), 0.3, 0.99)
    stamp = np.round(t + spec.clock_offset_s, 6)
    out = pd.DataFrame(
        {
            "timestamp": stamp,
            "track_id": track,
            "x1": noisy[:, 0],
            "y1": noisy[:, 1],
            "x2": noisy[:, 2],
            "y2": noisy[:, 3],
            "score": score.round(3),
            "class": rows["class"].to_numpy(),
        }
    )
    order = np.lexsort((track, stamp))
    out = out.iloc[order].reset_index(drop=True)
    ids = pd.DataFrame(
        {"timestamp": stamp[order], "track_id": track[order], "vehicle_id": vid[order]}
    )
    return out[CAMERA_COLUMNS], ids
