"""One sensor from its track file to its pose, and ``sensors.json``.

:func:`sync_sensor` never raises for a sensor's own trouble: bad files, no overlap in
time with the reference, nothing the reference sees, a fit the data do not vouch for all
end in an outcome with ``status`` and its reasons, so that one sensor never stops the
cameras or the other sensors.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from roadsync import __version__
from roadsync.errors import InputError, RoadsyncError
from roadsync.geometry.geodesy import TangentPlane, geodetic_from_enu, wrap_deg
from roadsync.io.cameras_json import write_json_atomic
from roadsync.io.sensor_tracks import read_sensor_tracks
from roadsync.io.site import SensorEntry, Site
from roadsync.sensors.config import SensorConfig
from roadsync.sensors.data import SensorData, reference_enu, sensor_data, thinned
from roadsync.sensors.fit import PoseFit, RefGrid, fit_pose
from roadsync.sensors.model import SensorPose, rotation_enu_to_sensor
from roadsync.sensors.search import coarse_search
from roadsync.sync.association import ReferenceTable

__all__ = ["SensorOutcome", "assess", "sync_sensor", "sync_sensors", "write_sensors_json"]

log = logging.getLogger(__name__)


@dataclass
class SensorOutcome:
    """What synchronising one sensor produced: its sensors.json entry (None when it
    failed) and its fit (status, reasons, figures)."""

    sensor_id: str
    kind: str
    entry: dict[str, Any] | None
    fit: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return str(self.fit.get("status", "failed"))


def _check_overlap(entry: SensorEntry, data: SensorData, ref: pd.DataFrame, cfg: SensorConfig,
                   site: Site) -> None:  # fmt: skip
    lo, hi = cfg.time_offset_s
    t_ref = ref["timestamp"].to_numpy(float)
    c0, c1, r0, r1 = data.t_s.min(), data.t_s.max(), t_ref.min(), t_ref.max()
    if c1 - hi < r0 or c0 - lo > r1:
        refs = ", ".join(str(r.tracks) for r in site.reference)
        raise InputError(
            f"no overlap in time with the reference tracks ({refs}: {r0:.3f} to {r1:.3f} s; "
            f"this sensor: {c0:.3f} to {c1:.3f} s, clock offset allowed {lo:g} to {hi:g} s)",
            file=str(site.path(entry.tracks)),
            column="timestamp",
        )


def _inliers(fit: PoseFit) -> int:
    return int((np.hypot(fit.whitened[:, 0], fit.whitened[:, 1]) < 3.0).sum())


def _candidates(
    entry: SensorEntry, data: SensorData, ref_local: pd.DataFrame, cfg: SensorConfig
) -> tuple[list[tuple[str, SensorPose]], list[dict[str, Any]]]:
    """Starts of the fit: the installer's pose (where a heading is given) and the coarse
    search's peaks; with the search's figures for the fit record."""
    starts: list[tuple[str, SensorPose]] = []
    if entry.heading_deg is not None:
        starts.append(("installer", SensorPose(0.0, 0.0, entry.heading_deg, 0.0)))
    peaks = coarse_search(data, ref_local, (0.0, 0.0), cfg)
    starts += [("search", p.pose) for p in peaks]
    record = [
        {"heading_deg": p.pose.heading_deg, "east_m": p.pose.east_m,
         "north_m": p.pose.north_m, "time_offset_s": p.pose.time_offset_s, "votes": p.votes}
        for p in peaks
    ]  # fmt: skip
    return starts, record


def _distinct(a: SensorPose, b: SensorPose) -> bool:
    far = math.hypot(a.east_m - b.east_m, a.north_m - b.north_m) > 1.0
    return far or abs(float(wrap_deg(a.heading_deg - b.heading_deg))) > 1.0


def _best_fit(
    starts: list[tuple[str, SensorPose]],
    data: SensorData,
    grid: RefGrid,
    table: ReferenceTable,
    cfg: SensorConfig,
) -> tuple[PoseFit | None, str, PoseFit | None]:
    """(best fit, its start's source, the best fit of a distinct pose) of every start."""
    fits: list[tuple[PoseFit, str]] = []
    for source, start in starts:
        if any(not _distinct(start, f.pose) for f, _ in fits):
            continue  # a search peak where an earlier start already ended
        fit = fit_pose(data, grid, table, start, cfg)
        if fit is not None:
            fits.append((fit, source))
    if not fits:
        return None, "", None
    fits.sort(key=lambda fs: -_inliers(fs[0]))
    best, source = fits[0]
    rival = next((f for f, _ in fits[1:] if _distinct(f.pose, best.pose)), None)
    return best, source, rival


def _sigmas(cov: np.ndarray) -> dict[str, float | None]:
    d = np.diag(cov)
    if not np.isfinite(d).all() or (d < 0).any():
        return {"east_m": None, "north_m": None, "position_m": None,
                "heading_deg": None, "time_offset_s": None}  # fmt: skip
    s = np.sqrt(d)
    return {
        "east_m": float(s[0]),
        "north_m": float(s[1]),
        "position_m": float(math.hypot(s[0], s[1])),
        "heading_deg": float(math.degrees(s[2])),
        "time_offset_s": float(s[3]),
    }


def assess(
    fit: PoseFit, rival: PoseFit | None, data: SensorData, cfg: SensorConfig
) -> tuple[str, list[str], dict[str, Any]]:
    """(status, reasons, figures) of a fit: ``failed`` where the data contradict it,
    ``degraded`` where they cannot vouch for it, else ``ok``."""
    refs = pd.Series(fit.pairs).reindex(data.track_id[fit.rows]).to_numpy()
    per_vehicle = pd.Series(refs).value_counts()
    vehicles = int((per_vehicle >= cfg.min_rows_per_vehicle).sum())
    norm = np.abs(fit.whitened).ravel()
    robust = float(1.4826 * np.median(norm)) if len(norm) else math.inf
    sig = _sigmas(fit.cov)
    figures = {
        "matched_vehicles": vehicles,
        "matched_sensor_tracks": len({str(s) for s in data.track_id[fit.rows]}),
        "rows": len(fit.rows),
        "robust_sigma": robust,
        "sigma": sig,
    }
    failed, degraded = [], []
    if vehicles < cfg.min_matched_vehicles:
        failed.append(f"{vehicles} matched vehicles, fewer than {cfg.min_matched_vehicles}")
    elif vehicles < cfg.min_ok_vehicles:
        degraded.append(f"{vehicles} matched vehicles, fewer than {cfg.min_ok_vehicles}")
    if robust > cfg.failed_robust_sigma:
        failed.append(f"residuals {robust:.1f} x the expected noise (the pose does not fit)")
    elif robust > cfg.good_robust_sigma:
        degraded.append(f"residuals {robust:.1f} x the expected noise")
    if fit.cost > fit.start_cost + 1e-9:
        failed.append("the fit ended with a higher cost than it started with")
    if fit.at_bound:
        degraded.append(f"at the bound of its search: {', '.join(fit.at_bound)}")
    limits = (("position_m", cfg.max_sigma_position_m, "m"),
              ("heading_deg", cfg.max_sigma_heading_deg, "deg"),
              ("time_offset_s", cfg.max_sigma_time_s, "s"))  # fmt: skip
    for name, limit, unit in limits:
        value = sig[name]
        if value is None or value > limit:
            shown = "undetermined" if value is None else f"{value:.3g} {unit}"
            degraded.append(f"1-sigma of {name} {shown}, more than {limit:g} {unit}")
    if rival is not None and _inliers(rival) >= cfg.ambiguous_ratio * _inliers(fit):
        degraded.append(
            f"ambiguous: another pose (heading {rival.pose.heading_deg:.1f} deg) fits "
            f"{_inliers(rival)} rows against {_inliers(fit)}"
        )
    status = "failed" if failed else "degraded" if degraded else "ok"
    return status, failed + degraded, figures


def _entry(site_entry: SensorEntry, fit: PoseFit, plane: TangentPlane) -> dict[str, Any]:
    """The sensors.json entry: WGS84 pose and the ENU transform anchored at it."""
    lat, lon, _ = geodetic_from_enu([fit.pose.east_m, fit.pose.north_m], plane.lat0_deg,
                                    plane.lon0_deg)  # fmt: skip
    # the heading in the ENU frame anchored at the sensor (meridians converge: tiny)
    return {
        "kind": site_entry.kind,
        "lat": float(lat),
        "lon": float(lon),
        "heading_deg": fit.pose.heading_deg % 360.0,
        "time_offset_s": fit.pose.time_offset_s,
        "R_enu_to_sensor": rotation_enu_to_sensor(fit.pose.heading_deg).tolist(),
        "t_enu_to_sensor": [0.0, 0.0, 0.0],
    }


def _failed(entry: SensorEntry, reason: str, t0: float, **extra: Any) -> SensorOutcome:
    fit = {"status": "failed", "reason": reason, "reasons": [reason],
           "seconds": time.perf_counter() - t0, **extra}  # fmt: skip
    return SensorOutcome(entry.id, entry.kind, None, fit)


def _pose_record(pose: SensorPose, plane: TangentPlane) -> dict[str, float]:
    lat, lon, _ = geodetic_from_enu([pose.east_m, pose.north_m], plane.lat0_deg, plane.lon0_deg)
    return {"lat": float(lat), "lon": float(lon), "east_m": pose.east_m,
            "north_m": pose.north_m, "heading_deg": pose.heading_deg,
            "time_offset_s": pose.time_offset_s}  # fmt: skip


def _run(site: Site, entry: SensorEntry, ref: pd.DataFrame, cfg: SensorConfig, t0: float,
         tracks: pd.DataFrame) -> SensorOutcome:  # fmt: skip
    data = thinned(sensor_data(tracks, entry.kind, cfg), cfg.fit_rate_hz)
    _check_overlap(entry, data, ref, cfg, site)
    plane = TangentPlane(entry.lat, entry.lon)
    ref_local = reference_enu(ref, plane, cfg)
    table = ReferenceTable(ref_local)
    starts, search = _candidates(entry, data, ref_local, cfg)
    best, source, rival = _best_fit(starts, data, RefGrid(ref_local), table, cfg)
    start = {"lat": entry.lat, "lon": entry.lon, "heading_deg": entry.heading_deg}
    if best is None:
        reason = (
            f"fewer than {cfg.min_matched_vehicles} of the reference's vehicles match this "
            f"sensor's tracks from any start (the installer's and {len(search)} of the "
            f"heading search within {cfg.search_radius_m:g} m): it sees nothing the "
            "reference sees, or it is farther from its site-file position"
        )
        return _failed(entry, reason, t0, start=start, search=search)
    status, reasons, figures = assess(best, rival, data, cfg)
    fit = {"status": status, "reasons": reasons, **figures, "start": start,
           "start_source": source, "search": search, "rounds": best.rounds,
           "after": _pose_record(best.pose, plane),
           "shift_m": math.hypot(best.pose.east_m, best.pose.north_m),
           "seconds": time.perf_counter() - t0}  # fmt: skip
    if status == "failed":
        fit["reason"] = "; ".join(reasons)
        return SensorOutcome(entry.id, entry.kind, None, fit)
    return SensorOutcome(entry.id, entry.kind, {**_entry(entry, best, plane), "fit": fit}, fit)


def sync_sensor(
    site: Site, entry: SensorEntry, ref: pd.DataFrame, cfg: SensorConfig | None = None
) -> SensorOutcome:
    """Synchronise one radar or LiDAR against the site's reference tracks (``ref`` as
    :func:`roadsync.sync.pipeline.load_reference` reads them); never raises for the
    sensor's own trouble."""
    cfg = cfg or SensorConfig()
    t0 = time.perf_counter()
    rows: dict[str, Any] = {}
    try:
        tracks = read_sensor_tracks(site.path(entry.tracks), entry.kind)
        rows = {"read": len(tracks)}
        out = _run(site, entry, ref, cfg, t0, tracks)
    except RoadsyncError as exc:
        log.warning("sensor %s failed: %s", entry.id, exc)
        return _failed(entry, str(exc), t0, **({"input_rows": rows} if rows else {}))
    except Exception as exc:  # one sensor's bug or odd input must not stop the others
        log.exception("sensor %s failed", entry.id)
        reason = f"internal error while synchronising ({type(exc).__name__}: {exc})"
        return _failed(entry, reason, t0)
    out.fit["input_rows"] = rows
    return out


def sync_sensors(
    site: Site, ref: pd.DataFrame, cfg: SensorConfig | None = None
) -> dict[str, SensorOutcome]:
    """Every sensor of the site (``sensors:``), in the site file's order."""
    return {e.id: sync_sensor(site, e, ref, cfg) for e in site.sensors}


def write_sensors_json(
    path: str | Path, site_name: str, outcomes: dict[str, SensorOutcome]
) -> Path:
    """``sensors.json``: usable sensors under ``sensors``, failed ones (status and reason)
    under ``failed``, as cameras.json does."""
    data = {
        "roadsync": __version__,
        "site": site_name,
        "sensors": {k: o.entry for k, o in outcomes.items() if o.entry is not None},
        "failed": {k: {"kind": o.kind, **o.fit} for k, o in outcomes.items() if o.entry is None},
    }
    return write_json_atomic(path, data)
