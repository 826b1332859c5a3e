"""One bad camera does not stop the others; it is reported with a status and a reason."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.io.cameras_json import read_cameras_json


def _site_with_bad_cameras(demo_run: dict[str, Any], tmp: Path) -> Path:
    src = Path(demo_run["site_file"])
    site = yaml.safe_load(src.read_text())
    east = next(c for c in site["cameras"] if c["id"] == "cam-east")
    for c in site["cameras"]:
        c["tracks"] = str(src.parent / c["tracks"])
    # a camera 5 km away: it sees nothing the LiDAR sees
    far = dict(east, id="cam-far", lat=east["lat"] + 0.045)
    # a camera whose track file is broken
    bad = tmp / "bad.csv"
    bad.write_text("timestamp,track_id,x1,y1,x2,y2\n0.0,1,10,10,5,20\n")
    broken = dict(east, id="cam-broken", tracks=str(bad))
    site["cameras"] = [east, far, broken]
    site["reference"][0]["tracks"] = str(src.parent / site["reference"][0]["tracks"])
    out = tmp / "site.yaml"
    out.write_text(yaml.safe_dump(site))
    return out


def test_bad_cameras_are_reported_and_the_others_go_on(
    demo_run: dict[str, Any], tmp_path: Path
) -> None:
    site = _site_with_bad_cameras(demo_run, tmp_path)
    out = tmp_path / "out"
    res = CliRunner().invoke(
        app, ["sync", str(site), "--out", str(out), "--jobs", "2", "--no-report"]
    )
    assert res.exit_code == 4, res.output  # some cameras failed, the others published
    data = json.loads((out / "cameras.json").read_text())
    assert set(data["cameras"]) == {"cam-east"}
    assert data["cameras"]["cam-east"]["fit"]["status"] == "ok"
    assert set(data["failed"]) == {"cam-far", "cam-broken"}
    assert data["failed"]["cam-far"]["status"] == "failed"
    assert "associated" in data["failed"]["cam-far"]["reason"]
    reason = data["failed"]["cam-broken"]["reason"]
    assert "bad.csv" in reason and "row 1" in reason and "'x1'" in reason
    assert set(read_cameras_json(out / "cameras.json")) == {"cam-east"}
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["summary"] == {"ok": 1, "degraded": 0, "failed": 2}
    assert "cam-far" in res.output and "failed" in res.output
