"""What the sensors report about the true vehicle states: the LiDAR and the cameras.

The LiDAR reports noisy footprint centres (as lat/lon), heading, speed and box size of the
vehicles within its range, under its own track ids (and, as an option, the height of each
footprint centre, ``alt_m``). A camera projects the 8 corners of each vehicle's 3D box
(standing on the road plane, square to it) through its true camera model and lens, keeps
the bounding rectangle of the distorted corners, and drops boxes that are behind it,
mostly outside the image, tiny, or mostly hidden by nearer vehicles; its detector draws
the box with the camera's systematic bias, clipped to the image; the tracker (see
:mod:`roadsync.sim.tracker`) misses far boxes, breaks tracks into fragments and adds false
positives; then pixel noise, the id switches and new ids after a long loss of a real
tracker, degenerate rows, and the camera's own clock.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.camera import PinholeCamera
from roadsync.geometry.geodesy import geodetic_from_enu
from roadsync.sim.bump import camera_segments
from roadsync.sim.lens import project_through_lens
from roadsync.sim.scenario import CameraSpec, LidarSpec, ScenarioConfig, TrackerSpec
from roadsync.sim.tracker import (
    degenerate_rows,
    extra_jitter,
    false_positive_objects,
    far_misses,
    fragments,
)

__all__ = [
    "box_corners_enu",
    "detector_boxes",
    "observe_camera",
    "observe_lidar",
    "occluded_fraction",
]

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
    columns = list(LIDAR_COLUMNS)
    if spec.report_alt_m:
        up = obs["up_m"].to_numpy() if "up_m" in obs.columns else np.zeros(n)
        alt_rng = rng.spawn(1)[0]  # the other columns stay as without alt_m
        out["alt_m"] = config.origin_alt_m + up + alt_rng.normal(0.0, spec.alt_sigma_m, n)
        columns.append("alt_m")
    order = np.lexsort((out["track_id"].to_numpy(), out["timestamp"].to_numpy()))
    out = out.iloc[order].reset_index(drop=True)
    ids = (
        pd.DataFrame({"track_id": track, "vehicle_id": vid})
        .drop_duplicates()
        .sort_values("track_id")
        .reset_index(drop=True)
    )
    return out[columns], ids


def box_corners_enu(
    east_m: FloatArray,
    north_m: FloatArray,
    heading_deg: FloatArray,
    length_m: FloatArray,
    width_m: FloatArray,
    height_m: FloatArray,
    road_slope_e: float = 0.0,
    road_slope_n: float = 0.0,
) -> FloatArray:
    """The 8 corners (n, 8, 3) of vehicle boxes standing on the road (z from 0 to height).

    On a tilted road (up = road_slope_e * east + road_slope_n * north) a box stands on the
    plane, square to it: its footprint centre on the plane, its long axis the direction
    in the plane whose compass heading is heading_deg, its vertical edges along the
    plane's normal.
    """
    if road_slope_e == 0.0 and road_slope_n == 0.0:
        return _level_corners(east_m, north_m, heading_deg, length_m, width_m, height_m)
    h = np.radians(heading_deg)
    s, c = np.sin(h), np.cos(h)
    fwd = np.stack([s, c, road_slope_e * s + road_slope_n * c], -1)
    fwd /= np.linalg.norm(fwd, axis=-1, keepdims=True)
    up = np.array([-road_slope_e, -road_slope_n, 1.0])
    up /= np.linalg.norm(up)
    right = np.cross(fwd, up)
    centre = np.stack([east_m, north_m, road_slope_e * east_m + road_slope_n * north_m], -1)
    sl, sw, sz = _CORNER_SIGNS
    return np.asarray(
        centre[:, None, :]
        + (sl[None, :, None] * (length_m / 2)[:, None, None]) * fwd[:, None, :]
        + (sw[None, :, None] * (width_m / 2)[:, None, None]) * right[:, None, :]
        + (sz[None, :, None] * height_m[:, None, None]) * up[None, None, :]
    )


_CORNER_SIGNS = (
    np.array([1, 1, -1, -1, 1, 1, -1, -1], float),  # along the length (forward)
    np.array([1, -1, -1, 1, 1, -1, -1, 1], float),  # across (right)
    np.array([0, 0, 0, 0, 1, 1, 1, 1], float),  # up
)


def _level_corners(
    east_m: FloatArray,
    north_m: FloatArray,
    heading_deg: FloatArray,
    length_m: FloatArray,
    width_m: FloatArray,
    height_m: FloatArray,
) -> FloatArray:
    h = np.radians(heading_deg)
    fwd = np.stack([np.sin(h), np.cos(h)], -1) * (length_m / 2)[:, None]
    right = np.stack([np.cos(h), -np.sin(h)], -1) * (width_m / 2)[:, None]
    sl, sw, sz = _CORNER_SIGNS
    centre = np.stack([east_m, north_m], -1)[:, None, :]
    xy = centre + sl[None, :, None] * fwd[:, None, :] + sw[None, :, None] * right[:, None, :]
    z = sz[None, :] * height_m[:, None]
    return np.concatenate([xy, z[..., None]], axis=-1)


def detector_boxes(boxes_px: FloatArray, spec: CameraSpec) -> FloatArray:
    """Boxes (n, 4) as the camera's detector draws them: each edge moved outwards by
    ``box_offset_rel`` of the box's width (left, right) or height (top, bottom) plus
    ``box_offset_px`` (negative: inwards)."""
    if not spec.has_box_offset:
        return boxes_px
    w = boxes_px[:, 2] - boxes_px[:, 0]
    h = boxes_px[:, 3] - boxes_px[:, 1]
    rel, px = np.asarray(spec.box_offset_rel), np.asarray(spec.box_offset_px)
    move = np.stack([w, h, w, h], axis=1) * rel + px
    return boxes_px + move * np.array([-1.0, -1.0, 1.0, 1.0])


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
    truth: pd.DataFrame, cam: PinholeCamera
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Unclipped boxes (n, 4) through the lens, box-centre depth (n,) and which rows are
    in front."""
    east, north, heading, length, width, height = (
        truth[c].to_numpy()
        for c in ("east_m", "north_m", "heading_deg", "length_m", "width_m", "height_m")
    )
    corners = box_corners_enu(
        east, north, heading, length, width, height, cam.road_slope_e, cam.road_slope_n
    )
    depth: FloatArray = ((corners - cam.centre_enu) @ cam.R.T)[..., 2]
    front = np.asarray((depth > _MIN_DEPTH_M).all(axis=1), dtype=bool)
    uv = project_through_lens(cam, corners[front])
    boxes: FloatArray = np.full((len(truth), 4), np.nan)
    boxes[front] = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)
    return boxes, np.asarray(depth.mean(axis=1), dtype=float), front


