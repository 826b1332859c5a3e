"""Every export format read back against roadsync's own cameras (issue 16, item 1).

A hand-made sync output: two cameras with what roadsync's model has (non-square pixels,
an off-centre principal point, OpenCV distortion, roll, a tilted road), a sensor of a
hand-made sensors.json, a matched reference vehicle (diagnostics pairs + metrics.json's
reference). Each format, in an ENU and a UTM map frame, is written, read back and checked:
rotations, and the site's points projected through the exported numbers against
roadsync's projection.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.errors import InputError
from roadsync.export import FORMATS, export_site, load_export_site, read_export
from roadsync.export.geojson import read_geojson
from roadsync.export.openlabel import openlabel_document, validate_openlabel
from roadsync.export.roundtrip import check_readback, matched_points, site_points
from roadsync.io.cameras_json import CalibratedCamera, write_cameras_json

TUMTRAF_LABELS = (
    Path(__file__).resolve().parents[3] / "shared/data/tumtraf/s110_lidar_ouster_south_labels.json"
)
EXT = {"openlabel": ".json", "opencv-yaml": ".yaml", "geojson": ".geojson"}


def _cameras() -> dict[str, CalibratedCamera]:
    a = CalibratedCamera(
        id="cam-a",
        lat=48.2494573,
        lon=11.63106766,
        width=1920,
        height=1200,
        height_m=8.4,
        heading_deg=289.5,
        pitch_deg=30.5,
        roll_deg=-0.8,
        focal_px=1306.8,
        cx=946.1,
        cy=622.0,
        aspect=0.98,
        dist=(-0.17, 0.12, -0.0001, -0.0023, -0.03),
        road_slope_e=0.02,
        road_slope_n=-0.004,
        fit={"status": "ok"},
    )
    b = CalibratedCamera(
        id="cam-b",
        lat=48.24930766,
        lon=11.63102066,
        width=1920,
        height=1080,
        height_m=7.5,
        heading_deg=244.5,
        pitch_deg=19.5,
        roll_deg=1.4,
        focal_px=1340.0,
        cx=969.0,
        cy=579.0,
        aspect=0.96,
        fit={"status": "degraded"},
    )
    return {"cam-a": a, "cam-b": b}


@pytest.fixture(scope="module")
def sync_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("synced")
    cams = _cameras()
    write_cameras_json(d / "cameras.json", "hand-made", cams)
    r = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # a yawed sensor
    sensors = {
        "radar-1": {
            "kind": "radar",
            "lat": 48.2494,
            "lon": 11.6311,
            "heading_deg": 180.0,
            "R_enu_to_sensor": r.tolist(),
            "t_enu_to_sensor": [0.0, 0.0, -5.0],
            "fit": {"status": "ok"},
        }
    }
    (d / "sensors.json").write_text(json.dumps({"roadsync": "x", "sensors": sensors}))
    # a matched vehicle of cam-a: the reference file and the diagnostics' pairs
    pin = cams["cam-a"].pinhole()
    g = pin.ground_from_pixel(np.array([[900.0, 900.0], [1100.0, 700.0], [500.0, 1000.0]]))
    from roadsync.geometry.geodesy import geodetic_from_enu

    geo = geodetic_from_enu(g, cams["cam-a"].lat, cams["cam-a"].lon)
    ref = pd.DataFrame(
        {
            "timestamp": [0.0, 0.1, 0.2],
            "track_id": [7, 7, 7],
            "lat": geo[:, 0],
            "lon": geo[:, 1],
            "heading_deg": 0.0,
            "speed_mps": 5.0,
            "height_m": [1.5, 1.5, 1.5],
        }
    )
    ref.to_csv(d / "lidar-1.csv", index=False)
    (d / "metrics.json").write_text(
        json.dumps({"inputs": {"reference[0].tracks": str(d / "lidar-1.csv")}})
    )
    (d / "diagnostics").mkdir()
    (d / "diagnostics" / "cam-a.json").write_text(json.dumps({"pairs": {"3": "7"}}))
    return d


@pytest.mark.parametrize("frame", ["enu", "utm"])
@pytest.mark.parametrize("fmt", [f for f in FORMATS if f != "geojson"])
def test_round_trip(sync_dir: Path, tmp_path: Path, fmt: str, frame: str) -> None:
    site = load_export_site(sync_dir, frame)
    out = tmp_path / f"export{EXT.get(fmt, '')}"
    check = export_site(site, fmt, out)
    assert check["max_RtR_minus_I"] < 1e-9 and check["max_det_error"] < 1e-9
    assert all(c["size_ok"] for c in check["cameras"].values())
    assert min(c["points"] for c in check["cameras"].values()) > 50
    if frame == "enu":  # exact: both frames are rigid in ECEF
        assert check["max_reprojection_px"] < 1e-6
    else:  # UTM's scale (1.0004 here) over the view: sub-pixel, never exact
        assert 1e-4 < check["max_reprojection_px"] < 1.0
    if fmt != "dair-v2x":  # the DAIR-V2X dev-kit's files are cameras only
        (sensor,) = check["sensors"].values()
        assert sensor["max_pose_difference"] < 1e-9


def test_matched_points_are_the_reference_vehicles(sync_dir: Path) -> None:
    site = load_export_site(sync_dir)
    pts = matched_points(site, site.cameras["cam-a"])
    assert pts.shape == (6, 3)  # 3 footprints and 3 roofs
    uv = site.cameras["cam-a"].pinhole().project(pts[:3])
    assert np.abs(uv - [[900.0, 900.0], [1100.0, 700.0], [500.0, 1000.0]]).max() < 0.05
    assert len(matched_points(site, site.cameras["cam-b"])) == 0  # no diagnostics of it


def test_the_check_sees_a_wrong_number(sync_dir: Path, tmp_path: Path) -> None:
    """A check that cannot fail proves nothing: move the principal point by 0.001 px."""
    site = load_export_site(sync_dir)
    out = tmp_path / "cams.yaml"
    export_site(site, "opencv-yaml", out)
    text = out.read_text()
    cx = repr(float(site.cameras["cam-b"].pinhole().K[0, 2]))
    out.write_text(text.replace(cx, repr(float(cx) + 0.001)))
    check = check_readback(site, read_export("opencv-yaml", out))
    assert 0.0009 < check["cameras"]["cam-b"]["max_reprojection_px"] < 0.0011
    assert check["cameras"]["cam-a"]["max_reprojection_px"] < 1e-6


def test_opencv_projectpoints_reproduces_roadsync(sync_dir: Path, tmp_path: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    site = load_export_site(sync_dir)
    out = tmp_path / "cams.yaml"
    export_site(site, "opencv-yaml", out)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    try:
        node = fs.getNode("cameras")
        assert node.size() == 2
        for i in range(node.size()):
            c = node.at(i)
            cid = c.getNode("id").string()
            k = c.getNode("camera_matrix").mat()
            dist = c.getNode("distortion_coefficients").mat()
            rvec, tvec = c.getNode("rvec").mat(), c.getNode("tvec").mat()
            cam = site.cameras[cid]
            pts = site_points(site, cam)
            uv, _ = cv2.projectPoints(site.local_to_map(cam.lat, cam.lon, pts), rvec, tvec, k, dist)
            assert np.abs(uv.reshape(-1, 2) - cam.pinhole().project(pts)).max() < 1e-6
            assert int(c.getNode("image_width").real()) == cam.width
    finally:
        fs.release()


def test_openlabel_validates_against_the_schema(sync_dir: Path) -> None:
    pytest.importorskip("jsonschema")
    site = load_export_site(sync_dir)
    doc = openlabel_document(site)
    validate_openlabel(doc)
    cs = doc["openlabel"]["coordinate_systems"]
    assert cs["map_enu"]["type"] == "scene_cs"
    assert set(cs["map_enu"]["children"]) == {"cam-a", "cam-b", "radar-1"}
    m = np.array(cs["cam-a"]["pose_wrt_parent"]["matrix4x4"]).reshape(4, 4)
    centre = site.local_to_map(48.2494573, 11.63106766, np.array([0.0, 0.0, 8.4]))
    assert np.abs(m[:3, 3] - centre).max() < 1e-9  # the camera's position in the map
    # the real dataset's file passes the same schema, and a broken document does not
    if TUMTRAF_LABELS.exists():
        validate_openlabel(json.loads(TUMTRAF_LABELS.read_text()), str(TUMTRAF_LABELS))
    del cs["cam-b"]["children"]
    cs["cam-a"]["pose_wrt_parent"]["matrix4x4"] = [1.0] * 15
    with pytest.raises(InputError, match="coordinate_systems/cam-a/pose_wrt_parent"):
        validate_openlabel(doc)


def test_geojson_positions_footprints_and_tracks(sync_dir: Path, tmp_path: Path) -> None:
    site = load_export_site(sync_dir)
    tracks = tmp_path / "positions.csv"
    pd.DataFrame(
        {
            "timestamp": [0.0, 0.1, 0.2, 0.0],
            "track_id": [1, 1, 1, 2],
            "lat": [48.2493, 48.24931, None, 48.2495],
            "lon": [11.6308, 11.63081, None, 11.6309],
        }
    ).to_csv(tracks, index=False)
    out = tmp_path / "site.geojson"
    check = export_site(site, "geojson", out, tracks=tracks)
    assert check["max_position_deg"] == 0.0 and check["max_heading_deg"] < 1e-9
    assert check["max_footprint_reprojection_px"] < 1e-6
    back = read_geojson(out)
    assert set(back["cameras"]) == {"cam-a", "cam-b"}
    assert back["vehicles"]["1"].shape == (2, 2)  # the row without a position left out
    doc = json.loads(out.read_text())
    ring = next(f for f in doc["features"] if f["properties"]["kind"] == "footprint")
    lon, lat = np.array(ring["geometry"]["coordinates"][0])[:, :2].T
    assert 11.5 < lon.min() and lat.max() < 48.5  # lon, lat order
    assert ring["geometry"]["coordinates"][0][0] == ring["geometry"]["coordinates"][0][-1]


def test_cli(sync_dir: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "ros"
    res = runner.invoke(app, ["export", str(sync_dir), "--format", "ros", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert (out / "cam-a.yaml").exists() and (out / "tf_static.yaml").exists()
    res = runner.invoke(app, ["export", str(sync_dir), "--format", "kml", "--out", str(out)])
    assert res.exit_code == 2 and "--format" in res.output
    res = runner.invoke(
        app, ["export", str(tmp_path / "none"), "--format", "ros", "--out", str(out)]
    )
    assert res.exit_code == 2
    assert (out / "cam-a.yaml").exists()  # the earlier export is left as it was
