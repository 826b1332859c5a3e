"""Residuals of a calibrated camera against the reference, and its re-fit after a change.

:func:`vehicle_residuals` localises camera tracks with a calibration (``localize_tracks``,
smoothed), matches them with the reference tracks (the sync's trajectory association,
``associate_trajectories``) and measures, row by row, the residual reference minus
camera along and across the camera's line of sight, each divided by the fit's own
predicted error of that row (``sigma_m`` / sqrt 2 per axis: the fit's ``uncertainty``
with the track's); per matched camera track the mean of each over its rows.

:func:`refit` re-synchronises a camera on the rows after a change. A knock turns the
camera (pan, tilt, roll) and a zoom changes its focal length; the pole (position,
height), the lens (distortion, principal point, aspect), the detector's box bias and
the clock do not change, and the old calibration knows them from much more data than
the few minutes after a change. So :func:`rotation_refit` keeps them and solves only
heading, pitch, roll and focal length (robust least squares on the matched box edges,
``fit_camera``, from the old calibration, with the contract's tolerances as weak
priors about it), re-associating once with the re-fitted camera. The new calibration's
predicted error is the old one's with the re-fitted parameters' own uncertainty added
in quadrature. Where that fit cannot describe the data (too few matched vehicles, or
residuals beyond ``good_robust_sigma``: more than a turn or a zoom changed) or the
road is tilted, :func:`full_refit` runs the whole ``sync_camera`` instead, started from
the old calibration with tight tolerances on the pole.
"""

from __future__ import annotations

import logging
import math
import tempfile
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from roadsync.geometry.camera import PinholeCamera
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import CameraEntry, InitialValues, ReferenceEntry, Site, Tolerance
from roadsync.sync.association import ReferenceTable, associate_trajectories
from roadsync.sync.config import SyncConfig
from roadsync.sync.lsq_fit import NAMES, FitSpace, LsqFit

__all__ = ["Residuals", "full_refit", "refit", "rotation_refit", "vehicle_residuals"]

log = logging.getLogger(__name__)

COMPONENTS = ("along", "across")


@dataclass(frozen=True)
class Residuals:
    """Per matched camera track (``vehicles``: track_id, t_start, t_end, t_mid, rows,
    distance_m, along, across, metres_rms) and per row (``rows``: timestamp, along,
    across, the normalised residuals, and the track's index in ``vehicles``)."""

    vehicles: pd.DataFrame
    rows: pd.DataFrame


def reference_local(camera: CalibratedCamera, ref: pd.DataFrame) -> pd.DataFrame:
    """Reference rows (lat/lon) in the camera's ENU frame."""
    plane = TangentPlane(camera.lat, camera.lon)
    lat, lon = ref["lat"].to_numpy(float), ref["lon"].to_numpy(float)
    en = np.asarray(plane.enu(lat, lon))[..., :2].reshape(-1, 2)
    return pd.DataFrame(
        {
            "timestamp": ref["timestamp"].to_numpy(float),
            "track_id": ref["track_id"].astype(str).to_numpy(),
            "east_m": en[:, 0],
            "north_m": en[:, 1],
        }
    )


