"""Preset scenes, each a function of the seed (which draws the camera parameters, the
errors of the installer's ``initial:`` values, and whatever else the preset varies).

Clean scenes (the simulator's tracker is ideal but for pixel noise and rare id switches):

* :func:`default_intersection`: four approaches, 2 lanes each way, 60 s signal cycle,
  four cameras (one per approach, on a pole beside the inbound lanes, facing the centre)
  and one LiDAR at the centre.
* :func:`rotated_intersection`: the same, rotated 35 deg clockwise off north.
* :func:`clock_offset_intersection`: the same, with ``cam-north``'s clock 0.3 s ahead.
* :func:`highway`: a straight 3+3-lane road in free flow, two cameras, one LiDAR.
* :func:`long_focus_highway`: the highway seen by a long-focus camera (vfov 8 deg) on a
  5.5 m pole looking 50-200 m down the road.
* :func:`class_free_intersection`: the rotated intersection with a real site's classes
  (20 % trucks, buses and trailers), busier (550 vehicles an hour per lane, 30 s green)
  so that the queues reach under the cameras and heavy vehicles stand cut by the image's
  bottom edge; the cameras' files have no ``class`` column (as MOTChallenge tracks).

A sparse, noisy reference:

* :func:`gnss_probes`: the default intersection with probe vehicles' GNSS instead of the
  LiDAR (5 passes, 1 Hz, 2 m per axis with a slow bias; see :mod:`roadsync.sim.probes`).

Other sensors (issue 15):

* :func:`radar_intersection` (``radar``): the default intersection with two radars (one
  without a heading in its site entry), a LiDAR that is not georeferenced and a radar
  that sees nothing the reference sees (:mod:`roadsync.sim.radar`).

Scenes as real trackers and real cameras make them:

* :func:`real_tracker`: the intersection (turned 15 deg, 1920x1200 cameras) with parked
  vehicles, a cross street beyond the LiDAR's 70 m range on every arm, id fragments,
  misses and jitter of far boxes, a detector's box bias per camera, false positives,
  0.5 % degenerate rows, real-camera intrinsics (fx/fy 0.96-0.98, principal point 20-40
  px off centre, distortion as the TUMTraf s110 8 mm cameras) and a road tilted 1-2 deg.
* :func:`sparse_long_focus`: a long lens modelled on the A9 test field's 50 mm camera
  (1920x1200, its fx/fy, principal point and distortion), vfov 4-8 deg on a 5-6 m pole,
  looking from 35-57 m to 230-280 m down a straight 2+2-lane road (40 km/h); 10-15
  vehicles in 3 minutes; a LiDAR covering 30-150 m of the view; 2 parked vehicles, a
  crossing road near the top of the image, fragments, a box bias, false positives and
  0.1 % degenerate rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from roadsync.geometry.camera import focal_from_vfov
from roadsync.sim.probes import ProbeSpec
from roadsync.sim.scenario import (
    CameraSpec,
    FarRoad,
    LidarSpec,
    ParkingSpec,
    ScenarioConfig,
    SignalPlan,
    TrackerSpec,
    VehicleClass,
    rotate_enu,
)

__all__ = [
    "A9_50MM",
    "CLASS_FREE_CLASSES",
    "PRESETS",
    "REAL_CLASSES",
    "CameraIntrinsics",
    "class_free_intersection",
    "clock_offset_intersection",
    "default_intersection",
    "gnss_probes",
    "highway",
    "long_focus_highway",
    "preset",
    "radar_intersection",
    "real_tracker",
    "rotated_intersection",
    "scaled_distortion",
    "sparse_long_focus",
]


# The A9 test field's s050 south camera with its 50 mm lens (tumtraf/s050_camera_basler_
# south_50mm.json, 'intrinsic_camera_matrix' and 'dist_coefficients'): 1920x1200 pixels,
# vfov 4.5 deg. Its distortion moves the image corners by about 7 px.
class CameraIntrinsics(NamedTuple):
    """A real camera's image size (pixels), K and OpenCV distortion (k1 k2 p1 p2 k3)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float]


