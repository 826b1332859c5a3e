"""Per-track vehicle size from the track's own boxes (class-free).

A 2D box is the bounding rectangle of the vehicle's projected 3D box, so a box gives four
numbers for five unknowns (the footprint centre's two coordinates and the length, width
and height); the vehicle's size is the same in every box of its track, and its position
follows from the box in closed form once the size is known (``footprint_centres``: the
bottom row and the side columns). What is left over is what the size must explain: the
top edge (through the height) and the two side edges' agreement (through the length and
width seen at the vehicle's angle to the view). So for each track the size is solved by
damped Gauss-Newton on those residuals over all its whole boxes (those not cut by the
image border), vectorised over tracks, with a prior that is weak when a class is known
(its typical size) and generic otherwise; a vehicle seen from one angle only leans on the
prior's tight width, one seen turning or passing determines its size. The heading of
travel taken from a track is off by a few degrees for slow and standing vehicles, and a
few degrees turn length into width: each track's heading correction is solved with its
size (a prior of ``HEADING_SD_DEG``), so that the size does not absorb it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.boxes import project_boxes
from roadsync.geometry.camera import PinholeCamera, ideal_boxes
from roadsync.localize.motion import finite_rows, sort_by_track
from roadsync.localize.priors import SIZE_PRIOR_SD, SIZE_PRIORS

__all__ = [
    "GENERIC_SIZE",
    "GENERIC_SIZE_SD",
    "estimate_track_sizes",
    "known_class",
    "track_sizes",
    "track_sizes_of",
    "unknown_class",
]

FloatArray = NDArray[np.float64]

# a class-free vehicle: between a car and a truck, the width held tight (lanes and legal
# limits), the length and height loose
GENERIC_SIZE = (5.0, 2.0, 1.9)
GENERIC_SIZE_SD = (3.0, 0.3, 0.9)
_LOWER = np.array([1.5, 0.6, 0.8])
_UPPER = np.array([25.0, 3.2, 5.0])
_STEP = np.array([0.05, 0.02, 0.02, 0.1])  # metres and degrees, numerical Jacobian
HEADING_SD_DEG = 4.0
_MAX_TURN_DEG = 15.0
# a track that never moves surely (a parked vehicle): its heading is its lane's or its
# axis's guess, on the real site 55 degrees off for a parked van
STANDING_HEADING_SD_DEG = 45.0


def estimate_track_sizes(
    cam: PinholeCamera,
    boxes_px: FloatArray,
    codes: NDArray[np.intp],
    heading_deg: FloatArray,
    prior_m: FloatArray,
    prior_sd_m: FloatArray,
    *,
    whole: NDArray[np.bool_] | None = None,
    iterations: int = 6,
    pixel_sigma_px: float = 1.5,
    relative_sigma: float = 0.02,
    heading_sd_deg: FloatArray | float = HEADING_SD_DEG,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Length, width, height (n_tracks, 3) and their standard deviations of the tracks
    ``codes`` (0..n_tracks-1 per row) from their boxes (rows, 4, as detected), and each
    track's evidence for its prior (-2 log, Laplace's approximation: the cost at the
    solution plus log det of the prior's covariance over the solution's; lower is
    better, comparable between priors of the same track).

    ``prior_m`` / ``prior_sd_m``: (n_tracks, 3) mean and spread of each track's size;
    ``whole``: the rows to use (default: those not within the border margin; a box cut
    by the border is compared as the vehicle's box clipped by the image, so its other
    edges count); a track without rows keeps its prior. The box edge noise is
    ``pixel_sigma_px`` plus ``relative_sigma`` of the box's size. ``heading_sd_deg``
    (per track or one for all): how far the given heading may be off, the prior of the
    turn solved with the size (up to 3.75 of it, at most 90 degrees).
    """
    from roadsync.localize.footprint import footprint_centres, unclipped_edges

    b = np.asarray(boxes_px, dtype=float).reshape(-1, 4)
    n_tracks = len(prior_m)
    size = np.array(prior_m, dtype=float, copy=True)
    sd = np.array(prior_sd_m, dtype=float, copy=True)
    if whole is None:
        whole = unclipped_edges(b, cam.width, cam.height).all(axis=1)
    rows = np.flatnonzero(whole & np.isfinite(heading_deg))
    if len(rows) == 0 or n_tracks == 0:
        return size, sd, np.zeros(n_tracks)
    k = np.asarray(codes)[rows]
    box = b[rows]
    ideal = ideal_boxes(cam, box)
    psi = np.asarray(heading_deg, dtype=float)[rows]
    span = np.maximum(box[:, 2:] - box[:, :2], 1.0)  # width, height in pixels
    sigma = pixel_sigma_px + relative_sigma * np.concatenate([span, span], axis=1)[:, [0, 1, 0, 1]]
    inv_prior = 1.0 / np.maximum(sd, 1e-3) ** 2  # (n_tracks, 3)
    low = np.zeros(4)
    high = np.array([cam.width, cam.height, cam.width, cam.height], dtype=float)
    lam = np.full(n_tracks, 1e-2)

    def residuals(theta: FloatArray) -> FloatArray:
        s = theta[k, :3]
        turned = psi + theta[k, 3]
        centre = footprint_centres(cam, box, turned, s[:, 0], s[:, 1], s[:, 2], ideal_px=ideal)
        # the detector's box is the vehicle's clipped by the image: an edge beyond the
        # border is seen at the border
        pred = np.clip(project_boxes(cam, centre, turned, s), low, high)
        r = (pred - ideal) / sigma
        return np.where(np.isfinite(r), r, 0.0)

    def cost(theta: FloatArray, r: FloatArray) -> FloatArray:
        data = np.bincount(k, np.sum(_huber(r), axis=1), minlength=n_tracks)
        return data + np.sum((theta - prior4) ** 2 * inv4, axis=1)

    theta = np.column_stack([size, np.zeros(n_tracks)])  # length, width, height, turn
    prior4 = np.column_stack([np.asarray(prior_m, dtype=float), np.zeros(n_tracks)])
    turn_sd = np.broadcast_to(np.asarray(heading_sd_deg, dtype=float), (n_tracks,))
    inv4 = np.column_stack([inv_prior, 1.0 / turn_sd**2])
    max_turn = np.minimum(_MAX_TURN_DEG / HEADING_SD_DEG * turn_sd, 90.0)
    lower = np.column_stack([np.tile(_LOWER, (n_tracks, 1)), -max_turn])
    upper = np.column_stack([np.tile(_UPPER, (n_tracks, 1)), max_turn])
    r = residuals(theta)
    c = cost(theta, r)
    for _ in range(iterations):
        jac = _jacobian(residuals, theta, r)
        w = _huber_weight(r)  # IRLS weights of the robust loss
        a = np.zeros((n_tracks, 4, 4))
        g = np.zeros((n_tracks, 4))
        np.add.at(a, k, np.einsum("rei,re,rej->rij", jac, w, jac))
        np.add.at(g, k, np.einsum("rei,re,re->ri", jac, w, r))
        a_p = a + np.eye(4)[None] * inv4[:, None, :]
        g_p = g + (theta - prior4) * inv4
        diag = np.diagonal(a_p, axis1=1, axis2=2)
        damped = a_p + lam[:, None, None] * np.eye(4)[None] * diag[:, None, :]
        step = -np.linalg.solve(damped, g_p[..., None])[..., 0]
        trial = np.clip(theta + step, lower, upper)
        r_t = residuals(trial)
        c_t = cost(trial, r_t)
        better = c_t < c
        theta = np.where(better[:, None], trial, theta)
        c = np.where(better, c_t, c)
        lam = np.where(better, lam * 0.3, lam * 10.0)
        r = residuals(theta)
    # spread: the Gauss-Newton curvature with the prior
    jac = _jacobian(residuals, theta, r)
    a = np.zeros((n_tracks, 4, 4))
    np.add.at(a, k, np.einsum("rei,rej->rij", jac, jac))
    cov = np.linalg.inv(a + np.eye(4)[None] * inv4[:, None, :])
    spread = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))
    log_det_prior = -np.sum(np.log(inv4), axis=1)
    evidence = c + log_det_prior - np.linalg.slogdet(cov)[1]
    return theta[:, :3], spread[:, :3], evidence


