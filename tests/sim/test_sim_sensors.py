"""Sensors: box corners, occlusion, tracker ids, what each camera and the LiDAR report."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.geometry.geodesy import enu_from_geodetic
from roadsync.sim import Scenario
from roadsync.sim.sensors import _track_ids, box_corners_enu, occluded_fraction


def test_box_corners_by_hand() -> None:
    c = box_corners_enu(
        np.array([10.0]),
        np.array([5.0]),
        np.array([90.0]),
        np.array([4.0]),
        np.array([2.0]),
        np.array([1.5]),
    )
    assert c.shape == (1, 8, 3)
    # heading east: length along east, width along north
    np.testing.assert_allclose(c[0, :, 0].min(), 8.0)
    np.testing.assert_allclose(c[0, :, 0].max(), 12.0)
    np.testing.assert_allclose(c[0, :, 1].min(), 4.0)
    np.testing.assert_allclose(c[0, :, 1].max(), 6.0)
    assert sorted(set(c[0, :, 2])) == [0.0, 1.5]


def test_occluded_fraction_by_hand() -> None:
    boxes = np.array([[0.0, 0.0, 12.0, 12.0], [0.0, 0.0, 6.0, 12.0], [100.0, 0, 110, 10]])
    depth = np.array([20.0, 10.0, 5.0])
    occ = occluded_fraction(boxes, depth)
    np.testing.assert_allclose(occ, [0.5, 0.0, 0.0])
    # in different frames they do not hide each other
    np.testing.assert_allclose(occluded_fraction(boxes, depth, np.array([0, 1, 1])), 0.0)
    assert occluded_fraction(np.zeros((0, 4)), np.zeros(0)).shape == (0,)


def test_track_ids_split_on_gaps() -> None:
    vid = np.array([7, 7, 7, 3, 3])
    t = np.array([0.0, 0.1, 5.0, 0.2, 0.3])
    ids = _track_ids(vid, t, 1.0, 0.0, 1, np.random.default_rng(0))
    # vehicle 7 seen first (id 1), vehicle 3 next (id 2), vehicle 7 again after a gap (id 3)
    assert list(ids) == [1, 1, 3, 2, 2]


def _rows(scene: Scenario, cam_id: str) -> pd.DataFrame:
    """Camera rows joined to the true states at the same site time."""
    spec = scene.config.camera(cam_id)
    rows = scene.camera_tracks[cam_id].copy()
    rows["vehicle_id"] = scene.camera_ids[cam_id]["vehicle_id"].to_numpy()
    rows["site_t"] = np.round(rows["timestamp"] - spec.clock_offset_s, 6)
    truth = scene.vehicles.rename(columns={"timestamp": "site_t"})
    return rows.merge(truth, on=["site_t", "vehicle_id"], how="left", validate="1:1")


def test_boxes_are_inside_the_image(default_scene: Scenario) -> None:
    for spec in default_scene.config.cameras:
        df = default_scene.camera_tracks[spec.id]
        assert (df["x1"] < df["x2"]).all() and (df["y1"] < df["y2"]).all()
        assert df["x1"].min() >= 0 and df["x2"].max() <= spec.width
        assert df["y1"].min() >= 0 and df["y2"].max() <= spec.height
        assert df["score"].between(0, 1).all()


def test_footprint_centre_lands_in_its_box(default_scene: Scenario) -> None:
    for spec in default_scene.config.cameras:
        rows = _rows(default_scene, spec.id)
        assert rows["east_m"].notna().all()
        uv = spec.camera().project(
            np.stack([rows["east_m"], rows["north_m"], np.zeros(len(rows))], -1)
        )
        in_image = (
            (uv[:, 0] > 0) & (uv[:, 0] < spec.width) & (uv[:, 1] > 0) & (uv[:, 1] < spec.height)
        )
        m = 6.0
        inside = (
            (uv[:, 0] > rows["x1"] - m)
            & (uv[:, 0] < rows["x2"] + m)
            & (uv[:, 1] > rows["y1"] - m)
            & (uv[:, 1] < rows["y2"] + m)
        )
        assert inside[in_image].mean() > 0.99, spec.id
        # the bottom of the box is near the footprint's image row (bottom-centre heuristic)
        assert np.median(np.abs(rows["y2"] - uv[:, 1])[in_image]) < 60.0


def test_each_camera_sees_many_vehicles(default_scene: Scenario) -> None:
    for spec in default_scene.config.cameras:
        ids = default_scene.camera_ids[spec.id]
        assert ids["vehicle_id"].nunique() >= 20
        tracks = default_scene.camera_tracks[spec.id]["track_id"].nunique()
        assert ids["vehicle_id"].nunique() <= tracks < 3 * ids["vehicle_id"].nunique()


def test_queues_are_visible_in_front_of_each_camera(default_scene: Scenario) -> None:
    v = default_scene.vehicles
    for spec in default_scene.config.cameras:
        h = np.radians(spec.heading_deg)
        de, dn = v["east_m"] - spec.east_m, v["north_m"] - spec.north_m
        fwd = de * np.sin(h) + dn * np.cos(h)
        side = de * np.cos(h) - dn * np.sin(h)
        near = v[(v["speed_mps"] < 0.1) & (fwd > 0) & (fwd < 30) & (side.abs() < 15)]
        seen = default_scene.camera_ids[spec.id][["timestamp", "vehicle_id"]]
        seen = seen.assign(timestamp=np.round(seen["timestamp"] - spec.clock_offset_s, 6))
        both = near.merge(seen, on=["timestamp", "vehicle_id"])
        stopped_s = both.groupby("vehicle_id").size() * 0.1
        assert (stopped_s > 5.0).sum() >= 1, spec.id


def test_lidar_reports_noisy_truth(default_scene: Scenario) -> None:
    cfg = default_scene.config
    lidar, ids = default_scene.lidar_tracks, default_scene.lidar_ids
    assert not set(lidar["track_id"]) & set(default_scene.vehicles["vehicle_id"])
    assert ids["track_id"].is_unique
    df = lidar.merge(ids, on="track_id").merge(
        default_scene.vehicles[["timestamp", "vehicle_id", "east_m", "north_m"]],
        on=["timestamp", "vehicle_id"],
        validate="1:1",
    )
    enu = enu_from_geodetic(df["lat"], df["lon"], cfg.origin_lat_deg, cfg.origin_lon_deg)
    err = np.hypot(enu[:, 0] - df["east_m"], enu[:, 1] - df["north_m"])
    assert 0.05 < np.sqrt(np.mean(err**2)) < 0.4
    rng_m = np.hypot(df["east_m"] - cfg.lidar.east_m, df["north_m"] - cfg.lidar.north_m)
    assert rng_m.max() <= cfg.lidar.range_m
    assert len(df) == len(lidar)


def test_long_focus_camera_sees_far(long_focus_scene: Scenario) -> None:
    (spec,) = long_focus_scene.config.cameras
    assert spec.vfov_deg < 10.0
    rows = _rows(long_focus_scene, spec.id)
    dist = np.hypot(rows["east_m"] - spec.east_m, rows["north_m"] - spec.north_m)
    assert dist.min() > 30.0
    far = rows.loc[dist.between(50.0, 200.0), "vehicle_id"].nunique()
    assert far >= 20
    assert (dist > 150).any()


def test_clock_offset_shifts_camera_time() -> None:
    from dataclasses import replace

    from roadsync.sim import clock_offset_intersection, simulate

    scene = simulate(replace(clock_offset_intersection(0), duration_s=20.0))
    t = scene.camera_tracks["cam-north"]["timestamp"]
    assert t.min() == pytest.approx(0.3) and t.max() == pytest.approx(20.3)
    assert scene.camera_tracks["cam-east"]["timestamp"].min() == pytest.approx(0.0)
