"""ASAM OpenLABEL 1.0: ``coordinate_systems`` and ``streams``, as TUMTraf writes them.

The map frame is the root (``scene_cs``; its WGS84 anchor or UTM zone under the
document's ``metadata.georeference``); each camera and sensor is a ``sensor_cs`` child
with ``pose_wrt_parent.matrix4x4`` (16 numbers, row-major): the sensor's pose in the
map, i.e. the transform of the sensor's coordinates into the map's (OpenLABEL's
convention; TUMTraf's own files write their LiDAR that way and their cameras the other way
round, see ``roadsync.importers.tumtraf``). A camera's frame is OpenCV's (x right, y down,
z forward). Each camera's stream carries ``intrinsics_pinhole``: ``width_px``,
``height_px``, ``camera_matrix_3x4`` ([K | 0], 12 numbers row-major as the
standard's schema has it; TUMTraf nests them as 3 rows of 4, which ``read_openlabel``
reads too) and ``distortion_coeffs_1xN`` (OpenCV k1 k2 p1 p2 k3). Validated against the
relevant part of the OpenLABEL 1.0 JSON schema (``openlabel_subset.schema.json`` here).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from roadsync.errors import InputError, read_text_file
from roadsync.export.common import ExportedCamera, Readback, number_list
from roadsync.export.frames import ExportSite, header
from roadsync.geometry.distortion import check_coefficients
from roadsync.io.cameras_json import write_json_atomic

__all__ = ["openlabel_document", "openlabel_schema", "read_openlabel", "write_openlabel"]


def openlabel_schema() -> dict[str, Any]:
    """The shipped part of the OpenLABEL 1.0 JSON schema (coordinate systems, streams,
    their properties)."""
    text = resources.files("roadsync.export").joinpath("openlabel_subset.schema.json")
    return dict(json.loads(text.read_text(encoding="utf-8")))


def openlabel_document(site: ExportSite) -> dict[str, Any]:
    root = site.frame.name
    cs: dict[str, Any] = {root: {"type": "scene_cs", "parent": "", "children": []}}
    streams: dict[str, Any] = {}
    for cid, cam in site.cameras.items():
        pose = site.camera_pose(cam)
        pin = cam.pinhole()
        cs[root]["children"].append(cid)
        cs[cid] = {
            "type": "sensor_cs",
            "parent": root,
            "children": [],
            "pose_wrt_parent": {"matrix4x4": pose.matrix_wrt_parent().reshape(-1).tolist()},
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
                    "camera_matrix_3x4": k34.reshape(-1).tolist(),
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
    meta.update({"comment": f"site {site.site}", "georeference": site.frame.describe()})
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


def write_openlabel(site: ExportSite, out: str | Path, validate: bool = True) -> Path:
    doc = openlabel_document(site)
    if validate:
        validate_openlabel(doc)
    return write_json_atomic(out, doc)


def read_openlabel(path: str | Path) -> Readback:
    """The cameras of an OpenLABEL file: poses composed up to the root (each camera's
    pose_wrt_parent as OpenLABEL defines it, the child's pose in its parent)."""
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

    def to_root(name: str, depth: int = 0) -> tuple[np.ndarray, str]:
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