def _jacobian(
    residuals: Callable[[FloatArray], FloatArray], theta: FloatArray, r: FloatArray
) -> FloatArray:
    jac = np.empty((*r.shape, theta.shape[1]))
    for j in range(theta.shape[1]):
        moved = theta.copy()
        moved[:, j] += _STEP[j]
        jac[:, :, j] = (residuals(moved) - r) / _STEP[j]
    return jac


def _huber(r: FloatArray, c: float = 2.0) -> FloatArray:
    a = np.abs(r)
    return np.where(a <= c, r * r, 2.0 * c * a - c * c)


def _huber_weight(r: FloatArray, c: float = 2.0) -> FloatArray:
    a = np.abs(r)
    return np.where(a <= c, 1.0, c / np.maximum(a, 1e-12))


def unknown_class(tracks: pd.DataFrame) -> NDArray[np.bool_]:
    """Rows whose class is not one of SIZE_PRIORS' (or that have no class at all)."""
    if "class" not in tracks.columns:
        return np.ones(len(tracks), bool)
    names = tracks["class"].astype(str).str.lower()
    return ~names.isin(list(SIZE_PRIORS)).to_numpy()


# the classes a class-free track may be, with their shares in urban traffic (a weak
# preference: the boxes decide where they can)
CANDIDATES = {"car": 0.6, "van": 0.15, "truck": 0.15, "bus": 0.1}
# and how much better (-2 log) a kind other than a car must explain a track's boxes to
# be taken: measured on the real site's cameras (calibrated, not true ones), whose small
# errors of scale let a car's boxes fit a van's or a truck's size a little better
OTHER_MARGIN = 4.0
MAX_ROWS_PER_TRACK = 24  # whole boxes per track the estimate uses, spread over its time


