"""The fusion's inputs and outputs: localised files checked by row and column, GeoParquet
and GeoJSON written whole, ID=FILE pairs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from roadsync.errors import InputError
from roadsync.fuse.command import _write_together, parse_pairs
from roadsync.fuse.sources import camera_rows
from roadsync.fuse.write import read_fused, write_geojson, write_geoparquet
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera

PLANE = TangentPlane(30.0, 120.0)
CAM = CalibratedCamera(
    id="cam-a", lat=30.0, lon=120.0, width=1920, height=1080, height_m=8.0,
    heading_deg=90.0, pitch_deg=10.0, roll_deg=0.0, focal_px=1500.0, cx=960.0, cy=540.0,
)  # fmt: skip


def _fused(n: int = 3) -> pd.DataFrame:
    lat, lon = PLANE.geodetic(np.arange(n) * 10.0, np.zeros(n))
    return pd.DataFrame(
        {
            "global_id": [1] * (n - 1) + [2],
            "timestamp": np.arange(n) * 0.1,
            "lat": lat,
            "lon": lon,
            "sigma_m": 0.3,
            "sources": "cam-a:1",
        }
    )


def test_localised_file_is_read_in_the_site_frame(tmp_path: Path) -> None:
    lat, lon = PLANE.geodetic([5.0, 6.0], [1.0, 1.0])
    f = tmp_path / "loc.csv"
    pd.DataFrame(
        {
            "timestamp": [0.0, 0.1, 0.2],
            "track_id": ["7", "7", "7"],
            "lat": [lat[0], lat[1], None],  # the last one could not be placed
            "lon": [lon[0], lon[1], None],
            "flag": ["", "", "above_horizon"],
            "sigma_m": [0.4, 0.5, None],
        }
    ).to_csv(f, index=False)
    rows = camera_rows(f, CAM, PLANE)
    assert len(rows) == 2 and (rows["source"] == "cam-a").all()
    np.testing.assert_allclose(rows[["east_m", "north_m"]], [[5.0, 1.0], [6.0, 1.0]], atol=1e-6)
    np.testing.assert_allclose(rows["sigma_m"], [0.4, 0.5])


@pytest.mark.parametrize(
    ("text", "row", "column"),
    [
        ("timestamp,track_id,lat,lon\n0,1,30.0,120.0\nx,1,30.0,120.0\n", 2, "timestamp"),
        ("timestamp,track_id,lat,lon\n0,1,30.0,181.0\n", 1, "lon"),
        ("timestamp,track_id,lat,lon,sigma_m\n0,1,30.0,120.0,-1\n", 1, "sigma_m"),
        ("timestamp,track_id,lat,lon\n0,1,30.0,\n", 1, None),
    ],
)
def test_bad_localised_cells_are_named(tmp_path: Path, text: str, row: int, column) -> None:
    f = tmp_path / "loc.csv"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        camera_rows(f, CAM, PLANE)
    assert err.value.row == row and err.value.column == column and err.value.file == str(f)


def test_a_file_of_neither_kind_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "x.csv"
    f.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="neither camera tracks"):
        camera_rows(f, CAM, PLANE)
    with pytest.raises(InputError, match="does not exist"):
        camera_rows(tmp_path / "missing.csv", CAM, PLANE)


def test_geoparquet_and_geojson_round_trip(tmp_path: Path) -> None:
    fused = _fused()
    out = write_geoparquet(fused, tmp_path / "f.parquet")
    geo = json.loads(pq.read_schema(out).metadata[b"geo"])
    assert geo["version"] == "1.1.0" and "crs" not in geo["columns"]["geometry"]  # CRS84
    bbox = geo["columns"]["geometry"]["bbox"]
    assert bbox[0] == pytest.approx(fused["lon"].min()) and bbox[3] == pytest.approx(30.0)
    back = read_fused(out)
    pd.testing.assert_frame_equal(back, fused)
    gj = json.loads(write_geojson(fused, tmp_path / "f.geojson").read_text())
    kinds = {f["properties"]["global_id"]: f["geometry"]["type"] for f in gj["features"]}
    assert kinds == {1: "LineString", 2: "Point"}
    assert gj["features"][0]["geometry"]["coordinates"][0] == pytest.approx([120.0, 30.0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.geojson", "f.parquet"]


def test_an_empty_geoparquet_has_no_bbox(tmp_path: Path) -> None:
    out = write_geoparquet(_fused().iloc[:0], tmp_path / "e.parquet")
    geo = json.loads(pq.read_schema(out).metadata[b"geo"])
    assert "bbox" not in geo["columns"]["geometry"]  # optional; [] would be invalid
    assert len(read_fused(out)) == 0


def test_outputs_are_moved_into_place_together_or_not_at_all(tmp_path: Path) -> None:
    old = tmp_path / "a.parquet"
    old.write_text("old")

    def fail(p: Path) -> None:
        p.write_text("half")
        raise RuntimeError("the map failed")

    writers = {
        old: lambda p: write_geoparquet(_fused(), p),
        tmp_path / "a.geojson": lambda p: write_geojson(_fused(), p),
        tmp_path / "a.html": fail,
    }
    with pytest.raises(RuntimeError, match="the map failed"):
        _write_together(writers)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet"]  # no temporaries
    assert old.read_text() == "old"
    del writers[tmp_path / "a.html"]
    _write_together(writers)
    assert len(read_fused(old)) == 3 and (tmp_path / "a.geojson").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.geojson", "a.parquet"]


def test_read_fused_refuses_other_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        read_fused(tmp_path / "none.parquet")
    other = tmp_path / "o.parquet"
    pd.DataFrame({"a": [1]}).to_parquet(other)
    with pytest.raises(InputError) as err:
        read_fused(other)
    assert err.value.column == "global_id"
    text = tmp_path / "t.parquet"
    text.write_text("not parquet")
    with pytest.raises(InputError, match="not a fused-tracks GeoParquet"):
        read_fused(text)


def test_pairs() -> None:
    assert parse_pairs(["cam-a=a.csv", "dir/cam-b.parquet"], "--tracks") == {
        "cam-a": "a.csv",
        "cam-b": "dir/cam-b.parquet",
    }
    with pytest.raises(InputError, match="given twice"):
        parse_pairs(["a=x.csv", "a=y.csv"], "--tracks")
    with pytest.raises(InputError, match="expected ID=FILE"):
        parse_pairs(["a="], "--tracks")
