"""Compare a synchronisation with the generator's ground truth.

Footprint-centre errors of localised detections (optionally only those in a time range,
e.g. later than the fitted window), the same localiser given the true camera (the
oracle), and the precision of the camera-to-LiDAR association.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import load_site
from roadsync.io.tracks import read_camera_tracks
from roadsync.sync.localize import localize_tracks

__all__ = ["Truth", "association_precision", "localisation_errors", "oracle_camera"]


class Truth:
    """The truth files of a generated site folder."""

    def __init__(self, site_dir: str | Path) -> None:
        self.dir = Path(site_dir)
        self.meta: dict[str, Any] = json.loads((self.dir / "truth" / "truth.json").read_text())
        self.vehicles = pd.read_parquet(self.dir / "truth" / "vehicles.parquet")
        self.lidar_ids = pd.read_csv(self.dir / "truth" / "lidar_ids.csv", dtype={"track_id": str})
        o = self.meta["origin"]
        self.plane = TangentPlane(o["lat"], o["lon"])

    def camera_ids(self, cam_id: str) -> pd.DataFrame:
        return pd.read_csv(self.dir / "truth" / f"{cam_id}_ids.csv", dtype={"track_id": str})

    def vehicle_at(self, vehicle_id: np.ndarray, t_site: np.ndarray) -> np.ndarray:
        """True footprint centres (n, 2) in site ENU, interpolated in time."""
        out = np.full((len(t_site), 2), np.nan)
        v = self.vehicles
        for vid, g in v.groupby("vehicle_id"):
            sel = np.flatnonzero(vehicle_id == vid)
            if len(sel) == 0:
                continue
            t = g["timestamp"].to_numpy(float)
            tt = t_site[sel]
            ok = (tt >= t[0] - 1e-6) & (tt <= t[-1] + 1e-6)
            out[sel[ok], 0] = np.interp(tt[ok], t, g["east_m"].to_numpy(float))
            out[sel[ok], 1] = np.interp(tt[ok], t, g["north_m"].to_numpy(float))
        return out


def oracle_camera(truth: Truth, cam_id: str) -> CalibratedCamera:
    """The true camera as a calibration result (true pole position, clock offset)."""
    c = truth.meta["cameras"][cam_id]
    return CalibratedCamera(
        id=cam_id,
        lat=c["lat"],
        lon=c["lon"],
        width=c["width"],
        height=c["height"],
        height_m=c["height_m"],
        heading_deg=c["heading_deg"],
        pitch_deg=c["pitch_deg"],
        roll_deg=c["roll_deg"],
        focal_px=c["focal_px"],
        cx=c["cx"],
        cy=c["cy"],
        time_offset_s=c.get("clock_offset_s", 0.0),
    )


def localisation_errors(
    truth: Truth,
    camera: CalibratedCamera,
    *,
    t_min: float | None = None,
    t_max: float | None = None,
    max_dist_m: float | None = 60.0,
) -> dict[str, float]:
    """RMSE, median and p90 (m) of footprint centres against truth, on the camera's rows
    with site time in [t_min, t_max] and true distance from the pole <= max_dist_m."""
    site = load_site(truth.dir / "site.yaml")
    entry = next(c for c in site.cameras if c.id == camera.id)
    assert entry.tracks is not None
    tracks = read_camera_tracks(site.path(entry.tracks), fps=entry.fps, start_time=entry.start_time)
    ids = truth.camera_ids(camera.id)
    tracks = tracks.merge(ids, on=["timestamp", "track_id"], how="inner")
    true_c = truth.meta["cameras"][camera.id]
    t_site = tracks["timestamp"].to_numpy(float) - true_c.get("clock_offset_s", 0.0)
    keep = np.ones(len(tracks), bool)
    if t_min is not None:
        keep &= t_site >= t_min
    if t_max is not None:
        keep &= t_site <= t_max
    tracks, t_site = tracks[keep].reset_index(drop=True), t_site[keep]
    true_en = truth.vehicle_at(tracks["vehicle_id"].to_numpy(), t_site)
    loc = localize_tracks(camera, tracks)
    est_en = truth.plane.enu(loc["lat"].to_numpy(), loc["lon"].to_numpy())
    pole = np.array([true_c["east_m"], true_c["north_m"]])
    dist = np.hypot(*(true_en - pole).T)
    ok = np.isfinite(est_en).all(axis=1) & np.isfinite(true_en).all(axis=1)
    if max_dist_m is not None:
        ok &= dist <= max_dist_m
    err = np.hypot(*(est_en[ok] - true_en[ok]).T)
    if len(err) == 0:
        return {"rmse_m": float("nan"), "median_m": float("nan"), "p90_m": float("nan"), "n": 0}
    return {
        "rmse_m": float(np.sqrt(np.mean(err**2))),
        "median_m": float(np.median(err)),
        "p90_m": float(np.quantile(err, 0.9)),
        "n": len(err),
        "errors_m": err,
        "distance_m": dist[ok],
    }  # type: ignore[dict-item]


def association_precision(truth: Truth, cam_id: str, pairs: dict[str, str]) -> dict[str, float]:
    """Share of matched (camera track, LiDAR track) pairs that are the same vehicle."""
    ids = truth.camera_ids(cam_id)
    major = ids.groupby("track_id")["vehicle_id"].agg(lambda s: s.value_counts().index[0])
    lidar = dict(zip(truth.lidar_ids["track_id"], truth.lidar_ids["vehicle_id"], strict=True))
    good = sum(
        1
        for c, r in pairs.items()
        if major.get(c) is not None and lidar.get(r.split(":")[-1]) == major.get(c)
    )
    return {
        "pairs": len(pairs),
        "correct": good,
        "precision": good / len(pairs) if pairs else float("nan"),
    }
