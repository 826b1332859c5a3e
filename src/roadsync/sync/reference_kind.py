"""What kind of reference a site has, and what the camera fit makes of it.

The site file's reference entries say ``kind: lidar`` (the default: dense, 10 Hz,
decimetres), ``gnss`` (probe vehicles reporting their own fixes: few vehicles, 1-10
Hz, metres of noise, most of it a slow bias) or ``radar`` (a georeferenced radar: every
vehicle it sees, half a metre of noise; with ``reports: surface`` and its position, the
reflection on each vehicle's nearest face, moved to the centre by
:func:`surface_to_centre`). A LiDAR reference is used as it is, with
:class:`~roadsync.sync.config.SyncConfig` as given. For any other kind,
:func:`for_reference` derives from the reference's own properties, its declared noise
``sigma_m`` (per axis, metres; the kind's default when the site does not say) and its
rate measured on the tracks. Probes (``SPARSE_KINDS``: a few vehicles among traffic
that nobody reports) get all of the following; a radar (dense) only the grid, the held
headings, the box weights' noise (the declared noise in each box, no offsets solved:
hundreds of matched vehicles) and the widened gates, is otherwise searched, associated
and judged as against a LiDAR, and its declared noise enters the predicted error as
common to all its vehicles (``reference_common_sigma_m``):

* the tracks on the 0.1 s grid that the look-ups and time buckets of the method are
  built for (linear between fixes, never across a gap longer than 2.5 fix periods; a
  sparse reference is otherwise all gaps);
* below ``LOW_SPEED_MPS`` a receiver's Doppler heading is mostly noise: such fixes keep
  the heading of the nearest fix at speed of the same track;
* the box weights' reference noise: the fix-to-fix part of the noise, measured on the
  tracks (:func:`white_noise_m`), seen as often as the fit samples a fix (fixes
  ``1 / rate`` apart sampled every ``fit_step_s``: sqrt(samples per fix) times it, so
  that a fix counts once however often it is interpolated), and the part of the slow
  bias that the offsets below do not take up, counted once per piece
  (:func:`sample_noise_m`);
* the error as a slow bias (``reference_bias_sigma_m = sigma_m``, time constant
  ``bias_tau_s``): :func:`reference_nuisance` gives each matched pass an unknown 2D
  offset per piece (``tau / SEGMENTS_PER_TAU`` long) with a Gauss-Markov prior
  (sigma, correlation exp(-dt / tau)); :func:`fit_with_nuisance` solves them with the
  camera, :func:`nuisance_covariance` marginalises them out of its covariance, with,
  where the reference reports no size, each probe's unknown size (the class prior's
  spread; the roadsync method holds the sizes at the class prior in the solve: a few
  vehicles' sizes solved with the camera take up its focal length and distance), so
  that the calibration's uncertainty shrinks with the passes, not the fixes (the
  roadsync method calls both, and drops a pass whose offset is beyond the noise's 99 %
  radius as a wrong match);
* the association gate widened by the reference's 3 sigma, the coarse search likewise;
  (in roadsync_method and association) a probe is matched only when no other camera
  track seen at the same time fits it nearly as well, with no fragments, and every
  start is solved;
* the status counts passes: fewer than 2 matched vehicles fail (one pass's bias cannot
  be told from the camera's pose), fewer than 3 are degraded (a pass that disagrees
  with the others shows only among three).

A site whose references mix kinds is taken as its first kind other than ``lidar``, with
the largest noise of its entries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roadsync.geometry.camera import PinholeCamera
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import Site
from roadsync.io.trace import MOTION_COLUMNS
from roadsync.io.tracks import table_columns
from roadsync.localize.priors import SIZE_PRIORS
from roadsync.sync.config import SyncConfig
from roadsync.sync.lsq_fit import (
    EDGE_WEIGHTS,
    NAMES,
    NO_BIAS,
    BoxData,
    FitSpace,
    LsqFit,
    _boxes_and_jacobian,
    _split_loss,
    box_residuals,
    fit_camera,
)
from roadsync.sync.probe_smooth import smooth_probe_fixes

__all__ = [
    "DEFAULT_SIGMA_M",
    "DEFAULT_TAU_S",
    "GRID_S",
    "LOW_SPEED_MPS",
    "Nuisance",
    "ReferenceProfile",
    "fit_with_nuisance",
    "for_reference",
    "nuisance_covariance",
    "parameters_at_bounds",
    "reference_nuisance",
    "reference_profile",
    "resample_reference",
    "sample_noise_m",
]

# per-axis position noise (m) of each kind when the site does not give ``sigma_m``: a
# LiDAR's is SyncConfig.reference_sigma_m; a phone-grade or fleet GNSS receiver's 1-3 m;
# a georeferenced radar's half a metre
DEFAULT_SIGMA_M = {"lidar": 0.15, "gnss": 2.0, "radar": 0.5}
GRID_S = 0.1  # the method's look-ups interpolate over at most 0.5 s
MAX_GAP_PERIODS = 2.5  # interpolate across a missed fix or two, not across a dropout
LOW_SPEED_MPS = 1.5
# time constant (s) of a kind's slowly varying error when the site does not give
# ``bias_tau_s``: a GNSS receiver's (multipath, atmosphere) drifts over tens of seconds
DEFAULT_TAU_S = {"lidar": 1.0, "gnss": 30.0, "radar": 10.0}
# kinds that report a few vehicles among traffic they do not report (SyncConfig.
# reference_sparse); a radar, like a LiDAR, reports every vehicle it sees
SPARSE_KINDS = frozenset({"gnss"})
SEGMENTS_PER_TAU = 6  # the bias held piecewise constant over tau / 6 (2 fixes at least)


@dataclass(frozen=True)
class ReferenceProfile:
    """The site's reference as the fit sees it: kind (``lidar`` when every entry is a
    LiDAR, else a sparse kind if any entry is one, else the first other kind), fix rate
    (Hz, median over tracks), declared noise (m per axis, the largest of the entries) and
    number of tracks."""

    kind: str
    rate_hz: float
    sigma_m: float
    tracks: int
    tau_s: float = 30.0

    @property
    def dense(self) -> bool:
        """Whether the reference reports all the traffic it sees (LiDAR, radar), not a
        few vehicles among it (probe GNSS)."""
        return self.kind not in SPARSE_KINDS


def reference_profile(site: Site, ref: pd.DataFrame) -> ReferenceProfile:
    """The reference's profile from the site's entries and the tracks' own times."""
    kinds = [r.kind for r in site.reference]
    # a few probes among other references: sparse, whatever the order of the entries
    kind = next((k for k in kinds if k in SPARSE_KINDS), None)
    kind = kind or next((k for k in kinds if k != "lidar"), "lidar")
    sigma = max(r.sigma_m or DEFAULT_SIGMA_M[r.kind] for r in site.reference)
    tau = max(r.bias_tau_s or DEFAULT_TAU_S[r.kind] for r in site.reference)
    n = int(ref["track_id"].nunique())
    return ReferenceProfile(kind, fix_rate_hz(ref), float(sigma), n, float(tau))


