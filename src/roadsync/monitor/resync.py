"""Residuals of a calibrated camera against the reference, and its re-fit after a change.

:func:`vehicle_residuals` localises camera tracks with a calibration (``localize_tracks``,
smoothed), matches them with the reference tracks (the sync's trajectory association,
``associate_trajectories``) and measures, row by row, the residual reference minus
camera along and across the camera's line of sight, each divided by the fit's own
predicted error of that row (``sigma_m`` / sqrt 2 per axis: the fit's ``uncertainty``
with the track's); per matched camera track the mean of each over its rows.

:func:`refit` re-synchronises a camera with ``sync_camera`` on the rows after a change,
started from the old calibration: the site entry's ``initial:`` are its values, with
tight tolerances on what a knock or a zoom does not change (the pole's position and
height) and the contract's defaults on the angles and the field of view.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import CameraEntry, InitialValues, ReferenceEntry, Site, Tolerance
from roadsync.sync.association import ReferenceTable, associate_trajectories
from roadsync.sync.config import SyncConfig

__all__ = ["Residuals", "refit", "vehicle_residuals"]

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


def refit(
    old: CalibratedCamera,
    cam_rows: pd.DataFrame,
    ref_rows: pd.DataFrame,
    cfg: SyncConfig | None = None,
) -> tuple[CalibratedCamera | None, dict[str, Any]]:
    """Re-synchronise ``old`` on ``cam_rows`` (camera clock) and ``ref_rows`` (site
    clock) with ``sync_camera``; the new calibration (None when the fit failed) and its
    fit."""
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
    return outcome.camera, outcome.fit
