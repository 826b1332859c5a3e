"""What a generated scene is made of: cameras, the LiDAR, the road, traffic and the tracker.

Everything is a frozen dataclass. Positions are in the *site ENU* frame: metres east and
north of the site origin (``origin_lat_deg``/``origin_lon_deg``, the intersection centre or
the middle of the road). The road is the plane ``up = road_slope_e * east + road_slope_n *
north`` through the origin (level by default); vehicles stand on it, square to it. Headings
are compass degrees (clockwise from north), pitch is positive looking down (against the
level, gravity frame), as in shared/spec/data-format.md.

Beyond the clean defaults, a config can make the scene look like what a real roadside
tracker reports (every option off by default, so the presets of before are unchanged):
parked vehicles (:class:`ParkingSpec`), roads beyond the LiDAR's range near the cameras'
horizon (:class:`FarRoad`), sparse traffic (``total_vehicles``), a tilted road, a LiDAR
that reports ``alt_m``, real-camera intrinsics and a detector's box bias per camera
(:class:`CameraSpec`), and what the detector and tracker do to the boxes: id fragments,
misses and jitter of far boxes, false positives, degenerate rows (:class:`TrackerSpec`).
The presets are in :mod:`roadsync.sim.presets`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from roadsync.geometry.camera import PinholeCamera, vfov_from_focal
from roadsync.sim.bump import CameraBump
from roadsync.sim.lens import check_lens
from roadsync.sim.probes import ProbeSpec
from roadsync.sim.radar import SensorSpec

__all__ = [
    "CameraSpec",
    "FarRoad",
    "LidarSpec",
    "ParkingSpec",
    "ScenarioConfig",
    "SignalPlan",
    "TrackerSpec",
    "VehicleClass",
    "rotate_enu",
]

Edges = tuple[float, float, float, float]


def rotate_enu(east_m: float, north_m: float, rotation_deg: float) -> tuple[float, float]:
    """Rotate a site point clockwise (as seen from above) by ``rotation_deg`` about the origin."""
    r = math.radians(rotation_deg)
    return (
        east_m * math.cos(r) + north_m * math.sin(r),
        -east_m * math.sin(r) + north_m * math.cos(r),
    )


@dataclass(frozen=True)
class CameraSpec:
    """One camera: its true parameters, its clock, its detector's bias, and the errors of
    what the site file says.

    The optical centre is ``height_m`` above the road under the true pole at (``east_m``,
    ``north_m``). ``focal_px`` is sqrt(fx fy), ``aspect`` = fx / fy, ``cx``/``cy`` the
    principal point (None: the image centre), ``dist`` OpenCV's k1 k2 p1 p2 [k3].
    The detector draws every box of this camera with its edges moved outwards (left, top,
    right, bottom) by ``box_offset_rel`` times the box's width (left, right) or height
    (top, bottom) plus ``box_offset_px``; negative values draw tighter boxes.
    The site file reports the pole ``gnss_error_m`` metres away towards
    ``gnss_bearing_deg``, and ``initial:`` values off by the ``initial_*`` errors;
    ``initial_heading_error_deg=None`` leaves the heading out (null). ``lab_calibrated``
    writes the true ``intrinsics:`` block (fx, fy, cx, cy, dist) into the site file.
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
    aspect: float = 1.0  # fx / fy
    cx: float | None = None
    cy: float | None = None
    dist: tuple[float, ...] = ()
    box_offset_rel: Edges = (0.0, 0.0, 0.0, 0.0)
    box_offset_px: Edges = (0.0, 0.0, 0.0, 0.0)
    lab_calibrated: bool = False

    def __post_init__(self) -> None:
        if not self.id or any(c in self.id for c in "/\\ "):
            raise ValueError(f"id: expected a file-name-safe camera id, got {self.id!r}")
        if self.gnss_error_m < 0:
            raise ValueError(f"gnss_error_m: expected >= 0, got {self.gnss_error_m}")
        if not 0.0 < self.initial_vfov_scale < 3.0:
            raise ValueError(
                f"initial_vfov_scale: expected in (0, 3), got {self.initial_vfov_scale}"
            )
        for name in ("box_offset_rel", "box_offset_px"):
            edges = getattr(self, name)
            if len(edges) != 4 or not all(math.isfinite(float(x)) for x in edges):
                raise ValueError(f"{name}: expected 4 finite numbers (left, top, right, bottom)")
        if not all(-0.4 < float(x) < 0.4 for x in self.box_offset_rel):
            raise ValueError(
                f"box_offset_rel: expected each in (-0.4, 0.4), got {self.box_offset_rel}"
            )
        check_lens(self.camera())  # validates the geometry and the lens

    @property
    def vfov_deg(self) -> float:
        return float(vfov_from_focal(self.focal_px / math.sqrt(self.aspect), self.height))

    @property
    def has_box_offset(self) -> bool:
        return any(self.box_offset_rel) or any(self.box_offset_px)

    def camera(self, road_slope_e: float = 0.0, road_slope_n: float = 0.0) -> PinholeCamera:
        """The true camera in the site ENU frame, over the road plane of the given slopes."""
        return PinholeCamera(
            width=self.width,
            height=self.height,
            focal_px=self.focal_px,
            heading_deg=self.heading_deg % 360.0,
            pitch_deg=self.pitch_deg,
            roll_deg=self.roll_deg,
            height_m=self.height_m,
            cx=self.cx,
            cy=self.cy,
            east_m=self.east_m,
            north_m=self.north_m,
            aspect=self.aspect,
            dist=self.dist,
            road_slope_e=road_slope_e,
            road_slope_n=road_slope_n,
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
    """A georeferenced LiDAR reporting noisy footprint centres, heading, speed and size of
    the vehicles within ``range_m`` (horizontal distance); with ``report_alt_m`` also the
    contract's optional ``alt_m`` (height of the footprint centre above the site datum,
    ``ScenarioConfig.origin_alt_m`` at the origin)."""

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
    report_alt_m: bool = False
    alt_sigma_m: float = 0.05

    def __post_init__(self) -> None:
        if self.range_m <= 0 or self.rate_hz <= 0:
            raise ValueError(f"range_m, rate_hz: expected > 0, got {self.range_m}, {self.rate_hz}")
        for name in ("drop_frame_prob", "miss_prob"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name}: expected in [0, 1), got {getattr(self, name)}")
        if self.alt_sigma_m < 0:
            raise ValueError(f"alt_sigma_m: expected >= 0, got {self.alt_sigma_m}")


@dataclass(frozen=True)
class VehicleClass:
    """A vehicle class: share of the traffic and (mean, sd) of its box size in metres.

    ``label`` is what the cameras' detector calls it (None: its name; a COCO detector
    calls a van a car and an articulated truck a truck); the LiDAR reports the name.
    """

    name: str
    share: float
    length_m: tuple[float, float]
    width_m: tuple[float, float]
    height_m: tuple[float, float]
    speed_factor: float = 1.0
    max_accel_mps2: float = 1.5
    label: str | None = None

    @property
    def camera_label(self) -> str:
        return self.label or self.name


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
class ParkingSpec:
    """Vehicles standing still for the whole scene beside the road: along the kerb (beside
    the outer lane, parallel to it) or, a ``bay_share`` of the cars, in a bay square to it.

    ``distance_m`` is where along the road: metres from the centre along each arm of an
    intersection, or the (signed) position along a highway. With ``visible_only`` a slot
    is used only where some camera sees it (its footprint centre inside the image, within
    ``ScenarioConfig.max_camera_range_m``). Parked vehicles stand ``min_gap_m`` or more
    apart (so that a long lens does not see them all behind one another) and 8 m or more
    from every pole. The LiDAR reports those within its range, like any vehicle.
    """

    count: int = 0
    distance_m: tuple[float, float] = (15.0, 180.0)
    bay_share: float = 0.3
    visible_only: bool = True
    min_gap_m: float = 20.0

    def __post_init__(self) -> None:
        if self.count < 0:
            raise ValueError(f"parking count: expected >= 0, got {self.count}")
        if not self.distance_m[0] < self.distance_m[1]:
            raise ValueError(f"parking distance_m: expected (low, high), got {self.distance_m}")
        if not 0.0 <= self.bay_share <= 1.0:
            raise ValueError(f"parking bay_share: expected in [0, 1], got {self.bay_share}")


@dataclass(frozen=True)
class FarRoad:
    """A straight two-way road, one lane each way, centred at (``east_m``, ``north_m``)
    along ``heading_deg``: vehicles at a constant ``speed_mps`` (no car following),
    Poisson arrivals of ``rate_vph`` per direction, and ``parked`` vehicles standing at its
    kerbs all scene long. Placed beyond the LiDAR's range, it is what a camera sees near
    its horizon: vehicles crossing the view and standing ones, a few pixels tall."""

    east_m: float
    north_m: float
    heading_deg: float
    length_m: float = 200.0
    rate_vph: float = 120.0
    speed_mps: float = 12.0
    parked: int = 0
    lane_width_m: float = 3.5

    def __post_init__(self) -> None:
        if self.length_m <= 0 or self.speed_mps <= 0 or self.rate_vph < 0 or self.parked < 0:
            raise ValueError(
                "far road: expected length_m > 0, speed_mps > 0, rate_vph >= 0, parked >= 0, "
                f"got {self}"
            )


@dataclass(frozen=True)
class TrackerSpec:
    """What a real detector and tracker do to the boxes, beyond ScenarioConfig's pixel
    noise, random id switches and new ids after a long loss (all off by default).

    * fragments: a track breaks ``fragment_rate_hz`` times per second (boxes shorter than
      ``far_box_px``: ``far_fragment_rate_hz`` more); at a break the vehicle is lost for
      ``fragment_gap_s`` (uniform) and comes back under a new id;
    * far boxes (shorter than ``far_box_px``, the size below which the detector, at its
      input resolution, barely finds a vehicle) are missed with ``far_miss_prob`` per
      frame and jitter by ``far_jitter_px`` more;
    * every edge jitters by ``jitter_rel`` of the box's width (x) or height (y) more;
    * false positives: ``false_positive_rate_hz`` new boxes on no vehicle per second and
      camera, lasting ``false_positive_s`` (uniform), anywhere below the horizon;
    * degenerate rows: ``degenerate_fraction`` of a camera's rows get a box of zero or
      negative width or height (the contract's readers drop up to 1 % of a file).
    """

    fragment_rate_hz: float = 0.0
    fragment_gap_s: tuple[float, float] = (0.3, 1.5)
    far_box_px: float = 30.0
    far_fragment_rate_hz: float = 0.0
    far_miss_prob: float = 0.0
    far_jitter_px: float = 0.0
    jitter_rel: float = 0.0
    false_positive_rate_hz: float = 0.0
    false_positive_s: tuple[float, float] = (0.3, 3.0)
    degenerate_fraction: float = 0.0

    def __post_init__(self) -> None:
        rates = ("fragment_rate_hz", "far_fragment_rate_hz", "false_positive_rate_hz")
        for name in (*rates, "far_jitter_px", "jitter_rel", "far_box_px"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)}")
        for name in ("far_miss_prob", "degenerate_fraction"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name}: expected in [0, 1), got {getattr(self, name)}")
        for name in ("fragment_gap_s", "false_positive_s"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ValueError(f"{name}: expected 0 <= low <= high, got {(lo, hi)}")

    @property
    def fragments(self) -> bool:
        return self.fragment_rate_hz > 0 or self.far_fragment_rate_hz > 0

    @property
    def far_effects(self) -> bool:
        return self.far_fragment_rate_hz > 0 or self.far_miss_prob > 0 or self.far_jitter_px > 0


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
    origin_alt_m: float = 0.0  # the road's height at the origin above the site datum
    rotation_deg: float = 0.0  # the whole layout turned clockwise off north
    road_slope_e: float = 0.0  # the road plane: up = slope_e * east + slope_n * north
    road_slope_n: float = 0.0
    lanes_per_direction: int = 2
    lane_width_m: float = 3.5
    arm_length_m: float = 200.0  # intersection arm length, or half the highway length
    signal: SignalPlan | None = field(default_factory=SignalPlan)
    arrival_rate_vph: float = 450.0  # per inbound lane
    total_vehicles: int | None = None  # instead of the rate: this many, all in the scene
    turning_fraction: float = 0.25  # left in the inner lane, right in the outer lane
    desired_speed_mps: float = 13.9
    desired_speed_sd: float = 0.10  # relative
    classes: tuple[VehicleClass, ...] = DEFAULT_CLASSES
    camera_fps: float = 10.0
    camera_class_column: bool = True  # False: a tracker that reports no class (MOTChallenge)
    pixel_sigma_px: float = 1.5
    id_switch_prob: float = 0.001  # per track per frame
    track_gap_s: float = 3.0  # a track lost longer than this comes back with a new id
    occlusion_max: float = 0.6  # dropped when more of the box is hidden by nearer ones
    min_visible_fraction: float = 0.5  # dropped when less of the box is inside the image
    min_box_px: float = 4.0
    max_camera_range_m: float = 400.0
    cameras: tuple[CameraSpec, ...] = ()
    lidar: LidarSpec = field(default_factory=LidarSpec)
    parking: ParkingSpec = field(default_factory=ParkingSpec)
    far_roads: tuple[FarRoad, ...] = ()
    tracker: TrackerSpec = field(default_factory=TrackerSpec)
    # probe vehicles' GNSS as the reference instead of the LiDAR (roadsync.sim.probes)
    probes: ProbeSpec | None = None
    # georeferenced radars as the reference instead of the LiDAR (one table of all their
    # tracks, ``kind: radar``; roadsync.sim.radar.observe_radar_reference)
    reference_radars: tuple[SensorSpec, ...] = ()
    bumps: tuple[CameraBump, ...] = ()  # cameras moved or zoomed mid-scene (sim.bump)
    # radars and LiDARs that are not georeferenced (roadsync.sim.radar)
    sensors: tuple[SensorSpec, ...] = ()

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
        if max(abs(self.road_slope_e), abs(self.road_slope_n)) > 0.1:
            raise ValueError(
                "road_slope_e, road_slope_n: expected a road within +-0.1 (5.7 deg), got "
                f"{self.road_slope_e}, {self.road_slope_n}"
            )
        if self.total_vehicles is not None and self.total_vehicles < 1:
            raise ValueError(f"total_vehicles: expected >= 1 or None, got {self.total_vehicles}")
        ids = [c.id for c in self.cameras]
        if len(set(ids)) != len(ids):
            raise ValueError(f"cameras: expected unique ids, got {ids}")
        for spec in self.cameras:  # the road plane must leave every pole above the road
            self.true_camera(spec.id)
        unknown = {b.camera_id for b in self.bumps} - set(ids)
        if unknown:
            raise ValueError(f"bumps: no camera {sorted(unknown)} (cameras: {ids})")

    @property
    def tilted(self) -> bool:
        return self.road_slope_e != 0.0 or self.road_slope_n != 0.0

    @property
    def road_tilt_deg(self) -> float:
        return math.degrees(math.atan(math.hypot(self.road_slope_e, self.road_slope_n)))

    def road_up_m(self, east_m: float, north_m: float) -> float:
        """Height (m) of the road plane at a site point, relative to the origin."""
        return self.road_slope_e * east_m + self.road_slope_n * north_m

    def camera(self, camera_id: str) -> CameraSpec:
        """The spec of one camera by id."""
        for spec in self.cameras:
            if spec.id == camera_id:
                return spec
        raise KeyError(f"camera {camera_id!r} not in {[c.id for c in self.cameras]}")

    def true_camera(self, camera_id: str) -> PinholeCamera:
        """The true camera of ``camera_id`` in the site ENU frame, over this road."""
        return self.camera(camera_id).camera(self.road_slope_e, self.road_slope_n)
