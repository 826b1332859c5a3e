"""OpenCV ``cv::FileStorage`` YAML: one file with every camera, read by ``cv2.FileStorage``.

``cameras`` is a sequence of maps: ``id``, ``image_width``, ``image_height``,
``camera_matrix`` (3 x 3), ``distortion_coefficients`` (1 x 5, k1 k2 p1 p2 k3), ``R``
(3 x 3, map -> camera), ``rvec`` (Rodrigues of R) and ``tvec`` (3 x 1): what
``cv2.projectPoints(points_map, rvec, tvec, camera_matrix, distortion_coefficients)``
takes. Sensors go under ``sensors`` with ``R`` and ``tvec``. Numbers are written with 17
significant digits (doubles round-trip exactly).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from roadsync.errors import InputError, read_text_file
from roadsync.export.common import ExportedCamera, Readback, number_list
from roadsync.export.frames import ExportSite
from roadsync.geometry.distortion import check_coefficients
from roadsync.io.atomic import atomic_write

__all__ = ["read_opencv_yaml", "write_opencv_yaml"]


def _num(x: float) -> str:
    s = repr(float(x))
    if "e" in s and "." not in s.split("e")[0]:  # 1e-05 -> 1.0e-05 (a YAML 1.1 float)
        m, e = s.split("e")
        s = f"{m}.0e{e}"
    return s


def _mat(name: str, m: Any, indent: str) -> str:
    a = np.atleast_2d(np.asarray(m, dtype=float))
    data = ", ".join(_num(v) for v in a.reshape(-1))
    return (
        f"{indent}{name}: !!opencv-matrix\n{indent}   rows: {a.shape[0]}\n"
        f"{indent}   cols: {a.shape[1]}\n{indent}   dt: d\n{indent}   data: [ {data} ]\n"
    )


def _q(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def opencv_yaml_text(site: ExportSite) -> str:
    out = ["%YAML:1.0\n---\n", f"frame: {_q(site.frame.name)}\n", "georeference:\n"]
    for k, v in site.frame.describe().items():
        text = _num(v) if isinstance(v, float) else _q(v) if isinstance(v, str) else str(v)
        out.append(f"   {k}: {text}\n")
    if site.frame.kind == "utm":  # the projection's scale and convergence at each camera
        out.append("georeference_at_cameras:\n")
        for cid, cam in site.cameras.items():
            f = site.frame.factors(cam.lat, cam.lon)
            out.append(f"   -\n      id: {_q(cid)}\n")
            out.extend(f"      {k}: {_num(v)}\n" for k, v in f.items())
    out.append("cameras:\n")
    for cid, cam in site.cameras.items():
        pin = cam.pinhole()
        pose = site.camera_pose(cam)
        rvec = Rotation.from_matrix(pose.R).as_rotvec().reshape(3, 1)
        out.append(f"   -\n      id: {_q(cid)}\n")
        out.append(f"      image_width: {int(cam.width)}\n      image_height: {int(cam.height)}\n")
        out.append(_mat("camera_matrix", pin.K, "      "))
        out.append(_mat("distortion_coefficients", [check_coefficients(pin.dist)], "      "))
        out.append(_mat("R", pose.R, "      "))
        out.append(_mat("rvec", rvec, "      "))
        out.append(_mat("tvec", pose.t.reshape(3, 1), "      "))
    if site.sensors:
        out.append("sensors:\n")
        for sid, s in site.sensors.items():
            pose = site.sensor_pose(s)
            out.append(f"   -\n      id: {_q(sid)}\n      kind: {_q(s.kind)}\n")
            out.append(_mat("R", pose.R, "      "))
            out.append(_mat("tvec", pose.t.reshape(3, 1), "      "))
    return "".join(out)


def write_opencv_yaml(site: ExportSite, out: str | Path) -> Path:
    text = opencv_yaml_text(site)
    return atomic_write(out, lambda tmp: tmp.write_text(text, encoding="utf-8"))


class _Loader(yaml.SafeLoader):
    pass


def _matrix(loader: yaml.SafeLoader, node: yaml.Node) -> Any:
    d = loader.construct_mapping(node, deep=True)  # type: ignore[arg-type]
    return {"__opencv_matrix__": True, **d}


_Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", _matrix)


def _get(entry: dict[str, Any], key: str, shape: tuple[int, int], file: str, where: str) -> Any:
    m = entry.get(key)
    if not isinstance(m, dict) or (m.get("rows"), m.get("cols")) != shape:
        raise InputError(
            f"expected a {shape[0]} x {shape[1]} opencv-matrix", file=file, column=f"{where}.{key}"
        )
    return number_list(m.get("data"), shape[0] * shape[1], file, f"{where}.{key}").reshape(shape)


def read_opencv_yaml(path: str | Path) -> Readback:
    """The cameras of a FileStorage YAML (without OpenCV: PyYAML with the
    ``!!opencv-matrix`` tag)."""
    file = str(path)
    text = read_text_file(file, "OpenCV YAML file")
    if text.startswith("%YAML:1.0"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        doc = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(
            f"not valid YAML: {exc}", file=file, row=mark.line + 2 if mark else None
        ) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cameras"), list):
        raise InputError("expected 'cameras' (a sequence)", file=file, column="cameras")
    cams: dict[str, ExportedCamera] = {}
    for i, c in enumerate(doc["cameras"]):
        where = f"cameras[{i}]"
        if not isinstance(c, dict):
            raise InputError("expected a map", file=file, column=where)
        cid = str(c.get("id", i))
        cams[cid] = ExportedCamera(
            cid,
            int(c.get("image_width", 0)),
            int(c.get("image_height", 0)),
            _get(c, "camera_matrix", (3, 3), file, where),
            _get(c, "distortion_coefficients", (1, 5), file, where).reshape(-1),
            _get(c, "R", (3, 3), file, where),
            _get(c, "tvec", (3, 1), file, where).reshape(-1),
        )
    sensors = {}
    for i, s in enumerate(doc.get("sensors") or []):
        where = f"sensors[{i}]"
        sensors[str(s.get("id", i))] = (
            _get(s, "R", (3, 3), file, where),
            _get(s, "tvec", (3, 1), file, where).reshape(-1),
        )
    geo = doc.get("georeference")
    return Readback(str(doc.get("frame", "")), geo if isinstance(geo, dict) else {}, cams, sensors)