A9_50MM = CameraIntrinsics(
    1920, 1200, 15331.373201139475, 15345.40269814499, 958.6057656556126, 598.3364247894727,
    (3.427766748989152, -408.17098568268386, -0.0012302663776519998, -0.032825209115965065,
     -1.1269772923398047),
)  # fmt: skip


# Classes of a real site (TUMTraf-I: cars, vans, trucks, trailers, buses); the cameras'
# detector (COCO classes) calls a van a car and an articulated truck a truck.
REAL_CLASSES = (
    VehicleClass("car", 0.70, (4.5, 0.35), (1.82, 0.08), (1.50, 0.08)),
    VehicleClass("van", 0.12, (5.4, 0.4), (2.0, 0.06), (2.2, 0.15), 0.95, 1.3, "car"),
    VehicleClass("truck", 0.10, (8.5, 1.5), (2.50, 0.05), (3.20, 0.30), 0.85, 1.0),
    VehicleClass("bus", 0.05, (12.0, 0.4), (2.55, 0.03), (3.20, 0.10), 0.9, 1.0),
    VehicleClass("trailer", 0.03, (16.5, 0.5), (2.55, 0.03), (3.90, 0.10), 0.8, 0.8, "truck"),
)


def scaled_distortion(
    dist: tuple[float, ...], focal_from: float, focal_to: float
) -> tuple[float, ...]:
    """OpenCV coefficients (k1 k2 p1 p2 k3) that move every pixel as ``dist`` does at
    focal length ``focal_from``, for a lens of focal length ``focal_to`` (pixels): the
    same distortion of the image, on normalised coordinates of another scale."""
    k1, k2, p1, p2, k3 = (list(dist) + [0.0] * 5)[:5]
    s = focal_to / focal_from
    return (k1 * s**2, k2 * s**4, p1 * s, p2 * s, k3 * s**6)


def _draw_camera(
    rng: np.random.Generator,
    camera_id: str,
    east_m: float,
    north_m: float,
    heading_deg: float,
    *,
    height_m: tuple[float, float] = (6.0, 10.0),
    pitch_deg: tuple[float, float] = (8.0, 16.0),
    vfov_deg: tuple[float, float] = (30.0, 50.0),
    heading_known: bool = True,
    image_px: tuple[int, int] = (1920, 1080),
) -> CameraSpec:
    """A pole camera with parameters drawn from ranges and typical installer errors."""
    vfov = rng.uniform(*vfov_deg)
    return CameraSpec(
        id=camera_id,
        east_m=east_m,
        north_m=north_m,
        height_m=round(rng.uniform(*height_m), 3),
        heading_deg=round((heading_deg + rng.uniform(-1.5, 1.5)) % 360.0, 3),
        pitch_deg=round(rng.uniform(*pitch_deg), 3),
        focal_px=round(float(focal_from_vfov(vfov, image_px[1])), 3),
        roll_deg=round(rng.normal(0.0, 0.5), 3),
        width=image_px[0],
        height=image_px[1],
        gnss_bearing_deg=round(rng.uniform(0.0, 360.0), 2),
        initial_height_error_m=round(rng.uniform(-1.0, 1.0), 3),
        initial_pitch_error_deg=round(rng.uniform(-3.0, 3.0), 3),
        initial_vfov_scale=round(rng.uniform(0.85, 1.15), 4),
        initial_heading_error_deg=round(rng.uniform(-5.0, 5.0), 3) if heading_known else None,
    )


_ARMS = ("north", "east", "south", "west")