def fix_rate_hz(ref: pd.DataFrame) -> float:
    """Median rate of the fixes within tracks (Hz); NaN with no two fixes in a track."""
    df = ref.sort_values(["track_id", "timestamp"], kind="stable")
    dt = np.diff(df["timestamp"].to_numpy(float))
    same = df["track_id"].to_numpy()[1:] == df["track_id"].to_numpy()[:-1]
    dt = dt[same & (dt > 1e-6)]
    return float(1.0 / np.median(dt)) if len(dt) else float("nan")


def white_noise_m(ref: pd.DataFrame, sigma_m: float) -> float:
    """The fix-to-fix part of the reference's position noise (m per axis), measured on
    its tracks: the robust spread (MAD) of second differences of evenly spaced fixes,
    / sqrt(6) (a vehicle's own acceleration adds to it: an upper bound), at most
    ``sigma_m``; ``sigma_m`` without three evenly spaced fixes."""
    if ref.empty:
        return sigma_m
    df = ref.sort_values(["track_id", "timestamp"], kind="stable")
    plane = TangentPlane(float(df["lat"].iloc[0]), float(df["lon"].iloc[0]))
    en = plane.enu(df["lat"].to_numpy(float), df["lon"].to_numpy(float))
    t = df["timestamp"].to_numpy(float)
    tid = df["track_id"].to_numpy()
    a, b, c = slice(None, -2), slice(1, -1), slice(2, None)
    even = (tid[a] == tid[b]) & (tid[b] == tid[c])
    dt1, dt2 = t[b] - t[a], t[c] - t[b]
    even &= (dt1 > 1e-6) & (np.abs(dt2 - dt1) < 1e-3 * np.maximum(dt1, 1e-3))
    if even.sum() < 10:
        return sigma_m
    d2 = (en[c] - 2.0 * en[b] + en[a])[even]
    mad = 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return float(min(sigma_m, np.sqrt(np.mean(mad**2)) / math.sqrt(6.0)))