def _spread_rows(codes: NDArray, times: FloatArray, usable: NDArray[np.bool_]) -> NDArray:
    """Up to MAX_ROWS_PER_TRACK usable rows of each track, evenly spread over its rows."""
    rows = np.flatnonzero(usable)
    if len(rows) == 0:
        return rows
    order = rows[sort_by_track(codes[rows], times[rows])]  # the identity when sorted
    k = codes[order]
    first = np.r_[0, np.flatnonzero(k[1:] != k[:-1]) + 1]
    count = np.diff(np.r_[first, len(k)])
    rank = np.arange(len(k)) - np.repeat(first, count)
    n = np.repeat(count, count)
    step = np.maximum(n / MAX_ROWS_PER_TRACK, 1.0)
    keep = np.floor(rank / step) != np.floor((rank - 1) / step)
    return order[keep | (rank == 0)]


def track_sizes(
    cam: PinholeCamera,
    tracks: pd.DataFrame,
    boxes: FloatArray,
    heading: FloatArray,
    moving: NDArray[np.bool_] | None = None,
    *,
    fitted: bool = False,
) -> tuple[NDArray, FloatArray, FloatArray]:
    """Track codes per row, and each track's estimated size and its spread: from its
    class's prior where it has a known class; otherwise from the prior of whichever of
    CANDIDATES the track's boxes make most likely (each a weak prior of that class's
    typical size, weighed by its evidence and its share), so a vehicle whose boxes do not
    determine its size is taken as the likeliest kind that fits them. ``moving``: the
    rows whose heading is the vehicle's own (from its velocity); for a track with none (a
    vehicle that stands for its whole track, its heading a guess from its lane or its
    axis) the turn solved with the size is free (``STANDING_HEADING_SD_DEG``), since
    from one angle a wrong heading is explained as well by a longer vehicle as by a
    turned one, and the likelier kind then wins.

    The size returned is the chosen kind's typical size, or with ``fitted`` the size
    fitted to the boxes from that kind's prior. Measured (class-free tracks): on
    generated scenes, whose boxes are exact projections of 3D boxes, the fitted size
    places vehicles better (0.24-0.81 m against 0.37-0.81 m within 60 m, true camera);
    on the real site's cam-south2 with its fitted camera it places them worse (a van
    fitted 6.9 m long against its 6.1 m: 0.93 m against 0.50 m for the van's typical
    size; the camera within 60 m 0.62 m against 0.53 m), so the typical size is the
    default."""
    codes, _ = pd.factorize(tracks["track_id"].to_numpy())
    n = int(codes.max()) + 1
    times = tracks["timestamp"].to_numpy(float)
    known = np.full(n, "", dtype=object)
    if "class" in tracks.columns:
        first = np.full(n, -1)
        first[codes[::-1]] = np.arange(len(codes))[::-1]
        names = tracks["class"].to_numpy()[first].astype(str)
        known = np.array([known_class(x) for x in names], object)
    size, sd = track_sizes_of(cam, codes, times, known, boxes, heading, moving, fitted=fitted)
    return codes, size, sd


