"""What the simulated detector and tracker do: fragments, misses, false positives,
degenerate rows, the detector's box bias (units, worked by hand or counted)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from roadsync.geometry.camera import PinholeCamera
from roadsync.sim import CameraSpec, ScenarioConfig, TrackerSpec
from roadsync.sim.sensors import detector_boxes
from roadsync.sim.tracker import (
    degenerate_rows,
    extra_jitter,
    false_positive_objects,
    far_misses,
    fragments,
)


def _one_track(seconds: float = 600.0, fps: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.round(np.arange(0, seconds * fps) / fps, 6)
    return np.zeros(len(t), np.int64), t


def test_no_fragments_when_off() -> None:
    key, t = _one_track(10.0)
    keep, frag = fragments(key, t, np.full(len(t), 100.0), TrackerSpec(), np.random.default_rng(0))
    assert keep.all() and not frag.any()


def test_fragments_come_at_their_rate_with_gaps() -> None:
    key, t = _one_track(600.0)
    spec = TrackerSpec(fragment_rate_hz=0.1, fragment_gap_s=(0.5, 1.0))
    keep, frag = fragments(key, t, np.full(len(t), 100.0), spec, np.random.default_rng(1))
    n_breaks = frag.max()
    assert 40 <= n_breaks <= 80  # 0.1 per second over 600 s: 60 expected (Poisson sd 8)
    shown_t, shown_f = t[keep], frag[keep]
    new = np.flatnonzero(np.diff(shown_f) > 0) + 1
    gaps = shown_t[new] - shown_t[new - 1]
    assert gaps.min() >= 0.5 + 0.1 - 1e-6  # the lost time plus one frame step
    assert np.median(gaps) <= 1.0 + 0.2 + 1e-6  # (two breaks in a row lose longer)
    assert np.all(np.diff(frag) >= 0)  # fragment numbers grow along a track


def test_far_boxes_break_and_are_missed_more() -> None:
    key, t = _one_track(600.0)
    height = np.where(t < 300.0, 100.0, 10.0)  # near for 5 minutes, then far
    spec = TrackerSpec(far_box_px=30.0, far_fragment_rate_hz=0.5, far_miss_prob=0.4)
    _, frag = fragments(key, t, height, spec, np.random.default_rng(2))
    assert frag[t < 300.0].max() == 0
    assert frag.max() > 100  # 0.5 per second over the far 300 s: 150 expected
    found = far_misses(height, spec, np.random.default_rng(3))
    assert found[t < 300.0].all()
    assert 0.35 < 1.0 - found[t >= 300.0].mean() < 0.45


def test_fragments_keep_rows_of_other_keys_apart() -> None:
    key = np.array([5, 5, 5, 7, 7, 7])
    t = np.array([0.0, 0.1, 0.2, 0.0, 0.1, 0.2])
    spec = TrackerSpec(fragment_rate_hz=1e6, fragment_gap_s=(0.0, 0.0))
    keep, frag = fragments(key, t, np.full(6, 100.0), spec, np.random.default_rng(0))
    assert keep.all()
    assert list(frag) == [0, 1, 2, 0, 1, 2]  # every step breaks, numbers restart per key


def test_degenerate_rows_by_count() -> None:
    rng = np.random.default_rng(4)
    x1, y1 = rng.uniform(0, 1000, 1000), rng.uniform(0, 500, 1000)
    boxes = np.column_stack([x1, y1, x1 + 50, y1 + 30])
    out, bad = degenerate_rows(boxes, 0.005, rng)
    assert bad.sum() == 5
    w, h = out[:, 2] - out[:, 0], out[:, 3] - out[:, 1]
    assert ((w <= 0) | (h <= 0))[bad].all()
    np.testing.assert_array_equal(out[~bad], boxes[~bad])
    none, bad0 = degenerate_rows(boxes, 0.0, rng)
    assert not bad0.any() and none is not boxes


def test_jitter_grows_with_the_box_and_on_far_boxes() -> None:
    assert extra_jitter(np.zeros((3, 4)), TrackerSpec(), np.random.default_rng(0)) is None
    boxes = np.tile([0.0, 0.0, 400.0, 200.0], (20000, 1))
    noise = extra_jitter(boxes, TrackerSpec(jitter_rel=0.01), np.random.default_rng(0))
    assert noise is not None
    np.testing.assert_allclose(noise.std(axis=0), [4.0, 2.0, 4.0, 2.0], rtol=0.03)
    small = np.tile([0.0, 0.0, 20.0, 10.0], (20000, 1))
    far = extra_jitter(small, TrackerSpec(far_jitter_px=1.0), np.random.default_rng(0))
    assert far is not None
    np.testing.assert_allclose(far.std(axis=0), 1.0, rtol=0.03)


def test_detector_box_offset_by_hand() -> None:
    spec = CameraSpec(
        id="cam-a",
        east_m=0.0,
        north_m=0.0,
        height_m=8.0,
        heading_deg=0.0,
        pitch_deg=10.0,
        focal_px=1500.0,
        box_offset_rel=(0.1, 0.2, 0.05, -0.1),
        box_offset_px=(1.0, 0.0, 0.0, 2.0),
    )
    out = detector_boxes(np.array([[100.0, 200.0, 200.0, 250.0]]), spec)
    # width 100, height 50: left out by 10 + 1, top out by 10, right out by 5, bottom in by 5
    # and out by 2
    np.testing.assert_allclose(out, [[89.0, 190.0, 205.0, 247.0]])
    plain = replace(spec, box_offset_rel=(0.0, 0.0, 0.0, 0.0), box_offset_px=(0.0, 0.0, 0.0, 0.0))
    box = np.array([[1.0, 2.0, 3.0, 4.0]])
    assert detector_boxes(box, plain) is box


def test_false_positives_lie_below_the_horizon_and_live_briefly() -> None:
    cam = PinholeCamera(1920, 1080, 1300.0, 0.0, 12.0, 0.0, 8.0)
    config = ScenarioConfig(
        duration_s=600.0,
        tracker=TrackerSpec(false_positive_rate_hz=0.2, false_positive_s=(0.3, 2.0)),
    )
    fp = false_positive_objects(cam, config, np.random.default_rng(5))
    assert fp is not None
    assert (fp["vehicle_id"] < 0).all() and (fp["kind"] == "false_positive").all()
    life = fp.groupby("vehicle_id")["timestamp"].agg(lambda s: s.max() - s.min())
    assert 80 <= len(life) <= 160  # 0.2 per second over 600 s
    assert life.max() <= 2.0 + 1e-6
    ground = fp[["east_m", "north_m"]].to_numpy()
    uv = cam.project(np.column_stack([ground, np.zeros(len(ground))]))
    assert (uv[:, 1] > cam.horizon_row(uv[:, 0]) + 15.0).all()  # below the horizon
    assert (np.hypot(*ground.T) < config.max_camera_range_m).all()
    assert false_positive_objects(cam, ScenarioConfig(), np.random.default_rng(0)) is None


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"far_miss_prob": 1.0}, "far_miss_prob"),
        ({"degenerate_fraction": -0.1}, "degenerate_fraction"),
        ({"fragment_rate_hz": -1.0}, "fragment_rate_hz"),
        ({"fragment_gap_s": (2.0, 1.0)}, "fragment_gap_s"),
    ],
)
def test_bad_tracker_is_refused(changes: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TrackerSpec(**changes)  # type: ignore[arg-type]
