"""Every export format read back against roadsync's own cameras (issue 16, item 1).

A hand-made sync output: two cameras with what roadsync's model has (non-square pixels,
an off-centre principal point, OpenCV distortion, roll, a tilted road), a sensor of a
hand-made sensors.json, a matched reference vehicle (diagnostics pairs + metrics.json's
reference). Each format, in an ENU and a UTM map frame, is written, read back and checked:
rotations, and the site's points projected through the exported numbers against
roadsync's projection.
"""

from __future__ import annotations

import importlib.util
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
from roadsync.export.openlabel import openlabel_document, read_openlabel, validate_openlabel
from roadsync.export.roundtrip import check_geojson, check_readback, matched_points, site_points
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
    if importlib.util.find_spec("cv2") is not None:  # an independent projector
        assert check["projector"] == "cv2.projectPoints"
    assert check["max_RtR_minus_I"] < 1e-9 and check["max_det_error"] < 1e-9
    assert all(c["size_ok"] for c in check["cameras"].values())
    assert min(c["points"] for c in check["cameras"].values()) > 50
    if frame == "enu":  # exact: both frames are rigid in ECEF
        assert check["max_reprojection_px"] < 1e-6
    else:  # UTM's scale (1.00007 here) over the view: sub-pixel, never exact
        assert 1e-4 < check["max_reprojection_px"] < 1.0
        if fmt != "opencv-yaml":  # its factors are under georeference_at_cameras
            from pyproj import Proj

            at = read_export(fmt, out).georeference["at"]["cam-a"]
            f = Proj("EPSG:32632").get_factors(11.63106766, 48.2494573)
            assert abs(at["point_scale_factor"] - f.meridional_scale) < 1e-12
            assert abs(at["meridian_convergence_deg"] - f.meridian_convergence) < 1e-12
            assert 0.9996 <= at["point_scale_factor"] < 1.001
    if fmt != "dair-v2x":  # the DAIR-V2X dev-kit's files are cameras only
        (sensor,) = check["sensors"].values()
        assert sensor["max_pose_difference"] < 1e-9


EARTH_RADIUS_M = 6.371e6


def test_utm_road_points_are_exact_but_for_the_earths_curvature(
    sync_dir: Path, tmp_path: Path
) -> None:
    """UTM draws the road k times its size and keeps heights; the export scales each
    camera's height above the road by k too, so that a point on the road projects as
    roadsync projects it but for the earth's curvature under the view (the road falls
    d^2 / 2R below the tangent plane: an angle of at most d / 2R at distance d). Without
    that scaling a road point 10 m away would be 0.08 px off here (k = 1.00007)."""
    site = load_export_site(sync_dir, "utm")
    out = tmp_path / "utm.json"
    export_site(site, "openlabel", out)
    back = read_export("openlabel", out)
    for cid, cam in site.cameras.items():
        pin = cam.pinhole()
        pts = site_points(site, cam)
        road = np.abs(pts[:, 2] - pin.road_z(pts[:, 0], pts[:, 1])) < 1e-9
        assert road.sum() > 50
        pts = pts[road]
        err = np.hypot(
            *(
                back.cameras[cid].project(site.local_to_map(cam.lat, cam.lon, pts))
                - pin.project(pts)
            ).T
        )
        d = np.hypot(*(pts[:, :2] - pin.centre_enu[:2]).T)
        bound = 2.0 * cam.focal_px * d / (2.0 * EARTH_RADIUS_M) + 1e-6
        assert (err <= bound).all(), (cid, float((err / bound).max()))
        k = site.frame.factors(cam.lat, cam.lon)["point_scale_factor"]
        anchor = site.local_to_map(cam.lat, cam.lon, np.zeros(3))
        centre = site.camera_pose(cam).centre
        assert centre[2] - anchor[2] == pytest.approx(k * pin.centre_enu[2], abs=1e-6)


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
    # TUMTraf's convention (the default): map -> camera, the camera's centre is -R^T t
    assert np.abs(-m[:3, :3].T @ m[:3, 3] - centre).max() < 1e-9
    assert doc["openlabel"]["metadata"]["roadsync"]["pose_convention"] == "tumtraf"
    std = openlabel_document(site, "standard")
    validate_openlabel(std)
    m_std = np.array(
        std["openlabel"]["coordinate_systems"]["cam-a"]["pose_wrt_parent"]["matrix4x4"]
    )
    assert np.abs(m_std.reshape(4, 4)[:3, 3] - centre).max() < 1e-9  # camera -> map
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
    # RFC 7946 3.1.6: an exterior ring is counter-clockwise (shoelace in lon, lat > 0)
    for f in doc["features"]:
        if f["properties"]["kind"] == "footprint":
            x, y = np.array(f["geometry"]["coordinates"][0])[:-1, :2].T
            assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0.0
            shapely = pytest.importorskip("shapely")
            assert shapely.geometry.LinearRing(f["geometry"]["coordinates"][0]).is_ccw


