"""One configuration dataclass for the sensor fit, every threshold with its reason."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SensorConfig"]


@dataclass(frozen=True)
class SensorConfig:
    """Noise models, search, association and status rules of the sensor fit."""

    # --- noise (1 sigma) of what a sensor reports, growing with range (a sensor's spec
    # sheet; the fit's covariance is scaled by the residuals, these only weight rows)
    radar_range_sigma_m: float = 0.25  # at the sensor ...
    radar_range_sigma_per_100m: float = 0.25  # ... plus this per 100 m of range
    radar_azimuth_sigma_deg: float = 0.3
    radar_azimuth_sigma_per_100m: float = 0.1
    lidar_sigma_m: float = 0.08
    lidar_sigma_per_100m: float = 0.10
    reference_sigma_m: float = 0.15  # the reference's own position noise
    reference_smooth_samples: int = 7  # each reference track smoothed over this (0: not)
    # --- where on a vehicle a sensor measures it (the reference gives the footprint
    # centre): a radar the box point nearest to it, a LiDAR the centre of what it sees;
    # the footprint from the reference's length_m, width_m, heading_deg, a typical car
    # where absent. False: the sensor's point is taken for the footprint centre. Set per
    # sensor by ``reports`` (the site entry's ``reports`` where None): "surface" (this
    # model), "centre" (none) or "auto" (both fitted, the one with the lower robust
    # sigma kept)
    reflection_model: bool = True
    reports: str | None = None
    auto_close_ratio: float = 1.15  # auto: robust sigmas within this ratio are "close"
    auto_differ_sigma: float = 3.0  # ... and poses this many 1-sigma apart: degraded
    typical_length_m: float = 4.5
    typical_width_m: float = 1.8
    lidar_full_view: float = 0.5  # a face seen at |cos| below this shows part of its depth
    radar_surface_spread_m: float = 0.5  # reflections scatter along the faces (1 sigma)
    # --- coarse search over heading and position (clock offsets on a grid)
    search_heading_step_deg: float = 2.0
    search_radius_m: float = 25.0  # how far the installer's position may be off
    search_bin_m: float = 1.0
    search_offsets_s: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    # then, at the best headings only, every clock offset within ``time_offset_s`` on
    # this step (roadside clocks are often seconds off)
    search_clock_step_s: float = 0.5
    # a best fit that explains fewer than this share of the reference's vehicles in the
    # sensor's view is searched again over ``wide_search_radius_m`` (the installer's
    # position farther off than ``search_radius_m``)
    wide_search_radius_m: float = 100.0
    search_rows: int = 1200  # sensor rows the search scores (spread over time)
    search_candidates: int = 3  # distinct heading peaks refined by the full fit
    search_min_share: float = 0.25  # a peak with fewer of the best's votes is no start
    fit_rate_hz: float = 2.0  # rows per second and track kept for the association and fit
    # --- association and fit, round by round: (gate m, robust loss)
    rounds: tuple[tuple[float, str], ...] = ((8.0, "cauchy"), (4.0, "soft_l1"), (3.0, "soft_l1"))
    radial_speed_weight_s: float = 1.0  # metres of association cost per m/s of range rate
    robust_scale: float = 2.0  # soft-L1 scale, in units of each row's expected noise
    min_common: int = 5  # samples a sensor track must share with its reference track
    max_time_gap_s: float = 0.5  # interpolate the reference across gaps up to this
    time_offset_s: tuple[float, float] = (-5.0, 5.0)  # bounds of the clock offset
    outlier_track_sigma: float = 4.0  # a match whose median residual exceeds this: dropped
    # --- status
    min_matched_vehicles: int = 5  # fewer: failed
    min_ok_vehicles: int = 10  # fewer: degraded (one wrong match would go unnoticed)
    min_rows_per_vehicle: int = 3
    good_robust_sigma: float = 3.0  # residuals this many times the expected noise: degraded
    failed_robust_sigma: float = 6.0  # ... this many: failed (the model does not hold)
    max_sigma_position_m: float = 0.3  # 1-sigma above these: degraded (not vouched for)
    max_sigma_heading_deg: float = 0.3
    max_sigma_time_s: float = 0.02
    ambiguous_ratio: float = 0.8  # a second pose this close in matched rows: degraded
    # matched vehicles below this share of the reference's vehicles that pass through
    # the sensor's view (its rows' range and bearing span) at the fitted pose: degraded
    # (a wrong pose explains a few vehicles by chance; the right one most of them)
    min_view_share: float = 0.5
    max_replaced_share: float = 0.05  # rows with no reference at the solution: degraded
    # systematic 1-sigma floor added to the position's (the reflection model's
    # approximation: the data cannot tell it apart from the position)
    systematic_position_m: float = 0.05
    # --- a radar's range bias: reported range = (1 + scale) x true range + offset. Both
    # estimated in the last solve, each with a zero-mean prior (a radar's spec sheet);
    # a term whose 1-sigma stays above ``range_determined_ratio`` x its prior's is not
    # determined by the geometry: held at 0, its prior still widening the position's
    # 1-sigma through the covariance (the systematic term it could be)
    range_terms: bool = True
    range_offset_prior_m: float = 1.0
    range_scale_prior: float = 0.02
    range_determined_ratio: float = 0.5
