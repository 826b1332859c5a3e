"""Roadsync's default method for one camera (``--method roadsync``).

1. start values: site file, calibration network, defaults; heading from Algorithm 1, the
   site file, or a search over the full circle;
2. a coarse global search over heading, pitch, field of view and height that scores how
   well the camera's footprint centres land on reference positions at the same time;
3. association over whole trajectories, then robust least squares on box edges (focal,
   pitch, roll, height, heading, pole offset, clock offset), re-association with the
   refined camera, repeated until the matching is stable;
4. quality: covariance, predicted position error against distance, residuals, status.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roadsync.errors import CameraFitError
from roadsync.geometry.camera import (
    PinholeCamera,
    angles_from_rotation,
    focal_from_vfov,
    headings_in_frame,
    ideal_boxes,
)
from roadsync.geometry.geodesy import TangentPlane, wrap_deg
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import CameraEntry
from roadsync.localize import (
    BORDER_MARGIN_PX,
    IDEAL_COLUMNS,
    PRIOR_COLUMNS,
    PRIOR_SD_COLUMNS,
    estimate_vehicles,
    footprint_centres,
    track_footprints,
    with_ideal_boxes,
    with_size_prior,
)
from roadsync.localize.motion import TrackRows
from roadsync.localize.vehicles import _footprints
from roadsync.sync.association import (
    Association,
    ReferenceTable,
    _associate_arrays,
    _bucket_grid,
    _bucket_slots,
    bucket_values,
    reference_at,
    scaled_distance,
)
from roadsync.sync.common import (
    CameraOutcome,
    StartEstimate,
    StartValues,
    camera_from,
    errors_summary,
    start_values,
)
from roadsync.sync.config import SyncConfig
from roadsync.sync.heading import estimate_heading
from roadsync.sync.lsq_fit import (
    EDGE_WEIGHTS,
    NO_BIAS,
    BoxData,
    FitSpace,
    LsqFit,
    _split_loss,
    box_residuals,
    fit_camera,
)
from roadsync.sync.prepare import reference_local
from roadsync.sync.quality import (
    assess,
    detector_px,
    error_terms,
    matched_vehicles,
    position_error_model,
    robust_sigma,
)
from roadsync.sync.reference_kind import (
    fit_with_nuisance,
    nuisance_covariance,
    parameters_at_bounds,
    reference_nuisance,
)
from roadsync.sync.sampling import (
    _cap,
    cap_standing_positions,
    cap_standing_tracks,
    sample_in_time,
    sample_positions,
    standing_codes,
    track_durations,
)
from roadsync.sync.search import coarse_search, estimate_narrowing, search_rows

__all__ = [
    "RoadPlane",
    "camera_ground",
    "consensus",
    "objective",
    "road_plane",
    "sync_camera_roadsync",
]

FloatArray = NDArray[np.float64]


def camera_ground(
    cam: PinholeCamera,
    tracks: pd.DataFrame,
    time_offset_s: float,
    box_bias: tuple[float, ...] = NO_BIAS,
    lens_passes: int = 2,
    ideal_px: FloatArray | None = None,
) -> pd.DataFrame:
    """Footprint centres of camera boxes (class size priors, heading from the track);
    ``ideal_px``: the boxes without the lens, when the caller has them already."""
    en = track_footprints(
        cam, tracks, box_bias=box_bias, lens_passes=lens_passes, ideal_px=ideal_px
    )
    return pd.DataFrame(
        {
            "timestamp": tracks["timestamp"].to_numpy(float) - time_offset_s,
            "track_id": tracks["track_id"].to_numpy(),
            "east_m": en[:, 0],
            "north_m": en[:, 1],
        }
    )


_NO_SIZE = (np.zeros(0), np.zeros(0), np.zeros(0))


def _columns3(
    frame: pd.DataFrame, names: tuple[str, ...]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Three float columns of a frame as arrays (a size prior's, its spread's)."""
    a, b, c = (frame[n].to_numpy(float) for n in names)
    return a, b, c


def _placer(
    tracks: pd.DataFrame,
) -> Callable[[PinholeCamera, tuple[float, ...]], FloatArray]:
    """``camera_ground``'s footprints (east, north) of ``tracks`` through a camera with a
    box bias, the rows' arrays and tracks read once for several cameras."""
    boxes = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    rows = TrackRows(tracks["track_id"].to_numpy(), tracks["timestamp"].to_numpy(float))
    with_prior = with_size_prior(tracks)
    size = _columns3(with_prior, PRIOR_COLUMNS)
    spread = _columns3(with_prior, PRIOR_SD_COLUMNS)
    cached = all(c in tracks.columns for c in IDEAL_COLUMNS)
    ideal_read = tracks[list(IDEAL_COLUMNS)].to_numpy(float) if cached else None

    def place(
        cam: PinholeCamera, box_bias: tuple[float, ...], ideal_px: FloatArray | None = None
    ) -> FloatArray:
        # as track_footprints (lens_passes 2, the ideal boxes as its _ideal takes them;
        # ``ideal_px``: ideal_boxes(cam, the rows' boxes), when the caller has them)
        if not cam.dist:
            ideal = boxes
        elif ideal_read is not None:
            ideal = ideal_read
        else:
            ideal = ideal_boxes(cam, boxes) if ideal_px is None else ideal_px
        en = _footprints(cam, boxes, rows, size, spread, ideal, box_bias=box_bias, lens_passes=2)
        return np.column_stack([en[:, 0], en[:, 1]])

    return place


def _box_data(
    cam_rows: pd.DataFrame,
    ref_local: pd.DataFrame | ReferenceTable,
    pairs: dict[str, str],
    offset_s: float,
    camera: PinholeCamera,
    cfg: SyncConfig,
) -> BoxData:
    """The matched samples of ``cam_rows`` (the tracks of ``pairs``) against the
    reference at site time (camera time - ``offset_s``), boxes as detected."""
    rows = _Rows(cam_rows)
    table = ref_local if isinstance(ref_local, ReferenceTable) else ReferenceTable(ref_local)
    idx = np.arange(len(rows))
    return _box_data_at(rows, idx, table, pairs, rows.in_pairs(pairs), offset_s, camera, cfg)


class _Rows:
    """The columns of a frame of camera rows as arrays, read once (a solve takes subsets of
    the same rows in every round): track ids as read, their codes (``pd.factorize``'s, by
    first appearance) and the distinct ids, times, boxes and class size priors."""

    def __init__(self, frame: pd.DataFrame) -> None:
        self.ids = frame["track_id"].to_numpy()
        self.codes, self.uniques = pd.factorize(self.ids, use_na_sentinel=False)
        self.t = frame["timestamp"].to_numpy(float)
        self.boxes = frame[["x1", "y1", "x2", "y2"]].to_numpy(float)
        self.prior = with_size_prior(frame)[list(PRIOR_COLUMNS)].to_numpy(float)
        self.standing: NDArray[np.bool_] | None = None  # per distinct id (_cap_standing_at)

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, pos: NDArray) -> _Rows:
        """The rows at ``pos`` (ascending) alone, as if read from their own frame."""
        out = _Rows.__new__(_Rows)
        out.ids, out.t, out.boxes, out.prior = (
            self.ids[pos],
            self.t[pos],
            self.boxes[pos],
            self.prior[pos],
        )
        codes, first = pd.factorize(self.codes[pos])
        out.codes, out.uniques = codes, self.uniques[first]
        out.standing = None
        return out

    def in_pairs(self, pairs: dict[str, str]) -> NDArray[np.bool_]:
        """Per distinct id: whether it is a camera track of ``pairs`` (``isin``)."""
        return np.fromiter((u in pairs for u in self.uniques), bool, len(self.uniques))


