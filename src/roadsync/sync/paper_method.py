"""The paper's method for one camera, step by step (``--method paper``).

Algorithm 1 (heading) -> time windows at vehicle start-ups -> Algorithm 2 (filtering) ->
first-frame Hungarian association -> Adam on {vfov, pitch, H, omega_h}, with association
repeated while the optimisation does not settle.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pandas as pd

from roadsync.errors import CameraFitError
from roadsync.geometry.geodesy import TangentPlane, wrap_deg
from roadsync.geometry.paper import PaperParams, paper_distance_bearing
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import CameraEntry
from roadsync.sync.association import associate_first_frame, reference_at
from roadsync.sync.common import (
    CameraOutcome,
    errors_summary,
    focal_for,
    frame_points,
    start_values,
)
from roadsync.sync.config import SyncConfig
from roadsync.sync.filtering import filter_camera_tracks, filter_lidar_tracks
from roadsync.sync.heading import HeadingEstimate, estimate_heading
from roadsync.sync.paper_fit import adam_fit, paper_loss
from roadsync.sync.prepare import reference_local

__all__ = ["heading_for", "startup_windows", "sync_camera_paper"]


def heading_for(
    entry: CameraEntry, ref_local: pd.DataFrame, cfg: SyncConfig
) -> tuple[float, str, HeadingEstimate]:
    """Algorithm 1, falling back to the site file's heading; raises when neither exists."""
    est = estimate_heading(ref_local, cfg)
    if est.heading_deg is not None:
        return est.heading_deg, "algorithm-1", est
    if entry.initial.heading_deg is not None:
        return entry.initial.heading_deg, "site", est
    raise CameraFitError(
        "no heading: no LiDAR vehicle qualifies for Algorithm 1 (straight, standing "
        f"> {cfg.static_min_s:g} s within {cfg.heading_max_dist_m:g} m of the camera) and "
        "the site file gives no initial heading_deg"
    )


def startup_windows(
    est: HeadingEstimate, heading_deg: float, cfg: SyncConfig, t_range: tuple[float, float]
) -> list[tuple[float, float]]:
    """Windows of ``window_s`` from each start-up of queued vehicles along the heading."""
    times = sorted(
        t
        for t, h in zip(est.startup_times, est.headings_deg, strict=True)
        if abs(float(wrap_deg(h - heading_deg))) <= cfg.lidar_max_angle_deg
    )
    if not times:
        return [t_range]
    windows: list[tuple[float, float]] = []
    for t in times:
        if windows and t - windows[-1][0] < cfg.startup_gap_s:
            continue
        windows.append((t, t + cfg.window_s))
    return windows


def _localise_paper(cam: pd.DataFrame, entry: CameraEntry, p: PaperParams) -> pd.DataFrame:
    u, v = frame_points(cam)
    d, a = paper_distance_bearing(u, v, entry.width, entry.height, p)
    out = cam[["timestamp", "track_id"]].copy()
    out["distance_m"] = d
    out["bearing_deg"] = np.asarray(a) % 360.0
    return out


