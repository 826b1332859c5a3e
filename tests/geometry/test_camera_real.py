"""Real camera geometry: non-square pixels, an off-centre principal point, OpenCV lens
distortion and a tilted road, against OpenCV itself and by round trips."""

from __future__ import annotations

import numpy as np
import pytest

from roadsync.geometry.camera import (
    PinholeCamera,
    angles_from_rotation,
    ideal_boxes,
    rotation_enu_to_cam,
)
from roadsync.geometry.distortion import distort, undistort

# the s110 south1 camera of TUM Traffic: fx/fy 0.98, principal point 14 px and 22 px off
REAL = {
    "aspect": 1293.54 / 1320.17,
    "cx": 946.1,
    "cy": 622.0,
    "dist": (-0.17, 0.12, -0.0001, -0.0024, -0.03),
}


def _cam(**kw: object) -> PinholeCamera:
    base: dict[str, object] = {
        "width": 1920,
        "height": 1200,
        "focal_px": 1306.8,
        "heading_deg": 289.5,
        "pitch_deg": 29.9,
        "roll_deg": -0.8,
        "height_m": 8.4,
        "east_m": 0.7,
        "north_m": -0.4,
    }
    base.update(kw)
    return PinholeCamera(**base)  # type: ignore[arg-type]


def _ground_points(cam: PinholeCamera, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    uv = np.stack([rng.uniform(40, cam.width - 40, n), rng.uniform(500, cam.height - 40, n)], -1)
    g = cam.ground_from_pixel(uv)
    assert np.isfinite(g).all()
    return g


def test_k_is_opencv_and_projection_matches_cv2() -> None:
    cv2 = pytest.importorskip("cv2")
    cam = _cam(**REAL)
    assert cam.K[0, 0] / cam.K[1, 1] == pytest.approx(REAL["aspect"])
    assert np.sqrt(cam.K[0, 0] * cam.K[1, 1]) == pytest.approx(1306.8)
    pts = _ground_points(cam, 300, 0) + np.array([0.0, 0.0, 1.2])  # roofs, off the road
    uv = cam.project(pts)
    rvec, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.projectPoints(pts, rvec, cam.t, cam.K, np.array(cam.dist))
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)


def test_undistort_inverts_distort_and_matches_cv2() -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.7, 0.7, (500, 2))
    d = distort(xy, REAL["dist"])
    np.testing.assert_allclose(undistort(d, REAL["dist"]), xy, atol=1e-10)
    ref = cv2.undistortPoints(
        d.reshape(-1, 1, 2),
        np.eye(3),
        np.array(REAL["dist"]),
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15),
    )
    np.testing.assert_allclose(undistort(d, REAL["dist"]), ref.reshape(-1, 2), atol=1e-6)


@pytest.mark.parametrize("slope", [(0.0, 0.0), (0.021, -0.004), (-0.03, 0.02)])
def test_project_and_ground_round_trip_with_lens_and_tilted_road(
    slope: tuple[float, float],
) -> None:
    cam = _cam(**REAL, road_slope_e=slope[0], road_slope_n=slope[1])
    g = _ground_points(cam, 400, 2)
    np.testing.assert_allclose(g[:, 2], cam.road_z(g[:, 0], g[:, 1]), atol=1e-9)  # on the road
    uv = cam.project(g)
    np.testing.assert_allclose(cam.ground_from_pixel(uv), g, atol=1e-6)


def test_road_frame_is_the_same_camera() -> None:
    """The tilted-road camera and its level road-frame twin see every point alike."""
    cam = _cam(aspect=0.97, cx=930.0, road_slope_e=0.021, road_slope_n=-0.004)
    level, q = cam.road_frame()
    assert not level.tilted
    np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(q @ cam.road_normal, [0.0, 0.0, 1.0], atol=1e-12)
    pts = _ground_points(cam, 200, 3) + np.array([0.0, 0.0, 0.8])
    np.testing.assert_allclose(level.project(pts @ q.T), cam.project(pts), atol=1e-6)
    # its height is the perpendicular distance to the plane, a little below the vertical
    tilt = np.arccos(cam.road_normal[2])
    assert level.height_m == pytest.approx(cam.height_m * np.cos(tilt), rel=1e-9)


@pytest.mark.parametrize(("h", "p", "r"), [(0.0, 10.0, 0.0), (213.0, 25.0, -7.5), (300, 5, 12)])
def test_angles_from_rotation_inverts_rotation(h: float, p: float, r: float) -> None:
    back = angles_from_rotation(rotation_enu_to_cam(h, p, r))
    np.testing.assert_allclose(back, (h, p, r), atol=1e-9)


def test_ideal_boxes_move_each_edge_with_its_midpoint() -> None:
    cam = _cam(**REAL)
    boxes = np.array([[100.0, 700.0, 400.0, 900.0], [900.0, 500.0, 1000.0, 560.0]])
    ideal = ideal_boxes(cam, boxes)
    mid_left = cam.ideal_pixels(np.array([100.0, 800.0]))
    assert ideal[0, 0] == pytest.approx(mid_left[0])
    np.testing.assert_allclose(cam.distorted_pixels(cam.ideal_pixels(boxes[:, :2])), boxes[:, :2])
    # near the principal point the lens hardly moves anything
    np.testing.assert_allclose(ideal[1], boxes[1], atol=1.0)
    assert not np.allclose(ideal[0], boxes[0], atol=1.0)  # near the corner it does


def test_bad_lens_values_are_refused() -> None:
    with pytest.raises(ValueError, match="aspect"):
        _cam(aspect=0.0)
    with pytest.raises(ValueError, match="dist"):
        _cam(dist=(0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="road_slope"):
        _cam(road_slope_e=0.9)
