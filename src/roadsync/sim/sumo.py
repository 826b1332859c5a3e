"""A simulated city on SUMO traffic: a grid of signalised intersections, each a site.

SUMO (the ``eclipse-sumo`` wheel, extra ``[city]``) makes the traffic; roadsync's own
sensor models (:mod:`roadsync.sim.sensors`: cameras, tracker realism, the LiDAR) observe
it, exactly as they observe the built-in generator's traffic. The steps:

1. ``netgenerate --grid``: ``cols x rows`` junctions ``block_m`` apart, every inner one a
   static traffic light (``--tls.cycle.time``), 2 lanes each way, 3.5 m lanes, a spur of
   ``block_m`` on every border junction so that it has four arms as well;
2. ``randomTrips.py`` (SUMO's tools): trips mostly from and to the fringe
   (``--fringe-factor``), at a rate of ``lane_vph`` vehicles an hour per inbound fringe
   lane, each of a vehicle type drawn from ``roadsync.sim.scenario.DEFAULT_CLASSES``
   (three sizes per class: mean and mean +- one standard deviation);
3. ``sumo`` at 0.1 s steps, ``--fcd-output`` (CSV) from ``warmup_s`` on: every vehicle's
   front-bumper position, compass angle, speed and type every step.

Coordinates: SUMO's network x/y are metres east/north in a local tangent plane at the
city origin (``origin_lat_deg``, ``origin_lon_deg`` is the network's (0, 0)); no
projection is involved. Each junction's latitude/longitude is that plane's point; a site
is a junction, with its own ENU frame at the junction (site origin), and every vehicle
state is carried from the city plane through WGS84 into the site plane (pymap3d), its
heading from its footprint centre to its front bumper in the site plane.

Each site gets 2-8 cameras (an inward camera per arm beside its inbound lanes, then an
outward one per arm beside the outbound lanes near the box), with mixed lenses (standard
30-50 deg, wide 50-65 deg on lower poles and 1280x720 images, long 15-25 deg on higher
poles and 1920x1200; a quarter of the standard ones with a real camera's intrinsics and
distortion) and heights, ``cam-east`` and a fifth of the others without an ``initial:``
heading, and a georeferenced LiDAR at the junction. Site folders and truth are written by
:func:`roadsync.sim.write.write_site`, the manifest as :func:`roadsync.sim.city.simulate_city`
writes it.

Nothing here imports SUMO at import time: :func:`sumo_home` finds the wheel when called.
"""

from __future__ import annotations

import importlib
import logging
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
import yaml

from roadsync.geometry.geodesy import enu_from_geodetic, geodetic_from_enu
from roadsync.sim.generate import Scenario, _world
from roadsync.sim.presets import _draw_camera, _real_lens
from roadsync.sim.scenario import (
    DEFAULT_CLASSES,
    CameraSpec,
    ScenarioConfig,
    VehicleClass,
    rotate_enu,
)
from roadsync.sim.sensors import observe_camera, observe_lidar
from roadsync.sim.write import _atomic, write_site

__all__ = [
    "SumoCity",
    "SumoMissingError",
    "observe_traffic",
    "run_sumo",
    "simulate_sumo_city",
    "site_cameras",
    "sumo_home",
]

logger = logging.getLogger(__name__)

_LANES, _LANE_W = 2, 3.5
_ARMS = ("north", "east", "south", "west")


class SumoMissingError(RuntimeError):
    """SUMO (the eclipse-sumo wheel of the [city] extra) is not installed."""


def sumo_home() -> Path:
    """SUMO_HOME of the installed ``eclipse-sumo`` wheel (imported only now)."""
    try:
        sumo = importlib.import_module("sumo")
    except ImportError as exc:
        raise SumoMissingError(
            "SUMO traffic needs the eclipse-sumo package: pip install 'roadsync[city]'"
        ) from exc
    home = Path(str(sumo.SUMO_HOME))
    if not (home / "bin").is_dir() or not (home / "tools" / "randomTrips.py").is_file():
        raise SumoMissingError(f"eclipse-sumo at {home}: no bin/ or tools/randomTrips.py")
    return home


