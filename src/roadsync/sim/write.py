"""Write a generated scene as a site folder in the data contract, plus its ground truth.

Layout of ``out_dir``::

    site.yaml                 the site file (reported pole positions, rough initial values;
                              the true intrinsics of lab-calibrated cameras)
    lidar-1.csv               reference tracks
    cam-<id>.csv              camera tracks, one file per camera (timestamps on its clock)
    truth/truth.json          the true cameras (K, distortion, road plane, box bias), the
                              LiDAR, the road plane, vehicle counts, scene name, seed, origin
    truth/vehicles.parquet    the true vehicle states (site ENU and lat/lon)
    truth/<cam-id>_ids.csv    timestamp, track_id, vehicle_id, kind for every camera row, same
                              order (vehicle_id -1: a false positive; kind: moving, parked,
                              far, false_positive, degenerate)
    truth/lidar_ids.csv       track_id, vehicle_id
    truth/probes.csv          with probe vehicles as the reference (``probes-1.csv``, kind
                              gnss, instead of the LiDAR): their true positions, bias and
                              error fix by fix (roadsync.sim.probes.observe_probes)
    radar-<id>.csv            with georeferenced radars as the reference (kind radar,
                              reports surface, their lat/lon; instead of the LiDAR), one
                              file per radar; truth/lidar_ids.csv then gives vehicle_id
                              -1 for a ghost, truth.json their poses (``reference_radars``)

Every file is written to a temporary name and renamed into place.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.csv as pa_csv
import yaml

from roadsync import __version__
from roadsync.geometry.geodesy import geodetic_from_enu
from roadsync.sim.bump import bumps_truth
from roadsync.sim.generate import Scenario, simulate
from roadsync.sim.presets import preset as preset_config
from roadsync.sim.radar import sensor_truth
from roadsync.sim.scenario import CameraSpec, ScenarioConfig

__all__ = ["simulate_to", "write_site"]

_DECIMALS = {
    "lat": 9,
    "lon": 9,
    "heading_deg": 3,
    "speed_mps": 3,
    "length_m": 3,
    "width_m": 3,
    "height_m": 3,
    "x1": 2,
    "y1": 2,
    "x2": 2,
    "y2": 2,
    "east_m": 4,
    "north_m": 4,
    "s_m": 3,
    "alt_m": 3,
    "up_m": 4,
}


def _atomic(path: Path, write: Callable[[Path], object]) -> None:
    """Write through ``write(tmp)`` to a temporary file beside ``path``, then rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)  # mkstemp makes it private
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_csv(df: pd.DataFrame, path: Path) -> None:
    out = df.round({k: v for k, v in _DECIMALS.items() if k in df.columns})
    if "heading_deg" in out.columns:  # 359.9996 rounds to 360.0: keep it in [0, 360)
        out["heading_deg"] = out["heading_deg"] % 360.0
    _atomic(path, lambda tmp: _arrow_csv(out, tmp))


def _arrow_csv(df: pd.DataFrame, path: Path) -> None:
    """CSV through pyarrow (10x faster than pandas), plain header, no quotes."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    with path.open("wb") as f:
        f.write((",".join(df.columns) + "\n").encode())
        pa_csv.write_csv(table, f, pa_csv.WriteOptions(include_header=False, quoting_style="none"))


def _write_text(text: str, path: Path) -> None:
    _atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _latlon(config: ScenarioConfig, east_m: float, north_m: float) -> tuple[float, float]:
    lat, lon, _ = geodetic_from_enu([east_m, north_m], config.origin_lat_deg, config.origin_lon_deg)
    return round(float(lat), 9), round(float(lon), 9)


def _site(config: ScenarioConfig) -> dict[str, Any]:
    """The site.yaml content: reported pole positions and the installer's rough values."""
    cameras = []
    for spec in config.cameras:
        lat, lon = _latlon(config, *spec.reported_enu())
        cameras.append(
            {
                "id": spec.id,
                "lat": lat,
                "lon": lon,
                "width": spec.width,
                "height": spec.height,
                "tracks": f"{spec.id}.csv",
                "fps": config.camera_fps,
                "initial": spec.initial(),
            }
        )
        if spec.lab_calibrated:
            cameras[-1]["intrinsics"] = _intrinsics(spec)
    lidar = config.lidar
    reference: dict[str, Any] = {"id": lidar.id, "tracks": f"{lidar.id}.csv"}
    if config.probes is not None:
        probes = config.probes  # the receivers' declared accuracy, as an installer gives it
        reference = {
            "id": probes.id,
            "tracks": f"{probes.id}.csv",
            "kind": "gnss",
            "sigma_m": probes.sigma_m,
        }
    references = [reference]
    if config.reference_radars:  # georeferenced radars: where they are, what they report
        references = []
        for r in config.reference_radars:
            lat, lon = _latlon(config, r.east_m, r.north_m)
            references.append(
                {
                    "id": r.id,
                    "tracks": f"{r.id}.csv",
                    "kind": "radar",
                    "reports": "surface",
                    "lat": lat,
                    "lon": lon,
                }
            )
    return {
        "name": config.name,
        "reference": references,
        "cameras": cameras,
    }


