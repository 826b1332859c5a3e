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

import time
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.errors import CameraFitError
from roadsync.geometry.camera import PinholeCamera, focal_from_vfov
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import CameraEntry
from roadsync.sync.association import _bucket_grid, associate_trajectories, reference_at
from roadsync.sync.common import CameraOutcome, errors_summary, start_values
from roadsync.sync.config import SyncConfig
from roadsync.sync.heading import estimate_heading
from roadsync.sync.localize import (
    BORDER_MARGIN_PX,
    PRIOR_COLUMNS,
    track_footprints,
    with_size_prior,
)
from roadsync.sync.lsq_fit import BoxData, FitSpace, LsqFit, fit_camera
from roadsync.sync.prepare import reference_local, segments
from roadsync.sync.quality import assess, position_error_model, robust_sigma
from roadsync.sync.search import coarse_search

__all__ = ["camera_ground", "sync_camera_roadsync"]

FloatArray = NDArray[np.float64]


def camera_ground(cam: PinholeCamera, tracks: pd.DataFrame, time_offset_s: float) -> pd.DataFrame:
    """Footprint centres of camera boxes (class size priors, heading from the track)."""
    en = track_footprints(cam, tracks)
    return pd.DataFrame(
        {
            "timestamp": tracks["timestamp"].to_numpy(float) - time_offset_s,
            "track_id": tracks["track_id"].to_numpy(),
            "east_m": en[:, 0],
            "north_m": en[:, 1],
        }
    )


def _subsample(tracks: pd.DataFrame, per_track: int) -> pd.DataFrame:
    """At most ``per_track`` evenly spread rows of every track (tracks are id-sorted)."""
    starts, stops = segments(tracks["track_id"].to_numpy())
    length = stops - starts
    m = np.minimum(per_track, length)
    first = np.repeat(starts, m)
    j = np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)  # rank within the track
    step = np.repeat((length - 1) / np.maximum(m - 1, 1), m)
    keep = np.zeros(len(tracks), bool)
    keep[first + np.round(j * step).astype(np.int64)] = True
    return tracks[keep]


def _box_data(
    cam_rows: pd.DataFrame,
    ref_local: pd.DataFrame,
    pairs: dict[str, str],
    offset_s: float,
    camera: PinholeCamera,
    cfg: SyncConfig,
) -> BoxData:
    # plain arrays: masking a frame with string columns costs more than the fit
    ids = cam_rows["track_id"].to_numpy()
    sel = np.flatnonzero(pd.Index(list(pairs)).get_indexer(ids) >= 0)
    ids = ids[sel]
    t_site = cam_rows["timestamp"].to_numpy(float)[sel] - offset_s
    vals = reference_at(ref_local, pd.Series(ids).map(pairs).to_numpy(), t_site)
    ref = {c: vals[c].to_numpy(float) for c in vals.columns}
    ok = np.isfinite(ref["east_m"])
    sel, ids = sel[ok], ids[ok]
    ref = {c: v[ok] for c, v in ref.items()}
    psi = np.radians(ref["heading_deg"])
    speed = ref["speed_mps"]
    # the velocity is used relative to offset_s: centre(dt) = centre - v (dt - offset)
    vel = np.stack([speed * np.sin(psi), speed * np.cos(psi)], axis=1)
    centre = np.stack([ref["east_m"], ref["north_m"]], axis=1) + vel * offset_s
    prior = with_size_prior(cam_rows)[list(PRIOR_COLUMNS)].to_numpy(float)[sel]
    nan = np.full(len(sel), np.nan)
    size = np.stack([ref.get(c, nan) for c in ("length_m", "width_m", "height_m")], axis=1)
    size = np.where(np.isfinite(size) & (size > 0), size, prior)
    boxes = cam_rows[["x1", "y1", "x2", "y2"]].to_numpy(float)[sel]
    m = BORDER_MARGIN_PX
    edge_ok = np.stack(
        [
            boxes[:, 0] > m,
            boxes[:, 1] > m,
            boxes[:, 2] < camera.width - m,
            boxes[:, 3] < camera.height - m,
        ],
        axis=1,
    )
    dist = np.hypot(centre[:, 0] - camera.east_m, centre[:, 1] - camera.north_m)
    # expected pixel noise: the detector's, and the reference position noise seen at range
    sigma = np.hypot(
        cfg.detector_sigma_px, camera.focal_px * cfg.reference_sigma_m / np.maximum(dist, 1.0)
    )
    return BoxData(
        boxes,
        centre,
        vel,
        ref["heading_deg"],
        size,
        edge_ok,
        ids,
        sigma,
    )


