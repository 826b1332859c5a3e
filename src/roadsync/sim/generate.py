"""One generated scene in memory: the true traffic and what every sensor reports of it."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from roadsync.geometry.camera import PinholeCamera
from roadsync.geometry.geodesy import geodetic_from_enu
from roadsync.sim.background import far_road_vehicles, parked_vehicles
from roadsync.sim.probes import observe_probes
from roadsync.sim.scenario import ScenarioConfig
from roadsync.sim.sensors import observe_camera, observe_lidar
from roadsync.sim.traffic import highway_routes, intersection_routes, simulate_traffic

__all__ = ["Scenario", "simulate"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Scenario:
    """A generated scene.

    ``vehicles``: the true states every ``dt_s`` on the site clock (timestamp, vehicle_id,
    east_m, north_m, lat, lon, heading_deg, speed_mps, length_m, width_m, height_m, class,
    route, movement, lane_group, s_m, kind: 'moving', 'parked' or 'far', and up_m: the
    road's height at the footprint centre). ``lidar_tracks`` / ``camera_tracks[id]`` are
    in the contract's columns (camera timestamps on the camera's clock); ``lidar_ids``
    maps track_id to vehicle_id and ``camera_ids[id]`` gives vehicle_id (-1 for a false
    positive) and kind row by row.
    """

    config: ScenarioConfig
    vehicles: pd.DataFrame
    lidar_tracks: pd.DataFrame
    lidar_ids: pd.DataFrame
    camera_tracks: dict[str, pd.DataFrame]
    camera_ids: dict[str, pd.DataFrame]
    elapsed_s: float = 0.0
    # with probes as the reference (config.probes): lidar_tracks / lidar_ids are theirs,
    # and this their truth row by row (roadsync.sim.probes.observe_probes)
    probe_truth: pd.DataFrame | None = None

    def camera(self, camera_id: str) -> PinholeCamera:
        """The true camera of ``camera_id`` in the site ENU frame, over the site's road."""
        return self.config.true_camera(camera_id)


def _radar_reference(vehicles: pd.DataFrame, config: ScenarioConfig) -> tuple[pd.DataFrame, ...]:
    """The reference table of ``config.reference_radars`` on the map, and its ids."""
    from roadsync.sim.radar import observe_radar_reference

    df, ids = observe_radar_reference(
        vehicles, config.reference_radars, config.dt_s, np.random.default_rng([config.seed, 23])
    )
    geo = geodetic_from_enu(
        df[["east_m", "north_m"]].to_numpy(), config.origin_lat_deg, config.origin_lon_deg
    )
    out = pd.DataFrame(
        {
            "timestamp": df["timestamp"].to_numpy(float),
            "track_id": df["track_id"].to_numpy(),
            "sensor": df["sensor"].to_numpy(),  # written one file per radar (sim.write)
            "lat": np.round(geo[:, 0], 9),
            "lon": np.round(geo[:, 1], 9),
            "heading_deg": np.round(df["heading_deg"].to_numpy(float), 3),
            "speed_mps": np.round(df["speed_mps"].to_numpy(float), 3),
        }
    )
    return out, ids


def _world(traffic: pd.DataFrame, config: ScenarioConfig) -> pd.DataFrame:
    """The traffic with the parked vehicles and those of the far roads (ids after the
    traffic's), every row's ``kind`` and the road's height ``up_m`` under it."""
    traffic["kind"] = "moving"
    first = int(traffic["vehicle_id"].max()) + 1
    parked = parked_vehicles(config, first, np.random.default_rng([config.seed, 6]))
    if parked is not None:
        first = int(parked["vehicle_id"].max()) + 1
    far = far_road_vehicles(config, first, np.random.default_rng([config.seed, 7]))
    extras = [df for df in (parked, far) if df is not None]
    vehicles = traffic
    if extras:
        vehicles = pd.concat([traffic, *extras], ignore_index=True)
        vehicles = vehicles.sort_values(["timestamp", "vehicle_id"], kind="stable")
        vehicles = vehicles.reset_index(drop=True)
    east, north = vehicles["east_m"].to_numpy(), vehicles["north_m"].to_numpy()
    vehicles["up_m"] = config.road_slope_e * east + config.road_slope_n * north
    return vehicles


def simulate(config: ScenarioConfig) -> Scenario:
    """Generate the traffic and every sensor's observations of it; same config, same scene."""
    start = time.perf_counter()
    routes = (
        intersection_routes(config) if config.layout == "intersection" else highway_routes(config)
    )
    vehicles = _world(
        simulate_traffic(routes, config, np.random.default_rng([config.seed, 1])), config
    )
    geo = geodetic_from_enu(
        vehicles[["east_m", "north_m"]].to_numpy(), config.origin_lat_deg, config.origin_lon_deg
    )
    vehicles.insert(4, "lat", geo[:, 0])
    vehicles.insert(5, "lon", geo[:, 1])
    probe_truth = None
    if config.reference_radars:  # georeferenced radars as the reference (sim.radar)
        lidar, lidar_ids = _radar_reference(vehicles, config)
    elif config.probes is None:
        lidar, lidar_ids = observe_lidar(
            vehicles, config.lidar, config, np.random.default_rng([config.seed, 2])
        )
    else:  # probe vehicles' GNSS as the reference (roadsync.sim.probes)
        lidar, lidar_ids, probe_truth = observe_probes(
            vehicles, config.probes, config, np.random.default_rng([config.seed, 12])
        )
    tracks, ids = {}, {}
    for i, spec in enumerate(config.cameras):
        tracks[spec.id], ids[spec.id] = observe_camera(
            vehicles, spec, config, np.random.default_rng([config.seed, 3, i])
        )
    elapsed = time.perf_counter() - start
    logger.info(
        "simulated %s (seed %d): %d vehicles, %d lidar rows, %s camera rows in %.2f s",
        config.name,
        config.seed,
        vehicles["vehicle_id"].nunique(),
        len(lidar),
        {k: len(v) for k, v in tracks.items()},
        elapsed,
    )
    return Scenario(config, vehicles, lidar, lidar_ids, tracks, ids, elapsed, probe_truth)
