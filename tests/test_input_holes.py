"""Input that an adversarial review found accepted, or refused with the wrong cause
(issue "Nothing lost, nothing lies"): every case is now refused by file, row and column
with its real cause, or read correctly."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from cli_checks import flat, localize, output
from roadsync.errors import InputError, check_input_file
from roadsync.io.cameras_json import CalibratedCamera, read_cameras_file, write_cameras_json
from roadsync.io.site import load_site
from roadsync.io.tracks import read_camera_track_file, read_camera_tracks, read_reference_tracks
from roadsync.localize import localize_tracks

REF = "timestamp,track_id,lat,lon,heading_deg,speed_mps"
REF_ROWS = ["0.0,1,30.2741,120.1551,90,10", "0.1,1,30.2742,120.1552,90,10"]
CAM = "timestamp,track_id,x1,y1,x2,y2,score,class"
CAM_ROWS = ["0.0,7,100,200,150,260,0.9,car", "0.1,7,110,205,160,265,0.8,truck"]


def _check(
    err: pytest.ExceptionInfo[InputError], path: Path, row: int | None, column: str | None
) -> None:
    """The error names the file, the row and the column (attributes and message)."""
    assert (err.value.file, err.value.row, err.value.column) == (str(path), row, column)
    assert str(path) in str(err.value)


def _write(path: Path, header: str, rows: list[str], end: str = "") -> Path:
    """A CSV of ``header`` and ``rows``, each row ending in ``end``."""
    path.write_text("\n".join([header] + [r + end for r in rows]) + "\n")
    return path


# ------------------------------------------------------------------ columns


def test_a_duplicated_column_name_is_refused(tmp_path: Path) -> None:
    p = _write(tmp_path / "cam.csv", CAM.replace("score", "x1"), CAM_ROWS)
    with pytest.raises(InputError, match="twice") as err:
        read_camera_tracks(p)
    _check(err, p, None, "x1")
    pq.write_table(
        pa.table([pa.array([0.0]), pa.array([1.0])], names=["lat", "lat"]), tmp_path / "r.parquet"
    )
    with pytest.raises(InputError, match="twice") as err:
        read_reference_tracks(tmp_path / "r.parquet")
    _check(err, tmp_path / "r.parquet", None, "lat")


def test_a_trailing_comma_on_every_row_is_read_as_written(tmp_path: Path) -> None:
    clean = read_camera_tracks(_write(tmp_path / "a.csv", CAM, CAM_ROWS))
    rows_only = read_camera_tracks(_write(tmp_path / "b.csv", CAM, CAM_ROWS, end=","))
    header_too = read_camera_tracks(_write(tmp_path / "c.csv", CAM + ",", CAM_ROWS, end=","))
    for df in (rows_only, header_too):
        pd.testing.assert_frame_equal(df[clean.columns], clean)
    assert clean["class"].tolist() == ["car", "truck"]  # not shifted into 'score'


def test_a_value_without_a_column_name_is_refused_as_such(tmp_path: Path) -> None:
    p = _write(tmp_path / "cam.csv", CAM, [r + ",5" for r in CAM_ROWS])
    with pytest.raises(InputError, match="more values than the header") as err:
        read_camera_tracks(p)
    assert err.value.file == str(p) and "score" not in str(err.value).split(":")[-1][:20]
    some = _write(tmp_path / "some.csv", CAM, [CAM_ROWS[0], CAM_ROWS[1] + ","])
    with pytest.raises(InputError, match="line 3") as err:
        read_camera_tracks(some)
    assert "more values than the header" in str(err.value)


# ------------------------------------------------------------------ physics


@pytest.mark.parametrize(
    ("column", "value", "match"),
    [
        ("speed_mps", "1e308", r"\[0, 120\]"),
        ("speed_mps", "150", "432 km/h"),
        ("timestamp", "1.7e12", "milliseconds"),
        ("timestamp", "-1e9", "UNIX epoch"),
        ("length_m", "0", "blank when not known"),
        ("length_m", "100", r"\(0, 60\]"),
        ("heading_deg", "1e300", "degrees"),
    ],
)
def test_reference_values_beyond_physics_are_refused(
    tmp_path: Path, column: str, value: str, match: str
) -> None:
    header = REF + ",length_m"
    rows = [r + ",4.5" for r in REF_ROWS]
    cells = rows[1].split(",")
    cells[header.split(",").index(column)] = value
    p = _write(tmp_path / "ref.csv", header, [rows[0], ",".join(cells)])
    with pytest.raises(InputError, match=match) as err:
        read_reference_tracks(p)
    _check(err, p, 2, column)
    for t0 in (0.0, 1.7e9):  # scenario time and UNIX epoch seconds are both fine
        ok = [f"{t0 + 0.1 * k},1,30.2741,120.1551,90,10" for k in range(3)]
        assert len(read_reference_tracks(_write(tmp_path / "r.csv", REF, ok))) == 3


def test_pixels_far_beyond_the_image_are_refused_by_row(tmp_path: Path) -> None:
    p = _write(tmp_path / "cam.csv", CAM, [*CAM_ROWS, "0.2,7,-1e308,200,150,260,0.9,car"])
    with pytest.raises(InputError) as err:
        read_camera_tracks(p)
    _check(err, p, 3, "x1")
    # with the image known: a box reaching more than one image width beyond its border
    rows = [*CAM_ROWS, *(f"{0.2 + 0.1 * k},8,500,200,550,260,0.9,car" for k in range(200))]
    rows.append("9.9,9,-5000,200,150,260,0.9,car")
    p = _write(tmp_path / "far.csv", CAM, rows)
    with pytest.raises(InputError, match="within one image size") as err:
        read_camera_track_file(p, image_size=(1920, 1080))
    _check(err, p, len(rows), "x1")


# ------------------------------------------------------------------ files


def test_symlink_loops_broken_links_folders_and_pipes_are_named(tmp_path: Path) -> None:
    loop = tmp_path / "loop.csv"
    os.symlink(tmp_path / "loop2.csv", loop)
    os.symlink(loop, tmp_path / "loop2.csv")
    with pytest.raises(InputError, match="symbolic link loop") as err:
        read_camera_tracks(loop)
    _check(err, loop, None, None)
    broken = tmp_path / "broken.csv"
    os.symlink(tmp_path / "gone.csv", broken)
    with pytest.raises(InputError, match="broken symbolic link"):
        read_reference_tracks(broken)
    with pytest.raises(InputError, match="folder"):
        load_site(tmp_path)
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    with pytest.raises(InputError, match="not a regular file"):
        check_input_file(fifo)
    with pytest.raises(InputError, match="not a regular file"):
        read_camera_tracks(fifo)  # would block for ever if opened
    assert time.monotonic() - t0 < 5


def test_a_huge_site_file_and_an_alias_bomb_are_refused_at_once(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    big.write_text("name: s\n" + "# padding\n" * 120_000)
    t0 = time.monotonic()
    with pytest.raises(InputError, match="MB"):
        load_site(big)
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\nreference: *a8\ncameras: *a8\n")
    with pytest.raises(InputError, match="aliases expand"):
        load_site(bomb)
    assert time.monotonic() - t0 < 5
    # a few aliases are fine: pyyaml writes a dict shared by two cameras as an alias
    initial = {"height_m": 8.0, "pitch_deg": 10.0}
    cam = {"lat": 30.2741, "lon": 120.1551, "width": 1920, "height": 1080, "initial": initial}
    site = {
        "reference": [{"id": "lidar-1", "tracks": "l.csv"}],
        "cameras": [dict(cam, id="a", tracks="a.csv"), dict(cam, id="b", tracks="b.csv")],
    }
    text = yaml.safe_dump(site)
    assert "*id" in text
    (tmp_path / "site.yaml").write_text(text)
    assert [c.initial.pitch_deg for c in load_site(tmp_path / "site.yaml").cameras] == [10, 10]


# ------------------------------------------------------------------ one rule for paths

SITE = """\
reference:
  - id: lidar-1
    tracks: {ref}
