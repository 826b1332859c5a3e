"""A georeferenced radar as the reference (``kind: radar``): it reports all the traffic it
sees (not a few probes), its reflections moved to the footprint centres, and a camera
synchronised against the ``radar-reference`` preset."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from roadsync.errors import InputError
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import load_site
from roadsync.io.tracks import read_reference_tracks
from roadsync.localize.priors import SIZE_PRIORS
from roadsync.sim import simulate, simulate_to
from roadsync.sim.presets import real_tracker
from roadsync.sim.radar import SensorSpec, _reflection, reference_radars
from roadsync.sim.truth_eval import Truth, association_precision, localisation_errors
from roadsync.sync import SyncConfig
from roadsync.sync.pipeline import load_reference, sync_camera
from roadsync.sync.reference_kind import (
    GRID_S,
    SURFACE_SCATTER_M,
    for_reference,
    resample_reference,
    surface_to_centre,
    surface_tracks_to_centres,
)

LAT0, LON0 = 30.0, 120.0


def _site(tmp: Path, entry: str) -> Path:
    p = tmp / "site.yaml"
    p.write_text(
        f"reference:\n{entry}"
        "cameras:\n  - id: c\n    lat: 30.0\n    lon: 120.0\n    width: 100\n    height: 100\n"
        "    tracks: c.csv\n",
        encoding="utf-8",
    )
    return p


def _tracks(n_tracks: int = 3, seconds: int = 20) -> pd.DataFrame:
    t = np.arange(0.0, seconds, 0.05)  # 20 Hz
    rows = []
    for k in range(n_tracks):
        rows.append(
            pd.DataFrame(
                {
                    "timestamp": t + 0.013 * k,
                    "track_id": str(k + 1),
                    "lat": LAT0 + (10.0 * t + 5.0 * k) / 110_850.0,
                    "lon": LON0 + 3.0 * k / 96_300.0,
                    "heading_deg": 0.0,
                    "speed_mps": 10.0,
                }
            )
        )
    return pd.concat(rows, ignore_index=True)


def test_a_radar_reports_all_the_traffic_it_sees(tmp_path: Path) -> None:
    ref, cfg = _tracks(), SyncConfig()
    entry = "  - id: r\n    tracks: r.csv\n    kind: {}\n"
    _, radar, prof = for_reference(load_site(_site(tmp_path, entry.format("radar"))), ref, cfg)
    assert prof is not None and prof.dense and not radar.reference_sparse
    # judged as a LiDAR's camera: five matched vehicles at least, ten for ok
    assert (radar.min_matched_tracks, radar.min_ok_tracks) == (5, 10)
    assert radar.reference_bias_sigma_m == 0.5  # the kind's noise, for the error model
    assert radar.gate_m > cfg.gate_m  # its noise widens the gates
    _, gnss, prof = for_reference(load_site(_site(tmp_path, entry.format("gnss"))), ref, cfg)
    assert prof is not None and not prof.dense and gnss.reference_sparse
    assert (gnss.min_matched_tracks, gnss.min_ok_tracks) == (2, 3)


def test_resampling_keeps_every_track_apart() -> None:
    ref = _tracks()
    both = resample_reference(ref, 20.0)
    # onto the 0.1 s grid (the 20 Hz fixes, offset by 13 ms a track, are not on it)
    assert np.allclose(both["timestamp"] / GRID_S, np.round(both["timestamp"] / GRID_S))
    assert len(both) < 0.6 * len(ref)
    for tid, g in ref.groupby("track_id"):
        alone = resample_reference(g.reset_index(drop=True), 20.0)
        mine = both[both["track_id"] == tid].reset_index(drop=True)
        pd.testing.assert_frame_equal(mine, alone)
    # a single fix is kept as it is
    one = resample_reference(pd.concat([ref, ref.iloc[[0]].assign(track_id="9")]), 20.0)
    assert (one["track_id"] == "9").sum() == 1


def _reflections(
    centre_en: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray
) -> pd.DataFrame:
    """The simulator's radar reflections (no jitter) of boxes seen from the origin."""
    spec = SensorSpec("r", "radar", 0.0, 0.0, 0.0, surface_jitter_m=0.0)
    obs = pd.DataFrame(
        {
            "east_m": centre_en[:, 0],
            "north_m": centre_en[:, 1],
            "heading_deg": heading,
            "box_length_m": length,
            "width_m": width,
        }
    )
    return _reflection(obs, spec, np.random.default_rng(0))