@dataclass(frozen=True)
class SumoCity:
    """A grid of ``cols x rows`` signalised junctions and its demand."""

    cols: int = 2
    rows: int = 1
    block_m: float = 300.0
    speed_mps: float = 13.89
    cycle_s: float = 60.0
    lane_vph: float = 300.0  # inbound vehicles an hour per fringe lane
    fringe_factor: float = 10.0
    duration_s: float = 60.0
    warmup_s: float = 120.0
    seed: int = 0
    classes: tuple[VehicleClass, ...] = DEFAULT_CLASSES

    def __post_init__(self) -> None:
        if self.cols < 1 or self.rows < 1 or self.cols * self.rows < 2:
            raise ValueError(f"grid: expected at least 2 junctions, got {self.cols}x{self.rows}")
        if self.block_m < 150.0:
            raise ValueError(f"block_m: expected >= 150 m, got {self.block_m}")
        if self.duration_s <= 0 or self.warmup_s < 0 or self.lane_vph <= 0:
            raise ValueError("duration_s > 0, warmup_s >= 0 and lane_vph > 0 expected")


def _vtypes(
    classes: tuple[VehicleClass, ...],
) -> tuple[str, dict[str, tuple[float, float, float, float]]]:
    """The vTypeDistribution ``mix`` (XML) and each type's (length, width, height, class)."""
    lines, sizes = ["<additional>", '  <vTypeDistribution id="mix">'], {}
    vclass = {"car": "passenger", "van": "delivery", "bus": "bus", "truck": "truck"}
    for ci, c in enumerate(classes):
        for k, z in enumerate((-1.0, 0.0, 1.0)):
            tid = f"{c.name}{k}"
            size = (c.length_m[0] + z * c.length_m[1], c.width_m[0] + z * c.width_m[1])
            height = c.height_m[0] + z * c.height_m[1]
            sizes[tid] = (round(size[0], 3), round(size[1], 3), round(height, 3), float(ci))
            lines.append(
                f'    <vType id="{tid}" vClass="{vclass.get(c.name, "passenger")}" '
                f'length="{size[0]:.3f}" width="{size[1]:.3f}" height="{height:.3f}" '
                f'probability="{c.share / 3:.6f}" speedDev="0.1"/>'
            )
    lines += ["  </vTypeDistribution>", "</additional>", ""]
    return "\n".join(lines), sizes


def _run(cmd: list[str], home: Path, what: str, cwd: Path) -> None:
    """Run one of SUMO's programs in ``cwd`` (randomTrips writes its by-products, such as
    ``routes.rou.xml``, into the working folder: never the user's)."""
    env = {**os.environ, "SUMO_HOME": str(home)}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, cwd=cwd)
    if res.returncode != 0:
        tail = (res.stderr or res.stdout).strip()[-2000:]
        raise RuntimeError(f"SUMO {what} failed (exit {res.returncode}): {tail}")


def _junctions(net: Path) -> pd.DataFrame:
    """id, x, y of the network's signalised junctions, row by row (south first)."""
    import xml.etree.ElementTree as ET

    rows = [
        (j.get("id"), float(j.get("x", "nan")), float(j.get("y", "nan")))
        for j in ET.parse(net).getroot().iter("junction")
        if j.get("type") == "traffic_light"
    ]
    out = pd.DataFrame(rows, columns=["id", "x", "y"])
    return out.sort_values(["y", "x"], kind="stable").reset_index(drop=True)