cameras:
  - id: cam
    lat: 30.2741
    lon: 120.1551
    width: 1920
    height: 1080
    tracks: {tracks}
{more}"""


@pytest.mark.parametrize(
    ("key", "line"),
    [("reference[0].tracks", 3), ("cameras[0].tracks", 10), ("cameras[0].video", 11),
     ("cameras[0].image", 11)],
)  # fmt: skip
def test_every_path_that_leaves_the_site_folder_is_refused(
    tmp_path: Path, key: str, line: int
) -> None:
    outside = "../../somewhere/secret.csv"
    values = {"ref": "lidar.csv", "tracks": "cam.csv", "more": ""}
    if key.startswith("reference"):
        values["ref"] = outside
    elif key.endswith("tracks"):
        values["tracks"] = outside
    else:
        values["more"] = f"    {key.split('.')[-1]}: {outside}\n"
    folder = tmp_path / "a" / "site"
    folder.mkdir(parents=True)
    p = folder / "site.yaml"
    p.write_text(SITE.format(**values))
    with pytest.raises(InputError, match="--allow-outside-paths") as err:
        load_site(p)
    _check(err, p, line, key)
    assert "leads out of the site file's folder" in str(err.value)
    site = load_site(p, allow_outside_paths=True)
    assert site.input_paths()[key] == (tmp_path / "somewhere" / "secret.csv").resolve()


def test_relative_and_absolute_paths_are_read_and_logged(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    absolute = tmp_path / "elsewhere" / "lidar.csv"
    p = tmp_path / "site" / "site.yaml"
    p.parent.mkdir()
    p.write_text(SITE.format(ref=str(absolute), tracks="sub/../cam.csv", more=""))
    with caplog.at_level(logging.INFO, logger="roadsync.io.site"):
        site = load_site(p)
    paths = site.input_paths()
    assert paths["reference[0].tracks"] == absolute
    assert paths["cameras[0].tracks"] == p.parent.resolve() / "cam.csv"
    assert str(p.parent.resolve() / "cam.csv") in caplog.text and str(absolute) in caplog.text


def test_sync_refuses_a_camera_path_out_of_the_site_folder(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from roadsync.cli import app

    p = tmp_path / "site" / "site.yaml"
    p.parent.mkdir()
    p.write_text(SITE.format(ref="lidar.csv", tracks="../../etc/passwd", more=""))
    res = CliRunner().invoke(app, ["sync", str(p), "--out", str(tmp_path / "out")])
    text = flat(output(res))
    assert res.exit_code == 2 and "cameras[0].tracks" in text and "--allow-outside-paths" in text
    assert not (tmp_path / "out" / "cameras.json").exists()


# ------------------------------------------------------------------ localize

CAMERA = CalibratedCamera(
    id="cam-east", lat=30.2741, lon=120.1551, width=1920, height=1080, height_m=8.0,
    heading_deg=75.0, pitch_deg=12.0, roll_deg=0.0, focal_px=1400.0, cx=960.0, cy=540.0,
    fit={"status": "ok"},
)  # fmt: skip


def _boxes() -> pd.DataFrame:
    rows = [
        (0.0, "a", 900.0, 700.0, 1000.0, 780.0),  # on the road
        (0.0, "far", 1e5 - 100, 700.0, 1e5, 780.0),  # wholly outside, right
        (0.0, "below", 900.0, 3000.0, 1000.0, 3100.0),  # wholly outside, below
        (0.0, "flat", 900.0, 700.0, 900.0, 780.0),  # zero width
        (0.0, "sky", 900.0, 10.0, 1000.0, 60.0),  # above the horizon
    ]
    return pd.DataFrame(rows, columns=["timestamp", "track_id", "x1", "y1", "x2", "y2"])


def test_localize_flags_boxes_outside_the_image_instead_of_extrapolating() -> None:
    out = localize_tracks(CAMERA, _boxes())
    assert out["flag"].tolist() == [
        "",
        "outside_image",
        "outside_image",
        "empty_box",
        "above_horizon",
    ]
    assert np.isfinite(out.loc[0, ["lat", "lon"]].astype(float)).all()
    assert out.loc[1:, ["lat", "lon"]].isna().all().all()


def test_localize_cli_answers_every_row_with_a_flag(tmp_path: Path) -> None:
    cams = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAMERA})
    tracks = tmp_path / "new.csv"
    _boxes().to_csv(tracks, index=False)
    res = localize(cams, "cam-east", tracks, tmp_path / "pos.csv")
    assert res.exit_code == 0, output(res)
    pos = pd.read_csv(tmp_path / "pos.csv", dtype={"track_id": str}, keep_default_na=False)
    assert pos["track_id"].tolist() == ["a", "far", "below", "flat", "sky"]
    assert pos["flag"].tolist() == [
        "",
        "outside_image",
        "outside_image",
        "empty_box",
        "above_horizon",
    ]
    assert (pos.loc[1:, "lat"] == "").all()


def test_localize_a_failed_camera_says_it_failed_and_why(tmp_path: Path) -> None:
    cams = write_cameras_json(
        tmp_path / "cameras.json",
        "s",
        {"cam-east": CAMERA},
        failed={"cam-west": {"status": "failed", "reason": "no vehicle associated"}},
    )
    tracks = tmp_path / "new.csv"
    _boxes().to_csv(tracks, index=False)
    res = localize(cams, "cam-west", tracks, tmp_path / "pos.csv")
    text = flat(output(res))
    assert res.exit_code == 2
    assert "'cam-west'failedintherun" in text and "novehicleassociated" in text
    assert not (tmp_path / "pos.csv").exists()
    assert read_cameras_file(cams).failed["cam-west"]["reason"] == "no vehicle associated"


def test_localize_into_a_folder_names_the_folder_not_a_temporary_file(tmp_path: Path) -> None:
    cams = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAMERA})
    tracks = tmp_path / "new.csv"
    _boxes().to_csv(tracks, index=False)
    folder = tmp_path / "positions"
    folder.mkdir()
    res = localize(cams, "cam-east", tracks, folder)
    text = flat(output(res))
    assert res.exit_code == 2 and f"--out{flat(str(folder))}isafolder" in text
    assert ".tmp" not in text


def test_a_temporary_file_of_a_killed_writer_is_removed_by_the_next(tmp_path: Path) -> None:
    cams = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAMERA})
    tracks = tmp_path / "new.csv"
    _boxes().to_csv(tracks, index=False)
    dead = tmp_path / ".pos.csv.99999999.0badf00d.tmp"  # pid 99999999 does not run
    dead.write_bytes(b"x" * 1_500_000)
    alive = tmp_path / f".pos.csv.{os.getpid()}.0badf00d.tmp"  # a writer still running
    alive.write_bytes(b"x")
    assert localize(cams, "cam-east", tracks, tmp_path / "pos.csv").exit_code == 0
    assert not dead.exists() and alive.exists()


# ------------------------------------------------------------------ cameras.json


def test_cameras_json_with_numbers_beyond_floats_or_too_deep_is_refused(tmp_path: Path) -> None:
    p = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAMERA})
    p.write_text(p.read_text().replace('"height_m": 8.0', '"height_m": ' + "9" * 400))
    with pytest.raises(InputError, match="height_m"):
        read_cameras_file(p)
    p.write_text("[" * 100_000)
    with pytest.raises(InputError, match="nested too deeply"):
        read_cameras_file(p)
