"""Ground truth for the real TUMTraf frame: LiDAR cuboids projected into the south2 camera.

Pure helpers (no pytest) shared by the tests and ``benchmarks/bench_video.py``. The camera
centre in LiDAR coordinates is the null space of the 3x4 projection matrix.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.transform import Rotation

IMAGE = "s110_camera_basler_south2_8mm.jpg"
CALIBRATION = "s110_camera_basler_south2_8mm.json"
LABELS = "s110_lidar_ouster_south_labels.json"
VEHICLE_TYPES = frozenset(
    {"CAR", "TRUCK", "BUS", "VAN", "MOTORCYCLE", "TRAILER", "EMERGENCY_VEHICLE"}
)


def projection(folder: Path) -> np.ndarray:
    """The 3x4 matrix from south-LiDAR coordinates (m) to south2 pixels."""
    calib = json.loads((folder / CALIBRATION).read_text())
    return np.asarray(calib["projection_from_s110_lidar_ouster_south"], dtype=float)


def camera_centre_lidar(p: np.ndarray) -> np.ndarray:
    """Camera centre (3,) in LiDAR metres: the right null vector of P, dehomogenised."""
    null = np.linalg.svd(p)[2][-1]
    return null[:3] / null[3]


def cuboid_corners(cuboid: np.ndarray) -> np.ndarray:
    """(8, 3) corners of an OpenLABEL cuboid [x, y, z, qx, qy, qz, qw, length, width, height]."""
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    local = signs * cuboid[7:10] / 2.0
    return local @ Rotation.from_quat(cuboid[3:7]).as_matrix().T + cuboid[:3]


def vehicle_boxes(folder: Path, max_range_m: float = 60.0) -> np.ndarray:
    """(N, 4) xyxy pixel boxes of the labelled vehicles within range that the camera sees.

    A vehicle counts when its centre is within ``max_range_m`` of the camera (ground
    distance), all its corners are in front of the camera, and at least half of its
    projected box lies inside the image.
    """
    p = projection(folder)
    centre = camera_centre_lidar(p)
    width, height = 1920, 1200
    labels = json.loads((folder / LABELS).read_text())["openlabel"]["frames"]["0"]["objects"]
    boxes = []
    for obj in labels.values():
        data = obj["object_data"]
        cuboid = np.asarray(data["cuboid"]["val"], dtype=float)
        if data["type"] not in VEHICLE_TYPES:
            continue
        if np.linalg.norm(cuboid[:2] - centre[:2]) > max_range_m:
            continue
        uvw = np.c_[cuboid_corners(cuboid), np.ones(8)] @ p.T
        if np.any(uvw[:, 2] <= 0.1):
            continue
        uv = uvw[:, :2] / uvw[:, 2:]
        box = np.r_[uv.min(axis=0), uv.max(axis=0)]
        clipped = np.clip(box, 0, [width, height, width, height])
        if _area(clipped[None])[0] >= 0.5 * _area(box[None])[0]:
            boxes.append(clipped)
    return np.asarray(boxes, dtype=float).reshape(-1, 4)


def _area(xyxy: np.ndarray) -> np.ndarray:
    return np.clip(xyxy[:, 2] - xyxy[:, 0], 0, None) * np.clip(xyxy[:, 3] - xyxy[:, 1], 0, None)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) intersection over union of xyxy boxes."""
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=2)
    return inter / (_area(a)[:, None] + _area(b)[None, :] - inter)


def recall(truth: np.ndarray, detected: np.ndarray, min_iou: float = 0.3) -> float:
    """Share of ``truth`` boxes matched one-to-one with IoU >= ``min_iou``.

    The default 0.3 (not 0.5) because a projected cuboid's envelope is larger than the
    visible 2D box (it holds the roof and the far side), and neither lens distortion nor
    the LiDAR-camera time offset is modelled.
    """
    if len(truth) == 0:
        return float("nan")
    if len(detected) == 0:
        return 0.0
    hits = iou_matrix(truth, detected) >= min_iou
    rows, cols = linear_sum_assignment(-hits.astype(float))
    return float(np.sum(hits[rows, cols]) / len(truth))
