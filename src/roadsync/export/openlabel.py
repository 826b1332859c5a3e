"""ASAM OpenLABEL 1.0: ``coordinate_systems`` and ``streams``, as TUMTraf writes them.

The map frame is the root (``scene_cs``; its WGS84 anchor or UTM zone under the
document's ``metadata.georeference``); each camera and sensor is a ``sensor_cs`` child
with ``pose_wrt_parent.matrix4x4`` (16 numbers, row-major). Two conventions
(``metadata.roadsync.pose_convention`` says which one a file has):

- ``tumtraf`` (the default, as the TUMTraf dataset writes its files): a camera's
  ``pose_wrt_parent`` takes the parent's coordinates into the camera's (the extrinsic,
  x_cam = M x_parent, so that K @ M[:3] is the camera's projection matrix from the
  parent), a LiDAR's or other sensor's takes the sensor's coordinates into the parent's;
  ``camera_matrix_3x4`` as 3 rows of 4;
- ``standard`` (OpenLABEL's text: every ``pose_wrt_parent`` is the child's pose in its
  parent, child -> parent); ``camera_matrix_3x4`` as the schema's 12 numbers.

A camera's frame is OpenCV's (x right, y down, z forward). Each camera's stream carries
``intrinsics_pinhole``: ``width_px``, ``height_px``, ``camera_matrix_3x4`` ([K | 0]) and
``distortion_coeffs_1xN`` (OpenCV k1 k2 p1 p2 k3). ``read_openlabel`` reads both: the
file's own ``metadata.roadsync.pose_convention``, else TUMTraf's layout where the
camera matrices are nested 3 rows of 4 (as TUMTraf writes them), else the standard's.
Validated against the relevant part of the OpenLABEL 1.0 JSON schema
(``openlabel_subset.schema.json`` here).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from roadsync.errors import InputError, RoadsyncError, read_text_file
from roadsync.export.common import ExportedCamera, Readback, number_list
from roadsync.export.frames import ExportSite, georeference, header
from roadsync.geometry.distortion import check_coefficients
from roadsync.io.cameras_json import write_json_atomic

__all__ = [
    "CONVENTIONS",
    "openlabel_document",
    "openlabel_schema",
    "read_openlabel",
    "write_openlabel",
]

CONVENTIONS = ("tumtraf", "standard")

_CAMERA_POSE = {
    "tumtraf": "parent -> camera (x_cam = M x_parent; K @ M[:3] is the projection matrix)",
    "standard": "camera -> parent (the camera's pose in its parent)",
}
_SENSOR_POSE = "sensor -> parent (the sensor's pose in its parent)"


def _convention(convention: str) -> str:
    if convention not in CONVENTIONS:
        raise RoadsyncError(
            f"--openlabel-convention: expected tumtraf or standard, got {convention!r}"
        )
    return convention


def openlabel_schema() -> dict[str, Any]:
    """The shipped part of the OpenLABEL 1.0 JSON schema (coordinate systems, streams,
    their properties)."""
    text = resources.files("roadsync.export").joinpath("openlabel_subset.schema.json")
    return dict(json.loads(text.read_text(encoding="utf-8")))


def openlabel_document(site: ExportSite, convention: str = "tumtraf") -> dict[str, Any]:
    """The document in ``convention`` (``tumtraf`` or ``standard``, see the module)."""
    tumtraf = _convention(convention) == "tumtraf"
    root = site.frame.name
    cs: dict[str, Any] = {root: {"type": "scene_cs", "parent": "", "children": []}}
    streams: dict[str, Any] = {}
    for cid, cam in site.cameras.items():
        pose = site.camera_pose(cam)
        pin = cam.pinhole()
        cs[root]["children"].append(cid)
        m = pose.matrix_to_sensor() if tumtraf else pose.matrix_wrt_parent()
        cs[cid] = {
            "type": "sensor_cs",
            "parent": root,
            "children": [],
            "pose_wrt_parent": {"matrix4x4": m.reshape(-1).tolist()},
        }
        k34 = np.hstack([pin.K, np.zeros((3, 1))])
        streams[cid] = {
            "description": f"roadsync camera {cid} ({cam.status})",
            "uri": "",
            "type": "camera",
            "stream_properties": {
                "intrinsics_pinhole": {
                    "width_px": int(cam.width),
                    "height_px": int(cam.height),
                    "camera_matrix_3x4": k34.tolist() if tumtraf else k34.reshape(-1).tolist(),
                    "distortion_coeffs_1xN": list(check_coefficients(pin.dist)),
                }
            },
        }
    for sid, s in site.sensors.items():
        pose = site.sensor_pose(s)
        cs[root]["children"].append(sid)
        cs[sid] = {
            "type": "sensor_cs",
            "parent": root,
            "children": [],
            "pose_wrt_parent": {"matrix4x4": pose.matrix_wrt_parent().reshape(-1).tolist()},
        }
        kind = s.kind if s.kind in ("lidar", "radar") else "other"
        streams[sid] = {"description": f"roadsync sensor {sid}", "uri": "", "type": kind}
    meta = {"schema_version": "1.0.0", "annotator": header(site, "openlabel")["exported_by"]}
    meta.update({"comment": f"site {site.site}", "georeference": georeference(site)})
    meta["roadsync"] = {
        "pose_convention": convention,
        "camera_pose_wrt_parent": _CAMERA_POSE[convention],
        "sensor_pose_wrt_parent": _SENSOR_POSE,
        "camera_frame": "OpenCV: x right, y down, z forward",
    }
    return {"openlabel": {"metadata": meta, "coordinate_systems": cs, "streams": streams}}


def validate_openlabel(doc: Any, file: str = "<openlabel>") -> None:
    """Refuse a document that breaks the shipped OpenLABEL schema (jsonschema), naming
    the path of the first violation."""
    import jsonschema

    validator = jsonschema.Draft7Validator(openlabel_schema())
    errors = sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        where = "/".join(str(p) for p in e.absolute_path) or "<root>"
        raise InputError(f"not OpenLABEL 1.0: {e.message}", file=file, column=where)


def write_openlabel(
    site: ExportSite, out: str | Path, validate: bool = True, convention: str = "tumtraf"
) -> Path:
    doc = openlabel_document(site, convention)
    if validate:
        validate_openlabel(doc)
    return write_json_atomic(out, doc)


def _rigid_inverse(m: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def _detect(ol: dict[str, Any], streams: dict[str, Any], file: str) -> str:
    """The file's convention: its own ``metadata.roadsync.pose_convention``, else
    TUMTraf's where a camera matrix is nested 3 rows of 4 (as TUMTraf writes it), else
    the standard's."""
    meta = ol.get("metadata")
    said = meta.get("roadsync") if isinstance(meta, dict) else None
    said = said if isinstance(said, dict) else {}
    if "pose_convention" in said:
        conv = said["pose_convention"]
        if conv not in CONVENTIONS:
            raise InputError(
                f"expected tumtraf or standard, got {conv!r}",
                file=file,
                column="metadata/roadsync/pose_convention",
            )
        return str(conv)
    for st in streams.values():
        props = (st or {}).get("stream_properties") if isinstance(st, dict) else None
        intr = props.get("intrinsics_pinhole") if isinstance(props, dict) else None
        k = intr.get("camera_matrix_3x4") if isinstance(intr, dict) else None
        if isinstance(k, list) and k and all(isinstance(row, list) for row in k):
            return "tumtraf"
    return "standard"


