"""Radars and LiDARs of a city's sites (``sensors:``): one Dask task each, published in
the site's sensors.json and listed in city.json, the same as in a single-site run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from roadsync.city import sync_city
from roadsync.io.site import load_site
from roadsync.sensors import sync_sensor
from roadsync.sim import simulate_to
from roadsync.sync.pipeline import load_reference

pytest.importorskip("distributed")
pytestmark = pytest.mark.slow


def test_city_synchronises_sensors(tmp_path: Path) -> None:
    site_file = simulate_to(tmp_path / "radar", "radar", 0, 40.0)
    doc = yaml.safe_load(site_file.read_text())
    doc.pop("cameras")  # a site of sensors only (cameras are tested elsewhere)
    doc["sensors"] = [s for s in doc["sensors"] if s["id"] in ("radar-1", "radar-blind")]
    site_file.write_text(yaml.safe_dump(doc))
    manifest = tmp_path / "city.yaml"
    manifest.write_text(yaml.safe_dump({"name": "c", "sites": ["radar/site.yaml"]}))
    run = sync_city(manifest, tmp_path / "out", workers=1, cache=False)
    summary = json.loads((tmp_path / "out" / "city.json").read_text())
    (key, site), = summary["sites"].items()  # fmt: skip
    radar, blind = site["sensors"]["radar-1"], site["sensors"]["radar-blind"]
    assert radar["kind"] == "radar" and radar["status"] != "failed", radar
    assert blind["status"] == "failed" and "sees nothing" in blind["reason"]
    assert site["status"] == "partial" and site["radars_lidars"]["failed"] == 1
    published = json.loads((tmp_path / "out" / key / "sensors.json").read_text())
    assert list(published["sensors"]) == ["radar-1"] and list(published["failed"]) == [
        "radar-blind"
    ]
    # the same pose as synchronising the sensor alone
    loaded = load_site(site_file)
    entry = next(e for e in loaded.sensors if e.id == "radar-1")
    alone = sync_sensor(loaded, entry, load_reference(loaded))
    assert alone.entry is not None
    for k in ("lat", "lon", "heading_deg", "time_offset_s"):
        assert published["sensors"]["radar-1"][k] == pytest.approx(alone.entry[k], abs=1e-9)
    assert run.sites[0].result is not None and set(run.sites[0].result.sensors) == {
        "radar-1", "radar-blind"
    }  # fmt: skip
