"""Scenes as a real tracker and real cameras make them: the real-tracker and
sparse-long-focus presets, parked vehicles, far fragments, id fragments, the detector's
box bias, false positives, degenerate rows, a tilted road, and their truth."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.geometry.boxes import project_boxes
from roadsync.geometry.geodesy import enu_from_geodetic
from roadsync.io import site as site_io
from roadsync.io import tracks as tracks_io
from roadsync.sim import (
    PRESETS,
    Scenario,
    ScenarioConfig,
    default_intersection,
    preset,
    real_tracker,
    simulate,
    sparse_long_focus,
    write_site,
)
from roadsync.sim.presets import A9_50MM, scaled_distortion
from roadsync.sim.sensors import _project_boxes, box_corners_enu
from roadsync.sim.truth_eval import (
    Truth,
    association_precision,
    localisation_errors,
    oracle_camera,
)


def _rows(scene: Scenario, cam_id: str) -> pd.DataFrame:
    """A camera's rows with their truth (vehicle_id, kind) and the true states."""
    spec = scene.config.camera(cam_id)
    rows = scene.camera_tracks[cam_id].copy()
    ids = scene.camera_ids[cam_id]
    rows["vehicle_id"], rows["kind"] = ids["vehicle_id"].to_numpy(), ids["kind"].to_numpy()
    rows["site_t"] = np.round(rows["timestamp"] - spec.clock_offset_s, 6)
    truth = scene.vehicles.drop(columns="kind").rename(columns={"timestamp": "site_t"})
    return rows.merge(truth, on=["site_t", "vehicle_id"], how="left", validate="m:1")


# ----------------------------------------------------------------------------- presets
def test_presets_are_registered_and_listed_by_the_cli(tmp_path: Path) -> None:
    assert {"real-tracker", "sparse-long-focus"} <= set(PRESETS)
    result = CliRunner().invoke(
        app,
        ["simulate", "--out", str(tmp_path), "--preset", "real-tracker", "--duration", "3"],
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "site.yaml").is_file() and (tmp_path / "cam-north.csv").is_file()


def test_real_tracker_preset() -> None:
    for seed in (0, 1):
        c = real_tracker(seed)
        assert 1.0 <= c.road_tilt_deg <= 2.0
        assert c.lidar.range_m <= 80.0 < c.max_camera_range_m
        assert c.parking.count >= 5 and len(c.far_roads) == 4
        for road in c.far_roads:  # beyond the LiDAR's reach, and in front of a camera
            assert math.hypot(road.east_m - c.lidar.east_m, road.north_m - c.lidar.north_m) > (
                c.lidar.range_m + 20.0
            )
        t = c.tracker
        assert t.degenerate_fraction == 0.005
        assert t.fragments and t.far_effects and t.false_positive_rate_hz > 0
        for cam in c.cameras:
            assert 0.96 <= cam.aspect <= 0.98 and -0.2 <= cam.dist[0] <= -0.1
            off = math.hypot(cam.cx - cam.width / 2, cam.cy - cam.height / 2)  # type: ignore[operator]
            assert 20.0 <= off <= 40.0
            assert cam.has_box_offset and not cam.lab_calibrated
            assert (cam.width, cam.height) == (1920, 1200)


def test_sparse_long_focus_preset() -> None:
    for seed in (0, 1, 2):
        c = sparse_long_focus(seed)
        (cam,) = c.cameras
        assert 4.0 <= cam.vfov_deg <= 8.0 and 5.0 <= cam.height_m <= 6.0
        assert cam.aspect == pytest.approx(A9_50MM.fx / A9_50MM.fy, abs=1e-6)
        assert (cam.cx, cam.cy) == pytest.approx((A9_50MM.cx, A9_50MM.cy), abs=1e-3)
        assert c.total_vehicles is not None and 10 <= c.total_vehicles <= 15
        # the top image row meets the road 230-280 m away; the LiDAR covers 30-150 m
        top = math.radians(cam.pitch_deg - cam.vfov_deg / 2)
        assert 220.0 < cam.height_m / math.tan(top) < 290.0
        reach = abs(c.lidar.north_m - cam.north_m) + c.lidar.range_m
        assert reach <= 160.0
        assert c.far_roads and c.tracker.far_fragment_rate_hz > 0


