"""DAIR-V2X (infrastructure side): the JSON calibration files its dev-kit reads, in the
dataset's layout.

The dataset names its files by frame (``calib/camera_intrinsic/000000.json``, ...) and
lists the frames in ``data_info.json``; so does the export: one frame a camera
(``frame_id`` ``000000``, ``000001``, ... in the cameras' order), its entry in
``data_info.json`` with ``frame_id``, ``camera_id`` (the roadsync camera's id) and the
paths ``calib_camera_intrinsic_path``, ``calib_virtuallidar_to_camera_path``,
``calib_virtuallidar_to_world_path`` (relative to the folder, as the dataset writes them;
a calibration has no image, point cloud, labels or timestamps, so those keys are left
out: add them beside your own frames). Per frame, under ``calib/``:
``camera_intrinsic/<frame>.json`` (``cam_K``: K's 9 numbers row-major; ``cam_D``: OpenCV
k1 k2 p1 p2 k3; ``width``, ``height``; ``P``: [K | 0]), ``virtuallidar_to_camera/<frame>.json``
and ``virtuallidar_to_world/<frame>.json`` (``rotation``: 3 x 3, ``translation``: 3 x 1,
x_to = R x_from + t, as the dev-kit's ``get_calibs`` reads them). roadsync has no LiDAR
frame of its own: the "virtual LiDAR" is the site's ENU frame at the export's origin (x
east, y north, z up), and the "world" the export's map frame (``--frame``: the same ENU
frame, then ``virtuallidar_to_world`` is the identity, or UTM). ``roadsync import
dair-v2x`` reads such a folder back once labels are added to its frames.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from roadsync.errors import InputError, read_text_file
from roadsync.export.common import ExportedCamera, Readback, number_list, write_folder
from roadsync.export.frames import ExportSite, MapFrame, header
from roadsync.geometry.distortion import check_coefficients

__all__ = ["read_dair_v2x", "write_dair_v2x"]

_CALIB = ("camera_intrinsic", "virtuallidar_to_camera", "virtuallidar_to_world")


def _rt(r: np.ndarray, t: np.ndarray) -> dict[str, Any]:
    return {
        "rotation": np.asarray(r, dtype=float).tolist(),
        "translation": np.asarray(t, dtype=float).reshape(3, 1).tolist(),
    }


def write_dair_v2x(site: ExportSite, out: str | Path) -> Path:
    enu = replace(site, frame=MapFrame("enu", site.frame.lat0, site.frame.lon0, site.alt_m))
    files: dict[str, Any] = {}
    info: list[dict[str, Any]] = []
    for i, (cid, cam) in enumerate(site.cameras.items()):
        frame = f"{i:06d}"
        pin = cam.pinhole()
        pose = enu.camera_pose(cam)
        # the virtual LiDAR (the ENU frame at the origin) in the world (the map frame),
        # such that world -> virtual LiDAR -> camera is the camera's own pose in the
        # world: the identity for an ENU world; for UTM, where no one rigid transform
        # holds the projection's scale over the site, a camera's file is exact for it
        world = site.camera_pose(cam)
        r_vw = world.R.T @ pose.R
        to_world = _rt(r_vw, world.R.T @ (pose.t - world.t))
        files[f"camera_intrinsic/{frame}.json"] = {
            "header": header(site, "dair-v2x"),
            "width": int(cam.width),
            "height": int(cam.height),
            "cam_K": pin.K.reshape(-1).tolist(),
            "cam_D": list(check_coefficients(pin.dist)),
            "P": np.hstack([pin.K, np.zeros((3, 1))]).reshape(-1).tolist(),
        }
        files[f"camera_intrinsic/{frame}.json"]["camera_id"] = cid
        files[f"virtuallidar_to_camera/{frame}.json"] = _rt(pose.R, pose.t)
        files[f"virtuallidar_to_world/{frame}.json"] = to_world
        entry: dict[str, Any] = {"frame_id": frame, "camera_id": cid}
        for kind in _CALIB:
            entry[f"calib_{kind}_path"] = f"calib/{kind}/{frame}.json"
        info.append(entry)

    def fill(folder: Path) -> None:
        for name, data in files.items():
            p = folder / "calib" / name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        (folder / "data_info.json").write_text(json.dumps(info, indent=2) + "\n", "utf-8")
        (folder / "georeference.json").write_text(
            json.dumps(header(site, "dair-v2x"), indent=2) + "\n", encoding="utf-8"
        )

    return write_folder(out, fill)


def _json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(read_text_file(str(path), "DAIR-V2X calibration"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", file=str(path), row=exc.lineno) from None
    if not isinstance(data, dict):
        raise InputError("expected a JSON object", file=str(path))
    return data


def read_transform(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a DAIR-V2X ``rotation``/``translation`` file (also under ``transform``,
    as some of the dataset's files nest it)."""
    d = _json(path)
    d = d.get("transform", d) if isinstance(d.get("transform"), dict) else d
    r = number_list(d.get("rotation"), 9, str(path), "rotation").reshape(3, 3)
    t = number_list(d.get("translation"), 3, str(path), "translation")
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) <= 0:
        raise InputError("'rotation' is not a rotation matrix", file=str(path), column="rotation")
    return r, t


