"""Footprint-aware localisation of boxes from known 3D vehicles."""

from __future__ import annotations

import numpy as np
import pandas as pd

from roadsync.geometry.boxes import project_boxes
from roadsync.geometry.camera import PinholeCamera
from roadsync.localize import bottom_centres, footprint_centres, track_headings
from roadsync.localize import footprint as localize_footprint
from roadsync.localize import vehicles as localize

CAM = PinholeCamera(1920, 1080, 1500.0, 0.0, 14.0, 0.6, 8.0)
LEVEL = PinholeCamera(1920, 1080, 1500.0, 0.0, 14.0, 0.0, 8.0)  # no roll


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


def _mixed_scene(n: int = 3000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    centre = np.stack([rng.uniform(-40, 40, n), rng.uniform(15, 60, n)], axis=1)
    heading = rng.uniform(0, 360, n)
    bus = rng.random(n)[:, None] < 0.5
    size = np.where(bus, [12.0, 2.55, 3.2], [4.6, 1.85, 1.55])
    return centre, heading, size


ROLLED = PinholeCamera(1920, 1080, 1500.0, 0.0, 14.0, -2.0, 8.0)


def test_footprint_is_exact_roll_included() -> None:
    # each box edge is one corner's projection: the closed form inverts it
    centre, heading, size = _mixed_scene()
    for cam in (LEVEL, CAM, ROLLED):
        boxes = project_boxes(cam, centre, heading, size)
        inside = (boxes[:, 0] > 0) & (boxes[:, 2] < 1920) & (boxes[:, 3] < 1080)
        assert inside.sum() > 1000
        est = footprint_centres(cam, boxes[inside], heading[inside], *size[inside].T)
        assert np.abs(est - centre[inside]).max() < 1e-6


def test_box_cut_by_the_image_side_is_placed_from_its_other_edge() -> None:
    centre, heading, size = _mixed_scene()
    for cam in (LEVEL, CAM, ROLLED):
        boxes = project_boxes(cam, centre, heading, size)
        below = boxes[:, 3] < 1080
        cut_left = below & (boxes[:, 0] < 0) & (boxes[:, 2] > 100)
        cut_right = below & (boxes[:, 2] > 1920) & (boxes[:, 0] < 1820)
        assert cut_left.sum() > 100 and cut_right.sum() > 100
        clipped = np.clip(boxes, 0.0, [1920, 1080, 1920, 1080])
        est = footprint_centres(cam, clipped, heading, *size.T)
        err = np.hypot(*(est - centre).T)
        for cut in (cut_left, cut_right):
            assert err[cut].max() < 1e-6
            # the clipped box's centre column is not the vehicle's: 2.5 m off on average
            naive = footprint_centres(
                cam, clipped[cut] + [-5000, 0, 5000, 0], heading[cut], *size[cut].T
            )
            assert np.sqrt(np.mean(np.hypot(*(naive - centre[cut]).T) ** 2)) > 1.0


def test_long_inputs_are_done_in_chunks_with_the_same_result(monkeypatch) -> None:
    centre, heading, size = _mixed_scene(500)
    boxes = project_boxes(CAM, centre, heading, size)
    whole = footprint_centres(CAM, boxes, heading, 4.6, 1.85, 1.55)  # scalar sizes
    monkeypatch.setattr(localize_footprint, "CHUNK_ROWS", 7)
    chunked = footprint_centres(CAM, boxes, heading, 4.6, 1.85, 1.55)
    np.testing.assert_array_equal(whole, chunked)


def test_a_vehicle_that_never_moves_takes_the_heading_of_its_lane() -> None:
    # three vehicles drive east along y = 30; a fourth stands in that lane all along
    t = np.arange(0.0, 10.0, 0.1)
    ids, times, pts = [], [], []
    for k in range(3):
        ids += [f"m{k}"] * len(t)
        times.append(t)
        pts.append(np.stack([-20.0 + 8.0 * t + 3.0 * k, np.full(len(t), 30.0 + 0.5 * k)], 1))
    ids += ["s"] * len(t)
    times.append(t)
    pts.append(np.stack([np.full(len(t), 12.0), np.full(len(t), 30.3)], 1))
    # and one alone on a road where nothing drives
    ids += ["far"] * len(t)
    times.append(t)
    pts.append(np.tile([200.0, 200.0], (len(t), 1)))
    ids_a, t_a, p_a = np.array(ids), np.concatenate(times), np.concatenate(pts)
    head = track_headings(ids_a, t_a, p_a, default_deg=0.0)
    standing = head[ids_a == "s"]
    assert np.allclose(np.abs(((standing - 90.0) + 90.0) % 180.0 - 90.0), 0.0, atol=2.0)
    assert np.allclose(head[ids_a == "far"], 0.0)  # nothing nearby: the default


def test_box_cut_at_the_bottom_takes_its_depth_from_its_width_when_height_is_unsure(
    monkeypatch,
) -> None:
    # a long lens on a low pole: near trucks are cut by the image bottom; their height
    # differs from the prior by 0.5 m, which misplaces the top-row estimate by metres
    cam = PinholeCamera(1920, 1080, 7600.0, 0.0, 3.2, 0.0, 5.3)
    n = 40
    centre = np.stack([np.linspace(-1.5, 1.5, n), np.linspace(30.0, 40.0, n)], axis=1)
    heading = np.where(np.arange(n) % 2 == 0, 0.0, 180.0) + np.linspace(-2.0, 2.0, n)
    true_size = np.tile([9.0, 2.5, 3.8], (n, 1))
    boxes = project_boxes(cam, centre, heading, true_size)
    assert (boxes[:, 3] > 1080).all() and (boxes[:, 0] > 0).all() and (boxes[:, 2] < 1920).all()
    cut = np.clip(boxes, 0.0, [1920, 1080, 1920, 1080])
    prior = (np.full(n, 9.0), np.full(n, 2.5), np.full(n, 3.3))
    truck_sd = (np.full(n, 2.0), np.full(n, 0.08), np.full(n, 0.4))

    def error(sd: tuple[np.ndarray, ...]) -> np.ndarray:
        return np.hypot(*(footprint_centres(cam, cut, heading, *prior, size_sd_m=sd) - centre).T)

    # the top row alone (a height the prior is sure of, a width it is not) is far off
    top_only = error((truck_sd[0], np.full(n, 5.0), np.full(n, 1e-3)))
    assert np.median(top_only) > 3.0
    # the class spreads, with headings of travel 3 degrees unsure: the width gets a share
    mixed = error(truck_sd)
    assert np.median(mixed) < 0.7 * np.median(top_only)
    # with headings known exactly the width, known to 3 %, decides
    monkeypatch.setattr(localize_footprint, "HEADING_SIGMA_DEG", 0.0)
    assert error(truck_sd).max() < 1.0


def test_weak_rows_are_bridged_from_their_own_track() -> None:
    from roadsync.localize import bridge_weak_rows

    t = np.round(np.arange(0.0, 6.0, 0.1), 6)
    true = np.stack([2.0 + 8.0 * t, 30.0 - 1.0 * t], axis=1)  # constant velocity
    ids = np.array(["a"] * len(t) + ["b"] * len(t))
    times = np.concatenate([t, t])
    pts = np.concatenate([true, true + np.array([100.0, 0.0])])
    reliable = np.ones(len(pts), bool)
    lead, gap, tail = (t < 0.75), (t > 2.0) & (t < 3.05), (t > 4.45)
    reliable[: len(t)] = ~(lead | gap | tail)
    noisy = pts.copy()
    noisy[~reliable] += 25.0  # what a box cut by the image bottom might give
    order = np.random.default_rng(0).permutation(len(pts))  # any row order
    out = np.empty_like(noisy)
    out[order] = bridge_weak_rows(ids[order], times[order], noisy[order], reliable[order])
    a = out[: len(t)]
    np.testing.assert_allclose(a[gap], true[gap], atol=1e-9)  # interpolated
    np.testing.assert_allclose(a[lead], true[lead], atol=1e-6)  # extrapolated back
    near_tail = tail & (t <= 4.45 + 1.0 - 0.05)
    np.testing.assert_allclose(a[near_tail], true[near_tail], atol=1e-6)
    far_tail = tail & (t > 4.45 + 1.05)  # beyond max_extrap_s: its own estimate
    assert far_tail.any()
    np.testing.assert_array_equal(a[far_tail], noisy[: len(t)][far_tail])
    np.testing.assert_array_equal(out[len(t) :], noisy[len(t) :])  # nothing to bridge


def test_truck_cut_by_the_bottom_is_placed_from_its_track() -> None:
    # a truck drives away from a long lens on a low pole; its first boxes are cut by the
    # image bottom and it is 0.5 m taller than the class prior
    cam = PinholeCamera(1920, 1080, 7600.0, 0.0, 3.2, -0.3, 5.3)
    t = np.round(np.arange(0.0, 4.0, 0.1), 6)
    centre = np.stack([np.full(len(t), 0.8), 32.0 + 15.0 * t], axis=1)
    heading = np.zeros(len(t))
    boxes = project_boxes(cam, centre, heading, np.tile([9.0, 2.5, 3.8], (len(t), 1)))
    cut = boxes[:, 3] > 1080
    assert 3 <= cut.sum() < len(t) - 10
    tracks = pd.DataFrame(
        {
            "timestamp": t,
            "track_id": "7",
            "class": "truck",
            **dict(
                zip(["x1", "y1", "x2", "y2"], np.clip(boxes, 0, [1920, 1080] * 2).T, strict=True)
            ),
        }
    )
    err = np.hypot(*(localize.track_footprints(cam, tracks) - centre).T)
    assert err[cut].max() < 0.5
    alone = footprint_centres(
        cam, tracks[["x1", "y1", "x2", "y2"]].to_numpy(), heading, 9.0, 2.5, 3.3
    )
    assert np.hypot(*(alone - centre).T)[cut].max() > 3.0  # what the box alone gives


def test_rolled_camera_far_side_below_the_tilted_horizon_is_placed() -> None:
    # with 4 degrees of roll the horizon tilts: this box is 42 px below it at its column,
    # though its row is above the horizon's row at the principal point
    cam = PinholeCamera(1920, 1080, 1000.0, 0.0, 5.0, 4.0, 4.0)
    centre = np.array([[-60.0, 100.0]])
    box = project_boxes(cam, centre, [0.0], np.array([[4.6, 1.85, 1.55]]))
    assert box[0, 3] < float(cam.horizon_row(cam.cx)) and box[0, 0] > 0
    est = footprint_centres(cam, box, [0.0], 4.6, 1.85, 1.55)
    np.testing.assert_allclose(est, centre, atol=1e-6)


def test_rolled_camera_box_above_the_tilted_horizon_is_nan() -> None:
    cam = PinholeCamera(1920, 1080, 1000.0, 0.0, 5.0, 4.0, 4.0)
    box = np.array([[1700.0, 475.8, 1750.0, 500.8]])
    assert box[0, 3] < float(cam.horizon_row(1725.0))
    assert np.isnan(footprint_centres(cam, box, [0.0], 4.6, 1.85, 1.55)).all()


def test_bus_taller_than_the_pole_cut_at_the_bottom_is_placed_from_its_width() -> None:
    cam = PinholeCamera(1920, 1080, 2500.0, 0.0, 3.0, 0.0, 3.0)  # a 3 m pole, a 3.2 m bus
    centre = np.array([[0.0, 14.0]])
    box = project_boxes(cam, centre, [0.0], np.array([[12.0, 2.55, 3.2]]))
    assert box[0, 3] > 1080 and box[0, 0] > 0 and box[0, 2] < 1920
    cut = np.clip(box, 0.0, [1920, 1080, 1920, 1080])
    est = footprint_centres(cam, cut, [0.0], 12.0, 2.55, 3.2)
    np.testing.assert_allclose(est, centre, atol=1e-6)


def test_many_cameras_in_one_pass_give_each_camera_its_own_footprints() -> None:
    """The coarse search's batch: the same boxes through several cameras (focal, aspect,
    principal point, pitch, roll, height, heading all differ), cut boxes included, as
    camera by camera; and no batch for a tilted road or a lens's refinement."""
    rng = np.random.default_rng(7)
    n = 300
    x1 = rng.uniform(-50, 1800, n)
    y1 = rng.uniform(300, 1000, n)
    boxes = np.stack([x1, y1, x1 + rng.uniform(30, 400, n), y1 + rng.uniform(20, 200, n)], 1)
    boxes[::7, 3] = 1080.0  # cut by the bottom
    boxes = np.clip(boxes, 0.0, [1920, 1080, 1920, 1080])
    size = (np.full(n, 4.6), np.full(n, 1.85), rng.uniform(1.4, 3.5, n))
    cams = [
        PinholeCamera(
            1920,
            1080,
            float(rng.uniform(900, 3000)),
            float(rng.uniform(0, 360)),
            float(rng.uniform(5, 30)),
            float(rng.normal(0, 2)),
            float(rng.uniform(5, 14)),
            cx=float(rng.uniform(900, 1020)),
            cy=float(rng.uniform(500, 580)),
            aspect=float(rng.uniform(0.95, 1.05)),
        )
        for _ in range(6)
    ]
    many = localize_footprint.footprint_centres_many(cams, boxes, *size, ideal_px=boxes)
    assert many is not None and many.shape == (6, n, 2)
    for cam, got in zip(cams, many, strict=True):
        one = footprint_centres(cam, boxes, cam.heading_deg, *size, ideal_px=boxes)
        assert np.allclose(got, one, rtol=0, atol=1e-9, equal_nan=True)
        assert np.array_equal(np.isnan(got), np.isnan(one)) and np.isfinite(one).mean() > 0.5
    tilted = cams[0].with_(road_slope_e=0.02)  # type: ignore[arg-type]
    lens = cams[0].with_(dist=(-0.3, 0.1, 0.0, 0.0))  # type: ignore[arg-type]
    for odd in (tilted, lens):
        assert (
            localize_footprint.footprint_centres_many([cams[1], odd], boxes, *size, ideal_px=boxes)
            is None
        )