def test_a9_distortion_is_scaled_to_move_pixels_alike() -> None:
    # a point 500 px right and 300 px down of the principal point moves as with the A9 lens
    from roadsync.geometry.distortion import distort

    f_a9, f_new = math.sqrt(A9_50MM.fx * A9_50MM.fy), 9000.0
    d_new = scaled_distortion(A9_50MM.dist, f_a9, f_new)
    px = np.array([500.0, 300.0])
    moved_a9 = distort(px / f_a9, A9_50MM.dist) * f_a9 - px
    moved_new = distort(px / f_new, d_new) * f_new - px
    np.testing.assert_allclose(moved_new, moved_a9, atol=1e-9)
    assert 0.5 < np.hypot(*moved_a9) < 10.0  # mild: a few pixels


def test_sparse_long_focus_scene(sparse_scene: Scenario) -> None:
    v = sparse_scene.vehicles
    assert 10 <= v.loc[v["kind"] == "moving", "vehicle_id"].nunique() <= 15
    (spec,) = sparse_scene.config.cameras
    rows = _rows(sparse_scene, spec.id)
    veh = rows[rows["vehicle_id"] >= 0]
    dist = np.hypot(veh["east_m"] - spec.east_m, veh["north_m"] - spec.north_m)
    moving = (veh["kind"] == "moving").to_numpy()
    assert dist[moving].min() < 60.0 and dist[moving].max() > 180.0
    lidar = sparse_scene.config.lidar
    beyond = np.hypot(veh["east_m"] - lidar.east_m, veh["north_m"] - lidar.north_m) > lidar.range_m
    assert beyond.mean() > 0.1  # the camera sees beyond the LiDAR's coverage
    share = rows["kind"].value_counts(normalize=True)
    assert 0.3 < share["parked"] < 0.8  # a few parked vehicles make up much of the file
    assert share["far"] > 0.01 and share["false_positive"] > 0.0


# ----------------------------------------------------------------------------- world
def test_parked_vehicles_stand_all_scene(real_scene: Scenario) -> None:
    config, v = real_scene.config, real_scene.vehicles
    parked = v[v["kind"] == "parked"]
    n_steps = round(config.duration_s / config.dt_s) + 1
    assert parked["vehicle_id"].nunique() == config.parking.count
    per = parked.groupby("vehicle_id")
    assert (per.size() == n_steps).all()
    assert (per["east_m"].nunique() == 1).all() and (parked["speed_mps"] == 0).all()
    # off the lanes: farther from every lane centre line than half a lane plus half a car
    moving = v[v["kind"] == "moving"][["east_m", "north_m"]].to_numpy()
    for _, p in per.first().iterrows():
        gap = np.hypot(moving[:, 0] - p["east_m"], moving[:, 1] - p["north_m"]).min()
        assert gap > 1.5
        for cam in config.cameras:
            assert math.hypot(p["east_m"] - cam.east_m, p["north_m"] - cam.north_m) >= 8.0
    # the LiDAR reports exactly those within its range
    lidar = config.lidar
    first = per.first()
    within = np.hypot(first["east_m"] - lidar.east_m, first["north_m"] - lidar.north_m) <= (
        lidar.range_m
    )
    seen = set(real_scene.lidar_ids["vehicle_id"])
    assert {int(i) for i in first.index[within]} <= seen
    assert not {int(i) for i in first.index[~within]} & seen
    # and a camera sees some of them for (nearly) the whole scene
    longest = 0.0
    for ids in real_scene.camera_ids.values():
        rows = ids[ids["kind"] == "parked"]
        span = rows.groupby("vehicle_id")["timestamp"].agg(lambda s: s.max() - s.min())
        longest = max(longest, float(span.max()) if len(span) else 0.0)
    assert longest > 0.9 * config.duration_s


