"""What a re-fit says changed (the alert's ``changed``)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from roadsync.io.cameras_json import CalibratedCamera
from roadsync.monitor.command import _changes

OLD = CalibratedCamera("c", 30.0, 120.0, 1920, 1080, 8.0, 10.0, 10.0, 0.0, 1400.0, 960.0, 540.0)
# 1-sigma of a re-fit on 3 minutes of traffic (the pitch trades with height and focal)
SIGMA = {"heading_deg": 0.028, "pitch_deg": 0.47, "roll_deg": 0.0084, "focal_px": 7.3}


@pytest.mark.parametrize(
    ("change", "statistic", "what"),
    [
        ({"heading_deg": 10.327, "pitch_deg": 10.495, "roll_deg": 0.02}, "across+", "pan"),
        ({"heading_deg": 10.075, "pitch_deg": 10.386, "roll_deg": 0.025}, "along-", "tilt"),
        ({"heading_deg": 10.21, "pitch_deg": 9.78, "focal_px": 1472.0}, "across+", "zoom"),
        ({"heading_deg": 10.21, "pitch_deg": 9.78, "focal_px": 1472.0}, "along-", "zoom"),
        ({"roll_deg": 0.4}, "across-", "roll"),
    ],
)
def test_what_changed(change: dict[str, float], statistic: str, what: str) -> None:
    new = replace(OLD, fit={"sigma": SIGMA}, **change)
    got = _changes(OLD, new, statistic)
    assert got["what"] == what
    assert got["zoom_pct"] == pytest.approx(100.0 * (new.focal_px / OLD.focal_px - 1.0))
    assert got["pan_deg"] == pytest.approx(new.heading_deg - OLD.heading_deg)
