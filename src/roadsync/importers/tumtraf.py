"""TUMTraf (TUM Traffic Intersection, Providentia++): OpenLABEL labels -> a site folder.

Input: the dataset's 3D labels (OpenLABEL 1.0 JSON, one file per frame as the dataset
ships them, or several frames in one file; files or folders of them): per frame
``frame_properties.timestamp`` (UNIX seconds) and per object ``object_data.type`` and
``object_data.cuboid.val`` = [x, y, z, qx, qy, qz, qw, length, width, height] in the
LiDAR's frame; the object's key (a UUID, the same in every frame) is its track id.
Optional 2D labels: an ``object_data.bbox`` entry whose ``coordinate_system`` (or
``sensor_id`` text attribute) names a camera, ``val`` = [x_centre, y_centre, width,
height] (OpenLABEL's bbox) becomes that camera's box; without them the camera's boxes are
the 3D boxes projected through the dataset's projection matrix.

Cameras: from ``--calib`` files (the dev-kit's camera JSON: ``image_width``,
``image_height``, ``projection_from_<lidar>``) or else from the labels' own
``coordinate_systems`` and ``streams`` (a camera's ``pose_wrt_parent`` there is, as the
dataset writes it, LiDAR -> camera, and ``intrinsics_pinhole.camera_matrix_3x4`` its K).

Georeference: the frames of ``coordinate_systems`` other than cameras are composed as
OpenLABEL has it (``pose_wrt_parent``: child -> parent) from the LiDAR up to the anchor
frame (``s110_base`` where the file has it). The anchor's WGS84 position is not in the
dataset's files: for ``s110_base`` it is the site's published georeference (UTM 32N,
E 695310.50, N 5347376.09, from the Providentia++ map configuration, as
``shared/data/README.md`` gives it) with the base's axes turned into grid east/north by the
file's own ``s110_base`` -> ``hd_map_origin`` pose (the HD map's frame taken as grid
aligned); any other anchor needs ``--origin LAT,LON,HEADING`` (the anchor's origin and the
heading of its x axis). Heights: the anchor's z (metres above the site's datum).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from roadsync.errors import InputError, RoadsyncError, read_text_file
from roadsync.importers.common import (
    VEHICLE_CLASSES,
    CameraTruth,
    Georef,
    Labels,
    boxes_from_cuboids,
    camera_from_projection,
    reference_rows,
    truth_camera,
    write_site,
)

__all__ = ["PUBLISHED_ANCHORS", "import_tumtraf", "read_tumtraf_labels"]

# anchor frame -> (EPSG, E, N) of its origin (shared/data/README.md: the site's published
# georeference, from the Providentia++ map configuration)
PUBLISHED_ANCHORS = {"s110_base": (32632, 695310.50, 5347376.09)}


def _label_files(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(q for q in p.glob("*.json") if q.is_file()))
        else:
            out.append(p)
    if not out:
        raise InputError("no label files (OpenLABEL .json) found", file=", ".join(paths))
    return out


def _load(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(read_text_file(str(path), "TUMTraf label file"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", file=str(path), row=exc.lineno) from None
    ol = doc.get("openlabel") if isinstance(doc, dict) else None
    if not isinstance(ol, dict):
        raise InputError(
            "expected an OpenLABEL object ('openlabel')", file=str(path), column="openlabel"
        )
    return ol


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _camera_of_bbox(box: dict[str, Any]) -> str | None:
    cs = box.get("coordinate_system")
    if isinstance(cs, str) and cs:
        return cs
    for a in (box.get("attributes") or {}).get("text", []) or []:
        if isinstance(a, dict) and a.get("name") == "sensor_id":
            return str(a.get("val"))
    return None


def read_tumtraf_labels(
    paths: list[str], all_classes: bool = False
) -> tuple[Labels, dict[str, pd.DataFrame], dict[str, Any], str | None]:
    """(3D labels, 2D boxes per camera id, the first file's OpenLABEL header
    (coordinate_systems, streams), the labels' sensor id); errors name the file and the
    frame/object key."""
    rows: list[dict[str, Any]] = []
    boxes: dict[str, list[dict[str, Any]]] = {}
    header: dict[str, Any] = {}
    sensor: str | None = None
    for path in _label_files(paths):
        ol = _load(path)
        if not header and isinstance(ol.get("coordinate_systems"), dict):
            header = {
                "coordinate_systems": ol["coordinate_systems"],
                "streams": ol.get("streams") or {},
                "file": str(path),
            }
        frames = ol.get("frames")
        if not isinstance(frames, dict):
            raise InputError("expected 'frames' (an object)", file=str(path), column="frames")
        for fid, frame in frames.items():
            where = f"frames/{fid}"
            ts: Any = (
                (frame.get("frame_properties") or {}).get("timestamp")
                if isinstance(frame, dict)
                else None
            )
            if not _number(ts):
                raise InputError(
                    f"expected a timestamp (UNIX seconds), got {ts!r}",
                    file=str(path),
                    column=f"{where}/frame_properties/timestamp",
                )
            for oid, obj in (frame.get("objects") or {}).items():
                od = obj.get("object_data") if isinstance(obj, dict) else None
                if not isinstance(od, dict):
                    raise InputError(
                        "expected object_data", file=str(path), column=f"{where}/objects/{oid}"
                    )
                kind = str(od.get("type", "")).lower()
                cls = VEHICLE_CLASSES.get(kind, kind if all_classes else None)
                if cls is None:
                    continue
                cub = od.get("cuboid")
                if isinstance(cub, dict):
                    val: Any = cub.get("val")
                    ok = isinstance(val, list) and len(val) == 10 and all(map(_number, val))
                    if not ok or min(val[7:10]) <= 0:
                        raise InputError(
                            "expected cuboid val [x, y, z, qx, qy, qz, qw, length, width, "
                            f"height] (sizes > 0), got {val!r}",
                            file=str(path),
                            column=f"{where}/objects/{oid}/cuboid/val",
                        )
                    q = np.asarray(val[3:7], float)
                    if not 0.5 < float(np.linalg.norm(q)) < 1.5:
                        raise InputError(
                            f"expected a unit quaternion, got {val[3:7]}",
                            file=str(path),
                            column=f"{where}/objects/{oid}/cuboid/val",
                        )
                    for a in (cub.get("attributes") or {}).get("text", []) or []:
                        if isinstance(a, dict) and a.get("name") == "sensor_id" and sensor is None:
                            sensor = str(a.get("val"))
                    rows.append(
                        {
                            "timestamp": float(ts),
                            "track_id": str(oid),
                            "x": val[0],
                            "y": val[1],
                            "z": val[2],
                            "qx": val[3],
                            "qy": val[4],
                            "qz": val[5],
                            "qw": val[6],
                            "length_m": val[7],
                            "width_m": val[8],
                            "height_m": val[9],
                            "class": cls,
                        }
                    )
                for i, b in enumerate(od.get("bbox") or []):
                    cam = _camera_of_bbox(b) if isinstance(b, dict) else None
                    val = b.get("val") if isinstance(b, dict) else None
                    if cam is None:
                        continue
                    if not (
                        isinstance(val, list)
                        and len(val) == 4
                        and all(map(_number, val))
                        and val[2] > 0
                        and val[3] > 0
                    ):
                        raise InputError(
                            f"expected bbox val [x_centre, y_centre, width, height], got {val!r}",
                            file=str(path),
                            column=f"{where}/objects/{oid}/bbox/{i}/val",
                        )
                    boxes.setdefault(cam, []).append(
                        {
                            "timestamp": float(ts),
                            "track_id": str(oid),
                            "x1": val[0] - val[2] / 2,
                            "y1": val[1] - val[3] / 2,
                            "x2": val[0] + val[2] / 2,
                            "y2": val[1] + val[3] / 2,
                            "score": 1.0,
                            "class": cls,
                        }
                    )
    labels = Labels.from_records(rows)
    two_d = {
        c: pd.DataFrame(v).sort_values(["timestamp", "track_id"]).reset_index(drop=True)
        for c, v in boxes.items()
    }
    return labels, two_d, header, sensor


def _matrix4(entry: Any, file: str, name: str) -> np.ndarray:
    m = (entry.get("pose_wrt_parent") or {}).get("matrix4x4") if isinstance(entry, dict) else None
    a = np.asarray(m, dtype=float) if isinstance(m, list) and len(m) == 16 else None
    if a is None or not np.isfinite(a).all():
        raise InputError(
            f"coordinate system {name!r}: expected pose_wrt_parent.matrix4x4 (16 numbers)",
            file=file,
            column=f"coordinate_systems/{name}",
        )
    return a.reshape(4, 4)


def _chain(css: dict[str, Any], start: str, stop: str, file: str) -> np.ndarray:
    """4 x 4 from ``start``'s coordinates into ``stop``'s (child -> parent poses)."""
    m, name = np.eye(4), start
    for _ in range(32):
        if name == stop:
            return m
        entry = css.get(name)
        if not isinstance(entry, dict) or not entry.get("parent"):
            break
        m = _matrix4(entry, file, name) @ m
        name = str(entry["parent"])
    raise InputError(
        f"no chain of coordinate systems from {start!r} to {stop!r}",
        file=file,
        column="coordinate_systems",
    )


def _georef(
    css: dict[str, Any], anchor: str, origin: tuple[float, float, float] | None, file: str
) -> Georef:
    if origin is not None:
        return Georef("enu", lat0=origin[0], lon0=origin[1], heading_deg=origin[2])
    if anchor in PUBLISHED_ANCHORS:
        epsg, e0, n0 = PUBLISHED_ANCHORS[anchor]
        axes = (0.0, -1.0, 1.0, 0.0)
        entry = css.get(anchor)
        if isinstance(entry, dict) and entry.get("parent") == "hd_map_origin":
            r = _matrix4(entry, file, anchor)[:2, :2]
            axes = (float(r[0, 0]), float(r[0, 1]), float(r[1, 0]), float(r[1, 1]))
        return _metric(epsg, e0, n0, axes)
    raise RoadsyncError(
        f"the labels' frame {anchor!r} has no published georeference: give --origin "
        "LAT,LON,HEADING (its origin and the heading of its x axis, clockwise from north)"
    )


def _metric(epsg: int, e0: float, n0: float, axes: tuple[float, float, float, float]) -> Georef:
    """The anchor as the metric frame it is (a LiDAR's metres are metres, not UTM grid
    metres, which differ by the projection's scale, 1.00007 at s110): an ENU frame at the
    origin's WGS84 position, its x axis turned from grid to true north by the grid
    convergence there (both through pyproj)."""
    import pymap3d

    try:
        from pyproj import Transformer
    except ImportError:  # pragma: no cover - pyproj is in the [export] and [test] extras
        raise RoadsyncError(
            "the published UTM georeference needs pyproj: pip install 'roadsync[export]', "
            "or give --origin LAT,LON,HEADING"
        ) from None

    inv = Transformer.from_crs(f"EPSG:{epsg}", "EPSG:4326", always_xy=True)
    lon0, lat0 = inv.transform(e0, n0)
    lon1, lat1 = inv.transform(e0, n0 + 1.0)
    e, n, _ = pymap3d.geodetic2enu(lat1, lon1, 0.0, lat0, lon0, 0.0)
    grid_north = math.degrees(math.atan2(e, n))  # the true heading of grid north
    x_grid = math.degrees(math.atan2(axes[0], axes[2]))  # the x axis's grid bearing
    return Georef(
        "enu", lat0=float(lat0), lon0=float(lon0), heading_deg=(x_grid + grid_north) % 360.0
    )


def _cameras(calibs: list[str], header: dict[str, Any], lidar: str) -> list[CameraTruth]:
    cams: list[CameraTruth] = []
    for c in calibs:
        p = Path(c)
        try:
            d = json.loads(read_text_file(str(p), "TUMTraf calibration"))
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON: {exc.msg}", file=str(p), row=exc.lineno) from None
        key = f"projection_from_{lidar}"
        if not isinstance(d, dict) or key not in d:
            raise InputError(f"no {key!r} in the calibration", file=str(p), column=key)
        for k in ("image_width", "image_height"):
            if not isinstance(d.get(k), int) or d[k] <= 0:
                raise InputError(
                    f"expected a positive image size, got {d.get(k)!r}", file=str(p), column=k
                )
        try:
            cams.append(
                camera_from_projection(
                    p.stem, d["image_width"], d["image_height"], np.asarray(d[key], dtype=float)
                )
            )
        except (ValueError, TypeError) as exc:
            raise InputError(str(exc), file=str(p), column=key) from None
    if cams:
        return cams
    css, streams, file = (
        header.get("coordinate_systems", {}),
        header.get("streams", {}),
        header.get("file", ""),
    )
    for sid, st in streams.items():
        intr = ((st or {}).get("stream_properties") or {}).get("intrinsics_pinhole")
        entry = css.get(sid)
        if not isinstance(intr, dict) or not isinstance(entry, dict):
            continue
        if entry.get("parent") != lidar:
            continue  # a camera given against another frame: not supported here
        k34 = np.asarray(intr.get("camera_matrix_3x4"), dtype=float).reshape(3, 4)
        pose = _matrix4(entry, file, sid)  # the dataset's: LiDAR -> camera
        cams.append(
            camera_from_projection(sid, int(intr["width_px"]), int(intr["height_px"]), k34 @ pose)
        )
    return cams


def import_tumtraf(
    labels: list[str],
    out: str | Path,
    calibs: list[str] | None = None,
    lidar: str | None = None,
    anchor: str | None = None,
    origin: tuple[float, float, float] | None = None,
    boxes: str = "auto",
    intrinsics: bool = True,
    all_classes: bool = False,
    name: str | None = None,
    initial: str = "none",
    max_hidden: float = 0.8,
) -> Path:
    """Build a site folder (the contract's) from TUMTraf labels and calibrations
    (``max_hidden``: a projected box more hidden by nearer ones is dropped, see
    :func:`~roadsync.importers.common.boxes_from_cuboids`)."""
    if boxes not in ("auto", "labels", "projected"):
        raise RoadsyncError(f"--boxes: expected auto, labels or projected, got {boxes!r}")
    lab, two_d, header, sensor = read_tumtraf_labels(labels, all_classes)
    if lab.rows.empty:
        raise InputError("the labels hold no vehicle cuboid", file=", ".join(labels))
    lidar = lidar or sensor or "s110_lidar_ouster_south"
    css = header.get("coordinate_systems", {})
    file = str(header.get("file", labels[0]))
    if anchor is None:
        anchor = "s110_base" if "s110_base" in css else lidar
    to_anchor = _chain(css, lidar, anchor, file) if anchor != lidar else np.eye(4)
    georef = _georef(css, anchor, origin, file)
    cams = _cameras(list(calibs or []), header, lidar)
    if not cams:
        raise InputError(
            "no camera: give --calib files or labels with camera streams",
            file=file,
            column="streams",
        )
    ref = reference_rows(lab, to_anchor, georef)
    feet = _footprints(lab, to_anchor)
    out_cams = []
    for cam in cams:
        use_2d = boxes == "labels" or (boxes == "auto" and cam.id in two_d)
        if boxes == "labels" and cam.id not in two_d:
            raise InputError(f"the labels have no 2D boxes of camera {cam.id!r}", file=file)
        b = two_d[cam.id] if use_2d else boxes_from_cuboids(cam, lab, max_hidden=max_hidden)
        out_cams.append((cam, b, truth_camera(cam, to_anchor, georef, feet)))
    source = {
        "dataset": "TUMTraf",
        "labels": [str(p) for p in labels],
        "calibrations": list(calibs or []),
        "lidar": lidar,
        "anchor": anchor,
        "georeference": georef.describe(),
        "boxes": {
            c.id: (
                "2D labels"
                if (boxes == "labels" or (boxes == "auto" and c.id in two_d))
                else "3D labels projected"
            )
            for c in cams
        },
        "frames": int(lab.rows["timestamp"].nunique()),
    }
    return write_site(out, name or f"tumtraf-{anchor}", ref, out_cams, intrinsics, source, initial)


def _footprints(lab: Labels, to_anchor: np.ndarray) -> np.ndarray:
    r = lab.rows
    from scipy.spatial.transform import Rotation

    up = Rotation.from_quat(r[["qx", "qy", "qz", "qw"]].to_numpy(float)).as_matrix()[:, :, 2]
    c = r[["x", "y", "z"]].to_numpy(float) - 0.5 * r["height_m"].to_numpy(float)[:, None] * up
    return np.asarray(c @ to_anchor[:3, :3].T + to_anchor[:3, 3])
