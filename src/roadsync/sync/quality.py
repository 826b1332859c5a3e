"""Quality of one camera's fit: predicted position error and the status.

The predicted error of a localised footprint centre combines (1) the calibration's
uncertainty (parameter covariance from the Jacobian, propagated to the ground) with
(2) the error of localising one box given the camera: measured where the fit has matched
reference positions (the errors of the calibrated camera's footprint centres against
them, binned by distance), and modelled elsewhere from the detector's pixel noise (the
fit's robust residual scale against a LiDAR, the configured noise against a noisy
reference: :func:`detector_px`; propagated through the box edges) and the spread of vehicle
sizes around the class prior. It is tabulated against the ground distance from the
camera, RMS and a 90 % bound.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from roadsync.geometry.boxes import BIAS_NAMES, LENS_NAMES, project_boxes
from roadsync.geometry.camera import PinholeCamera, ideal_boxes
from roadsync.localize import SIZE_PRIORS, footprint_centres
from roadsync.localize.footprint import footprint_centres_cameras
from roadsync.sync.config import SyncConfig
from roadsync.sync.lsq_fit import NAMES, BoxData, FitSpace, LsqFit

__all__ = [
    "assess",
    "detector_px",
    "error_terms",
    "matched_vehicles",
    "position_error_model",
    "residual_coverage",
    "robust_px",
    "robust_sigma",
]

SIZE_SIGMA_M = np.array([0.45, 0.12, 0.12])  # spread of car length, width, height
DISTANCES_M = np.array([10.0, 20.0, 30.0, 45.0, 60.0, 80.0, 100.0, 130.0, 160.0, 200.0])


def _centre(
    cam: PinholeCamera,
    boxes: NDArray,
    psi: NDArray,
    size: NDArray,
    ideal_px: NDArray | None = None,
) -> NDArray:
    return footprint_centres(cam, boxes, psi, size[:, 0], size[:, 1], size[:, 2], ideal_px=ideal_px)


def _same_lens(a: PinholeCamera, b: PinholeCamera) -> bool:
    """Whether two cameras take the lens out of pixels alike (``ideal_boxes``: the same
    focal lengths, principal point and distortion)."""
    return (
        a.fx == b.fx
        and a.fy == b.fy
        and a.principal_point == b.principal_point
        and tuple(a.dist) == tuple(b.dist)
    )


def _empirical(dist_m: NDArray, err_m: NDArray, min_rows: int = 30) -> tuple[NDArray, NDArray]:
    """RMS and 90 % quantile of measured errors in bins around DISTANCES_M (NaN if few)."""
    edges = np.concatenate([[0.0], 0.5 * (DISTANCES_M[1:] + DISTANCES_M[:-1]), [np.inf]])
    rms = np.full(len(DISTANCES_M), np.nan)
    p90 = np.full(len(DISTANCES_M), np.nan)
    ok = np.isfinite(dist_m) & np.isfinite(err_m)
    for k in range(len(DISTANCES_M)):
        e = err_m[ok & (dist_m >= edges[k]) & (dist_m < edges[k + 1])]
        if len(e) >= min_rows:
            rms[k] = float(np.sqrt(np.mean(e * e)))
            p90[k] = float(np.quantile(e, 0.9))
    return rms, p90


def _p90_of(cov: NDArray) -> NDArray:
    """90 % radius of 2D Gaussians with covariances (d, 2, 2)."""
    z = _P90_SAMPLES
    if len(cov) == 0:
        return np.zeros(0)
    finite = np.isfinite(cov).all(axis=(1, 2))
    w = np.linalg.eigh(np.where(finite[:, None, None], cov, np.eye(2) * 1e6))[0]
    sd = np.sqrt(np.clip(w, 0, None))  # (d, 2)
    # every distance's samples in one call (the same quantile of the same numbers)
    return np.quantile(np.hypot(z[None, :, 0] * sd[:, :1], z[None, :, 1] * sd[:, 1:]), 0.9, axis=1)


_P90_SAMPLES = np.random.default_rng(0).standard_normal((4000, 2))
_P90_SAMPLES.flags.writeable = False


def position_error_model(
    fit: LsqFit,
    data: BoxData,
    ref_dist_m: NDArray | None = None,
    residual_m: NDArray | None = None,
    terms: dict[str, Any] | None = None,
    smoothed_residual_m: NDArray | None = None,
    reference_sigma_m: float = 0.0,
    common_sigma_m: float = 0.0,
) -> dict[str, list[Any]]:
    """Predicted RMS and 90 % error (m) of footprint centres at DISTANCES_M. ``terms``:
    ``error_terms(fit)``, when the caller builds several models of one fit.
    ``smoothed_residual_m``: the matched rows' errors when their tracks are smoothed (the
    localiser's default), whose RMS per distance is recorded as ``smoothed_rms_m``
    (null where fewer than 30 rows measure it): the part of the error that smoothing
    does not remove (the calibration's, a vehicle's size and model), which the
    localiser's ``sigma_m`` does not go below. ``reference_sigma_m``: the reference's own
    position noise per axis (a probe's GNSS), taken out of the measured errors (in
    quadrature, down to the modelled box error at most), which measure it too.
    ``common_sigma_m``: the reference's error common to all the vehicles it reports, per
    axis (SyncConfig.reference_common_sigma_m): the camera fitted to them inherits it,
    and no residual shows it, so it is added to the calibration's part."""
    t = error_terms(fit) if terms is None else terms
    emp_rms, emp_p90 = (np.full(len(DISTANCES_M), np.nan),) * 2
    if ref_dist_m is not None and residual_m is not None:
        emp_rms, emp_p90 = _empirical(np.asarray(ref_dist_m), np.asarray(residual_m))
    if reference_sigma_m > 0:
        emp_rms, emp_p90 = _without_reference(emp_rms, emp_p90, t, reference_sigma_m)
    box_rms = np.where(np.isfinite(emp_rms), emp_rms, t["model_rms"])
    box_p90 = np.where(np.isfinite(emp_p90), emp_p90, t["model_p90"])
    cal_rms = np.sqrt(t["cal_rms"] ** 2 + 2.0 * common_sigma_m**2)
    cal_p90 = np.sqrt(t["cal_p90"] ** 2 + (P90_PER_SIGMA * common_sigma_m) ** 2)
    rms = np.sqrt(box_rms**2 + cal_rms**2)
    p90 = np.sqrt(box_p90**2 + cal_p90**2)
    ok = t["ok"]
    out: dict[str, list[Any]] = {
        "distance_m": DISTANCES_M[ok].tolist(),
        "rms_m": rms[ok].tolist(),
        "p90_m": p90[ok].tolist(),
        "calibration_rms_m": cal_rms[ok].tolist(),
        "measured": np.isfinite(emp_rms)[ok].tolist(),
        "pixel_sigma": t["pixel_sigma"],
    }
    if ref_dist_m is not None and smoothed_residual_m is not None:
        smooth_rms, _ = _empirical(np.asarray(ref_dist_m), np.asarray(smoothed_residual_m))
        out["smoothed_rms_m"] = [float(x) if np.isfinite(x) else None for x in smooth_rms[ok]]
    return out


