"""Shared pieces of both methods: start values, metrics, the per-camera outcome."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.camera import focal_from_vfov, vfov_from_focal
from roadsync.geometry.geodesy import bearing_distance_from_enu, wrap_deg
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import CameraEntry
from roadsync.sync.config import SyncConfig

__all__ = ["CameraOutcome", "StartValues", "errors_summary", "start_values"]


@dataclass(frozen=True)
class StartValues:
    """Where the optimisation starts, and where each value came from."""

    vfov_deg: float
    pitch_deg: float
    height_m: float
    roll_deg: float
    heading_deg: float | None
    source: dict[str, str]


def start_values(
    entry: CameraEntry, cfg: SyncConfig, network: dict[str, float] | None = None
) -> StartValues:
    """Initial values: the site file first, then the calibration network, then defaults."""
    init = entry.initial
    src: dict[str, str] = {}
    net = network or {}

    def pick(name: str, site_value: float | None, default: float) -> float:
        if site_value is not None:
            src[name] = "site"
            return float(site_value)
        if name in net:
            src[name] = "network"
            return float(net[name])
        src[name] = "default"
        return default

    vfov_site = init.vfov_deg
    if vfov_site is None and init.focal_px is not None:
        vfov_site = float(vfov_from_focal(init.focal_px, entry.height))
    vfov = pick("vfov_deg", vfov_site, cfg.default_vfov_deg)
    pitch = pick("pitch_deg", init.pitch_deg, cfg.default_pitch_deg)
    height = pick("height_m", init.height_m, cfg.default_height_m)
    roll = pick("roll_deg", init.roll_deg, 0.0)
    if init.heading_deg is not None:
        src["heading_deg"] = "site"
    return StartValues(vfov, pitch, height, roll, init.heading_deg, src)


def errors_summary(pred_en: NDArray, ref_en: NDArray) -> dict[str, float]:
    """RMSE-D (m), RMSE-A (deg) and RMSE-L (m) of predicted vs reference ground points,
    distances and bearings measured from the camera (the origin)."""
    ok = np.isfinite(pred_en).all(axis=1) & np.isfinite(ref_en).all(axis=1)
    if not ok.any():
        return {
            "rmse_d_m": float("nan"),
            "rmse_a_deg": float("nan"),
            "rmse_l_m": float("nan"),
            "n": 0,
        }
    pb, pd_ = bearing_distance_from_enu(pred_en[ok])
    rb, rd = bearing_distance_from_enu(ref_en[ok])
    return {
        "rmse_d_m": float(np.sqrt(np.mean((pd_ - rd) ** 2))),
        "rmse_a_deg": float(np.sqrt(np.mean(wrap_deg(pb - rb) ** 2))),
        "rmse_l_m": float(np.sqrt(np.mean(np.sum((pred_en[ok] - ref_en[ok]) ** 2, axis=1)))),
        "n": int(ok.sum()),
    }


@dataclass
class CameraOutcome:
    """What synchronising one camera produced (also for a failed camera)."""

    camera_id: str
    camera: CalibratedCamera | None
    fit: dict[str, Any]
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return str(self.fit.get("status", "failed"))


def focal_for(vfov_deg: float, height: int) -> float:
    return float(focal_from_vfov(vfov_deg, height))


def frame_points(df: pd.DataFrame) -> tuple[NDArray, NDArray]:
    """Bottom centre (u, v) of boxes."""
    return ((df["x1"].to_numpy(float) + df["x2"].to_numpy(float)) / 2.0, df["y2"].to_numpy(float))
