"""The footprint localiser on real camera geometry: exact with non-square pixels, an
off-centre principal point and a tilted road; within centimetres through a real lens."""

from __future__ import annotations

import numpy as np
import pytest

from roadsync.geometry.boxes import project_boxes
from roadsync.geometry.camera import PinholeCamera
from roadsync.localize import footprint_centres

LENS = (-0.17, 0.12, -0.0001, -0.0024, -0.03)


def _scene(cam: PinholeCamera, n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    h = np.radians(cam.heading_deg)
    fwd, right = np.array([np.sin(h), np.cos(h)]), np.array([np.cos(h), -np.sin(h)])
    dist, side = rng.uniform(15, 70, n), rng.uniform(-12, 12, n)
    centre = dist[:, None] * fwd + side[:, None] * right
    heading = cam.heading_deg + rng.choice([0.0, 180.0, 90.0], n) + rng.normal(0, 10, n)
    size = np.stack([rng.uniform(4, 12, n), rng.uniform(1.7, 2.6, n), rng.uniform(1.4, 3.4, n)], 1)
    return centre, heading, size


def _inside(cam: PinholeCamera, boxes: np.ndarray) -> np.ndarray:
    m = 5.0
    return (
        np.isfinite(boxes).all(axis=1)
        & (boxes[:, 0] > m)
        & (boxes[:, 1] > m)
        & (boxes[:, 2] < cam.width - m)
        & (boxes[:, 3] < cam.height - m)
    )


@pytest.mark.parametrize(
    "geometry",
    [
        {"aspect": 0.98, "cx": 946.1, "cy": 622.0},
        {"aspect": 0.96, "cx": 969.4, "cy": 579.1, "roll_deg": 1.4},
        {"aspect": 0.97, "cx": 930.0, "cy": 630.0, "road_slope_e": 0.021, "road_slope_n": -0.004},
    ],
)
def test_exact_without_a_lens(geometry: dict[str, float]) -> None:
    pose = {"roll_deg": 0.0, **geometry}
    cam = PinholeCamera(1920, 1200, 1306.8, 289.5, 25.0, height_m=8.4, **pose)  # type: ignore[arg-type]
    centre, heading, size = _scene(cam, 400, 0)
    boxes = project_boxes(cam, centre, heading, size)
    ok = _inside(cam, boxes)
    assert ok.sum() > 150
    en = footprint_centres(cam, boxes[ok], heading[ok], *size[ok].T)
    np.testing.assert_allclose(en, centre[ok], atol=1e-6)


def test_a_real_lens_costs_centimetres_and_ignoring_it_costs_metres() -> None:
    cam = PinholeCamera(
        1920, 1200, 1306.8, 289.5, 25.0, -0.8, 8.4, aspect=0.98, cx=946.1, cy=622.0, dist=LENS
    )
    centre, heading, size = _scene(cam, 600, 1)
    boxes = project_boxes(cam, centre, heading, size, lens=True)
    ok = _inside(cam, boxes)
    assert ok.sum() > 200
    en = footprint_centres(cam, boxes[ok], heading[ok], *size[ok].T)
    err = np.hypot(*(en - centre[ok]).T)
    assert np.sqrt(np.mean(err**2)) < 0.05
    assert np.max(err) < 0.3
    pinhole = cam.without_distortion()
    blind = np.hypot(
        *(footprint_centres(pinhole, boxes[ok], heading[ok], *size[ok].T) - centre[ok]).T
    )
    assert np.sqrt(np.mean(blind**2)) > 10 * np.sqrt(np.mean(err**2))


def test_square_pixel_model_cannot_represent_a_real_camera() -> None:
    """What the previous model did: the same boxes through square, centred pixels."""
    real = PinholeCamera(1920, 1200, 1306.8, 289.5, 25.0, 0.0, 8.4, aspect=0.96, cx=969.4, cy=579.1)
    centre, heading, size = _scene(real, 400, 2)
    boxes = project_boxes(real, centre, heading, size)
    ok = _inside(real, boxes)
    square = real.with_(aspect=1.0, cx=960.0, cy=600.0)
    err = np.hypot(*(footprint_centres(square, boxes[ok], heading[ok], *size[ok].T) - centre[ok]).T)
    assert np.sqrt(np.mean(err**2)) > 0.5