P90_PER_SIGMA = float(np.sqrt(2.0 * np.log(10.0)))  # 90 % radius of a 2D N(0, I)


def _without_reference(
    emp_rms: NDArray, emp_p90: NDArray, terms: dict[str, Any], sigma_m: float
) -> tuple[NDArray, NDArray]:
    """Measured box errors with a reference noise of ``sigma_m`` per axis taken out in
    quadrature, not below the modelled box error."""
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.clip(emp_rms**2 - 2.0 * sigma_m**2, 0.0, None))
        p90 = np.sqrt(np.clip(emp_p90**2 - (P90_PER_SIGMA * sigma_m) ** 2, 0.0, None))
    rms = np.where(np.isfinite(emp_rms), np.maximum(rms, terms["model_rms"]), np.nan)
    p90 = np.where(np.isfinite(emp_p90), np.maximum(p90, terms["model_p90"]), np.nan)
    return rms, p90


def error_terms(fit: LsqFit, pixel_sigma_px: float | None = None) -> dict[str, Any]:
    """The modelled parts of the predicted error at DISTANCES_M: the calibration's
    (covariance through the localiser) and one box's (pixel noise, vehicle size spread).
    ``pixel_sigma_px``: the detector's pixel noise (default: the fit's robust pixel
    residual scale, see :func:`detector_px`)."""
    cam = fit.camera
    h = np.radians(cam.heading_deg)
    fwd = np.array([np.sin(h), np.cos(h)])
    centres = np.array([cam.east_m, cam.north_m]) + DISTANCES_M[:, None] * fwd
    psi = np.full(len(DISTANCES_M), cam.heading_deg)
    size = np.tile(np.array(SIZE_PRIORS["car"]), (len(DISTANCES_M), 1))
    boxes = project_boxes(cam, centres, psi, size, lens=True)
    ideal = ideal_boxes(cam, boxes)  # the same for every camera with this lens
    free = [n for n in fit.free_names if n != "time_offset_s" and n not in BIAS_NAMES]
    idx = [fit.free_names.index(n) for n in free]
    cov_p = fit.covariance[np.ix_(idx, idx)]
    values = FitSpace.pack_all(cam, 0.0)
    every = FitSpace(
        cam.width, cam.height, (True,) * len(NAMES), (-np.inf,) * len(NAMES), (np.inf,) * len(NAMES)
    )
    steps, moved_cams = [], []
    for name in free:
        v = values.copy()
        j = NAMES.index(name)
        step = 1e-3 * max(1.0, abs(v[j])) if name not in LENS_NAMES else 1e-3
        v[j] += step
        steps.append(step)
        moved_cams.append(every.unpack(v, cam, 0.0)[0])
    # the camera and each moved one localise the same boxes in one pass (bitwise the
    # answers one camera at a time)
    cams = [cam, *moved_cams]
    centres = footprint_centres_cameras(
        cams,
        boxes,
        psi,
        size[:, 0],
        size[:, 1],
        size[:, 2],
        ideal_px=[ideal if _same_lens(c, cam) else None for c in cams],
    )
    base = centres[0]
    jac = np.zeros((len(DISTANCES_M), 2, len(free)))
    for k, step in enumerate(steps):
        jac[:, :, k] = (centres[k + 1] - base) / step
    cov_cal = np.einsum("dik,kl,djl->dij", jac, cov_p, jac)
    cov = np.zeros_like(cov_cal)
    s_px = robust_px(fit) if pixel_sigma_px is None else float(pixel_sigma_px)
    # the boxes moved by one pixel on each edge (pixel noise), then the vehicles' sizes
    # by their spread, localised in one call (the rows are independent)
    moves = [(e, None) for e in range(4)] + [(None, k) for k in range(3)]
    b2, s2 = np.tile(boxes, (len(moves), 1)), np.tile(size, (len(moves), 1))
    for m, (e, k) in enumerate(moves):
        rows = slice(m * len(boxes), (m + 1) * len(boxes))
        if e is not None:
            b2[rows, e] += 1.0
        else:
            s2[rows, k] += SIZE_SIGMA_M[k]
    moved = _centre(cam, b2, np.tile(psi, len(moves)), s2).reshape(len(moves), len(boxes), 2)
    for m, (e, _) in enumerate(moves):
        d = moved[m] - base
        cov += (s_px**2 if e is not None else 1.0) * np.einsum("di,dj->dij", d, d)
    return {
        "model_rms": np.sqrt(np.clip(np.trace(cov, axis1=1, axis2=2), 0, None)),
        "model_p90": _p90_of(cov),
        "cal_rms": np.sqrt(np.clip(np.trace(cov_cal, axis1=1, axis2=2), 0, None)),
        "cal_p90": _p90_of(cov_cal),
        "ok": np.isfinite(base).all(axis=1),
        "pixel_sigma": s_px,
    }