def _intrinsics(spec: CameraSpec) -> dict[str, Any]:
    """The contract's ``intrinsics:`` block of a lab-calibrated camera (the true K)."""
    cam = spec.camera()
    out: dict[str, Any] = {
        "fx": round(cam.fx, 4),
        "fy": round(cam.fy, 4),
        "cx": round(float(cam.cx or 0.0), 4),
        "cy": round(float(cam.cy or 0.0), 4),
    }
    if cam.dist:
        out["dist"] = [float(x) for x in cam.dist]
    return out


def _camera_truth(config: ScenarioConfig, spec: CameraSpec) -> dict[str, Any]:
    cam = config.true_camera(spec.id)
    level, _ = cam.road_frame()
    lat, lon = _latlon(config, spec.east_m, spec.north_m)
    rep_lat, rep_lon = _latlon(config, *spec.reported_enu())
    return {
        "lat": lat,
        "lon": lon,
        "reported_lat": rep_lat,
        "reported_lon": rep_lon,
        "east_m": spec.east_m,
        "north_m": spec.north_m,
        "gnss_error_m": spec.gnss_error_m,
        "height_m": spec.height_m,
        "heading_deg": cam.heading_deg,
        "pitch_deg": spec.pitch_deg,
        "roll_deg": spec.roll_deg,
        "focal_px": spec.focal_px,
        "vfov_deg": cam.vfov_deg,
        "cx": cam.cx,
        "cy": cam.cy,
        "width": spec.width,
        "height": spec.height,
        "clock_offset_s": spec.clock_offset_s,
        "time_offset_s": spec.clock_offset_s,
        "initial": spec.initial(),
        "aspect": spec.aspect,
        "fx": cam.fx,
        "fy": cam.fy,
        "dist": list(cam.dist) if cam.dist else [0.0] * 5,
        "K": cam.K.tolist(),
        "road_slope_e": config.road_slope_e,
        "road_slope_n": config.road_slope_n,
        # against the road plane (as roadsync.geometry.camera.PinholeCamera.road_frame)
        "road_frame": {
            "heading_deg": level.heading_deg,
            "pitch_deg": level.pitch_deg,
            "roll_deg": level.roll_deg,
            "height_m": level.height_m,
        },
        "box_offset_rel": list(spec.box_offset_rel),
        "box_offset_px": list(spec.box_offset_px),
        "lab_calibrated": spec.lab_calibrated,
    }