@pytest.mark.parametrize("given_size", [False, True])
def test_surface_points_moved_back_to_the_centre(given_size: bool) -> None:
    rng = np.random.default_rng(5)
    n = 400
    centre = rng.uniform(-80.0, 80.0, (n, 2))
    centre = centre[np.hypot(*centre.T) > 10.0]
    heading = rng.uniform(0.0, 360.0, len(centre))
    car = SIZE_PRIORS["car"]  # what the radar is taken to see where no size is given
    length = np.full(len(centre), car[0]) if not given_size else rng.uniform(4, 14, len(centre))
    width = np.full(len(centre), car[1]) if not given_size else rng.uniform(1.7, 2.6, len(centre))
    seen = _reflections(centre, heading, length, width)
    moved = np.hypot(*(seen[["east_m", "north_m"]].to_numpy() - centre).T)
    assert np.median(moved) > 1.0  # the reflection is not the centre
    plane = TangentPlane(LAT0, LON0)
    lat, lon = plane.geodetic(seen["east_m"].to_numpy(), seen["north_m"].to_numpy())
    ref = pd.DataFrame({"lat": lat, "lon": lon, "heading_deg": heading, "other": 7.0})
    if given_size:  # a radar tracker that reports each object's extent
        ref["length_m"], ref["width_m"] = length, width
    out = surface_to_centre(ref, LAT0, LON0)
    back = plane.enu(out["lat"].to_numpy(), out["lon"].to_numpy())
    assert (out["other"] == 7.0).all() and list(out.columns) == list(ref.columns)
    # in the box's frame: a face seen squarely reflects opposite the radar wherever the
    # centre lies along it, so along that face the centre is off by up to half its
    # length; seen across a corner (the radar beyond a face along both of the box's
    # axes, by more than a reflection strays), exact
    h = np.radians(heading)
    fwd, right = np.stack([np.sin(h), np.cos(h)], 1), np.stack([np.cos(h), -np.sin(h)], 1)
    err = back - centre
    el, ew = np.einsum("ij,ij->i", err, fwd), np.einsum("ij,ij->i", err, right)
    assert (np.abs(el) <= length / 2 + 1e-6).all() and (np.abs(ew) <= width / 2 + 1e-6).all()
    pl, pw = np.einsum("ij,ij->i", -centre, fwd), np.einsum("ij,ij->i", -centre, right)
    m = SURFACE_SCATTER_M
    corner = (np.abs(pl) > length / 2 + m) & (np.abs(pw) > width / 2 + m)
    assert corner.sum() > 50
    np.testing.assert_allclose(back[corner], centre[corner], atol=0.01)
    assert np.median(np.hypot(el, ew)) < 0.3 * np.median(moved)


def test_surface_points_need_the_radar_where_it_is(tmp_path: Path) -> None:
    bad = [
        "  - id: r\n    tracks: r.csv\n    kind: radar\n    reports: surface\n",
        "  - id: r\n    tracks: r.csv\n    kind: lidar\n    reports: surface\n"
        "    lat: 30.0\n    lon: 120.0\n",
        "  - id: r\n    tracks: r.csv\n    kind: radar\n    lat: 30.0\n",
    ]
    for entry in bad:
        with pytest.raises(InputError, match="reference"):
            load_site(_site(tmp_path, entry))
    ok = "  - id: r\n    tracks: r.csv\n    kind: radar\n    reports: surface\n"
    site = load_site(_site(tmp_path, ok + "    lat: 30.0\n    lon: 120.0\n"))
    assert site.reference[0].reports == "surface" and site.reference[0].lat == 30.0


@pytest.fixture(scope="module")
def radar_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_to(
        tmp_path_factory.mktemp("radar-ref"), preset="radar-reference", seed=0, duration_s=90.0
    )