def _track_runs(ids: NDArray) -> list[tuple[int, int]]:
    """(first, past-last) row of each track in ``ids`` sorted by track."""
    if len(ids) == 0:
        return []
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    return list(zip(starts.tolist(), [*starts[1:].tolist(), len(ids)], strict=True))


def _hold_heading(heading: NDArray, speed: NDArray) -> NDArray:
    """Headings of fixes below LOW_SPEED_MPS replaced by the nearest fix's at speed."""
    fast = speed >= LOW_SPEED_MPS
    if fast.all() or not fast.any():
        return heading
    idx = np.flatnonzero(fast)
    k = np.clip(np.searchsorted(idx, np.arange(len(heading))), 1, len(idx) - 1)
    lo, hi = idx[np.maximum(k - 1, 0)], idx[np.minimum(k, len(idx) - 1)]
    pos = np.arange(len(heading))
    nearest = np.where(np.abs(pos - lo) <= np.abs(hi - pos), lo, hi)
    if len(idx) == 1:
        nearest = np.full(len(heading), idx[0])
    return np.where(fast, heading, heading[nearest])


def resample_reference(ref: pd.DataFrame, rate_hz: float) -> pd.DataFrame:
    """Each track on the site-wide GRID_S grid inside its span, linear between fixes
    (headings on the circle, held from the nearest fix at speed below LOW_SPEED_MPS),
    none between fixes more than MAX_GAP_PERIODS / ``rate_hz`` apart; other numeric
    columns likewise, text columns from the fix before."""
    max_gap = MAX_GAP_PERIODS / rate_hz if np.isfinite(rate_hz) and rate_hz > 0 else 1.0
    numeric = [
        c
        for c in ref.columns
        if c not in ("timestamp", "track_id") and pd.api.types.is_numeric_dtype(ref[c])
    ]
    text = [c for c in ref.columns if c not in ("timestamp", "track_id", *numeric)]
    # one pass over plain arrays, track by track (a frame per track cost 3 ms each: 6 s
    # for the 2,000 tracks of four radars)
    srt = ref.sort_values(["track_id", "timestamp"], kind="stable")
    ids = srt["track_id"].to_numpy()
    times = srt["timestamp"].to_numpy(float)
    cols = {c: srt[c].to_numpy(float) for c in numeric}
    texts = {c: srt[c].to_numpy() for c in text}
    hold = "heading_deg" in srt.columns and "speed_mps" in srt.columns
    parts: dict[str, list[NDArray]] = {c: [] for c in ref.columns}
    for lo, hi in _track_runs(ids):
        t = times[lo:hi]
        if len(t) < 2:  # a single fix, as it is
            parts["timestamp"].append(t)
            parts["track_id"].append(ids[lo:hi])
            for c in numeric:
                parts[c].append(cols[c][lo:hi])
            for c in text:
                parts[c].append(texts[c][lo:hi])
            continue
        grid = np.arange(math.ceil(t[0] / GRID_S - 1e-6), math.floor(t[-1] / GRID_S + 1e-6) + 1)
        grid = grid * GRID_S
        k = np.clip(np.searchsorted(t, grid, side="right"), 1, len(t) - 1)
        ok = (t[k] - t[k - 1] <= max_gap + 1e-9) | (np.abs(grid - t[k - 1]) < 1e-6)
        grid, k = grid[ok], k[ok]
        parts["timestamp"].append(grid)
        parts["track_id"].append(np.full(len(grid), ids[lo], dtype=object))
        heading = None
        if hold:
            heading = _hold_heading(cols["heading_deg"][lo:hi], cols["speed_mps"][lo:hi])
        for c in numeric:
            v = cols[c][lo:hi]
            if c == "heading_deg":
                v = np.degrees(np.unwrap(np.radians(heading if heading is not None else v)))
                parts[c].append(np.interp(grid, t, v) % 360.0)
            else:
                parts[c].append(np.interp(grid, t, v))
        for c in text:
            parts[c].append(texts[c][lo:hi][k - 1])
    df = pd.DataFrame(
        {c: np.concatenate(v) if v else np.zeros(0) for c, v in parts.items()},
        columns=list(ref.columns),
    )
    df["track_id"] = df["track_id"].astype(ref["track_id"].dtype)
    return df.sort_values(["timestamp", "track_id"], kind="stable").reset_index(drop=True)


