"""The solver's detector bias, the search's notion of distinct starts, and the status
rules that keep a calibration the data cannot vouch for from being published."""

from __future__ import annotations

import numpy as np
import pytest

from roadsync.geometry.camera import PinholeCamera
from roadsync.localize import footprint_centres, remove_box_bias
from roadsync.sync.config import SyncConfig
from roadsync.sync.lsq_fit import BoxData, FitSpace, _boxes_and_jacobian, fit_camera
from roadsync.sync.quality import assess, position_error_model
from roadsync.sync.search import _distinct

CAM = PinholeCamera(1920, 1080, 1500.0, 270.0, 11.0, 0.3, 8.0)
LOWER = (300, 0, -15, 2, 240, -3, -3, -2, 0.8, 800, 400, -0.3, -0.3, -0.3, -0.3)
UPPER = (8000, 60, 15, 40, 300, 3, 3, 2, 1.2, 1100, 700, 0.3, 0.3, 0.3, 0.3)


def _vehicles(n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    centre = np.stack([-rng.uniform(12, 90, n), rng.uniform(-9, 9, n)], axis=1)
    heading = rng.choice([90.0, 270.0], n) + rng.normal(0, 3, n)
    size = np.stack([rng.uniform(4, 12, n), rng.uniform(1.7, 2.6, n), rng.uniform(1.4, 3.4, n)], 1)
    vel = np.zeros((n, 2))
    return centre, heading, size, vel


def _data(boxes: np.ndarray, centre: np.ndarray, heading: np.ndarray, size: np.ndarray) -> BoxData:
    ok = np.isfinite(boxes).all(axis=1)
    m = int(ok.sum())
    return BoxData(
        boxes[ok],
        centre[ok],
        np.zeros((m, 2)),
        heading[ok],
        size[ok],
        np.ones((m, 4), bool),
        (np.arange(m) // 5).astype(str),  # five boxes per vehicle
        np.full(m, 1.0),
    )


def test_detector_bias_is_recovered_and_taken_out() -> None:
    """Boxes padded by a detector (each edge out by a share of the box), fitted with the
    bias free: the bias and the camera come back, and localisation with the bias taken
    out places the vehicles where they are."""
    bias = (0.06, 0.12, 0.04, 0.09)
    centre, heading, size, _vel = _vehicles(600, 1)
    boxes, _ = _boxes_and_jacobian(CAM, centre, heading, size, None, None, bias)
    boxes = boxes + np.random.default_rng(2).normal(0, 0.5, boxes.shape)
    data = _data(boxes, centre, heading, size)
    free = (True,) * 5 + (False,) * 6 + (True,) * 4
    prior = (np.nan,) * 11 + (0.0,) * 4
    space = FitSpace(1920, 1080, free, LOWER, UPPER, prior, (np.nan,) * 11 + (0.1,) * 4)
    start = CAM.with_(pitch_deg=12.0, height_m=8.5, focal_px=1450.0)
    fit = fit_camera(data, start, 0.0, space, loss="soft_l1", max_nfev=200)
    np.testing.assert_allclose(fit.box_bias, bias, atol=0.01)
    assert fit.camera.pitch_deg == pytest.approx(CAM.pitch_deg, abs=0.05)
    assert fit.camera.height_m == pytest.approx(CAM.height_m, abs=0.1)
    en = footprint_centres(
        fit.camera, data.boxes_px, data.heading_deg, *data.size_m.T, box_bias=fit.box_bias
    )
    assert np.sqrt(np.mean(np.sum((en - data.centre_en) ** 2, axis=1))) < 0.25  # 12-90 m
    # without the bias the same boxes put the vehicles metres nearer
    blind = footprint_centres(CAM, data.boxes_px, data.heading_deg, *data.size_m.T)
    assert np.sqrt(np.mean(np.sum((blind - data.centre_en) ** 2, axis=1))) > 1.0


def test_remove_box_bias_inverts_the_detector() -> None:
    rng = np.random.default_rng(3)
    x1, y1 = rng.uniform(100, 1500, 50), rng.uniform(300, 800, 50)
    boxes = np.stack([x1, y1, x1 + rng.uniform(20, 300, 50), y1 + rng.uniform(20, 200, 50)], 1)
    bias = (0.1, -0.05, 0.2, 0.15)
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    drawn = boxes + np.stack([-bias[0] * w, -bias[1] * h, bias[2] * w, bias[3] * h], 1)
    np.testing.assert_allclose(remove_box_bias(drawn, bias, 1920, 1080), boxes, atol=1e-9)
    cut = drawn.copy()
    cut[0, 0] = 0.0  # a clipped edge was not moved by the detector: it stays
    assert remove_box_bias(cut, bias, 1920, 1080)[0, 0] == 0.0


def test_distinct_starts_are_measured_in_pixels() -> None:
    a = (0.0, 4.0, 6.5, 5.6)
    b = (0.0, 6.0, 6.5, 5.6)  # 2 degrees of pitch
    long_lens = 1200 / (2 * np.tan(np.radians(6.5 / 2)))  # 10,600 px: 2 deg = 370 px
    assert _distinct(a, b, long_lens, 1200)
    assert not _distinct(a, b, 1200 / (2 * np.tan(np.radians(60.0 / 2))), 1200)  # 36 px
    assert not _distinct(a, (0.2, 4.0, 6.5, 5.6), long_lens, 1200, min_px=50.0)  # 37 px


def _fit_at_bounds(n_bound: int) -> tuple:
    centre, heading, size, _vel = _vehicles(300, 4)
    boxes, _ = _boxes_and_jacobian(CAM, centre, heading, size)
    data = _data(boxes, centre, heading, size)
    lower, upper = list(LOWER), list(UPPER)
    if n_bound >= 1:
        upper[1] = 10.0  # pitch 11 is beyond it
    if n_bound >= 2:
        lower[3] = 8.5  # height 8 is below it
    space = FitSpace(1920, 1080, (True,) * 5, tuple(lower), tuple(upper))
    fit = fit_camera(data, CAM, 0.0, space, max_nfev=50)
    return fit, data


@pytest.mark.parametrize(("n_bound", "status"), [(0, "ok"), (1, "degraded"), (2, "failed")])
def test_parameters_at_bounds(n_bound: int, status: str) -> None:
    fit, data = _fit_at_bounds(n_bound)
    cfg = SyncConfig(min_ok_tracks=1)
    pairs = {t: t for t in data.track}
    d = np.hypot(*data.centre_en.T)
    q = assess(fit, data, pairs, cfg, position_error_model(fit, data), d, np.zeros(len(d)))
    assert q["status"] == status, q["reasons"]


def test_a_fit_worse_than_its_start_fails() -> None:
    fit, data = _fit_at_bounds(0)
    cfg = SyncConfig(min_ok_tracks=1)
    pairs = {t: t for t in data.track}
    d = np.hypot(*data.centre_en.T)
    model = position_error_model(fit, data)
    args = (fit, data, pairs, cfg, model, d, np.zeros(len(d)))
    assert assess(*args, start_cost=2.0, fit_cost=1.0)["status"] == "ok"
    bad = assess(*args, start_cost=1.0, fit_cost=2.0)
    assert bad["status"] == "failed"
    assert any("worse than its start" in r for r in bad["reasons"])
