"""A small simulated city shared by the city tests: two generated sites (one camera of
the second made unreadable, so it fails), and a third entry whose site file is broken."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import yaml

from roadsync.sim.city import simulate_city


def comparable(outcome: Any) -> tuple[Any, Any]:
    """A camera outcome without its timings (``seconds`` in the fit and the camera's)."""
    fit = {k: v for k, v in outcome.fit.items() if k != "seconds"}
    cam = outcome.camera
    if cam is not None:
        cam = dataclasses.replace(cam, fit={k: v for k, v in cam.fit.items() if k != "seconds"})
    return fit, cam


def results(run: Any) -> dict[tuple[str, str], tuple[Any, Any]]:
    """Every camera of a city run, comparable across runs."""
    return {(s.load.key, cid): comparable(o) for s in run.sites for cid, o in s.outcomes.items()}


@pytest.fixture(scope="session")
def city(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("city")
    manifest = simulate_city(root, sites=2, seed=3, duration_s=20.0)
    (root / "site-001" / "cam-west.csv").write_text("timestamp,track_id,x1\n0.0,1,2\n")
    (root / "broken").mkdir()
    (root / "broken" / "site.yaml").write_text("name: broken\ncameras: [\n")
    data = yaml.safe_load(manifest.read_text())
    data["sites"].append("broken/site.yaml")
    manifest.write_text(yaml.safe_dump(data))
    return manifest