def _space(entry: CameraEntry, cfg: SyncConfig, heading_deg: float) -> FitSpace:
    b = cfg.bounds
    f_lo = float(focal_from_vfov(b.vfov_deg[1], entry.height))
    f_hi = float(focal_from_vfov(b.vfov_deg[0], entry.height))
    r = b.position_radius_m
    free = (
        True,
        True,
        cfg.estimate_roll,
        True,
        True,
        cfg.estimate_position,
        cfg.estimate_position,
        cfg.estimate_time_offset,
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
    )
    return FitSpace(entry.width, entry.height, free, lower, upper)


def _initial_heading(
    entry: CameraEntry, ref_local: pd.DataFrame, cfg: SyncConfig
) -> tuple[float | None, str, Any]:
    est = estimate_heading(ref_local, cfg)
    if entry.initial.heading_deg is not None:
        return entry.initial.heading_deg, "site", est
    if est.heading_deg is not None:
        return est.heading_deg, "algorithm-1", est
    return None, "search", est


def _associate(
    camera: PinholeCamera,
    rows: pd.DataFrame,
    offset: float,
    ref_local: pd.DataFrame,
    grid: tuple,
    gate: float,
    cfg: SyncConfig,
) -> dict[str, str]:
    return associate_trajectories(
        camera_ground(camera, rows, offset),
        ref_local,
        gate_m=gate,
        grid=grid,
        origin_en=(camera.east_m, camera.north_m),
        range_scale_m=cfg.range_scale_m,
    ).pairs


