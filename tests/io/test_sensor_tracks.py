"""Radar and LiDAR track files (the contract's sensors:): refusals name file, row and
column as the camera readers' do; CSV = Parquet; the site file's sensors: section."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from io_checks import assert_names_place as _check

from roadsync.errors import InputError
from roadsync.io.sensor_tracks import read_sensor_tracks
from roadsync.io.site import load_site

RADAR = "timestamp,track_id,range_m,azimuth_deg,radial_speed_mps"
RADAR_ROWS = ["0.0,1,40.0,-3.0,-8.1", "0.05,1,39.6,-3.1,-8.0", "0.0,2,80.0,10.0,"]
LIDAR = "timestamp,track_id,x_m,y_m,yaw_deg,class"
LIDAR_ROWS = ["0.0,a,10.0,-2.0,90,car", "0.1,a,11.0,-2.0,90,car"]


def _write(tmp_path: Path, name: str, header: str, rows: list[str]) -> Path:
    p = tmp_path / name
    p.write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")
    return p


def test_radar_and_lidar_read(tmp_path: Path) -> None:
    radar = read_sensor_tracks(_write(tmp_path, "r.csv", RADAR, RADAR_ROWS), "radar")
    assert list(radar["track_id"]) == ["1", "1", "2"]
    assert radar["radial_speed_mps"].isna().tolist() == [False, False, True]  # blank: unknown
    lidar = read_sensor_tracks(_write(tmp_path, "l.csv", LIDAR, LIDAR_ROWS), "lidar")
    assert lidar["x_m"].tolist() == [10.0, 11.0]


def test_parquet_reads_as_csv(tmp_path: Path) -> None:
    csv = _write(tmp_path, "r.csv", RADAR, RADAR_ROWS)
    pq = tmp_path / "r.parquet"
    pd.read_csv(csv, dtype={"track_id": str}).to_parquet(pq, index=False)
    a, b = read_sensor_tracks(csv, "radar"), read_sensor_tracks(pq, "radar")
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.parametrize(
    ("kind", "header", "rows", "row", "column"),
    [
        ("radar", RADAR, ["0.0,1,40.0,-3.0,1", "0.05,1,-4.0,-3.1,1"], 2, "range_m"),
        ("radar", RADAR, ["0.0,1,40.0,200.0,1"], 1, "azimuth_deg"),
        ("radar", RADAR, ["0.0,1,40.0,3.0,1", "0.1,1,40.0,3.0,abc"], 2, "radial_speed_mps"),
        ("radar", RADAR, ["0.0,1,40.0,3.0,1", "0.0,1,41.0,3.0,1"], 2, "track_id"),
        ("radar", RADAR, ["0.0,,40.0,3.0,1"], 1, "track_id"),
        ("radar", "timestamp,track_id,range_m", ["0.0,1,40.0"], None, "azimuth_deg"),
        ("lidar", LIDAR, ["0.0,a,nan,1,0,car"], 1, "x_m"),
        ("lidar", LIDAR, ["0.0,a,1,5000,0,car"], 1, "y_m"),
        ("lidar", LIDAR, ["1e13,a,1,5,0,car"], 1, "timestamp"),
        ("lidar", "timestamp,track_id,x_m,y_m,length_m", ["0,a,1,5,0"], 1, "length_m"),
    ],
)
def test_bad_cells_named(
    tmp_path: Path, kind: str, header: str, rows: list[str], row: int | None, column: str
) -> None:
    path = _write(tmp_path, f"{kind}.csv", header, rows)
    with pytest.raises(InputError) as exc:
        read_sensor_tracks(path, kind)
    _check(exc, path, row, column)


SITE = """\
name: s
reference:
  - id: lidar-1
    tracks: lidar-1.csv
sensors:
  - id: radar-1
    kind: {kind}
    lat: 30.2741
    lon: 120.1551
    heading_deg: 370
    tracks: radar-1.csv
"""


def test_site_with_sensors_only(tmp_path: Path) -> None:
    p = tmp_path / "site.yaml"
    p.write_text(SITE.format(kind="radar"), encoding="utf-8")
    site = load_site(p)
    assert site.cameras == [] and site.sensors[0].heading_deg == pytest.approx(10.0)
    assert site.input_paths()["sensors[0].tracks"] == tmp_path / "radar-1.csv"


def test_site_sensor_kind_and_emptiness_refused(tmp_path: Path) -> None:
    p = tmp_path / "site.yaml"
    p.write_text(SITE.format(kind="sonar"), encoding="utf-8")
    with pytest.raises(InputError) as exc:
        load_site(p)
    assert exc.value.column == "sensors[0].kind" and exc.value.row == 7
    p.write_text("reference:\n  - id: l\n    tracks: l.csv\n", encoding="utf-8")
    with pytest.raises(InputError, match="at least one camera"):
        load_site(p)


def test_sensor_id_of_a_camera_refused(tmp_path: Path) -> None:
    p = tmp_path / "site.yaml"
    cams = (
        "cameras:\n  - {id: radar-1, lat: 30.2, lon: 120.1, width: 10, height: 10, tracks: c.csv}\n"
    )
    p.write_text(SITE.format(kind="radar") + cams, encoding="utf-8")
    with pytest.raises(InputError, match="already a camera's") as exc:
        load_site(p)
    assert exc.value.column == "sensors[0].id"