def test_the_geojson_check_sees_a_wrong_heading(sync_dir: Path, tmp_path: Path) -> None:
    """The heading is checked against roadsync's optical axis, not against itself."""
    site = load_export_site(sync_dir)
    out = tmp_path / "site.geojson"
    export_site(site, "geojson", out)
    doc = json.loads(out.read_text())
    cam = next(f for f in doc["features"] if f["properties"]["kind"] == "camera")
    cam["properties"]["heading_deg"] += 0.5
    out.write_text(json.dumps(doc))
    check = check_geojson(site, read_geojson(out))
    assert 0.499 < check["max_heading_deg"] < 0.501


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
    ol = tmp_path / "site.json"
    args = ["export", str(sync_dir), "--format", "openlabel", "--out", str(ol)]
    res = runner.invoke(app, [*args, "--openlabel-convention", "standard"])
    assert res.exit_code == 0, res.output
    assert json.loads(ol.read_text())["openlabel"]["metadata"]["roadsync"]["pose_convention"] == (
        "standard"
    )
    res = runner.invoke(app, [*args, "--openlabel-convention", "kitti"])
    assert res.exit_code == 2 and "--openlabel-convention" in res.output


def test_openlabel_camera_is_tumtrafs_extrinsic(sync_dir: Path) -> None:
    """As the TUMTraf files have it: K @ pose_wrt_parent[:3] is the camera's projection
    matrix from the map (cam-b has no lens distortion: exactly roadsync's pixels)."""
    site = load_export_site(sync_dir)
    doc = openlabel_document(site)
    cam = site.cameras["cam-b"]
    intr = doc["openlabel"]["streams"]["cam-b"]["stream_properties"]["intrinsics_pinhole"]
    k34 = np.array(intr["camera_matrix_3x4"])
    assert k34.shape == (3, 4)  # 3 rows of 4, as TUMTraf writes it
    m = np.array(doc["openlabel"]["coordinate_systems"]["cam-b"]["pose_wrt_parent"]["matrix4x4"])
    pts = site_points(site, cam)
    q = (
        np.c_[site.local_to_map(cam.lat, cam.lon, pts), np.ones(len(pts))]
        @ (k34 @ m.reshape(4, 4)).T
    )
    assert np.abs(q[:, :2] / q[:, 2:] - cam.pinhole().project(pts)).max() < 1e-6


@pytest.mark.parametrize("convention", ["tumtraf", "standard"])
def test_openlabel_conventions_round_trip(sync_dir: Path, tmp_path: Path, convention: str) -> None:
    site = load_export_site(sync_dir)
    out = tmp_path / "site.json"
    check = export_site(site, "openlabel", out, convention=convention)
    assert check["max_reprojection_px"] < 1e-6
    # without the metadata's word the reader goes by the layout (TUMTraf's nested K)
    doc = json.loads(out.read_text())
    del doc["openlabel"]["metadata"]["roadsync"]
    out.write_text(json.dumps(doc))
    assert check_readback(site, read_export("openlabel", out))["max_reprojection_px"] < 1e-6
    # read in the other convention, the cameras point elsewhere: the check sees it
    other = "standard" if convention == "tumtraf" else "tumtraf"
    assert check_readback(site, read_openlabel(out, other))["max_reprojection_px"] > 10.0


