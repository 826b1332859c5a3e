"""Footprint-aware localisation of boxes from known 3D vehicles."""

from __future__ import annotations

import numpy as np

from roadsync.geometry.camera import PinholeCamera
from roadsync.sync.localize import bottom_centres, footprint_centres
from roadsync.sync.lsq_fit import project_boxes

CAM = PinholeCamera(1920, 1080, 1500.0, 0.0, 14.0, 0.6, 8.0)


def _scene(n: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    centre = np.stack([rng.uniform(-10, 10, n), rng.uniform(15, 60, n)], axis=1)
    heading = rng.uniform(0, 360, n)
    size = np.tile([4.6, 1.85, 1.55], (n, 1))
    return centre, heading, size


def test_footprint_centres_recover_known_vehicles() -> None:
    centre, heading, size = _scene()
    boxes = project_boxes(CAM, centre, heading, size)
    inside = (boxes[:, 0] > 0) & (boxes[:, 2] < 1920) & (boxes[:, 3] < 1080)
    est = footprint_centres(CAM, boxes[inside], heading[inside], *size[inside].T)
    err = np.hypot(*(est - centre[inside]).T)
    assert np.sqrt(np.mean(err**2)) < 0.25
    # the paper's input point, the box's bottom centre, is the near end of the vehicle
    naive = np.hypot(*(bottom_centres(CAM, boxes[inside]) - centre[inside]).T)
    assert np.median(naive) > 1.5 * np.median(err) + 0.5


def test_box_cut_by_the_image_bottom_uses_its_top() -> None:
    centre = np.array([[0.0, 12.5], [2.0, 13.0]])
    heading = np.array([0.0, 10.0])
    size = np.array([[12.0, 2.55, 3.2], [4.6, 1.85, 1.55]])
    boxes = project_boxes(CAM, centre, heading, size)
    assert (boxes[:, 3] > 1080).all()  # the bottoms are below the image
    cut = boxes.copy()
    cut[:, 3] = 1080.0
    est = footprint_centres(CAM, cut, heading, *size.T)
    assert np.hypot(*(est - centre).T).max() < 0.5


def test_above_the_horizon_is_nan() -> None:
    box = np.array([[900.0, 10.0, 1000.0, 40.0]])  # bottom above the horizon row
    assert np.isnan(footprint_centres(CAM, box, [0.0], [4.6], [1.85], [1.55])).all()