def _in_view(truth: pd.DataFrame, cam: PinholeCamera, config: ScenarioConfig) -> NDArray[np.bool_]:
    """Cheap first cut on footprint centres: on a frame, in range, in front, near the image."""
    east, north = truth["east_m"].to_numpy(), truth["north_m"].to_numpy()
    ground = np.stack([east, north, cam.road_z(east, north)], -1)
    local = (ground - cam.centre_enu) @ cam.R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        du = cam.fx * local[:, 0] / local[:, 2]  # pixels from the image centre
        dv = cam.fy * local[:, 1] / local[:, 2]
    near = np.hypot(local[:, 0], local[:, 2]) < config.max_camera_range_m
    return (
        near
        & (local[:, 2] > _MIN_DEPTH_M)
        & (np.abs(du) < 1.5 * cam.width)
        & (np.abs(dv) < 1.5 * cam.height)
        & _on_rate(truth["timestamp"].to_numpy(), config.camera_fps)
    )


def _visible(
    truth: pd.DataFrame, cam: PinholeCamera, spec: CameraSpec, config: ScenarioConfig
) -> tuple[pd.DataFrame, FloatArray, FloatArray, FloatArray]:
    """Rows whose box is in front, mostly inside the image and not tiny: their clipped
    boxes, the clipped boxes the detector draws, and their depths."""
    rows = truth[_in_view(truth, cam, config)]
    boxes, depth, front = _project_boxes(rows, cam)
    size = np.array([spec.width, spec.height, spec.width, spec.height], float)
    clipped = np.clip(boxes, 0.0, size)
    with np.errstate(invalid="ignore"):
        area = np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)
        inside = np.prod(clipped[:, 2:] - clipped[:, :2], axis=1)
        ok = front & (inside >= config.min_visible_fraction * area)
        ok &= ((clipped[:, 2:] - clipped[:, :2]) >= config.min_box_px).all(axis=1)
    detected = np.clip(detector_boxes(boxes, spec), 0.0, size) if spec.has_box_offset else clipped
    return rows[ok].reset_index(drop=True), clipped[ok], detected[ok], depth[ok]