def test_the_preset_writes_each_radar_as_a_reference(radar_site: Path) -> None:
    site = load_site(radar_site)
    truth = Truth(radar_site.parent)
    assert [r.kind for r in site.reference] == ["radar"] * 4
    assert all(r.reports == "surface" for r in site.reference)
    radars = truth.meta["reference_radars"]
    ids = []
    for r in site.reference:
        assert (r.lat, r.lon) == pytest.approx((radars[r.id]["lat"], radars[r.id]["lon"]))
        df = pd.read_csv(site.path(r.tracks), dtype={"track_id": str})
        assert {"timestamp", "track_id", "lat", "lon", "heading_deg", "speed_mps"} <= set(df)
        ids += list(df["track_id"].unique())
    assert len(ids) == len(set(ids))  # unique over the radars
    lidar_ids = truth.lidar_ids
    assert set(ids) == set(lidar_ids["track_id"])
    assert (lidar_ids["vehicle_id"] == -1).any()  # ghosts, no vehicle


def test_a_radar_reference_never_reports_parked_cars() -> None:
    config = real_tracker(0)  # parked cars beside the approaches
    config = replace(config, duration_s=30.0, reference_radars=reference_radars(0, config.cameras))
    scenario = simulate(config)
    parked = set(scenario.vehicles.loc[scenario.vehicles["kind"] == "parked", "vehicle_id"])
    seen = set(scenario.lidar_ids["vehicle_id"])
    assert parked and len(seen) > 20 and not parked & seen
    assert set(scenario.lidar_tracks["sensor"]) == {r.id for r in config.reference_radars}


@pytest.mark.slow
def test_camera_against_radars_with_their_reflections_moved(radar_site: Path) -> None:
    """Against the radars' reflections, moved to the centres with the radars' positions,
    a camera is placed better than with the reflections taken as centres (measured in
    bench_radar_reference.py), and its matches are right."""
    site = load_site(radar_site)
    truth = Truth(radar_site.parent)
    entry = next(c for c in site.cameras if c.id == "cam-east")
    out = sync_camera(site, entry, load_reference(site), SyncConfig())
    assert out.camera is not None
    # never ok: the radars' common error is declared, not measured
    assert out.status == "degraded"
    assert any("common to all its vehicles" in r for r in out.fit["reasons"])
    e = localisation_errors(truth, out.camera, max_dist_m=60.0)
    # the predicted 90 % bound covers (the radars' common error in it)
    unc = out.fit["uncertainty"]
    bound = np.interp(e["distance_m"], unc["distance_m"], unc["p90_m"])
    assert np.mean(e["errors_m"] <= bound) >= 0.8
    pairs = out.diagnostics["pairs"]
    assert association_precision(truth, entry.id, pairs)["precision"] >= 0.9
    assert out.fit["matched_tracks"] >= 10

    doc = yaml.safe_load(radar_site.read_text(encoding="utf-8"))
    for r in doc["reference"]:
        for k in ("reports", "lat", "lon"):
            r.pop(k)
    plain = radar_site.parent / "site-points-as-centres.yaml"
    plain.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    as_centres = load_site(plain)
    centre_entry = next(c for c in as_centres.cameras if c.id == "cam-east")
    other = sync_camera(as_centres, centre_entry, load_reference(as_centres), SyncConfig())
    assert other.camera is not None
    e_plain = localisation_errors(truth, other.camera, max_dist_m=60.0)
    assert e["rmse_m"] < 0.8 * e_plain["rmse_m"]
    assert e["rmse_m"] < 1.5