SURFACE_SCATTER_M = 0.5  # how far a radar's reflection strays along a face (m)


def surface_to_centre(ref: pd.DataFrame, radar_lat: float, radar_lon: float) -> pd.DataFrame:
    """A radar's reported points (the reflection on each vehicle's box nearest the radar
    at ``radar_lat``, ``radar_lon``) moved to the vehicles' footprint centres, the box
    of ``heading_deg`` and of ``length_m`` x ``width_m`` where the table gives them, else
    a car's. Along each of the box's axes the radar lies beyond one face (the reflection
    is on that face: the centre is half the box's extent behind it) or between the two
    (the reflection is opposite the radar wherever the centre is: the centre is put
    opposite too, the middle of where it can be, up to half that extent off: a car seen
    from the side, 2.3 m along its length). Which of the two is told by how far the radar
    is from the reported point along that axis, softly over ``SURFACE_SCATTER_M`` (a
    reflection strays along the face). Other columns unchanged."""
    if ref.empty:
        return ref
    plane = TangentPlane(radar_lat, radar_lon)
    p = plane.enu(ref["lat"].to_numpy(float), ref["lon"].to_numpy(float))
    h = np.radians(ref["heading_deg"].to_numpy(float))
    fwd = np.stack([np.sin(h), np.cos(h)], axis=1)
    right = np.stack([np.cos(h), -np.sin(h)], axis=1)
    car = SIZE_PRIORS["car"]
    half = []
    for c, default in (("length_m", car[0]), ("width_m", car[1])):
        v = ref[c].to_numpy(float) if c in ref.columns else np.full(len(ref), np.nan)
        half.append(0.5 * np.where(np.isfinite(v) & (v > 0), v, default))
    radar = -p  # the radar (the plane's origin) from each reported point
    side_l = np.clip(np.einsum("ij,ij->i", radar, fwd) / SURFACE_SCATTER_M, -1.0, 1.0)
    side_w = np.clip(np.einsum("ij,ij->i", radar, right) / SURFACE_SCATTER_M, -1.0, 1.0)
    centre = p - (half[0] * side_l)[:, None] * fwd - (half[1] * side_w)[:, None] * right
    lat, lon = plane.geodetic(centre[:, 0], centre[:, 1])
    out = ref.copy()
    out["lat"], out["lon"] = lat, lon
    return out


def surface_tracks_to_centres(
    ref: pd.DataFrame, radar_lat: float, radar_lon: float
) -> pd.DataFrame:
    """:func:`surface_to_centre` on one radar's tracks as read (the reference's
    ``reports: surface``), with each track's heading held from its fixes at speed below
    LOW_SPEED_MPS (a radar's heading is its velocity's: noise at a standstill); a track
    never at speed has no heading, so its points move along the line of sight, by half
    the mean of a car's length and width (its aspect unknown). Rows in the input order."""
    if ref.empty:
        return ref
    order = np.lexsort((ref["timestamp"].to_numpy(float), ref["track_id"].astype(str)))
    df = ref.iloc[order]
    ids = df["track_id"].astype(str).to_numpy()
    heading = df["heading_deg"].to_numpy(float).copy()
    speed = df["speed_mps"].to_numpy(float)
    still = np.zeros(len(df), bool)
    for lo, hi in _track_runs(ids):
        if (speed[lo:hi] >= LOW_SPEED_MPS).any():
            heading[lo:hi] = _hold_heading(heading[lo:hi], speed[lo:hi])
        else:
            still[lo:hi] = True
    plane = TangentPlane(radar_lat, radar_lon)
    en = plane.enu(df["lat"].to_numpy(float), df["lon"].to_numpy(float))
    sight = np.degrees(np.arctan2(en[:, 0], en[:, 1])) % 360.0  # from the radar
    car = SIZE_PRIORS["car"]
    side = 0.5 * (car[0] + car[1])
    moved = df.assign(heading_deg=np.where(still, sight, heading))
    for c in ("length_m", "width_m"):  # surface_to_centre takes a car's where not given
        v = df[c].to_numpy(float) if c in df.columns else np.full(len(df), np.nan)
        moved[c] = np.where(still, side, v)
    centres = surface_to_centre(moved, radar_lat, radar_lon)
    out = df.copy()
    out["lat"], out["lon"] = centres["lat"].to_numpy(), centres["lon"].to_numpy()
    back = np.empty(len(order), int)
    back[order] = np.arange(len(order))
    return out.iloc[back].reset_index(drop=True)


