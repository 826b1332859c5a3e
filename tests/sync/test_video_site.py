"""A camera given as ``video:`` is detected and tracked first (roadsync.video.track_video)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd
import pytest
import yaml

from roadsync.io.site import load_site
from roadsync.sync import SyncConfig, sync_site


def _video_site(demo_run: dict[str, Any], tmp: Path) -> Path:
    src = Path(demo_run["site_file"])
    site = yaml.safe_load(src.read_text())
    east = next(c for c in site["cameras"] if c["id"] == "cam-east")
    east.pop("tracks")
    (tmp / "cam-east.mp4").write_bytes(b"not used: track_video is replaced in the test")
    east["video"] = "cam-east.mp4"
    site["cameras"] = [east]
    site["reference"][0]["tracks"] = str(src.parent / site["reference"][0]["tracks"])
    (tmp / "site.yaml").write_text(yaml.safe_dump(site))
    return tmp / "site.yaml"


def test_video_camera_without_detector_fails_with_reason(
    demo_run: dict[str, Any], tmp_path: Path
) -> None:
    res = sync_site(load_site(_video_site(demo_run, tmp_path)), SyncConfig(), jobs=1)
    out = res.outcomes["cam-east"]
    assert out.status == "failed"
    assert "--detector" in out.fit["reason"] and "cam-east.mp4" in out.fit["reason"]


def test_video_camera_is_tracked_then_synchronised(
    demo_run: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("cv2")
    import roadsync.video

    tracks = pd.read_csv(
        Path(demo_run["site_file"]).parent / "cam-east.csv", dtype={"track_id": str, "class": str}
    )
    calls: list[tuple[Any, ...]] = []

    def fake_track_video(video: Path, detector: str, **kw: Any) -> pd.DataFrame:
        calls.append((Path(video).name, detector, kw.get("fps")))
        return tracks

    monkeypatch.setattr(roadsync.video, "track_video", fake_track_video)
    res = sync_site(
        load_site(_video_site(demo_run, tmp_path)), SyncConfig(), jobs=1, detector="model.onnx"
    )
    assert calls == [("cam-east.mp4", "model.onnx", 10.0)]
    assert res.outcomes["cam-east"].status == "ok"