def _box_data_at(
    rows: _Rows,
    idx: NDArray,
    table: ReferenceTable,
    pairs: dict[str, str],
    matched: NDArray[np.bool_],
    offset_s: float,
    camera: PinholeCamera,
    cfg: SyncConfig,
) -> BoxData:
    """``_box_data`` of the rows ``rows[idx]`` (positions, ascending), on their arrays
    (``matched``: ``rows.in_pairs(pairs)``)."""
    codes = rows.codes[idx]
    sel = np.flatnonzero(matched[codes])
    ids = rows.ids[idx][sel]
    t_site = rows.t[idx][sel] - offset_s
    has_z = "ground_z_m" in table.values
    columns = REFERENCE_STATE + (("ground_z_m",) if has_z else ())
    # the reference track of each distinct camera id, looked up once
    uniq = np.unique(codes[sel])
    q_of = np.full(len(rows.uniques), -1, np.intp)
    if len(uniq):
        mapped = np.array([pairs[rows.uniques[k]] for k in uniq], dtype=object)
        q_of[uniq] = table.index.get_indexer(mapped.astype(str))
    # plain arrays: masking a frame with string columns costs more than the fit
    vals = table.at_codes(q_of[codes[sel]], t_site, columns=columns)
    ref = {c: np.asarray(v, dtype=float) for c, v in vals.items()}
    ok = np.isfinite(ref["east_m"])
    sel, ids = sel[ok], ids[ok]
    ref = {c: v[ok] for c, v in ref.items()}
    psi = np.radians(ref["heading_deg"])
    speed = ref["speed_mps"]
    # the velocity is used relative to offset_s: centre(dt) = centre - v (dt - offset)
    vel = np.stack([speed * np.sin(psi), speed * np.cos(psi)], axis=1)
    centre = np.stack([ref["east_m"], ref["north_m"]], axis=1) + vel * offset_s
    prior = rows.prior[idx][sel]
    nan = np.full(len(sel), np.nan)
    size = np.stack([ref.get(c, nan) for c in ("length_m", "width_m", "height_m")], axis=1)
    size = np.where(np.isfinite(size) & (size > 0), size, prior)
    # as detected: the solver projects through the camera's lens (the bounding box of
    # the distorted corners, as a detector draws it)
    raw = rows.boxes[idx][sel]
    boxes = raw
    m = BORDER_MARGIN_PX
    edge_ok = np.stack(
        [raw[:, 0] > m, raw[:, 1] > m, raw[:, 2] < camera.width - m, raw[:, 3] < camera.height - m],
        axis=1,
    )
    dist = np.hypot(centre[:, 0] - camera.east_m, centre[:, 1] - camera.north_m)
    # expected pixel noise: the detector's, and the reference position noise seen at range
    sigma = np.hypot(
        cfg.detector_sigma_px, camera.focal_px * cfg.reference_sigma_m / np.maximum(dist, 1.0)
    )
    ground = ref.get("ground_z_m")
    if ground is not None:
        ground = np.where(np.isfinite(ground), ground, 0.0)
    return BoxData(
        boxes, centre, vel, ref["heading_deg"], size, edge_ok, ids, sigma, ground, t_site[ok]
    )


AMBIGUOUS_RATIO = 1.5  # as the association's fragments: a second choice this close
OFFSET_99 = math.sqrt(2.0 * math.log(100.0))  # 99 % radius of a 2D N(0, I)

REFERENCE_STATE = (
    "east_m",
    "north_m",
    "heading_deg",
    "speed_mps",
    "length_m",
    "width_m",
    "height_m",
)


# ----------------------------------------------------------------------------- road plane
@dataclass(frozen=True)
class RoadPlane:
    """The road plane z = slope_e e + slope_n n + z0 (the camera's ENU frame), from the
    reference's ``alt_m``; ``q`` rotates ENU into the plane's own frame."""

    slope_e: float
    slope_n: float
    z0: float
    q: FloatArray
    rms_m: float  # the reference heights' scatter about the plane
    n: int


def road_plane(ref_local: pd.DataFrame, max_dist_m: float = 150.0) -> RoadPlane | None:
    """A robust plane through the reference footprints' heights (``alt_m``) within
    ``max_dist_m`` of the camera; None without heights or with too few of them."""
    if "alt_m" not in ref_local.columns:
        return None
    z = ref_local["alt_m"].to_numpy(float)
    e, n = ref_local["east_m"].to_numpy(float), ref_local["north_m"].to_numpy(float)
    ok = np.isfinite(z) & (np.hypot(e, n) <= max_dist_m)
    if ok.sum() < 50 or np.ptp(e[ok]) < 10 or np.ptp(n[ok]) < 10:
        return None
    a = np.column_stack([e[ok], n[ok], np.ones(ok.sum())])
    x0 = np.linalg.lstsq(a, z[ok], rcond=None)[0]
    sol = least_squares(lambda x: a @ x - z[ok], x0, loss="soft_l1", f_scale=0.2)
    se, sn, z0 = (float(v) for v in sol.x)
    if max(abs(se), abs(sn)) > 0.3:
        return None  # not a road: a reference with heights in another datum
    probe = PinholeCamera(2, 2, 1.0, 0.0, 10.0, road_slope_e=se, road_slope_n=sn)
    _, q = probe.road_frame()
    resid = a @ sol.x - z[ok]
    rms = float(1.4826 * np.median(np.abs(resid)))
    return RoadPlane(se, sn, z0, q, rms, int(ok.sum()))


def _into_road_frame(ref_local: pd.DataFrame, plane: RoadPlane) -> pd.DataFrame:
    """Reference positions and headings in the road plane's frame (metres along the
    plane), with ``ground_z_m``: each footprint's height above the plane."""
    e, n = ref_local["east_m"].to_numpy(float), ref_local["north_m"].to_numpy(float)
    zp = plane.slope_e * e + plane.slope_n * n
    p = np.column_stack([e, n, zp]) @ plane.q.T
    out = ref_local.copy()
    out["east_m"], out["north_m"] = p[:, 0], p[:, 1]
    out["heading_deg"] = headings_in_frame(ref_local["heading_deg"].to_numpy(float), plane.q) % 360
    out["ground_z_m"] = ref_local["alt_m"].to_numpy(float) - plane.z0 - zp
    return out


def _level_to_enu(cam: PinholeCamera, plane: RoadPlane | None) -> PinholeCamera:
    """A camera solved over the road plane's level frame, back in ENU with the plane."""
    if plane is None:
        return cam
    heading, pitch, roll = angles_from_rotation(cam.R @ plane.q)
    c = plane.q.T @ cam.centre_enu
    ground = plane.slope_e * c[0] + plane.slope_n * c[1]
    return replace(
        cam,
        heading_deg=heading,
        pitch_deg=pitch,
        roll_deg=roll,
        height_m=float(c[2] - ground),
        east_m=float(c[0]),
        north_m=float(c[1]),
        road_slope_e=plane.slope_e,
        road_slope_n=plane.slope_n,
    )


def _enu_to_level(cam: PinholeCamera, plane: RoadPlane | None) -> PinholeCamera:
    if plane is None:
        return cam
    return replace(cam, road_slope_e=plane.slope_e, road_slope_n=plane.slope_n).road_frame()[0]