def read_intrinsic(path: Path) -> tuple[np.ndarray, np.ndarray, int, int]:
    """(K, dist, width, height) of a DAIR-V2X ``camera_intrinsic`` file."""
    d = _json(path)
    k = number_list(d.get("cam_K"), 9, str(path), "cam_K").reshape(3, 3)
    raw = d.get("cam_D", [0.0] * 5)
    dist = number_list(raw, (4, 5), str(path), "cam_D")
    w, h = d.get("width", 0), d.get("height", 0)
    return k, np.concatenate([dist, np.zeros(5)])[:5], int(w or 0), int(h or 0)


def _frames(folder: Path) -> list[tuple[str, dict[str, Path]]]:
    """(camera id, its three calibration files) of each camera of ``data_info.json``
    (the first frame of a camera: the calibration is a camera's, not a frame's)."""
    info_path = folder / "data_info.json"
    try:
        info = json.loads(read_text_file(str(info_path), "DAIR-V2X data_info.json"))
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not valid JSON: {exc.msg}", file=str(info_path), row=exc.lineno
        ) from None
    if not isinstance(info, list):
        raise InputError("expected a list of frames", file=str(info_path))
    out: dict[str, dict[str, Path]] = {}
    for i, entry in enumerate(info):
        if not isinstance(entry, dict) or entry.get("calib_camera_intrinsic_path") is None:
            continue
        cid = str(entry.get("camera_id", entry.get("frame_id", i)))
        if cid in out:
            continue
        paths: dict[str, Path] = {}
        for kind in _CALIB:
            v = entry.get(f"calib_{kind}_path")
            if not isinstance(v, str) or not v:
                raise InputError(
                    f"expected a path, got {v!r}",
                    file=str(info_path),
                    row=i + 1,
                    column=f"calib_{kind}_path",
                )
            paths[kind] = folder / v
        out[cid] = paths
    return list(out.items())


def read_dair_v2x(folder: str | Path) -> Readback:
    """The cameras of a DAIR-V2X folder (``data_info.json`` and its calibration files)."""
    d = Path(folder)
    cams: dict[str, ExportedCamera] = {}
    for cid, paths in _frames(d):
        k, dist, w, h = read_intrinsic(paths["camera_intrinsic"])
        r_vc, t_vc = read_transform(paths["virtuallidar_to_camera"])
        r_vw, t_vw = read_transform(paths["virtuallidar_to_world"])
        # world -> virtual LiDAR -> camera
        r = r_vc @ r_vw.T
        t = t_vc - r @ t_vw
        cams[cid] = ExportedCamera(cid, w, h, k, dist, r, t)
    gp = d / "georeference.json"
    geo = _json(gp) if gp.exists() else {}
    return Readback(str(geo.get("frame", "")), dict(geo.get("georeference", {})), cams)