def sample_noise_m(
    white_m: float, sigma_m: float, rate_hz: float, segment_s: float, tau_s: float, cfg: SyncConfig
) -> float:
    """The reference noise (m per axis) that one box of the fit stands for, so that the
    fit counts each independent error once, however often it is sampled:

    * the white part (``white_m``), independent from fix to fix: a fix 1 / rate apart is
      sampled every ``fit_step_s`` (sqrt(samples per fix) times it);
    * the part of the slow bias that the piecewise-constant offsets do not take up: a
      Gauss-Markov bias (``sigma_m``, ``tau_s``) strays from its piece's mean by
      ``sigma^2 segment / (3 tau)`` in variance (``segment << tau``), the same for every
      box of the piece (sqrt(samples per piece) times it).

    Without the second part a 10 Hz reference counted its fixes as ten times the
    information of a 1 Hz one, while its error is the same slow bias: the boxes then
    outweighed the pose's priors and the solved offsets took up a wrong camera."""
    per_fix = max(1.0, (1.0 / rate_hz) / cfg.fit_step_s)
    per_piece = max(1.0, segment_s / cfg.fit_step_s)
    drift_var = sigma_m**2 * min(1.0, segment_s / (3.0 * tau_s))
    return math.sqrt(white_m**2 * per_fix + drift_var * per_piece)


def _entry_of_rows(site: Site, ref: pd.DataFrame) -> NDArray[np.int64]:
    """Per row of ``ref`` (``pipeline.load_reference``'s table: track ids prefixed by the
    entry's id and ':' where the site has several entries) the index of its entry in
    ``site.reference`` (-1: none)."""
    if len(site.reference) == 1:
        return np.zeros(len(ref), np.int64)
    ids = ref["track_id"].astype(str)
    out = np.full(len(ref), -1, np.int64)
    # the longest id first: an entry's id may itself hold a ':' or begin another's
    for k in sorted(range(len(site.reference)), key=lambda k: -len(site.reference[k].id)):
        mine = (out < 0) & ids.str.startswith(site.reference[k].id + ":").to_numpy(bool)
        out[mine] = k
    return out


def _own_motion(site: Site, entry: int) -> bool:
    """Whether the reference entry's file has heading and speed columns of its own (a
    receiver's), not derived from its trace on reading (``io.trace``)."""
    names = table_columns(site.path(site.reference[entry].tracks))
    return all(c in names for c in MOTION_COLUMNS)


def smooth_sparse_entries(site: Site, ref: pd.DataFrame) -> pd.DataFrame:
    """``ref`` with the fixes of the site's sparse entries (probe GNSS) smoothed along
    each pass (``probe_smooth.smooth_probe_fixes``), each entry with the fix-to-fix noise
    measured on its own fixes and its receiver's velocity where its file has one; the
    rows of other entries (a LiDAR, a radar beside the probes) as they are."""
    entry = _entry_of_rows(site, ref)
    out = ref
    for k, r in enumerate(site.reference):
        rows = entry == k
        if r.kind not in SPARSE_KINDS or not rows.any():
            continue
        part = ref[rows]
        white = white_noise_m(part, r.sigma_m or DEFAULT_SIGMA_M[r.kind])
        smoothed = smooth_probe_fixes(part, white, _own_motion(site, k))
        if smoothed is part:
            continue
        if out is ref:
            out = ref.copy()
        out.loc[rows, "lat"] = smoothed["lat"].to_numpy()
        out.loc[rows, "lon"] = smoothed["lon"].to_numpy()
    return out