# ----------------------------------------------------------------------------- solve space
def _space(
    entry: CameraEntry,
    cfg: SyncConfig,
    heading_deg: float,
    sv: StartValues,
    heading_from_site: bool,
    plane: RoadPlane | None,
) -> FitSpace:
    """Free parameters, bounds and priors: the site's ``initial:`` values with its
    ``tolerance:``, the pole position the site reports, a lab calibration's K fixed.
    ``heading_deg`` centres the heading's window (the start's, in the solve's frame); the
    heading's prior is the installer's (``entry.initial``), when ``heading_from_site``."""
    b, tol = cfg.bounds, entry.tolerance
    known_k = entry.intrinsics is not None
    r = max(b.position_radius_m, 3.0 * tol.position_m)
    w, h = entry.width, entry.height
    f_lo = float(focal_from_vfov(b.vfov_deg[1], h))
    f_hi = float(focal_from_vfov(b.vfov_deg[0], h))
    pp = cfg.estimate_principal_point and not known_k
    radial = cfg.estimate_distortion and not known_k
    bias = cfg.estimate_box_bias
    free = (
        not known_k,
        True,
        cfg.estimate_roll,
        True,
        True,
        cfg.estimate_position,
        cfg.estimate_position,
        cfg.estimate_time_offset,
        cfg.estimate_aspect and not known_k,
        pp,
        pp,
        *(bias,) * 4,
        radial,
        radial and cfg.estimate_k2,
    )
    lower = (
        f_lo,
        b.pitch_deg[0],
        b.roll_deg[0],
        b.height_m[0],
        heading_deg - b.heading_window_deg,
        -r,
        -r,
        b.time_offset_s[0],
        0.8,
        0.3 * w,
        0.3 * h,
        *(-cfg.max_box_bias,) * 4,
        -cfg.max_k1,
        -cfg.max_k2,
    )
    upper = (
        f_hi,
        b.pitch_deg[1],
        b.roll_deg[1],
        b.height_m[1],
        heading_deg + b.heading_window_deg,
        r,
        r,
        b.time_offset_s[1],
        1.25,
        0.7 * w,
        0.7 * h,
        *(cfg.max_box_bias,) * 4,
        cfg.max_k1,
        cfg.max_k2,
    )
    nan = float("nan")
    src = sv.source
    # the installer's angles are against the level; the solve runs over the road plane
    installer = entry.initial.heading_deg if heading_from_site else None
    site = _enu_to_level(
        camera_from(
            entry,
            sv.vfov_deg,
            installer if installer is not None else heading_deg,
            sv.pitch_deg,
            sv.roll_deg,
            sv.height_m,
        ),
        plane,
    )
    prior = {k for k in ("vfov_deg", "pitch_deg", "height_m") if src.get(k) == "site"}
    prior |= sv.priors  # fused from sources with a standard deviation (traffic, ...)
    mean = (
        site.focal_px if "vfov_deg" in prior else nan,
        site.pitch_deg if "pitch_deg" in prior else nan,
        site.roll_deg,  # a camera is mounted about level: the prior holds even unstated
        sv.height_m if "height_m" in prior else nan,
        site.heading_deg if heading_from_site else nan,
        0.0,
        0.0,
        nan,
        1.0,
        0.5 * w,
        0.5 * h,
        *(0.0,) * 4,
        0.0,
        0.0,
    )
    fused = {k: sv.sigma[k] for k in sv.priors if k in sv.sigma}
    sd = (
        _focal_sd(site.focal_px, sv.vfov_deg, fused["vfov_deg"])
        if "vfov_deg" in fused
        else site.focal_px * tol.vfov_pct / 100.0,
        fused.get("pitch_deg", tol.pitch_deg),
        fused.get("roll_deg", tol.roll_deg),
        fused.get("height_m", tol.height_m),
        tol.heading_deg,
        tol.position_m,
        tol.position_m,
        nan,
        cfg.aspect_sd,
        cfg.principal_point_sd * w,
        cfg.principal_point_sd * h,
        *(cfg.box_bias_sd,) * 4,
        cfg.k1_sd,
        cfg.k2_sd,
    )
    if heading_from_site:  # keep the unwrapped heading's prior next to the bounds
        mean = (
            *mean[:4],
            heading_deg + ((mean[4] - heading_deg + 180.0) % 360.0 - 180.0),
            *mean[5:],
        )
    # a detector pads a box about alike on its left and right (a share of the width that
    # differed between the sides would be a shift, which the heading makes)
    pairs = (("bias_left", "bias_right", cfg.box_bias_side_sd),)
    return FitSpace(w, h, free, lower, upper, mean, sd, pairs)


def _focal_sd(focal_px: float, vfov_deg: float, vfov_sd_deg: float) -> float:
    """The focal length's standard deviation (pixels) of a field of view's: |df/dv| =
    f / sin(v)."""
    return focal_px * math.radians(vfov_sd_deg) / math.sin(math.radians(vfov_deg))


def _initial_heading(
    entry: CameraEntry, ref_local: pd.DataFrame, cfg: SyncConfig
) -> tuple[float | None, str, Any]:
    est = estimate_heading(ref_local, cfg)
    if entry.initial.heading_deg is not None:
        return entry.initial.heading_deg, "site", est
    if est.heading_deg is not None:
        return est.heading_deg, "algorithm-1", est
    return None, "search", est


# ----------------------------------------------------------------------------- one solve
@dataclass
class _Context:
    """What every solve of one camera shares."""

    entry: CameraEntry
    cfg: SyncConfig
    ref_local: pd.DataFrame
    grid: tuple
    assoc_rows: pd.DataFrame  # time-sampled, for association
    fit_rows: pd.DataFrame  # time-sampled, for the final solve
    max_range_m: float  # how far from the pole the reference sees vehicles
    full: FitSpace
    early: FitSpace
    # the association rows' boxes (as detected, ideal) and class size priors, and the
    # reference's heading and size in the (time bucket x slot) grid
    assoc_boxes: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    assoc_ideal: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    assoc_prior: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    ref_heading: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    ref_size: tuple[FloatArray, ...] = ()
    table: ReferenceTable | None = None
    standing: pd.Index | None = None  # camera tracks that stand (one box repeated)
    sized: bool = True  # the reference reports vehicle sizes (length_m, width_m, height_m)
    # footprints and pair distances per camera (see _associate)
    memo: dict[tuple, Any] = field(default_factory=dict)
    slots: tuple | None = None  # _bucket_slots(ref_local), the grid's layout
    # the fit rows and the thinner rows for the rough first fits, as arrays (see _Rows)
    fit_arrays: _Rows | None = None
    early_arrays: _Rows | None = None
    rid_index: dict[str, int] | None = None  # the grid's reference ids by position
    # the association rows' times, tracks (for their headings), class size priors and
    # their spreads, and track codes among their distinct ids (sorted)
    assoc_t: FloatArray = field(default_factory=lambda: np.zeros(0))
    assoc_tracks: TrackRows | None = None
    assoc_size: tuple[FloatArray, FloatArray, FloatArray] = field(default_factory=lambda: _NO_SIZE)
    assoc_spread: tuple[FloatArray, FloatArray, FloatArray] = field(
        default_factory=lambda: _NO_SIZE
    )
    assoc_codes: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, np.intp))
    assoc_ids: NDArray = field(default_factory=lambda: np.zeros(0, object))

    def __post_init__(self) -> None:
        rows = self.assoc_rows
        assoc = _Rows(rows)
        self.assoc_boxes = assoc.boxes
        self.assoc_ideal = (
            rows[list(IDEAL_COLUMNS)].to_numpy(float)
            if all(c in rows.columns for c in IDEAL_COLUMNS)
            else self.assoc_boxes
        )
        with_prior = with_size_prior(rows)
        self.assoc_prior = assoc.prior
        ids = assoc.ids
        self.assoc_t = assoc.t
        self.assoc_tracks = TrackRows(ids, self.assoc_t)
        self.assoc_size = _columns3(with_prior, PRIOR_COLUMNS)
        self.assoc_spread = _columns3(with_prior, PRIOR_SD_COLUMNS)
        codes, uniq = pd.factorize(pd.Series(ids), sort=True)
        self.assoc_codes, self.assoc_ids = np.asarray(codes, np.intp), np.asarray(uniq)
        self.table = ReferenceTable(self.ref_local)
        # standing_tracks(fit_rows), and the early rows: cap_standing_tracks(
        # sample_in_time(rows, early_fit_step_s), early_fit_max_per_track), on arrays
        self.fit_arrays = fit = _Rows(self.fit_rows)
        stands = standing_codes(fit.codes, fit.boxes)
        fit.standing = np.zeros(len(fit.uniques), bool)
        fit.standing[fit.codes[stands]] = True
        self.standing = pd.Index(fit.uniques[fit.standing])
        pos = sample_positions(assoc.t, assoc.codes, self.cfg.early_fit_step_s)
        pos = pos[
            cap_standing_positions(
                assoc.codes[pos], assoc.t[pos], assoc.boxes[pos], self.cfg.early_fit_max_per_track
            )
        ]
        self.early_arrays = assoc.subset(pos)
        self.sized = all(
            c in self.ref_local.columns and self.ref_local[c].notna().any()
            for c in ("length_m", "width_m", "height_m")
        )
        slots = self.slots if self.slots is not None else _bucket_slots(self.ref_local)
        self.ref_heading = bucket_values(self.ref_local, "heading_deg", slots)
        self.ref_size = tuple(
            bucket_values(self.ref_local, c, slots)
            if c in self.ref_local.columns
            else np.full(self.ref_heading.shape, np.nan)
            for c in ("length_m", "width_m", "height_m")
        )


