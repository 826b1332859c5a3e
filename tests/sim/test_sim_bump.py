"""Cameras bumped mid-scene (roadsync.sim.bump): the change happens when it is scheduled."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from roadsync.sim import preset, simulate
from roadsync.sim.bump import CameraBump, bumps_truth, camera_segments, spec_at


def test_spec_at_adds_bumps_in_time_order() -> None:
    spec = preset("default", 0).cameras[0]
    bumps = (
        CameraBump(spec.id, 10.0, pan_deg=0.3, zoom=1.05),
        CameraBump(spec.id, 20.0, tilt_deg=-0.2),
        CameraBump("cam-other", 5.0, pan_deg=9.0),
    )
    assert spec_at(spec, bumps, 9.99) == spec
    s = spec_at(spec, bumps, 25.0)
    assert s.heading_deg == pytest.approx(spec.heading_deg + 0.3)
    assert s.pitch_deg == pytest.approx(spec.pitch_deg - 0.2)
    assert s.focal_px == pytest.approx(spec.focal_px * 1.05)
    assert (s.east_m, s.north_m, s.height_m) == (spec.east_m, spec.north_m, spec.height_m)


def test_drift_is_a_ramp_in_steps() -> None:
    spec = preset("default", 0).cameras[0]
    drift = CameraBump(spec.id, 100.0, pan_deg=1.0, ramp_s=10.0, step_s=1.0)
    assert drift.kind() == "drift"
    assert [drift.share_at(t) for t in (99.0, 100.0, 104.5, 109.0, 200.0)] == pytest.approx(
        [0.0, 0.1, 0.5, 1.0, 1.0]
    )
    segs = camera_segments(spec, (drift,), 0.0, 300.0)
    assert len(segs) == 11 and segs[0][:2] == (0.0, 100.0) and math.isinf(segs[-1][1])
    assert segs[-1][2].heading_deg == pytest.approx(spec.heading_deg + 1.0)


def test_bad_bumps_are_refused() -> None:
    with pytest.raises(ValueError, match="zoom"):
        CameraBump("cam-north", 1.0, zoom=0.0)
    with pytest.raises(ValueError, match="bumps: no camera"):
        replace(preset("default", 0), bumps=(CameraBump("cam-nowhere", 1.0, pan_deg=1.0),))


def test_boxes_move_only_after_the_bump() -> None:
    base = replace(preset("default", 0), duration_s=20.0)
    cam = base.cameras[0].id
    bumped = replace(base, bumps=(CameraBump(cam, 10.0, pan_deg=0.5),))
    a, b = simulate(base).camera_tracks[cam], simulate(bumped).camera_tracks[cam]
    off = base.cameras[0].clock_offset_s

    def mean_x(df: pd.DataFrame, lo: float, hi: float) -> pd.Series:
        t = df["timestamp"] - off
        return df[(t > lo) & (t < hi)].groupby("timestamp")["x1"].mean()

    same = (mean_x(b, 0.0, 9.9) - mean_x(a, 0.0, 9.9)).dropna()
    shift = (mean_x(b, 10.5, 20.0) - mean_x(a, 10.5, 20.0)).dropna()
    # a pan to the right moves the image left by about focal * tan(0.5 deg)
    expect = -base.cameras[0].focal_px * math.tan(math.radians(0.5))
    assert abs(np.median(same)) < 0.5  # pixel noise only
    assert np.median(shift) == pytest.approx(expect, rel=0.25)
    truth = bumps_truth(bumped)
    assert truth[0]["kind"] == "pan"
    assert truth[0]["after"]["heading_deg"] == pytest.approx(base.cameras[0].heading_deg + 0.5)