def test_far_fragments_lie_beyond_the_lidar(real_scene: Scenario) -> None:
    config = real_scene.config
    lidar = config.lidar
    far_seen, heights, ids_per_standing, durations = 0, [], [], []
    farthest = 0.0
    for spec in config.cameras:
        rows = _rows(real_scene, spec.id)
        veh = rows[rows["vehicle_id"] >= 0]
        farthest = max(
            farthest,
            float(np.hypot(veh["east_m"] - spec.east_m, veh["north_m"] - spec.north_m).max()),
        )
        far = rows[rows["kind"] == "far"]
        far_seen += len(far)
        assert (
            np.hypot(far["east_m"] - lidar.east_m, far["north_m"] - lidar.north_m) > lidar.range_m
        ).all()
        heights.append(far["y2"] - far["y1"])
        span = far.groupby("track_id")["timestamp"].agg(lambda s: s.max() - s.min())
        durations.append(span)
        standing = far[far["speed_mps"] == 0]
        ids_per_standing.append(standing.groupby("vehicle_id")["track_id"].nunique())
    assert far_seen > 500
    assert farthest > max(200.0, 2.5 * lidar.range_m)  # the camera sees far beyond the LiDAR
    assert np.median(np.concatenate(heights)) < 30.0  # boxes a few pixels tall
    assert np.median(np.concatenate(durations)) < 3.0  # short fragments
    many = pd.concat(ids_per_standing)
    assert many.max() >= 5  # one standing far vehicle under many ids


def test_id_fragmentation(real_scene: Scenario) -> None:
    clean = simulate(replace(default_intersection(0), duration_s=60.0))
    for cam_id, ids in real_scene.camera_ids.items():
        veh = ids[ids["kind"] == "moving"]
        # every track is one vehicle's (a fragment maps to its vehicle) ...
        assert (ids.groupby("track_id")["vehicle_id"].nunique() == 1).all()
        per_vehicle = veh.groupby("vehicle_id")["track_id"].nunique().mean()
        base = clean.camera_ids[cam_id].groupby("vehicle_id")["track_id"].nunique().mean()
        # ... and a vehicle has more tracks than a clean tracker gives it
        assert per_vehicle > base + 0.3, cam_id


def test_tilted_road_footprints_lie_on_the_plane(real_scene: Scenario) -> None:
    config, v = real_scene.config, real_scene.vehicles
    se, sn = config.road_slope_e, config.road_slope_n
    assert config.tilted and 1.0 <= config.road_tilt_deg <= 2.0
    np.testing.assert_allclose(v["up_m"], se * v["east_m"] + sn * v["north_m"], atol=1e-12)
    s = v.sample(2000, random_state=0)
    corners = box_corners_enu(
        *(s[c].to_numpy() for c in ("east_m", "north_m", "heading_deg")),
        *(s[c].to_numpy() for c in ("length_m", "width_m", "height_m")),
        se,
        sn,
    )
    bottom, top = corners[:, :4], corners[:, 4:]
    np.testing.assert_allclose(bottom[..., 2], se * bottom[..., 0] + sn * bottom[..., 1], atol=1e-9)
    normal = np.array([-se, -sn, 1.0]) / np.linalg.norm([-se, -sn, 1.0])
    rise = (top - bottom) @ normal  # square to the road: edges along its normal, of the height
    np.testing.assert_allclose(rise, np.repeat(s["height_m"].to_numpy()[:, None], 4, 1), atol=1e-9)
    fwd = corners[:, 0] - corners[:, 3]  # along the length, in the plane
    heading = np.degrees(np.arctan2(fwd[:, 0], fwd[:, 1])) % 360.0
    err = (heading - s["heading_deg"].to_numpy() + 180.0) % 360.0 - 180.0
    np.testing.assert_allclose(err, 0.0, atol=1e-9)
    for spec in config.cameras:  # each pole's height is above the road under it
        cam = config.true_camera(spec.id)
        assert cam.centre_enu[2] == pytest.approx(
            se * spec.east_m + sn * spec.north_m + spec.height_m
        )