@dataclass
class _Solved:
    fit: LsqFit
    pairs: dict[str, str]
    data: BoxData
    rounds: int
    gates: list[float]
    first_pairs: int
    consensus: float
    start: PinholeCamera
    start_cost: float
    space: FitSpace


def _ground_rows(
    ctx: _Context, camera: PinholeCamera, offset: float, bias: tuple[float, ...]
) -> tuple[_Ground, FloatArray, FloatArray, FloatArray]:
    """The association rows' footprints (class priors) where the reference could see
    them, with their boxes, ideal boxes and size priors (kept per camera in ctx.memo)."""
    key = ("ground", camera, offset, bias)
    if key in ctx.memo:
        return ctx.memo[key]
    rows = ctx.assoc_rows
    # the lens of this camera (its k1 may have been solved since the rows were read)
    ideal = ideal_boxes(camera, ctx.assoc_boxes) if camera.dist else ctx.assoc_boxes
    cached = all(c in rows.columns for c in IDEAL_COLUMNS)  # the site's lens, as read
    # camera_ground(camera, rows, offset, bias, lens_passes=0, ideal_px=None if cached
    # else ideal) on the rows' arrays, read once (see _Context.__post_init__)
    if not cached:
        used = ideal
    else:
        used = ctx.assoc_ideal if camera.dist else ctx.assoc_boxes
    assert ctx.assoc_tracks is not None
    en = _footprints(
        camera,
        ctx.assoc_boxes,
        ctx.assoc_tracks,
        ctx.assoc_size,
        ctx.assoc_spread,
        used,
        box_bias=bias,
        lens_passes=0,
    )
    origin = (camera.east_m, camera.north_m)
    rng = np.hypot(en[:, 0] - origin[0], en[:, 1] - origin[1])
    sel = rng <= 1.2 * ctx.max_range_m + 10.0
    ground = _Ground(
        ctx.assoc_t[sel] - offset, en[sel, 0], en[sel, 1], ctx.assoc_codes[sel], ctx.assoc_ids
    )
    out = (ground, ctx.assoc_boxes[sel], ideal[sel], ctx.assoc_prior[sel])
    _remember(ctx, key, out)
    return out


class _Ground:
    """Footprints of camera rows (``camera_ground``'s columns as arrays): site times,
    east, north and track codes (positions in ``ids``, the distinct ids sorted); ``keep``:
    the rows with a finite footprint, ``keep_codes`` their track codes numbered again
    over those rows as ``pd.factorize(..., sort=True)`` numbers them, ``keep_ids`` the
    ids of those codes (what ``associate_trajectories`` reads of a frame)."""

    def __init__(
        self, t: FloatArray, east_m: FloatArray, north_m: FloatArray, codes: NDArray, ids: NDArray
    ) -> None:
        self.t, self.east_m, self.north_m = t, east_m, north_m
        self.keep = np.flatnonzero(np.isfinite(east_m))
        kept = codes[self.keep]
        present = np.unique(kept)
        self.keep_codes = np.searchsorted(present, kept)
        self.keep_ids = [str(x) for x in ids[present]]


def _remember(ctx: _Context, key: tuple, value: Any) -> None:
    if len(ctx.memo) >= 16:  # a solve has a few cameras in flight at most
        ctx.memo.pop(next(iter(ctx.memo)))
    ctx.memo[key] = value


def _pair_distances(
    ctx: _Context, camera: PinholeCamera, offset: float, bias: tuple[float, ...], gate: float
) -> tuple[_Ground, Callable[[NDArray, NDArray], NDArray]]:
    """The rows' footprints and ``associate_trajectories``'s ``pair_distance`` of a
    camera (computed once per camera and gate, then kept)."""
    key = ("pairs", camera, offset, bias, gate)
    if key in ctx.memo:
        return ctx.memo[key]
    cfg = ctx.cfg
    ground, boxes, ideal, prior = _ground_rows(ctx, camera, offset, bias)
    origin = (camera.east_m, camera.north_m)
    est_e, est_n = ground.east_m, ground.north_m
    g = ctx.grid
    done: dict[tuple[bytes, bytes], NDArray] = {}

    def pair_distance(r_idx: NDArray, buckets: NDArray) -> NDArray:
        asked = (r_idx.tobytes(), buckets.tobytes())
        if asked in done:
            return done[asked]
        pe, pn = g[2][buckets], g[3][buckets]
        coarse = scaled_distance(
            pe,
            pn,
            est_e[r_idx, None],
            est_n[r_idx, None],
            origin,
            cfg.range_scale_m,
            cfg.max_range_scale,
        )
        with np.errstate(invalid="ignore"):
            ii, jj = np.nonzero(coarse < 3.0 * gate + 15.0)
        r, bk = r_idx[ii], buckets[ii]
        size = np.stack([ctx.ref_size[k][bk, jj] for k in range(3)], axis=1)
        size = np.where(np.isfinite(size) & (size > 0), size, prior[r])
        en = footprint_centres(
            camera,
            boxes[r],
            ctx.ref_heading[bk, jj],
            size[:, 0],
            size[:, 1],
            size[:, 2],
            ideal_px=ideal[r],
            box_bias=bias,
            lens_passes=0,
        )
        out = np.full(pe.shape, np.nan)
        out[ii, jj] = scaled_distance(
            pe[ii, jj],
            pn[ii, jj],
            en[:, 0],
            en[:, 1],
            origin,
            cfg.range_scale_m,
            cfg.max_range_scale,
        )
        out.flags.writeable = False
        done[asked] = out
        return out

    _remember(ctx, key, (ground, pair_distance))
    return ground, pair_distance


def _associate(
    ctx: _Context,
    camera: PinholeCamera,
    offset: float,
    gate: float,
    overlap_s: float,
    bias: tuple[float, ...] = NO_BIAS,
) -> Association:
    """Trajectory association of the sampled rows whose footprints fall where the
    reference sees vehicles; a pair needs ``overlap_s`` seconds of common samples. A
    box is compared with a reference vehicle through the footprint it would have if it
    were that vehicle (the reference's size and heading), so that class names and
    class priors (a "truck" of one dataset is a tractor, of another a rigid lorry)
    do not decide which of two neighbours it is.

    The footprints and pair distances of a camera are kept (``ctx.memo``): a solve
    associates the same camera again with another gate or overlap (the start, the best
    camera of the first stage), and only the matching itself is redone."""
    cfg = ctx.cfg
    ground, pair_distance = _pair_distances(ctx, camera, float(offset), tuple(bias), gate)
    # associate_trajectories(ground as a frame, ctx.ref_local, ...) on the arrays
    keep = ground.keep
    if len(keep) == 0 or len(ctx.ref_local) == 0:
        return Association()
    return _associate_arrays(
        ctx.grid,
        ground.keep_codes,
        ground.keep_ids,
        ground.t[keep],
        ground.east_m[keep],
        ground.north_m[keep],
        keep,
        gate_m=gate,
        min_common=max(2, round(overlap_s / cfg.association_step_s)),
        min_near_fraction=0.5,
        origin_en=(camera.east_m, camera.north_m),
        range_scale_m=cfg.range_scale_m,
        max_range_scale=cfg.max_range_scale,
        pair_distance=pair_distance,
        # the first stage takes tracks seen long enough only, however short they are
        strict_min_common=overlap_s >= cfg.first_stage_overlap_s,
        # a few probe vehicles among traffic that no reference reports: a probe whose
        # unreported neighbour fits about as well is not matched
        distinct_ratio=AMBIGUOUS_RATIO if cfg.reference_sparse else None,
    )


def consensus(assoc: Association, gate: float, cap: float = 10.0) -> float:
    """How much of the traffic a camera explains: per reference vehicle, its matched
    samples (at most ``cap``: a parked car matched for minutes is one vehicle, not a
    queue of them), each weighed by how far inside the gate its pair's mean distance
    lies. A wrong camera explains few vehicles."""
    per_vehicle: dict[str, float] = {}
    for c, n in assoc.support.items():
        r = assoc.pairs[c]
        per_vehicle[r] = per_vehicle.get(r, 0.0) + n * max(0.0, 1.0 - assoc.costs[c] / gate)
    return float(sum(min(v, cap) for v in per_vehicle.values()))


