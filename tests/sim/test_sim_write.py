"""The written site folder: the data contract, truth/, determinism, the CLI."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.io import site as site_io
from roadsync.io import tracks as tracks_io
from roadsync.sim import Scenario, default_intersection, simulate, simulate_to

LIDAR = {
    "timestamp": "f",
    "track_id": "i",
    "lat": "f",
    "lon": "f",
    "heading_deg": "f",
    "speed_mps": "f",
    "length_m": "f",
    "width_m": "f",
    "height_m": "f",
    "class": "O",
}
CAMERA = {
    "timestamp": "f",
    "track_id": "i",
    "x1": "f",
    "y1": "f",
    "x2": "f",
    "y2": "f",
    "score": "f",
    "class": "O",
}


def _check_columns(df: pd.DataFrame, spec: dict[str, str], name: str) -> None:
    assert list(df.columns) == list(spec), name
    for col, kind in spec.items():
        assert df[col].dtype.kind == kind, (name, col, df[col].dtype)


def test_site_folder_follows_the_contract(default_site: Path) -> None:
    out = default_site.parent
    site = yaml.safe_load(default_site.read_text())
    assert site["reference"] == [{"id": "lidar-1", "tracks": "lidar-1.csv"}]
    _check_columns(pd.read_csv(out / "lidar-1.csv"), LIDAR, "lidar-1.csv")
    for cam in site["cameras"]:
        assert set(cam) == {"id", "lat", "lon", "width", "height", "tracks", "fps", "initial"}
        assert set(cam["initial"]) == {
            "height_m",
            "pitch_deg",
            "roll_deg",
            "vfov_deg",
            "heading_deg",
        }
        assert -90 <= cam["lat"] <= 90 and -180 <= cam["lon"] <= 180
        df = pd.read_csv(out / cam["tracks"])
        _check_columns(df, CAMERA, cam["tracks"])
        ids = pd.read_csv(out / "truth" / f"{cam['id']}_ids.csv")
        assert list(ids.columns) == ["timestamp", "track_id", "vehicle_id", "kind"]
        assert set(ids["kind"]) == {"moving"}  # a clean scene: every row a moving vehicle
        assert len(ids) == len(df)
        np.testing.assert_array_equal(ids["track_id"], df["track_id"])
    lidar = pd.read_csv(out / "lidar-1.csv")
    assert lidar["lat"].between(30.26, 30.29).all() and lidar["lon"].between(120.14, 120.17).all()
    assert lidar["heading_deg"].between(0, 360, inclusive="left").all()
    assert list(pd.read_csv(out / "truth" / "lidar_ids.csv").columns) == ["track_id", "vehicle_id"]


def test_roadsync_io_accepts_the_site(default_site: Path) -> None:
    site = site_io.load_site(default_site)
    assert len(site.cameras) == 4
    ref = tracks_io.read_reference_tracks(default_site.parent / "lidar-1.csv")
    assert len(ref) > 1000
    cam = tracks_io.read_camera_tracks(default_site.parent / "cam-north.csv")
    assert len(cam) > 1000


def test_truth_files(default_site: Path, default_scene: Scenario) -> None:
    truth = json.loads((default_site.parent / "truth" / "truth.json").read_text())
    assert truth["seed"] == 0 and truth["scene"] == "intersection"
    assert truth["origin"] == {"lat": 30.2741, "lon": 120.1551}
    keys = {
        "lat",
        "lon",
        "height_m",
        "heading_deg",
        "pitch_deg",
        "roll_deg",
        "focal_px",
        "vfov_deg",
        "cx",
        "cy",
        "clock_offset_s",
    }
    site = yaml.safe_load(default_site.read_text())
    for cam in site["cameras"]:
        t = truth["cameras"][cam["id"]]
        assert keys <= set(t)
        # the reported pole is off by the GNSS error (1 m): about 9e-6 deg
        d_m = np.hypot(
            (cam["lat"] - t["lat"]) * 111_000,
            (cam["lon"] - t["lon"]) * 111_000 * np.cos(np.radians(t["lat"])),
        )
        assert 0.9 < d_m < 1.1
    v = pd.read_parquet(default_site.parent / "truth" / "vehicles.parquet")
    for col in (
        "timestamp",
        "vehicle_id",
        "east_m",
        "north_m",
        "lat",
        "lon",
        "heading_deg",
        "speed_mps",
        "length_m",
        "width_m",
        "height_m",
        "class",
    ):
        assert col in v.columns
    assert len(v) == len(default_scene.vehicles)


def test_same_seed_same_scene() -> None:
    config = replace(default_intersection(5), duration_s=20.0)
    a, b = simulate(config), simulate(config)
    pd.testing.assert_frame_equal(a.vehicles, b.vehicles)
    pd.testing.assert_frame_equal(a.lidar_tracks, b.lidar_tracks)
    for cam in a.camera_tracks:
        pd.testing.assert_frame_equal(a.camera_tracks[cam], b.camera_tracks[cam])
    c = simulate(replace(default_intersection(6), duration_s=20.0))
    assert not a.vehicles["east_m"].head(50).equals(c.vehicles["east_m"].head(50))


def test_simulate_to_and_cli(tmp_path: Path) -> None:
    site = simulate_to(tmp_path / "a", preset="highway", seed=1, duration_s=10.0)
    assert site.name == "site.yaml" and (site.parent / "cam-south.csv").is_file()
    result = CliRunner().invoke(
        app,
        [
            "simulate",
            "--out",
            str(tmp_path / "b"),
            "--seed",
            "1",
            "--preset",
            "highway",
            "--duration",
            "10",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "site.yaml" in result.output
    a = (tmp_path / "a" / "cam-south.csv").read_bytes()
    assert a == (tmp_path / "b" / "cam-south.csv").read_bytes()
    bad = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path / "c"), "--preset", "x"])
    assert bad.exit_code != 0


@pytest.mark.parametrize("name", ["rotated", "long-focus"])
def test_other_presets_write(tmp_path: Path, name: str) -> None:
    site = simulate_to(tmp_path, preset=name, seed=2, duration_s=15.0)
    data = yaml.safe_load(site.read_text())
    for cam in data["cameras"]:
        assert len(pd.read_csv(site.parent / cam["tracks"])) > 0