def _collect(
    entry: CameraEntry,
    cam: pd.DataFrame,
    ref_local: pd.DataFrame,
    windows: list[tuple[float, float]],
    p: PaperParams,
    cfg: SyncConfig,
) -> tuple[pd.DataFrame, list[dict[str, Any]]]:
    """Filter and associate in every window; the matched camera rows with their LiDAR values."""
    rows, assocs = [], []
    for w, (t0, t1) in enumerate(windows):
        c = cam[(cam["timestamp"] >= t0) & (cam["timestamp"] <= t1)]
        r = ref_local[(ref_local["timestamp"] >= t0 - 1.0) & (ref_local["timestamp"] <= t1 + 1.0)]
        if c.empty or r.empty:
            continue
        cam_ids = filter_camera_tracks(c, entry.height, cfg)
        ref_ids = filter_lidar_tracks(r, p.heading_deg, cfg)
        loc = _localise_paper(c, entry, p)
        assoc = associate_first_frame(
            loc,
            r,
            cam_ids,
            ref_ids,
            k1=cfg.k1,
            k2=cfg.k2,
            gate=cfg.gate_cost,
            max_gap_s=cfg.max_time_gap_s,
        )
        assocs.append(
            {
                "window": [t0, t1],
                "camera_ids": assoc.camera_ids,
                "reference_ids": assoc.reference_ids,
                "matrix": assoc.matrix.tolist(),
                "pairs": assoc.pairs,
            }
        )
        sel = c[c["track_id"].isin(list(assoc.pairs))].copy()
        sel["ref_id"] = sel["track_id"].map(assoc.pairs)
        sel["window"] = w
        rows.append(sel)
    if not rows:
        return cam.iloc[0:0].assign(ref_id=[], window=[]), assocs
    pts = pd.concat(rows, ignore_index=True)
    vals = reference_at(
        ref_local,
        pts["ref_id"].to_numpy(),
        pts["timestamp"].to_numpy(),
        max_gap_s=0.5,
        columns=("east_m", "north_m", "distance_m", "bearing_deg"),
    )
    pts = pd.concat([pts.reset_index(drop=True), vals], axis=1)
    return pts[np.isfinite(pts["distance_m"])].reset_index(drop=True), assocs


def _trajectory_check(
    entry: CameraEntry,
    cam: pd.DataFrame,
    ref_local: pd.DataFrame,
    pts: pd.DataFrame,
    p: PaperParams,
    rmse_m: float,
    cfg: SyncConfig,
) -> dict[str, Any]:
    """Each matched pair over the whole time both tracks exist, not only the window's
    frames the fit saw: the median distance between the camera track localised with the
    fitted L_phi and its LiDAR track. A pair whose median is beyond max(2 gates, 3 x the
    fit's own RMSE) contradicts the fit (a wrong match, or a camera fitted to one)."""
    pairs = pts[["track_id", "ref_id"]].drop_duplicates("track_id")
    rows = cam[cam["track_id"].isin(pairs["track_id"])]
    ref_ids = rows["track_id"].map(dict(zip(pairs["track_id"], pairs["ref_id"], strict=True)))
    loc = _localise_paper(rows, entry, p)
    est = _ground_en(loc["distance_m"].to_numpy(), loc["bearing_deg"].to_numpy())
    ref = reference_at(
        ref_local, ref_ids.to_numpy(), rows["timestamp"].to_numpy(float), max_gap_s=0.5
    )
    d = np.hypot(est[:, 0] - ref["east_m"].to_numpy(), est[:, 1] - ref["north_m"].to_numpy())
    per_pair = pd.Series(d).groupby(rows["track_id"].to_numpy()).median().dropna()
    limit = max(2.0 * cfg.gate_m, 3.0 * (rmse_m if np.isfinite(rmse_m) else 0.0))
    bad = per_pair[per_pair > limit]
    return {
        "rmse_m": rmse_m,
        "pairs": len(per_pair),
        "contradicted": len(bad),
        "limit_m": limit,
        "median_m": float(per_pair.median()) if len(per_pair) else float("nan"),
    }


