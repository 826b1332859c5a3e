"""Localising with a camera's calibrations in time (roadsync.localize.timeline)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.errors import InputError
from roadsync.io.cameras_json import (
    CalibratedCamera,
    calibrations_of,
    read_cameras_file,
    write_cameras_json,
)
from roadsync.localize import localize_tracks
from roadsync.localize.timeline import calibration_index, localize_timeline

OLD = CalibratedCamera(
    id="cam-east",
    lat=30.2741,
    lon=120.1551,
    width=1920,
    height=1080,
    height_m=8.0,
    heading_deg=75.0,
    pitch_deg=12.0,
    roll_deg=0.0,
    focal_px=1400.0,
    cx=960.0,
    cy=540.0,
    time_offset_s=0.5,
    fit={"status": "ok"},
    valid_to=100.0,
)
NEW = replace(
    OLD, heading_deg=76.0, focal_px=1470.0, time_offset_s=0.2, valid_from=100.0, valid_to=None
)


def _tracks(t0: float = 95.0, t1: float = 105.0) -> pd.DataFrame:
    t = np.round(np.arange(t0, t1, 0.1), 3)
    x = 800.0 + 10.0 * (t - t0)
    return pd.DataFrame(
        {
            "timestamp": np.concatenate([t, t]),
            "track_id": ["1"] * len(t) + ["2"] * len(t),
            "x1": np.concatenate([x, x + 300]),
            "y1": 700.0,
            "x2": np.concatenate([x + 120, x + 420]),
            "y2": 800.0,
            "class": "car",
        }
    )


def test_the_boundary_rule_with_two_clocks() -> None:
    # camera time 100.1: old site time 99.6 (valid), new 99.9 (not yet) -> old
    # camera time 100.3: old 99.8 and new 100.1 both valid -> the later, new
    got = calibration_index([OLD, NEW], np.array([50.0, 100.1, 100.19, 100.2, 100.3, 500.0]))
    assert got.tolist() == [0, 0, 0, 1, 1, 1]
    gap = [replace(OLD, time_offset_s=0.2), replace(NEW, time_offset_s=0.5)]
    assert calibration_index(gap, np.array([100.1, 100.3, 100.6])).tolist() == [0, -1, 1]


def test_each_side_is_localised_with_its_own_calibration() -> None:
    tracks = _tracks()
    out = localize_timeline([OLD, NEW], tracks)
    assert len(out) == len(tracks)
    assert out["track_id"].tolist() == tracks["track_id"].tolist()  # the input's order
    before = tracks["timestamp"].to_numpy() < 100.2
    alone_old = localize_tracks(OLD, tracks[before])
    alone_new = localize_tracks(NEW, tracks[~before])
    for side, alone in ((before, alone_old), (~before, alone_new)):
        got = out[side].reset_index(drop=True)
        np.testing.assert_allclose(got["lat"], alone["lat"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["timestamp"], alone["timestamp"])
    # the site clock of each side is its own calibration's
    assert out["timestamp"][before].max() == pytest.approx(100.1 - 0.5)
    assert out["timestamp"][~before].min() == pytest.approx(100.2 - 0.2)
    # the change is visible: the same box, another place
    jump = np.hypot(*(out[["lat", "lon"]].iloc[[50, 52]].diff().iloc[1]))
    assert jump > 1e-6


def test_rows_no_calibration_covers_are_flagged() -> None:
    first = replace(NEW, valid_from=100.0)
    out = localize_timeline([first], _tracks(95.0, 101.0))
    early = out["timestamp"] < 100.0
    assert early.any() and out.loc[early, "lat"].isna().all()
    assert (out.loc[early, "flag"] == "no_calibration").all()
    assert out.loc[~early, "lat"].notna().all()


def _write(path: Path, history: dict) -> None:  # type: ignore[type-arg]
    write_cameras_json(path, "site", {"cam-east": NEW}, history=history)


def test_cameras_json_round_trip_and_timeline(tmp_path: Path) -> None:
    kept = {**OLD.to_dict(), "valid_from": None, "valid_to": None, "from_run": "r1",
            "kept_because": "the camera failed in run r2"}  # fmt: skip
    f = tmp_path / "cameras.json"
    _write(f, {"cam-east": [{**OLD.to_dict(), "replaced_because": "alert"}, kept]})
    data = json.loads(f.read_text())
    assert data["cameras"]["cam-east"]["valid_from"] == 100.0
    assert data["history"]["cam-east"][0]["valid_to"] == 100.0
    cams = read_cameras_file(f)
    timeline = calibrations_of(cams, "cam-east", str(f))
    assert [c.valid_to for c in timeline] == [100.0, None]  # sync's record is not in it
    assert timeline[0].heading_deg == OLD.heading_deg and timeline[1] == cams.cameras["cam-east"]


def test_a_bad_history_entry_is_named(tmp_path: Path) -> None:
    f = tmp_path / "cameras.json"
    _write(f, {"cam-east": [{**OLD.to_dict(), "valid_to": "soon"}]})
    with pytest.raises(InputError, match="history of 'cam-east', entry 1, valid_to"):
        calibrations_of(read_cameras_file(f), "cam-east", str(f))


def test_cli_localize_spans_the_change(tmp_path: Path) -> None:
    f = tmp_path / "cameras.json"
    _write(f, {"cam-east": [OLD.to_dict()]})
    tracks = _tracks()
    tracks.to_csv(tmp_path / "new.csv", index=False)
    out = tmp_path / "positions.csv"
    res = CliRunner().invoke(
        app,
        ["localize", "--cameras", str(f), "--camera", "cam-east", "--tracks",
         str(tmp_path / "new.csv"), "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    got = pd.read_csv(out)
    want = localize_timeline([OLD, NEW], tracks)
    np.testing.assert_allclose(got["lat"], want["lat"], atol=1e-9)
    np.testing.assert_allclose(got["timestamp"], want["timestamp"], atol=1e-6)
