"""From tracked boxes to vehicles on the map: the ``localize`` step.

``track_footprints`` places every box of a set of tracks (headings of travel from each
track, sizes from the class priors or estimated per track, boxes cut by the border
bridged from their track); ``localize_tracks`` turns a calibrated camera and camera
tracks into lat/lon per row (the paper's model, ``paper-lphi``, uses L_phi on the box's
bottom centre instead).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.boxes import NO_BIAS, project_boxes
from roadsync.geometry.camera import PinholeCamera, ideal_boxes
from roadsync.geometry.geodesy import TangentPlane
from roadsync.geometry.paper import PaperParams, paper_distance_bearing, paper_geodetic
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.localize.footprint import (
    BORDER_MARGIN_PX,
    HEADING_SIGMA_DEG,
    bottom_centres,
    footprint_centres,
    remove_box_bias,
    unclipped_edges,
)
from roadsync.localize.motion import (
    STRAIGHT_SD_M,
    NearestDirections,
    TrackRows,
    _in_track_order,
    finite_rows,
    lane_directions,
    segments,
)
from roadsync.localize.priors import (
    IDEAL_COLUMNS,
    PRIOR_COLUMNS,
    PRIOR_SD_COLUMNS,
    SIZE_PRIOR_SD,
    SIZE_PRIORS,
    with_size_prior,
)
from roadsync.localize.size import known_class, track_sizes_of
from roadsync.localize.smooth import JERK, Smoothed, noise_scale, smooth_tracks

__all__ = ["VehicleEstimate", "estimate_vehicles", "localize_tracks", "track_footprints"]

FloatArray = NDArray[np.float64]


def _ideal(cam: PinholeCamera, tracks: pd.DataFrame, boxes: FloatArray) -> FloatArray:
    """The boxes without the lens (the boxes as they are for a camera without one; the
    tracks' ideal columns where ``with_ideal_boxes`` added them)."""
    if not cam.dist:
        return boxes
    if all(c in tracks.columns for c in IDEAL_COLUMNS):
        return tracks[list(IDEAL_COLUMNS)].to_numpy(float)
    return ideal_boxes(cam, boxes)


def track_footprints(
    cam: PinholeCamera,
    tracks: pd.DataFrame,
    *,
    box_bias: tuple[float, ...] = NO_BIAS,
    lens_passes: int = 2,
    ideal_px: FloatArray | None = None,
) -> FloatArray:
    """Footprint centres (n, 2) of tracked boxes, each box on its own: the heading of
    travel from the track itself (from the box bottoms), the vehicle's size from its
    class prior (``estimate_vehicles`` does the per-track sizes and the smoothing).
    ``ideal_px``: the boxes without the lens, when the caller has them already."""
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    ids, times = tracks["track_id"].to_numpy(), tracks["timestamp"].to_numpy(float)
    with_prior = with_size_prior(tracks)
    length, width, height = (with_prior[c].to_numpy(float) for c in PRIOR_COLUMNS)
    sd_l, sd_w, sd_h = (with_prior[c].to_numpy(float) for c in PRIOR_SD_COLUMNS)
    ideal = _ideal(cam, tracks, boxes) if ideal_px is None else ideal_px
    return _footprints(
        cam,
        boxes,
        TrackRows(ids, times),
        (length, width, height),
        (sd_l, sd_w, sd_h),
        ideal,
        box_bias=box_bias,
        lens_passes=lens_passes,
    )


def _footprints(
    cam: PinholeCamera,
    boxes: FloatArray,
    tracks: TrackRows,
    size: tuple[FloatArray, FloatArray, FloatArray],
    spread: tuple[FloatArray, FloatArray, FloatArray],
    ideal: FloatArray,
    *,
    box_bias: tuple[float, ...],
    lens_passes: int,
    bottom: FloatArray | None = None,
) -> FloatArray:
    """``track_footprints`` of arrays (``tracks``: the rows' tracks and times; ``bottom``:
    the ground points under the boxes' bottom centres, when the caller has them)."""
    points = bottom
    if points is None:
        points = bottom_centres(
            cam.without_distortion(),
            remove_box_bias(ideal, box_bias, cam.width, cam.height) if any(box_bias) else ideal,
        )
    heading = tracks.headings(points, cam.heading_deg)
    points = footprint_centres(
        cam,
        boxes,
        heading,
        *size,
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
    weak = _weak_rows(cam, boxes)
    if weak.any():
        points = tracks.bridge(points, ~weak)
    return points


def _weak_rows(cam: PinholeCamera, boxes: FloatArray) -> NDArray[np.bool_]:
    """The boxes cut by the image's bottom (within twice the margin) or wider than it."""
    m = BORDER_MARGIN_PX
    return (boxes[:, 3] >= cam.height - 2.0 * m) | (
        (boxes[:, 0] <= m) & (boxes[:, 2] >= cam.width - m)
    )


# the contract's optional output columns, in this order
EXTRA_COLUMNS = ("speed_mps", "heading_deg", "length_m", "width_m", "height_m", "sigma_m")

# the footprint's own error beside the pixel noise per row, metres (the error a wrong
# size or heading leaves, shared along a track, is ``_systematic_sigma``'s)
MODEL_SIGMA_M = 0.1
# a box cut by the border is placed from its other edges and the size: how far off
CUT_SIGMA_M = (1.5, 0.5)  # along the line of sight, across
# ... unless whole boxes of its track are this near in time: then it is left to the
# motion (a noise that gives it no weight)
BRIDGE_S = 1.5
BRIDGED_SIGMA_M = 100.0
# a box edge's noise: pixels plus a share of the box's size (detectors' jitter)
EDGE_SIGMA_PX = 1.5
EDGE_SIGMA_REL = 0.02
# the slowest a vehicle moves for its velocity to give its heading (m/s)
MIN_HEADING_SPEED_MPS = 0.5
# and the largest error of the velocity's direction for it to give the heading (degrees)
HEADING_SD_DEG = 5.0


@dataclass(frozen=True)
class VehicleEstimate:
    """Per row (in the input's order) of ``estimate_vehicles``: footprint centre (n, 2,
    camera ENU), velocity (n, 2, m/s; NaN unsmoothed), heading of travel (degrees,
    clockwise from north; the sign unknown for a vehicle never seen moving), size (the
    vehicle's, per track), and the 1-sigma of the position (the RMS of its 2D error)
    given the camera."""

    position_en: FloatArray
    velocity_en: FloatArray
    heading_deg: FloatArray
    length_m: FloatArray
    width_m: FloatArray
    height_m: FloatArray
    sigma_m: FloatArray


def _row_noise(
    cam: PinholeCamera,
    boxes: FloatArray,
    points: FloatArray,
    weak: NDArray[np.bool_],
    px: float,
    bridged: NDArray[np.bool_] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Each row's position noise (1-sigma, metres) along the camera's line of sight and
    across it: a box edge's pixel noise through the ground's depression angle (along:
    (R^2 + H^2) / (H f) per pixel at ground range R, pole height H) and its column
    (across: sqrt(R^2 + H^2) / f), the footprint model's own error, and a cut box's;
    ``bridged``: cut boxes near whole ones of their track, which the motion places
    better than their own edges do (they weigh nothing)."""
    r2 = np.einsum("ij,ij->i", points, points) + cam.height_m**2
    fy = cam.focal_px
    fx = cam.focal_px * cam.aspect
    h_px = np.clip(boxes[:, 3] - boxes[:, 1], 1.0, None)
    w_px = np.clip(boxes[:, 2] - boxes[:, 0], 1.0, None)
    along = (px + EDGE_SIGMA_REL * h_px) * r2 / (max(cam.height_m, 0.5) * fy)
    across = (px + EDGE_SIGMA_REL * w_px) * np.sqrt(r2) / fx
    along = np.hypot(along, MODEL_SIGMA_M)
    across = np.hypot(across, MODEL_SIGMA_M)
    along = np.where(weak, np.hypot(along, CUT_SIGMA_M[0]), along)
    across = np.where(weak, np.hypot(across, CUT_SIGMA_M[1]), across)
    if bridged is not None:
        along = np.where(bridged, BRIDGED_SIGMA_M, along)
        across = np.where(bridged, BRIDGED_SIGMA_M, across)
    return along, across


def _systematic_sigma(
    place: Callable[..., FloatArray],
    heading_deg: FloatArray,
    size: tuple[FloatArray, FloatArray, FloatArray],
    spread: tuple[FloatArray, ...],
    heading_sd_deg: FloatArray,
) -> FloatArray:
    """The part of a row's position error that its track shares and smoothing does not
    average away (RMS, metres): the vehicle's size against the one assumed and its
    heading's error, each carried through the footprint's closed form at the row's own
    box and view (``place(heading, length, width, height)``: the centres, without the
    lens passes). A length error moves the centre by up to half of it along the
    vehicle's axis when the vehicle is seen end on and by almost nothing when it is seen
    from the side, whose two vertical edges hold its ends; the secants of one standard
    deviation either way, squared and averaged, so the corner that the box's edges hold
    may change between them. Measured on exact projections of cars whose sizes vary as
    the car prior says (``tests/localize/test_sigma.py``): 71-74 % of the rows within
    sigma_m, where half the spreads for every view (and 0.1 m for the model's own error,
    which this propagation is) left 83-86 % within it, too wide from the side."""
    values = [np.asarray(x, dtype=float) for x in (heading_deg, *size)]
    sds = [np.asarray(x, dtype=float) for x in (heading_sd_deg, *spread[:3])]
    base = place(*values)
    var = np.zeros(len(base))
    for k, sd in enumerate(sds):
        for sign in (1.0, -1.0):
            args = list(values)
            args[k] = values[k] + sign * sd
            if k > 0:  # a size stays positive
                args[k] = np.maximum(args[k], 0.1)
            moved = place(*args) - base
            var += 0.5 * np.einsum("ij,ij->i", moved, moved)
    # where the closed form gives no centre for a size (a box whose bottom is at the
    # horizon: the smoother may still place the row), the bound for any view: half the
    # length and width off along the vehicle's axes, the corner turned about the centre
    turn = 0.5 * values[1] * np.radians(sds[0])
    bound = (0.5 * sds[1]) ** 2 + (0.5 * sds[2]) ** 2 + turn**2
    return np.sqrt(np.where(np.isfinite(var), var, bound))


# a track's view changes little within this many seconds: the size's share of the
# error (``_systematic_sigma``) is evaluated once per step of each track's age
SIGMA_STEP_S = 0.5


def _sampled_systematic(
    cam: PinholeCamera,
    boxes: FloatArray,
    ideal: FloatArray,
    box_bias: tuple[float, ...],
    tracks: TrackRows,
    weak: NDArray[np.bool_],
    bridged: NDArray[np.bool_],
    causal: bool,
    heading: FloatArray,
    size: tuple[FloatArray, FloatArray, FloatArray],
    spread: tuple[FloatArray, ...],
    heading_sd: FloatArray,
) -> FloatArray:
    """``_systematic_sigma`` of rows sorted by (track, time), evaluated on a sample: each
    track's first whole row in each ``SIGMA_STEP_S`` of its age and wherever the border
    starts or stops cutting one of its box's edges, and every cut row that the motion
    does not bridge (placed from its own box); every other row takes its
    track's last sampled whole row's (the first one after it where none is before, not
    causally). A cut box left to the motion sits where its track's whole boxes put it:
    their error of size, not its own box's (measured on the long focus, seed 0, whose
    entering vehicles are cut: 1.63 m median sigma against 0.12 m of error)."""
    n = len(boxes)
    ids, times = tracks.codes, tracks.times
    step = np.floor((times - times[tracks.index.lo]) / SIGMA_STEP_S)
    # and where the image border starts or stops cutting an edge (the size's share of a
    # box cut at the side is several times a whole one's)
    clipped = unclipped_edges(boxes, cam.width, cam.height) @ np.array([1, 2, 4, 8])
    whole = np.flatnonzero(~weak)
    first = np.ones(len(whole), bool)
    first[1:] = (
        (ids[whole][1:] != ids[whole][:-1])
        | (step[whole][1:] != step[whole][:-1])
        | (clipped[whole][1:] != clipped[whole][:-1])
    )
    sample = np.zeros(n, bool)
    sample[whole[first]] = True
    sample |= weak & ~bridged
    at = np.flatnonzero(sample)

    def of(x: FloatArray) -> FloatArray:
        return np.broadcast_to(np.asarray(x, dtype=float), (n,))[at]

    sd_at = tuple(of(x) for x in spread)

    def place(heading_deg: FloatArray, *dims: FloatArray) -> FloatArray:
        return footprint_centres(
            cam, boxes[at], heading_deg, *dims, size_sd_m=sd_at, ideal_px=ideal[at],
            box_bias=box_bias, lens_passes=0,
        )  # fmt: skip

    own = np.full(n, np.nan)
    own[at] = _systematic_sigma(
        place, of(heading), tuple(of(x) for x in size), sd_at, of(heading_sd)
    )
    filled = tracks.fill_forward(np.where(weak, np.nan, own), backward=not causal)
    return np.where(weak & ~bridged, own, np.where(np.isfinite(filled), filled, own))


def _travel_headings(
    ids: NDArray,
    times: FloatArray,
    smoothed: Smoothed,
    default_deg: float,
    causal: bool,
    weak: NDArray[np.bool_],
    *,
    tracks: TrackRows | None = None,
    heading_sd_deg: FloatArray | None = None,
    shape: Callable[[NDArray[np.bool_]], FloatArray] | None = None,
) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """Heading of travel, and where it is the vehicle's own (its velocity's): the
    smoothed velocity's where the vehicle moves fast enough for it to be sure;
    elsewhere (slow or standing) the track's axis of motion on the smoothed positions
    (``track_headings``: the displacement over a few seconds, the axis of a straight
    track, the heading it had when it last moved or its lane's), turned to the way the
    vehicle goes (``_travel_sign``). A sure velocity that goes against that way (a box
    cut by the border, placed from a size it does not show, can run backwards) takes
    the axis too. On a straight track (``motion.straight_axes_sorted``) the rows that
    keep to its line take its axis, surer than their velocity (not causally). ``weak``:
    the rows whose box the image border cuts. ``causal``: from the rows before only.
    ``tracks``: the rows' ``TrackRows`` (of ``ids`` and ``times``) and
    ``heading_sd_deg``: ``smoothed.heading_sd_deg()``, where the caller has them.
    ``shape`` (causal): the axis its box's shape shows for the rows of a mask (NaN where
    it tells none), for a standing vehicle that nothing else orients yet.
    Also each row's own heading, the one before the straight track's axis (what the kind
    of a vehicle is judged on, see ``_estimate_sorted``)."""
    if tracks is None:
        tracks = TrackRows(ids, times)
    v = smoothed.velocity_en
    speed = smoothed.speed_mps
    if heading_sd_deg is None:
        heading_sd_deg = smoothed.heading_sd_deg()
    with np.errstate(invalid="ignore"):
        sure = (heading_sd_deg <= HEADING_SD_DEG) & (speed >= MIN_HEADING_SPEED_MPS)
    own = np.degrees(np.arctan2(v[:, 0], v[:, 1])) % 360.0
    # causal: NaN where nothing tells (the traffic there not seen yet)
    axis = tracks.headings(
        smoothed.position_en,
        np.nan if causal else default_deg,
        causal=causal,
        noise_m=smoothed.sigma_m if causal else None,
    )
    if causal:
        # a vehicle entering a place no traffic has gone by yet: its own velocity where
        # it moves beyond its error (a strictly causal lane knows nothing there), else
        # the axis its box's shape shows (a bus queued across the view is no bus seen
        # end-on), else the camera's heading; each turned to the way it goes, below
        vsd = np.fmax(smoothed.velocity_sd_mps[:, 0], smoothed.velocity_sd_mps[:, 1])
        with np.errstate(invalid="ignore"):
            moves = speed >= np.fmax(vsd, MIN_HEADING_SPEED_MPS)
        fill = np.where(moves, own, np.nan)
        lone = ~np.isfinite(axis) & ~moves
        if shape is not None and lone.any():
            fill[lone] = shape(lone)
        fill = np.where(np.isfinite(fill), fill, float(default_deg))
        axis = np.where(np.isfinite(axis), axis, fill)
    towards = _travel_sign(tracks, smoothed, causal, weak, speed)
    known = np.isfinite(towards)
    flip = known & (np.cos(np.radians(axis - towards)) < 0.0)
    axis = np.where(flip, axis + 180.0, axis) % 360.0
    with np.errstate(invalid="ignore"):
        own_ok = sure & (~known | (np.cos(np.radians(own - towards)) >= 0.0))
    plain = np.where(own_ok, own, axis)
    if not causal:
        # a straight track's axis, from all its rows, is surer than the velocity of any
        # one of them: at a track's ends (a box entering the view, the smoother's one
        # side) the velocity can turn by 90 degrees and more while its error seems
        # small (real-tracker preset, seed 0: the axis on the line took cam-east, south
        # and west from 5.2-5.7 to 3.7-4.5 degrees RMS); rows off the line (a turn at
        # the track's end) keep the velocity's. The rows stay the vehicle's own (their
        # velocity is sure) for the sizes.
        line, off = tracks.straight(smoothed.position_en)
        line = np.where(np.cos(np.radians(line - axis)) < 0.0, line + 180.0, line) % 360.0
        with np.errstate(invalid="ignore"):
            on_line = np.isfinite(line) & (np.abs(off) <= 2.0 * STRAIGHT_SD_M)
        return np.where(on_line, line, plain), own_ok, plain
    return plain, own_ok, plain


# the axes a box's shape is tried at (degrees, sign-free), and how much better (in the sum
# of squared edge residuals over their noise) the best must be than the camera's axis
SHAPE_AXES_DEG = np.arange(0.0, 180.0, 15.0)
SHAPE_MARGIN = 4.0


def _shape_axes(
    cam: PinholeCamera,
    boxes: FloatArray,
    ideal: FloatArray,
    box_bias: tuple[float, ...],
    size: FloatArray,
    pixel_sigma_px: float = EDGE_SIGMA_PX,
    cut_ok: NDArray[np.bool_] | None = None,
) -> FloatArray:
    """The axis (degrees, sign-free) at which each box (n, 4; ``ideal``: its edges with
    the lens taken out) is best explained as the bounding box of a vehicle of ``size``
    (n, 3) standing on the road: each of ``SHAPE_AXES_DEG`` placed (``footprint_centres``)
    and projected back through the lens (``project_boxes``), compared with the box less
    the detector's bias at the edge noise (``pixel_sigma_px`` plus 2 % of its size);
    NaN where the camera's own axis explains the box within ``SHAPE_MARGIN`` of the best
    (it is the default), or where the image border cuts the box unless ``cut_ok`` (its
    size is its known class's): a cut box of a vehicle whose size is a guess turns to fit
    the guess (on the real site's cam-south1 the
    tractor and trailer cut by the left border for their whole stay, class-free, took
    axes that their two or three edges fitted at a car's size, 2.65 -> 2.77 m within 60 m
    causally; with its class known, a cut box of the right size still tells: the default
    scene's buses queued at the border, 0.44 -> 0.57 m without them, seed 0 cam-north).
    From the front and from behind, a vehicle turned by theta and by -theta against the
    line of sight shows nearly the same box: the answer may be that mirror image."""
    n = len(boxes)
    out = np.full(n, np.nan)
    if n == 0:
        return out
    # compared as detected: through the lens, the detector's bias taken out (the ideal
    # edges of a distorted box are its undistorted midpoints, up to px off the
    # undistorted corners' bounding box)
    seen = remove_box_bias(boxes, box_bias, cam.width, cam.height) if any(box_bias) else boxes
    free = unclipped_edges(boxes, cam.width, cam.height)
    span = np.column_stack([seen[:, 2] - seen[:, 0], seen[:, 3] - seen[:, 1]])
    noise = pixel_sigma_px + EDGE_SIGMA_REL * np.clip(span, 1.0, None)[:, [0, 1, 0, 1]]
    axes = np.append(SHAPE_AXES_DEG, cam.heading_deg % 180.0)
    cost = np.full((len(axes), n), np.inf)
    for k, axis in enumerate(axes):
        h = np.full(n, axis)
        centre = footprint_centres(
            cam, boxes, h, size[:, 0], size[:, 1], size[:, 2], ideal_px=ideal,
            box_bias=box_bias, lens_passes=1,
        )  # fmt: skip
        pred = project_boxes(cam, centre, h, size, lens=bool(cam.dist))
        r = np.where(free, (pred - seen) / noise, 0.0)
        with np.errstate(invalid="ignore"):
            c = np.einsum("ij,ij->i", r, r)
        cost[k] = np.where(np.isfinite(c), c, np.inf)
    best = np.argmin(cost[:-1], axis=0)
    lowest = cost[best, np.arange(n)]
    shown = free.all(axis=1)
    if cut_ok is not None:
        shown |= cut_ok & free.any(axis=1)
    sure = shown & np.isfinite(lowest) & (lowest + SHAPE_MARGIN < cost[-1])
    out[sure] = axes[best[sure]]
    return out


def _travel_heading(
    ids: NDArray,
    times: FloatArray,
    smoothed: Smoothed,
    default_deg: float,
    causal: bool,
    weak: NDArray[np.bool_],
    *,
    tracks: TrackRows | None = None,
    heading_sd_deg: FloatArray | None = None,
    shape: Callable[[NDArray[np.bool_]], FloatArray] | None = None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``_travel_headings`` without each row's own heading."""
    heading, own_ok, _ = _travel_headings(
        ids, times, smoothed, default_deg, causal, weak,
        tracks=tracks, heading_sd_deg=heading_sd_deg, shape=shape,
    )  # fmt: skip
    return heading, own_ok


# a track's way of travel from its lane's traffic: cell size (m) and agreement
LANE_CELL_M = 4.0
LANE_AGREEMENT = 0.8


def _travel_sign(
    tracks: TrackRows,
    smoothed: Smoothed,
    causal: bool,
    weak: NDArray[np.bool_],
    speed: FloatArray,
) -> FloatArray:
    """Which way each row's vehicle goes (degrees, signed; NaN where nothing tells), from
    the best evidence its track has, each row taking its track's nearest row with it:
    (1) the way the path of its whole boxes (not cut by the border) went over a few
    metres (``travel_directions``); (2) for a track whose whole boxes never went that
    far, the way its lane's traffic goes where it goes one way (``lane_directions``,
    from the rows that (1) oriented: many vehicles' paths over metres outweigh the
    velocity of a fragment's few boxes, which a real tracker's entering or
    re-identified boxes make run backwards at several times its stated error: on the
    real-tracker preset's cam-west, seed 0, the lane first halved the rows off by more
    than 90 degrees, 0.16 -> 0.08 %, heading RMSE 8.87 -> 7.52 degrees, where letting a
    velocity at four times its error come before the lane gave 9.05 degrees; the cost:
    a fragment of the lighter direction within about 8 m of a busy one-way flow takes
    that flow's way, however sure its velocity); (2b) where the lane's cells hold both
    ways (a two-way road: the cells are metres wide), the way the oriented rows within
    half a lane of its whole rows go, pooled over the track, where they agree as (2) asks
    (``motion.nearest_directions``; with (7), on seed 0 of the class-free, default and
    real-tracker presets: real-tracker cam-west 7.30 -> 5.47 degrees RMS, cam-south 6.04
    -> 5.17, class-free cam-west 3.73 -> 3.02, default cam-north 3.50 -> 2.87, no camera
    worse; most of it single boxes and fragments of a few rows turned by 180 degrees);
    (3) its whole boxes' velocity where the speed is twice its error (the smoother
    carries a cut box's error into its whole neighbours' velocity: measured on a trailer
    entering cut from the bottom, whose velocity ran backwards for 3 s, so the path over
    metres comes first); (4) its cut boxes' velocity, where twice its error; (5) a track
    still without one (where the traffic goes several ways): its velocity where the
    speed is at least its error (the likelier way); (6) else its velocity's whatever its
    error; (7) a track without a velocity (a single box) the way most of the nearest
    oriented rows go, however few agree. ``causal``: rows before only (the lanes from the
    rows at or before each row's time), the lane after (3), (4) and (5), neither (2b) nor
    (7) (they pool a track's rows, the later ones too). ``tracks``: the rows' tracks and
    times; ``speed``: ``smoothed.speed_mps``."""
    v = smoothed.velocity_en
    vdir = np.degrees(np.arctan2(v[:, 0], v[:, 1]))
    vsd = np.fmax(smoothed.velocity_sd_mps[:, 0], smoothed.velocity_sd_mps[:, 1])
    with np.errstate(invalid="ignore"):
        signed = speed >= 2.0 * vsd
        likelier = (speed >= vsd) & (speed > 0.0)
        some = np.isfinite(vdir) & (speed > 0.0)
    whole = ~np.asarray(weak, bool)
    path = np.full(len(tracks), np.nan)
    if whole.any():
        pos_whole = np.compress(whole, smoothed.position_en, axis=0)
        path[whole] = tracks.subset(whole).directions(pos_whole, causal=causal)
    towards = tracks.fill_forward(path, backward=not causal)
    # causal: a row's path is known only once its vehicle went a few metres, so where
    # vehicles enter the view the lanes hold mostly the traffic leaving it (the likely
    # cause; measured: with the lane first, causal heading up to 30.7 deg RMS against
    # 26.6 on the generated intersections); the lane comes after the velocity there
    # the lane's way (None), the nearest oriented rows' ("near": (2b)) and, last, the
    # way most of the nearest rows go, however few agree ("any": (7))
    lane_first = (None, "near", signed & whole, signed, likelier, some, "any")
    # causal: not the nearest rows' steps, which pool a track's rows, its later ones too
    live = (signed & whole, signed, likelier, None, some)
    nearest: NearestDirections | None = None  # built once, on the first question
    for use in live if causal else lane_first:
        if np.isfinite(towards).all():
            break
        rest = ~np.isfinite(towards)
        if use is None or isinstance(use, str):  # the lane's traffic, the nearest rows'
            placed = np.isfinite(path)
            if placed.any():
                pos = smoothed.position_en
                if use is None:
                    # causal: the traffic that went there by then only
                    towards[rest] = lane_directions(
                        np.compress(placed, pos, axis=0),
                        path[placed],
                        np.compress(rest, pos, axis=0),
                        LANE_CELL_M,
                        LANE_AGREEMENT,
                        times=tracks.times[placed] if causal else None,
                        query_times=tracks.times[rest] if causal else None,
                    )
                else:
                    # (2b) from the places of its whole boxes only (a cut box's can be
                    # metres off: a trailer cut for its whole track took the opposite
                    # lane's way, where its cut boxes' velocity, (4), had it right);
                    # (7) a single box has nothing better than its own place
                    near = use == "near"
                    query = pos[rest]
                    if near:
                        query = np.where(whole[rest, None], query, np.nan)
                    if nearest is None:
                        nearest = NearestDirections(np.compress(placed, pos, axis=0), path[placed])
                    towards[rest] = nearest(
                        query, tracks.codes[rest], min_agreement=LANE_AGREEMENT if near else 0.0
                    )
            continue
        more = tracks.fill_forward(np.where(use, vdir, np.nan), backward=not causal)
        towards = np.where(rest, more, towards)
    return towards


def estimate_vehicles(
    cam: PinholeCamera,
    tracks: pd.DataFrame,
    *,
    box_bias: tuple[float, ...] = NO_BIAS,
    smooth: bool = True,
    causal: bool = False,
    pixel_sigma_px: float | None = None,
    jerk: float = JERK,
    sizes: str = "kind",
    positions_only: bool = False,
) -> VehicleEstimate:
    """Every row's vehicle: footprint centre, velocity, heading, size and its 1-sigma.

    Two passes over the tracks. (1) Footprints from the heading of each track's motion
    and the class prior's size (a car's without a class), smoothed
    (``smooth.smooth_tracks``, with each row's noise from the camera's geometry); the
    residuals give the factor by which that noise is off for this camera's detector.
    (2) The heading of travel from the smoothed velocity; with ``sizes="kind"`` each
    track without a known class gets the typical size of the kind its whole boxes show
    at those headings (``size.track_sizes``: the likeliest of a car, van, truck or bus;
    a known class keeps its typical size; ``"fitted"``: the size fitted to its boxes;
    ``"none"``: a car's); footprints again, smoothed with the noise rescaled. A box cut
    by the border near whole boxes of its track is left to the motion; one far from any
    is placed from the track's size, weighing less.
    ``causal``: the Kalman filter instead of the smoother, headings from the past only,
    a track's kind chosen again as it ages from its rows so far (``_causal_sizes``: a
    live feed has not yet seen the track's later boxes), the noise not rescaled from the
    residuals; the lanes' directions from the traffic at or before each row's time only:
    strictly causal, every row from the rows at or before its time (of every track).
    ``smooth=False``: each box on its own (cut boxes bridged from their track's whole
    ones, before and after), the heading from its track's motion; ``causal`` has no
    effect there. ``positions_only`` (smoothed): the positions, velocities and
    sizes only, the headings and sigmas NaN (the last heading pass left out, a caller
    such as the sync's error model wants where the vehicles are).
    """
    if sizes not in ("kind", "fitted", "none"):
        raise ValueError(f"sizes: expected 'kind', 'fitted' or 'none', got {sizes!r}")
    order, rows = _sorted_rows(tracks)
    est = _estimate_sorted(
        cam,
        rows,
        box_bias=box_bias,
        smooth=smooth,
        causal=causal,
        pixel_sigma_px=pixel_sigma_px,
        jerk=jerk,
        sizes=sizes,
        positions_only=positions_only,
    )
    if order is None:  # fresh arrays, as the sorted rows' would be
        return VehicleEstimate(*(np.array(getattr(est, f.name)) for f in fields(est)))
    return _unsorted(est, order)


def _unsorted(est: VehicleEstimate, order: NDArray | None) -> VehicleEstimate:
    """An estimate of rows sorted by ``order`` (None: the identity) in their own order."""
    if order is None:
        return est
    back = np.empty(len(order), np.int64)
    back[order] = np.arange(len(order))
    return VehicleEstimate(*(np.take(getattr(est, f.name), back, axis=0) for f in fields(est)))


@dataclass(frozen=True)
class _Rows:
    """The estimator's rows, sorted by (track, time): boxes (n, 4), their tracks and
    times, the size prior and its spread (the class's, or the input's prior columns),
    the boxes without the lens where the input had them (its ideal columns), the rows
    without a known class (``size.unknown_class``) and each track's known class (its
    first row's, ``size.known_class``; "" for none)."""

    boxes: FloatArray
    tracks: TrackRows
    prior: tuple[FloatArray, FloatArray, FloatArray]
    spread: tuple[FloatArray, FloatArray, FloatArray]
    ideal: FloatArray | None
    unknown: NDArray[np.bool_]
    known: NDArray[np.object_]


def _sorted_rows(
    tracks: pd.DataFrame, ok: NDArray[np.bool_] | None = None, boxes: FloatArray | None = None
) -> tuple[NDArray | None, _Rows]:
    """The rows ``ok`` (default: all) of ``tracks`` as the estimator takes them, and
    their order (None: in order already): tracks numbered by first appearance among those
    rows, each column read once (``boxes``: the tracks' boxes, when the caller has them).
    The same as ``estimate_vehicles`` on ``tracks[ok]`` sorting its rows and reading its
    columns, its priors and its classes (``with_size_prior``, ``size.unknown_class``,
    ``size.track_sizes``)."""
    sel = None if ok is None or ok.all() else np.flatnonzero(ok)

    def take(x: NDArray) -> NDArray:
        return x if sel is None else np.take(x, sel, axis=0)

    if boxes is None:
        boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    boxes = take(boxes)
    codes = np.asarray(pd.factorize(tracks["track_id"])[0])
    if sel is not None:  # numbered again by first appearance among the rows kept
        sub, codes = codes[sel], np.full(len(sel), -1, np.int64)
        codes[sub >= 0] = pd.factorize(sub[sub >= 0])[0]
    times = take(tracks["timestamp"].to_numpy(float))
    order = None if _in_track_order(codes, times) else np.lexsort((times, codes))

    def sort(x: NDArray) -> NDArray:
        return take(x) if order is None else np.take(take(x), order, axis=0)

    if order is not None:
        boxes, codes, times = np.take(boxes, order, axis=0), codes[order], times[order]
    n = len(codes)
    ideal = None
    if all(c in tracks.columns for c in IDEAL_COLUMNS):
        ideal = sort(tracks[list(IDEAL_COLUMNS)].to_numpy(float))
    # classes: each distinct name looked up once
    if "class" in tracks.columns:
        cls, names = pd.factorize(tracks["class"])
        cls = sort(np.asarray(cls))
        names_obj = np.asarray(names, dtype=object)
        # as unknown_class reads them (the column as the estimator's frame infers it)
        lower = pd.Series(names_obj).astype(str).str.lower()
        known_u = np.r_[lower.isin(list(SIZE_PRIORS)).to_numpy(bool), False]
        unknown = ~known_u[cls]  # a missing class (-1): unknown
        first_known = np.array([known_class(str(x)) for x in names_obj] + [""], object)
    else:
        cls, names_obj = np.full(n, -1), np.zeros(0, object)
        unknown = np.ones(n, bool)
        first_known = np.array([""], object)
    tr = TrackRows(codes, times)
    known = first_known[cls[segments(tr.codes)[0]]]
    if all(c in tracks.columns for c in (*PRIOR_COLUMNS, *PRIOR_SD_COLUMNS)):
        prior = tuple(sort(tracks[c].to_numpy(float)) for c in PRIOR_COLUMNS)
        spread = tuple(sort(tracks[c].to_numpy(float)) for c in PRIOR_SD_COLUMNS)
    else:
        prior = _class_table(SIZE_PRIORS, names_obj, cls)
        spread = _class_table(SIZE_PRIOR_SD, names_obj, cls)
    return order, _Rows(boxes, tr, prior, spread, ideal, unknown, known)  # type: ignore[arg-type]


def _class_table(
    table: dict[str, tuple[float, float, float]], names: NDArray, cls: NDArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``priors.size_prior`` of rows with class codes ``cls`` into ``names`` (-1: none, a
    car's)."""
    car = table["car"]
    per_name = np.array([table.get(str(x).lower(), car) for x in names] + [car], dtype=float)
    rows = per_name.reshape(-1, 3)[cls]
    return rows[:, 0].copy(), rows[:, 1].copy(), rows[:, 2].copy()


def _estimate_sorted(
    cam: PinholeCamera,
    rows: _Rows,
    *,
    box_bias: tuple[float, ...],
    smooth: bool,
    causal: bool,
    pixel_sigma_px: float | None,
    jerk: float,
    sizes: str,
    positions_only: bool = False,
) -> VehicleEstimate:
    """``estimate_vehicles`` on rows sorted by (track, time) (``_sorted_rows``)."""
    boxes, tracks = rows.boxes, rows.tracks
    ids, times = tracks.codes, tracks.times
    n = len(boxes)
    length, width, height = rows.prior
    spread = rows.spread
    if not cam.dist:
        ideal = boxes
    else:
        ideal = rows.ideal if rows.ideal is not None else ideal_boxes(cam, boxes)
    plain = remove_box_bias(boxes, box_bias, cam.width, cam.height) if any(box_bias) else boxes
    weak = _weak_rows(cam, boxes)

    def place(heading: FloatArray) -> FloatArray:
        return footprint_centres(
            cam,
            boxes,
            heading,
            length,
            width,
            height,
            size_sd_m=spread,
            ideal_px=ideal,
            box_bias=box_bias,
        )

    points = bottom_centres(
        cam.without_distortion(),
        remove_box_bias(ideal, box_bias, cam.width, cam.height) if any(box_bias) else ideal,
    )
    px = pixel_sigma_px if pixel_sigma_px and np.isfinite(pixel_sigma_px) else EDGE_SIGMA_PX
    if not smooth:
        points = _footprints(
            cam,
            boxes,
            tracks,
            (length, width, height),
            spread,
            ideal,
            box_bias=box_bias,
            lens_passes=2,
            bottom=points,
        )
        heading = tracks.headings(points, cam.heading_deg)
        nan2 = np.full((n, 2), np.nan)
        along, across = _row_noise(cam, plain, points, weak, px)
        return VehicleEstimate(
            points, nan2, heading, length, width, height, np.hypot(along, across)
        )

    shapes: dict[bytes, FloatArray] = {}  # the passes ask of the same rows and sizes

    def shape(rows_mask: NDArray[np.bool_]) -> FloatArray:
        size = np.column_stack([length, width, height])[rows_mask]
        key = np.packbits(rows_mask).tobytes() + size.tobytes()
        if key not in shapes:
            shapes[key] = _shape_axes(
                cam, boxes[rows_mask], ideal[rows_mask], box_bias, size,
                pixel_sigma_px=px, cut_ok=~rows.unknown[rows_mask],
            )  # fmt: skip
        return shapes[key]

    if causal:
        # a first heading from the past motion of the box bottoms
        along, across = _row_noise(cam, plain, points, weak, px)
        first = smooth_tracks(ids, times, points, along, lateral_m=across, causal=True, jerk=jerk)
        heading, _ = _travel_heading(
            ids, times, first, cam.heading_deg, True, weak, tracks=tracks, shape=shape
        )
    else:
        heading = tracks.headings(points, cam.heading_deg)
    bridged = weak & tracks.near_reliable(~weak, BRIDGE_S, after=not causal)
    points = place(heading)
    along, across = _row_noise(cam, plain, points, weak, px, bridged)
    smoothed = smooth_tracks(ids, times, points, along, lateral_m=across, causal=causal, jerk=jerk)
    whole = ~weak & np.isfinite(smoothed.z2)
    # the factor by which the modelled noise is off for this detector, from the
    # residuals of the whole call; causally from the filter's innovations of the rows
    # so far (``_causal_noise_scale``), and taken as the factor of all the filter's
    # noises, its measurements' and its motion's alike: its gains, so its positions, do
    # not change, its covariance does (scaling the measurements' alone made the causal
    # rows beyond 120 m worse, 2.96 -> 3.36 m, in a review's 900 s default scene)
    if causal:
        scale, sigma_scale = 1.0, _causal_noise_scale(times, smoothed.z2, whole)
    else:
        scale, sigma_scale = _noise_factor(smoothed.z2[whole]), 1.0
    # the kind of a vehicle is judged on each row's own heading, not on its straight
    # track's axis: a real vehicle's path bends a little within the 0.5 m that makes it
    # straight, and its boxes' shapes follow the path (the real site's cam-south2: a van
    # judged at its track's axis became a truck, 0.50 -> 1.88 m, the camera 0.53 ->
    # 0.82 m within 60 m; generated vehicles drive straight, where nothing changes)
    heading, moving, size_heading = _travel_headings(
        ids, times, smoothed, cam.heading_deg, causal, weak, tracks=tracks, shape=shape
    )
    estimate = rows.unknown if sizes != "none" else np.zeros(n, bool)
    if estimate.any() and causal:
        size_rows, sd_rows = _causal_sizes(
            cam, tracks, rows.known, plain, heading, moving,
            np.column_stack([length, width, height]), np.column_stack(spread),
            fitted=sizes == "fitted",
        )  # fmt: skip
        length, width, height = (
            np.where(estimate, size_rows[:, k], x) for k, x in enumerate((length, width, height))
        )
        sd_l, sd_w, sd_h = (np.where(estimate, sd_rows[:, k], x) for k, x in enumerate(spread))
        spread = (sd_l, sd_w, sd_h)
    elif estimate.any():
        size, sd = track_sizes_of(
            cam, ids, times, rows.known, plain, size_heading, moving, fitted=sizes == "fitted"
        )
        length, width, height = (
            np.where(estimate, size[ids, k], x) for k, x in enumerate((length, width, height))
        )
        sd_l, sd_w, sd_h = (np.where(estimate, sd[ids, k], x) for k, x in enumerate(spread))
        spread = (sd_l, sd_w, sd_h)
    points = place(heading)
    along, across = _row_noise(cam, plain, points, weak, px, bridged)
    smoothed = smooth_tracks(
        ids, times, points, scale * along, lateral_m=scale * across, causal=causal, jerk=jerk
    )
    if positions_only:  # the caller wants the positions: no final heading, no sigma
        nan = np.full(n, np.nan)
        return VehicleEstimate(
            smoothed.position_en, smoothed.velocity_en, nan, length, width, height, nan
        )
    heading_sd = smoothed.heading_sd_deg()
    heading, _ = _travel_heading(
        ids,
        times,
        smoothed,
        cam.heading_deg,
        causal,
        weak,
        tracks=tracks,
        heading_sd_deg=heading_sd,
        shape=shape,
    )
    heading_sd = np.clip(heading_sd * sigma_scale, 0.0, HEADING_SIGMA_DEG)

    systematic = _sampled_systematic(
        cam, boxes, ideal, box_bias, tracks, weak, bridged, causal,
        heading, (length, width, height), spread, heading_sd,
    )  # fmt: skip
    return VehicleEstimate(
        smoothed.position_en,
        smoothed.velocity_en,
        heading,
        length,
        width,
        height,
        np.hypot(smoothed.sigma_m * sigma_scale, systematic),
    )


def _noise_factor(z2: FloatArray) -> float:
    """``smooth.noise_scale`` of the rows' ``z2``, held to 0.3-10 (a detector's noise is
    not off from the model by more than that; fewer than 10 rows: 1.0)."""
    return float(np.clip(noise_scale(z2), 0.3, 10.0))


# the causal noise scale is measured again at these times since the call's first row
# (seconds), then at each double of the last: each from every row up to it
CAUSAL_SCALE_FIRST_S = 5.0


def _causal_noise_scale(times: FloatArray, z2: FloatArray, usable: NDArray[np.bool_]) -> FloatArray:
    """Each row's factor by which the modelled noise is off (``smooth.noise_scale``),
    from the filter's normalised squared innovations ``z2`` of the ``usable`` rows (every
    track's) up to the last of the times ``CAUSAL_SCALE_FIRST_S`` x 2^k since the call's
    first row that the row has reached; 1.0 before the first (and for a row without a
    time). Strictly causal: a row's scale is from rows at or before its time; a call
    starts it again (the streaming command's calls begin with 60 s of earlier rows).
    Measured (seed 0, true camera, within 60 m): over a whole call the innovations give
    the smoother's own factor within 4 % (0.46-0.49 on the default intersection,
    0.51-0.57 with the real tracker's boxes)."""
    out = np.ones(len(times))
    timed = np.isfinite(times)
    if not timed.any():
        return out
    age = np.where(timed, times - times[timed].min(), np.nan)  # a row at no time: 1.0
    ok = usable & np.isfinite(z2) & timed
    at = CAUSAL_SCALE_FIRST_S
    with np.errstate(invalid="ignore"):
        while at <= np.nanmax(age):
            out[age >= at] = _noise_factor(z2[ok & (age <= at)])
            at *= 2.0
    return out


# a causal track's kind is chosen again at these ages (seconds since its first row),
# each time from its rows so far; a row takes the choice of the last age it has reached
CAUSAL_SIZE_AGES_S = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)


def _causal_sizes(
    cam: PinholeCamera,
    tracks: TrackRows,
    known: NDArray[np.object_],
    boxes: FloatArray,
    heading: FloatArray,
    moving: NDArray[np.bool_],
    prior: FloatArray,
    prior_sd: FloatArray,
    *,
    fitted: bool,
) -> tuple[FloatArray, FloatArray]:
    """Each row's size (n, 3) and spread from its track's rows up to it only (a live
    feed): ``size.track_sizes`` on the rows each track had at the ages of
    ``CAUSAL_SIZE_AGES_S``; before the first age, ``prior``. Rows sorted by (track,
    time) (``tracks``); ``known``: each track's known class (``size.known_class``)."""
    codes, times = tracks.codes, tracks.times
    age = times - times[tracks.index.lo]
    size, sd = prior.copy(), prior_sd.copy()
    for limit in CAUSAL_SIZE_AGES_S:
        if not (age >= limit).any():
            break
        seen = age <= limit
        s, d = track_sizes_of(
            cam,
            codes,
            times,
            known,
            boxes,
            np.where(seen, heading, np.nan),
            moving & seen,
            fitted=fitted,
        )
        later = age >= limit
        size[later], sd[later] = s[codes[later]], d[codes[later]]
    return size, sd


def _calibration_rms(camera: CalibratedCamera, distance_m: FloatArray) -> FloatArray:
    """The calibration's share of the position error (RMS, metres) at each ground
    distance from the camera: the fit's own table (``fit.uncertainty``) interpolated;
    zero for a camera without one (given, not fitted)."""
    unc = camera.fit.get("uncertainty") if isinstance(camera.fit, dict) else None
    if not isinstance(unc, dict):
        return np.zeros(len(distance_m))
    d = np.asarray(unc.get("distance_m") or [], dtype=float)
    r = np.asarray(unc.get("calibration_rms_m") or [], dtype=float)
    if len(d) != len(r):
        return np.zeros(len(distance_m))
    ok = np.isfinite(d) & np.isfinite(r)
    if not ok.any():
        return np.zeros(len(distance_m))
    return np.interp(distance_m, d[ok], r[ok])


def _smoothed_floor(camera: CalibratedCamera, distance_m: FloatArray) -> FloatArray:
    """The RMS error of smoothed positions that the fit measured on its own matched
    vehicles (``fit.uncertainty.smoothed_rms_m``), interpolated between the distances it
    measured; NaN elsewhere, and for a camera without it (given, or an older file)."""
    out = np.full(len(distance_m), np.nan)
    unc = camera.fit.get("uncertainty") if isinstance(camera.fit, dict) else None
    if not isinstance(unc, dict) or not isinstance(unc.get("smoothed_rms_m"), list):
        return out
    d = np.asarray(unc.get("distance_m") or [], dtype=float)
    r = np.array([np.nan if x is None else x for x in unc["smoothed_rms_m"]], dtype=float)
    if len(d) != len(r):
        return out
    ok = np.isfinite(d) & np.isfinite(r)
    if not ok.any():
        return out
    d, r = d[ok], r[ok]
    inside = (distance_m >= d.min() - 5.0) & (distance_m <= d.max() + 5.0)
    out[inside] = np.interp(distance_m[inside], d, r)
    return out


def localize_tracks(
    camera: CalibratedCamera,
    tracks: pd.DataFrame,
    *,
    smooth: bool = True,
    causal: bool = False,
    sizes: str = "kind",
) -> pd.DataFrame:
    """lat/lon of each row's footprint centre, rows in the input's order, with the
    vehicle as estimated from its track (``estimate_vehicles``): ``speed_mps``,
    ``heading_deg`` (direction of travel, clockwise from north), ``length_m``,
    ``width_m``, ``height_m`` and ``sigma_m`` (1-sigma position error: the RMS of the 2D
    error, the track's and the calibration's together; smoothed, never below the RMS
    error the fit measured for smoothed positions of its matched vehicles at that
    distance, ``fit.uncertainty.smoothed_rms_m``).

    ``smooth`` (default): each track's positions smoothed with its motion (a
    forward-backward smoother; ``causal``: a forward filter with no look-ahead, for
    live use); ``smooth=False``: every box placed on its own (speed NaN). ``sizes``: how
    a track without a known class is sized (``estimate_vehicles``: ``"kind"``, the
    typical size of the likeliest kind; ``"fitted"``; ``"none"``, a car's). The paper's
    camera model (``paper-lphi``) is never smoothed: L_phi of the box's bottom centre
    (the size and speed columns NaN).

    ``timestamp`` is returned on the site clock (camera time minus time_offset_s). Rows
    that cannot be localised get NaN lat/lon and say why in ``flag``: ``outside_image``
    (a box wholly outside the camera's image: never extrapolated), ``empty_box`` (zero or
    negative size, or not finite), ``above_horizon`` (the box's ground point is not on
    the road); ``flag`` is empty for the others.
    """
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    n = len(boxes)
    finite = finite_rows(boxes)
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
    en = np.full((n, 2), np.nan)
    extra = {c: np.full(n, np.nan) for c in EXTRA_COLUMNS}
    if camera.model == "paper-lphi":
        p = PaperParams(camera.vfov_deg, camera.pitch_deg, camera.height_m, camera.heading_deg)
        d, a = paper_distance_bearing(
            0.5 * (boxes[ok, 0] + boxes[ok, 2]), boxes[ok, 3], camera.width, camera.height, p
        )
        lat_ok, lon_ok = paper_geodetic(d, a, camera.lat, camera.lon)
        en[ok] = np.asarray(plane.enu(lat_ok, lon_ok))[..., :2].reshape(-1, 2)
    elif ok.any():
        unc = camera.fit.get("uncertainty") if isinstance(camera.fit, dict) else None
        px = unc.get("pixel_sigma") if isinstance(unc, dict) else None
        if sizes not in ("kind", "fitted", "none"):
            raise ValueError(f"sizes: expected 'kind', 'fitted' or 'none', got {sizes!r}")
        order, rows = _sorted_rows(tracks, ok, boxes)  # estimate_vehicles on tracks[ok]
        est = _estimate_sorted(
            cam,
            rows,
            box_bias=camera.box_bias,
            smooth=smooth,
            causal=causal,
            pixel_sigma_px=float(px) if isinstance(px, int | float) else None,
            jerk=JERK,
            sizes=sizes,
        )
        # each estimated (sorted) row's place in the output
        at = None if ok.all() else np.flatnonzero(ok)
        if order is not None:
            at = order if at is None else at[order]
        _put_rows(en, at, est.position_en)
        dist = np.hypot(est.position_en[:, 0], est.position_en[:, 1])
        sigma = np.hypot(est.sigma_m, _calibration_rms(camera, dist))
        if smooth:
            # no smoothed row is surer than the fit found its own matched vehicles to be
            # (measured on the real site: the model alone left 3-31 % of the rows
            # within sigma_m, the errors being the vehicles' own, shared along a track)
            sigma = np.fmax(sigma, _smoothed_floor(camera, dist))
        for name, values in (
            ("speed_mps", np.hypot(est.velocity_en[:, 0], est.velocity_en[:, 1])),
            ("heading_deg", est.heading_deg),
            ("length_m", est.length_m),
            ("width_m", est.width_m),
            ("height_m", est.height_m),
            ("sigma_m", sigma),
        ):
            _put_rows(extra[name], at, values)
    lat, lon = plane.geodetic(en[:, 0], en[:, 1])
    placed = finite_rows(en)
    flag = np.where(empty, 1, np.where(outside, 2, 0)).astype(np.int8)
    flag[ok & ~placed] = 3
    for values in extra.values():
        values[~placed] = np.nan
    return pd.DataFrame(
        {
            "timestamp": tracks["timestamp"].to_numpy(float) - camera.time_offset_s,
            "track_id": _as_column(tracks["track_id"]),
            "lat": lat,
            "lon": lon,
            "east_m": en[:, 0],
            "north_m": en[:, 1],
            "flag": _flag_column(flag),
            **extra,
        }
    )


FLAGS = ("", "empty_box", "outside_image", "above_horizon")


def _put_rows(out: NDArray, at: NDArray | None, values: NDArray) -> None:
    """``out[at] = values`` (``at`` None: every row), column by column for rows of
    several (faster than a row at a time)."""
    if at is None:
        out[...] = values
    elif out.ndim == 1:
        out[at] = values
    else:
        for k in range(out.shape[1]):
            out[at, k] = values[:, k]


def _inferred_str_dtype() -> object:
    """The dtype a frame gives a column of Python strings (pandas' ``str``)."""
    return pd.Series(["a"]).dtype


def _as_column(column: pd.Series) -> object:
    """A column's values for a new frame, as ``column.to_numpy()`` would give them
    there: the column's own (arrow) array where that is what the frame would infer
    anyway (no round trip through Python objects)."""
    if column.dtype == _inferred_str_dtype() and column.dtype != object:
        return column.array
    return column.to_numpy()


def _flag_column(codes: NDArray[np.int8]) -> object:
    """The ``flag`` column of codes into ``FLAGS``: the strings, as a frame infers
    them from an array of them (built in arrow, not one Python string a row, where
    that is pandas' string type)."""
    dtype = _inferred_str_dtype()
    if isinstance(dtype, pd.StringDtype) and dtype.storage == "pyarrow":
        import pyarrow as pa

        names = pa.array(FLAGS, pa.large_string())
        arr = pa.DictionaryArray.from_arrays(pa.array(codes), names).cast(pa.large_string())
        return pd.array(arr, dtype=dtype)
    return np.array(FLAGS)[codes]
