"""Degenerate camera rows (the contract's camera-tracks section): a box of zero or
negative size, or wholly outside the image, is dropped and counted per reason up to 1 %
of the file's rows; above that the file is refused by row; ``strict`` refuses any."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from roadsync.errors import InputError
from roadsync.io.site import load_site
from roadsync.io.tracks import read_camera_track_file
from roadsync.sim import simulate_to
from roadsync.sync import SyncConfig, sync_site, write_outputs

N = 1000


def _camera_file(tmp_path: Path, empty: list[int], outside: list[int], name: str) -> Path:
    k = np.arange(N)
    df = pd.DataFrame(
        {
            "timestamp": 0.1 * (k // 5),
            "track_id": (k % 5).astype(str),
            "x1": 100.0 + k % 7,
            "y1": 200.0,
            "x2": 150.0 + k % 7,
            "y2": 260.0,
        }
    )
    df.loc[empty, "x2"] = df.loc[empty, "x1"] - 3.0  # negative width
    df.loc[outside, ["x1", "x2"]] += 2500.0  # right of a 1920-wide image
    path = tmp_path / name
    if path.suffix == ".txt":  # MOTChallenge: frame,id,left,top,width,height,conf
        mot = pd.DataFrame(
            {
                "frame": 1 + (k // 5),
                "id": k % 5,
                "left": df["x1"],
                "top": df["y1"],
                "w": df["x2"] - df["x1"],
                "h": df["y2"] - df["y1"],
                "conf": 0.9,
            }
        )
        mot.to_csv(path, header=False, index=False)
    else:
        df.to_csv(path, index=False)
    return path


@pytest.mark.parametrize("name", ["cam.csv", "cam.txt"])
def test_up_to_one_percent_dropped_and_counted(tmp_path: Path, name: str) -> None:
    path = _camera_file(tmp_path, [10, 20, 30], [40, 50, 60, 70], name)  # 0.7 %
    read = read_camera_track_file(path, fps=10.0, image_size=(1920, 1080))
    assert read.rows_read == N and len(read.tracks) == N - 7
    assert read.dropped == {"empty_box": 3, "outside_image": 4}
    assert not set(read.tracks["row"]) & {11, 21, 31, 41, 51, 61, 71}  # 1-based rows


@pytest.mark.parametrize("name", ["cam.csv", "cam.txt"])
def test_above_one_percent_refused_by_row(tmp_path: Path, name: str) -> None:
    path = _camera_file(tmp_path, list(range(100, 120)), [], name)  # 2 %
    with pytest.raises(InputError) as err:
        read_camera_track_file(path, fps=10.0, image_size=(1920, 1080))
    assert err.value.row == 101 and err.value.file == str(path)
    assert err.value.column == ("bb_width" if name.endswith(".txt") else "x1")
    assert "20 of the file's 1000 rows (2.0 %)" in str(err.value)


def test_strict_refuses_any(tmp_path: Path) -> None:
    path = _camera_file(tmp_path, [], [500], "cam.csv")
    with pytest.raises(InputError, match="--strict") as err:
        read_camera_track_file(path, image_size=(1920, 1080), strict=True)
    assert err.value.row == 501 and "wholly outside" in str(err.value)


# ------------------------------------------------------------------ a whole site


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    site = simulate_to(tmp_path_factory.mktemp("scene") / "s", seed=0, duration_s=15.0)
    data = yaml.safe_load(site.read_text())
    data["cameras"] = [c for c in data["cameras"] if c["id"] == "cam-south"]
    site.write_text(yaml.safe_dump(data, sort_keys=False))
    return site.parent


def _site_with_degenerate(scene: Path, dst: Path, share: float) -> tuple[Path, int, int]:
    """The scene with ``share`` of cam-south's rows degenerate (half of them empty boxes,
    half wholly outside the image); returns (site file, first bad row, count)."""
    dst.mkdir()
    for f in scene.iterdir():
        if f.is_file():
            (dst / f.name).write_bytes(f.read_bytes())
    df = pd.read_csv(dst / "cam-south.csv", dtype={"track_id": str, "class": str})
    rows = np.random.default_rng(0).choice(len(df), round(share * len(df)), replace=False)
    half = len(rows) // 2
    df.loc[rows[:half], "y2"] = df.loc[rows[:half], "y1"]  # zero height
    df.loc[rows[half:], ["y1", "y2"]] += 3000.0  # below a 1080-high image
    df.to_csv(dst / "cam-south.csv", index=False)
    return dst / "site.yaml", int(rows.min()) + 1, len(rows)


def test_a_site_with_half_a_percent_degenerate_rows_synchronises(
    scene: Path, tmp_path: Path
) -> None:
    site, _, n = _site_with_degenerate(scene, tmp_path / "s", 0.005)
    res = sync_site(load_site(site), SyncConfig(), jobs=1)
    south = res.outcomes["cam-south"]
    assert south.status in ("ok", "degraded"), south.fit.get("reason")
    dropped = south.fit["input_rows"]["dropped"]
    assert sum(dropped.values()) == n and set(dropped) == {"empty_box", "outside_image"}
    write_outputs(res, tmp_path / "out")
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["cameras"]["cam-south"]["input_rows"]["dropped"] == dropped
    # --strict refuses the same file by row
    strict = sync_site(load_site(site), SyncConfig(), jobs=1, strict=True)
    assert strict.outcomes["cam-south"].status == "failed"
    assert "--strict" in strict.outcomes["cam-south"].fit["reason"]


def test_a_site_with_two_percent_degenerate_rows_is_refused_naming_a_row(
    scene: Path, tmp_path: Path
) -> None:
    site, first, _ = _site_with_degenerate(scene, tmp_path / "s", 0.02)
    res = sync_site(load_site(site), SyncConfig(), jobs=1)
    south = res.outcomes["cam-south"]
    assert south.status == "failed"
    assert f"row {first}" in south.fit["reason"] and "cam-south.csv" in south.fit["reason"]
    assert "more than the 1 %" in south.fit["reason"]