def read_openlabel(path: str | Path, convention: str = "auto") -> Readback:
    """The cameras of an OpenLABEL file, poses composed up to the root. ``convention``:
    ``auto`` (the file's ``metadata.roadsync.pose_convention``, else TUMTraf's layout
    where the camera matrices are 3 rows of 4, else the standard's), ``tumtraf`` or
    ``standard`` (see the module)."""
    file = str(path)
    try:
        doc = json.loads(read_text_file(file, "OpenLABEL file"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", file=file, row=exc.lineno) from None
    ol = doc.get("openlabel") if isinstance(doc, dict) else None
    if not isinstance(ol, dict):
        raise InputError("expected an object with 'openlabel'", file=file, column="openlabel")
    css = ol.get("coordinate_systems") or {}
    streams = ol.get("streams") or {}
    if not isinstance(css, dict) or not isinstance(streams, dict):
        raise InputError("expected objects", file=file, column="coordinate_systems")
    conv = _detect(ol, streams, file) if convention == "auto" else _convention(convention)

    def is_camera(name: str) -> bool:
        st = streams.get(name)
        props = (st or {}).get("stream_properties") if isinstance(st, dict) else None
        return isinstance(props, dict) and isinstance(props.get("intrinsics_pinhole"), dict)

    def to_root(name: str, depth: int = 0) -> tuple[np.ndarray, str]:
        """4 x 4 from ``name``'s coordinates into the root's."""
        entry = css.get(name)
        if not isinstance(entry, dict) or depth > 32:
            raise InputError(f"no coordinate system {name!r}", file=file, column=name)
        parent = entry.get("parent") or ""
        if not parent:
            return np.eye(4), name
        m = number_list(
            (entry.get("pose_wrt_parent") or {}).get("matrix4x4"),
            16,
            file,
            f"coordinate_systems/{name}/pose_wrt_parent/matrix4x4",
        ).reshape(4, 4)
        if conv == "tumtraf" and is_camera(name):
            m = _rigid_inverse(m)  # the file's parent -> camera
        up, root = to_root(parent, depth + 1)
        return up @ m, root

    cams: dict[str, ExportedCamera] = {}
    sensors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    root_name = ""
    for sid, st in streams.items():
        if sid not in css:
            continue
        pose, root_name = to_root(sid)
        r = pose[:3, :3].T
        t = -r @ pose[:3, 3]
        props = (st or {}).get("stream_properties", {}) if isinstance(st, dict) else {}
        intr = props.get("intrinsics_pinhole") if isinstance(props, dict) else None
        if not isinstance(intr, dict):
            sensors[sid] = (r, t)
            continue
        where = f"streams/{sid}/stream_properties/intrinsics_pinhole"
        k = number_list(intr.get("camera_matrix_3x4"), 12, file, where + "/camera_matrix_3x4")
        d = intr.get("distortion_coeffs_1xN", [0.0] * 5)
        dist = number_list(d, (4, 5, 8), file, where + "/distortion_coeffs_1xN")
        cams[sid] = ExportedCamera(
            sid,
            int(intr.get("width_px", 0)),
            int(intr.get("height_px", 0)),
            k.reshape(3, 4)[:, :3],
            np.concatenate([dist, np.zeros(5)])[:5],
            r,
            t,
        )
    geo = (ol.get("metadata") or {}).get("georeference", {})
    return Readback(root_name, geo if isinstance(geo, dict) else {}, cams, sensors)