def _fit(
    ctx: _Context,
    rows: _Rows,
    pairs: dict[str, str],
    cam: PinholeCamera,
    off: float,
    space: FitSpace,
    loss: str,
    nfev: int,
    bias: tuple[float, ...] = NO_BIAS,
    max_boxes: int | None = None,
) -> tuple[LsqFit, BoxData] | None:
    """Solve on the matched rows; with ``max_boxes``, the matched rows inside their
    reference track's time span, a standing track's at most ``fit_max_per_track``, are
    thinned in time to about that many boxes (few vehicles keep every sample, many share
    the budget)."""
    idx = np.arange(len(rows))
    matched = rows.in_pairs(pairs)
    if max_boxes is not None:
        idx = _matched_at(ctx, rows, idx, pairs, matched, off)
        idx = _cap_standing_at(ctx, rows, idx, pairs)
        idx = _thin_at(rows, idx, max_boxes)
    assert ctx.table is not None
    data = _box_data_at(rows, idx, ctx.table, pairs, matched, off, cam, ctx.cfg)
    if len(data) < 4:
        return None
    if ctx.cfg.reference_bias_sigma_m > 0 and ctx.cfg.reference_sparse:
        # a few vehicles whose error is common to a pass: their offsets solved too
        # the probes' sizes held at the class prior (solved with the camera, a few
        # vehicles' sizes take up its focal length and distance: worse even on exact
        # fixes); their spread is marginalised in the covariance (sync_camera_roadsync)
        return fit_with_nuisance(
            data,
            reference_nuisance(data, pairs, ctx.cfg, segments=True, sized=True),
            cam,
            off,
            space,
            loss=loss,
            f_scale=ctx.cfg.robust_scale,
            max_nfev=nfev,
            start_bias=bias,
        )
    fit = fit_camera(
        data,
        cam,
        off,
        space,
        loss=loss,
        f_scale=ctx.cfg.robust_scale,
        max_nfev=nfev,
        start_bias=bias,
    )
    return fit, data


def _cap_standing_at(ctx: _Context, rows: _Rows, idx: NDArray, pairs: dict[str, str]) -> NDArray:
    """At most ``fit_max_per_track`` of the rows ``rows[idx]`` of each standing vehicle
    (its camera tracks that stand, all fragments of it together), evenly spread in time:
    the positions kept."""
    assert ctx.standing is not None
    codes = rows.codes[idx]
    if rows.standing is None:
        rows.standing = np.asarray(pd.Index(rows.uniques).isin(ctx.standing), dtype=bool)
    standing = rows.standing[codes]
    if not standing.any():
        return idx
    at = np.flatnonzero(standing)
    # the reference vehicle of each row, numbered by first appearance (as factorize
    # numbers the reference ids)
    number = {r: k for k, r in enumerate(dict.fromkeys(pairs.values()))}
    ref_of = np.array([number.get(pairs.get(u, ""), -1) for u in rows.uniques], dtype=np.int64)
    vehicle = pd.factorize(ref_of[codes[at]])[0]
    t = rows.t[idx][at]
    kept = _cap(np.arange(len(at)), vehicle, t, ctx.cfg.fit_max_per_track)
    keep = ~standing
    keep[at[kept]] = True
    return idx[keep]


def _matched_at(
    ctx: _Context,
    rows: _Rows,
    idx: NDArray,
    pairs: dict[str, str],
    matched: NDArray[np.bool_],
    offset: float,
) -> NDArray:
    """The rows ``rows[idx]`` of matched camera tracks (``matched``:
    ``rows.in_pairs(pairs)``) at times their reference track exists: the positions kept."""
    idx = idx[matched[rows.codes[idx]]]
    _, _, _, _, _, rids, first, last = ctx.grid
    if ctx.rid_index is None:
        ctx.rid_index = {r: k for k, r in enumerate(rids)}
    ref_k = np.full(len(rows.uniques), -1, np.intp)
    for k in np.flatnonzero(matched):
        ref_k[k] = ctx.rid_index.get(pairs[rows.uniques[k]], -1)
    k = ref_k[rows.codes[idx]]
    t = rows.t[idx] - offset
    ok = (k >= 0) & (t >= first[np.maximum(k, 0)] - 0.5) & (t <= last[np.maximum(k, 0)] + 0.5)
    return idx[ok]


def _thin_at(rows: _Rows, idx: NDArray, max_boxes: int) -> NDArray:
    """``_thin_to`` of the rows ``rows[idx]`` (on their arrays): the positions kept."""
    if len(idx) <= max_boxes:
        return idx
    t = rows.t[idx]
    codes = pd.factorize(rows.codes[idx])[0]
    n = int(codes.max()) + 1
    t_hi = np.full(n, -np.inf)
    t_lo = np.full(n, np.inf)
    np.maximum.at(t_hi, codes, t)
    np.minimum.at(t_lo, codes, t)
    seconds = float(pd.Series(t_hi - t_lo).clip(lower=0.1).sum())
    return idx[sample_positions(t, codes, max(seconds / max_boxes, 1e-3))]


def _thin_to(rows: pd.DataFrame, max_boxes: int) -> pd.DataFrame:
    """The rows thinned to one per time step of each track, the step chosen so that about
    ``max_boxes`` remain (all of them when there are fewer)."""
    if len(rows) <= max_boxes:
        return rows
    seconds = float(track_durations(rows).clip(lower=0.1).sum())
    return sample_in_time(rows, max(seconds / max_boxes, 1e-3))


def _solve(ctx: _Context, start: PinholeCamera) -> _Solved:
    """Staged: (1) only tracks seen with a reference for several seconds, a wide gate from
    the coarse start, then the working gate, associate -> fit (focal, pose) until the
    matching is stable, keeping the camera that explains the most traffic (the start
    included: a good start is never left for a worse camera); (2) from it, every track
    (fragments and short tracks join), the clock offset, the pole position and the
    principal point free, re-associated once more, then contradicted matches dropped."""
    cfg = ctx.cfg
    gate, first_s, later_s = cfg.gate_m, cfg.first_stage_overlap_s, cfg.later_stage_overlap_s
    early_rows, fit_rows = ctx.early_arrays, ctx.fit_arrays
    assert early_rows is not None and fit_rows is not None
    camera, offset, fit = start, 0.0, None
    assoc = _associate(ctx, camera, offset, 2.0 * gate, first_s)
    start_assoc = _associate(ctx, camera, offset, gate, first_s)
    best = (consensus(start_assoc, gate), camera, offset, start_assoc)
    gates = [2.0 * gate]
    pairs: dict[str, str] = {}
    rounds = 0
    first_pairs = len(set(assoc.pairs.values()))
    for rounds in range(1, cfg.max_rounds + 1):  # noqa: B007 (reported after)
        if not assoc.pairs:
            break
        changed = len(set(assoc.pairs.items()) ^ set(pairs.items()))
        stable = changed <= cfg.stable_fraction * max(len(pairs), 1)
        pairs = assoc.pairs
        if stable and fit is not None:
            break
        out = _fit(ctx, early_rows, pairs, camera, offset, ctx.early, cfg.early_loss, 30)
        if out is None:
            break
        fit = out[0]
        camera, offset = fit.camera, fit.time_offset_s
        assoc = _associate(ctx, camera, offset, gate, first_s)
        gates.append(gate)
        score = consensus(assoc, gate)
        if score > best[0]:
            best = (score, camera, offset, assoc)
    score0, camera, offset, _ = best
    if score0 <= 0.0:
        raise CameraFitError(
            "no camera track could be associated with a reference track "
            f"(gate {gates[0]:g} m after the coarse search): does the camera see the "
            "reference sensor's area?"
        )
    # stage 2: every track, the remaining parameters free
    assoc = _associate(ctx, camera, offset, gate, later_s)
    gates.append(gate)
    full = _lens_space(ctx, assoc.pairs)
    budget = cfg.fit_max_boxes
    out = _fit(
        ctx,
        fit_rows,
        assoc.pairs,
        camera,
        offset,
        full,
        cfg.robust_loss,
        30,
        NO_BIAS,
        min(cfg.first_fit_max_boxes, budget),
    )
    if out is None:
        raise CameraFitError("too few matched boxes to solve the camera")
    camera, offset, bias = out[0].camera, out[0].time_offset_s, out[0].box_bias
    pairs = _associate(ctx, camera, offset, gate, later_s, bias).pairs or assoc.pairs
    gates.append(gate)
    out = _fit(ctx, fit_rows, pairs, camera, offset, full, cfg.robust_loss, 50, bias, budget)
    if out is None:
        raise CameraFitError("too few matched boxes to solve the camera")
    fit, data = out
    bad = _outlier_tracks(fit, data, cfg)
    if bad and len(bad) <= 0.2 * len(pairs):
        # matches that the fitted camera contradicts: drop them and solve once more
        pairs = {c: r for c, r in pairs.items() if c not in bad}
        out = _fit(
            ctx,
            fit_rows,
            pairs,
            fit.camera,
            fit.time_offset_s,
            full,
            cfg.robust_loss,
            50,
            fit.box_bias,
            budget,
        )
        if out is not None:
            fit, data = out
    final = consensus(
        _associate(ctx, fit.camera, fit.time_offset_s, gate, first_s, fit.box_bias), gate
    )
    start_cost = objective(data, start, 0.0, full, cfg.robust_loss, cfg.robust_scale)
    return _Solved(fit, pairs, data, rounds, gates, first_pairs, final, start, start_cost, full)