@pytest.mark.skipif(not TUMTRAF_LABELS.exists(), reason="shared/data/tumtraf is absent")
def test_read_openlabel_projects_the_real_tumtraf_cuboids() -> None:
    """The real TUMTraf label file, read by read_openlabel: its cuboids (LiDAR frame)
    land where the dataset's own projection matrices put them (K @ pose_wrt_parent, and
    for south1 the calibration file's projection_matrix_into_..., the same numbers)."""
    back = read_openlabel(TUMTRAF_LABELS)
    ol = json.loads(TUMTRAF_LABELS.read_text())["openlabel"]
    css = ol["coordinate_systems"]

    def m(name: str) -> np.ndarray:
        return np.array(css[name]["pose_wrt_parent"]["matrix4x4"]).reshape(4, 4)

    lidar = "s110_lidar_ouster_south"
    to_root = m("s110_base") @ m(lidar)  # the LiDAR's and base's poses: child -> parent
    frame = next(iter(ol["frames"].values()))
    xyz = np.array([o["object_data"]["cuboid"]["val"][:3] for o in frame["objects"].values()])
    h = np.c_[xyz, np.ones(len(xyz))]
    calib = json.loads((TUMTRAF_LABELS.parent / f"{lidar}.json").read_text())
    assert back.frame == "hd_map_origin" and len(back.cameras) == 2
    for cid, cam in back.cameras.items():
        uv = cam.project((h @ to_root.T)[:, :3])
        k34 = np.array(
            ol["streams"][cid]["stream_properties"]["intrinsics_pinhole"]["camera_matrix_3x4"]
        )
        q = h @ (k34 @ m(cid)).T
        theirs = q[:, :2] / q[:, 2:]
        inside = (q[:, 2] > 0) & (theirs >= 0).all(axis=1) & (theirs < [1920, 1200]).all(axis=1)
        assert inside.sum() >= 5
        # the file's rotations have 6 digits (|R^T R - I| ~ 1e-6) and cv2.projectPoints
        # takes the nearest rotation: a few hundredths of a pixel; read the wrong way
        # round, the cuboids leave the image (the reviewer's probe: 0 of 7 in south1)
        assert np.abs(uv - theirs)[inside].max() < 0.1
    q = h @ np.array(calib["projection_matrix_into_s110_camera_basler_south1_8mm"]).T
    uv = back.cameras["s110_camera_basler_south1_8mm"].project((h @ to_root.T)[:, :3])
    inside = (q[:, 2] > 0) & (q[:, 0] / q[:, 2] >= 0) & (q[:, 0] / q[:, 2] < 1920)
    assert np.abs(uv - q[:, :2] / q[:, 2:])[inside].max() < 0.1


def test_dair_v2x_export_in_the_datasets_layout_imports_back(
    sync_dir: Path, tmp_path: Path
) -> None:
    """The DAIR-V2X export is laid out as the dataset is (data_info.json, calib files
    named by frame): with labels added to its frames, ``roadsync import dair-v2x`` reads
    it and its truth camera is the exported one."""
    from roadsync.importers.dair_v2x import import_dair_v2x
    from roadsync.io import read_cameras_json

    site = load_export_site(sync_dir)
    out = tmp_path / "dair"
    export_site(site, "dair-v2x", out)
    info = json.loads((out / "data_info.json").read_text())
    assert [e["camera_id"] for e in info] == ["cam-a", "cam-b"]
    assert info[1]["calib_camera_intrinsic_path"] == "calib/camera_intrinsic/000001.json"
    assert (out / info[1]["calib_virtuallidar_to_world_path"]).exists()
    # three vehicles crossing cam-b's view, labelled in the virtual LiDAR's frame (the
    # export's ENU frame), 10 Hz for 2 s
    cam = site.cameras["cam-b"]
    pin = cam.pinhole()
    (out / "label/virtuallidar").mkdir(parents=True)
    frames = []
    for i in range(20):
        objs = []
        for j, (u0, v0) in enumerate([(300.0, 700.0), (900.0, 800.0), (1500.0, 650.0)]):
            g = pin.ground_from_pixel(np.array([[u0 + 25.0 * i, v0 + 4.0 * i]]))
            x, y, z = site.local_to_map(cam.lat, cam.lon, g)[0]
            objs.append(
                {
                    "type": "Car",
                    "track_id": str(j),
                    "3d_location": {"x": x, "y": y, "z": z + 0.75},
                    "3d_dimensions": {"l": 4.5, "w": 1.8, "h": 1.5},
                    "rotation": 0.3,
                }
            )
        name = f"label/virtuallidar/{i:06d}.json"
        (out / name).write_text(json.dumps(objs))
        frames.append(
            {**info[1], "pointcloud_timestamp": 1_600_000_000_000_000 + 100_000 * i}
            | {"label_lidar_std_path": name}
        )
    (out / "data_info.json").write_text(json.dumps(frames))
    origin = (site.frame.lat0, site.frame.lon0, 90.0)  # the frame's x axis: east
    made = import_dair_v2x(out, tmp_path / "site", origin, camera_id="cam-b")
    truth = read_cameras_json(made / "truth" / "cameras.json")["cam-b"]
    assert abs(truth.lat - cam.lat) < 1e-8 and abs(truth.lon - cam.lon) < 1e-8
    for key in ("heading_deg", "pitch_deg", "roll_deg"):
        assert abs(getattr(truth, key) - getattr(cam, key)) < 1e-6, key
    assert abs(truth.height_m - cam.height_m) < 1e-3
    assert np.abs(truth.pinhole().K - pin.K).max() < 1e-6