def for_reference(
    site: Site, ref: pd.DataFrame, cfg: SyncConfig
) -> tuple[pd.DataFrame, SyncConfig, ReferenceProfile | None]:
    """The reference tracks and the configuration for the site's kind of reference (see
    the module); a LiDAR reference and its configuration as they are (profile None)."""
    if all(r.kind == "lidar" for r in site.reference) or ref.empty:
        return ref, cfg, None
    prof = reference_profile(site, ref)
    rate = prof.rate_hz if np.isfinite(prof.rate_hz) else 1.0
    sigma = prof.sigma_m
    sparse = not prof.dense
    white = white_noise_m(ref, sigma)
    if sparse and cfg.smooth_probes:
        ref = smooth_sparse_entries(site, ref)
    tracks = resample_reference(ref, rate)
    if sparse:
        segment = max(prof.tau_s / SEGMENTS_PER_TAU, 2.0 / rate)
        box_sigma = sample_noise_m(white, sigma, rate, segment, prof.tau_s, cfg)
    else:
        # every vehicle it sees (a radar): the fit solves no offsets (hundreds of matched
        # vehicles), each box carries the whole declared error; the covariance still
        # marginalises an offset per matched vehicle (sync_camera_roadsync)
        segment = float("inf")
        per_fix = max(1.0, (1.0 / rate) / cfg.fit_step_s)
        box_sigma = math.hypot(white * math.sqrt(per_fix), sigma)
    out = cfg.with_(
        reference_kind=prof.kind,
        reference_sparse=sparse,
        reference_sigma_m=max(cfg.reference_sigma_m, box_sigma),
        reference_bias_sigma_m=sigma,
        # many vehicles average their own errors away, not what they share: the declared
        # noise bounds that (a few probe passes' biases are independent: modelled above)
        reference_common_sigma_m=0.0 if sparse else sigma,
        reference_bias_segment_s=segment,
        reference_bias_tau_s=prof.tau_s,
        gate_m=math.hypot(cfg.gate_m, 3.0 * sigma),
        search_tau_m=math.hypot(cfg.search_tau_m, 3.0 * sigma),
        # passes: one pass's bias cannot be told from the pose, a bad one shows among three
        min_matched_tracks=min(cfg.min_matched_tracks, 2) if sparse else cfg.min_matched_tracks,
        min_ok_tracks=min(cfg.min_ok_tracks, 3) if sparse else cfg.min_ok_tracks,
    )
    return tracks, out, prof


@dataclass(frozen=True)
class Nuisance:
    """Unknowns of the reference shared by groups of boxes: ``offset`` (its position
    error, 2D, per ``offset_group``, prior ``offset_sigma_m`` per axis) and, where the
    reference reports no size, ``size`` (length, width, height per ``size_group``, prior
    ``size_sigma_m`` about the class prior)."""

    offset_group: NDArray
    offset_sigma_m: float
    size_group: NDArray | None = None
    size_sigma_m: tuple[float, float, float] = (0.45, 0.12, 0.12)
    # the offsets' prior as a square-root information matrix (2 k x 2 k, east and north
    # of each group interleaved, groups in sorted order); None: independent, sigma each
    offset_sqrt_info: NDArray | None = None

    def layout(self) -> tuple[NDArray, int, NDArray | None, int]:
        _, g_off = np.unique(np.asarray(self.offset_group).astype(str), return_inverse=True)
        n_off = int(g_off.max()) + 1 if len(g_off) else 0
        if self.size_group is None:
            return g_off, n_off, None, 0
        _, g_size = np.unique(np.asarray(self.size_group).astype(str), return_inverse=True)
        return g_off, n_off, g_size, int(g_size.max()) + 1 if len(g_size) else 0

    def prior_sqrt_info(self) -> NDArray:
        """(k, k) square-root information of the nuisance values' Gaussian prior."""
        _, n_off, _, n_size = self.layout()
        off = (
            self.offset_sqrt_info
            if self.offset_sqrt_info is not None
            else np.eye(2 * n_off) / self.offset_sigma_m
        )
        out = np.zeros((2 * n_off + 3 * n_size,) * 2)
        out[: 2 * n_off, : 2 * n_off] = off
        k = np.arange(2 * n_off, len(out))
        out[k, k] = 1.0 / np.tile(self.size_sigma_m, n_size)
        return out

    def apply(self, data: BoxData, x: NDArray) -> BoxData:
        """The data with the reference moved (and sized) by the nuisance values ``x``."""
        g_off, n_off, g_size, _ = self.layout()
        centre = data.centre_en + x[: 2 * n_off].reshape(-1, 2)[g_off]
        size = data.size_m
        if g_size is not None:
            size = np.maximum(size + x[2 * n_off :].reshape(-1, 3)[g_size], 0.3)
        return replace(data, centre_en=centre, size_m=size)

    def columns(
        self,
        cam: PinholeCamera,
        dt: float,
        data: BoxData,
        bias: tuple[float, ...],
        w: NDArray,
    ) -> NDArray:
        """(n, 4, k) weighted derivatives of the box residuals by the nuisance values
        (forward differences), at ``data`` as it is."""
        g_off, n_off, g_size, n_size = self.layout()
        rows = np.arange(len(data))
        base = box_residuals(cam, dt, data, bias)
        out = np.zeros((len(data), 4, 2 * n_off + 3 * n_size))
        step = 0.05
        for axis in range(2):
            shift = np.zeros(2)
            shift[axis] = step
            moved = replace(data, centre_en=data.centre_en + shift)
            d = np.nan_to_num((box_residuals(cam, dt, moved, bias) - base) / step)
            out[rows, :, 2 * g_off + axis] = d * w
        if g_size is not None:
            for axis in range(3):
                grow = np.zeros(3)
                grow[axis] = step
                moved = replace(data, size_m=data.size_m + grow)
                d = np.nan_to_num((box_residuals(cam, dt, moved, bias) - base) / step)
                out[rows, :, 2 * n_off + 3 * g_size + axis] = d * w
        return out


