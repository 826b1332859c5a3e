"""Algorithm 2 of the paper: outlier rejection of LiDAR and camera track ids.

LiDAR tracks are dropped when their mean heading is more than T_a from the camera heading
(outside the fused area, or coming towards the camera), when they never come within T_d
of the camera, or when they never move faster than T_v. Camera tracks are dropped when
their box bottom never comes below row T_p (too far; T_p is given for 1080 rows and scaled
to the image height), or when their average row step is not clearly upwards (coming
towards the camera, or standing).

Reading of T_p: the paper writes ``min(p_v) < T_p -> skip (too far)``. Taken literally
(skip a track whose box bottom ever rises above row T_p) it keeps only vehicles that
never leave the bottom of the image, which with a short lens is nothing beyond ~35 m.
We read it as the image counterpart of the LiDAR rule ``min(d) > T_d``: a track whose
nearest box bottom (its largest row) stays above row T_p never comes near enough.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from roadsync.geometry.geodesy import wrap_deg
from roadsync.sync.config import SyncConfig
from roadsync.sync.prepare import segments

__all__ = ["filter_camera_tracks", "filter_lidar_tracks"]


def _circular_mean_deg(a_deg: np.ndarray) -> float:
    a = np.radians(a_deg)
    return float(np.degrees(np.arctan2(np.sin(a).mean(), np.cos(a).mean())) % 360.0)


def filter_lidar_tracks(ref_local: pd.DataFrame, heading_deg: float, cfg: SyncConfig) -> list[str]:
    """Track ids of L* (reference tracks in the camera frame, see prepare)."""
    df = ref_local.sort_values(["track_id", "timestamp"], kind="stable")
    ids = df["track_id"].to_numpy()
    heading = df["heading_deg"].to_numpy(float)
    dist = df["distance_m"].to_numpy(float)
    speed = df["speed_mps"].to_numpy(float)
    kept = []
    for a, b in zip(*segments(ids), strict=True):
        if (
            abs(float(wrap_deg(_circular_mean_deg(heading[a:b]) - heading_deg)))
            > cfg.lidar_max_angle_deg
        ):
            continue
        if dist[a:b].min() > cfg.lidar_max_dist_m:
            continue
        if speed[a:b].max() < cfg.lidar_min_speed_mps:
            continue
        kept.append(str(ids[a]))
    return kept


def filter_camera_tracks(cam: pd.DataFrame, image_height: int, cfg: SyncConfig) -> list[str]:
    """Track ids of C* (camera tracks with columns track_id, timestamp, y2)."""
    df = cam.sort_values(["track_id", "timestamp"], kind="stable")
    ids = df["track_id"].to_numpy()
    v = df["y2"].to_numpy(float)
    min_row = cfg.camera_min_row_px * image_height / 1080.0
    kept = []
    for a, b in zip(*segments(ids), strict=True):
        if b - a < 2 or v[a:b].max() < min_row:
            continue
        step_up = -float(np.mean(np.diff(v[a:b])))  # > 0: moving away (up the image)
        if step_up <= cfg.camera_min_step_px:
            continue
        kept.append(str(ids[a]))
    return kept