def _visible_bumped(
    truth: pd.DataFrame, cam: PinholeCamera, spec: CameraSpec, config: ScenarioConfig
) -> tuple[pd.DataFrame, FloatArray, FloatArray, FloatArray]:
    """``_visible``, each span of time with the camera as its bumps left it
    (:mod:`roadsync.sim.bump`); rows in the order of ``truth``."""
    if not any(b.camera_id == spec.id for b in config.bumps) or truth.empty:
        return _visible(truth, cam, spec, config)
    t = truth["timestamp"].to_numpy(float)
    parts = []
    for t0, t1, seg in camera_segments(spec, config.bumps, float(t.min()), float(t.max())):
        rows = truth[(t >= t0) & (t < t1)]
        if len(rows):
            parts.append(
                _visible(rows, seg.camera(config.road_slope_e, config.road_slope_n), seg, config)
            )
    return (
        pd.concat([p[0] for p in parts], ignore_index=True),
        *(np.concatenate([p[k] for p in parts]) for k in (1, 2, 3)),  # type: ignore[return-value]
    )


def _keys(vehicle_id: IntArray, fragment: IntArray) -> IntArray:
    """One integer per (vehicle, fragment), in the order of the vehicle ids."""
    if not fragment.any():
        return vehicle_id
    pairs = np.stack([vehicle_id, fragment], axis=1)
    return np.asarray(np.unique(pairs, axis=0, return_inverse=True)[1], np.int64).reshape(-1)


def observe_camera(
    truth: pd.DataFrame, spec: CameraSpec, config: ScenarioConfig, rng: np.random.Generator
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Camera tracks in the contract's columns, and (timestamp, track_id, vehicle_id, kind)
    truth: kind is the row's object ('moving', 'parked', 'far', 'false_positive', with
    vehicle_id -1) or 'degenerate' for a row whose box the tracker garbled."""
    cam = spec.camera(config.road_slope_e, config.road_slope_n)
    tracker = config.tracker
    tracker_rng, fp_rng, bad_rng = rng.spawn(3)  # leaves rng's own draws as they were
    rows, boxes, detected, depth = _visible_bumped(
        truth.sort_values(["timestamp", "vehicle_id"]), cam, spec, config
    )
    t = rows["timestamp"].to_numpy()
    occ = occluded_fraction(boxes, depth, np.unique(t, return_inverse=True)[1])
    keep = occ <= config.occlusion_max
    rows, detected, occ = rows[keep].reset_index(drop=True), detected[keep], occ[keep]
    if tracker.false_positive_rate_hz > 0:
        rows, detected, occ = _add_false_positives(rows, detected, occ, cam, spec, config, fp_rng)
    rows, detected, occ, key = _tracker_losses(rows, detected, occ, config, tracker_rng)
    noisy = detected + rng.normal(0.0, config.pixel_sigma_px, detected.shape)
    jitter = extra_jitter(detected, tracker, tracker_rng)
    if jitter is not None:
        noisy += jitter
    noisy = np.clip(noisy, 0.0, [spec.width, spec.height, spec.width, spec.height])
    good = ((noisy[:, 2:] - noisy[:, :2]) >= 1.0).all(axis=1)
    rows, noisy, occ, key = rows[good].reset_index(drop=True), noisy[good], occ[good], key[good]
    t = rows["timestamp"].to_numpy()
    track = _track_ids(key, t, config.track_gap_s, config.id_switch_prob, 1, rng)
    score = 0.92 - 0.4 * occ + rng.normal(0.0, 0.03, len(t)) - _score_drop(rows, noisy, tracker)
    noisy, bad = degenerate_rows(noisy, tracker.degenerate_fraction, bad_rng)
    return _camera_tables(rows, noisy, track, np.clip(score, 0.3, 0.99), bad, spec, config)


def _camera_tables(
    rows: pd.DataFrame,
    boxes_px: FloatArray,
    track: IntArray,
    score: FloatArray,
    bad: NDArray[np.bool_],
    spec: CameraSpec,
    config: ScenarioConfig,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The camera's file (the detector's class names unless the config has no class
    column, its clock) and its truth, both in the order of (timestamp, track_id)."""
    stamp = np.round(rows["timestamp"].to_numpy() + spec.clock_offset_s, 6)
    labels = {c.camera_label: c.camera_label for c in config.classes}
    labels |= {c.name: c.camera_label for c in config.classes}
    out = pd.DataFrame(
        {
            "timestamp": stamp,
            "track_id": track,
            "x1": boxes_px[:, 0],
            "y1": boxes_px[:, 1],
            "x2": boxes_px[:, 2],
            "y2": boxes_px[:, 3],
            "score": score.round(3),
            "class": rows["class"].map(labels).fillna(rows["class"]).to_numpy(object),
        }
    )
    kind = rows["kind"].to_numpy(object) if "kind" in rows.columns else np.full(len(rows), "moving")
    vid = rows["vehicle_id"].to_numpy()
    order = np.lexsort((track, stamp))
    ids = pd.DataFrame(
        {
            "timestamp": stamp[order],
            "track_id": track[order],
            "vehicle_id": np.where(vid < 0, -1, vid)[order],
            "kind": np.where(bad, "degenerate", kind)[order],
        }
    )
    columns = CAMERA_COLUMNS if config.camera_class_column else CAMERA_COLUMNS[:-1]
    return out.iloc[order].reset_index(drop=True)[columns], ids