def _paper_status(
    fit: Any,
    p: PaperParams,
    lower: np.ndarray,
    upper: np.ndarray,
    n_tracks: int,
    n_points: int,
    check: dict[str, Any],
    cfg: SyncConfig,
) -> tuple[str, list[str]]:
    """The same rules as roadsync's fits (``quality.assess``) where the paper's model has
    the figures: too few vehicles, parameters at their bounds, a fit that made its own
    loss worse, matched trajectories the fit contradicts."""
    failed: list[str] = []
    reasons: list[str] = []
    if n_tracks < cfg.min_matched_tracks:
        failed.append(
            f"only {n_tracks} matched vehicles (< {cfg.min_matched_tracks}): too few to "
            "vouch for a calibration"
        )
    elif n_tracks < cfg.min_ok_tracks:
        reasons.append(
            f"only {n_tracks} matched vehicles (< {cfg.min_ok_tracks}): one wrong match "
            "would go unnoticed"
        )
    if n_points < cfg.min_points:
        reasons.append(f"only {n_points} matched points (< {cfg.min_points})")
    if not fit.converged:
        reasons.append(f"Adam did not settle in {fit.iterations} iterations")
    values = np.array([p.vfov_deg, p.pitch_deg, p.height_m, p.heading_deg])
    names = ("vfov_deg", "pitch_deg", "height_m", "heading_deg")
    span = upper - lower
    at = [
        f"{n} at its bound ({v:.3g} in [{lo:.3g}, {hi:.3g}])"
        for n, v, lo, hi, w in zip(names, values, lower, upper, span, strict=True)
        if v - lo < 1e-3 * w or hi - v < 1e-3 * w
    ]
    (failed if len(at) >= 2 else reasons).extend(
        [f"{len(at)} parameters at their bounds: " + "; ".join(at)] if len(at) >= 2 else at
    )
    start_loss, fit_loss = check.get("loss_start", np.nan), check.get("loss_fit", np.nan)
    if np.isfinite(start_loss) and np.isfinite(fit_loss) and fit_loss > start_loss * (1 + 1e-6):
        failed.append(
            f"the fit is worse than its start on its own matched data (loss "
            f"{fit_loss:.4g} > {start_loss:.4g})"
        )
    rmse = check.get("rmse_m", float("nan"))
    if not np.isfinite(rmse) or rmse > 3.0:
        reasons.append(
            f"matched positions are {rmse:.1f} m RMS from the LiDAR under the fitted camera (> 3 m)"
        )
    share = check["contradicted"] / max(check["pairs"], 1)
    text = (
        f"{check['contradicted']} of {check['pairs']} matched trajectories are more than "
        f"{check['limit_m']:.1f} m from their LiDAR track under the fitted camera"
    )
    if share > 0.5:
        failed.append(text + ": the fit does not describe its data")
    elif share > 0.2:
        reasons.append(text)
    if cfg.reference_common_sigma_m > 0:  # as the roadsync method (quality.assess)
        reasons.append(
            f"the reference's error common to all its vehicles ({cfg.reference_kind}) is "
            "not measured: the data cannot vouch for the calibration below it"
        )
    status = "failed" if failed else ("degraded" if reasons else "ok")
    return status, failed + reasons


def _ground_en(d: np.ndarray, a_deg: np.ndarray) -> np.ndarray:
    a = np.radians(a_deg)
    return np.stack([d * np.sin(a), d * np.cos(a)], axis=-1)