def vehicle_residuals(
    camera: CalibratedCamera,
    cam_rows: pd.DataFrame,
    ref_rows: pd.DataFrame,
    cfg: SyncConfig | None = None,
    localized: pd.DataFrame | None = None,
) -> Residuals:
    """The residuals of ``cam_rows`` (camera tracks, camera clock) against ``ref_rows``
    (reference tracks, site clock) with ``camera``; ``localized``: the rows already
    localised (``localize_tracks`` of ``cam_rows``)."""
    cfg = cfg or SyncConfig()
    empty = Residuals(pd.DataFrame(), pd.DataFrame())
    if cam_rows.empty or ref_rows.empty:
        return empty
    if localized is None:
        from roadsync.localize.vehicles import localize_tracks

        localized = localize_tracks(camera, cam_rows.reset_index(drop=True))
    est = localized[np.isfinite(localized["east_m"].to_numpy(float))].reset_index(drop=True)
    est = est.assign(track_id=est["track_id"].astype(str))
    ref = reference_local(camera, ref_rows)
    assoc = associate_trajectories(
        est[["timestamp", "track_id", "east_m", "north_m"]],
        ref,
        gate_m=cfg.gate_m,
        range_scale_m=cfg.range_scale_m,
        max_range_scale=cfg.max_range_scale,
    )
    if not assoc.pairs:
        return empty
    est = est[est["track_id"].isin(list(assoc.pairs))].reset_index(drop=True)
    at = ReferenceTable(ref).at(
        est["track_id"].map(assoc.pairs).to_numpy(),
        est["timestamp"].to_numpy(float),
        columns=("east_m", "north_m"),
    )
    e, n = est["east_m"].to_numpy(float), est["north_m"].to_numpy(float)
    de, dn = at["east_m"].to_numpy() - e, at["north_m"].to_numpy() - n
    rng = np.hypot(e, n)
    ue, un = e / np.maximum(rng, 1e-6), n / np.maximum(rng, 1e-6)
    sigma = est["sigma_m"].to_numpy(float) / np.sqrt(2.0)
    ok = np.isfinite(de) & np.isfinite(sigma) & (sigma > 0)
    rows = pd.DataFrame(
        {
            "timestamp": est["timestamp"].to_numpy(float),
            "track_id": est["track_id"].to_numpy(),
            "along": (de * ue + dn * un) / sigma,
            "across": (de * un - dn * ue) / sigma,
            "metres": np.hypot(de, dn),
            "distance_m": rng,
        }
    )[ok]
    if rows.empty:
        return empty
    g = rows.groupby("track_id", sort=False)
    vehicles = pd.DataFrame(
        {
            "t_start": g["timestamp"].min(),
            "t_end": g["timestamp"].max(),
            "rows": g.size(),
            "distance_m": g["distance_m"].median(),
            "along": g["along"].mean(),
            "across": g["across"].mean(),
            "metres_rms": g["metres"].apply(lambda m: float(np.sqrt(np.mean(m**2)))),
        }
    ).reset_index()
    vehicles["t_mid"] = 0.5 * (vehicles["t_start"] + vehicles["t_end"])
    return Residuals(vehicles, rows.reset_index(drop=True))


def _entry(old: CalibratedCamera) -> CameraEntry:
    """The site entry of a re-fit: the old calibration as the installer's values."""
    return CameraEntry(
        id=old.id,
        lat=old.lat,
        lon=old.lon,
        width=old.width,
        height=old.height,
        tracks=f"{old.id}.csv",
        initial=InitialValues(
            height_m=old.height_m,
            pitch_deg=old.pitch_deg,
            roll_deg=old.roll_deg,
            focal_px=old.focal_px,
            heading_deg=old.heading_deg,
        ),
        # the pole does not move when its camera is knocked or zoomed
        tolerance=Tolerance(position_m=0.3, height_m=0.2),
    )


def full_refit(
    old: CalibratedCamera,
    cam_rows: pd.DataFrame,
    ref_rows: pd.DataFrame,
    cfg: SyncConfig | None = None,
) -> tuple[CalibratedCamera | None, dict[str, Any]]:
    """Re-synchronise ``old`` on ``cam_rows`` (camera clock) and ``ref_rows`` (site
    clock) with the whole ``sync_camera`` (every parameter re-estimated); the new
    calibration (None when the fit failed or is not ``ok``) and its fit."""
    from roadsync.sync.pipeline import sync_camera

    cfg = cfg or SyncConfig()
    entry = _entry(old)
    with tempfile.TemporaryDirectory(prefix="roadsync-refit-") as tmp:
        root = Path(tmp)
        cam = cam_rows.drop(columns=[c for c in ("row",) if c in cam_rows.columns])
        cam.to_csv(root / f"{old.id}.csv", index=False)
        ref_rows.drop(columns=[c for c in ("row",) if c in ref_rows.columns]).to_csv(
            root / "reference.csv", index=False
        )
        site = Site(
            name="refit",
            reference=[ReferenceEntry(id="reference", tracks="reference.csv")],
            cameras=[entry],
            root=root,
        )
        from roadsync.sync.pipeline import load_reference

        outcome = sync_camera(site, entry, load_reference(site), cfg)
    if outcome.camera is None or outcome.status == "failed":
        return None, outcome.fit
    if outcome.status != "ok":
        # it replaces a calibration that was good: one the data cannot vouch for is not
        # published (a camera knocked 30 deg: a fit 10.8 x its noise, its predicted error
        # 19 m at 60 m, was 'degraded' and went on localising 32 m off); the camera then
        # needs a new sync
        reasons = outcome.fit.get("reasons") or []
        reason = "re-fit not ok: " + ("; ".join(reasons) or str(outcome.status))
        return None, {**outcome.fit, "status": "failed", "reason": reason}
    return outcome.camera, outcome.fit


