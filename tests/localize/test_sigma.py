"""``sigma_m`` against the truth: vehicles whose sizes differ from their class's typical
size as the class prior says they do, seen end on and from the side. The error a wrong
size leaves depends on the view (a length error moves the centre by half of it for a
vehicle seen end on, by almost nothing for one seen from the side, whose two vertical
edges hold its ends), so a sigma that is the same for every view covers the side views
too widely and the end views too narrowly.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.geometry.boxes import project_boxes
from roadsync.geometry.camera import PinholeCamera
from roadsync.localize import vehicles
from roadsync.localize.priors import SIZE_PRIOR_SD, SIZE_PRIORS
from roadsync.localize.vehicles import (
    CAUSAL_SCALE_FIRST_S,
    _causal_noise_scale,
    estimate_vehicles,
)

CAM = PinholeCamera(1920, 1080, 1400.0, 0.0, 14.0, 0.0, 8.0)


def _scene(seed: int) -> tuple[pd.DataFrame, np.ndarray, np.ndarray]:
    """Cars driving straight for 4 s at 8 m/s, one starting every 0.5 s, 22-55 m ahead,
    each along (towards or away from the camera) or across its view, sizes drawn from the
    car prior; boxes the exact projections with 0.7 px of noise, whole boxes only. The
    tracks, the true centres and each row's heading against the line of sight (degrees,
    0 end on, 90 side on)."""
    rng = np.random.default_rng(seed)
    t = np.arange(40) * 0.1
    frames, truth, view = [], [], []
    mean, sd = np.array(SIZE_PRIORS["car"]), np.array(SIZE_PRIOR_SD["car"])
    while len(frames) < 80:
        heading = rng.choice([0.0, 90.0, 180.0, 270.0]) + rng.uniform(-8.0, 8.0)
        start = np.array([rng.uniform(-14.0, 14.0), rng.uniform(22.0, 55.0)])
        way = np.array([np.sin(np.radians(heading)), np.cos(np.radians(heading))])
        centre = start + 8.0 * t[:, None] * way - 16.0 * way
        size = np.maximum(rng.normal(mean, sd), 0.5)
        boxes = project_boxes(CAM, centre, np.full(len(t), heading), np.tile(size, (len(t), 1)))
        boxes = boxes + rng.normal(0.0, 0.7, boxes.shape)
        if not ((boxes[:, :2] > 10.0).all() and (boxes[:, 2:] < [1910.0, 1070.0]).all()):
            continue
        k = len(frames)
        cols = dict(zip(["x1", "y1", "x2", "y2"], boxes.T, strict=True))
        frames.append(
            pd.DataFrame({"timestamp": t + 0.5 * k, "track_id": k, "class": "car", **cols})
        )
        truth.append(centre)
        los = np.degrees(np.arctan2(centre[:, 0], centre[:, 1]))
        view.append(np.abs((heading - los + 90.0) % 180.0 - 90.0))
    return pd.concat(frames, ignore_index=True), np.concatenate(truth), np.concatenate(view)


@pytest.mark.parametrize("seed", [0, 1])
def test_sigma_covers_the_error_a_size_leaves_as_a_1_sigma_should(seed: int) -> None:
    """sigma_m is the RMS of the 2D error: for a Gaussian error 63 % of the rows within
    it (68 % for an error along one axis, as a length's is). Measured (seeds 0-3):
    71-74 % within, z RMS 0.88-0.95, the end-on rows' median sigma 0.21 m and the
    side-on rows' 0.08 m (half the length's spread and 0.1 m for the model, whatever the
    view, as before: 83-86 %, z RMS 0.66-0.73, 0.24 m for both). Bands: 55-78 %, z RMS
    0.8-1.25, the end-on median sigma at least 1.5 x the side-on one."""
    tracks, truth, view = _scene(seed)
    est = estimate_vehicles(CAM, tracks)
    err = np.hypot(*(est.position_en - truth).T)
    sigma = est.sigma_m
    assert np.isfinite(err).all() and (sigma > 0).all()
    inside = float(np.mean(err <= sigma))
    z = float(np.sqrt(np.mean((err / sigma) ** 2)))
    assert 0.55 <= inside <= 0.78, inside
    assert 0.8 <= z <= 1.25, z
    end_on, side_on = view < 25.0, view > 65.0
    assert end_on.sum() > 500 and side_on.sum() > 500
    assert np.median(sigma[end_on]) >= 1.5 * np.median(sigma[side_on])


@pytest.mark.parametrize("seed", [0, 1])
def test_causal_sigma_takes_the_detector_noise_from_the_rows_so_far(seed: int) -> None:
    """The causal filter's rows: their noise's factor (how far the modelled pixel noise
    is off for this detector) comes from the filter's innovations of the rows so far,
    where it was left at 1.0 (a live row cannot wait for the call's residuals); it
    scales the filter's covariance, not its gains, so the positions do not move.
    Measured (seeds 0-3): 66-71 % of the rows within sigma_m, RMSE 0.31-0.33 m (with the
    factor at 1.0: 89-91 %, the same positions). Bands: 55-80 %, and the RMSE within
    2.5 x the smoothed one (1.8-1.9 x measured)."""
    tracks, truth, _ = _scene(seed)
    causal = estimate_vehicles(CAM, tracks, causal=True)
    err = np.hypot(*(causal.position_en - truth).T)
    inside = float(np.mean(err <= causal.sigma_m))
    assert 0.55 <= inside <= 0.80, inside
    smooth = estimate_vehicles(CAM, tracks)
    smoothed_rmse = np.sqrt(np.mean(np.sum((smooth.position_en - truth) ** 2, axis=1)))
    assert np.sqrt(np.mean(err**2)) <= 2.5 * smoothed_rmse


def test_the_causal_noise_scale_is_from_earlier_rows_only() -> None:
    """``_causal_noise_scale``: 1.0 before the first measuring time, then the factor of
    the innovations so far (here drawn as 0.5^2 chi-square(1)), and each row's value the
    same when every later row is taken away."""
    rng = np.random.default_rng(3)
    times = np.sort(rng.uniform(0.0, 60.0, 6000))
    z2 = 0.25 * rng.chisquare(1, len(times))
    z2[times > 30.0] *= 16.0  # the noise grows fourfold after 30 s
    usable = np.ones(len(times), bool)
    scale = _causal_noise_scale(times, z2, usable)
    assert (scale[times < CAUSAL_SCALE_FIRST_S] == 1.0).all()
    early = (times >= CAUSAL_SCALE_FIRST_S) & (times <= 30.0)
    np.testing.assert_allclose(scale[early], 0.5, rtol=0.1)
    assert (scale[times >= 40.0] > 0.6).all()  # the rows after 30 s have come in
    for cut in (7.0, 25.0, 45.0):
        keep = times <= cut
        np.testing.assert_array_equal(
            _causal_noise_scale(times[keep], z2[keep], usable[keep]), scale[keep]
        )


def test_a_row_at_no_time_leaves_the_others_noise_scale_alone() -> None:
    rng = np.random.default_rng(4)
    times = np.sort(rng.uniform(0.0, 30.0, 2000))
    z2 = 0.25 * rng.chisquare(1, len(times))
    usable = np.ones(len(times), bool)
    scale = _causal_noise_scale(times, z2, usable)
    with_nan = _causal_noise_scale(np.r_[times, np.nan], np.r_[z2, 0.3], np.r_[usable, True])
    np.testing.assert_array_equal(with_nan[:-1], scale)
    assert with_nan[-1] == 1.0


def test_the_sampled_size_share_is_evaluated_where_the_border_starts_cutting(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The size's share of sigma_m is evaluated once per SIGMA_STEP_S of a track, and
    again where the border starts or stops cutting an edge: cars that cross the view
    and leave it at its side get, on those rows, what an evaluation of every row gives
    (a box cut at the side leaves several times a whole one's error)."""
    t = np.arange(60) * 0.1
    frames = []
    for k, (north, speed) in enumerate([(25.0, 9.0), (32.0, -8.0), (40.0, 10.0)]):
        east = -0.5 * speed * 6.0 + speed * t
        boxes = project_boxes(
            CAM, np.column_stack([east, np.full(len(t), north)]),
            np.full(len(t), 90.0 if speed > 0 else 270.0), np.tile([4.6, 1.85, 1.5], (len(t), 1)),
        )  # fmt: skip
        boxes = np.clip(boxes, 0.0, [1920.0, 1080.0, 1920.0, 1080.0])
        cols = dict(zip(["x1", "y1", "x2", "y2"], boxes.T, strict=True))
        frames.append(pd.DataFrame({"timestamp": t, "track_id": k, "class": "car", **cols}))
    tracks = pd.concat(frames, ignore_index=True)
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy()
    side = (boxes[:, 0] <= 2.0) | (boxes[:, 2] >= 1918.0)
    assert 10 < side.sum() < len(tracks) - 60
    sampled = estimate_vehicles(CAM, tracks).sigma_m
    monkeypatch.setattr(vehicles, "SIGMA_STEP_S", 1e-9)
    full = estimate_vehicles(CAM, tracks).sigma_m
    ids = tracks["track_id"].to_numpy()
    change = np.r_[True, (side[1:] != side[:-1]) | (ids[1:] != ids[:-1])]
    np.testing.assert_allclose(sampled[change], full[change], rtol=1e-12)
    np.testing.assert_allclose(sampled, full, rtol=0.35)