def matched_vehicles(data: BoxData, pairs: dict[str, str], cfg: SyncConfig) -> int:
    """Distinct reference vehicles behind the solve: the reference tracks of the matched
    camera tracks with at least ``cfg.min_boxes_per_vehicle`` boxes in it. A vehicle
    whose camera track broke into fragments counts once, and a track of two frames that
    happened to match supports nothing."""
    ids, counts = np.unique(np.asarray(data.track), return_counts=True)
    return len(
        {
            pairs.get(str(t), str(t))
            for t, n in zip(ids, counts, strict=True)
            if n >= cfg.min_boxes_per_vehicle
        }
    )


def robust_sigma(fit: LsqFit) -> float:
    """Robust scale (MAD) of the residuals in units of their expected noise (~1 if good)."""
    r = fit.residuals_sigma[np.isfinite(fit.residuals_sigma)]
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) if len(r) else float("nan")


def robust_px(fit: LsqFit) -> float:
    """Robust scale (MAD) of the fit's pixel residuals."""
    r = fit.residuals_px[np.isfinite(fit.residuals_px)]
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) if len(r) else float("nan")


def detector_px(fit: LsqFit, cfg: SyncConfig) -> float:
    """The detector's pixel noise behind a fit, for the error model and the localiser.
    Against a LiDAR, the robust scale of the fit's pixel residuals. Against a noisy
    reference (probe GNSS, radar) the reference's own error fills those residuals (a
    probe's 0.9 m of fix-to-fix noise is 30 px at 45 m with a 1,600 px lens) and the
    data cannot tell the detector's part from it (nor can the residuals in units of
    their expected noise: the box weights carry the reference's noise as the sample
    noise the fit counts once per fix or piece, far above a box's own): the configured
    detector noise (``SyncConfig.detector_sigma_px``), as stated, not measured."""
    if cfg.reference_kind == "lidar":
        return robust_px(fit)
    return float(cfg.detector_sigma_px)