# what a knock or a zoom changes: the rotation and the focal length (solver names)
ROTATION_FREE = ("focal_px", "pitch_deg", "roll_deg", "heading_deg")
# the focal length is re-estimated when its change is beyond this many standard
# deviations (the re-fit's, vehicle-clustered: a vehicle's boxes count as one sample,
# and the old calibration's, in quadrature)
ZOOM_Z = 3.0
# an angle is re-estimated when its change is beyond this many standard deviations (of
# the re-fit and of the old calibration, see rotation_refit)
CHANGE_Z = 3.0
# the false-alarm probability of the test that the camera still moved: the covariance
# holds the kept parameters exact, so that the test is too sure; a drift of 0.5 deg in
# 120 s gives chi-square > 900
DRIFT_P = 1e-6


def refit(
    old: CalibratedCamera,
    cam_rows: pd.DataFrame,
    ref_rows: pd.DataFrame,
    cfg: SyncConfig | None = None,
    *,
    start: CalibratedCamera | None = None,
) -> tuple[CalibratedCamera | None, dict[str, Any]]:
    """Re-synchronise ``old`` on ``cam_rows`` (camera clock) and ``ref_rows`` (site
    clock): :func:`rotation_refit`, or :func:`full_refit` where that cannot describe the
    data (see the module's description), each from ``start`` (default ``old``); the new
    calibration (None when the fit failed, or the whole re-fit is not ``ok``) and its
    fit."""
    new, fit = rotation_refit(old, cam_rows, ref_rows, cfg, start=start)
    if new is not None:
        return new, fit
    log.info("camera %s: rotation re-fit not used (%s); full re-fit", old.id, fit.get("reason"))
    new, full = full_refit(start or old, cam_rows, ref_rows, cfg)
    return new, {**full, "rotation_refit": fit}


def _associated(
    cam: PinholeCamera,
    rows: pd.DataFrame,
    ref_local: pd.DataFrame,
    offset_s: float,
    bias: tuple[float, ...],
    cfg: SyncConfig,
) -> dict[str, str]:
    """Camera track -> reference track, from the footprints of ``rows`` with ``cam``."""
    from roadsync.sync.roadsync_method import camera_ground

    ground = camera_ground(cam, rows, offset_s, bias)
    ground = ground[np.isfinite(ground["east_m"].to_numpy(float))].reset_index(drop=True)
    if ground.empty:
        return {}
    assoc = associate_trajectories(
        ground,
        ref_local,
        gate_m=cfg.gate_m,
        min_common=max(2, round(cfg.first_stage_overlap_s / cfg.association_step_s)),
        origin_en=(cam.east_m, cam.north_m),
        range_scale_m=cfg.range_scale_m,
        max_range_scale=cfg.max_range_scale,
    )
    return dict(assoc.pairs)


def _rotation_space(cam: PinholeCamera, cfg: SyncConfig) -> FitSpace:
    """Heading, pitch, roll and focal length free (the contract's default tolerances as
    priors about the old values); everything else held at the old calibration's."""
    tol, b = Tolerance(), cfg.bounds
    inf = float("inf")
    nan = float("nan")
    free = tuple(n in ROTATION_FREE for n in NAMES)
    lower = [-inf] * len(NAMES)
    upper = [inf] * len(NAMES)
    mean = [nan] * len(NAMES)
    sd = [nan] * len(NAMES)
    limits = {
        "focal_px": (cam.focal_px / 1.5, cam.focal_px * 1.5),
        "pitch_deg": b.pitch_deg,
        "roll_deg": b.roll_deg,
        "heading_deg": (
            cam.heading_deg - b.heading_window_deg,
            cam.heading_deg + b.heading_window_deg,
        ),
    }
    prior_sd = {
        "focal_px": cam.focal_px * tol.vfov_pct / 100.0,
        "pitch_deg": tol.pitch_deg,
        "roll_deg": tol.roll_deg,
        "heading_deg": tol.heading_deg,
    }
    values = FitSpace.pack_all(cam, 0.0)
    for name in ROTATION_FREE:
        k = NAMES.index(name)
        lower[k], upper[k] = limits[name]
        mean[k], sd[k] = float(values[k]), prior_sd[name]
    return FitSpace(cam.width, cam.height, free, tuple(lower), tuple(upper), tuple(mean), tuple(sd))


