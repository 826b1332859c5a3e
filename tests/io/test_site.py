"""The site file: validation with file, YAML line and key path; paths resolved."""

from __future__ import annotations

from pathlib import Path

import pytest
from io_checks import assert_names_place as _check

from roadsync.errors import InputError
from roadsync.io.site import load_site

GOOD = """\
name: intersection-1
reference:
  - id: lidar-1
    tracks: lidar-1.csv
cameras:
  - id: cam-east
    lat: 30.274100
    lon: 120.155100
    width: 1920
    height: 1080
    tracks: cams/cam-east.csv
    initial:
      height_m: 8.0
      pitch_deg: 10.0
      heading_deg: -90.0
  - id: cam-west
    lat: 30.2742
    lon: 120.1550
    width: 1280
    height: 720
    tracks: cam-west.txt
    fps: 10
    start_time: 5.0
"""


def _site(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "site.yaml"
    p.write_text(text, encoding="utf-8")
    return p


def test_valid_site(tmp_path: Path) -> None:
    site = load_site(_site(tmp_path, GOOD))
    assert site.name == "intersection-1"
    assert [r.id for r in site.reference] == ["lidar-1"]
    east, west = site.cameras
    assert (east.id, east.lat, east.lon, east.width, east.height) == (
        "cam-east",
        30.2741,
        120.1551,
        1920,
        1080,
    )
    assert east.initial.height_m == 8.0 and east.initial.pitch_deg == 10.0
    assert east.initial.heading_deg == pytest.approx(270.0)  # wrapped into [0, 360)
    assert east.initial.vfov_deg is None and east.fps is None
    assert (west.fps, west.start_time) == (10.0, 5.0)


def test_relative_paths_resolved_against_site_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sub = tmp_path / "site-folder"
    sub.mkdir()
    p = _site(sub, GOOD)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    site = load_site(Path("..") / "site-folder" / "site.yaml")
    assert site.root == sub.resolve()
    assert site.path(site.reference[0].tracks) == sub.resolve() / "lidar-1.csv"
    assert site.path(site.cameras[0].tracks or "") == sub.resolve() / "cams" / "cam-east.csv"
    absolute = str(tmp_path / "abs.csv")
    assert site.path(absolute) == Path(absolute)
    assert p.is_file()


def test_missing_and_empty_file(tmp_path: Path) -> None:
    p = tmp_path / "none.yaml"
    with pytest.raises(InputError, match="does not exist") as exc:
        load_site(p)
    _check(exc, p, None, None)
    p = _site(tmp_path, "  \n")
    with pytest.raises(InputError, match="empty") as exc:
        load_site(p)
    _check(exc, p, None, None)


def test_not_a_mapping(tmp_path: Path) -> None:
    p = _site(tmp_path, "- a\n- b\n")
    with pytest.raises(InputError, match="mapping") as exc:
        load_site(p)
    _check(exc, p, None, None)


def test_missing_reference(tmp_path: Path) -> None:
    text = GOOD.replace("reference:\n  - id: lidar-1\n    tracks: lidar-1.csv\n", "")
    p = _site(tmp_path, text)
    with pytest.raises(InputError, match=r"(?i)field required") as exc:
        load_site(p)
    _check(exc, p, None, "reference")


def test_empty_reference_list(tmp_path: Path) -> None:
    text = GOOD.replace("reference:\n  - id: lidar-1\n    tracks: lidar-1.csv\n", "reference: []\n")
    p = _site(tmp_path, text)
    with pytest.raises(InputError) as exc:
        load_site(p)
    _check(exc, p, 2, "reference")


def test_camera_without_tracks_or_video(tmp_path: Path) -> None:
    p = _site(tmp_path, GOOD.replace("    tracks: cams/cam-east.csv\n", ""))
    with pytest.raises(InputError, match="'tracks' or 'video'") as exc:
        load_site(p)
    _check(exc, p, 6, "cameras[0]")


def test_camera_with_video_only_is_fine(tmp_path: Path) -> None:
    p = _site(
        tmp_path, GOOD.replace("    tracks: cams/cam-east.csv\n", "    video: cam-east.mp4\n")
    )
    assert load_site(p).cameras[0].video == "cam-east.mp4"


def test_mot_tracks_without_fps(tmp_path: Path) -> None:
    p = _site(tmp_path, GOOD.replace("    fps: 10\n", ""))
    with pytest.raises(InputError, match="fps") as exc:
        load_site(p)
    _check(exc, p, 16, "cameras[1]")


@pytest.mark.parametrize(
    ("old", "new", "row", "column"),
    [
        ("    lat: 30.274100\n", "    lat: 95.0\n", 7, "cameras[0].lat"),
        ("    lat: 30.2742\n", "    lat: -90.5\n", 17, "cameras[1].lat"),
        ("    lon: 120.155100\n", "    lon: 181.0\n", 8, "cameras[0].lon"),
        ("    width: 1920\n", "    width: 0\n", 9, "cameras[0].width"),
        ("    height: 720\n", "    height: tall\n", 20, "cameras[1].height"),
        ("      height_m: 8.0\n", "      height_m: -1\n", 13, "cameras[0].initial.height_m"),
        ("    fps: 10\n", "    fps: 0\n", 22, "cameras[1].fps"),
    ],
)
def test_bad_value_names_line_and_key(
    tmp_path: Path, old: str, new: str, row: int, column: str
) -> None:
    assert old in GOOD
    p = _site(tmp_path, GOOD.replace(old, new))
    with pytest.raises(InputError) as exc:
        load_site(p)
    _check(exc, p, row, column)


def test_duplicate_camera_ids(tmp_path: Path) -> None:
    p = _site(tmp_path, GOOD.replace("id: cam-west", "id: cam-east"))
    with pytest.raises(InputError, match="appears twice") as exc:
        load_site(p)
    assert exc.value.file == str(p)
    assert "cam-east" in str(exc.value) and str(p) in str(exc.value)
    line = GOOD.splitlines().index("  - id: cam-west") + 1
    assert exc.value.row == line and exc.value.column == "cameras[1].id"
    assert "{" not in str(exc.value)  # not the whole site dumped into the message


def test_duplicate_reference_ids(tmp_path: Path) -> None:
    text = GOOD.replace("reference:\n", "reference:\n  - id: lidar-1\n    tracks: lidar-1.csv\n", 1)
    p = _site(tmp_path, text)
    with pytest.raises(InputError, match="appears twice in 'reference'") as exc:
        load_site(p)
    assert exc.value.column == "reference[1].id"


def test_unknown_key(tmp_path: Path) -> None:
    p = _site(tmp_path, GOOD.replace("    width: 1920\n", "    width: 1920\n    zoom: 2\n"))
    with pytest.raises(InputError, match=r"(?i)extra") as exc:
        load_site(p)
    _check(exc, p, 10, "cameras[0].zoom")
    p = _site(tmp_path, GOOD + "operator: someone\n")
    with pytest.raises(InputError) as exc:
        load_site(p)
    _check(exc, p, 24, "operator")


def test_invalid_yaml_syntax(tmp_path: Path) -> None:
    p = _site(tmp_path, GOOD.replace("    lon: 120.155100\n", "    lon: [120.1551\n"))
    with pytest.raises(InputError, match="not valid YAML") as exc:
        load_site(p)
    assert exc.value.file == str(p)
    assert exc.value.row is not None and 8 <= exc.value.row <= 10
    assert f"row {exc.value.row}" in str(exc.value)