def test_the_solver_projects_the_simulated_boxes(real_scene: Scenario) -> None:
    # the sync solver's model of a box on a tilted road, through the lens, against the
    # simulator's: within a fraction of a pixel (they agree on what a box is)
    config, v = real_scene.config, real_scene.vehicles
    s = v[(v["timestamp"] < 5.0) & (v["kind"] == "moving")]
    for spec in config.cameras:
        cam = config.true_camera(spec.id)
        sim_boxes, _, front = _project_boxes(s, cam)
        inside = front & (sim_boxes[:, 0] > 0) & (sim_boxes[:, 2] < spec.width)
        inside &= (sim_boxes[:, 1] > 0) & (sim_boxes[:, 3] < spec.height)
        sel = s[inside]
        solver = project_boxes(
            cam,
            sel[["east_m", "north_m"]].to_numpy(),
            sel["heading_deg"].to_numpy(),
            sel[["length_m", "width_m", "height_m"]].to_numpy(),
            lens=True,
        )
        assert np.abs(solver - sim_boxes[inside]).max() < 0.5, spec.id


def test_lidar_reports_the_road_height_as_an_option() -> None:
    base = replace(real_tracker(0), duration_s=10.0, origin_alt_m=480.0)
    with_alt = replace(base, lidar=replace(base.lidar, report_alt_m=True))
    a, b = simulate(base), simulate(with_alt)
    assert "alt_m" not in a.lidar_tracks.columns
    pd.testing.assert_frame_equal(a.lidar_tracks, b.lidar_tracks.drop(columns="alt_m"))
    lidar = b.lidar_tracks
    enu = enu_from_geodetic(lidar["lat"], lidar["lon"], base.origin_lat_deg, base.origin_lon_deg)
    design = np.column_stack([enu[:, 0], enu[:, 1], np.ones(len(lidar))])
    (se, sn, z0), *_ = np.linalg.lstsq(design, lidar["alt_m"].to_numpy(), rcond=None)
    assert se == pytest.approx(base.road_slope_e, abs=2e-3)
    assert sn == pytest.approx(base.road_slope_n, abs=2e-3)
    assert z0 == pytest.approx(480.0, abs=0.05)


def test_sparse_traffic_has_the_asked_number_of_vehicles() -> None:
    config = replace(default_intersection(0), total_vehicles=12, cameras=())
    v = simulate(config).vehicles
    assert v["vehicle_id"].nunique() == 12
    # every one of them drives through the scene (seen at some time in it)
    assert v.groupby("vehicle_id")["timestamp"].min().max() < config.duration_s
    with pytest.raises(ValueError, match="total_vehicles"):
        ScenarioConfig(total_vehicles=0)


# ----------------------------------------------------------------------------- camera rows
def test_box_offset_against_the_unbiased_projection(real_scene: Scenario) -> None:
    for spec in real_scene.config.cameras:
        cam = real_scene.config.true_camera(spec.id)
        rows = _rows(real_scene, spec.id)
        rows = rows[(rows["kind"] == "moving") & (rows["y2"] - rows["y1"] > 60)]
        true = project_boxes(
            cam,
            rows[["east_m", "north_m"]].to_numpy(),
            rows["heading_deg"].to_numpy(),
            rows[["length_m", "width_m", "height_m"]].to_numpy(),
            lens=True,
        )
        w, h = true[:, 2] - true[:, 0], true[:, 3] - true[:, 1]
        det = rows[["x1", "y1", "x2", "y2"]].to_numpy()
        margin = 0.5 * np.stack([w, h], 1).max(1)[:, None]  # not cut by the image border
        whole = ((true - margin > 0) & (true + margin < [spec.width, spec.height] * 2)).all(1)
        out = np.stack(
            [
                true[:, 0] - det[:, 0],
                true[:, 1] - det[:, 1],
                det[:, 2] - true[:, 2],
                det[:, 3] - true[:, 3],
            ],
            axis=1,
        ) / np.stack([w, h, w, h], axis=1)
        assert whole.sum() > 200, spec.id
        measured = np.median(out[whole], axis=0)
        np.testing.assert_allclose(measured, spec.box_offset_rel, atol=0.006, err_msg=spec.id)
        # 10-30 px on a box of the typical size (160 x 100 px)
        typical = np.abs(np.array(spec.box_offset_rel)) * [160.0, 100.0, 160.0, 100.0]
        assert 5.0 <= typical.max() <= 30.0 + 1e-6