def _intersection_cameras(
    seed: int, rotation_deg: float, image_px: tuple[int, int] = (1920, 1080)
) -> tuple[CameraSpec, ...]:
    """Four cameras, one per approach beside its inbound lanes, looking along them (as the
    paper's Algorithm 1 assumes: within about 2.5 deg of the road direction)."""
    rng = np.random.default_rng([seed, 0])
    lanes, lane_w = 2, 3.5
    cams = []
    for a, arm in enumerate(_ARMS):
        dist = rng.uniform(45.0, 60.0)
        side = lanes * lane_w + 1.5  # beside the outer inbound lane
        # arm along +north in the layout frame; inbound lanes on the west (right-hand traffic)
        e0, n0 = -side, dist
        e, n = rotate_enu(e0, n0, rotation_deg + 90.0 * a)
        # aim along the inbound lanes, at a point far beyond the intersection
        aim_e, aim_n = rotate_enu(-lanes * lane_w / 2, -250.0, rotation_deg + 90.0 * a)
        heading = math.degrees(math.atan2(aim_e - e, aim_n - n))
        cams.append(
            _draw_camera(
                rng,
                f"cam-{arm}",
                round(e, 3),
                round(n, 3),
                heading,
                heading_known=(arm != "east"),
                image_px=image_px,
            )
        )
    return tuple(cams)


def _intersection(seed: int, name: str, rotation_deg: float = 0.0) -> ScenarioConfig:
    return ScenarioConfig(
        name=name,
        seed=seed,
        rotation_deg=rotation_deg,
        lanes_per_direction=2,
        lane_width_m=3.5,
        cameras=_intersection_cameras(seed, rotation_deg),
    )


def default_intersection(seed: int = 0) -> ScenarioConfig:
    """Four approaches, 2 lanes each way, 60 s cycle, 4 cameras, 1 LiDAR at the centre."""
    return _intersection(seed, "intersection")


def rotated_intersection(seed: int = 0, rotation_deg: float = 35.0) -> ScenarioConfig:
    """The default intersection turned ``rotation_deg`` clockwise off the north axis."""
    return _intersection(seed, f"intersection-rotated-{rotation_deg:g}", rotation_deg)


# A real site's classes (REAL_CLASSES) with a fifth of the traffic heavy: trucks 11 %,
# buses 6 %, trailers 3 %.
CLASS_FREE_CLASSES = tuple(
    replace(c, share=s) for c, s in zip(REAL_CLASSES, (0.68, 0.12, 0.11, 0.06, 0.03), strict=True)
)


def class_free_intersection(seed: int = 0) -> ScenarioConfig:
    """The rotated intersection (35 deg) with 20 % heavy vehicles, queues long enough to
    reach under the cameras (550 vehicles an hour per inbound lane, 30 s green: 35 s of
    red per 66 s cycle) and camera files without a ``class`` column: a localiser that
    knows no class must tell a queued bus cut by the image's bottom edge from a car."""
    config = rotated_intersection(seed)
    return replace(
        config,
        name="intersection-class-free",
        classes=CLASS_FREE_CLASSES,
        arrival_rate_vph=550.0,
        signal=SignalPlan(green_s=30.0),
        camera_class_column=False,
    )


def clock_offset_intersection(seed: int = 0, offset_s: float = 0.3) -> ScenarioConfig:
    """The default intersection with ``cam-north``'s clock ``offset_s`` ahead of the site's."""
    config = _intersection(seed, "intersection-clock-offset")
    cams = tuple(
        replace(c, clock_offset_s=offset_s) if c.id == "cam-north" else c for c in config.cameras
    )
    return replace(config, cameras=cams)


def _highway_config(
    seed: int, name: str, cameras: tuple[CameraSpec, ...], lidar: LidarSpec | None = None
) -> ScenarioConfig:
    return ScenarioConfig(
        name=name,
        seed=seed,
        layout="highway",
        lanes_per_direction=3,
        arm_length_m=300.0,
        signal=None,
        arrival_rate_vph=700.0,
        turning_fraction=0.0,
        desired_speed_mps=27.0,
        desired_speed_sd=0.08,
        cameras=cameras,
        lidar=lidar or LidarSpec(),
    )