def sync_camera_paper(
    entry: CameraEntry,
    cam: pd.DataFrame,
    ref: pd.DataFrame,
    cfg: SyncConfig,
    network: dict[str, float] | None = None,
) -> CameraOutcome:
    """Synchronise one camera with the paper's method."""
    t_start = time.perf_counter()
    plane = TangentPlane(entry.lat, entry.lon)
    ref_local = reference_local(ref, entry.lat, entry.lon, plane)
    heading, heading_src, est = heading_for(entry, ref_local, cfg)
    sv = start_values(entry, cfg, network)
    p0 = PaperParams(sv.vfov_deg, sv.pitch_deg, sv.height_m, heading)
    b = cfg.bounds
    lower = np.array([b.vfov_deg[0], b.pitch_deg[0], b.height_m[0], heading - b.heading_window_deg])
    upper = np.array([b.vfov_deg[1], b.pitch_deg[1], b.height_m[1], heading + b.heading_window_deg])
    t_range = (float(cam["timestamp"].min()), float(cam["timestamp"].max()))
    windows = startup_windows(est, heading, cfg, t_range)
    p, fit, pairs_prev, rounds = p0, None, None, 0
    pts, assocs = _collect(entry, cam, ref_local, windows, p, cfg)
    for rounds in range(1, cfg.reassociate_rounds + 1):  # noqa: B007 (reported after)
        if len(pts) == 0:
            raise CameraFitError(
                "no camera track could be associated with a LiDAR track "
                f"in {len(windows)} time window(s)"
            )
        pairs = set(
            map(
                tuple,
                pts[["window", "track_id", "ref_id"]]
                .drop_duplicates()
                .astype(str)
                .to_numpy()
                .tolist(),
            )
        )
        if pairs == pairs_prev:
            break
        u, v = frame_points(pts)
        fit = adam_fit(
            u,
            v,
            pts["distance_m"].to_numpy(),
            pts["bearing_deg"].to_numpy(),
            entry.width,
            entry.height,
            p,
            lower,
            upper,
            lr=cfg.adam_lr,
            max_iter=cfg.adam_max_iter,
            tol=cfg.adam_tol,
            window=cfg.adam_window,
        )
        pairs_prev, p = pairs, fit.params
        # the association is repeated with the refined camera until it no longer changes
        pts_new, assocs_new = _collect(entry, cam, ref_local, windows, p, cfg)
        if len(pts_new) == 0:
            break
        pts, assocs = pts_new, assocs_new
    if fit is None:
        raise CameraFitError("the optimisation did not run")
    u, v = frame_points(pts)
    ref_en = pts[["east_m", "north_m"]].to_numpy()
    before = errors_summary(
        _ground_en(*paper_distance_bearing(u, v, entry.width, entry.height, p0)), ref_en
    )
    after = errors_summary(
        _ground_en(*paper_distance_bearing(u, v, entry.width, entry.height, p)), ref_en
    )
    n_tracks = int(pts["track_id"].nunique())
    check = _trajectory_check(entry, cam, ref_local, pts, p, after["rmse_l_m"], cfg)
    # the start and the result on the same final matched points (Adam's own record
    # starts at its start and can only fall)
    d_ref, a_ref = pts["distance_m"].to_numpy(), pts["bearing_deg"].to_numpy()
    check["loss_start"] = paper_loss(u, v, d_ref, a_ref, entry.width, entry.height, p0)[0]
    check["loss_fit"] = paper_loss(u, v, d_ref, a_ref, entry.width, entry.height, p)[0]
    status, reasons = _paper_status(fit, p, lower, upper, n_tracks, len(pts), check, cfg)
    camera = CalibratedCamera(
        id=entry.id,
        lat=entry.lat,
        lon=entry.lon,
        width=entry.width,
        height=entry.height,
        height_m=p.height_m,
        heading_deg=p.heading_deg % 360.0,
        pitch_deg=p.pitch_deg,
        roll_deg=0.0,
        focal_px=focal_for(p.vfov_deg, entry.height),
        cx=entry.width / 2.0,
        cy=entry.height / 2.0,
        time_offset_s=0.0,
        model="paper-lphi",
        fit={},
    )
    fitd: dict[str, Any] = {
        "status": status,
        "reasons": reasons,
        "method": "paper",
        "matched_tracks": n_tracks,
        "points": len(pts),
        "rmse_m": after["rmse_l_m"],
        "iterations": fit.iterations,
        "converged": fit.converged,
        "association_rounds": rounds,
        "loss_initial": fit.loss_initial,
        "loss_final": fit.loss_final,
        "trajectory_check": check,
        "heading_source": heading_src,
        "heading_algorithm1_deg": est.heading_deg,
        "start": {**p0.__dict__, "source": sv.source},
        "before": before,
        "after": after,
        "seconds": time.perf_counter() - t_start,
    }
    camera = CalibratedCamera(**{**camera.__dict__, "fit": fitd})
    diag = {
        "heading": {
            "kept": est.track_ids,
            "headings_deg": est.headings_deg,
            "mode_deg": est.heading_deg,
        },
        "windows": windows,
        "associations": assocs,
        "pairs": pts[["timestamp", "track_id", "ref_id"]].to_dict(orient="list"),
    }
    return CameraOutcome(entry.id, camera, fitd, diag)