def known_class(name: str) -> str:
    """A class name as ``SIZE_PRIORS`` knows it (lower case), or "" for another."""
    return name.lower() if name.lower() in SIZE_PRIORS else ""


def track_sizes_of(
    cam: PinholeCamera,
    codes: NDArray,
    times: FloatArray,
    known: NDArray,
    boxes: FloatArray,
    heading: FloatArray,
    moving: NDArray[np.bool_] | None = None,
    *,
    fitted: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """``track_sizes`` from arrays: ``codes`` (rows, 0..n-1, every track with a row),
    ``times`` (rows) and ``known`` (n: each track's known class, ``known_class``, or "");
    each track's size and its spread."""
    from roadsync.localize.footprint import unclipped_edges

    n = int(codes.max()) + 1
    b = np.asarray(boxes, dtype=float)
    whole = unclipped_edges(b, cam.width, cam.height).all(axis=1)
    # whole boxes only: a box cut by the border, placed from its other edges, is
    # explained by almost any size (measured: letting a track seen only cut choose its
    # kind from its cut boxes placed cars of the real site as trucks, metres off), so a
    # vehicle cut for its whole track keeps the car's size
    usable = np.isfinite(heading) & finite_rows(b)
    turn_sd = np.full(n, HEADING_SD_DEG)
    if moving is not None:
        seen_moving = np.zeros(n, bool)
        seen_moving[codes[np.asarray(moving, bool)]] = True
        turn_sd[~seen_moving] = STANDING_HEADING_SD_DEG
    rows = _spread_rows(codes, times, usable & whole)
    best_size = np.tile(np.array(GENERIC_SIZE), (n, 1))
    best_sd = np.tile(np.array(GENERIC_SIZE_SD), (n, 1))
    best = np.full(n, np.inf)
    sub_codes, sub_boxes, sub_heading = codes[rows], b[rows], heading[rows]
    for cls, share in CANDIDATES.items():
        prior = np.tile(np.array(SIZE_PRIORS[cls]), (n, 1))
        prior_sd = np.tile(np.array(SIZE_PRIOR_SD[cls]), (n, 1))
        size, sd, evidence = estimate_track_sizes(
            cam,
            sub_boxes,
            sub_codes,
            sub_heading,
            prior,
            prior_sd,
            whole=np.ones(len(rows), bool),
            heading_sd_deg=turn_sd,
        )
        score = evidence - 2.0 * np.log(share) + (0.0 if cls == "car" else OTHER_MARGIN)
        take = (known == "") & (score < best)
        if not fitted:
            size, sd = prior, prior_sd
        best_size[take], best_sd[take], best[take] = size[take], sd[take], score[take]
    # a known class keeps its prior: measured on the real site (calibrated cameras),
    # estimating a classed vehicle's size from its boxes placed it worse (cam-south2
    # within 60 m: 0.65 m against 0.54 m with the class's typical size)
    for cls in {str(x) for x in known if x}:
        sel = known == cls
        best_size[sel] = SIZE_PRIORS[cls]
        best_sd[sel] = SIZE_PRIOR_SD[cls]
    # a track with no usable box: the likeliest kind's prior is the car's
    unseen = ~np.isin(np.arange(n), sub_codes) & (known == "")
    best_size[unseen] = SIZE_PRIORS["car"]
    best_sd[unseen] = SIZE_PRIOR_SD["car"]
    return best_size, best_sd
