"""True pitch, roll and field of view of a TUMTraf camera, from its calibration files.

For checking single-image calibration on real frames. The camera file's
``projection_from_<lidar>`` (3 x 4, LiDAR -> pixels) is split into K' and the LiDAR-to-camera
rotation (:func:`roadsync.io.tumtraf.decompose_projection`); the LiDAR file's
``transformation_matrix_<lidar>_to_s110_base`` takes the LiDAR into the site's base frame
(z up), so R_base_to_cam = R @ R_lidar_to_base^T, whose heading, pitch and roll follow
:func:`roadsync.geometry.camera.angles_from_rotation`. This is the same truth as
``benchmarks/bench_calib.tumtraf_truth`` (south2 only there). The field of view is given
both from the raw camera's ``intrinsic_camera_matrix`` (``vfov_deg``: what a raw frame
shows; bench_calib's choice) and from K' (``vfov_deg_projection``: the undistorted image
that the projection draws into).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from roadsync.errors import InputError
from roadsync.geometry.camera import angles_from_rotation
from roadsync.io.tumtraf import decompose_projection

__all__ = ["tumtraf_truth"]


def _read(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(
            f"cannot be read as a TUMTraf calibration: {exc}", file=str(path)
        ) from None
    if not isinstance(data, dict):
        raise InputError("expected a JSON object", file=str(path))
    return data


def _key(data: dict[str, Any], key: str, path: Path) -> Any:
    if key not in data:
        raise InputError(f"no {key!r} in the calibration", file=str(path), column=key)
    return data[key]


def tumtraf_truth(
    camera_json: str | Path, lidar_json: str | Path, lidar: str = "s110_lidar_ouster_south"
) -> dict[str, float]:
    """pitch_deg, roll_deg (against the base frame's z up), heading_deg (base frame),
    vfov_deg (raw intrinsics), vfov_deg_projection (K'), fy_px, and K' (fx, fy, cx, cy)."""
    cam_path, lidar_path = Path(camera_json), Path(lidar_json)
    cam, lid = _read(cam_path), _read(lidar_path)
    k, r = decompose_projection(_key(cam, f"projection_from_{lidar}", cam_path))
    t = np.asarray(_key(lid, f"transformation_matrix_{lidar}_to_s110_base", lidar_path), float)
    u, _, vt = np.linalg.svd(t[:3, :3])  # the nearest rotation (the file's has rounding)
    heading, pitch, roll = angles_from_rotation(r @ (u @ vt).T)
    height = float(_key(cam, "image_height", cam_path))
    fy = float(np.asarray(_key(cam, "intrinsic_camera_matrix", cam_path), float)[1, 1])
    return {
        "pitch_deg": pitch,
        "roll_deg": roll,
        "heading_deg": heading,
        "vfov_deg": math.degrees(2 * math.atan(height / (2 * fy))),
        "vfov_deg_projection": math.degrees(2 * math.atan(height / (2 * k[1, 1]))),
        "fy_px": fy,
        "projection_fx_px": float(k[0, 0]),
        "projection_fy_px": float(k[1, 1]),
        "projection_cx_px": float(k[0, 2]),
        "projection_cy_px": float(k[1, 2]),
    }
