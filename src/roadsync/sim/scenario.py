"""What a generated scene is made of: cameras, the LiDAR, traffic settings, and presets.

Everything is a frozen dataclass. Positions are in the *site ENU* frame: metres east and
north of the site origin (``origin_lat_deg``/``origin_lon_deg``, the intersection centre or
the middle of the road), on the road surface (z = 0). Headings are compass degrees
(clockwise from north), pitch is positive looking down, as in shared/spec/data-format.md.

Presets (each a function of the seed, which draws the camera parameters and the errors
of the installer's ``initial:`` values):

* :func:`default_intersection`: four approaches, 2 lanes each way, 60 s signal cycle,
  four cameras (one per approach, on a pole beside the inbound lanes, facing the centre)
  and one LiDAR at the centre.
* :func:`rotated_intersection`: the same, rotated 35 deg clockwise off north.
* :func:`clock_offset_intersection`: the same, with ``cam-north``'s clock 0.3 s ahead.
* :func:`highway`: a straight 3+3-lane road in free flow, two cameras, one LiDAR.
* :func:`long_focus_highway`: the highway seen by a long-focus camera (vfov 8 deg) on a
  5.5 m pole looking 50-200 m down the road.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from roadsync.geometry.camera import PinholeCamera, focal_from_vfov, vfov_from_focal

__all__ = [
    "PRESETS",
    "CameraSpec",
    "LidarSpec",
    "ScenarioConfig",
    "SignalPlan",
    "VehicleClass",
    "clock_offset_intersection",
    "default_intersection",
    "highway",
    "long_focus_highway",
    "preset",
    "rotate_enu",
    "rotated_intersection",
]


def rotate_enu(east_m: float, north_m: float, rotation_deg: float) -> tuple[float, float]:
    """Rotate a site point clockwise (as seen from above) by ``rotation_deg`` about the origin."""
    r = math.radians(rotation_deg)
    return (
        east_m * math.cos(r) + north_m * math.sin(r),
        -east_m * math.sin(r) + north_m * math.cos(r),
    )


@dataclass(frozen=True)
class CameraSpec:
    """One camera: its true parameters, its clock, and the errors of what the site file says.

    The optical centre is ``height_m`` above the true pole at (``east_m``, ``north_m``).
    The site file reports the pole ``gnss_error_m`` metres away towards
    ``gnss_bearing_deg``, and ``initial:`` values off by the ``initial_*`` errors;
    ``initial_heading_error_deg=None`` leaves the heading out (null).
    """

    id: str
    east_m: float
    north_m: float
    height_m: float
    heading_deg: float
    pitch_deg: float
    focal_px: float
    roll_deg: float = 0.0
    width: int = 1920
    height: int = 1080
    clock_offset_s: float = 0.0  # camera clock minus site clock
    gnss_error_m: float = 1.0
    gnss_bearing_deg: float = 0.0
    initial_height_error_m: float = 0.0
    initial_pitch_error_deg: float = 0.0
    initial_vfov_scale: float = 1.0
    initial_heading_error_deg: float | None = 0.0

    def __post_init__(self) -> None:
        if not self.id or any(c in self.id for c in "/\\ "):
            raise ValueError(f"id: expected a file-name-safe camera id, got {self.id!r}")
        if self.gnss_error_m < 0:
            raise ValueError(f"gnss_error_m: expected >= 0, got {self.gnss_error_m}")
        if not 0.0 < self.initial_vfov_scale < 3.0:
            raise ValueError(
                f"initial_vfov_scale: expected in (0, 3), got {self.initial_vfov_scale}"
            )
        self.camera()  # validates the geometry

    @property
    def vfov_deg(self) -> float:
        return float(vfov_from_focal(self.focal_px, self.height))

    def camera(self) -> PinholeCamera:
        """The true camera in the site ENU frame."""
        return PinholeCamera(
            width=self.width,
            height=self.height,
            focal_px=self.focal_px,
            heading_deg=self.heading_deg % 360.0,
            pitch_deg=self.pitch_deg,
            roll_deg=self.roll_deg,
            height_m=self.height_m,
            east_m=self.east_m,
            north_m=self.north_m,
        )

    def reported_enu(self) -> tuple[float, float]:
        """Site ENU of the pole position the site file reports (true + GNSS error)."""
        b = math.radians(self.gnss_bearing_deg)
        return (
            self.east_m + self.gnss_error_m * math.sin(b),
            self.north_m + self.gnss_error_m * math.cos(b),
        )

    def initial(self) -> dict[str, float | None]:
        """The installer's rough values for the site file's ``initial:`` block."""
        heading = (
            None
            if self.initial_heading_error_deg is None
            else round((self.heading_deg + self.initial_heading_error_deg) % 360.0, 2)
        )
        return {
            "height_m": round(self.height_m + self.initial_height_error_m, 2),
            "pitch_deg": round(self.pitch_deg + self.initial_pitch_error_deg, 2),
            "roll_deg": 0.0,
            "vfov_deg": round(self.vfov_deg * self.initial_vfov_scale, 2),
            "heading_deg": heading,
        }


@dataclass(frozen=True)
class LidarSpec:
    """A georeferenced LiDAR reporting noisy footprint centres, heading, speed and size."""

    id: str = "lidar-1"
    east_m: float = 0.0
    north_m: float = 0.0
    range_m: float = 120.0
    rate_hz: float = 10.0
    position_sigma_m: float = 0.10  # at the sensor; grows by range_growth per 100 m
    range_growth: float = 0.5
    heading_sigma_deg: float = 1.5
    speed_sigma_mps: float = 0.15
    size_sigma_m: float = 0.10
    drop_frame_prob: float = 0.01
    miss_prob: float = 0.01  # one object missed in one frame
    first_track_id: int = 1001

    def __post_init__(self) -> None:
        if self.range_m <= 0 or self.rate_hz <= 0:
            raise ValueError(f"range_m, rate_hz: expected > 0, got {self.range_m}, {self.rate_hz}")
        for name in ("drop_frame_prob", "miss_prob"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name}: expected in [0, 1), got {getattr(self, name)}")


@dataclass(frozen=True)
class VehicleClass:
    """A vehicle class: share of the traffic and (mean, sd) of its box size in metres."""

    name: str
    share: float
    length_m: tuple[float, float]
    width_m: tuple[float, float]
    height_m: tuple[float, float]
    speed_factor: float = 1.0
    max_accel_mps2: float = 1.5


DEFAULT_CLASSES = (
    VehicleClass("car", 0.80, (4.6, 0.35), (1.85, 0.08), (1.50, 0.08)),
    VehicleClass("bus", 0.08, (12.0, 0.4), (2.55, 0.03), (3.20, 0.10), 0.9, 1.0),
    VehicleClass("truck", 0.12, (8.5, 1.5), (2.50, 0.05), (3.20, 0.30), 0.85, 1.0),
)


@dataclass(frozen=True)
class SignalPlan:
    """Two-phase signal: N-S green, amber, all-red, then E-W green, amber, all-red."""

    green_s: float = 25.0
    amber_s: float = 3.0
    all_red_s: float = 2.0

    def __post_init__(self) -> None:
        if self.green_s <= 0 or self.amber_s < 0 or self.all_red_s < 0:
            raise ValueError(f"signal: expected green > 0, amber and all-red >= 0, got {self}")

    @property
    def cycle_s(self) -> float:
        return 2.0 * (self.green_s + self.amber_s + self.all_red_s)


@dataclass(frozen=True)
class ScenarioConfig:
    """Everything :func:`roadsync.sim.simulate` needs; one scene per (config, seed)."""

    name: str = "intersection"
    seed: int = 0
    layout: Literal["intersection", "highway"] = "intersection"
    duration_s: float = 180.0  # three 60 s signal cycles
    warmup_s: float = 60.0  # traffic runs this long before t = 0 so the roads are full
    dt_s: float = 0.1  # traffic step (10 Hz)
    origin_lat_deg: float = 30.2741
    origin_lon_deg: float = 120.1551
    rotation_deg: float = 0.0  # the whole layout turned clockwise off north
    lanes_per_direction: int = 2
    lane_width_m: float = 3.5
    arm_length_m: float = 200.0  # intersection arm length, or half the highway length
    signal: SignalPlan | None = field(default_factory=SignalPlan)
    arrival_rate_vph: float = 450.0  # per inbound lane
    turning_fraction: float = 0.25  # left in the inner lane, right in the outer lane
    desired_speed_mps: float = 13.9
    desired_speed_sd: float = 0.10  # relative
    classes: tuple[VehicleClass, ...] = DEFAULT_CLASSES
    camera_fps: float = 10.0
    pixel_sigma_px: float = 1.5
    id_switch_prob: float = 0.001  # per track per frame
    track_gap_s: float = 3.0  # a track lost longer than this comes back with a new id
    occlusion_max: float = 0.6  # dropped when more of the box is hidden by nearer ones
    min_visible_fraction: float = 0.5  # dropped when less of the box is inside the image
    min_box_px: float = 4.0
    max_camera_range_m: float = 400.0
    cameras: tuple[CameraSpec, ...] = ()
    lidar: LidarSpec = field(default_factory=LidarSpec)

    def __post_init__(self) -> None:
        if self.layout not in ("intersection", "highway"):
            raise ValueError(f"layout: expected 'intersection' or 'highway', got {self.layout!r}")
        if self.duration_s <= 0 or self.warmup_s < 0:
            raise ValueError(
                f"duration_s > 0, warmup_s >= 0 expected, got {self.duration_s}, {self.warmup_s}"
            )
        if int(self.lanes_per_direction) < 2:
            raise ValueError(f"lanes_per_direction: expected >= 2, got {self.lanes_per_direction}")
        frames = 1.0 / (self.camera_fps * self.dt_s)
        if self.camera_fps <= 0 or abs(frames - round(frames)) > 1e-6 or round(frames) < 1:
            raise ValueError(
                f"camera_fps: expected 1 / (fps * dt_s) a whole number, got fps "
                f"{self.camera_fps} with dt_s {self.dt_s}"
            )
        if self.layout == "intersection" and self.signal is None:
            raise ValueError("signal: an intersection needs a SignalPlan")
        if abs(sum(c.share for c in self.classes) - 1.0) > 1e-6:
            raise ValueError("classes: expected shares summing to 1")
        ids = [c.id for c in self.cameras]
        if len(set(ids)) != len(ids):
            raise ValueError(f"cameras: expected unique ids, got {ids}")

    def camera(self, camera_id: str) -> CameraSpec:
        """The spec of one camera by id."""
        for spec in self.cameras:
            if spec.id == camera_id:
                return spec
        raise KeyError(f"camera {camera_id!r} not in {[c.id for c in self.cameras]}")


# ----------------------------------------------------------------------------- presets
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
        focal_px=round(float(focal_from_vfov(vfov, 1080)), 3),
        roll_deg=round(rng.normal(0.0, 0.5), 3),
        gnss_bearing_deg=round(rng.uniform(0.0, 360.0), 2),
        initial_height_error_m=round(rng.uniform(-1.0, 1.0), 3),
        initial_pitch_error_deg=round(rng.uniform(-3.0, 3.0), 3),
        initial_vfov_scale=round(rng.uniform(0.85, 1.15), 4),
        initial_heading_error_deg=round(rng.uniform(-5.0, 5.0), 3) if heading_known else None,
    )


_ARMS = ("north", "east", "south", "west")


def _intersection(seed: int, name: str, rotation_deg: float = 0.0) -> ScenarioConfig:
    """Four approaches, a camera per approach beside its inbound lanes, looking along them
    (as the paper's Algorithm 1 assumes: within about 2.5 deg of the road direction)."""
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
                rng, f"cam-{arm}", round(e, 3), round(n, 3), heading, heading_known=(arm != "east")
            )
        )
    return ScenarioConfig(
        name=name,
        seed=seed,
        rotation_deg=rotation_deg,
        lanes_per_direction=lanes,
        lane_width_m=lane_w,
        cameras=tuple(cams),
    )


def default_intersection(seed: int = 0) -> ScenarioConfig:
    """Four approaches, 2 lanes each way, 60 s cycle, 4 cameras, 1 LiDAR at the centre."""
    return _intersection(seed, "intersection")


def rotated_intersection(seed: int = 0, rotation_deg: float = 35.0) -> ScenarioConfig:
    """The default intersection turned ``rotation_deg`` clockwise off the north axis."""
    return _intersection(seed, f"intersection-rotated-{rotation_deg:g}", rotation_deg)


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


PRESETS: dict[str, Callable[[int], ScenarioConfig]] = {
    "clock-offset": clock_offset_intersection,
    "default": default_intersection,
    "highway": highway,
    "long-focus": long_focus_highway,
    "rotated": rotated_intersection,
}


def preset(name: str, seed: int = 0) -> ScenarioConfig:
    """A preset scenario by name (see :data:`PRESETS`)."""
    if name not in PRESETS:
        raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {name!r}")
    return PRESETS[name](seed)