def test_false_positives_are_no_vehicle(real_scene: Scenario) -> None:
    n_fp = 0
    for spec in real_scene.config.cameras:
        cam = real_scene.config.true_camera(spec.id)
        ids = real_scene.camera_ids[spec.id]
        tracks = real_scene.camera_tracks[spec.id]
        fp = (ids["kind"] == "false_positive").to_numpy()
        vehicle = (ids["vehicle_id"] >= 0).to_numpy()  # (a degenerate row may be either)
        assert not (fp & vehicle).any()
        assert (vehicle | (ids["kind"] == "degenerate").to_numpy())[~fp].all()
        assert not set(tracks["track_id"][fp]) & set(tracks["track_id"][vehicle])
        span = tracks[fp].groupby("track_id")["timestamp"].agg(lambda s: s.max() - s.min())
        assert (span <= real_scene.config.tracker.false_positive_s[1] + 1e-6).all()
        b = tracks[fp]
        x, y = ((b["x1"] + b["x2"]) / 2).to_numpy(), b["y2"].to_numpy()
        below = y > cam.horizon_row(x) - 5.0
        assert below.mean() > 0.9  # their bottoms below the horizon (box bias aside)
        n_fp += int(fp.sum())
    assert n_fp > 50


def test_degenerate_rows_at_their_fraction(real_site: Path) -> None:
    site = yaml.safe_load(real_site.read_text())
    for cam in site["cameras"]:
        df = pd.read_csv(real_site.parent / cam["tracks"])
        ids = pd.read_csv(real_site.parent / "truth" / f"{cam['id']}_ids.csv")
        bad = ((df["x2"] <= df["x1"]) | (df["y2"] <= df["y1"])).to_numpy()
        assert bad.sum() == round(0.005 * len(df))
        np.testing.assert_array_equal(bad, (ids["kind"] == "degenerate").to_numpy())
        good = df[~bad]
        assert ((good["x2"] - good["x1"]) >= 0.99).all() and (
            (good["y2"] - good["y1"]) >= 0.99
        ).all()


# ----------------------------------------------------------------------------- truth
def test_truth_files_are_complete(real_site: Path, real_scene: Scenario) -> None:
    truth = Truth(real_site.parent)
    meta = json.loads((real_site.parent / "truth" / "truth.json").read_text())
    assert meta["road_plane"]["slope_e"] == real_scene.config.road_slope_e
    assert meta["vehicles"]["by_kind"]["parked"] == real_scene.config.parking.count
    for spec in real_scene.config.cameras:
        t = meta["cameras"][spec.id]
        for key in (
            "aspect",
            "fx",
            "fy",
            "dist",
            "road_slope_e",
            "road_slope_n",
            "K",
            "box_offset_rel",
        ):
            assert key in t, key
        cam = real_scene.config.true_camera(spec.id)
        oracle = oracle_camera(truth, spec.id)
        assert oracle.aspect == spec.aspect and oracle.dist == cam.dist
        assert (oracle.road_slope_e, oracle.road_slope_n) == (cam.road_slope_e, cam.road_slope_n)
        np.testing.assert_allclose(oracle.pinhole().K, cam.K)
        np.testing.assert_allclose(oracle.pinhole().R, cam.R)
        assert oracle.fx == pytest.approx(t["fx"]) and oracle.fy == pytest.approx(t["fy"])
        ids = truth.camera_ids(spec.id)
        assert set(ids["kind"]) <= {"moving", "parked", "far", "false_positive", "degenerate"}
        counts = ids["kind"].value_counts().to_dict()
        assert counts == meta["vehicles"]["camera_rows_by_kind"][spec.id]
    v = pd.read_parquet(real_site.parent / "truth" / "vehicles.parquet")
    assert {"kind", "up_m"} <= set(v.columns)