def _solve(
    entry: CameraEntry,
    cam: pd.DataFrame,
    ref_local: pd.DataFrame,
    start: PinholeCamera,
    cfg: SyncConfig,
) -> tuple[LsqFit, dict[str, str], BoxData, int, list[float], int]:
    """Associate -> fit -> re-associate until the matching is stable, then free the
    clock offset and the pole position (which trade off against range while the camera
    is still rough), re-associate once more and fit on more boxes per track."""
    rows = _subsample(cam, cfg.association_boxes_per_track)
    full = _space(entry, cfg, start.heading_deg)
    early = replace(full, free=(*full.free[:5], False, False, False))
    grid = _bucket_grid(ref_local)
    camera, offset, fit = start, 0.0, None
    pairs: dict[str, str] = {}
    gates: list[float] = []
    rounds = first_pairs = 0
    for rounds in range(1, cfg.max_rounds + 1):  # noqa: B007 (reported after)
        # a wide gate from the coarse start, the working gate once the camera is fitted
        gate = cfg.gate_m * (2.0 if fit is None else 1.0)
        gates.append(gate)
        new = _associate(camera, rows, offset, ref_local, grid, gate, cfg)
        if not new:
            break
        first_pairs = first_pairs or len(new)
        changed = len(set(new.items()) ^ set(pairs.items()))
        stable = changed <= cfg.stable_fraction * max(len(pairs), 1)
        pairs = new
        if stable and fit is not None:
            break
        data = _box_data(rows, ref_local, pairs, offset, camera, cfg)
        if len(data) < 4:
            break
        fit = fit_camera(
            data, camera, offset, early, loss=cfg.early_loss, f_scale=cfg.robust_scale, max_nfev=30
        )
        camera, offset = fit.camera, fit.time_offset_s
    if fit is None:
        raise CameraFitError(
            "no camera track could be associated with a reference track "
            f"(gate {gates[0] if gates else cfg.gate_m:g} m after the coarse "
            "search): does the camera see the reference sensor's area?"
        )
    if full.free != early.free:
        data = _box_data(rows, ref_local, pairs, offset, camera, cfg)
        fit = fit_camera(
            data, camera, offset, full, loss=cfg.robust_loss, f_scale=cfg.robust_scale, max_nfev=30
        )
        camera, offset = fit.camera, fit.time_offset_s
        pairs = _associate(camera, rows, offset, ref_local, grid, cfg.gate_m, cfg) or pairs
        gates.append(cfg.gate_m)
    final_rows = _subsample(cam, cfg.max_boxes_per_track)
    data = _box_data(final_rows, ref_local, pairs, offset, camera, cfg)
    fit = fit_camera(
        data, camera, offset, full, loss=cfg.robust_loss, f_scale=cfg.robust_scale, max_nfev=50
    )
    bad = _outlier_tracks(fit, data, cfg)
    if bad and len(bad) <= 0.2 * len(
        pairs
    ):  # matches that the fitted camera contradicts: drop them and solve once more
        pairs = {c: r for c, r in pairs.items() if c not in bad}
        data = _box_data(final_rows, ref_local, pairs, fit.time_offset_s, fit.camera, cfg)
        fit = fit_camera(
            data,
            fit.camera,
            fit.time_offset_s,
            full,
            loss=cfg.robust_loss,
            f_scale=cfg.robust_scale,
            max_nfev=50,
        )
    return fit, pairs, data, rounds, gates, first_pairs


def _outlier_tracks(fit: LsqFit, data: BoxData, cfg: SyncConfig) -> set[str]:
    """Camera tracks whose median residual is far beyond the others' (wrong matches)."""
    r = np.abs(fit.residuals_sigma)
    r = np.where(np.isfinite(r), r, np.where(data.edge_ok, 1e3, np.nan))
    per_box = np.nanmedian(r, axis=1)
    per_track = pd.Series(per_box).groupby(data.track).median()
    limit = max(cfg.outlier_track_sigma, 3.0 * float(per_track.median()))
    return {str(t) for t in per_track.index[per_track.to_numpy() > limit]}


def _solve_from(
    entry: CameraEntry,
    cam: pd.DataFrame,
    ref_local: pd.DataFrame,
    starts: list[PinholeCamera],
    cfg: SyncConfig,
) -> tuple[LsqFit, dict[str, str], BoxData, int, list[float], int]:
    """Solve from the first start; move on to the next while the fit is clearly bad
    (few matched vehicles or large robust residuals), keep the best."""
    best: tuple[float, Any] | None = None
    errors: list[str] = []
    tried = 0
    for start in starts:
        tried += 1
        try:
            out = _solve(entry, cam, ref_local, start, cfg)
        except CameraFitError as exc:
            errors.append(str(exc))
            continue
        fit, data, first_pairs = out[0], out[2], out[5]
        robust = robust_sigma(fit)
        n_tracks = len(set(data.track))
        # a fit that kept only a small share of the vehicles first matched has most
        # likely locked onto a few of them with a wrong camera
        enough = n_tracks >= max(cfg.min_matched_tracks, cfg.min_kept_fraction * first_pairs)
        badness = robust if enough else robust + 1e3
        if best is None or badness < best[0]:
            best = (badness, out[:5])
        if robust <= cfg.good_robust_sigma and enough:
            break
    if best is None:
        raise CameraFitError(errors[0] if errors else "no start value to solve from")
    return (*best[1], tried)