def run_sumo(city: SumoCity, work: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Build the network, the demand and run SUMO in ``work``; returns the signalised
    junctions (id, x, y in network metres) and the states from ``warmup_s`` on
    (timestamp from 0, vehicle_id, the footprint centre x/y, heading_deg, speed_mps,
    length_m, width_m, height_m, class)."""
    home = sumo_home()
    work = Path(work).resolve()  # the programs run inside it: absolute paths
    work.mkdir(parents=True, exist_ok=True)
    net, trips, types, fcd = (work / n for n in ("net.xml", "trips.xml", "types.xml", "fcd.csv"))
    cols, rows = city.cols, city.rows
    _run(
        [
            str(home / "bin" / "netgenerate"), "--grid",
            "--grid.x-number", str(cols), "--grid.y-number", str(rows),
            "--grid.length", str(city.block_m), "--grid.attach-length", str(city.block_m),
            "--default.lanenumber", str(_LANES), "--default.lanewidth", str(_LANE_W),
            "--default.speed", str(city.speed_mps),
            "--default-junction-type", "traffic_light", "--no-turnarounds", "true",
            "--tls.cycle.time", str(int(city.cycle_s)), "--seed", str(city.seed),
            "--no-warnings", "true", "-o", str(net),
        ],
        home,
        "netgenerate",
        work,
    )  # fmt: skip
    text, sizes = _vtypes(city.classes)
    types.write_text(text, encoding="utf-8")
    fringe_lanes = 2 * (cols + rows) * _LANES
    period = 3600.0 / (city.lane_vph * fringe_lanes)
    end = city.warmup_s + city.duration_s
    _run(
        [
            sys.executable, str(home / "tools" / "randomTrips.py"), "-n", str(net),
            "-o", str(trips), "-b", "0", "-e", f"{end:g}", "--period", f"{period:.6f}",
            "--fringe-factor", f"{city.fringe_factor:g}", "--min-distance", f"{city.block_m:g}",
            "--seed", str(city.seed), "--validate",
            "--trip-attributes", 'type="mix" departLane="best" departSpeed="max"',
        ],
        home,
        "randomTrips",
        work,
    )  # fmt: skip
    _run(
        [
            str(home / "bin" / "sumo"), "-n", str(net), "-a", str(types), "-r", str(trips),
            "--step-length", "0.1", "--begin", "0", "--end", f"{end:g}",
            "--seed", str(city.seed), "--no-step-log", "true", "--no-warnings", "true",
            "--fcd-output", str(fcd), "--device.fcd.begin", f"{city.warmup_s:g}",
            "--fcd-output.attributes", "x,y,angle,speed,type",
        ],
        home,
        "sumo",
        work,
    )  # fmt: skip
    raw = pd.read_csv(fcd, sep=";", dtype={"vehicle_id": str, "vehicle_type": str})
    raw = raw.dropna(subset=["vehicle_id"])
    table = pd.DataFrame.from_dict(
        sizes, orient="index", columns=["length_m", "width_m", "height_m", "cls"]
    )
    unknown = sorted(set(raw["vehicle_type"]) - set(table.index))
    if unknown:
        raise RuntimeError(f"{fcd}: vehicle types {unknown} not among {sorted(table.index)}")
    size = table.loc[raw["vehicle_type"].to_numpy()]
    heading = np.radians(raw["vehicle_angle"].to_numpy(float))
    half = size["length_m"].to_numpy() / 2
    names = np.array([c.name for c in city.classes], dtype=object)
    states = pd.DataFrame(
        {
            "timestamp": np.round(raw["timestep_time"].to_numpy(float) - city.warmup_s, 1),
            "vehicle_id": pd.factorize(raw["vehicle_id"])[0].astype(np.int64) + 1,
            "x": raw["vehicle_x"].to_numpy(float) - half * np.sin(heading),
            "y": raw["vehicle_y"].to_numpy(float) - half * np.cos(heading),
            "front_x": raw["vehicle_x"].to_numpy(float),
            "front_y": raw["vehicle_y"].to_numpy(float),
            "speed_mps": raw["vehicle_speed"].to_numpy(float),
            "length_m": size["length_m"].to_numpy(),
            "width_m": size["width_m"].to_numpy(),
            "height_m": size["height_m"].to_numpy(),
            "class": names[size["cls"].to_numpy().astype(int)],
        }
    )
    states = states[(states["timestamp"] >= 0) & (states["timestamp"] <= city.duration_s)]
    return _junctions(net), states.reset_index(drop=True)


def site_traffic(
    states: pd.DataFrame,
    junction_xy: tuple[float, float],
    origin: tuple[float, float],
    radius_m: float,
) -> pd.DataFrame:
    """The vehicles within ``radius_m`` (per axis) of a junction, in the site ENU frame at
    the junction, in the columns of :func:`roadsync.sim.traffic.simulate_traffic`."""
    jx, jy = junction_xy
    near = states[(abs(states["x"] - jx) <= radius_m) & (abs(states["y"] - jy) <= radius_m)]
    lat0, lon0 = geodetic_from_enu([jx, jy], *origin)[:2]
    out = {}
    for key, cols in (("c", ["x", "y"]), ("f", ["front_x", "front_y"])):
        geo = geodetic_from_enu(near[cols].to_numpy(float), *origin)
        out[key] = enu_from_geodetic(geo[:, 0], geo[:, 1], lat0, lon0)[:, :2]
    d = out["f"] - out["c"]
    n = len(near)
    return pd.DataFrame(
        {
            "timestamp": near["timestamp"].to_numpy(),
            "vehicle_id": near["vehicle_id"].to_numpy(),
            "east_m": out["c"][:, 0],
            "north_m": out["c"][:, 1],
            "heading_deg": np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 360.0,
            "speed_mps": near["speed_mps"].to_numpy(),
            "length_m": near["length_m"].to_numpy(),
            "width_m": near["width_m"].to_numpy(),
            "height_m": near["height_m"].to_numpy(),
            "class": near["class"].to_numpy(),
            "route": np.full(n, -1, np.int64),
            "movement": np.full(n, "sumo", dtype=object),
            "lane_group": np.full(n, -1, np.int64),
            "s_m": np.full(n, np.nan),
        }
    ).sort_values(["timestamp", "vehicle_id"], kind="stable", ignore_index=True)


class _Lens(NamedTuple):
    height_m: tuple[float, float]
    pitch_deg: tuple[float, float]
    vfov_deg: tuple[float, float]
    image_px: tuple[int, int] = (1920, 1080)


_LENSES = {  # drawn standard, standard, wide, long: half the cameras standard
    "standard": _Lens((6.0, 10.0), (8.0, 16.0), (30.0, 50.0)),
    "wide": _Lens((5.0, 7.0), (12.0, 20.0), (50.0, 65.0), (1280, 720)),
    "long": _Lens((8.0, 12.0), (5.0, 9.0), (15.0, 25.0), (1920, 1200)),
}


def site_cameras(seed: int, n: int) -> tuple[CameraSpec, ...]:
    """``n`` (2-8) cameras of a four-arm junction: inward ones (one per arm, 45-60 m out
    beside the inbound lanes, looking along them through the junction), then outward ones
    (8-15 m past the box beside the outbound lanes, looking along them), lenses mixed."""
    if not 2 <= n <= 8:
        raise ValueError(f"cameras: expected 2-8, got {n}")
    rng = np.random.default_rng([seed, 40])
    cams: list[CameraSpec] = []
    road = _LANES * _LANE_W
    for j in range(n):
        a, outward = j % 4, j >= 4
        if outward:  # arm along +north in the layout frame: outbound lanes east of the axis
            e0, n0 = road + 1.5, road + rng.uniform(8.0, 15.0)
            aim = (road / 2, 250.0)
        else:
            e0, n0 = -(road + 1.5), rng.uniform(45.0, 60.0)
            aim = (-road / 2, -250.0)
        e, nn = rotate_enu(e0, n0, 90.0 * a)
        ae, an = rotate_enu(*aim, 90.0 * a)
        heading = math.degrees(math.atan2(ae - e, an - nn))
        cid = f"cam-{_ARMS[a]}" + ("-out" if outward else "")
        known = (outward or _ARMS[a] != "east") and bool(rng.uniform() >= 0.2)
        for _ in range(10):  # a drawn lens the lens check refuses is drawn again
            kind = str(rng.choice(["standard", "standard", "wide", "long"]))
            lens = _LENSES[kind]
            real = kind == "standard" and bool(rng.uniform() < 0.25)
            try:
                spec = _draw_camera(
                    rng,
                    cid,
                    round(e, 3),
                    round(nn, 3),
                    heading,
                    height_m=lens.height_m,
                    pitch_deg=lens.pitch_deg,
                    vfov_deg=lens.vfov_deg,
                    image_px=lens.image_px,
                    heading_known=known,
                )
                cams.append(_real_lens(rng, spec) if real else spec)
                break
            except ValueError:
                continue
        else:
            raise ValueError(f"{cid}: no acceptable lens in 10 draws (seed {seed})")
    return tuple(cams)


def observe_traffic(traffic: pd.DataFrame, config: ScenarioConfig) -> Scenario:
    """Every sensor's observations of given traffic (as :func:`roadsync.sim.simulate` does
    of the built-in generator's): the LiDAR and each camera of ``config``."""
    start = time.perf_counter()
    if traffic.empty:
        raise ValueError(f"{config.name}: no vehicle near the junction; raise lane_vph")
    vehicles = _world(traffic.copy(), config)
    geo = geodetic_from_enu(
        vehicles[["east_m", "north_m"]].to_numpy(), config.origin_lat_deg, config.origin_lon_deg
    )
    vehicles.insert(4, "lat", geo[:, 0])
    vehicles.insert(5, "lon", geo[:, 1])
    lidar, lidar_ids = observe_lidar(
        vehicles, config.lidar, config, np.random.default_rng([config.seed, 2])
    )
    tracks, ids = {}, {}
    for i, spec in enumerate(config.cameras):
        tracks[spec.id], ids[spec.id] = observe_camera(
            vehicles, spec, config, np.random.default_rng([config.seed, 3, i])
        )
    return Scenario(config, vehicles, lidar, lidar_ids, tracks, ids, time.perf_counter() - start)


def simulate_sumo_city(
    out_dir: str | os.PathLike[str],
    sites: int = 4,
    seed: int = 0,
    *,
    duration_s: float = 60.0,
    name: str = "city",
    origin_lat_deg: float = 30.2741,
    origin_lon_deg: float = 120.1551,
    city: SumoCity | None = None,
    keep_sumo: bool = False,
) -> Path:
    """``sites`` sites on SUMO traffic (a grid of about sqrt(sites) junctions a side,
    the first ``sites`` junctions row by row), their truth and ``DIR/city.yaml``; returns
    the manifest's path. ``keep_sumo`` keeps SUMO's files in ``DIR/sumo/``."""
    if sites < 1:
        raise ValueError(f"sites: expected >= 1, got {sites}")
    cols = max(math.ceil(math.sqrt(sites)), 2)
    rows = math.ceil(sites / cols)
    grid = city or SumoCity(cols=cols, rows=rows, duration_s=duration_s, seed=seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    origin = (origin_lat_deg, origin_lon_deg)
    with tempfile.TemporaryDirectory(prefix="roadsync-sumo-") as tmp:
        work = out / "sumo" if keep_sumo else Path(tmp)
        t0 = time.perf_counter()
        junctions, states = run_sumo(grid, work)
        logger.info("SUMO: %d vehicle states in %.1f s", len(states), time.perf_counter() - t0)
    if len(junctions) < sites:
        raise ValueError(f"sites: the {grid.cols}x{grid.rows} grid has {len(junctions)} junctions")
    rng = np.random.default_rng([seed, 41])
    files = []
    for k, j in enumerate(junctions.head(sites).itertuples()):
        lat, lon = geodetic_from_enu([j.x, j.y], *origin)[:2]
        site_seed = 1000 * seed + k
        config = ScenarioConfig(
            name=f"{name}-{k:03d}-{j.id}",
            seed=site_seed,
            duration_s=grid.duration_s,
            warmup_s=grid.warmup_s,
            origin_lat_deg=float(lat),
            origin_lon_deg=float(lon),
            lanes_per_direction=_LANES,
            lane_width_m=_LANE_W,
            arm_length_m=grid.block_m / 2,
            classes=grid.classes,
            cameras=site_cameras(site_seed, int(rng.integers(2, 9))),
        )
        traffic = site_traffic(states, (j.x, j.y), origin, grid.block_m)
        folder = f"site-{k:03d}"
        write_site(observe_traffic(traffic, config), out / folder)
        files.append(f"{folder}/site.yaml")
    manifest = out / "city.yaml"
    text = yaml.safe_dump({"name": name, "sites": files}, sort_keys=False)
    _atomic(manifest, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return manifest