def _lens_space(ctx: _Context, pairs: dict[str, str]) -> FitSpace:
    """The final solve's space, with what the data can carry: the pixel aspect and the
    principal point (with their priors) only with enough matched vehicles whose boxes
    spread over most of the image (else they trade with heading, pitch and focal length
    and only the prior would hold them); the detector's box bias only with enough
    vehicles over a range of distances (it grows with the box, 1 / range, where the
    pitch moves every row alike)."""
    full, cfg = ctx.full, ctx.cfg
    rows = ctx.fit_rows[ctx.fit_rows["track_id"].isin(list(pairs))]
    vehicles = len(set(pairs.values()))  # fragments of one vehicle count once
    lens_ok = vehicles >= cfg.min_tracks_for_intrinsics and len(rows) > 0
    bias_ok = vehicles >= cfg.min_tracks_for_box_bias and len(rows) > 0
    if lens_ok:
        x = 0.5 * (rows["x1"].to_numpy(float) + rows["x2"].to_numpy(float))
        y = rows["y2"].to_numpy(float)
        spread_x = np.ptp(np.quantile(x, [0.05, 0.95])) / ctx.entry.width
        spread_y = np.ptp(np.quantile(y, [0.05, 0.95])) / ctx.entry.height
        lens_ok = spread_x >= 0.5 and spread_y >= 0.3
    if bias_ok:
        h = (rows["y2"] - rows["y1"]).to_numpy(float)
        lo, hi = np.quantile(h, [0.1, 0.9])
        bias_ok = hi >= 1.5 * max(lo, 1.0)  # box sizes (ranges) differ by 1.5 x at least
    f = full.free
    return replace(
        full,
        free=(
            *f[:8],
            *(x and lens_ok for x in f[8:11]),
            *(x and bias_ok for x in f[11:15]),
            *(x and lens_ok for x in f[15:]),
        ),
    )


def _outlier_tracks(fit: LsqFit, data: BoxData, cfg: SyncConfig) -> set[str]:
    """Camera tracks whose median residual is far beyond the others' (wrong matches)."""
    r = np.abs(fit.residuals_sigma)
    r = np.where(np.isfinite(r), r, np.where(data.edge_ok, 1e3, np.nan))
    per_box = np.nanmedian(r, axis=1)
    per_track = pd.Series(per_box).groupby(data.track).median()
    limit = max(cfg.outlier_track_sigma, 3.0 * float(per_track.median()))
    bad = {str(t) for t in per_track.index[per_track.to_numpy() > limit]}
    if data.reference_shift_en is not None and cfg.reference_bias_sigma_m > 0:
        # a pass whose solved offset is improbable under the reference's noise (a 2D
        # normal's 99 % radius): the camera track is another vehicle than the probe
        shift = pd.Series(np.hypot(*data.reference_shift_en.T)).groupby(data.track).median()
        far = shift.to_numpy() > OFFSET_99 * cfg.reference_bias_sigma_m
        bad |= {str(t) for t in shift.index[far]}
    return bad


def _enough(out: _Solved, cfg: SyncConfig) -> bool:
    """The solve kept enough vehicles: the fewest a fit needs, and a fair part of those
    its first round matched."""
    n_tracks = matched_vehicles(out.data, out.pairs, cfg)
    return n_tracks >= max(cfg.min_matched_tracks, cfg.min_kept_fraction * out.first_pairs)


def _clearly_good(out: _Solved, cfg: SyncConfig) -> bool:
    """A solve that stops the search for more: enough vehicles and robust residuals
    within ``good_robust_sigma`` of the expected noise."""
    return robust_sigma(out.fit) <= cfg.good_robust_sigma and _enough(out, cfg)


def _solve_spread(
    context: Any, starts: list[PinholeCamera], cfg: SyncConfig, site_index: int | None = None
) -> tuple[_Solved, _Context, int]:
    """``_solve_from`` over starts anywhere on the heading ring: a solve's heading window
    is +-30 degrees around the start its context was built for, so the starts within 25
    degrees of the first are solved together in its window (``_solve_from``, the site's
    values included), every other start in a window of its own, until one is clearly
    good; the best by ``_solve_key``, its context and how many starts were solved."""
    h0 = starts[0].heading_deg
    near = [k for k, s in enumerate(starts) if abs(float(wrap_deg(s.heading_deg - h0))) <= 25.0]
    groups = [(h0, near, site_index if site_index in near else None)]
    groups += [(starts[k].heading_deg, [k], None) for k in range(len(starts)) if k not in near]
    best: tuple[_Solved, _Context] | None = None
    error: CameraFitError | None = None
    n = 0
    for heading, ks, site in groups:
        c = context(heading)
        try:
            site_k = None if site is None else ks.index(site)
            out, m = _solve_from(c, [starts[k] for k in ks], site_k)
        except CameraFitError as exc:
            error, n = exc, n + len(ks)
            continue
        n += m
        if best is None or _solve_key(out, cfg) > _solve_key(best[0], cfg):
            best = (out, c)
        if _clearly_good(out, cfg):
            break
    if best is None:
        raise error or CameraFitError("no start value to solve from")
    return best[0], best[1], n


def _solve_key(out: _Solved, cfg: SyncConfig) -> tuple[float, ...]:
    """How solves of one camera from different starts rank (larger is better): the most
    traffic explained by one with enough vehicles, then the smaller robust residuals.
    A reference of a few vehicles: a start that fits them well may still be wrong (its
    neighbours unreported), so a solution inside the site's bounds first (a clock offset
    at its bound is the follower of each probe matched in its place)."""
    enough = _enough(out, cfg)
    key: tuple[float, ...] = (
        out.consensus if enough else out.consensus - 1e9,
        -robust_sigma(out.fit),
    )
    if cfg.reference_sparse:
        key = (float(enough), -float(parameters_at_bounds(out.fit)), *key)
    return key


def _solve_from(
    ctx: _Context, starts: list[PinholeCamera], site_index: int | None = None
) -> tuple[_Solved, int]:
    """Solve from each start in turn until one is clearly good; keep the one that
    explains the most traffic (ties: the smaller robust residuals). The site's own
    values (``starts[site_index]``) are solved too whenever, as they are, they explain
    more traffic than the good result found: a good start is never left for a worse
    camera, and costs one association to check when it is not needed."""
    cfg = ctx.cfg
    best: tuple[tuple[float, ...], _Solved] | None = None
    errors: list[str] = []
    order = list(range(len(starts)))
    site_score = None
    if site_index is not None and site_index > 0:
        site = starts[site_index]
        site_score = consensus(
            _associate(ctx, site, 0.0, cfg.gate_m, cfg.first_stage_overlap_s), cfg.gate_m
        )
    tried: list[int] = []
    while order:
        k = order.pop(0)
        tried.append(k)
        try:
            out = _solve(ctx, starts[k])
        except CameraFitError as exc:
            errors.append(str(exc))
            continue
        key = _solve_key(out, cfg)
        if best is None or key > best[0]:
            best = (key, out)
        if _clearly_good(out, cfg) and not cfg.reference_sparse:
            if site_score is None or site_index in tried or best[1].consensus >= site_score:
                break
            assert site_index is not None  # site_score is set only with it
            order.remove(site_index)
            order.insert(0, site_index)  # the site's values explain more: solve them next
    if best is None:
        raise CameraFitError(errors[0] if errors else "no start value to solve from")
    return best[1], len(tried)