def _with_added_error(old: dict[str, Any], fit: LsqFit) -> dict[str, Any]:
    """The old calibration's error table with the re-fitted parameters' own error (their
    covariance propagated to the ground) added in quadrature to its rows: what the old
    calibration did not know it still does not, and the new rotation adds its own."""
    from roadsync.sync.quality import DISTANCES_M, error_terms

    terms = error_terms(fit)
    ok = np.asarray(terms["ok"], bool)
    d = np.asarray(old.get("distance_m") or [], dtype=float)
    if not ok.any() or not len(d):
        return dict(old)
    add_rms = np.interp(d, DISTANCES_M[ok], terms["cal_rms"][ok])
    add_p90 = np.interp(d, DISTANCES_M[ok], terms["cal_p90"][ok])
    out = dict(old)
    for key, add in (("rms_m", add_rms), ("calibration_rms_m", add_rms), ("p90_m", add_p90)):
        if isinstance(old.get(key), list) and len(old[key]) == len(d):
            out[key] = np.hypot(np.asarray(old[key], dtype=float), add).tolist()
    out["refit_rms_m"] = add_rms.tolist()
    return out


def _clustered_covariance(fit: LsqFit, data: Any, space: FitSpace, cfg: SyncConfig) -> np.ndarray:
    """The fit's covariance with the boxes of one camera track counted as one sample
    (the sandwich A^-1 B A^-1, B summed over tracks): a vehicle's boxes share its size,
    its model and the reference's error on it, so that their residuals are correlated
    and the boxes' own covariance (``fit.covariance``) is several times too sure."""
    from roadsync.geometry.boxes import _boxes_and_jacobian
    from roadsync.sync.lsq_fit import EDGE_WEIGHTS

    cam, dt = fit.camera, fit.time_offset_s
    centre = data.centre_en - data.velocity_en * dt
    _, j = _boxes_and_jacobian(
        cam, centre, data.heading_deg, data.size_m, data.velocity_en, data.ground_z_m,
        fit.box_bias,
    )  # fmt: skip
    assert j is not None
    w = EDGE_WEIGHTS[None, :] / data.sigma_px[:, None]
    jac = np.nan_to_num(j[:, :, np.array(space.free)] * w[:, :, None])  # (n, 4, p)
    r = fit.residuals_px * w
    ok = data.edge_ok & np.isfinite(r)
    r = np.where(ok, r, 0.0) / cfg.robust_scale
    weight = np.where(ok, 1.0 / np.sqrt(1.0 + r * r), 0.0)  # soft-L1's IRLS weights
    prior = space.prior_jacobian(jac.shape[2])
    a = np.einsum("nek,ne,nel->kl", jac, weight, jac) + prior.T @ prior
    score = np.einsum("nek,ne->nk", jac, weight * r * cfg.robust_scale)  # per box
    per_track = pd.DataFrame(score).groupby(np.asarray(data.track)).sum().to_numpy()
    b = per_track.T @ per_track
    try:
        inv = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return np.asarray(fit.covariance)
    return _at_least(inv @ b @ inv, np.asarray(fit.covariance))  # never surer than it


