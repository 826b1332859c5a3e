"""From tracked boxes to vehicles on the map: the ``localize`` step.

``track_footprints`` places every box of a set of tracks (headings of travel from each
track, sizes from the class priors or estimated per track, boxes cut by the border
bridged from their track); ``localize_tracks`` turns a calibrated camera and camera
tracks into lat/lon per row (the paper's model, ``paper-lphi``, uses L_phi on the box's
bottom centre instead).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.boxes import NO_BIAS
from roadsync.geometry.camera import PinholeCamera, ideal_boxes
from roadsync.geometry.geodesy import TangentPlane
from roadsync.geometry.paper import PaperParams, paper_distance_bearing, paper_geodetic
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.localize.footprint import (
    BORDER_MARGIN_PX,
    bottom_centres,
    footprint_centres,
    remove_box_bias,
)
from roadsync.localize.motion import bridge_weak_rows, track_headings
from roadsync.localize.priors import (
    IDEAL_COLUMNS,
    PRIOR_COLUMNS,
    PRIOR_SD_COLUMNS,
    with_size_prior,
)
from roadsync.localize.size import track_sizes as estimate_sizes
from roadsync.localize.size import unknown_class

__all__ = ["localize_tracks", "track_footprints"]

FloatArray = NDArray[np.float64]


def track_footprints(
    cam: PinholeCamera,
    tracks: pd.DataFrame,
    passes: int = 1,
    *,
    track_sizes: bool = False,
    box_bias: tuple[float, ...] = NO_BIAS,
    lens_passes: int = 2,
) -> FloatArray:
    """Footprint centres (n, 2) of tracked boxes: the heading of travel from the track
    itself (first from the box bottoms, then from the centres), and the vehicle's size
    from its class prior or, with ``track_sizes``, estimated per track from all its
    whole boxes (``size.estimate_track_sizes``, from a generic vehicle's prior)
    for the tracks without a known class (measured on generated scenes: with a known
    class its prior places vehicles better than an estimate from boxes whose heading of
    travel is a few degrees off; without one, the estimate halves the error)."""
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    ids, times = tracks["track_id"].to_numpy(), tracks["timestamp"].to_numpy(float)
    with_prior = with_size_prior(tracks)
    length, width, height = (with_prior[c].to_numpy(float) for c in PRIOR_COLUMNS)
    spread = tuple(with_prior[c].to_numpy(float) for c in PRIOR_SD_COLUMNS)
    if not cam.dist:
        ideal = boxes
    elif all(c in tracks.columns for c in IDEAL_COLUMNS):
        ideal = tracks[list(IDEAL_COLUMNS)].to_numpy(float)
    else:
        ideal = ideal_boxes(cam, boxes)
    points = bottom_centres(
        cam.without_distortion(),
        remove_box_bias(ideal, box_bias, cam.width, cam.height) if any(box_bias) else ideal,
    )
    for _ in range(max(1, passes)):
        heading = track_headings(ids, times, points, cam.heading_deg)
        points = footprint_centres(
            cam,
            boxes,
            heading,
            length,
            width,
            height,
            size_sd_m=spread,
            ideal_px=ideal,
            box_bias=box_bias,
            lens_passes=lens_passes,
        )
    unknown = unknown_class(tracks) if track_sizes else np.zeros(len(tracks), bool)
    if unknown.any():
        heading = track_headings(ids, times, points, cam.heading_deg)
        plain = remove_box_bias(boxes, box_bias, cam.width, cam.height)
        codes, size, sd = estimate_sizes(cam, tracks, plain, heading)
        length, width, height = (
            np.where(unknown, size[codes, k], x) for k, x in enumerate((length, width, height))
        )
        spread = tuple(np.where(unknown, sd[codes, k], x) for k, x in enumerate(spread))
        points = footprint_centres(
            cam,
            boxes,
            heading,
            length,
            width,
            height,
            size_sd_m=spread,
            ideal_px=ideal,
            box_bias=box_bias,
            lens_passes=lens_passes,
        )
        heading = track_headings(ids, times, points, cam.heading_deg)
        points = footprint_centres(
            cam,
            boxes,
            heading,
            length,
            width,
            height,
            size_sd_m=spread,
            ideal_px=ideal,
            box_bias=box_bias,
            lens_passes=lens_passes,
        )
    # a box cut by the image bottom (or wider than the image) is placed through the
    # vehicle's height or size prior, metres off for a truck under a low pole: where the
    # same track has whole boxes a moment before or after, its motion places it better
    # (twice the margin at the bottom: a noisy clipped edge that lands just inside must
    # not anchor its neighbours)
    m = BORDER_MARGIN_PX
    weak = (boxes[:, 3] >= cam.height - 2.0 * m) | (
        (boxes[:, 0] <= m) & (boxes[:, 2] >= cam.width - m)
    )
    if weak.any():
        points = bridge_weak_rows(ids, times, points, ~weak)
    return points


def localize_tracks(camera: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    """lat/lon of each row's footprint centre, rows in the input's order.

    ``timestamp`` is returned on the site clock (camera time minus time_offset_s). Rows
    that cannot be localised get NaN lat/lon and say why in ``flag``: ``outside_image``
    (a box wholly outside the camera's image: never extrapolated), ``empty_box`` (zero or
    negative size, or not finite), ``above_horizon`` (the box's ground point is not on
    the road); ``flag`` is empty for the others.
    """
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    finite = np.isfinite(boxes).all(axis=1)
    with np.errstate(invalid="ignore"):
        empty = ~finite | (boxes[:, 0] >= boxes[:, 2]) | (boxes[:, 1] >= boxes[:, 3])
        outside = ~empty & (
            (boxes[:, 2] <= 0)
            | (boxes[:, 3] <= 0)
            | (boxes[:, 0] >= camera.width)
            | (boxes[:, 1] >= camera.height)
        )
    ok = ~(empty | outside)
    cam = camera.pinhole()
    plane = TangentPlane(camera.lat, camera.lon)
    en = np.full((len(tracks), 2), np.nan)
    if camera.model == "paper-lphi":
        p = PaperParams(camera.vfov_deg, camera.pitch_deg, camera.height_m, camera.heading_deg)
        d, a = paper_distance_bearing(
            0.5 * (boxes[ok, 0] + boxes[ok, 2]), boxes[ok, 3], camera.width, camera.height, p
        )
        lat_ok, lon_ok = paper_geodetic(d, a, camera.lat, camera.lon)
        en[ok] = np.asarray(plane.enu(lat_ok, lon_ok))[..., :2].reshape(-1, 2)
    elif ok.any():
        en[ok] = track_footprints(cam, tracks[ok], box_bias=camera.box_bias)
    lat, lon = plane.geodetic(en[:, 0], en[:, 1])
    flag = np.where(empty, "empty_box", np.where(outside, "outside_image", ""))
    flag = np.where(ok & ~np.isfinite(en).all(axis=1), "above_horizon", flag)
    out = pd.DataFrame(
        {
            "timestamp": tracks["timestamp"].to_numpy(float) - camera.time_offset_s,
            "track_id": tracks["track_id"].to_numpy(),
            "lat": lat,
            "lon": lon,
            "east_m": en[:, 0],
            "north_m": en[:, 1],
            "flag": flag,
        }
    )
    return out