def _weighted_jacobian(
    cam: PinholeCamera, dt: float, data: BoxData, bias: tuple[float, ...], space: FitSpace
) -> NDArray:
    """(n, 4, free) derivatives of the weighted box residuals by the free parameters."""
    w = EDGE_WEIGHTS[None, :] / data.sigma_px[:, None]
    centre = data.centre_en - data.velocity_en * dt
    _, j = _boxes_and_jacobian(
        cam, centre, data.heading_deg, data.size_m, data.velocity_en, data.ground_z_m, bias
    )
    assert j is not None
    free = np.array(space.free)
    return np.nan_to_num(j[:, :, free] * w[:, :, None], nan=0.0, posinf=0.0, neginf=0.0)


def nuisance_covariance(fit: LsqFit, data: BoxData, space: FitSpace, nuisance: Nuisance) -> NDArray:
    """The fit's covariance over its free parameters with the reference's nuisance
    values (:class:`Nuisance`) marginalised: the posterior of the Gauss-Newton
    information of the box edges augmented with their columns and priors. The data's
    scale is the fit's robust scale, never below the declared noise (1: offsets that
    absorb part of the residuals leave a scale below the noise they stand for)."""
    cam, dt, bias = fit.camera, fit.time_offset_s, fit.box_bias
    w = EDGE_WEIGHTS[None, :] / data.sigma_px[:, None]
    mask = data.edge_ok
    j_t = _weighted_jacobian(cam, dt, data, bias, space)[mask]
    j_n = nuisance.columns(cam, dt, data, bias, w)[mask]
    rw = (box_residuals(cam, dt, data, bias) * w)[mask]
    rw = rw[np.isfinite(rw)]
    s = 1.4826 * float(np.median(np.abs(rw - np.median(rw)))) if len(rw) else 1.0
    s = max(s, 1.0) if np.isfinite(s) else 1.0
    j_all = np.hstack([j_t, j_n])
    n_t = j_t.shape[1]
    info = j_all.T @ j_all / (s * s)
    prior = space.prior_jacobian(n_t)
    info[:n_t, :n_t] += prior.T @ prior
    root = nuisance.prior_sqrt_info()
    info[n_t:, n_t:] += root.T @ root
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return np.full((n_t, n_t), np.inf)
    return np.asarray(cov[:n_t, :n_t])