def _at_least(cov: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """``cov`` scaled up where its variances are below ``floor``'s (correlations kept)."""
    sd, lo = np.sqrt(np.clip(np.diag(cov), 0, None)), np.sqrt(np.clip(np.diag(floor), 0, None))
    scale = np.where(sd > 0, np.maximum(lo / np.where(sd > 0, sd, 1.0), 1.0), 1.0)
    out = cov * np.outer(scale, scale)
    return np.where(np.isfinite(out), out, floor)


def _subset(data: Any, keep: np.ndarray) -> Any:
    """The boxes of ``data`` (a BoxData) where ``keep``."""
    arrays = {
        f.name: getattr(data, f.name)[keep]
        for f in fields(data)
        if isinstance(getattr(data, f.name), np.ndarray)
    }
    return replace(data, **arrays)


def _still_moving(
    fit: LsqFit, data: Any, space: FitSpace, cfg: SyncConfig, bias: tuple[float, ...]
) -> tuple[LsqFit, Any, dict[str, Any]]:
    """Whether the camera still moved while the re-fit's data were taken (a slow drift,
    or a change time estimated early): the free parameters solved on the last third of
    the data (in time) against those of all of it, a chi-square test at DRIFT_P with the
    last third's (vehicle-clustered) covariance (the difference's is smaller: the test
    errs towards "settled"). Where it moved, the last third's fit and data."""
    from roadsync.sync.lsq_fit import fit_camera
    from roadsync.sync.quality import matched_vehicles

    t = data.time_s
    if t is None or not len(t):
        return fit, data, {"tested": False}
    since = float(t.max() - (t.max() - t.min()) / 3.0)
    later = t >= since
    sub = _subset(data, later)
    pairs = {str(c): str(c) for c in np.unique(np.asarray(sub.track))}
    if matched_vehicles(sub, pairs, cfg) < cfg.min_ok_tracks:
        return fit, data, {"tested": False}
    tail = fit_camera(
        sub, fit.camera, fit.time_offset_s, space, loss=cfg.robust_loss,
        f_scale=cfg.robust_scale, max_nfev=50, start_bias=bias,
    )  # fmt: skip
    tail = replace(tail, covariance=_clustered_covariance(tail, sub, space, cfg))
    d = space.pack(tail.camera, 0.0, bias) - space.pack(fit.camera, 0.0, bias)
    heading = np.array(space.free_names) == "heading_deg"
    d = np.where(heading, (d + 180.0) % 360.0 - 180.0, d)
    try:
        chi2 = float(d @ np.linalg.solve(tail.covariance, d))
    except np.linalg.LinAlgError:
        return fit, data, {"tested": False}
    from scipy.stats import chi2 as chi2_dist

    limit = float(chi2_dist.ppf(1.0 - DRIFT_P, len(d)))
    info: dict[str, Any] = {
        "tested": True,
        "chi2": chi2,
        "threshold": limit,
        "moving": chi2 > limit,
        "later_from_s": since,  # site time: where the last third begins
    }
    info["later_minus_all"] = dict(zip(space.free_names, d.tolist(), strict=True))
    if chi2 > limit:
        return tail, sub, info
    return fit, data, info


def rotation_refit(
    old: CalibratedCamera,
    cam_rows: pd.DataFrame,
    ref_rows: pd.DataFrame,
    cfg: SyncConfig | None = None,
    *,
    start: CalibratedCamera | None = None,
) -> tuple[CalibratedCamera | None, dict[str, Any]]:
    """Re-fit only ``old``'s heading, pitch, roll and focal length on ``cam_rows``
    (camera clock) and ``ref_rows`` (site clock), the rest kept (see the module's
    description); ``start``: the camera the solve starts from (``old`` by default; the
    monitor's second re-fit starts from its first). What changed is tested against
    ``old``, and what did not is held at ``old``'s values; the status, the kept
    parameters' sigmas and the predicted error build on ``old``'s. The new calibration,
    or None with the fit's ``reason`` where it cannot describe the data."""
    from roadsync.localize import with_ideal_boxes, with_size_prior
    from roadsync.sync.lsq_fit import fit_camera
    from roadsync.sync.prepare import reference_local as reference_enu
    from roadsync.sync.quality import matched_vehicles, robust_px, robust_sigma
    from roadsync.sync.roadsync_method import _box_data, _outlier_tracks, _thin_to, objective
    from roadsync.sync.sampling import cap_standing_tracks, sample_in_time

    t_start = time.perf_counter()
    cfg = cfg or SyncConfig()
    start = start or old
    base = old.pinhole()  # what a change is measured against and a held value taken from
    first = start.pinhole()  # where the solve starts
    if base.tilted or first.tilted or old.model != "pinhole-ground-plane":
        return None, {"status": "failed", "reason": "a tilted road or another camera model"}
    if cam_rows.empty or ref_rows.empty:
        return None, {"status": "failed", "reason": "no data"}
    offset, bias = old.time_offset_s, old.box_bias
    ref = reference_enu(ref_rows, old.lat, old.lon, TangentPlane(old.lat, old.lon))
    ref = ref.assign(track_id=ref["track_id"].astype(str))
    rows = cam_rows.drop(columns=[c for c in ("row",) if c in cam_rows.columns])
    rows = with_ideal_boxes(
        base, with_size_prior(rows.assign(track_id=rows["track_id"].astype(str)))
    )
    t_ref = ref["timestamp"].to_numpy(float)
    lo, hi = float(t_ref.min()) + offset, float(t_ref.max()) + offset
    assoc_rows = cap_standing_tracks(
        sample_in_time(rows, cfg.association_step_s, t_min=lo, t_max=hi),
        cfg.association_max_per_track,
    )
    fit_rows = cap_standing_tracks(
        sample_in_time(rows, cfg.fit_step_s, t_min=lo, t_max=hi), cfg.fit_max_per_track
    )
    space = _rotation_space(base, cfg)
    table = ReferenceTable(ref)
    cam, fit, data, fit_data = first, None, None, None
    pairs: dict[str, str] = {}
    for _ in range(2):  # associate with the old camera, then with the re-fitted one
        pairs = _associated(cam, assoc_rows, ref, offset, bias, cfg) or pairs
        if not pairs:
            break
        for _ in range(2):  # once more without the matches the fitted camera contradicts
            sel = _thin_to(fit_rows[fit_rows["track_id"].isin(list(pairs))], cfg.fit_max_boxes)
            data = _box_data(sel, table, pairs, offset, cam, cfg)
            if len(data) < cfg.min_points:
                break
            fit = fit_camera(
                data, cam, offset, space, loss=cfg.robust_loss, f_scale=cfg.robust_scale,
                max_nfev=50, start_bias=bias,
            )  # fmt: skip
            fit_data = data  # the rows this fit was made on (``data`` may shrink below)
            bad = _outlier_tracks(fit, data, cfg)
            if not bad or len(bad) > 0.2 * len(pairs):
                break
            pairs = {c: r for c, r in pairs.items() if c not in bad}
        if fit is None:
            break
        cam = fit.camera
    if fit is None or fit_data is None:
        return None, {"status": "failed", "reason": "too few matched boxes"}
    data = fit_data  # a later pass with too few rows left the last fit and its rows
    # the focal length only where the data say it changed (a zoom): a focal length
    # re-estimated without need moves far positions most (an error of 0.05 % in it
    # moves a car at 200 m by ~0.4 m on a pole of 8 m). The yardstick is the re-fit's
    # own uncertainty and the old calibration's: the kept pole and lens are the old
    # fit's, solved jointly with its focal length, so that a re-fit with them held
    # differs from the old focal length by up to that one's error without any zoom
    # (measured: 0.07 % at 3 sd of the re-fit alone, 1.2x the localisation error)
    fit = replace(fit, covariance=_clustered_covariance(fit, data, space, cfg))
    k = fit.free_names.index("focal_px")
    sd_refit = float(np.sqrt(max(fit.covariance[k, k], 0.0)))
    raw_sigma = old.fit.get("sigma")
    old_sigma: dict[str, Any] = raw_sigma if isinstance(raw_sigma, dict) else {}
    sd_old = float(old_sigma.get("focal_px") or 0.0) * base.focal_px / old.focal_px
    sd_f = math.hypot(sd_refit, sd_old) if math.isfinite(sd_old) else sd_refit
    z = abs(fit.camera.focal_px - base.focal_px) / sd_f if sd_f > 0 else math.inf
    zoom = {"change_pct": 100.0 * (fit.camera.focal_px / base.focal_px - 1.0)}
    zoom.update(
        sd_pct=100.0 * sd_f / base.focal_px,
        sd_refit_pct=100.0 * sd_refit / base.focal_px,
        sd_old_pct=100.0 * sd_old / base.focal_px,
        z=z,
        threshold_z=ZOOM_Z,
    )
    # the angles, likewise, only where they changed: a knock seldom turns the camera
    # about all three axes alike, and an angle re-estimated without need costs most far
    # out (a pitch off by 0.0035 deg: 1.1x the localisation error at 200 m on a pole of
    # 9 m, measured). The yardstick is what a re-fit of an unchanged camera would find:
    # the re-fit's own sd and the old calibration's for that angle with the rest held,
    # taken as the re-fit's, scaled by the matched vehicles of each
    n_new, n_old = matched_vehicles(data, pairs, cfg), old.fit.get("matched_tracks")
    both = (
        math.sqrt(1.0 + n_new / n_old) if isinstance(n_old, int | float) and n_old > 0 else 2**0.5
    )
    angles: dict[str, dict[str, float]] = {}
    for name in ("heading_deg", "pitch_deg", "roll_deg"):
        i = fit.free_names.index(name)
        sd = float(np.sqrt(max(fit.covariance[i, i], 0.0))) * both
        d = getattr(fit.camera, name) - getattr(base, name)
        d = (d + 180.0) % 360.0 - 180.0 if name == "heading_deg" else d
        angles[name] = {"change_deg": d, "sd_deg": sd, "z": abs(d) / sd if sd > 0 else math.inf}
    moved = [n for n, a in angles.items() if a["z"] >= CHANGE_Z]
    if not moved and z < ZOOM_Z:  # an alarm was raised: the angle that moved most
        moved = [max(angles, key=lambda n: angles[n]["z"])]
    hold = [n for n in angles if n not in moved] + ([] if z >= ZOOM_Z else ["focal_px"])
    if hold:
        fixed = replace(
            space, free=tuple(f and n not in hold for f, n in zip(space.free, NAMES, strict=True))
        )
        start_cam = replace(fit.camera, **{n: getattr(base, n) for n in hold})
        fit = fit_camera(
            data, start_cam, offset, fixed, loss=cfg.robust_loss, f_scale=cfg.robust_scale,
            max_nfev=50, start_bias=bias,
        )  # fmt: skip
        space = fixed
        fit = replace(fit, covariance=_clustered_covariance(fit, data, space, cfg))
    fit, data, drift = _still_moving(fit, data, space, cfg, bias)
    vehicles = matched_vehicles(data, pairs, cfg)
    robust = robust_sigma(fit)
    summary: dict[str, Any] = {
        "method": "roadsync-refit",
        "free": list(fit.free_names),
        "kept": ["position", "height_m", "time_offset_s", "lens", "aspect", "cx", "cy", "box_bias"],
        "matched_tracks": vehicles,
        "points": len(data),
        "rms_px": fit.rms_px,
        "robust_sigma": robust,
        "nfev": fit.nfev,
        "still_moving": drift,
        "zoom_test": {**zoom, "focal": "re-estimated" if z >= ZOOM_Z else "kept"},
        "angle_tests": {**angles, "threshold_z": CHANGE_Z, "held": hold},
        "cost": {
            "start": objective(data, first, offset, space, cfg.robust_loss, cfg.robust_scale, bias),
            "fit": objective(
                data, fit.camera, offset, space, cfg.robust_loss, cfg.robust_scale, bias
            ),
        },
    }
    if vehicles < cfg.min_matched_tracks:
        return None, {**summary, "status": "failed", "reason": f"{vehicles} matched vehicles"}
    if not robust <= cfg.good_robust_sigma:
        reason = f"residuals {robust:.2f} x their expected noise: more than a turn or a zoom"
        return None, {**summary, "status": "failed", "reason": reason}
    sigma = np.sqrt(np.clip(np.diag(fit.covariance), 0, None))
    status, reasons = old.status, list(old.fit.get("reasons") or [])
    if vehicles < cfg.min_ok_tracks:
        status, reasons = "degraded", [*reasons, f"re-fit on {vehicles} matched vehicles"]
    unc = old.fit.get("uncertainty")
    fitd: dict[str, Any] = {
        **summary,
        "status": status,
        "reasons": reasons,
        # the kept parameters' uncertainty is the old calibration's
        "sigma": {**old_sigma, **{n: float(s) for n, s in zip(fit.free_names, sigma, strict=True)}},
        "data_share": fit.data_share,
        "time_offset_s": offset,
        "box_bias": list(bias),
        "position_offset_m": old.fit.get("position_offset_m"),
        "intrinsics": "kept",
        "refit_of": {"valid_from": old.valid_from, "matched_tracks": old.fit.get("matched_tracks")},
        "uncertainty": _with_added_error(unc, fit) if isinstance(unc, dict) else unc,
        "pixel_sigma_refit": robust_px(fit),
        "seconds": time.perf_counter() - t_start,
    }
    c = fit.camera
    new = replace(
        old,
        heading_deg=c.heading_deg % 360.0,
        pitch_deg=c.pitch_deg,
        roll_deg=c.roll_deg,
        focal_px=c.focal_px,
        fit=fitd,
        valid_from=None,
        valid_to=None,
    )
    return new, fitd
