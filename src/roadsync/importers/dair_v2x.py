"""DAIR-V2X / V2X-Seq (infrastructure side): labels and calibration -> a site folder.

Input: the side's folder with ``data_info.json`` (a list of frames, each with
``pointcloud_timestamp`` or ``image_timestamp`` (microseconds, as the dataset writes
them; milliseconds and seconds are recognised by size), ``label_lidar_std_path``,
optionally ``label_camera_std_path``, ``calib_camera_intrinsic_path``,
``calib_virtuallidar_to_camera_path`` and ``calib_virtuallidar_to_world_path``, paths
relative to the folder). A label file is a list of objects with ``type``,
``3d_location`` (x, y, z: the box's centre in the virtual LiDAR's frame, z up),
``3d_dimensions`` (l, w, h), ``rotation`` (yaw about z, radians, from x) and, in V2X-Seq,
``track_id`` (needed: DAIR-V2X-I's single frames have no tracks); a camera label's
``2d_box`` (xmin, ymin, xmax, ymax) with the same ``track_id`` becomes the camera's box,
else the 3D boxes are projected through the calibration (``cam_K``, virtual LiDAR ->
camera). The dataset publishes no WGS84 position of its frames: ``--origin
LAT,LON,HEADING`` places the world frame (``virtuallidar_to_world``'s; the virtual LiDAR's
own where the files have none): its origin and the heading of its x axis.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from roadsync.errors import InputError, RoadsyncError, read_text_file
from roadsync.export.dair_v2x import read_intrinsic, read_transform
from roadsync.importers.common import (
    VEHICLE_CLASSES,
    CameraTruth,
    Georef,
    Labels,
    boxes_from_cuboids,
    reference_rows,
    truth_camera,
    write_site,
)

__all__ = ["import_dair_v2x"]


def _json(path: Path) -> Any:
    try:
        return json.loads(read_text_file(str(path), "DAIR-V2X file"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", file=str(path), row=exc.lineno) from None


def _seconds(v: Any, file: str, where: str) -> float:
    try:
        t = float(v)
    except (TypeError, ValueError):
        t = math.nan
    if not math.isfinite(t) or t < 0:
        raise InputError(f"expected a timestamp, got {v!r}", file=file, column=where)
    if t >= 1e14:
        return t / 1e6  # microseconds, as the dataset writes them
    if t >= 1e11:
        return t / 1e3
    return t


def _num(d: Any, key: str, file: str, where: str) -> float:
    v: Any = d.get(key) if isinstance(d, dict) else None
    try:
        x = float(v)  # the dataset writes some numbers as strings
    except (TypeError, ValueError):
        x = math.nan
    if not math.isfinite(x):
        raise InputError(f"expected a number, got {v!r}", file=file, column=f"{where}.{key}")
    return x


def _objects(path: Path) -> list[dict[str, Any]]:
    data = _json(path)
    if not isinstance(data, list):
        raise InputError("expected a list of labelled objects", file=str(path))
    return data


def _rel(folder: Path, frame: dict[str, Any], key: str, file: str, i: int) -> Path | None:
    v = frame.get(key)
    if v is None:
        return None
    if not isinstance(v, str) or not v:
        raise InputError(f"expected a path, got {v!r}", file=file, row=i + 1, column=key)
    return folder / v


def import_dair_v2x(
    folder: str | Path,
    out: str | Path,
    origin: tuple[float, float, float] | None,
    camera_id: str = "cam-1",
    boxes: str = "auto",
    intrinsics: bool = True,
    all_classes: bool = False,
    name: str | None = None,
    initial: str = "none",
    max_hidden: float = 0.8,
) -> Path:
    """Build a site folder (the contract's) from a DAIR-V2X / V2X-Seq infrastructure
    folder."""
    if origin is None:
        raise RoadsyncError(
            "DAIR-V2X publishes no WGS84 position of its frames: give --origin "
            "LAT,LON,HEADING (the world frame's origin and the heading of its x axis)"
        )
    if boxes not in ("auto", "labels", "projected"):
        raise RoadsyncError(f"--boxes: expected auto, labels or projected, got {boxes!r}")
    d = Path(folder)
    info_path = d / "data_info.json"
    info = _json(info_path)
    if not isinstance(info, list) or not info:
        raise InputError("expected a non-empty list of frames", file=str(info_path))
    file = str(info_path)
    rows: list[dict[str, Any]] = []
    two_d: list[dict[str, Any]] = []
    calib: tuple[Any, ...] | None = None
    for i, frame in enumerate(info):
        if not isinstance(frame, dict):
            raise InputError("expected an object", file=file, row=i + 1)
        tkey = "pointcloud_timestamp" if "pointcloud_timestamp" in frame else "image_timestamp"
        t = _seconds(frame.get(tkey), file, f"[{i}].{tkey}")
        lab = _rel(d, frame, "label_lidar_std_path", file, i)
        if lab is None:
            raise InputError("no 3D labels", file=file, row=i + 1, column="label_lidar_std_path")
        paths = {
            k: _rel(d, frame, k, file, i)
            for k in (
                "calib_camera_intrinsic_path",
                "calib_virtuallidar_to_camera_path",
                "calib_virtuallidar_to_world_path",
            )
        }
        if calib is None and paths["calib_camera_intrinsic_path"] is not None:
            if paths["calib_virtuallidar_to_camera_path"] is None:
                raise InputError(
                    "a camera intrinsic without virtuallidar_to_camera",
                    file=file,
                    row=i + 1,
                    column="calib_virtuallidar_to_camera_path",
                )
            k, dist, w, h = read_intrinsic(paths["calib_camera_intrinsic_path"])
            r, tr = read_transform(paths["calib_virtuallidar_to_camera_path"])
            v2w = (
                read_transform(paths["calib_virtuallidar_to_world_path"])
                if paths["calib_virtuallidar_to_world_path"] is not None
                else None
            )
            calib = (k, dist, w, h, r, tr, v2w, paths["calib_camera_intrinsic_path"])
        for j, obj in enumerate(_objects(lab)):
            where = f"[{j}]"
            cls_raw = str(obj.get("type", "")).lower() if isinstance(obj, dict) else ""
            cls = VEHICLE_CLASSES.get(cls_raw, cls_raw if all_classes else None)
            if cls is None:
                continue
            if obj.get("track_id") is None:
                raise InputError(
                    "no track_id (DAIR-V2X-I's single frames have no tracks: use V2X-Seq)",
                    file=str(lab),
                    row=j + 1,
                    column="track_id",
                )
            loc, dim = obj.get("3d_location"), obj.get("3d_dimensions")
            x, y, z = (_num(loc, a, str(lab), where + ".3d_location") for a in "xyz")
            ln, wd, ht = (_num(dim, a, str(lab), where + ".3d_dimensions") for a in "lwh")
            if min(ln, wd, ht) <= 0:
                raise InputError(
                    f"expected sizes > 0, got {dim!r}",
                    file=str(lab),
                    row=j + 1,
                    column="3d_dimensions",
                )
            yaw = _num(obj, "rotation", str(lab), where)
            q = Rotation.from_rotvec([0.0, 0.0, yaw]).as_quat()
            rows.append(
                {
                    "timestamp": t,
                    "track_id": str(obj["track_id"]),
                    "x": x,
                    "y": y,
                    "z": z,
                    "qx": q[0],
                    "qy": q[1],
                    "qz": q[2],
                    "qw": q[3],
                    "length_m": ln,
                    "width_m": wd,
                    "height_m": ht,
                    "class": cls,
                }
            )
        cam_lab = _rel(d, frame, "label_camera_std_path", file, i)
        if cam_lab is not None and boxes != "projected":
            for j, obj in enumerate(_objects(cam_lab)):
                cls_raw = str(obj.get("type", "")).lower() if isinstance(obj, dict) else ""
                cls = VEHICLE_CLASSES.get(cls_raw, cls_raw if all_classes else None)
                if cls is None or obj.get("track_id") is None:
                    continue
                b = obj.get("2d_box")
                x1, y1, x2, y2 = (
                    _num(b, a, str(cam_lab), f"[{j}].2d_box")
                    for a in ("xmin", "ymin", "xmax", "ymax")
                )
                if x2 <= x1 or y2 <= y1:
                    continue  # a degenerate box: the contract's reader would drop it
                two_d.append(
                    {
                        "timestamp": t,
                        "track_id": str(obj["track_id"]),
                        "x1": x1,
                        "y1": y1,
                        "x2": x2,
                        "y2": y2,
                        "score": 1.0,
                        "class": cls,
                    }
                )
    if calib is None:
        raise InputError(
            "no camera calibration in any frame", file=file, column="calib_camera_intrinsic_path"
        )
    k, dist, w, h, r, tr, v2w, kfile = calib
    if not (w and h):
        raise InputError("expected the image's width and height", file=str(kfile), column="width")
    labels = Labels.from_records(rows)
    if labels.rows.empty:
        raise InputError("the labels hold no vehicle", file=file)
    to_world = np.eye(4)
    if v2w is not None:
        to_world[:3, :3], to_world[:3, 3] = v2w
    georef = Georef("enu", lat0=origin[0], lon0=origin[1], heading_deg=origin[2])
    p = k @ np.hstack([r, tr.reshape(3, 1)])
    cam = CameraTruth(camera_id, w, h, k, r, tr, p)
    use_2d = boxes == "labels" or (boxes == "auto" and bool(two_d))
    if boxes == "labels" and not two_d:
        raise InputError(
            "no camera labels with track_id", file=file, column="label_camera_std_path"
        )
    cam_boxes = (
        pd.DataFrame(two_d).sort_values(["timestamp", "track_id"]).reset_index(drop=True)
        if use_2d
        else boxes_from_cuboids(cam, labels, max_hidden=max_hidden)
    )
    ref = reference_rows(labels, to_world, georef)
    up = Rotation.from_quat(labels.rows[["qx", "qy", "qz", "qw"]].to_numpy(float)).as_matrix()[
        :, :, 2
    ]
    feet = (
        labels.rows[["x", "y", "z"]].to_numpy(float)
        - 0.5 * labels.rows["height_m"].to_numpy(float)[:, None] * up
    )
    feet = feet @ to_world[:3, :3].T + to_world[:3, 3]
    truth = truth_camera(cam, to_world, georef, feet)
    if use_2d and np.any(dist):  # the labelled boxes are in the image through the lens
        truth = replace(truth, dist=tuple(float(x) for x in dist))
    source = {
        "dataset": "DAIR-V2X",
        "folder": str(d),
        "georeference": georef.describe(),
        "boxes": {camera_id: "2D labels" if use_2d else "3D labels projected"},
        "frames": len(info),
        "labels": str(info_path),
    }
    return write_site(
        out,
        name or f"dair-v2x-{d.name}",
        ref,
        [(cam, cam_boxes, truth)],
        intrinsics,
        source,
        initial,
    )
