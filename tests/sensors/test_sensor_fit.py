"""The sensor fit on a generated ``radar`` scene (30 s): against the truth with error
bands, from wrong start headings (the search), a blind radar failed with its reason,
started at the truth never ending worse, and sensors.json through ``sync``.

The scene and the ``sync`` run (radar-1 as the site file gives it, the blind radar) are
module fixtures shared by the tests that read them."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from roadsync.io.site import Site, load_site
from roadsync.sensors import SensorConfig, SensorOutcome, sync_sensor
from roadsync.sensors.command import truth_errors
from roadsync.sim import simulate_to
from roadsync.sync.pipeline import load_reference

pytestmark = pytest.mark.slow
SURFACE = SensorConfig(reports="surface")


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    site_file = simulate_to(tmp_path_factory.mktemp("radar") / "site", "radar", 0, 30.0)
    site = load_site(site_file)
    truth = json.loads((site.root / "truth" / "truth.json").read_text())["sensors"]
    return {"site": site, "ref": load_reference(site), "truth": truth}


def _sensors_only(scene: dict[str, Any], keep: set[str], name: str) -> Path:
    site: Site = scene["site"]
    doc = yaml.safe_load((site.root / "site.yaml").read_text())
    doc.pop("cameras")
    doc["sensors"] = [s for s in doc["sensors"] if s["id"] in keep]
    for s in doc["sensors"]:  # the blind radar fails with either model: fit one
        if s["id"] == "radar-blind":
            s["reports"] = "surface"
    path = site.root / name
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def synced(scene: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """``roadsync sync`` of radar-1 (the site file's start, reports: auto) and the blind
    radar, cameras left out."""
    from typer.testing import CliRunner

    from roadsync.cli import app

    only = _sensors_only(scene, {"radar-1", "radar-blind"}, "sensors-only.yaml")
    out = tmp_path_factory.mktemp("synced") / "out"
    res = CliRunner().invoke(app, ["sync", str(only), "--out", str(out), "--no-report"])
    return {"res": res, "out": out, "site_file": only,
            "doc": json.loads((out / "sensors.json").read_text())}  # fmt: skip


def _run(scene: dict[str, Any], sid: str, cfg: SensorConfig | None = None,
         **changes: Any) -> tuple[SensorOutcome, dict]:  # fmt: skip
    site: Site = scene["site"]
    entry = next(e for e in site.sensors if e.id == sid)
    out = sync_sensor(site, entry.model_copy(update=changes), scene["ref"], cfg)
    return out, truth_errors({sid: out}, scene["truth"])[sid]


@pytest.mark.parametrize(
    ("sid", "wrong_deg", "reports"), [("radar-1", 180.0, None), ("lidar-2", 90.0, "surface")]
)
def test_pose_within_bands_from_a_wrong_heading(
    scene: dict[str, Any], sid: str, wrong_deg: float, reports: str | None
) -> None:
    start = (scene["truth"][sid]["heading_deg"] + wrong_deg) % 360.0
    out, err = _run(scene, sid, SensorConfig(reports=reports), heading_deg=start)
    assert out.status == "ok", out.fit["reasons"]
    assert err["position_m"] < 0.3 and err["heading_deg"] < 0.3, err
    assert err["time_offset_s"] < 0.02, err
    assert out.fit["start_source"] == "search"
    assert out.entry is not None and set(out.entry) >= {
        "lat", "lon", "heading_deg", "time_offset_s", "R_enu_to_sensor", "t_enu_to_sensor"
    }  # fmt: skip


def test_blind_radar_failed_with_reason(synced: dict[str, Any]) -> None:
    failed = synced["doc"]["failed"]["radar-blind"]
    assert failed["status"] == "failed" and "radar-blind" not in synced["doc"]["sensors"]
    assert "sees nothing the reference sees" in failed["reason"]


def test_started_at_the_truth_never_ends_worse(scene: dict[str, Any]) -> None:
    t = scene["truth"]["radar-2"]
    out, err = _run(scene, "radar-2", SURFACE, lat=t["lat"], lon=t["lon"],
                    heading_deg=t["heading_deg"])  # fmt: skip
    assert out.status == "ok"
    assert err["position_m"] < 0.3 and err["heading_deg"] < 0.3


def test_bias_model_beats_the_centre(scene: dict[str, Any], synced: dict[str, Any]) -> None:
    """The scene's radars report the face nearest to them: taken for the footprint
    centre, the pose is pulled towards the traffic; modelled (the ``sync`` run's
    choice), it is not."""
    entry = synced["doc"]["sensors"]["radar-1"]
    assert entry["fit"]["reports"] == "surface"
    modelled = SensorOutcome("radar-1", "radar", entry, entry["fit"])
    surface = truth_errors({"radar-1": modelled}, scene["truth"])["radar-1"]["position_m"]
    out, err = _run(scene, "radar-1", SensorConfig(reports="centre"))
    assert out.fit["reports"] == "centre"
    assert surface < 0.3 and err["position_m"] > 2 * surface, (surface, err)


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


def test_sync_of_a_site_with_sensors_only(scene: dict[str, Any], synced: dict[str, Any]) -> None:
    """sensors.json in the run with cameras.json; a failed sensor: exit code 4, the other
    published; only failed ones: exit code 3."""
    from typer.testing import CliRunner

    from roadsync.cli import app

    res, out, data = synced["res"], synced["out"], synced["doc"]
    assert res.exit_code == 4, res.output
    assert list(data["sensors"]) == ["radar-1"] and list(data["failed"]) == ["radar-blind"]
    assert (out / "sensors.json").resolve().parent == (out / "current").resolve()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["sensors"]["radar-blind"]["status"] == "failed"
    from roadsync.report.sensors import sensors_section

    html = sensors_section(out)
    assert "radar-1" in html and "radar-blind" in html and "sees nothing" in html
    from roadsync.report.data import load_site_view

    html = sensors_section(out, load_site_view(out, synced["site_file"]))  # bird's-eye figure
    png = out / "report" / "sensor-radar-1.png"
    assert 'src="report/sensor-radar-1.png"' in html and png.stat().st_size > 5000
    assert not (out / "report" / "sensor-radar-blind.png").exists()  # failed: no pose
    # the blind radar alone (its tracks moved out of the reference's time, which fails
    # it at once): every sensor failed, exit code 3, the last good sensors.json kept
    site: Site = scene["site"]
    lines = (site.root / "radar-blind.csv").read_text().splitlines()
    late = [f"{float(r.split(',', 1)[0]) + 5000:.3f},{r.split(',', 1)[1]}" for r in lines[1:50]]
    (site.root / "radar-late.csv").write_text("\n".join([lines[0], *late]) + "\n")
    only = _sensors_only(scene, {"radar-blind"}, "blind-only.yaml")
    doc = yaml.safe_load(only.read_text())
    doc["sensors"][0]["tracks"] = "radar-late.csv"
    only.write_text(yaml.safe_dump(doc))
    res = CliRunner().invoke(app, ["sync", str(only), "--out", str(out), "--no-report"])
    assert res.exit_code == 3, res.output
    assert "radar-1" in json.loads((out / "sensors.json").read_text())["sensors"]  # kept
