"""The solver's parameter packing, its analytic Jacobian, and recovery of a known camera."""

from __future__ import annotations

import numpy as np
import pytest

from roadsync.geometry.camera import PinholeCamera
from roadsync.sync.lsq_fit import NAMES, BoxData, FitSpace, _boxes_and_jacobian, fit_camera

CAM = PinholeCamera(1920, 1080, 1500.0, 270.0, 11.0, 0.8, 8.0, east_m=0.4, north_m=-0.3)
SPACE = FitSpace(
    1920, 1080, (True,) * 8, (300, 0, -15, 2, 240, -3, -3, -2), (8000, 60, 15, 40, 300, 3, 3, 2)
)


def _vehicles(n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    centre = np.stack([-rng.uniform(12, 90, n), rng.uniform(-9, 9, n)], axis=1)
    heading = rng.choice([90.0, 270.0], n) + rng.normal(0, 3, n)
    size = np.stack([rng.uniform(4, 5, n), rng.uniform(1.7, 2, n), rng.uniform(1.4, 1.7, n)], 1)
    speed = rng.uniform(3, 15, n)
    vel = np.stack([speed * np.sin(np.radians(heading)), speed * np.cos(np.radians(heading))], 1)
    return centre, heading, size, vel


def test_pack_unpack_round_trip() -> None:
    x = SPACE.pack(CAM, 0.25)
    cam, dt = SPACE.unpack(x, CAM, 0.0)
    assert np.allclose(SPACE.pack(cam, dt), x)
    assert dt == 0.25 and cam == CAM
    sub = FitSpace(
        1920, 1080, (True, True, False, True, True, False, False, False), SPACE.lower, SPACE.upper
    )
    x = sub.pack(CAM, 0.25)
    assert len(x) == 4
    cam, dt = sub.unpack(x + 1.0, CAM, 0.25)
    assert cam.roll_deg == CAM.roll_deg and cam.east_m == CAM.east_m and dt == 0.25
    assert cam.focal_px == CAM.focal_px + 1.0


def test_analytic_jacobian_matches_finite_differences() -> None:
    centre, heading, size, vel = _vehicles(30)
    _, jac = _boxes_and_jacobian(CAM, centre, heading, size, vel)
    assert jac is not None
    base = SPACE.pack_all(CAM, 0.0)
    for k, name in enumerate(NAMES):
        h = 1e-5 * max(1.0, abs(base[k]))

        def boxes(delta: float, k: int = k) -> np.ndarray:
            v = base.copy()
            v[k] += delta
            cam, dt = SPACE.unpack(v, CAM, 0.0)
            return _boxes_and_jacobian(cam, centre - vel * dt, heading, size)[0]

        fd = (boxes(h) - boxes(-h)) / (2 * h)
        assert np.allclose(fd, jac[:, :, k], rtol=1e-4, atol=1e-5), name


def test_recovers_a_known_camera_from_noisy_boxes() -> None:
    centre, heading, size, vel = _vehicles(400, seed=1)
    true_dt = 0.2
    boxes, _ = _boxes_and_jacobian(CAM, centre - vel * true_dt, heading, size)
    rng = np.random.default_rng(2)
    boxes = boxes + rng.normal(0, 1.0, boxes.shape)
    boxes[:20] += 60.0  # some wrong matches
    ok = np.isfinite(boxes).all(axis=1)
    data = BoxData(
        boxes[ok],
        centre[ok],
        vel[ok],
        heading[ok],
        size[ok],
        np.ones((ok.sum(), 4), bool),
        np.arange(ok.sum()).astype(str),
        np.full(ok.sum(), 1.0),
    )
    start = CAM.with_(
        focal_px=1700.0,
        pitch_deg=13.0,
        roll_deg=0.0,
        height_m=7.0,
        heading_deg=272.0,
        east_m=0.0,
        north_m=0.0,
    )
    fit = fit_camera(data, start, 0.0, SPACE, max_nfev=100)
    c = fit.camera
    assert c.focal_px == pytest.approx(CAM.focal_px, rel=0.01)
    assert c.pitch_deg == pytest.approx(CAM.pitch_deg, abs=0.05)
    assert c.roll_deg == pytest.approx(CAM.roll_deg, abs=0.05)
    assert c.height_m == pytest.approx(CAM.height_m, abs=0.05)
    assert c.heading_deg == pytest.approx(CAM.heading_deg, abs=0.05)
    assert fit.time_offset_s == pytest.approx(true_dt, abs=0.01)
    assert np.all(np.isfinite(np.diag(fit.covariance)))
