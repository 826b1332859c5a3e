"""The sensor fit on a generated ``radar`` scene (60 s): against the truth with error
bands, from wrong start headings (the search), a blind radar failed with its reason,
started at the truth never ending worse, and sensors.json through ``sync``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from roadsync.io.site import Site, load_site
from roadsync.sensors import SensorOutcome, sync_sensor
from roadsync.sensors.command import truth_errors
from roadsync.sim import simulate_to
from roadsync.sync.pipeline import load_reference

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    site_file = simulate_to(tmp_path_factory.mktemp("radar") / "site", "radar", 0, 60.0)
    site = load_site(site_file)
    truth = json.loads((site.root / "truth" / "truth.json").read_text())["sensors"]
    return {"site": site, "ref": load_reference(site), "truth": truth}


def _run(scene: dict[str, Any], sid: str, **changes: Any) -> tuple[SensorOutcome, dict]:
    site: Site = scene["site"]
    entry = next(e for e in site.sensors if e.id == sid)
    out = sync_sensor(site, entry.model_copy(update=changes), scene["ref"])
    return out, truth_errors({sid: out}, scene["truth"])[sid]


@pytest.mark.parametrize(("sid", "wrong_deg"), [("radar-1", 180.0), ("lidar-2", 90.0)])
def test_pose_within_bands_from_a_wrong_heading(
    scene: dict[str, Any], sid: str, wrong_deg: float
) -> None:
    start = (scene["truth"][sid]["heading_deg"] + wrong_deg) % 360.0
    out, err = _run(scene, sid, heading_deg=start)
    assert out.status == "ok", out.fit["reasons"]
    assert err["position_m"] < 0.3 and err["heading_deg"] < 0.3, err
    assert err["time_offset_s"] < 0.02, err
    assert out.fit["start_source"] == "search"
    assert out.entry is not None and set(out.entry) >= {
        "lat", "lon", "heading_deg", "time_offset_s", "R_enu_to_sensor", "t_enu_to_sensor"
    }  # fmt: skip


def test_blind_radar_failed_with_reason(scene: dict[str, Any]) -> None:
    out, _ = _run(scene, "radar-blind")
    assert out.status == "failed" and out.entry is None
    assert "sees nothing the reference sees" in out.fit["reason"]


def test_started_at_the_truth_never_ends_worse(scene: dict[str, Any]) -> None:
    t = scene["truth"]["radar-2"]
    out, err = _run(scene, "radar-2", lat=t["lat"], lon=t["lon"], heading_deg=t["heading_deg"])
    assert out.status == "ok"
    assert err["position_m"] < 0.3 and err["heading_deg"] < 0.3


def test_bias_model_beats_the_centre(scene: dict[str, Any]) -> None:
    """The scene's radars report the face nearest to them: taken for the footprint
    centre, the pose is pulled towards the traffic; modelled, it is not."""
    from roadsync.sensors import SensorConfig

    site: Site = scene["site"]
    entry = next(e for e in site.sensors if e.id == "radar-1")
    errs = {}
    for mode in ("surface", "centre"):
        out = sync_sensor(site, entry, scene["ref"], SensorConfig(reports=mode))
        assert out.fit["reports"] == mode
        errs[mode] = truth_errors({"radar-1": out}, scene["truth"])["radar-1"]["position_m"]
    assert errs["surface"] < 0.3 and errs["centre"] > 2 * errs["surface"], errs


def test_no_overlap_in_time_is_failed(scene: dict[str, Any], tmp_path: Path) -> None:
    site: Site = scene["site"]
    src = site.path(site.sensors[0].tracks)
    lines = src.read_text().splitlines()
    head, rows = lines[0], lines[1:200]
    shifted = [f"{float(r.split(',', 1)[0]) + 5000:.3f},{r.split(',', 1)[1]}" for r in rows]
    (tmp_path / "late.csv").write_text("\n".join([head, *shifted]) + "\n")
    late = site.model_copy(update={"root": tmp_path})
    entry = site.sensors[0].model_copy(update={"tracks": "late.csv"})
    out = sync_sensor(late, entry, scene["ref"])
    assert out.status == "failed" and "no overlap in time" in out.fit["reason"]
    assert math.isfinite(out.fit["seconds"])


def test_sync_of_a_site_with_sensors_only(scene: dict[str, Any], tmp_path: Path) -> None:
    """sensors.json in the run with cameras.json; a failed sensor: exit code 4, the other
    published; the blind one alone: exit code 3."""
    import yaml
    from typer.testing import CliRunner

    from roadsync.cli import app

    site: Site = scene["site"]
    doc = yaml.safe_load((site.root / "site.yaml").read_text())
    keep = {"radar-1", "radar-blind"}
    doc.pop("cameras")
    doc["sensors"] = [s for s in doc["sensors"] if s["id"] in keep]
    only = site.root / "sensors-only.yaml"
    only.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["sync", str(only), "--out", str(out), "--no-report"])
    assert res.exit_code == 4, res.output
    data = json.loads((out / "sensors.json").read_text())
    assert list(data["sensors"]) == ["radar-1"] and list(data["failed"]) == ["radar-blind"]
    assert (out / "sensors.json").resolve().parent == (out / "current").resolve()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["sensors"]["radar-blind"]["status"] == "failed"
    from roadsync.report.sensors import sensors_section

    html = sensors_section(out)
    assert "radar-1" in html and "radar-blind" in html and "sees nothing" in html
    from roadsync.report.data import load_site_view

    html = sensors_section(out, load_site_view(out, only))  # with the bird's-eye figure
    png = out / "report" / "sensor-radar-1.png"
    assert 'src="report/sensor-radar-1.png"' in html and png.stat().st_size > 5000
    assert not (out / "report" / "sensor-radar-blind.png").exists()  # failed: no pose
    doc["sensors"] = [s for s in doc["sensors"] if s["id"] == "radar-blind"]
    only.write_text(yaml.safe_dump(doc))
    res = CliRunner().invoke(app, ["sync", str(only), "--out", str(out), "--no-report"])
    assert res.exit_code == 3, res.output
    assert "radar-1" in json.loads((out / "sensors.json").read_text())["sensors"]  # kept