def _add_false_positives(
    rows: pd.DataFrame,
    detected: FloatArray,
    occ: FloatArray,
    cam: PinholeCamera,
    spec: CameraSpec,
    config: ScenarioConfig,
    rng: np.random.Generator,
) -> tuple[pd.DataFrame, FloatArray, FloatArray]:
    """The rows with the detector's false positives appended (not hidden by vehicles)."""
    phantoms = false_positive_objects(cam, config, rng)
    if phantoms is None:
        return rows, detected, occ
    if "up_m" in rows.columns:
        phantoms["up_m"] = cam.road_z(phantoms["east_m"].to_numpy(), phantoms["north_m"].to_numpy())
    p_rows, _, p_detected, _ = _visible(phantoms, cam, spec, config)
    rows = pd.concat(
        [rows, p_rows[[c for c in rows.columns if c in p_rows.columns]]], ignore_index=True
    )
    return (
        rows,
        np.concatenate([detected, p_detected]),
        np.concatenate([occ, np.zeros(len(p_rows))]),
    )


def _tracker_losses(
    rows: pd.DataFrame,
    detected: FloatArray,
    occ: FloatArray,
    config: ScenarioConfig,
    rng: np.random.Generator,
) -> tuple[pd.DataFrame, FloatArray, FloatArray, IntArray]:
    """Far boxes missed, tracks broken into fragments: the rows left, and one key per
    (object, fragment) for the tracker's ids."""
    vid = rows["vehicle_id"].to_numpy()
    height_px = detected[:, 3] - detected[:, 1]
    keep = far_misses(height_px, config.tracker, rng)
    shown, fragment = fragments(
        vid[keep], rows["timestamp"].to_numpy()[keep], height_px[keep], config.tracker, rng
    )
    sel = np.flatnonzero(keep)[shown]
    if len(sel) == len(rows):
        return rows, detected, occ, _keys(vid, fragment)
    return (
        rows.iloc[sel].reset_index(drop=True),
        detected[sel],
        occ[sel],
        _keys(vid[sel], fragment[shown]),
    )


def _score_drop(
    rows: pd.DataFrame, boxes_px: FloatArray, tracker: TrackerSpec
) -> FloatArray | float:
    """How much lower the detector's confidence is on false positives and far boxes."""
    drop: FloatArray | float = 0.0
    if "kind" in rows.columns and tracker.false_positive_rate_hz > 0:
        drop = 0.35 * (rows["kind"].to_numpy(object) == "false_positive").astype(float)
    if tracker.far_effects:
        far = (boxes_px[:, 3] - boxes_px[:, 1]) < tracker.far_box_px
        drop = drop + 0.2 * far.astype(float)
    return drop