def residual_coverage(
    error_model: dict[str, list[float]],
    ref_dist_m: NDArray,
    residual_m: NDArray,
    reference_sigma_m: float = 0.0,
) -> float:
    """Share of the matched rows whose position residual (fitted camera against the
    reference) lies within the predicted 90 % bound at their distance (widened by the
    reference's own noise, ``reference_sigma_m`` per axis); NaN if none."""
    d, r = np.asarray(ref_dist_m, float), np.asarray(residual_m, float)
    ok = np.isfinite(d) & np.isfinite(r)
    if not ok.any() or not error_model["distance_m"]:
        return float("nan")
    bound = np.interp(d[ok], error_model["distance_m"], error_model["p90_m"])
    if reference_sigma_m > 0:
        bound = np.hypot(bound, P90_PER_SIGMA * reference_sigma_m)
    return float(np.mean(r[ok] <= bound))


def assess(
    fit: LsqFit,
    data: BoxData,
    pairs: dict[str, str],
    cfg: SyncConfig,
    error_model: dict[str, list[float]],
    ref_dist_m: NDArray | None = None,
    residual_m: NDArray | None = None,
    *,
    start_cost: float | None = None,
    fit_cost: float | None = None,
    calibration_model: dict[str, list[float]] | None = None,
) -> dict[str, Any]:
    """``ok`` / ``degraded`` / ``failed`` with the reasons, and the uncertainty table.

    ``ref_dist_m`` / ``residual_m``: distance and position residual of every row of the
    matched vehicles under the fitted camera; a fit whose own matched vehicles are not
    within its predicted error is not reported as good. ``failed`` (never published as
    a calibration): fewer than ``cfg.min_matched_tracks`` matched vehicles, two or more
    parameters at a bound, a fit whose cost on its own matched data is higher than its
    start's (``start_cost`` > ``fit_cost``: the solve went the wrong way), residuals far
    beyond the noise, matched positions far outside the predicted error.
    ``calibration_model``: the predicted error with the matched vehicles localised as
    the reference vehicles they are (their own size); the camera is ``degraded`` when its
    90 % error at 60 m exceeds 3 m by that measure (``error_model`` by default), so that
    what a class size prior gets wrong does not count against the calibration. Against a
    reference with an error common to all its vehicles (``reference_common_sigma_m``: a
    georeferenced radar), never ``ok``: the data cannot tell that error.
    """
    reasons: list[str] = []
    failed: list[str] = []
    if cfg.reference_common_sigma_m > 0:
        # measured against a georeferenced radar the fits were 2-4 times the true
        # camera's error, limited by the reference (bench_radar_reference.py)
        reasons.append(
            f"the reference's error common to all its vehicles ({cfg.reference_kind}: "
            f"{cfg.reference_common_sigma_m:g} m per axis, declared, in the predicted "
            "error) is not measured: the data cannot vouch for the calibration below it"
        )
    n_tracks = matched_vehicles(data, pairs, cfg)
    if n_tracks < cfg.min_matched_tracks:
        failed.append(
            f"only {n_tracks} matched vehicle{'s' if n_tracks != 1 else ''} "
            f"(< {cfg.min_matched_tracks}): too few to vouch for a calibration"
        )
    elif n_tracks < cfg.min_ok_tracks:
        reasons.append(
            f"only {n_tracks} matched vehicles (< {cfg.min_ok_tracks}): one wrong match "
            "would go unnoticed"
        )
    coverage = float("nan")
    if ref_dist_m is not None and residual_m is not None:
        coverage = residual_coverage(
            error_model, ref_dist_m, residual_m, cfg.reference_bias_sigma_m
        )
        within = f"only {100 * coverage:.0f} % of the matched positions within the predicted"
        if coverage < cfg.failed_residual_coverage:
            failed.append(f"{within} 90 % error: the fit does not describe its data")
        elif coverage < cfg.min_residual_coverage:
            reasons.append(f"{within} 90 % error (< {100 * cfg.min_residual_coverage:.0f} %)")
    if len(data) < cfg.min_points:
        reasons.append(f"only {len(data)} matched boxes (< {cfg.min_points})")
    dist = np.hypot(
        data.centre_en[:, 0] - fit.camera.east_m, data.centre_en[:, 1] - fit.camera.north_m
    )
    spread = float(np.percentile(dist, 90) - np.percentile(dist, 10)) if len(dist) else 0.0
    if spread < 10.0:
        reasons.append(f"no spread in distance (10-90 % range {spread:.1f} m < 10 m)")
    robust = robust_sigma(fit)
    if not np.isfinite(robust) or robust > cfg.good_robust_sigma:
        reasons.append(
            f"large residuals (robust scale {robust:.1f} x the expected noise "
            f"> {cfg.good_robust_sigma:g})"
        )
    if robust > 4.0 * cfg.good_robust_sigma:
        failed.append(f"residuals far too large ({robust:.1f} x the expected noise)")
    if fit.jacobian_rank < len(fit.free_names):
        reasons.append("parameters not all determined by the data (rank-deficient Jacobian)")
    at_bound = []
    for name, value in zip(NAMES, _values(fit), strict=True):
        if name in fit.bounds:
            lo, hi = fit.bounds[name]
            if value - lo < 1e-3 * (hi - lo) or hi - value < 1e-3 * (hi - lo):
                at_bound.append(f"{name} at its bound ({value:.3g} in [{lo:.3g}, {hi:.3g}])")
    if len(at_bound) >= 2:
        failed.append(f"{len(at_bound)} parameters at their bounds: " + "; ".join(at_bound))
    else:
        reasons.extend(at_bound)
    if start_cost is not None and fit_cost is not None and fit_cost > start_cost * (1 + 1e-6):
        failed.append(
            f"the fit is worse than its start on its own matched data (cost {fit_cost:.4g} "
            f"> {start_cost:.4g})"
        )
    own = calibration_model or error_model
    p90 = dict(zip(own["distance_m"], own["p90_m"], strict=True))
    if p90.get(60.0, 0.0) > 3.0:
        if cfg.reference_kind == "lidar":
            reasons.append(
                f"predicted 90 % error of the calibration at 60 m is {p90[60.0]:.1f} m (> 3 m)"
            )
        else:  # the published error takes the configured detector noise (detector_px)
            reasons.append(
                "the calibration's 90 % error at 60 m read pessimistically, with the fit's "
                "own pixel residuals (the reference's noise in them) as the box noise, is "
                f"{p90[60.0]:.1f} m (> 3 m): the noisy reference cannot vouch for it"
            )
    status = "failed" if failed else ("degraded" if reasons else "ok")
    return {
        "status": status,
        "reasons": failed + reasons,
        "uncertainty": error_model,
        "distance_spread_m": spread,
        "robust_sigma": robust,
        "robust_px": robust_px(fit),
        "residual_coverage_p90": coverage,
        "calibration_p90_at_60_m": p90.get(60.0),
    }


def _values(fit: LsqFit) -> list[float]:
    return [float(v) for v in FitSpace.pack_all(fit.camera, fit.time_offset_s, fit.box_bias)]