def highway(seed: int = 0) -> ScenarioConfig:
    """A straight 3+3-lane road along north in free flow; a camera facing each direction."""
    rng = np.random.default_rng([seed, 0])
    side = 3 * 3.5 + 2.0
    cams = (
        _draw_camera(
            rng,
            "cam-south",
            side,
            -100.0,
            0.0,
            height_m=(8.0, 10.0),
            pitch_deg=(10.0, 14.0),
            vfov_deg=(35.0, 45.0),
        ),
        _draw_camera(
            rng,
            "cam-north",
            -side,
            100.0,
            180.0,
            height_m=(8.0, 10.0),
            pitch_deg=(10.0, 14.0),
            vfov_deg=(35.0, 45.0),
            heading_known=False,
        ),
    )
    return _highway_config(seed, "highway", cams)


def long_focus_highway(seed: int = 0) -> ScenarioConfig:
    """The highway seen by a long-focus camera (vfov 8 deg, 5.5 m pole) 50-200 m ahead."""
    rng = np.random.default_rng([seed, 0])
    cam = _draw_camera(
        rng,
        "cam-long",
        3 * 3.5 + 1.5,
        -120.0,
        356.0,
        height_m=(5.0, 6.0),
        pitch_deg=(3.2, 3.8),
        vfov_deg=(7.5, 8.5),
    )
    lidar = LidarSpec(range_m=150.0)
    return _highway_config(seed, "highway-long-focus", (cam,), lidar)


# ----------------------------------------------------------------------------- real trackers
def _box_offset(
    rng: np.random.Generator, ref_w_px: float, ref_h_px: float
) -> tuple[float, float, float, float]:
    """A detector's systematic box bias: every edge moved out (padding, 60 % of cameras)
    or in (a tight detector) by a share of the box's width or height, the same for every
    box of the camera: 10-30 px on the camera's typical box (ref_w_px x ref_h_px), each
    edge 60-100 % of that."""
    sign = 1.0 if rng.random() < 0.6 else -1.0
    offset_px = rng.uniform(10.0, 30.0)
    share = rng.uniform(0.6, 1.0, 4)
    ref = np.array([ref_w_px, ref_h_px, ref_w_px, ref_h_px])
    return tuple(round(float(x), 4) for x in sign * offset_px * share / ref)  # type: ignore[return-value]


def _real_lens(rng: np.random.Generator, spec: CameraSpec) -> CameraSpec:
    """A camera with the intrinsics of a real one (as the TUMTraf s110 8 mm cameras):
    fx / fy 0.96-0.98, the principal point 20-40 px off centre, barrel distortion."""
    off, angle = rng.uniform(20.0, 40.0), rng.uniform(0.0, 2.0 * math.pi)
    dist = (
        round(float(rng.uniform(-0.2, -0.1)), 5),
        round(float(rng.uniform(0.0, 0.12)), 5),
        round(float(rng.normal(0.0, 5e-4)), 6),
        round(float(rng.normal(0.0, 5e-4)), 6),
        0.0,
    )
    return replace(
        spec,
        aspect=round(float(rng.uniform(0.96, 0.98)), 5),
        cx=round(spec.width / 2 + off * math.cos(angle), 3),
        cy=round(spec.height / 2 + off * math.sin(angle), 3),
        dist=dist,
        # the typical box of the intersection cameras: a car within 60 m, 160 x 100 px
        box_offset_rel=_box_offset(rng, 160.0, 100.0),
    )


def _slope(rng: np.random.Generator, tilt_deg: tuple[float, float]) -> tuple[float, float]:
    """(slope_e, slope_n) of a plane tilted by a drawn angle towards a drawn bearing."""
    tilt, bearing = math.radians(rng.uniform(*tilt_deg)), rng.uniform(0.0, 2.0 * math.pi)
    return (
        round(math.tan(tilt) * math.sin(bearing), 6),
        round(math.tan(tilt) * math.cos(bearing), 6),
    )


