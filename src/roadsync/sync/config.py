"""One configuration dataclass for synchronisation, with the paper's values as defaults."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

__all__ = ["Bounds", "SyncConfig"]


@dataclass(frozen=True)
class Bounds:
    """Search bounds of the camera parameters (generic, wide enough for roadside poles)."""

    vfov_deg: tuple[float, float] = (3.0, 100.0)
    height_m: tuple[float, float] = (2.0, 40.0)
    pitch_deg: tuple[float, float] = (0.0, 60.0)
    roll_deg: tuple[float, float] = (-15.0, 15.0)
    heading_window_deg: float = 30.0  # heading within +- this of its estimate
    position_radius_m: float = 3.0  # at least; 3 x the site's position tolerance if wider
    time_offset_s: tuple[float, float] = (-2.0, 2.0)


@dataclass(frozen=True)
class SyncConfig:
    """Every threshold of the method; defaults are the paper's where it gives one."""

    method: str = "roadsync"  # "roadsync" (default, issue "Beyond the paper") or "paper"
    # --- Algorithm 1: camera heading from LiDAR trajectories
    static_min_s: float = 5.0  # T_t: a vehicle must stand still this long
    static_speed_mps: float = 0.5  # below this speed a vehicle counts as standing
    heading_max_dist_m: float = 30.0  # T_hd: stationary position within this of the camera
    straight_max_dev_m: float = 1.5  # largest distance of a straight path from its chord
    straight_min_len_m: float = 15.0  # a trajectory shorter than this defines no heading
    heading_bin_deg: float = 2.0  # bin width of the mode of the heading list
    # --- Algorithm 2: outlier filtering
    lidar_max_angle_deg: float = 5.0  # T_a: |mean heading - camera heading|
    lidar_max_dist_m: float = 50.0  # T_d: min distance to the camera
    lidar_min_speed_mps: float = 2.0  # T_v: max speed must exceed this
    camera_min_row_px: float = 600.0  # T_p, for a 1080-row image (scaled to the height)
    camera_min_step_px: float = 0.2  # average upward pixel step per frame (~0 = stationary)
    # --- time window (paper): from each start-up of queued vehicles, this long
    window_s: float = 5.0
    startup_gap_s: float = 10.0  # start-ups closer than this share one window
    # --- association
    k1: float = 1.0  # weight of |d_i - d_j| (per metre)
    k2: float = 1.0  # weight of |omega_i - omega_j| (per degree)
    gate_cost: float = 30.0  # pairs above this cost are not associated
    max_time_gap_s: float = 0.25  # interpolate LiDAR positions across gaps up to this
    reassociate_rounds: int = 3
    # --- paper optimisation (Adam)
    adam_lr: float = 1e-3
    adam_max_iter: int = 30000
    adam_tol: float = 1e-5  # stop when the best loss improved less than this (relative) ...
    adam_window: int = 500  # ... over this many iterations
    # --- roadsync method
    default_vfov_deg: float = 40.0  # start value when nothing is known
    default_pitch_deg: float = 12.0
    default_height_m: float = 8.0
    # where start values without an ``initial:`` value come from, besides the defaults:
    # "traffic" (the camera's own tracks, roadsync.calib.traffic: opt-in, measured on
    # the default and real-tracker scenes, seeds 0-1, without initial: the same fits
    # within 1.4 mm, 3,038 search evaluations against 6,520, 1.3-1.6 x the sites' time),
    # "geometric" (one frame's line segments, needs ``image:``), "network" (the
    # calibration network)
    start_sources: tuple[str, ...] = ("geometric", "network")
    robust_loss: str = "soft_l1"
    robust_scale: float = 2.0  # soft-L1 scale, in units of each box's expected noise
    detector_sigma_px: float = 2.0  # pixel noise of a detector's box edges
    reference_sigma_m: float = 0.15  # position noise of the reference sensor
    gate_m: float = 6.0  # trajectory association gate (truncated mean ground distance)
    range_scale_m: float = 40.0  # gates widen along the line of sight beyond this range
    early_loss: str = "cauchy"  # while the camera is rough: many wrong matches, less pull
    min_kept_fraction: float = 0.3  # of the vehicles matched in the first round
    outlier_track_sigma: float = 4.0  # a match whose median residual exceeds this is dropped
    good_robust_sigma: float = 3.0  # residuals this many times the expected noise: suspect
    min_matched_tracks: int = 5  # fewer matched vehicles: failed
    min_ok_tracks: int = 10  # fewer: degraded (one wrong match would go unnoticed)
    min_boxes_per_vehicle: int = 3  # a matched track with fewer boxes is not counted
    min_residual_coverage: float = 0.75  # matched rows within the predicted 90 % bound
    failed_residual_coverage: float = 0.3  # below this the fit does not describe the data
    min_points: int = 30
    estimate_time_offset: bool = True
    estimate_position: bool = True
    estimate_roll: bool = True
    # --- time-based sampling: one box per step of each track, inside the reference's
    # time coverage, so that a track counts by how long it is seen; a standing track
    # (one box repeated) at most max_per_track rows
    association_step_s: float = 1.0
    association_max_per_track: int = 24
    early_fit_step_s: float = 2.0  # the rough first fits, from the association's rows
    early_fit_max_per_track: int = 8
    fit_step_s: float = 0.25  # ... then thinned to fit_max_boxes over the matched tracks
    fit_max_boxes: int = 1500
    # the second stage's first solve (at most fit_max_boxes), from which its tracks are
    # associated again (the solves after it take fit_max_boxes): measured on nine cameras,
    # every final parameter within 0.03 of its 1-sigma of a first solve on fit_max_boxes
    first_fit_max_boxes: int = 750
    fit_max_per_track: int = 24
    search_step_s: float = 2.0
    search_max_per_track: int = 8
    # estimates (traffic, geometric) first centre the coarse search's grid as site
    # values do; what that search finds is kept only if its solve is clearly good, else
    # the whole grid is searched, and where that is not clearly good either and the
    # heading is Algorithm 1's, every heading (False: estimates are starts and priors
    # only, Algorithm 1's heading is trusted; against a LiDAR only)
    narrow_search: bool = True
    # a sparse reference's (probe GNSS) fixes smoothed along each pass with the
    # receiver's velocity before the fit (sync.probe_smooth: the white part of their
    # noise biases the fit as noise in its input); False: the fixes as reported
    smooth_probes: bool = True
    # --- staged association: tracks seen this long with a reference first, the rest
    # (fragments, short tracks) only once the camera is fitted
    first_stage_overlap_s: float = 3.0
    later_stage_overlap_s: float = 1.0
    max_range_scale: float = 2.5  # gates widen along the line of sight, at most this much
    # --- priors (MAP): the site's initial values with its tolerances; where the site
    # says nothing, these
    aspect_sd: float = 0.03  # fx / fy of a camera without a lab calibration
    principal_point_sd: float = 0.025  # of the image width and height
    estimate_principal_point: bool = True  # free (with the prior) in the final solve ...
    estimate_aspect: bool = True  # fx / fy likewise ...
    estimate_distortion: bool = True  # OpenCV's radial k1, k2 (prior 0), likewise ...
    estimate_k2: bool = False  # k2 trades with k1 over a traffic camera's field
    k1_sd: float = 0.15
    max_k1: float = 0.35  # |k1| within this: a traffic lens's corners stay on the lens
    max_k2: float = 0.3
    k2_sd: float = 0.1
    min_tracks_for_intrinsics: int = 15  # ... with at least this many matched vehicles
    # the detector's systematic box offset against the projected 3D box (each edge a share
    # of the box's size): solved in the final stage with this prior, within +- the max
    estimate_box_bias: bool = True
    box_bias_sd: float = 0.1
    box_bias_side_sd: float = 0.03  # left and right alike within this
    max_box_bias: float = 0.3
    min_tracks_for_box_bias: int = 8
    max_rounds: int = 5  # association <-> fit rounds at most
    # --- the reference's kind (roadsync.sync.reference_kind sets these for a site whose
    # reference is not a LiDAR: probe vehicles' GNSS, a radar)
    reference_kind: str = "lidar"
    # a reference of a few vehicles among traffic that it does not report (probe GNSS):
    # the search scores per reference vehicle, a vehicle is matched only when no other
    # camera track fits it nearly as well, every start is solved, and the status counts
    # passes (roadsync.sync.reference_kind); a radar reports all traffic, as a LiDAR
    reference_sparse: bool = False
    # per axis, the reference's error common to every vehicle it reports (a sensor's own
    # georeferencing, a radar's reported point taken at a car's size): in the predicted
    # error; a LiDAR reference is taken as exact in its frame
    reference_common_sigma_m: float = 0.0
    reference_bias_sigma_m: float = 0.0  # per axis, common to a matched vehicle's pass
    reference_bias_segment_s: float = float("inf")  # pieces of a pass this long, ...
    reference_bias_tau_s: float = float("inf")  # ... their offsets correlated so
    search_tau_m: float = 8.0  # the coarse search's truncation distance
    stable_fraction: float = 0.05  # the matching is stable when fewer pairs change
    bounds: Bounds = field(default_factory=Bounds)

    def with_(self, **changes: Any) -> SyncConfig:
        return replace(self, **changes)

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]
