"""PinholeCamera: project / back-project round trips, conventions, OpenCV K R t."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roadsync.geometry.camera import (
    PinholeCamera,
    focal_from_vfov,
    hfov_from_vfov,
    rotation_enu_to_cam,
    vfov_from_focal,
)

POSES = [
    (0.0, 10.0, 0.0),
    (90.0, 15.0, 3.0),
    (213.0, 25.0, -7.5),
    (300.0, 5.0, 12.0),
    (45.0, 60.0, 1.0),
]


def _camera(heading: float, pitch: float, roll: float, **kw: float) -> PinholeCamera:
    return PinholeCamera(
        width=1920,
        height=1080,
        focal_px=1200.0,
        heading_deg=heading,
        pitch_deg=pitch,
        roll_deg=roll,
        height_m=kw.pop("height_m", 8.0),
        **kw,
    )


def _ground_points_in_view(cam: PinholeCamera, n: int, rng: np.random.Generator) -> np.ndarray:
    """Random road points that the camera sees (back-projected from random pixels below the
    horizon, then re-drawn as ground points)."""
    u = rng.uniform(0, cam.width, n)
    top = np.maximum(np.nanmax(cam.horizon_row(np.array([0.0, cam.width]))) + 20.0, 0.0)
    v = rng.uniform(top, cam.height, n)
    g = cam.ground_from_pixel(np.stack([u, v], -1))
    assert np.isfinite(g).all()
    return g


@pytest.mark.parametrize(("heading", "pitch", "roll"), POSES)
def test_project_ground_round_trip(heading: float, pitch: float, roll: float) -> None:
    rng = np.random.default_rng(int(heading))
    cam = _camera(heading, pitch, roll, east_m=3.0, north_m=-2.0)
    ground = _ground_points_in_view(cam, 500, rng)
    np.testing.assert_allclose(ground[:, 2], 0.0, atol=1e-9)
    uv = cam.project(ground)
    back = cam.ground_from_pixel(uv)
    np.testing.assert_allclose(back, ground, atol=1e-6)
    np.testing.assert_allclose(cam.project(back), uv, atol=1e-6)


@pytest.mark.parametrize(("heading", "pitch", "roll"), POSES)
def test_pixel_ground_pixel_round_trip(heading: float, pitch: float, roll: float) -> None:
    cam = _camera(heading, pitch, roll)
    rng = np.random.default_rng(1)
    g = _ground_points_in_view(cam, 200, rng)
    uv = cam.project(g)
    np.testing.assert_allclose(cam.project(cam.ground_from_pixel(uv)), uv, atol=1e-6)


def test_round_trip_on_raised_plane() -> None:
    cam = _camera(30.0, 20.0, 2.0)
    pts = np.array([[1.0, 30.0, 1.5], [-4.0, 20.0, 1.5]])
    np.testing.assert_allclose(
        cam.ground_from_pixel(cam.project(pts), ground_z_m=1.5), pts, atol=1e-6
    )


def test_shapes_batched_and_empty() -> None:
    cam = _camera(10.0, 12.0, 1.0)
    assert cam.project(np.zeros((0, 3))).shape == (0, 2)
    assert cam.ground_from_pixel(np.zeros((0, 2))).shape == (0, 3)
    assert cam.project([3.0, 40.0, 0.0]).shape == (2,)
    assert cam.ground_from_pixel([960.0, 900.0]).shape == (3,)
    rng = np.random.default_rng(3)
    uv = np.stack([rng.uniform(0, 1920, (4, 5)), rng.uniform(700, 1080, (4, 5))], -1)
    g = cam.ground_from_pixel(uv)
    assert g.shape == (4, 5, 3)
    # a batch gives the same answer as one point at a time
    np.testing.assert_allclose(g[2, 3], cam.ground_from_pixel(uv[2, 3]))
    assert cam.project(g).shape == (4, 5, 2)
    assert cam.rays_enu(uv).shape == (4, 5, 3)
    np.testing.assert_allclose(cam.project(g), uv, atol=1e-6)


@pytest.mark.parametrize(
    ("func", "bad"),
    [("project", np.zeros((4, 2))), ("ground_from_pixel", np.zeros((4, 3))), ("project", 1.0)],
)
def test_wrong_last_axis_is_refused(func: str, bad: np.ndarray) -> None:
    cam = _camera(0.0, 10.0, 0.0)
    with pytest.raises(ValueError, match="expected shape"):
        getattr(cam, func)(bad)


def test_nan_above_horizon_and_behind_camera() -> None:
    cam = _camera(0.0, 10.0, 0.0)  # looks north, 10 deg down
    horizon = float(cam.horizon_row(960.0))
    g = cam.ground_from_pixel([[960.0, horizon - 50.0], [960.0, horizon + 50.0], [960.0, 0.0]])
    assert np.isnan(g[0]).all() and np.isnan(g[2]).all()
    assert np.isfinite(g[1]).all()
    # points behind the camera (south of it) have no pixel
    uv = cam.project([[0.0, -20.0, 0.0], [0.0, 20.0, 0.0]])
    assert np.isnan(uv[0]).all()
    assert np.isfinite(uv[1]).all()


@pytest.mark.parametrize(("heading", "pitch", "roll"), POSES)
def test_rotation_orthonormal(heading: float, pitch: float, roll: float) -> None:
    r = rotation_enu_to_cam(heading, pitch, roll)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


def test_heading_east_sees_point_at_principal_point() -> None:
    # level camera looking east (heading 90), 8 m up; a point 10 m east at its height
    cam = PinholeCamera(
        width=1920, height=1080, focal_px=1000.0, heading_deg=90.0, pitch_deg=0.0, height_m=8.0
    )
    np.testing.assert_allclose(cam.project([10.0, 0.0, 8.0]), [960.0, 540.0], atol=1e-9)
    # 1 m north of that point is to the LEFT (u smaller): f * 1 / 10 = 100 px
    np.testing.assert_allclose(cam.project([10.0, 1.0, 8.0]), [860.0, 540.0], atol=1e-9)
    # 1 m lower is below the centre (v larger)
    np.testing.assert_allclose(cam.project([10.0, 0.0, 7.0]), [960.0, 640.0], atol=1e-9)
    # the road straight ahead: pitch 45 deg, 8 m up -> the principal point hits 8 m east
    cam45 = cam.with_(pitch_deg=45.0)
    np.testing.assert_allclose(cam45.ground_from_pixel([960.0, 540.0]), [8.0, 0.0, 0.0], atol=1e-9)


def test_positive_pitch_puts_horizon_above_centre() -> None:
    cam = PinholeCamera(width=1920, height=1080, focal_px=1000.0, heading_deg=0.0, pitch_deg=10.0)
    h = float(cam.horizon_row(960.0))
    assert h < cam.cy
    # hand-worked: the horizon is f tan(pitch) above the principal point
    assert h == pytest.approx(540.0 - 1000.0 * math.tan(math.radians(10.0)), abs=1e-9)
    assert float(cam.with_(pitch_deg=0.0).horizon_row(960.0)) == pytest.approx(540.0)


def test_positive_roll_lowers_right_end_of_horizon() -> None:
    cam = PinholeCamera(
        width=1920, height=1080, focal_px=1000.0, heading_deg=0.0, pitch_deg=10.0, roll_deg=5.0
    )
    left, right = cam.horizon_row(np.array([0.0, 1920.0]))
    assert right > left  # rows grow downwards: the right end is lower
    # image rotated clockwise by the roll: slope = tan(roll)
    assert (right - left) / 1920.0 == pytest.approx(math.tan(math.radians(5.0)), rel=1e-9)
    left_n, right_n = cam.with_(roll_deg=-5.0).horizon_row(np.array([0.0, 1920.0]))
    assert right_n < left_n


def test_focal_vfov_reference_and_round_trip() -> None:
    # f = h / (2 tan(vfov/2)): h = 1080, vfov = 90 -> 540
    assert float(focal_from_vfov(90.0, 1080)) == pytest.approx(540.0)
    assert float(focal_from_vfov(60.0, 1000)) == pytest.approx(500.0 / math.tan(math.pi / 6))
    vfov = np.array([10.0, 35.0, 60.0, 120.0])
    np.testing.assert_allclose(vfov_from_focal(focal_from_vfov(vfov, 1080), 1080), vfov, rtol=1e-12)
    f = np.array([300.0, 1710.2, 5000.0])
    np.testing.assert_allclose(focal_from_vfov(vfov_from_focal(f, 720), 720), f, rtol=1e-12)
    cam = PinholeCamera(width=1920, height=1080, focal_px=540.0, heading_deg=0.0, pitch_deg=5.0)
    assert cam.vfov_deg == pytest.approx(90.0)


def test_hfov() -> None:
    assert float(hfov_from_vfov(40.0, 1000, 1000)) == pytest.approx(40.0)
    # 16:9 with vfov 90: tan(h/2) = 16/9
    assert float(hfov_from_vfov(90.0, 1920, 1080)) == pytest.approx(
        2 * math.degrees(math.atan(16 / 9))
    )
    cam = PinholeCamera(width=1920, height=1080, focal_px=800.0, heading_deg=0.0, pitch_deg=5.0)
    assert cam.hfov_deg == pytest.approx(2 * math.degrees(math.atan(960 / 800)))


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"focal_px": -100.0}, "focal_px"),
        ({"focal_px": 0.0}, "focal_px"),
        ({"height_m": 0.0}, "height_m"),
        ({"height_m": -2.0}, "height_m"),
        ({"pitch_deg": float("nan")}, "pitch_deg"),
        ({"heading_deg": float("inf")}, "heading_deg"),
        ({"focal_px": float("nan")}, "focal_px"),
        ({"pitch_deg": 90.0}, "pitch_deg"),
        ({"width": 0}, "width"),
    ],
)
def test_bad_arguments_are_refused(changes: dict[str, float], name: str) -> None:
    kw: dict[str, float] = {
        "width": 1920,
        "height": 1080,
        "focal_px": 1000.0,
        "heading_deg": 0.0,
        "pitch_deg": 10.0,
        "height_m": 8.0,
    }
    kw.update(changes)
    with pytest.raises(ValueError, match=name):
        PinholeCamera(**kw)  # type: ignore[arg-type]


@pytest.mark.parametrize(("heading", "pitch", "roll"), POSES)
def test_opencv_k_r_t_reproduce_project(heading: float, pitch: float, roll: float) -> None:
    cam = _camera(heading, pitch, roll, east_m=1.5, north_m=-4.0, cx=950.0, cy=530.0)
    rng = np.random.default_rng(7)
    pts = _ground_points_in_view(cam, 100, rng) + np.array([0.0, 0.0, 1.0])
    x_cam = pts @ cam.R.T + cam.t  # x_cam = R x + t
    assert (x_cam[:, 2] > 0).all()
    uvw = x_cam @ cam.K.T
    uv = uvw[:, :2] / uvw[:, 2:3]
    np.testing.assert_allclose(uv, cam.project(pts), atol=1e-8)
    np.testing.assert_array_equal(cam.K[2], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(cam.K[:2, 2], [950.0, 530.0])


def test_camera_fields_are_plain_floats_so_that_a_camera_is_a_cache_key() -> None:
    """A camera built from numpy values (``focal_from_vfov`` gives a 0-d array) hashes
    and compares as the same camera of plain floats (the lens's bow and a solve's
    footprints are cached per camera)."""
    as_array = PinholeCamera(
        1920, 1080, np.asarray(1000.0), np.float64(90.0), 10, cx=np.asarray(950.0),
        dist=(-0.3, 0.1, 0.0, 0.0),
    )  # fmt: skip
    plain = PinholeCamera(1920, 1080, 1000.0, 90.0, 10.0, cx=950.0, dist=(-0.3, 0.1, 0.0, 0.0))
    assert as_array == plain and hash(as_array) == hash(plain)
    assert all(type(getattr(as_array, f)) is float for f in ("focal_px", "pitch_deg", "cx", "cy"))


def test_boxes_in_ideal_pixels_and_through_the_lens_from_one_projection() -> None:
    """``project_boxes_both`` is ``project_boxes`` without and with the lens, exactly
    (a tilted road, a lens, corners behind the camera included)."""
    from roadsync.geometry.boxes import project_boxes, project_boxes_both

    cam = PinholeCamera(
        1920, 1200, 1300.0, 290.0, 25.0, -0.8, 8.4, cx=946.0, cy=622.0, aspect=0.98,
        dist=(-0.2, 0.05, 0.001, -0.001, 0.0), road_slope_e=-0.02, road_slope_n=0.01,
    )  # fmt: skip
    rng = np.random.default_rng(4)
    n = 200
    ang = np.radians(290.0 + rng.uniform(-40, 40, n))
    r = rng.uniform(-2.0, 120.0, n)  # some behind the camera
    centre = np.stack([r * np.sin(ang), r * np.cos(ang)], axis=1)
    heading = rng.uniform(0, 360, n)
    size = np.stack([rng.uniform(3, 12, n), rng.uniform(1.7, 2.6, n), rng.uniform(1.4, 4, n)], 1)
    ideal, lens = project_boxes_both(cam, centre, heading, size)
    assert np.array_equal(ideal, project_boxes(cam, centre, heading, size), equal_nan=True)
    assert np.array_equal(
        lens, project_boxes(cam, centre, heading, size, lens=True), equal_nan=True
    )
    assert np.isnan(ideal).any() and np.isfinite(lens).any() and not np.allclose(ideal, lens)