def real_tracker(seed: int = 0) -> ScenarioConfig:
    """The intersection as a real tracker on real cameras reports it (see the module)."""
    rotation, lidar_range = 15.0, 70.0
    rng = np.random.default_rng([seed, 10])
    cams = tuple(
        _real_lens(rng, c) for c in _intersection_cameras(seed, rotation, image_px=(1920, 1200))
    )
    slope_e, slope_n = _slope(rng, (1.0, 2.0))
    far_m = lidar_range + 35.0  # a cross street on every arm, beyond the LiDAR's reach
    far_roads = tuple(
        FarRoad(
            *rotate_enu(0.0, far_m, rotation + 90.0 * a),
            heading_deg=(rotation + 90.0 * a + 90.0) % 360.0,
            length_m=1.6 * far_m,
            rate_vph=100.0,
            speed_mps=11.0,
            parked=2,
        )
        for a in range(4)
    )
    return ScenarioConfig(
        name="intersection-real-tracker",
        seed=seed,
        rotation_deg=rotation,
        road_slope_e=slope_e,
        road_slope_n=slope_n,
        arrival_rate_vph=330.0,
        classes=REAL_CLASSES,
        cameras=cams,
        lidar=LidarSpec(range_m=lidar_range),
        parking=ParkingSpec(count=10, distance_m=(20.0, 190.0), bay_share=0.3),
        far_roads=far_roads,
        tracker=TrackerSpec(
            fragment_rate_hz=0.03,
            far_box_px=30.0,
            far_fragment_rate_hz=0.5,
            far_miss_prob=0.3,
            far_jitter_px=1.0,
            jitter_rel=0.01,
            false_positive_rate_hz=0.05,
            degenerate_fraction=0.005,
        ),
    )


def _a9_camera(rng: np.random.Generator, east_m: float, north_m: float) -> CameraSpec:
    """A long-focus pole camera with the A9 50 mm camera's image, aspect, principal point
    and distortion (scaled to the drawn focal length, so the image is distorted alike):
    vfov 4-8 deg, 5-6 m pole, the top image row on the road 230-280 m away; an installer
    who aims a long lens with care (pitch within 1.5 deg, height within 0.5 m)."""
    lens = A9_50MM
    vfov = rng.uniform(4.0, 8.0)
    pole = rng.uniform(5.0, 6.0)
    aspect = lens.fx / lens.fy
    focal = float(focal_from_vfov(vfov, lens.height)) * math.sqrt(aspect)  # fy gives the vfov
    aim_e, aim_n = 0.0, north_m + 250.0  # the road's centre line 250 m ahead
    return CameraSpec(
        id="cam-long",
        east_m=east_m,
        north_m=north_m,
        height_m=round(pole, 3),
        heading_deg=round((math.degrees(math.atan2(aim_e - east_m, aim_n - north_m))
                           + rng.uniform(-0.5, 0.5)) % 360.0, 3),
        pitch_deg=round(math.degrees(math.atan(pole / rng.uniform(230.0, 280.0))) + vfov / 2, 3),
        focal_px=round(focal, 3),
        roll_deg=round(rng.normal(0.0, 0.3), 3),
        width=lens.width,
        height=lens.height,
        aspect=round(aspect, 6),
        cx=round(lens.cx, 3),
        cy=round(lens.cy, 3),
        dist=tuple(
            round(x, 8) for x in scaled_distortion(lens.dist, math.sqrt(lens.fx * lens.fy), focal)
        ),
        # the typical box: a car in the middle of the LiDAR's coverage, 90 m away
        box_offset_rel=_box_offset(rng, 2.2 * aspect * focal / 90.0, 1.5 * focal / 90.0),
        gnss_bearing_deg=round(rng.uniform(0.0, 360.0), 2),
        initial_height_error_m=round(rng.uniform(-0.5, 0.5), 3),
        initial_pitch_error_deg=round(rng.uniform(-1.5, 1.5), 3),
        initial_vfov_scale=round(rng.uniform(0.9, 1.1), 4),
        initial_heading_error_deg=round(rng.uniform(-3.0, 3.0), 3),
    )  # fmt: skip