def fit_with_nuisance(
    data: BoxData,
    nuisance: Nuisance,
    start: PinholeCamera,
    start_offset_s: float,
    space: FitSpace,
    *,
    loss: str = "soft_l1",
    f_scale: float = 2.0,
    max_nfev: int = 200,
    start_bias: tuple[float, ...] = NO_BIAS,
) -> tuple[LsqFit, BoxData]:
    """``fit_camera`` with the reference's nuisance values (:class:`Nuisance`: an offset
    per pass or piece of it, a size per vehicle) solved jointly, each with its prior:
    the MAP of the camera given a reference whose error is common to a pass. Returns
    the camera's fit at the joint solution with the nuisance values held, and the data
    with the reference moved and sized by them (``reference_shift_en`` set)."""
    root = nuisance.prior_sqrt_info()
    n_b = len(root)
    lo, hi = space.bounds()
    x_cam = np.clip(space.pack(start, start_offset_s, start_bias), lo + 1e-9, hi - 1e-9)
    n_t = len(x_cam)
    w = EDGE_WEIGHTS[None, :] / data.sigma_px[:, None]
    mask = data.edge_ok
    n_data = int(mask.sum())
    prior_t = space.prior_jacobian(n_t)
    prior_jac = np.hstack([prior_t, np.zeros((len(prior_t), n_b))])
    nuis_jac = np.hstack([np.zeros((n_b, n_t)), root])

    def fun(x: NDArray) -> NDArray:
        cam, dt = space.unpack(x[:n_t], start, start_offset_s)
        d = nuisance.apply(data, x[n_t:])
        r = box_residuals(cam, dt, d, space.unpack_bias(x[:n_t], start_bias)) * w
        return np.concatenate(
            [np.nan_to_num(r[mask], nan=50.0), space.prior_residuals(x[:n_t]), root @ x[n_t:]]
        )

    def jac(x: NDArray) -> NDArray:
        cam, dt = space.unpack(x[:n_t], start, start_offset_s)
        d = nuisance.apply(data, x[n_t:])
        bias = space.unpack_bias(x[:n_t], start_bias)
        j_t = _weighted_jacobian(cam, dt, d, bias, space)[mask]
        j_n = nuisance.columns(cam, dt, d, bias, w)[mask]
        return np.vstack([np.hstack([j_t, j_n]), prior_jac, nuis_jac])

    sol = least_squares(
        fun,
        np.concatenate([x_cam, np.zeros(n_b)]),
        jac=jac,
        bounds=(
            np.concatenate([lo, np.full(n_b, -np.inf)]),
            np.concatenate([hi, np.full(n_b, np.inf)]),
        ),
        loss=_split_loss(loss, n_data),
        f_scale=f_scale,
        x_scale="jac",
        max_nfev=max_nfev,
        method="trf",
        tr_solver="lsmr",  # hundreds of columns: an SVD of the whole Jacobian per step is slow
    )
    shifted = nuisance.apply(data, sol.x[n_t:])
    shifted = replace(shifted, reference_shift_en=shifted.centre_en - data.centre_en)
    cam, dt = space.unpack(sol.x[:n_t], start, start_offset_s)
    # the camera's fit at the joint solution, the nuisance values held (converges at once)
    fit = fit_camera(
        shifted,
        cam,
        dt,
        space,
        loss=loss,
        f_scale=f_scale,
        max_nfev=3,
        start_bias=space.unpack_bias(sol.x[:n_t], start_bias),
    )
    return replace(fit, nfev=fit.nfev + int(sol.nfev)), shifted


def reference_nuisance(
    data: BoxData, pairs: dict[str, str], cfg: SyncConfig, segments: bool, sized: bool
) -> Nuisance:
    """The nuisance of a reference whose error is common to a pass: an offset per matched
    reference vehicle (``segments``: per ``cfg.reference_bias_segment_s`` piece of its
    pass), a size per vehicle unless the reference reports sizes (``sized``)."""
    vehicle = pd.Series(data.track).map(pairs).fillna("").astype(str).to_numpy()
    size_group = None if sized else vehicle
    seg, sigma = cfg.reference_bias_segment_s, cfg.reference_bias_sigma_m
    if not segments or not np.isfinite(seg) or data.time_s is None:
        return Nuisance(vehicle, sigma, size_group)
    t = np.asarray(data.time_s, float)
    first = pd.Series(t).groupby(vehicle).transform("min").to_numpy()
    piece = np.floor((t - first) / seg).astype(int)
    group = np.array([f"{r}#{k:06d}" for r, k in zip(vehicle, piece, strict=True)])
    names = np.unique(group)
    # a Gauss-Markov prior over each pass's pieces: cov = sigma^2 exp(-|dt| / tau)
    owner = np.array([n.rsplit("#", 1)[0] for n in names])
    mid = np.array([float(n.rsplit("#", 1)[1]) for n in names]) * seg
    root = np.zeros((2 * len(names),) * 2)
    for r in np.unique(owner):
        k = np.flatnonzero(owner == r)
        cov = sigma**2 * np.exp(-np.abs(mid[k, None] - mid[None, k]) / cfg.reference_bias_tau_s)
        w = np.linalg.inv(np.linalg.cholesky(cov + 1e-9 * sigma**2 * np.eye(len(k))))
        for axis in range(2):
            root[np.ix_(2 * k + axis, 2 * k + axis)] = w
    return Nuisance(group, sigma, size_group, offset_sqrt_info=root)


def parameters_at_bounds(fit: LsqFit) -> int:
    """How many of the fit's bounded parameters ended at a bound (within 0.1 % of the
    range, as the status counts them): the solve wanted to go beyond what the site allows
    there, so its minimum is not one of the model's."""
    values = dict(
        zip(NAMES, FitSpace.pack_all(fit.camera, fit.time_offset_s, fit.box_bias), strict=True)
    )
    n = 0
    for name, (lo, hi) in fit.bounds.items():
        v = float(values.get(name, np.nan))
        if np.isfinite(v) and (v - lo < 1e-3 * (hi - lo) or hi - v < 1e-3 * (hi - lo)):
            n += 1
    return n
