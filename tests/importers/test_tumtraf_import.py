"""``roadsync import tumtraf`` on the real files in shared/data/tumtraf (issue 16, item 2)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pymap3d
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.errors import InputError, RoadsyncError
from roadsync.importers.tumtraf import import_tumtraf, read_tumtraf_labels
from roadsync.io import read_cameras_json
from roadsync.io.site import load_site

sys.path.insert(0, str(Path(__file__).parent))
from tumtraf_frames import LABELS, REAL, TUMTRAF, offset_start, write_frames

pytestmark = pytest.mark.skipif(not LABELS.exists(), reason="shared/data/tumtraf is absent")
CALIBS = [str(TUMTRAF / f"s110_camera_basler_{c}_8mm.json") for c in ("south1", "south2")]


@pytest.fixture(scope="module")
def one_frame(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return import_tumtraf([str(LABELS)], tmp_path_factory.mktemp("tt") / "site", CALIBS)


def _footprints_lidar() -> pd.DataFrame:
    lab, _, _, _ = read_tumtraf_labels([str(LABELS)])
    r = lab.rows
    up = Rotation.from_quat(r[["qx", "qy", "qz", "qw"]].to_numpy(float)).as_matrix()[:, :, 2]
    foot = r[["x", "y", "z"]].to_numpy(float) - 0.5 * r["height_m"].to_numpy(float)[:, None] * up
    return pd.DataFrame(foot, columns=["x", "y", "z"], index=r["track_id"])


def test_site_in_the_contract(one_frame: Path) -> None:
    site = load_site(one_frame / "site.yaml")
    assert [c.id for c in site.cameras] == [Path(c).stem for c in CALIBS]
    ref = pd.read_csv(one_frame / "lidar-1.csv")
    assert len(ref) == 12  # the frame's 11 cars and a truck; its 3 pedestrians left out
    assert set(ref["class"]) == {"car", "truck"}
    assert {"alt_m", "length_m", "heading_deg"} <= set(ref.columns)
    info = json.loads((one_frame / "import.json").read_text())
    assert info["anchor"] == "s110_base" and info["frames"] == 1


def test_truth_projects_the_reference_as_the_dataset_does(one_frame: Path) -> None:
    """The georeference chain (LiDAR -> s110_base -> WGS84) and the camera's pose are
    one: a reference footprint, through the truth camera in roadsync's model, lands on
    the pixel of the dataset's own projection matrix."""
    cams = read_cameras_json(one_frame / "truth" / "cameras.json")
    ref = pd.read_csv(one_frame / "lidar-1.csv").set_index("track_id")
    foot = _footprints_lidar().loc[ref.index]
    for cid, cam in cams.items():
        p = np.array(
            json.loads(Path(TUMTRAF / f"{cid}.json").read_text())[
                "projection_from_s110_lidar_ouster_south"
            ]
        )
        h = np.c_[foot.to_numpy(), np.ones(len(foot))] @ p.T
        uv_ds = h[:, :2] / h[:, 2:3]
        inside = (
            (h[:, 2] > 0)
            & (uv_ds[:, 0] > 0)
            & (uv_ds[:, 0] < 1920)
            & (uv_ds[:, 1] > 0)
            & (uv_ds[:, 1] < 1200)
        )
        e, n, u = pymap3d.geodetic2enu(
            ref["lat"], ref["lon"], ref["alt_m"], cam.lat, cam.lon, cam.fit["road_alt_m"]
        )
        uv = cam.pinhole().project(np.c_[e, n, u])
        assert inside.sum() >= 4
        assert np.abs(uv - uv_ds)[inside].max() < 0.02  # the CSV's 1e-9 degrees


def test_truth_matches_the_real_site(one_frame: Path) -> None:
    """The real-geometry site (another build of the same georeference) agrees."""
    truth = json.loads((REAL / "truth" / "truth.json").read_text())["cameras"]
    cams = read_cameras_json(one_frame / "truth" / "cameras.json")
    for cid, name in (
        ("s110_camera_basler_south1_8mm", "cam-south1"),
        ("s110_camera_basler_south2_8mm", "cam-south2"),
    ):
        cam, t = cams[cid], truth[name]
        e, n, _ = pymap3d.geodetic2enu(cam.lat, cam.lon, 0, t["lat"], t["lon"], 0)
        assert np.hypot(e, n) < 0.01  # metres: the metric anchor against UTM grid metres
        assert abs(cam.heading_deg - t["heading_deg"]) < 0.01
        assert abs(cam.pitch_deg - t["pitch_level_deg"]) < 0.01
        assert abs(cam.fx - t["fx"]) < 1e-3 and abs(cam.cy - t["cy"]) < 1e-3


