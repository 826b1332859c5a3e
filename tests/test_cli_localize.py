"""`roadsync localize` (and `roadsync sync` refusals) end to end through the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from cli_checks import flat as _flat
from cli_checks import localize as _localize
from cli_checks import output as _output
from roadsync.cli import app
from roadsync.geometry.boxes import project_boxes
from roadsync.geometry.geodesy import enu_from_geodetic, geodetic_from_enu
from roadsync.io.cameras_json import CalibratedCamera, write_cameras_json
from roadsync.localize import SIZE_PRIORS

LAT0, LON0 = 30.2741, 120.1551
OFFSET_S = 0.5
CAM = CalibratedCamera(
    id="cam-east",
    lat=LAT0,
    lon=LON0,
    width=1920,
    height=1080,
    height_m=8.0,
    heading_deg=75.0,
    pitch_deg=12.0,
    roll_deg=0.0,
    focal_px=1400.0,
    cx=960.0,
    cy=540.0,
    time_offset_s=OFFSET_S,
    fit={"status": "ok"},
)


def _scene() -> tuple[pd.DataFrame, np.ndarray]:
    """Camera tracks of three cars driving straight, projected from known 3D boxes, with
    the rows interleaved by time (not sorted by track), plus one box above the horizon."""
    cam = CAM.pinhole()
    size = np.array(SIZE_PRIORS["car"])
    cars = [  # (track_id, start east, start north, heading, speed)
        ("a", 2.0 + 25.0 * np.sin(np.radians(75)), 25.0 * np.cos(np.radians(75)), 75.0, 10.0),
        ("b", 35.0, 12.0, 255.0, 8.0),
        ("10", 20.0, 1.0, 85.0, 12.0),
    ]
    rows, centres = [], []
    for k in range(6):
        t = 100.0 + 0.1 * k
        for tid, e0, n0, psi, v in cars:
            d = v * 0.1 * k
            c = np.array([[e0 + d * np.sin(np.radians(psi)), n0 + d * np.cos(np.radians(psi))]])
            box = project_boxes(cam, c, np.array([psi]), size[None, :])[0]
            rows.append(
                {
                    "timestamp": t,
                    "track_id": tid,
                    "x1": box[0],
                    "y1": box[1],
                    "x2": box[2],
                    "y2": box[3],
                    "class": "car",
                }
            )
            centres.append(c[0])
        if k == 2:  # a box wholly above the horizon (sky)
            rows.append(
                {
                    "timestamp": t,
                    "track_id": "sky",
                    "x1": 900.0,
                    "y1": 10.0,
                    "x2": 1000.0,
                    "y2": 60.0,
                    "class": "car",
                }
            )
            centres.append([np.nan, np.nan])
    df = pd.DataFrame(rows)
    assert np.isfinite(df[["x1", "y1", "x2", "y2"]].to_numpy()).all()
    assert (df["x1"] > 0).all() and (df["x2"] < 1920).all() and (df["y2"] < 1080).all()
    return df, np.array(centres)


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path, pd.DataFrame, np.ndarray]:
    cams = write_cameras_json(tmp_path / "cameras.json", "site", {"cam-east": CAM})
    df, centres = _scene()
    tracks = tmp_path / "new.csv"
    df.to_csv(tracks, index=False)
    return cams, tracks, df, centres


def test_localize_writes_positions(files, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cams, tracks, df, centres = files
    out = tmp_path / "pos.csv"
    res = _localize(cams, "cam-east", tracks, out)
    assert res.exit_code == 0, _output(res)
    pos = pd.read_csv(out, dtype={"track_id": str})
    assert list(pos.columns[:4]) == ["timestamp", "track_id", "lat", "lon"]
    assert len(pos) == len(df)
    # one row per input row, in the input's order
    assert pos["track_id"].tolist() == df["track_id"].tolist()
    np.testing.assert_allclose(pos["timestamp"], df["timestamp"] - OFFSET_S, atol=1e-9)
    sky = (df["track_id"] == "sky").to_numpy()
    assert pos.loc[sky, ["lat", "lon"]].isna().all().all()
    assert pos.loc[~sky, ["lat", "lon"]].notna().all().all()
    # footprint centres within 0.5 m of the known centres
    en = enu_from_geodetic(pos.loc[~sky, "lat"], pos.loc[~sky, "lon"], LAT0, LON0)[:, :2]
    err = np.hypot(*(en - centres[~sky]).T)
    assert err.max() < 0.5, err
    # the raw file says the same (empty cells for the sky box)
    sky_line = out.read_text().splitlines()[1 + int(np.flatnonzero(sky)[0])]
    assert sky_line.split(",")[2:4] == ["", ""]


def test_localize_parquet_output_and_known_positions(files, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cams, tracks, _, centres = files
    out = tmp_path / "pos.parquet"
    res = _localize(cams, "cam-east", tracks, out)
    assert res.exit_code == 0, _output(res)
    pos = pd.read_parquet(out)
    ok = np.isfinite(centres[:, 0])
    truth = geodetic_from_enu(centres[ok], LAT0, LON0)
    np.testing.assert_allclose(pos.loc[ok, "lat"], truth[:, 0], atol=0.5 / 111_000)


def test_unknown_camera_exits_2(files, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cams, tracks, _, _ = files
    out = tmp_path / "pos.csv"
    res = _localize(cams, "cam-nope", tracks, out)
    assert res.exit_code == 2
    text = _flat(_output(res))
    assert _flat(str(cams)) in text
    assert "cam-nope" in text
    assert not out.exists()


@pytest.mark.parametrize(("column", "value", "row"), [("x1", "oops", 3), ("y2", "nan", 5)])
def test_bad_tracks_exit_2(
    files,
    tmp_path: Path,
    column: str,
    value: str,  # type: ignore[no-untyped-def]
    row: int,
) -> None:
    cams, _, df, _ = files
    bad = df.astype({column: object})
    bad.loc[row - 1, column] = value
    tracks = tmp_path / "bad.csv"
    bad.to_csv(tracks, index=False)
    out = tmp_path / "pos.csv"
    res = _localize(cams, "cam-east", tracks, out)
    assert res.exit_code == 2
    text = _flat(_output(res))
    assert _flat(str(tracks)) in text
    assert f"row{row}" in text and f"'{column}'" in text
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "cameras.json", "new.csv"]


def test_missing_tracks_file_exit_2(files, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cams, _, _, _ = files
    out = tmp_path / "pos.csv"
    missing = tmp_path / "missing.csv"
    res = _localize(cams, "cam-east", missing, out)
    assert res.exit_code == 2
    assert _flat(str(missing)) in _flat(_output(res))
    assert not out.exists()


def test_sync_bad_reference_latitude_exits_2(tmp_path: Path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    (site / "lidar.csv").write_text(
        "timestamp,track_id,lat,lon,heading_deg,speed_mps\n"
        "0.0,1,30.2741,120.1551,90,10\n"
        "0.1,1,95.0,120.1552,90,10\n"
    )
    (site / "cam.csv").write_text("timestamp,track_id,x1,y1,x2,y2\n0.0,1,10,20,30,40\n")
    (site / "site.yaml").write_text(
        "name: tiny\nreference:\n  - id: lidar\n    tracks: lidar.csv\ncameras:\n"
        "  - id: cam\n    lat: 30.2741\n    lon: 120.1551\n    width: 1920\n    height: 1080\n"
        "    tracks: cam.csv\n"
    )
    out = tmp_path / "out"
    res = CliRunner().invoke(
        app, ["sync", str(site / "site.yaml"), "--out", str(out), "--jobs", "1"]
    )
    assert res.exit_code == 2, _output(res)
    text = _flat(_output(res))
    assert _flat(str(site / "lidar.csv")) in text
    assert "row2" in text and "'lat'" in text
    assert not (out / "cameras.json").exists()
