"""Cases from an adversarial review: one bad camera never stops the others, a failed camera
is never published as usable, outputs are all or nothing, and odd paths, ids and files are
refused by name instead of with a traceback."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from cli_checks import flat, localize, output
from roadsync.cli import app
from roadsync.io.names import file_stem
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sync import SyncConfig, sync_site, write_outputs


def _output(res) -> str:  # type: ignore[no-untyped-def]
    return flat(output(res))


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_to(tmp_path_factory.mktemp("scene") / "s", seed=0, duration_s=40.0).parent


def _copy(scene: Path, dst: Path, edit=None) -> Path:  # type: ignore[no-untyped-def]
    dst.mkdir(parents=True)
    for f in scene.iterdir():
        if f.is_file():
            (dst / f.name).write_bytes(f.read_bytes())
    site = yaml.safe_load((dst / "site.yaml").read_text())
    if edit is not None:
        edit(site, dst)
    (dst / "site.yaml").write_text(yaml.safe_dump(site, sort_keys=False))
    return dst / "site.yaml"


def _two_cameras(site: dict, dst: Path) -> None:
    site["cameras"] = [c for c in site["cameras"] if c["id"] in ("cam-north", "cam-east")]


def test_a_camera_whose_search_breaks_fails_alone(scene: Path, tmp_path: Path) -> None:
    def edit(site: dict, dst: Path) -> None:
        _two_cameras(site, dst)
        site["cameras"][0].setdefault("initial", {})["pitch_deg"] = 89.9  # the search steps past 90

    res = sync_site(load_site(_copy(scene, tmp_path / "s", edit)), SyncConfig(), jobs=1)
    bad, good = res.outcomes["cam-north"], res.outcomes["cam-east"]
    assert bad.status == "failed" and "pitch_deg" in bad.fit["reason"]
    assert good.status in ("ok", "degraded")


def test_a_failed_fit_is_not_published_as_a_camera(scene: Path, tmp_path: Path) -> None:
    def edit(site: dict, dst: Path) -> None:
        _two_cameras(site, dst)
        path = dst / "cam-east.csv"
        df = pd.read_csv(path, dtype={"track_id": str, "class": str})
        df["timestamp"] = 0.0
        df["track_id"] = [str(k) for k in range(len(df))]
        df.to_csv(path, index=False)

    out = tmp_path / "out"
    res = CliRunner().invoke(
        app,
        [
            "sync",
            str(_copy(scene, tmp_path / "s", edit)),
            "--out",
            str(out),
            "--jobs",
            "1",
            "--no-report",
        ],
    )
    assert res.exit_code == 4, _output(res)  # some cameras failed, the others published
    data = json.loads((out / "cameras.json").read_text())
    assert "cam-east" not in data["cameras"] and data["failed"]["cam-east"]["status"] == "failed"
    assert "cam-north" in data["cameras"]
    loc = localize(
        out / "cameras.json", "cam-east", scene / "cam-east.csv", str(tmp_path / "p.csv")
    )
    assert loc.exit_code == 2 and not (tmp_path / "p.csv").exists()


def test_no_overlap_in_time_is_named(scene: Path, tmp_path: Path) -> None:
    def edit(site: dict, dst: Path) -> None:
        _two_cameras(site, dst)
        path = dst / "cam-east.csv"
        df = pd.read_csv(path, dtype={"track_id": str, "class": str})
        df["timestamp"] += 1e6
        df.to_csv(path, index=False)

    res = sync_site(load_site(_copy(scene, tmp_path / "s", edit)), SyncConfig(), jobs=1)
    reason = res.outcomes["cam-east"].fit["reason"]
    assert "no overlap in time" in reason and "cam-east.csv" in reason and "timestamp" in reason
    assert res.outcomes["cam-north"].status in ("ok", "degraded")


def test_outputs_are_all_or_nothing_and_stale_diagnostics_go(scene: Path, tmp_path: Path) -> None:
    site = load_site(_copy(scene, tmp_path / "s", _two_cameras))
    res = sync_site(site, SyncConfig(), jobs=1)
    out = tmp_path / "out"
    (out / "cameras.json").mkdir(parents=True)  # its place is taken
    with pytest.raises(Exception, match=r"cameras\.json"):
        write_outputs(res, out)
    assert not (out / "metrics.json").exists() and not (out / "diagnostics").exists()
    assert [p.name for p in out.iterdir()] == ["cameras.json"]  # no staging left behind
    (out / "cameras.json").rmdir()
    (out / "diagnostics").mkdir()
    (out / "diagnostics" / "cam-gone.json").write_text("{}")
    paths = write_outputs(res, out)
    assert not (out / "diagnostics" / "cam-gone.json").exists()
    assert (out / "diagnostics" / "cam-east.json").is_file()
    mode = stat.S_IMODE(paths["cameras"].stat().st_mode)
    assert mode & 0o044 == 0o044  # readable by others, not only the owner


def test_sync_into_a_file_exits_2(scene: Path, tmp_path: Path) -> None:
    target = tmp_path / "afile"
    target.write_text("x")
    res = CliRunner().invoke(
        app, ["sync", str(scene / "site.yaml"), "--out", str(target), "--jobs", "1", "--no-report"]
    )
    assert res.exit_code == 2 and "afile" in _output(res)
    assert target.read_text() == "x"


def test_localize_into_a_folder_exits_2(scene: Path, tmp_path: Path) -> None:
    site = load_site(_copy(scene, tmp_path / "s", _two_cameras))
    out = tmp_path / "out"
    write_outputs(sync_site(site, SyncConfig(), jobs=1), out)
    res = localize(out / "cameras.json", "cam-east", scene / "cam-east.csv", str(tmp_path))
    assert res.exit_code == 2, _output(res)


@pytest.mark.parametrize("cid", ["../../evil", "/tmp/abs", "a/b", "", "x" * 300, "cam:1 é"])
def test_camera_ids_make_safe_distinct_file_names(cid: str) -> None:
    stem = file_stem(cid)
    assert stem and "/" not in stem and not stem.startswith(".") and len(stem) <= 90
    assert file_stem(cid) != file_stem(cid + "x")
    assert file_stem("cam-east") == "cam-east"


def test_site_file_not_utf8_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "site.yaml"
    bad.write_bytes(b"name: \xff\xfe\n")
    res = CliRunner().invoke(app, ["sync", str(bad), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "UTF-8" in _output(res) and "site.yaml" in _output(res)


@pytest.mark.parametrize(
    ("key", "value"), [("lat", "abc"), ("lat", 123.0), ("focal_px", -5.0), ("width", 0)]
)
def test_hand_edited_cameras_json_is_refused_by_key(
    scene: Path, tmp_path: Path, key: str, value: object
) -> None:
    site = load_site(_copy(scene, tmp_path / "s", _two_cameras))
    out = tmp_path / "out"
    write_outputs(sync_site(site, SyncConfig(), jobs=1), out)
    data = json.loads((out / "cameras.json").read_text())
    data["cameras"]["cam-east"][key] = value
    (out / "cameras.json").write_text(json.dumps(data))
    res = localize(
        out / "cameras.json", "cam-east", scene / "cam-east.csv", str(tmp_path / "p.csv")
    )
    assert res.exit_code == 2, _output(res)
    assert f"'{key}'" in _output(res) and "cam-east" in _output(res)
    assert not (tmp_path / "p.csv").exists()


@pytest.mark.parametrize("kind", ["datetime", "bool"])
def test_columns_that_are_not_numbers_are_refused(tmp_path: Path, kind: str) -> None:
    from roadsync.errors import InputError
    from roadsync.io.tracks import read_camera_tracks

    df = pd.DataFrame(
        {
            "timestamp": [0.0, 0.1],
            "track_id": ["1", "1"],
            "x1": [10.0, 11.0],
            "y1": [20.0, 21.0],
            "x2": [50.0, 51.0],
            "y2": [60.0, 61.0],
        }
    )
    column = "timestamp" if kind == "datetime" else "x1"
    df[column] = pd.to_datetime([0, 100_000_000]) if kind == "datetime" else [True, False]
    path = tmp_path / "cam.parquet"
    df.to_parquet(path)
    with pytest.raises(InputError) as err:
        read_camera_tracks(path)
    assert err.value.column == column and "cam.parquet" in str(err.value)


def test_a_box_wholly_outside_the_image_is_dropped_and_counted(scene: Path, tmp_path: Path) -> None:
    """The contract's degenerate rows: one box of thousands wholly outside the image is
    dropped and counted (above 1 % of the rows the file is refused by row, see
    tests/io/test_degenerate_rows.py)."""

    def edit(site: dict, dst: Path) -> None:
        _two_cameras(site, dst)
        path = dst / "cam-east.csv"
        df = pd.read_csv(path, dtype={"track_id": str, "class": str})
        df.loc[5, ["x1", "x2"]] += 5000.0
        df.to_csv(path, index=False)

    res = sync_site(load_site(_copy(scene, tmp_path / "s", edit)), SyncConfig(), jobs=1)
    east = res.outcomes["cam-east"]
    assert east.fit["input_rows"]["dropped"] == {"outside_image": 1}
    assert res.outcomes["cam-north"].fit["input_rows"]["dropped"] == {}