def _truth(scenario: Scenario) -> dict[str, Any]:
    """truth.json: everything roadsync has to recover, and how the scene was made."""
    config = scenario.config
    lidar = config.lidar
    lat, lon = _latlon(config, lidar.east_m, lidar.north_m)
    settings = {
        k: v
        for k, v in asdict(config).items()
        if k not in ("cameras", "lidar", "probes", "reference_radars")
    }
    origin = (config.origin_lat_deg, config.origin_lon_deg)
    return {
        "roadsync": __version__,
        "scene": config.name,
        "seed": config.seed,
        "origin": {"lat": config.origin_lat_deg, "lon": config.origin_lon_deg},
        "rotation_deg": config.rotation_deg,
        "duration_s": config.duration_s,
        "frame": "site ENU: metres east/north of origin; up from the road at the origin",
        "road_plane": {
            "slope_e": config.road_slope_e,
            "slope_n": config.road_slope_n,
            "tilt_deg": config.road_tilt_deg,
            "origin_alt_m": config.origin_alt_m,
            "equation": "up_m = slope_e * east_m + slope_n * north_m",
        },
        "vehicles": _vehicle_counts(scenario),
        "cameras": {s.id: _camera_truth(config, s) for s in config.cameras},
        **({"bumps": bumps_truth(config)} if config.bumps else {}),
        "lidars": {}
        if config.probes or config.reference_radars
        else {lidar.id: {**asdict(lidar), "lat": lat, "lon": lon}},
        **(
            {"reference_radars": {s.id: sensor_truth(s, origin) for s in config.reference_radars}}
            if config.reference_radars
            else {}
        ),
        "probes": asdict(config.probes) if config.probes else None,
        "config": settings,
    }


def _vehicle_counts(scenario: Scenario) -> dict[str, Any]:
    """How many vehicles of each kind, the ids of the parked ones, and per camera how
    many rows of each kind (false positives and degenerate rows included)."""
    v = scenario.vehicles
    return {
        "by_kind": {str(k): int(n) for k, n in v.groupby("kind")["vehicle_id"].nunique().items()},
        "parked_ids": sorted(int(i) for i in v.loc[v["kind"] == "parked", "vehicle_id"].unique()),
        "camera_rows_by_kind": {
            cid: {str(k): int(n) for k, n in ids["kind"].value_counts().sort_index().items()}
            for cid, ids in scenario.camera_ids.items()
        },
    }


def write_site(scenario: Scenario, out_dir: str | os.PathLike[str]) -> Path:
    """Write the site folder and truth/ for ``scenario``; returns the path of site.yaml."""
    out = Path(out_dir)
    (out / "truth").mkdir(parents=True, exist_ok=True)
    config = scenario.config
    ref_id = config.lidar.id if config.probes is None else config.probes.id
    if config.reference_radars:  # one file per radar
        by = scenario.lidar_tracks.groupby("sensor", sort=False)
        for r in config.reference_radars:
            rows = by.get_group(r.id) if r.id in by.groups else scenario.lidar_tracks.iloc[0:0]
            _write_csv(rows.drop(columns="sensor"), out / f"{r.id}.csv")
    else:
        _write_csv(scenario.lidar_tracks, out / f"{ref_id}.csv")
    if scenario.probe_truth is not None:
        _write_csv(scenario.probe_truth, out / "truth" / "probes.csv")
    _write_csv(scenario.lidar_ids, out / "truth" / "lidar_ids.csv")
    for spec in config.cameras:
        _write_csv(scenario.camera_tracks[spec.id], out / f"{spec.id}.csv")
        _write_csv(scenario.camera_ids[spec.id], out / "truth" / f"{spec.id}_ids.csv")
    _atomic(
        out / "truth" / "vehicles.parquet",
        lambda tmp: scenario.vehicles.to_parquet(tmp, index=False),
    )
    truth, site_doc = _truth(scenario), _site(config)
    if config.sensors:  # radars and LiDARs that are not georeferenced (roadsync.sim.radar)
        from roadsync.sim.radar import write_sensors

        site_doc["sensors"], truth["sensors"] = write_sensors(scenario, out, _write_csv)
    _write_text(json.dumps(truth, indent=2) + "\n", out / "truth" / "truth.json")
    site = out / "site.yaml"
    _write_text(yaml.safe_dump(site_doc, sort_keys=False), site)
    return site


def simulate_to(
    out_dir: str | os.PathLike[str],
    preset: str = "default",
    seed: int = 0,
    duration_s: float | None = None,
) -> Path:
    """Generate a preset scene (see ``roadsync.sim.PRESETS``) and write it; returns site.yaml."""
    config = preset_config(preset, seed)
    if duration_s is not None:
        config = replace(config, duration_s=duration_s)
    return write_site(simulate(config), out_dir)