def _fit_summary(fit: LsqFit) -> dict[str, Any]:
    sigma = np.sqrt(np.clip(np.diag(fit.covariance), 0, None))
    return {name: float(s) for name, s in zip(fit.free_names, sigma, strict=True)}


def sync_camera_roadsync(
    entry: CameraEntry,
    cam: pd.DataFrame,
    ref: pd.DataFrame,
    cfg: SyncConfig,
    network: dict[str, float] | None = None,
) -> CameraOutcome:
    """Synchronise one camera with roadsync's method."""
    t_start = time.perf_counter()
    plane = TangentPlane(entry.lat, entry.lon)
    ref_local = reference_local(ref, entry.lat, entry.lon, plane)
    cam = with_size_prior(cam)
    heading, heading_src, est = _initial_heading(entry, ref_local, cfg)
    sv = start_values(entry, cfg, network)
    search_rows = _subsample(cam, cfg.search_boxes_per_track)
    starts, search = coarse_search(entry, search_rows, ref_local, sv, heading, cfg)
    fit, pairs, data, rounds, gates, tried = _solve_from(entry, cam, ref_local, starts, cfg)
    search["starts_tried"] = tried
    start = starts[0]
    # before/after against the matched reference positions (footprint centres)
    rows = cam[cam["track_id"].isin(list(pairs))]
    t_after = rows["timestamp"].to_numpy(float) - fit.time_offset_s
    ref_after = reference_at(ref_local, rows["track_id"].map(pairs).to_numpy(), t_after)
    ref_before = reference_at(
        ref_local, rows["track_id"].map(pairs).to_numpy(), rows["timestamp"].to_numpy(float)
    )
    start_cam = PinholeCamera(
        entry.width,
        entry.height,
        float(focal_from_vfov(sv.vfov_deg, entry.height)),
        heading if heading is not None else start.heading_deg,
        sv.pitch_deg,
        sv.roll_deg,
        sv.height_m,
    )
    before = errors_summary(
        camera_ground(start_cam, rows, 0.0)[["east_m", "north_m"]].to_numpy(),
        ref_before[["east_m", "north_m"]].to_numpy(),
    )
    pred_after = camera_ground(fit.camera, rows, fit.time_offset_s)[
        ["east_m", "north_m"]
    ].to_numpy()
    ref_en = ref_after[["east_m", "north_m"]].to_numpy()
    after = errors_summary(pred_after, ref_en)
    residual_m = np.hypot(*(pred_after - ref_en).T)
    ref_dist_m = np.hypot(ref_en[:, 0] - fit.camera.east_m, ref_en[:, 1] - fit.camera.north_m)
    model = position_error_model(fit, data, ref_dist_m, residual_m)
    quality = assess(fit, data, pairs, cfg, model, ref_dist_m, residual_m)
    c = fit.camera
    lat, lon = plane.geodetic(c.east_m, c.north_m)
    fitd: dict[str, Any] = {
        "status": quality["status"],
        "reasons": quality["reasons"],
        "method": "roadsync",
        "matched_tracks": len(set(data.track)),
        "points": len(data),
        "rmse_m": after["rmse_l_m"],
        "rms_px": fit.rms_px,
        "nfev": fit.nfev,
        "association_rounds": rounds,
        "gates_m": gates,
        "heading_source": heading_src,
        "heading_algorithm1_deg": est.heading_deg,
        "search": search,
        "start": {
            "vfov_deg": sv.vfov_deg,
            "pitch_deg": sv.pitch_deg,
            "height_m": sv.height_m,
            "roll_deg": sv.roll_deg,
            "heading_deg": heading,
            "source": sv.source,
        },
        "position_offset_m": [c.east_m, c.north_m],
        "time_offset_s": fit.time_offset_s,
        "sigma": _fit_summary(fit),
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
        cx=float(c.cx or entry.width / 2),
        cy=float(c.cy or entry.height / 2),
        time_offset_s=fit.time_offset_s,
        model="pinhole-ground-plane",
        fit=fitd,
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