def _fit_summary(fit: LsqFit) -> dict[str, Any]:
    sigma = np.sqrt(np.clip(np.diag(fit.covariance), 0, None))
    return {name: float(s) for name, s in zip(fit.free_names, sigma, strict=True)}


def objective(
    data: BoxData,
    cam: PinholeCamera,
    offset: float,
    space: FitSpace,
    loss: str,
    f_scale: float,
    bias: tuple[float, ...] = NO_BIAS,
) -> float:
    """The solver's cost of a camera on matched data: the robust sum over box edges in
    units of their noise (``loss``, ``f_scale`` as in the fit) plus the priors' squares."""
    w = EDGE_WEIGHTS[None, :] / data.sigma_px[:, None]
    r = (box_residuals(cam, offset, data, bias) * w)[data.edge_ok]
    r = np.nan_to_num(r, nan=50.0)
    z = (r / f_scale) ** 2
    rho = _split_loss(loss, len(z))(z)[0]
    x = np.clip(space.pack(cam, offset, bias), *space.bounds())
    return float(0.5 * (f_scale**2 * np.sum(rho) + np.sum(space.prior_residuals(x) ** 2)))


def _verified_searches(cfg: SyncConfig) -> bool:
    """Searches are narrowed first and verified by their solve (``cfg.narrow_search``)
    against a LiDAR only: measured there; a noisy or sparse reference loosens what
    "clearly good" can tell, so there the whole grid is always searched."""
    return cfg.narrow_search and cfg.reference_kind == "lidar" and not cfg.reference_sparse


def search_narrowing(sv: StartValues, cfg: SyncConfig) -> frozenset[str]:
    """The estimates that first narrow the coarse search (``estimate_narrowing``), where
    searches are verified at all (``_verified_searches``)."""
    if not _verified_searches(cfg):
        return frozenset()
    return estimate_narrowing(sv)


