"""Cameras with ``image:`` and no initial values start from the calibration network."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from roadsync.io.site import load_site
from roadsync.sync import SyncConfig, sync_site


def _site(demo_run: dict[str, Any], tmp: Path, image: str) -> Path:
    src = Path(demo_run["site_file"])
    site = yaml.safe_load(src.read_text())
    east = next(c for c in site["cameras"] if c["id"] == "cam-east")
    east.pop("initial")
    east["tracks"] = str(src.parent / east["tracks"])
    east["image"] = image
    site["cameras"] = [east]
    site["reference"][0]["tracks"] = str(src.parent / site["reference"][0]["tracks"])
    (tmp / "site.yaml").write_text(yaml.safe_dump(site))
    return tmp / "site.yaml"


def test_missing_image_fails_that_camera_with_the_file_named(
    demo_run: dict[str, Any], tmp_path: Path
) -> None:
    pytest.importorskip("torch")
    res = sync_site(load_site(_site(demo_run, tmp_path, "nowhere.jpg")), SyncConfig(), jobs=1)
    out = res.outcomes["cam-east"]
    assert out.status == "failed" and "nowhere.jpg" in out.fit["reason"]


def test_network_values_are_the_start(demo_run: dict[str, Any], tmp_path: Path) -> None:
    pytest.importorskip("torch")
    cv2 = pytest.importorskip("cv2")
    from roadsync.calib.render import SceneParams, render_scene

    t = yaml.safe_load((Path(demo_run["site_file"]).parent / "truth" / "truth.json").read_text())
    c = t["cameras"]["cam-east"]
    img = render_scene(
        SceneParams(c["pitch_deg"], c["roll_deg"], c["vfov_deg"], c["height_m"], 0.0, 7), 1920, 1080
    )
    cv2.imwrite(str(tmp_path / "east.jpg"), img[..., ::-1])
    # the network alone: with every source, the traffic and geometric values (with
    # sigmas) come first and the network last (tests/sync/test_start_fusion.py)
    cfg = SyncConfig(start_sources=("network",))
    res = sync_site(load_site(_site(demo_run, tmp_path, "east.jpg")), cfg, jobs=2)
    out = res.outcomes["cam-east"]
    assert out.fit["start"]["source"]["pitch_deg"] == "network"
    assert out.fit["start"]["source"]["vfov_deg"] == "network"
    assert out.status == "ok"
