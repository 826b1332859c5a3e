"""``footprint_centres_cameras``: several cameras in one pass, bitwise the answers camera
by camera (a finite-difference Jacobian of the localiser relies on it)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from roadsync.geometry.boxes import project_boxes
from roadsync.geometry.camera import PinholeCamera, ideal_boxes
from roadsync.localize.footprint import footprint_centres, footprint_centres_cameras


def _scene(seed: int) -> tuple[PinholeCamera, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    w, h = [(1920, 1200), (1280, 720), (640, 480)][seed % 3]
    cam = PinholeCamera(
        width=w,
        height=h,
        focal_px=rng.uniform(300, 3000),
        pitch_deg=rng.uniform(2, 40),
        roll_deg=rng.uniform(-3, 3),
        heading_deg=rng.uniform(0, 360),
        height_m=rng.uniform(4, 12),
        east_m=rng.normal(),
        north_m=rng.normal(),
        aspect=rng.uniform(0.95, 1.05),
        cx=w / 2 + rng.normal() * 20,
        cy=h / 2 + rng.normal() * 20,
        dist=(rng.uniform(-0.3, 0.1), rng.uniform(-0.05, 0.05), 0, 0, 0) if seed % 2 else (),
        road_slope_e=rng.normal() * 0.02 if seed % 4 == 1 else 0.0,
        road_slope_n=rng.normal() * 0.02 if seed % 4 == 1 else 0.0,
    )
    n = int(rng.integers(1, 60))
    d = rng.uniform(8, 150, n)
    a = np.radians(cam.heading_deg + rng.normal(0, 15, n))
    centres = np.c_[cam.east_m + d * np.sin(a), cam.north_m + d * np.cos(a)]
    psi = rng.uniform(0, 360, n)
    size = np.c_[rng.uniform(3, 12, n), rng.uniform(1.6, 2.6, n), rng.uniform(1.4, 4, n)]
    boxes = project_boxes(cam, centres, psi, size, lens=True)
    boxes = np.clip(np.nan_to_num(boxes, nan=10.0), 0, [w, h, w, h])  # some cut by the border
    return cam, boxes, psi, size


@pytest.mark.parametrize("seed", range(24))
def test_bitwise_camera_by_camera(seed: int) -> None:
    cam, boxes, psi, size = _scene(seed)
    moves = [("pitch_deg", 1e-3), ("roll_deg", 1e-3), ("heading_deg", 0.01), ("height_m", 1e-3)]
    moves += [("focal_px", 1.0), ("east_m", 1e-3)]
    cams = [cam, *(replace(cam, **{k: getattr(cam, k) + dv}) for k, dv in moves)]
    if cam.dist:
        cams.append(replace(cam, dist=(cam.dist[0] + 1e-3, *cam.dist[1:])))
    ideal = ideal_boxes(cam, boxes)
    ideals = [ideal if (c.focal_px, c.dist) == (cam.focal_px, cam.dist) else None for c in cams]
    got = footprint_centres_cameras(cams, boxes, psi, *size.T, ideal_px=ideals)
    assert got.shape == (len(cams), len(boxes), 2)
    assert np.isfinite(got).any()
    for c, i, g in zip(cams, ideals, got, strict=True):
        want = footprint_centres(c, boxes, psi, *size.T, ideal_px=i)
        np.testing.assert_array_equal(g, want)


def test_no_cameras() -> None:
    _cam, boxes, psi, size = _scene(0)
    assert footprint_centres_cameras([], boxes, psi, *size.T).shape == (0, len(boxes), 2)