def test_cameras_from_the_labels_alone(tmp_path: Path) -> None:
    site = import_tumtraf([str(LABELS)], tmp_path / "s")
    cams = read_cameras_json(tmp_path / "s" / "truth" / "cameras.json")
    assert sorted(cams) == ["s110_camera_basler_south1_8mm", "s110_camera_basler_south2_8mm"]
    assert abs(cams["s110_camera_basler_south1_8mm"].heading_deg - 289.4976) < 0.01
    assert (site / "s110_camera_basler_south2_8mm.csv").exists()


def test_two_d_labels_become_the_camera_tracks(tmp_path: Path) -> None:
    doc = json.loads(LABELS.read_text())
    frame = next(iter(doc["openlabel"]["frames"].values()))
    obj = next(iter(frame["objects"].values()))
    obj["object_data"]["bbox"] = [
        {
            "name": "box",
            "val": [500.0, 400.0, 100.0, 60.0],
            "coordinate_system": "s110_camera_basler_south2_8mm",
        }
    ]
    f = tmp_path / "labels.json"
    f.write_text(json.dumps(doc))
    site = import_tumtraf([str(f)], tmp_path / "s", CALIBS)
    boxes = pd.read_csv(site / "s110_camera_basler_south2_8mm.csv")
    assert boxes[["x1", "y1", "x2", "y2"]].to_numpy().tolist() == [[450.0, 370.0, 550.0, 430.0]]
    assert len(pd.read_csv(site / "s110_camera_basler_south1_8mm.csv")) > 1  # projected


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (
            lambda f: f["objects"][next(iter(f["objects"]))]["object_data"]["cuboid"].update(
                val=[1.0, 2.0]
            ),
            "cuboid/val",
        ),
        (lambda f: f["frame_properties"].pop("timestamp"), "frame_properties/timestamp"),
    ],
)
def test_bad_labels_name_file_and_key(tmp_path: Path, edit, where: str) -> None:  # type: ignore[no-untyped-def]
    doc = json.loads(LABELS.read_text())
    edit(next(iter(doc["openlabel"]["frames"].values())))
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=where) as exc:
        import_tumtraf([str(f)], tmp_path / "s", CALIBS)
    assert str(f) in str(exc.value)
    assert not (tmp_path / "s").exists()  # nothing half-written


def test_unknown_frame_needs_an_origin(tmp_path: Path) -> None:
    with pytest.raises(RoadsyncError, match="--origin"):
        import_tumtraf([str(LABELS)], tmp_path / "s", CALIBS, anchor="s110_lidar_ouster_south")
    site = import_tumtraf(
        [str(LABELS)],
        tmp_path / "s",
        CALIBS,
        anchor="s110_lidar_ouster_south",
        origin=(48.2495, 11.6311, 90.0),
    )
    assert (site / "site.yaml").exists()


def test_cli_bad_input_exit_2(tmp_path: Path) -> None:
    f = tmp_path / "x.json"
    f.write_text("{not json")
    res = CliRunner().invoke(app, ["import", "tumtraf", str(f), "--out", str(tmp_path / "s")])
    assert res.exit_code == 2 and "not valid JSON" in res.output
    res = CliRunner().invoke(app, ["import", "kitti", str(f), "--out", str(tmp_path / "s")])
    assert res.exit_code == 2


@pytest.mark.slow
def test_imported_frames_synchronise(tmp_path: Path) -> None:
    """30 s of the real site's labels in the dataset's format (one OpenLABEL file a frame,
    see tumtraf_frames.py; not the dataset's own label files: one frame of those is on
    disk) -> import -> sync from a wrong start (heading 20 degrees off, height 1 m off;
    not the truth rounded): both cameras synchronised, their ground points within 0.5 m
    RMS of the dataset's calibration within 60 m. (With no start at all south1 can fail:
    Algorithm 1's heading, see benchmarks/results/export.json.)"""
    from roadsync.importers.evaluate import compare_to_truth
    from roadsync.sync import SyncConfig, sync_site

    write_frames(tmp_path / "frames", t_max=30.0, step=2)
    site = import_tumtraf([str(tmp_path / "frames")], tmp_path / "site", CALIBS, initial="none")
    assert all(c.initial.heading_deg is None for c in load_site(site / "site.yaml").cameras)
    offset_start(site, heading_deg=20.0, height_m=1.0)
    truth = read_cameras_json(site / "truth" / "cameras.json")
    result = sync_site(load_site(site / "site.yaml"), SyncConfig(method="roadsync"), jobs=1)
    for cid, t in truth.items():
        outcome = result.outcomes[cid]
        assert outcome.status in ("ok", "degraded"), outcome.fit.get("reasons")
        assert outcome.camera is not None
        assert compare_to_truth(outcome.camera, t)["ground_rms_m"] < 0.5