def test_oracle_errors_leave_out_false_positives_and_degenerate_rows(real_site: Path) -> None:
    truth = Truth(real_site.parent)
    cam_id = "cam-west"
    ids = truth.camera_ids(cam_id)
    e = localisation_errors(truth, oracle_camera(truth, cam_id), max_dist_m=None)
    usable = ((ids["vehicle_id"] >= 0) & (ids["kind"] != "degenerate")).sum()
    assert 0 < e["n"] <= usable
    assert np.isfinite(e["rmse_m"])
    # with the detector's bias taken out, what remains is the localiser's own error
    u = localisation_errors(truth, oracle_camera(truth, cam_id), unbiased_boxes=True)
    assert u["rmse_m"] < localisation_errors(truth, oracle_camera(truth, cam_id))["rmse_m"]
    # a pair on a false positive's track is a wrong one
    fp_track = ids.loc[ids["kind"] == "false_positive", "track_id"].iloc[0]
    lidar_track = str(truth.lidar_ids["track_id"].iloc[0])
    r = association_precision(truth, cam_id, {fp_track: f"lidar-1:{lidar_track}"})
    assert r["correct"] == 0 and r["false_positive_pairs"] == 1 and r["precision"] == 0.0


def test_site_stays_in_the_contract(real_site: Path, tmp_path: Path) -> None:
    site = site_io.load_site(real_site)
    assert all(c.intrinsics is None for c in site.cameras)
    data = yaml.safe_load(real_site.read_text())
    for cam in data["cameras"]:
        assert set(cam["initial"]) == {
            "height_m",
            "pitch_deg",
            "roll_deg",
            "vfov_deg",
            "heading_deg",
        }
    ref = tracks_io.read_reference_tracks(real_site.parent / "lidar-1.csv")
    assert len(ref) > 1000
    cam_df = pd.read_csv(real_site.parent / "cam-north.csv")
    assert list(cam_df.columns) == [
        "timestamp",
        "track_id",
        "x1",
        "y1",
        "x2",
        "y2",
        "score",
        "class",
    ]
    assert set(cam_df["class"]) <= {"car", "truck", "bus"}  # the detector's own classes
    # a camera with a lab calibration gets the true intrinsics block
    config = replace(real_tracker(0), duration_s=2.0)
    cams = tuple(replace(c, lab_calibrated=(c.id == "cam-east")) for c in config.cameras)
    config = replace(config, cameras=cams)
    path = write_site(simulate(config), tmp_path)
    loaded = {c.id: c for c in site_io.load_site(path).cameras}
    k = loaded["cam-east"].intrinsics
    assert k is not None and loaded["cam-north"].intrinsics is None
    cam = config.true_camera("cam-east")
    assert (k.fx, k.fy, k.cx, k.cy) == pytest.approx((cam.fx, cam.fy, cam.cx, cam.cy), abs=1e-3)
    assert k.dist == pytest.approx(list(cam.dist))


def test_clean_presets_have_every_option_off() -> None:
    for name in ("default", "rotated", "clock-offset", "highway", "long-focus"):
        c = preset(name, 0)
        assert not c.tilted and c.parking.count == 0 and not c.far_roads
        assert c.tracker == type(c.tracker)() and c.total_vehicles is None
        assert not c.lidar.report_alt_m
        for cam in c.cameras:
            assert cam.aspect == 1.0 and cam.cx is None and not cam.dist
            assert not cam.has_box_offset and not cam.lab_calibrated


def test_same_seed_same_real_scene() -> None:
    config = replace(real_tracker(3), duration_s=8.0)
    a, b = simulate(config), simulate(config)
    pd.testing.assert_frame_equal(a.vehicles, b.vehicles)
    for cam in a.camera_tracks:
        pd.testing.assert_frame_equal(a.camera_tracks[cam], b.camera_tracks[cam])
        pd.testing.assert_frame_equal(a.camera_ids[cam], b.camera_ids[cam])