def test_a_radar_file_is_moved_as_read(tmp_path: Path) -> None:
    """``reports: surface``: load_reference moves each radar's points (not the site's
    other entries'), rows in the file's order; a track that never moves has no heading and
    moves straight away from the radar."""
    plane = TangentPlane(LAT0, LON0)
    t = np.arange(0.0, 5.0, 0.5)
    # a car driving north 40 m east of the radar, and one standing 30 m north of it
    en_drive = np.stack([np.full(len(t), 40.0), 10.0 * t - 20.0], 1)
    en_stand = np.stack([np.zeros(len(t)), np.full(len(t), 30.0)], 1)
    rows = []
    for tid, en, speed in (("1", en_drive, 10.0), ("2", en_stand, 0.1)):
        lat, lon = plane.geodetic(en[:, 0], en[:, 1])
        rows.append(
            pd.DataFrame({"timestamp": t, "track_id": tid, "lat": lat, "lon": lon,
                          "heading_deg": 0.0 if speed > 1 else 123.0, "speed_mps": speed})
        )  # fmt: skip
    df = pd.concat(rows).sort_values("timestamp", kind="stable")  # not in track order
    df.to_csv(tmp_path / "radar.csv", index=False)
    df.to_csv(tmp_path / "lidar.csv", index=False)
    entries = (
        "  - id: radar\n    tracks: radar.csv\n    kind: radar\n    reports: surface\n"
        f"    lat: {LAT0}\n    lon: {LON0}\n"
        "  - id: lidar\n    tracks: lidar.csv\n"
    )
    ref = load_reference(load_site(_site(tmp_path, entries)))
    radar = ref[ref["track_id"].str.startswith("radar:")]
    lidar = ref[ref["track_id"].str.startswith("lidar:")]
    # the same rows in the same order as the reader gives them, only the radar's moved
    np.testing.assert_array_equal(radar["timestamp"], lidar["timestamp"])
    as_read = read_reference_tracks(tmp_path / "lidar.csv")
    np.testing.assert_allclose(lidar[["lat", "lon"]], as_read[["lat", "lon"]])
    got = plane.enu(radar["lat"].to_numpy(), radar["lon"].to_numpy())
    seen = plane.enu(lidar["lat"].to_numpy(), lidar["lon"].to_numpy())
    drive = (radar["track_id"] == "radar:1").to_numpy()
    car = SIZE_PRIORS["car"]
    # seen from the west, the driving car's left side faces the radar: its centre lies
    # half a car's width further east
    np.testing.assert_allclose(got[drive, 0] - seen[drive, 0], car[1] / 2, atol=1e-6)
    # the standing one moves north, away from the radar, by half a car's mean extent
    d = got[~drive] - seen[~drive]
    np.testing.assert_allclose(d[:, 0], 0.0, atol=1e-6)
    np.testing.assert_allclose(d[:, 1], 0.25 * (car[0] + car[1]), atol=1e-6)


def test_probes_among_the_references_make_it_sparse_in_any_order(tmp_path: Path) -> None:
    ref = _tracks()
    radar = "  - id: r\n    tracks: r.csv\n    kind: radar\n"
    gnss = "  - id: g\n    tracks: g.csv\n    kind: gnss\n"
    for entries in (radar + gnss, gnss + radar):
        _, cfg, prof = for_reference(load_site(_site(tmp_path, entries)), ref, SyncConfig())
        assert prof is not None and prof.kind == "gnss" and cfg.reference_sparse
        assert cfg.reference_common_sigma_m == 0.0


def test_the_monitor_moves_a_radar_s_reflections_as_it_reads_them(tmp_path: Path) -> None:
    from roadsync.io.cameras_json import write_cameras_json
    from roadsync.monitor.command import Monitor, MonitorConfig

    ref = _tracks(2, 10)
    ref.to_csv(tmp_path / "radar.csv", index=False)
    entry = (
        "  - id: radar\n    tracks: radar.csv\n    kind: radar\n    reports: surface\n"
        "    lat: 29.9995\n    lon: 120.0\n"
    )
    site = _site(tmp_path, entry)
    cams = write_cameras_json(tmp_path / "cameras.json", "s", {})
    mon = Monitor(site, cams, tmp_path / "mon", MonitorConfig())
    while mon.poll():
        pass
    got = mon.reference(-np.inf, np.inf).sort_values(["track_id", "timestamp"])
    want = surface_tracks_to_centres(ref, 29.9995, 120.0).sort_values(["track_id", "timestamp"])
    assert len(got) == len(ref)
    np.testing.assert_allclose(got[["lat", "lon"]], want[["lat", "lon"]])
    as_read = ref.sort_values(["track_id", "timestamp"])
    assert np.abs(got["lat"].to_numpy() - as_read["lat"].to_numpy()).min() > 1e-6  # moved
