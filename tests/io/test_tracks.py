"""Track files: every refusal names file, row and column; CSV = Parquet; MOTChallenge."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from io_checks import assert_names_place as _check

from roadsync.errors import InputError
from roadsync.io.tracks import read_camera_tracks, read_reference_tracks

REF_HEADER = "timestamp,track_id,lat,lon,heading_deg,speed_mps"
REF_ROWS = [
    "0.0,1,30.2741,120.1551,90,10",
    "0.1,1,30.2742,120.1552,90,10",
    "0.0,2,30.2743,120.1553,180,5",
    "0.1,2,30.2744,120.1554,180,5",
]
CAM_HEADER = "timestamp,track_id,x1,y1,x2,y2,score"
CAM_ROWS = [
    "0.0,7,100,200,150,260,0.9",
    "0.1,7,110,205,160,265,0.8",
    "0.0,car-3,500,600,620,700,0.7",
]


def _write(tmp_path: Path, name: str, header: str | None, rows: list[str]) -> Path:
    p = tmp_path / name
    lines = ([header] if header is not None else []) + rows
    p.write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
    return p


def _ref_with(row_index: int, column: str, value: str) -> list[str]:
    names = REF_HEADER.split(",")
    rows = [r.split(",") for r in REF_ROWS]
    rows[row_index][names.index(column)] = value
    return [",".join(r) for r in rows]


def _cam_with(row_index: int, column: str, value: str) -> list[str]:
    names = CAM_HEADER.split(",")
    rows = [r.split(",") for r in CAM_ROWS]
    rows[row_index][names.index(column)] = value
    return [",".join(r) for r in rows]


# ------------------------------------------------------------------ whole-file refusals
@pytest.mark.parametrize("reader", [read_reference_tracks, read_camera_tracks])
def test_missing_file(tmp_path: Path, reader) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "nope.csv"
    with pytest.raises(InputError, match="does not exist") as exc:
        reader(p)
    _check(exc, p, None, None)


@pytest.mark.parametrize("reader", [read_reference_tracks, read_camera_tracks])
def test_empty_file(tmp_path: Path, reader) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "empty.csv"
    p.write_bytes(b"")
    with pytest.raises(InputError, match="empty") as exc:
        reader(p)
    _check(exc, p, None, None)


@pytest.mark.parametrize(
    ("reader", "header"), [(read_reference_tracks, REF_HEADER), (read_camera_tracks, CAM_HEADER)]
)
def test_header_only(tmp_path: Path, reader, header: str) -> None:  # type: ignore[no-untyped-def]
    p = _write(tmp_path, "h.csv", header, [])
    with pytest.raises(InputError, match="no rows") as exc:
        reader(p)
    _check(exc, p, None, None)


@pytest.mark.parametrize(
    "column", ["timestamp", "lat", "lon", "heading_deg", "speed_mps", "track_id"]
)
def test_reference_missing_column(tmp_path: Path, column: str) -> None:
    names = REF_HEADER.split(",")
    k = names.index(column)
    rows = [",".join(v for i, v in enumerate(r.split(",")) if i != k) for r in REF_ROWS]
    p = _write(tmp_path, "ref.csv", ",".join(n for n in names if n != column), rows)
    with pytest.raises(InputError, match="missing required column") as exc:
        read_reference_tracks(p)
    _check(exc, p, None, column)


@pytest.mark.parametrize("column", ["timestamp", "x1", "y1", "x2", "y2", "track_id"])
def test_camera_missing_column(tmp_path: Path, column: str) -> None:
    names = CAM_HEADER.split(",")
    k = names.index(column)
    rows = [",".join(v for i, v in enumerate(r.split(",")) if i != k) for r in CAM_ROWS]
    p = _write(tmp_path, "cam.csv", ",".join(n for n in names if n != column), rows)
    with pytest.raises(InputError, match="missing required column") as exc:
        read_camera_tracks(p)
    _check(exc, p, None, column)


# ------------------------------------------------------------------ cell refusals
@pytest.mark.parametrize(
    ("row", "column", "value", "match"),
    [
        (2, "lat", "abc", "finite number"),
        (1, "timestamp", "nan", "finite number"),
        (3, "lon", "", "finite number"),
        (4, "speed_mps", "inf", "finite number"),
        (2, "heading_deg", "-inf", "finite number"),
        (3, "lat", "90.5", r"\[-90, 90\]"),
        (1, "lat", "-91", r"\[-90, 90\]"),
        (4, "lon", "180.01", r"\[-180, 180\]"),
        (2, "lon", "-200", r"\[-180, 180\]"),
        (3, "speed_mps", "-1", "speed >= 0"),
        (2, "track_id", "", "empty track_id"),
        (3, "track_id", " ", "empty track_id"),
    ],
)
def test_reference_bad_cell(tmp_path: Path, row: int, column: str, value: str, match: str) -> None:
    p = _write(tmp_path, "ref.csv", REF_HEADER, _ref_with(row - 1, column, value))
    with pytest.raises(InputError, match=match) as exc:
        read_reference_tracks(p)
    _check(exc, p, row, column)


@pytest.mark.parametrize(
    ("row", "column", "value", "match", "err_column"),
    [
        (2, "x1", "left", "finite number", "x1"),
        (3, "y2", "nan", "finite number", "y2"),
        (1, "timestamp", "inf", "finite number", "timestamp"),
        (2, "score", "high", "finite number", "score"),
        (2, "x1", "160", "x1 < x2", "x1"),  # x1 == x2
        (3, "x1", "700", "x1 < x2", "x1"),  # x1 > x2
        (1, "y1", "260", "y1 < y2", "y1"),
        (3, "y1", "800", "y1 < y2", "y1"),
        (2, "track_id", "", "empty track_id", "track_id"),
    ],
)
def test_camera_bad_cell(
    tmp_path: Path, row: int, column: str, value: str, match: str, err_column: str
) -> None:
    p = _write(tmp_path, "cam.csv", CAM_HEADER, _cam_with(row - 1, column, value))
    with pytest.raises(InputError, match=match) as exc:
        read_camera_tracks(p)
    _check(exc, p, row, err_column)


def test_duplicate_timestamp_track(tmp_path: Path) -> None:
    rows = [*REF_ROWS, "0.1,2,30.2745,120.1555,180,5"]
    p = _write(tmp_path, "ref.csv", REF_HEADER, rows)
    with pytest.raises(InputError, match="duplicate") as exc:
        read_reference_tracks(p)
    _check(exc, p, 5, "track_id")
    rows = [*CAM_ROWS[:1], "0.0,7,1,2,3,4,0.5", *CAM_ROWS[1:]]
    p = _write(tmp_path, "cam.csv", CAM_HEADER, rows)
    with pytest.raises(InputError, match="duplicate") as exc:
        read_camera_tracks(p)
    _check(exc, p, 2, "track_id")


def test_same_timestamp_different_tracks_is_fine(tmp_path: Path) -> None:
    df = read_reference_tracks(_write(tmp_path, "ref.csv", REF_HEADER, REF_ROWS))
    assert len(df) == 4


# ------------------------------------------------------------------ good files
def test_good_reference_csv_and_parquet_read_identically(tmp_path: Path) -> None:
    csv = _write(tmp_path, "ref.csv", REF_HEADER + ",length_m", [r + ",4.5" for r in REF_ROWS])
    a = read_reference_tracks(csv)
    pq = tmp_path / "ref.parquet"
    pd.read_csv(csv).to_parquet(pq, index=False)  # track_id written as integers
    b = read_reference_tracks(pq)
    pd.testing.assert_frame_equal(a, b)
    assert list(a["track_id"]) == ["1", "1", "2", "2"]
    assert a["track_id"].map(type).eq(str).all()
    np.testing.assert_allclose(a["lat"], [30.2741, 30.2742, 30.2743, 30.2744])
    assert set(a.columns) >= {
        "timestamp",
        "track_id",
        "lat",
        "lon",
        "heading_deg",
        "speed_mps",
        "length_m",
        "row",
    }
    assert list(a["row"]) == [1, 2, 3, 4]


def test_reference_heading_wrapped(tmp_path: Path) -> None:
    df = read_reference_tracks(
        _write(tmp_path, "ref.csv", REF_HEADER, _ref_with(0, "heading_deg", "-90"))
    )
    assert df.loc[df["row"] == 1, "heading_deg"].item() == pytest.approx(270.0)


def test_good_camera_csv_and_parquet_read_identically(tmp_path: Path) -> None:
    csv = _write(tmp_path, "cam.csv", CAM_HEADER, CAM_ROWS)
    a = read_camera_tracks(csv)
    pq = tmp_path / "cam.parquet"
    pd.read_csv(csv, dtype={"track_id": str}).to_parquet(pq, index=False)
    b = read_camera_tracks(pq)
    pd.testing.assert_frame_equal(a, b)
    # sorted by (track_id, timestamp), with the 1-based input row kept
    assert list(a["track_id"]) == ["7", "7", "car-3"]
    assert list(a["row"]) == [1, 2, 3]
    np.testing.assert_allclose(a[["x1", "y1", "x2", "y2"]].to_numpy()[2], [500, 600, 620, 700])


def test_track_ids_normalised_to_strings(tmp_path: Path) -> None:
    df = pd.DataFrame(
        {
            "timestamp": [0.0, 0.0, 0.1],
            "track_id": [3, 12, 3],
            "x1": [1.0, 5.0, 2.0],
            "y1": [1.0, 5.0, 2.0],
            "x2": [4.0, 9.0, 5.0],
            "y2": [4.0, 9.0, 5.0],
        }
    )
    pq = tmp_path / "ints.parquet"
    df.to_parquet(pq, index=False)
    out = read_camera_tracks(pq)
    assert sorted(set(out["track_id"])) == ["12", "3"]
    assert out["track_id"].map(type).eq(str).all()
    csv = _write(tmp_path, "sp.csv", CAM_HEADER, ["0.0, a7 ,1,2,3,4,0.5"])
    assert read_camera_tracks(csv)["track_id"].tolist() == ["a7"]


# ------------------------------------------------------------------ MOTChallenge
MOT = [
    "1,5,100,200,50,60,0.9,-1,-1,-1",
    "2,5,104,202,50,60,0.8,-1,-1,-1",
    "11,9,300,400,20,30,0.7,-1,-1,-1",
]


def test_mot_frames_to_timestamps(tmp_path: Path) -> None:
    p = _write(tmp_path, "cam.txt", None, MOT)
    df = read_camera_tracks(p, fps=10.0, start_time=100.0).sort_values("row")
    # frame 1 -> start_time; frame k -> start_time + (k - 1) / fps
    np.testing.assert_allclose(df["timestamp"], [100.0, 100.1, 101.0])
    assert df["track_id"].tolist() == ["5", "5", "9"]
    np.testing.assert_allclose(
        df[["x1", "y1", "x2", "y2"]].to_numpy(),
        [[100, 200, 150, 260], [104, 202, 154, 262], [300, 400, 320, 430]],
    )
    np.testing.assert_allclose(df["score"], [0.9, 0.8, 0.7])
    df0 = read_camera_tracks(p, fps=25.0).sort_values("row")
    np.testing.assert_allclose(df0["timestamp"], [0.0, 0.04, 0.4])


@pytest.mark.parametrize("fps", [None, 0.0, -5.0])
def test_mot_without_fps(tmp_path: Path, fps: float | None) -> None:
    p = _write(tmp_path, "cam.txt", None, MOT)
    with pytest.raises(InputError, match="fps") as exc:
        read_camera_tracks(p, fps=fps)
    _check(exc, p, None, "fps")


@pytest.mark.parametrize(
    ("row", "field", "value", "column"),
    [
        (2, 4, "0", "bb_width"),
        (3, 5, "-3", "bb_height"),
        (1, 4, "wide", "bb_width"),
        (2, 0, "x", "frame"),
    ],
)
def test_mot_bad_values(tmp_path: Path, row: int, field: int, value: str, column: str) -> None:
    rows = [r.split(",") for r in MOT]
    rows[row - 1][field] = value
    p = _write(tmp_path, "cam.txt", None, [",".join(r) for r in rows])
    with pytest.raises(InputError) as exc:
        read_camera_tracks(p, fps=10.0)
    _check(exc, p, row, column)


def test_mot_too_few_fields_and_missing(tmp_path: Path) -> None:
    p = _write(tmp_path, "cam.txt", None, ["1,5,100,200,50", "2,5,104,202,50"])
    with pytest.raises(InputError, match="at least 6") as exc:
        read_camera_tracks(p, fps=10.0)
    _check(exc, p, None, None)
    missing = tmp_path / "none.txt"
    with pytest.raises(InputError, match="does not exist") as exc:
        read_camera_tracks(missing, fps=10.0)
    _check(exc, missing, None, None)


def test_blank_optional_cells_are_unknown_but_text_is_refused(tmp_path: Path) -> None:
    sizes = [",4.5", ",", ",4.6", ","]
    path = _write(
        tmp_path,
        "ref.csv",
        REF_HEADER + ",length_m",
        [r + s for r, s in zip(REF_ROWS, sizes, strict=True)],
    )
    df = read_reference_tracks(path)
    assert np.isnan(df["length_m"]).tolist() == [False, True, False, True]
    bad = _write(tmp_path, "bad.csv", REF_HEADER + ",length_m", [r + ",long" for r in REF_ROWS])
    with pytest.raises(InputError) as exc:
        read_reference_tracks(bad)
    _check(exc, bad, 1, "length_m")
    inf = _write(tmp_path, "inf.csv", REF_HEADER + ",length_m", [r + ",inf" for r in REF_ROWS])
    with pytest.raises(InputError):
        read_reference_tracks(inf)
