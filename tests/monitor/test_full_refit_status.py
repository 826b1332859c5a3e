"""The monitor's whole re-fit replaces a calibration that was good: only an ``ok`` fit
does (a knocked camera's 'degraded' fit, 10.8 x its noise, went on localising 32 m off)."""

from __future__ import annotations

from typing import Any

import pandas as pd
import pytest

import roadsync.sync.pipeline as pipeline
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.monitor.resync import full_refit
from roadsync.sync.common import CameraOutcome

OLD = CalibratedCamera(
    id="cam-a", lat=30.0, lon=120.0, width=1920, height=1080, height_m=8.0,
    heading_deg=90.0, pitch_deg=10.0, roll_deg=0.0, focal_px=1500.0, cx=960.0, cy=540.0,
)  # fmt: skip
CAM = pd.DataFrame(
    {"timestamp": [0.0], "track_id": ["1"], "x1": [10.0], "y1": [10.0], "x2": [50.0],
     "y2": [40.0]}
)  # fmt: skip
REF = pd.DataFrame(
    {"timestamp": [0.0], "track_id": ["a"], "lat": [30.0001], "lon": [120.0001]}
)  # fmt: skip


@pytest.mark.parametrize(("status", "kept"), [("ok", True), ("degraded", False), ("failed", False)])
def test_only_an_ok_whole_refit_replaces_the_calibration(
    monkeypatch: pytest.MonkeyPatch, status: str, kept: bool
) -> None:
    reasons = [] if status == "ok" else ["large residuals (robust scale 10.8 x the noise > 3)"]

    def fake(site: Any, entry: Any, ref: Any, cfg: Any, **kw: Any) -> CameraOutcome:
        return CameraOutcome(entry.id, OLD, {"status": status, "reasons": reasons})

    monkeypatch.setattr(pipeline, "sync_camera", fake)
    monkeypatch.setattr(pipeline, "load_reference", lambda site: REF)
    new, fit = full_refit(OLD, CAM, REF)
    assert (new is not None) is kept
    if not kept:
        assert fit["status"] == "failed"
        if status == "degraded":
            assert "robust scale 10.8" in fit["reason"]
