"""A synchronised camera against the dataset's calibration (the importer's truth).

The figure that matters to a user: where the two cameras put the same pixel on the road.
Over a grid of pixels (every 40 px) whose ground point the TRUE camera places within
``max_range_m`` of itself, the ground point of the fitted camera (its own road plane) is
taken into the true camera's frame (WGS84 through pymap3d) and the horizontal distance
measured: its RMS and 90th percentile. Beside it the pose's differences (heading, pitch,
roll against the level, height, position) and the focal length's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pymap3d

from roadsync.geometry.geodesy import wrap_deg
from roadsync.io.cameras_json import CalibratedCamera

__all__ = ["compare_to_truth"]


def compare_to_truth(
    fitted: CalibratedCamera, truth: CalibratedCamera, max_range_m: float = 60.0, step_px: int = 40
) -> dict[str, Any]:
    tp, fp = truth.pinhole(), fitted.pinhole()
    u, v = np.meshgrid(
        np.arange(step_px / 2, truth.width, step_px), np.arange(step_px / 2, truth.height, step_px)
    )
    uv = np.stack([u.ravel(), v.ravel()], -1)
    g_true = tp.ground_from_pixel(uv)
    rng = np.hypot(g_true[:, 0], g_true[:, 1])
    keep = np.isfinite(rng) & (rng <= max_range_m)
    g_fit = fp.ground_from_pixel(uv[keep])
    lat, lon, alt = pymap3d.enu2geodetic(
        g_fit[:, 0], g_fit[:, 1], g_fit[:, 2], fitted.lat, fitted.lon, 0.0
    )
    e, n, _ = pymap3d.geodetic2enu(lat, lon, alt, truth.lat, truth.lon, 0.0)
    err = np.hypot(e - g_true[keep, 0], n - g_true[keep, 1])
    err = err[np.isfinite(err)]
    de, dn, _ = pymap3d.geodetic2enu(fitted.lat, fitted.lon, 0.0, truth.lat, truth.lon, 0.0)
    return {
        "ground_points": len(err),
        "ground_rms_m": float(np.sqrt(np.mean(err**2))) if len(err) else None,
        "ground_p90_m": float(np.quantile(err, 0.9)) if len(err) else None,
        "heading_deg": float(wrap_deg(fitted.heading_deg - truth.heading_deg)),
        "pitch_deg": fitted.pitch_deg - truth.pitch_deg,
        "roll_deg": fitted.roll_deg - truth.roll_deg,
        "height_m": fitted.height_m - truth.height_m,
        "position_m": float(np.hypot(de, dn)),
        "focal_pct": 100.0 * (fitted.focal_px / truth.focal_px - 1.0),
    }
