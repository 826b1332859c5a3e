"""Shared pieces of both methods: start values, metrics, the per-camera outcome."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.camera import PinholeCamera, focal_from_vfov, vfov_from_focal
from roadsync.geometry.geodesy import bearing_distance_from_enu, wrap_deg
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import CameraEntry
from roadsync.sync.config import SyncConfig

__all__ = [
    "CameraOutcome",
    "StartEstimate",
    "StartValues",
    "camera_from",
    "errors_summary",
    "lens_of",
    "start_values",
]


@dataclass(frozen=True)
class StartEstimate:
    """Start values from one source other than the site file (``source``: "traffic",
    "geometric", "network"), each with its standard deviation where the source gives
    one (a value without it is a start, never a prior). ``detail``: what the source
    reports besides (plain JSON, for ``fit.start``)."""

    source: str
    values: dict[str, float]
    sigma: dict[str, float] = field(default_factory=dict)
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StartValues:
    """Where the optimisation starts, and where each value came from.

    ``sigma``: each value's standard deviation (the site's ``tolerance:`` for a site
    value, the fused sources' for a fused one); ``priors``: the values that become
    Gaussian priors of the fit although the site does not give them (fused from sources
    with a standard deviation). ``estimates``: every source's own values, for the record.
    """

    vfov_deg: float
    pitch_deg: float
    height_m: float
    roll_deg: float
    heading_deg: float | None
    source: dict[str, str]
    sigma: dict[str, float] = field(default_factory=dict)
    priors: frozenset[str] = frozenset()
    estimates: dict[str, dict[str, Any]] = field(default_factory=dict)


START_NAMES = ("vfov_deg", "pitch_deg", "height_m", "roll_deg")
# the sources fused by their standard deviations, in the order they are named
FUSED_SOURCES = ("traffic", "geometric")


def _fuse(name: str, estimates: tuple[StartEstimate, ...]) -> tuple[float, float, str] | None:
    """Inverse-variance mean of the sources that give ``name`` with a finite, positive
    standard deviation: (value, sigma, "traffic+geometric"...); None when none does."""
    got = [
        (e.source, e.values[name], e.sigma[name])
        for e in estimates
        if e.source in FUSED_SOURCES
        and name in e.values
        and math.isfinite(e.values[name])
        and math.isfinite(e.sigma.get(name, math.nan))
        and e.sigma[name] > 0
    ]
    if not got:
        return None
    w = np.array([1.0 / s**2 for _, _, s in got])
    value = float(np.sum(w * np.array([v for _, v, _ in got])) / w.sum())
    return value, float(1.0 / math.sqrt(w.sum())), "+".join(src for src, _, _ in got)


def start_values(
    entry: CameraEntry,
    cfg: SyncConfig,
    network: dict[str, float] | None = None,
    estimates: tuple[StartEstimate, ...] | list[StartEstimate] = (),
) -> StartValues:
    """Initial values, best source first: the site file (its ``tolerance:`` the
    sigma; a site value is never overridden), then the sources with a standard
    deviation fused by it (``estimates``: traffic, geometric), then the calibration
    network, then defaults."""
    init, tol = entry.initial, entry.tolerance
    src: dict[str, str] = {}
    sig: dict[str, float] = {}
    priors: set[str] = set()
    net = network or {}
    ests = tuple(estimates)

    def pick(name: str, site_value: float | None, site_sd: float, default: float) -> float:
        if site_value is not None:
            src[name], sig[name] = "site", site_sd
            return float(site_value)
        fused = _fuse(name, ests)
        if fused is not None:
            src[name], sig[name] = fused[2], fused[1]
            priors.add(name)
            return fused[0]
        if name in net:
            src[name] = "network"
            return float(net[name])
        src[name] = "default"
        return default

    vfov_site = init.vfov_deg
    if vfov_site is None and init.focal_px is not None:
        vfov_site = float(vfov_from_focal(init.focal_px, entry.height))
    if entry.intrinsics is not None:  # a lab calibration: the field of view is known
        vfov = float(vfov_from_focal(entry.intrinsics.fy, entry.height))
        src["vfov_deg"] = "intrinsics"
    else:
        vfov_sd = (vfov_site or 0.0) * tol.vfov_pct / 100.0
        vfov = pick("vfov_deg", vfov_site, vfov_sd, cfg.default_vfov_deg)
    pitch = pick("pitch_deg", init.pitch_deg, tol.pitch_deg, cfg.default_pitch_deg)
    height = pick("height_m", init.height_m, tol.height_m, cfg.default_height_m)
    roll = pick("roll_deg", init.roll_deg, tol.roll_deg, 0.0)
    if init.heading_deg is not None:
        src["heading_deg"], sig["heading_deg"] = "site", tol.heading_deg
    record = {
        e.source: {
            "values": dict(e.values),
            "sigma": dict(e.sigma),
            **({"detail": e.detail} if e.detail else {}),
        }
        for e in ests
    }
    if net:
        record.setdefault("network", {"values": {k: float(v) for k, v in net.items()}})
    return StartValues(
        vfov, pitch, height, roll, init.heading_deg, src, sig, frozenset(priors), record
    )


def lens_of(entry: CameraEntry) -> dict[str, Any]:
    """The camera's fixed image geometry for :class:`PinholeCamera`: a lab calibration's
    pixel aspect (fx / fy), principal point and distortion, else square pixels centred."""
    k = entry.intrinsics
    if k is None:
        return {"aspect": 1.0, "cx": entry.width / 2.0, "cy": entry.height / 2.0, "dist": ()}
    return {"aspect": k.fx / k.fy, "cx": k.cx, "cy": k.cy, "dist": tuple(k.dist or ())}


def camera_from(
    entry: CameraEntry,
    vfov_deg: float,
    heading_deg: float,
    pitch_deg: float,
    roll_deg: float,
    height_m: float,
    **more: Any,
) -> PinholeCamera:
    """A camera of ``entry`` (its image size and lens) with these pose values; the focal
    length from ``vfov_deg`` (the lab calibration's, when the site gives one)."""
    lens = {**lens_of(entry), **more}
    k = entry.intrinsics
    focal = (
        math.sqrt(k.fx * k.fy)
        if k is not None
        else float(focal_from_vfov(vfov_deg, entry.height)) * math.sqrt(lens["aspect"])
    )
    return PinholeCamera(
        entry.width,
        entry.height,
        focal,
        heading_deg % 360.0,
        pitch_deg,
        roll_deg,
        height_m,
        **lens,
    )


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
