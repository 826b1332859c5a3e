"""ROS: a CameraInfo YAML per camera and a static tf of every camera and sensor.

``<id>.yaml`` is the ``camera_calibration_parsers`` format of ``sensor_msgs/CameraInfo``
(``image_width``, ``image_height``, ``camera_name``, ``camera_matrix``,
``distortion_model: plumb_bob``, ``distortion_coefficients`` k1 k2 p1 p2 k3,
``rectification_matrix`` (identity: a monocular camera) and ``projection_matrix``
([K | 0])). ``tf_static.yaml`` lists ``geometry_msgs/TransformStamped`` entries: header
``frame_id`` the map frame (``map_enu`` or ``utm_<zone>``), ``child_frame_id``
``<id>_optical`` (REP 103's optical frame: x right, y down, z forward) or the sensor's id,
and the child's pose in the map (translation, quaternion x y z w), which is what a
``static_transform_publisher`` takes; ``georeference.yaml`` says where the map frame is.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from roadsync.errors import InputError, read_text_file
from roadsync.export.common import ExportedCamera, Readback, number_list, write_folder
from roadsync.export.frames import ExportSite, Pose, header
from roadsync.geometry.distortion import check_coefficients

__all__ = ["read_ros", "write_ros"]


def _matrix(rows: int, cols: int, data: Any) -> dict[str, Any]:
    return {"rows": rows, "cols": cols, "data": [float(x) for x in np.asarray(data).reshape(-1)]}


def _tf(parent: str, child: str, pose: Pose) -> dict[str, Any]:
    m = pose.matrix_wrt_parent()
    q = Rotation.from_matrix(m[:3, :3]).as_quat()  # x y z w
    return {
        "header": {"frame_id": parent},
        "child_frame_id": child,
        "transform": {
            "translation": dict(zip("xyz", (float(v) for v in m[:3, 3]), strict=True)),
            "rotation": dict(zip("xyzw", (float(v) for v in q), strict=True)),
        },
    }


def write_ros(site: ExportSite, out: str | Path) -> Path:
    root = site.frame.name
    files: dict[str, Any] = {}
    transforms = []
    for cid, cam in site.cameras.items():
        pin = cam.pinhole()
        files[f"{cid}.yaml"] = {
            "image_width": int(cam.width),
            "image_height": int(cam.height),
            "camera_name": cid,
            "camera_matrix": _matrix(3, 3, pin.K),
            "distortion_model": "plumb_bob",
            "distortion_coefficients": _matrix(1, 5, check_coefficients(pin.dist)),
            "rectification_matrix": _matrix(3, 3, np.eye(3)),
            "projection_matrix": _matrix(3, 4, np.hstack([pin.K, np.zeros((3, 1))])),
        }
        transforms.append(_tf(root, f"{cid}_optical", site.camera_pose(cam)))
    for sid, s in site.sensors.items():
        transforms.append(_tf(root, sid, site.sensor_pose(s)))
    files["tf_static.yaml"] = {"transforms": transforms}
    files["georeference.yaml"] = header(site, "ros")

    def fill(folder: Path) -> None:
        for name, data in files.items():
            (folder / name).write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")

    return write_folder(out, fill)


def _yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(read_text_file(str(path), "ROS YAML file"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(
            f"not valid YAML: {exc}", file=str(path), row=mark.line + 1 if mark else None
        ) from None


def read_ros(folder: str | Path) -> Readback:
    d = Path(folder)
    tf_file = d / "tf_static.yaml"
    tf = _yaml(tf_file)
    if not isinstance(tf, dict) or not isinstance(tf.get("transforms"), list):
        raise InputError("expected 'transforms'", file=str(tf_file), column="transforms")
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    frame = ""
    for i, entry in enumerate(tf["transforms"]):
        where = f"transforms[{i}]"
        try:
            tr, rot = entry["transform"]["translation"], entry["transform"]["rotation"]
            child, frame = str(entry["child_frame_id"]), str(entry["header"]["frame_id"])
            t = number_list([tr[k] for k in "xyz"], 3, str(tf_file), where + ".translation")
            q = number_list([rot[k] for k in "xyzw"], 4, str(tf_file), where + ".rotation")
        except (KeyError, TypeError):
            raise InputError(
                "expected header.frame_id, child_frame_id, transform.translation "
                "x y z and transform.rotation x y z w",
                file=str(tf_file),
                column=where,
            ) from None
        r_c2m = Rotation.from_quat(q).as_matrix()
        poses[child] = (r_c2m.T, -r_c2m.T @ t)
    cams: dict[str, ExportedCamera] = {}
    for p in sorted(d.glob("*.yaml")):
        if p.name in ("tf_static.yaml", "georeference.yaml"):
            continue
        info = _yaml(p)
        if not isinstance(info, dict):
            raise InputError("expected a CameraInfo mapping", file=str(p))
        cid = str(info.get("camera_name", p.stem))
        if f"{cid}_optical" not in poses:
            raise InputError(
                f"no tf for {cid}_optical in {tf_file.name}", file=str(p), column="camera_name"
            )
        if info.get("distortion_model") != "plumb_bob":
            raise InputError(
                "expected distortion_model plumb_bob", file=str(p), column="distortion_model"
            )
        k = number_list((info.get("camera_matrix") or {}).get("data"), 9, str(p), "camera_matrix")
        dist = number_list(
            (info.get("distortion_coefficients") or {}).get("data"),
            (4, 5),
            str(p),
            "distortion_coefficients",
        )
        r, t = poses.pop(f"{cid}_optical")
        cams[cid] = ExportedCamera(
            cid,
            int(info.get("image_width", 0)),
            int(info.get("image_height", 0)),
            k.reshape(3, 3),
            np.concatenate([dist, np.zeros(5)])[:5],
            r,
            t,
        )
    geo = _yaml(d / "georeference.yaml") if (d / "georeference.yaml").exists() else {}
    return Readback(frame, dict((geo or {}).get("georeference", {})), cams, poses)