def sync_camera_roadsync(
    entry: CameraEntry,
    cam: pd.DataFrame,
    ref: pd.DataFrame,
    cfg: SyncConfig,
    network: dict[str, float] | None = None,
    estimates: tuple[StartEstimate, ...] = (),
) -> CameraOutcome:
    """Synchronise one camera with roadsync's method. ``estimates``: start values from
    other sources (the camera's traffic, one image's geometry) with their standard
    deviations, fused where the site gives no value (see ``start_values``)."""
    t_start = time.perf_counter()
    geo = TangentPlane(entry.lat, entry.lon)
    ref_local = reference_local(ref, entry.lat, entry.lon, geo)
    plane = road_plane(ref_local)
    if plane is not None:
        ref_local = _into_road_frame(ref_local, plane)
    lens_cam = camera_from(entry, 40.0, 0.0, 10.0, 0.0, 8.0)
    cam = with_ideal_boxes(lens_cam, with_size_prior(cam))
    heading, heading_src, est = _initial_heading(entry, ref_local, cfg)
    if heading is not None and heading_src == "site" and plane is not None:
        heading = float(headings_in_frame(heading, plane.q)) % 360.0
    sv = start_values(entry, cfg, network, estimates)
    lo, hi = cfg.bounds.time_offset_s
    t0, t1 = ref_local["timestamp"].min() + lo, ref_local["timestamp"].max() + hi
    assoc_rows = cap_standing_tracks(
        sample_in_time(cam, cfg.association_step_s, t_min=t0, t_max=t1),
        cfg.association_max_per_track,
    )
    search = search_rows(
        sample_in_time(
            cam, cfg.search_step_s, t_min=t0, t_max=t1, max_per_track=cfg.search_max_per_track
        ),
        entry.height,
    )
    slots = _bucket_slots(ref_local)
    grid = _bucket_grid(ref_local, slots)
    dist = ref_local["distance_m"].to_numpy(float)
    fit_rows = sample_in_time(cam, cfg.fit_step_s, t_min=t0, t_max=t1)  # capped once matched

    def context(start_heading_deg: float) -> _Context:
        space = _space(entry, cfg, start_heading_deg, sv, heading_src == "site", plane)
        return _Context(
            entry,
            cfg,
            ref_local,
            grid,
            assoc_rows,
            fit_rows,
            float(np.quantile(dist, 0.99)) if len(dist) else 0.0,
            space,
            replace(space, free=(*space.free[:5], *(False,) * (len(space.free) - 5))),
            slots=slots,
        )

    # the searches, narrowest first, until one's solve is clearly good (the rule that
    # ends the search over starts): around the estimates (traffic, geometric; only the
    # best start and the start values are solved), then the whole grid at the site's or
    # Algorithm 1's heading, then, where the heading is Algorithm 1's own estimate,
    # every heading (Algorithm 1 was 104 and 141 degrees off on the real site's two
    # cameras without initial: values, both failed). A wrong estimate costs a search and
    # a solve, never the result
    plan: list[tuple[str, float | None, frozenset[str]]] = []
    narrow = search_narrowing(sv, cfg)
    if narrow:
        plan.append(("estimates", heading, narrow))
    plan.append(("whole", heading, frozenset()))
    if heading_src == "algorithm-1" and _verified_searches(cfg):
        plan.append(("every heading", None, frozenset()))
    results: list[tuple[_Solved, _Context, dict[str, Any]] | None] = []
    tried = evaluated = 0
    record: list[dict[str, Any]] = []
    error: CameraFitError | None = None
    for name, h, nar in plan:
        starts, summary = coarse_search(
            entry, search, ref_local, sv, h, cfg, tau_m=cfg.search_tau_m, grid=grid, narrow=nar
        )
        evaluated += summary["evaluated"]
        site_start = summary.get("site_start")
        if nar:  # the best grid point, and the start values when they explain more
            starts = starts[: 1 + (site_start or 0)]
        try:
            if h is None:  # starts anywhere on the ring: each its own heading window
                out, c, n = _solve_spread(context, starts, cfg, site_start)
            else:
                c = context(starts[0].heading_deg)
                out, n = _solve_from(c, starts, site_start)
        except CameraFitError as exc:
            out, n, error = None, len(starts), exc
        tried += n
        good = out is not None and _clearly_good(out, cfg)
        results.append((out, c, summary) if out is not None else None)
        record.append(
            {
                "search": name,
                **({"by": sorted(nar)} if nar else {}),
                "evaluated": summary["evaluated"],
                "starts_tried": n,
                "accepted": good,
                **(
                    {"robust_sigma": robust_sigma(out.fit), "consensus": out.consensus}
                    if out is not None
                    else {}
                ),
            }
        )
        if good:
            break
    # the kept solve: the clearly good one; else the whole grid's (the answer without
    # the verified searches: a search that was not verified never replaces it); else,
    # where that failed, the best of the others
    names = [r["search"] for r in record]
    if record[-1]["accepted"]:
        kept = len(record) - 1
    elif results[names.index("whole")] is not None:
        kept = names.index("whole")
    else:
        found = [k for k, r in enumerate(results) if r is not None]
        if not found:
            assert error is not None
            raise error
        kept = max(found, key=lambda k: _solve_key(results[k][0], cfg))  # type: ignore[index]
    best = results[kept]
    assert best is not None
    solved, ctx, search_summary = best
    record[kept]["kept"] = True
    if names[kept] == "every heading":  # Algorithm 1's heading was not kept
        heading, heading_src = None, "search"
    search_summary = {**search_summary, "evaluated": evaluated, "searches": record}
    if narrow:  # the estimates' search, as before (bench_traffic_start reads it)
        search_summary["narrowed"] = {
            k: v for k, v in record[0].items() if k not in ("search", "kept")
        } | ({"kept_after_whole_search": True} if kept == 0 and len(record) > 1 else {})
    fit, pairs, data = solved.fit, solved.pairs, solved.data
    if cfg.reference_bias_sigma_m > 0:  # a reference whose error is common to a pass
        # the calibration's uncertainty with the reference's slow bias (pieces of each
        # pass, correlated in time) and each probe's unknown size marginalised
        nuisance = reference_nuisance(data, pairs, cfg, segments=True, sized=ctx.sized)
        fit = replace(fit, covariance=nuisance_covariance(fit, data, solved.space, nuisance))
    search_summary["starts_tried"] = tried
    # before/after against the matched reference positions (footprint centres)
    # (on the matched tracks' rows every fit_step_s: the figures do not need every frame)
    rows = ctx.fit_rows[ctx.fit_rows["track_id"].isin(list(pairs))]
    t_after = rows["timestamp"].to_numpy(float) - fit.time_offset_s
    ref_ids = rows["track_id"].map(pairs).to_numpy()
    ref_after = reference_at(ctx.table or ref_local, ref_ids, t_after)
    ref_before = reference_at(ctx.table or ref_local, ref_ids, rows["timestamp"].to_numpy(float))
    start_cam = _enu_to_level(
        camera_from(
            entry,
            sv.vfov_deg,
            heading if heading is not None else solved.start.heading_deg,
            sv.pitch_deg,
            sv.roll_deg,
            sv.height_m,
        ),
        plane,
    )
    place = _placer(rows)  # camera_ground's footprints of these rows
    before = errors_summary(place(start_cam, NO_BIAS), ref_before[["east_m", "north_m"]].to_numpy())
    # the matched boxes without the fitted camera's lens, once for the three localisations
    # below (where the rows carry none of their own)
    boxes = rows[["x1", "y1", "x2", "y2"]].to_numpy(float)
    ideal_fit = None
    if fit.camera.dist and not all(c in rows.columns for c in IDEAL_COLUMNS):
        ideal_fit = ideal_boxes(fit.camera, boxes)
    pred_after = place(fit.camera, fit.box_bias, ideal_fit)
    ref_en = ref_after[["east_m", "north_m"]].to_numpy()
    after = errors_summary(pred_after, ref_en)
    residual_m = np.hypot(*(pred_after - ref_en).T)
    ref_dist_m = np.hypot(ref_en[:, 0] - fit.camera.east_m, ref_en[:, 1] - fit.camera.north_m)
    pixel_px = detector_px(fit, cfg)
    terms = error_terms(fit, pixel_px)
    # the same rows as localize places them by default (each track smoothed with its
    # motion, the likeliest kind's size where no class is given)
    smoothed_en = estimate_vehicles(
        fit.camera,
        rows
        if ideal_fit is None
        else rows.assign(**{c: ideal_fit[:, k] for k, c in enumerate(IDEAL_COLUMNS)}),
        box_bias=fit.box_bias,
        pixel_sigma_px=pixel_px,
        positions_only=True,
    ).position_en
    model = position_error_model(
        fit,
        data,
        ref_dist_m,
        residual_m,
        terms,
        np.hypot(*(smoothed_en - ref_en).T),
        reference_sigma_m=cfg.reference_bias_sigma_m,
        common_sigma_m=cfg.reference_common_sigma_m,
    )
    # the calibration's own error, for the status: the matched boxes localised as the
    # reference vehicles they are (their size and heading), so that a class prior that
    # misjudges a trailer does not count against the camera
    ref_size = np.stack(
        [
            np.where(np.isfinite(ref_after[c]), ref_after[c], rows[p].to_numpy(float))
            for c, p in zip(("length_m", "width_m", "height_m"), PRIOR_COLUMNS, strict=True)
        ]
        if all(c in ref_after.columns for c in ("length_m", "width_m", "height_m"))
        else [rows[p].to_numpy(float) for p in PRIOR_COLUMNS],
        axis=1,
    )
    as_matched = footprint_centres(
        fit.camera,
        boxes,
        ref_after["heading_deg"].to_numpy(float),
        *ref_size.T,
        box_bias=fit.box_bias,
        ideal_px=ideal_fit,
    )
    calibration_model = position_error_model(
        fit,
        data,
        ref_dist_m,
        np.hypot(*(as_matched - ref_en).T),
        # the status reads the box noise pessimistically where the reference is noisy:
        # the fit's own pixel residuals, the reference's noise in them (the data cannot
        # tell the two apart; the published error takes the detector's alone, above)
        terms if cfg.reference_kind == "lidar" else error_terms(fit),
        reference_sigma_m=cfg.reference_bias_sigma_m,
        common_sigma_m=cfg.reference_common_sigma_m,
    )
    fit_cost = objective(
        data,
        fit.camera,
        fit.time_offset_s,
        solved.space,
        cfg.robust_loss,
        cfg.robust_scale,
        fit.box_bias,
    )
    quality = assess(
        fit,
        data,
        pairs,
        cfg,
        model,
        ref_dist_m,
        residual_m,
        start_cost=solved.start_cost,
        fit_cost=fit_cost,
        calibration_model=calibration_model,
    )
    c = _level_to_enu(fit.camera, plane)
    lat, lon = geo.geodetic(c.east_m, c.north_m)
    fitd: dict[str, Any] = {
        "status": quality["status"],
        "reasons": quality["reasons"],
        "method": "roadsync",
        "matched_tracks": matched_vehicles(data, pairs, cfg),
        "matched_camera_tracks": len(set(data.track)),
        "points": len(data),
        "rmse_m": after["rmse_l_m"],
        "rms_px": fit.rms_px,
        "nfev": fit.nfev,
        "association_rounds": solved.rounds,
        "gates_m": solved.gates,
        "heading_source": heading_src,
        "heading_algorithm1_deg": est.heading_deg,
        "search": search_summary,
        "start": {
            "vfov_deg": sv.vfov_deg,
            "pitch_deg": sv.pitch_deg,
            "height_m": sv.height_m,
            "roll_deg": sv.roll_deg,
            "heading_deg": entry.initial.heading_deg if heading_src == "site" else heading,
            "heading_source": heading_src,
            "source": sv.source,
            "sigma": sv.sigma,
            "priors": sorted(sv.priors),
            "estimates": sv.estimates,
        },
        "position_offset_m": [c.east_m, c.north_m],
        "box_bias": list(fit.box_bias),
        "time_offset_s": fit.time_offset_s,
        "sigma": _fit_summary(fit),
        "data_share": fit.data_share,
        "cost": {"fit": fit_cost, "start": solved.start_cost},
        "consensus": solved.consensus,
        "intrinsics": "site" if entry.intrinsics is not None else "estimated",
        "road_plane": None
        if plane is None
        else {
            "slope_e": plane.slope_e,
            "slope_n": plane.slope_n,
            "tilt_deg": float(np.degrees(np.arctan(np.hypot(plane.slope_e, plane.slope_n)))),
            "rms_m": plane.rms_m,
            "rows": plane.n,
        },
        "uncertainty": quality["uncertainty"],
        "residual_coverage_p90": quality["residual_coverage_p90"],
        "before": before,
        "after": after,
        "seconds": time.perf_counter() - t_start,
    }
    camera = CalibratedCamera(
        id=entry.id,
        lat=float(lat),
        lon=float(lon),
        width=entry.width,
        height=entry.height,
        height_m=c.height_m,
        heading_deg=c.heading_deg % 360.0,
        pitch_deg=c.pitch_deg,
        roll_deg=c.roll_deg,
        focal_px=c.focal_px,
        cx=float(c.cx if c.cx is not None else entry.width / 2),
        cy=float(c.cy if c.cy is not None else entry.height / 2),
        time_offset_s=fit.time_offset_s,
        model="pinhole-ground-plane",
        fit=fitd,
        aspect=c.aspect,
        dist=c.dist,
        road_slope_e=c.road_slope_e,
        road_slope_n=c.road_slope_n,
        box_bias=fit.box_bias,
    )
    diag = {
        "heading": {
            "kept": est.track_ids,
            "headings_deg": est.headings_deg,
            "mode_deg": est.heading_deg,
        },
        "pairs": pairs,
        "residuals_px": np.round(fit.residuals_px, 2).tolist()[:2000],
    }
    return CameraOutcome(entry.id, camera, fitd, diag)