def sparse_long_focus(seed: int = 0) -> ScenarioConfig:
    """A long lens over a highway with few vehicles, as a real tracker reports it (see
    the module)."""
    rng = np.random.default_rng([seed, 11])
    cam_n = -150.0
    cam = _a9_camera(rng, 2 * 3.5 + 1.5, cam_n)
    top_deg = cam.pitch_deg - cam.vfov_deg / 2.0
    far_m = cam.height_m / math.tan(math.radians(top_deg + 0.3))  # just below the top row
    config = _highway_config(seed, "highway-sparse-long-focus", (cam,))
    return replace(
        config,
        lanes_per_direction=2,
        desired_speed_mps=11.0,  # an urban road, 40 km/h
        arm_length_m=450.0,
        total_vehicles=int(rng.integers(10, 16)),
        max_camera_range_m=600.0,
        lidar=LidarSpec(north_m=cam_n + 90.0, range_m=60.0),
        parking=ParkingSpec(count=2, distance_m=(cam_n + 60.0, cam_n + 300.0), bay_share=0.0),
        far_roads=(
            FarRoad(0.0, round(cam_n + far_m, 2), 90.0, length_m=160.0, rate_vph=150.0,
                    speed_mps=14.0, parked=2),
        ),
        tracker=TrackerSpec(
            fragment_rate_hz=0.03,
            far_box_px=80.0,
            far_fragment_rate_hz=0.4,
            far_miss_prob=0.3,
            far_jitter_px=1.0,
            jitter_rel=0.01,
            false_positive_rate_hz=0.02,
            degenerate_fraction=0.001,
        ),
    )  # fmt: skip


def gnss_probes(
    seed: int = 0, passes: int = 5, rate_hz: float = 1.0, sigma_m: float = 2.0
) -> ScenarioConfig:
    """The default intersection with its LiDAR replaced by probe vehicles reporting their
    own GNSS (roadsync.sim.probes): ``passes`` vehicles of the traffic, ``rate_hz``,
    ``sigma_m`` per axis (80 % of the variance a bias with a 60 s time constant), heading
    and speed from the receiver, one pass with an 8 s dropout near the centre."""
    config = _intersection(seed, "intersection-gnss-probes")
    return replace(config, probes=ProbeSpec(passes=passes, rate_hz=rate_hz, sigma_m=sigma_m))


def radar_intersection(seed: int = 0) -> ScenarioConfig:
    """The default intersection with two radars, a LiDAR that is not georeferenced and a
    radar that sees nothing the reference sees (roadsync.sim.radar)."""
    from roadsync.sim.radar import intersection_sensors

    config = _intersection(seed, "intersection-radar")
    return replace(config, sensors=intersection_sensors(seed))


def radar_reference(seed: int = 0) -> ScenarioConfig:
    """The default intersection with its LiDAR replaced by georeferenced radars, one on
    each camera's pole looking where the camera looks (roadsync.sim.radar: reflections
    on the nearest face, ghosts, split and merged targets, parked cars never reported),
    as one reference table of ``kind: radar``."""
    from roadsync.sim.radar import reference_radars

    config = _intersection(seed, "intersection-radar-reference")
    return replace(config, reference_radars=reference_radars(seed, config.cameras))


PRESETS: dict[str, Callable[[int], ScenarioConfig]] = {
    "class-free": class_free_intersection,
    "clock-offset": clock_offset_intersection,
    "default": default_intersection,
    "gnss-probes": gnss_probes,
    "highway": highway,
    "long-focus": long_focus_highway,
    "radar": radar_intersection,
    "radar-reference": radar_reference,
    "real-tracker": real_tracker,
    "rotated": rotated_intersection,
    "sparse-long-focus": sparse_long_focus,
}


def preset(name: str, seed: int = 0) -> ScenarioConfig:
    """A preset scenario by name (see :data:`PRESETS`)."""
    if name not in PRESETS:
        raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {name!r}")
    return PRESETS[name](seed)
