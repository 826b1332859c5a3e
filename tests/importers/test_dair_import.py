"""``roadsync import dair-v2x`` on a DAIR-V2X-shaped folder written here (no DAIR file is
on disk): the real TUMTraf-I site's labelled vehicles as V2X-Seq labels in a "virtual
LiDAR" frame (s110_base), the real south2 camera's calibration as cam_K and
virtuallidar_to_camera. Imported with --origin at the base's georeference, the site must
be the TUMTraf importer's: the same reference positions and the same truth camera."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.errors import InputError, RoadsyncError
from roadsync.importers.common import split_projection
from roadsync.importers.dair_v2x import import_dair_v2x
from roadsync.importers.tumtraf import _chain, import_tumtraf
from roadsync.io import read_cameras_json
from roadsync.io.site import load_site

sys.path.insert(0, str(Path(__file__).parent))
from tumtraf_frames import LABELS, TUMTRAF, base_boxes, write_frames

pytestmark = pytest.mark.skipif(not LABELS.exists(), reason="shared/data/tumtraf is absent")
CAM = "s110_camera_basler_south2_8mm"
T_MAX = 6.0


def _dair_folder(d: Path, two_d: bool = False) -> tuple[Path, tuple[float, float, float]]:
    ref, origin, heading = base_boxes(T_MAX)
    css = json.loads(LABELS.read_text())["openlabel"]["coordinate_systems"]
    to_base = _chain(css, "s110_lidar_ouster_south", "s110_base", str(LABELS))
    p_lidar = np.array(
        json.loads((TUMTRAF / f"{CAM}.json").read_text())["projection_from_s110_lidar_ouster_south"]
    )
    p_base = p_lidar @ np.linalg.inv(to_base)
    k, r, t = split_projection(p_base)
    for sub in (
        "calib/camera_intrinsic",
        "calib/virtuallidar_to_camera",
        "label/virtuallidar",
        "label/camera",
    ):
        (d / sub).mkdir(parents=True, exist_ok=True)
    (d / "calib/camera_intrinsic/000000.json").write_text(
        json.dumps(
            {"width": 1920, "height": 1200, "cam_K": k.reshape(-1).tolist(), "cam_D": [0.0] * 5}
        )
    )
    (d / "calib/virtuallidar_to_camera/000000.json").write_text(
        json.dumps({"rotation": r.tolist(), "translation": t.reshape(3, 1).tolist()})
    )
    info = []
    for i, (ts, g) in enumerate(ref.groupby("timestamp")):
        objs = [
            {
                "type": str(c).capitalize(),
                "track_id": str(tid),
                "3d_location": {"x": x, "y": y, "z": z},
                "3d_dimensions": {"l": ln, "w": w, "h": h},
                "rotation": yaw,
                "2d_box": {"xmin": 10.0, "ymin": 20.0, "xmax": 110.0, "ymax": 80.0},
            }
            for tid, c, x, y, z, ln, w, h, yaw in zip(
                g["track_id"],
                g["class"],
                g["x"],
                g["y"],
                g["z"],
                g["length_m"],
                g["width_m"],
                g["height_m"],
                g["yaw"],
                strict=True,
            )
        ]
        (d / f"label/virtuallidar/{i:06d}.json").write_text(json.dumps(objs))
        frame = {
            "pointcloud_timestamp": str(round((1653330000 + ts) * 1e6)),
            "label_lidar_std_path": f"label/virtuallidar/{i:06d}.json",
            "calib_camera_intrinsic_path": "calib/camera_intrinsic/000000.json",
            "calib_virtuallidar_to_camera_path": "calib/virtuallidar_to_camera/000000.json",
        }
        if two_d:
            (d / f"label/camera/{i:06d}.json").write_text(json.dumps(objs))
            frame["label_camera_std_path"] = f"label/camera/{i:06d}.json"
        info.append(frame)
    (d / "data_info.json").write_text(json.dumps(info))
    return d, (float(origin[0]), float(origin[1]), float(heading))


def test_dair_import_is_the_tumtraf_import(tmp_path: Path) -> None:
    folder, origin = _dair_folder(tmp_path / "dair")
    site = import_dair_v2x(folder, tmp_path / "site", origin, camera_id=CAM)
    assert load_site(site / "site.yaml").cameras[0].id == CAM
    write_frames(tmp_path / "frames", t_max=T_MAX)
    tt = import_tumtraf([str(tmp_path / "frames")], tmp_path / "tt", [str(TUMTRAF / f"{CAM}.json")])
    a = pd.read_csv(site / "lidar-1.csv", dtype={"track_id": str})
    b = pd.read_csv(tt / "lidar-1.csv")
    b["track_id"] = b["track_id"].str.replace("obj-", "")
    m = a.merge(b, on=["track_id", "timestamp"])
    assert len(m) == len(a) == len(b) > 100
    assert np.abs(m["lat_x"] - m["lat_y"]).max() < 1e-8  # about a millimetre
    assert np.abs(m["lon_x"] - m["lon_y"]).max() < 1e-8
    dh = (m["heading_deg_x"] - m["heading_deg_y"] + 180.0) % 360.0 - 180.0
    assert np.abs(dh).max() < 1e-4
    ca = read_cameras_json(site / "truth/cameras.json")[CAM]
    cb = read_cameras_json(tt / "truth/cameras.json")[CAM]
    # (the labels' LiDAR-to-base matrix has 8 digits: not quite a rotation, 1e-8)
    tol = {
        "lat": 1e-9,
        "lon": 1e-9,
        "heading_deg": 1e-5,
        "pitch_deg": 1e-5,
        "roll_deg": 1e-5,
        "height_m": 1e-4,
        "fx": 1e-3,
        "fy": 1e-3,
        "cx": 1e-3,
        "cy": 1e-3,
    }
    for key, band in tol.items():
        assert abs(getattr(ca, key) - getattr(cb, key)) < band, key
    boxes_a = pd.read_csv(site / f"{CAM}.csv")
    boxes_b = pd.read_csv(tt / f"{CAM}.csv")
    assert len(boxes_a) == len(boxes_b) > 50  # projected 3D labels, the same boxes
    assert np.abs(boxes_a[["x1", "y2"]].to_numpy() - boxes_b[["x1", "y2"]].to_numpy()).max() < 1e-3


def test_two_d_labels_and_timestamps(tmp_path: Path) -> None:
    folder, origin = _dair_folder(tmp_path / "dair", two_d=True)
    site = import_dair_v2x(folder, tmp_path / "site", origin)
    boxes = pd.read_csv(site / "cam-1.csv")
    assert (boxes["x1"] == 10.0).all() and (boxes["y2"] == 80.0).all()
    assert 1653330000.0 <= boxes["timestamp"].min() < 1653330001.0  # microseconds -> s


def test_bad_input(tmp_path: Path) -> None:
    folder, origin = _dair_folder(tmp_path / "dair")
    with pytest.raises(RoadsyncError, match="--origin"):
        import_dair_v2x(folder, tmp_path / "site", None)
    lab = folder / "label/virtuallidar/000001.json"
    objs = json.loads(lab.read_text())
    del objs[1]["track_id"]
    lab.write_text(json.dumps(objs))
    with pytest.raises(InputError, match=r"row 2.*track_id") as exc:
        import_dair_v2x(folder, tmp_path / "site", origin)
    assert str(lab) in str(exc.value)
    objs[1]["track_id"] = "x"
    objs[1]["3d_dimensions"]["l"] = "wide"
    lab.write_text(json.dumps(objs))
    with pytest.raises(InputError, match=r"3d_dimensions\.l"):
        import_dair_v2x(folder, tmp_path / "site", origin)
    assert not (tmp_path / "site").exists()
    res = CliRunner().invoke(
        app,
        [
            "import",
            "dair-v2x",
            str(folder),
            "--out",
            str(tmp_path / "s"),
            "--origin",
            "48.2,11.6,90",
        ],
    )
    assert res.exit_code == 2 and "3d_dimensions" in res.output


def test_a_box_behind_a_nearer_one_is_dropped() -> None:
    """Occlusion of projected 3D labels: the same car 10 m farther down the line of sight
    is hidden; to the side it is not; max_hidden=1 keeps every box."""
    from roadsync.importers.common import CameraTruth, Labels, boxes_from_cuboids

    k = np.array([[1000.0, 0.0, 960.0], [0.0, 1000.0, 540.0], [0.0, 0.0, 1.0]])
    r = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # looks along x
    t = np.array([0.0, 1.6, 0.0])  # 1.6 m above the road: a car's driver
    cam = CameraTruth("c", 1920, 1080, k, r, t, k @ np.c_[r, t])
    car = {
        "timestamp": 0.0,
        "qx": 0.0,
        "qy": 0.0,
        "qz": 0.0,
        "qw": 1.0,
        "length_m": 4.5,
        "width_m": 1.8,
        "height_m": 1.5,
        "class": "car",
        "y": 0.0,
        "z": 0.75,
    }
    rows = pd.DataFrame(
        [
            {**car, "track_id": "near", "x": 20.0},
            {**car, "track_id": "behind", "x": 24.0, "height_m": 1.4, "z": 0.7},
            {**car, "track_id": "aside", "x": 24.0, "y": 8.0},
        ]
    )
    kept = set(boxes_from_cuboids(cam, Labels(rows))["track_id"])
    assert kept == {"near", "aside"}
    assert set(boxes_from_cuboids(cam, Labels(rows), max_hidden=1.0)["track_id"]) == {
        "near",
        "behind",
        "aside",
    }
