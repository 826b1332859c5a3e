"""Real-camera K in the simulator: boxes against OpenCV, and the lens's reach."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from roadsync.geometry.camera import PinholeCamera
from roadsync.sim import CameraSpec, ParkingSpec, TrackerSpec, real_tracker, simulate
from roadsync.sim.lens import check_lens, project_through_lens, radius_limit
from roadsync.sim.sensors import box_corners_enu


def _clean_real_k(duration_s: float = 4.0):  # type: ignore[no-untyped-def]
    """The real-tracker cameras (real K, distortion, tilted road) with an ideal tracker
    and no pixel noise or box bias: boxes are the lens's bounding boxes exactly."""
    config = real_tracker(0)
    cams = tuple(replace(c, box_offset_rel=(0.0, 0.0, 0.0, 0.0)) for c in config.cameras)
    return replace(
        config,
        duration_s=duration_s,
        cameras=cams,
        pixel_sigma_px=0.0,
        tracker=TrackerSpec(),
        parking=ParkingSpec(),
        far_roads=(),
    )


def test_boxes_are_the_bounding_boxes_of_opencv_projected_corners() -> None:
    config = _clean_real_k()
    scene = simulate(config)
    v = scene.vehicles.set_index(["timestamp", "vehicle_id"])
    checked = 0
    for spec in config.cameras:
        cam = config.true_camera(spec.id)
        assert cam.dist and cam.aspect != 1.0 and cam.tilted
        boxes = scene.camera_tracks[spec.id]
        ids = scene.camera_ids[spec.id]
        inner = (
            (boxes["x1"] > 5) & (boxes["y1"] > 5)
            & (boxes["x2"] < spec.width - 5) & (boxes["y2"] < spec.height - 5)
        ).to_numpy()  # fmt: skip
        keys = list(zip(ids["timestamp"][inner], ids["vehicle_id"][inner], strict=True))
        s = v.loc[keys]
        corners = box_corners_enu(
            *(s[c].to_numpy() for c in ("east_m", "north_m", "heading_deg")),
            *(s[c].to_numpy() for c in ("length_m", "width_m", "height_m")),
            config.road_slope_e,
            config.road_slope_n,
        )
        rvec, _ = cv2.Rodrigues(cam.R)
        uv, _ = cv2.projectPoints(
            corners.reshape(-1, 3), rvec, cam.t, cam.K, np.asarray(cam.dist, float)
        )
        uv = uv.reshape(-1, 8, 2)
        expected = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)
        got = boxes.loc[inner, ["x1", "y1", "x2", "y2"]].to_numpy()
        np.testing.assert_allclose(got, expected, atol=1e-6)
        checked += len(got)
    assert checked > 500


def test_the_truth_k_is_the_simulated_one() -> None:
    config = _clean_real_k()
    for spec in config.cameras:
        cam = config.true_camera(spec.id)
        assert cam.fx / cam.fy == pytest.approx(spec.aspect)
        assert 0.96 <= spec.aspect <= 0.98
        off = np.hypot(cam.cx - spec.width / 2, cam.cy - spec.height / 2)
        assert 20.0 <= off <= 40.0
        assert -0.2 <= cam.dist[0] <= -0.1


def test_without_distortion_the_lens_is_the_pinhole() -> None:
    cam = PinholeCamera(1920, 1080, 1400.0, 30.0, 10.0, 0.5, 8.0, cx=950.0, cy=560.0)
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-50, 50, 200), rng.uniform(-50, 50, 200), np.zeros(200)])
    np.testing.assert_array_equal(project_through_lens(cam, p), cam.project(p))
    # with distortion, inside the lens's reach: OpenCV's polynomial as it is
    lens = replace(cam, dist=(-0.15, 0.05, 0.0, 0.0, 0.0))
    d, side = rng.uniform(20.0, 80.0, 100), rng.uniform(-10.0, 10.0, 100)
    h = np.radians(30.0)
    ahead = np.column_stack(
        [d * np.sin(h) + side * np.cos(h), d * np.cos(h) - side * np.sin(h), np.zeros(100)]
    )
    np.testing.assert_allclose(project_through_lens(lens, ahead), lens.project(ahead), atol=1e-9)


def test_a_point_beyond_the_lens_stays_outside_the_image() -> None:
    # k1 = -0.2 alone turns back at r = 1 / sqrt(0.6) = 1.29 (52 deg off axis), at a
    # distorted radius of 0.86, beyond the image corner (0.79 with f = 1400 px)
    cam = PinholeCamera(1920, 1080, 1400.0, 0.0, 0.0, 0.0, 8.0, dist=(-0.2, 0.0, 0.0, 0.0))
    check_lens(cam)
    assert radius_limit(cam.dist) == pytest.approx(1.0 / np.sqrt(0.6), abs=0.02)
    side = np.array([[18.0, 10.0, 8.0]])  # level with the camera, x / z = 1.8 (61 deg right)
    # the bare polynomial would fold it into the image (1.8 (1 - 0.2 * 1.8^2) = 0.63);
    # the camera model gives such a point no pixel
    assert np.isnan(cam.project(side)).all()
    u_fold = 1400.0 * 1.8 * (1 - 0.2 * 1.8**2) + 960.0
    u_lens = project_through_lens(cam, side)[0, 0]
    assert u_fold < 1920  # folded back into the image
    assert u_lens > 1920


def test_a_lens_that_folds_inside_the_image_is_refused() -> None:
    good = {
        "id": "cam-a",
        "east_m": 0.0,
        "north_m": 0.0,
        "height_m": 8.0,
        "heading_deg": 0.0,
        "pitch_deg": 10.0,
        "focal_px": 900.0,
    }
    CameraSpec(**good, dist=(-0.2, 0.05, 0.0, 0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dist"):
        CameraSpec(**good, dist=(-0.6, 0.0, 0.0, 0.0, 0.0))  # type: ignore[arg-type]
    check_lens(PinholeCamera(1920, 1080, 900.0, 0.0, 10.0))  # no lens, nothing to check
