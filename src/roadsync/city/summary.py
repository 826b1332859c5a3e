"""``DIR/city.json``: every sensor of every site of a city run, with its status.

Per site: its file, status (``ok``: every camera synchronised; ``partial``: some failed;
``failed``: none, or the site could not be read or written, with the ``reason``), its
output folder and per sensor (cameras, radars and LiDARs of ``sensors:``, and reference
sensors) the status, the key figures of the fit, the reason of a failure, whether the
result came from the cache and the camera's diagnostics file. A site's status counts its
cameras, radars and LiDARs alike.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roadsync import __version__
from roadsync.io.cameras_json import write_json_atomic

if TYPE_CHECKING:
    from roadsync.city.runner import CityRun, SiteRun
    from roadsync.sync.common import CameraOutcome

__all__ = ["city_summary", "write_city_json"]

STATUSES = ("ok", "degraded", "failed")


def _reason(fit: dict[str, Any]) -> str | None:
    return fit.get("reason") or "; ".join(fit.get("reasons") or []) or None


def _camera(outcome: CameraOutcome, cached: bool, output: Path | None) -> dict[str, Any]:
    fit = outcome.fit
    after = fit.get("after") or {}
    return {
        "kind": "camera",
        "status": outcome.status,
        "reason": _reason(fit),
        "matched_tracks": fit.get("matched_tracks"),
        "rmse_d_m": after.get("rmse_d_m"),
        "rmse_a_deg": after.get("rmse_a_deg"),
        "rmse_l_m": after.get("rmse_l_m"),
        "time_offset_s": fit.get("time_offset_s"),
        "seconds": fit.get("seconds"),
        "cached": cached,
        "output": str(output) if output is not None else None,
    }


def _sensor(outcome: Any) -> dict[str, Any]:
    """A radar's or LiDAR's entry (``roadsync.sensors.SensorOutcome``)."""
    fit = outcome.fit
    after = fit.get("after") or {}
    sigma = fit.get("sigma") or {}
    return {
        "kind": outcome.kind,
        "status": outcome.status,
        "reason": _reason(fit),
        "matched_vehicles": fit.get("matched_vehicles"),
        "heading_deg": after.get("heading_deg"),
        "time_offset_s": after.get("time_offset_s"),
        "shift_m": fit.get("shift_m"),
        "sigma_position_m": sigma.get("position_m"),
        "seconds": fit.get("seconds"),
        "cached": False,
    }


def _site(srun: SiteRun, out: Path) -> dict[str, Any]:
    site, paths = srun.load.site, srun.paths or {}
    sensors: dict[str, Any] = {}
    if site is not None:
        for ref in site.reference:
            ref_status = "failed" if srun.error and "reference" in srun.error else "reference"
            sensors[ref.id] = {
                "kind": "reference",
                "status": ref_status,
                "tracks": str(site.path(ref.tracks)),
            }
        for entry in site.cameras:
            outcome = srun.outcomes.get(entry.id)
            if outcome is None:  # not reached (the run was stopped)
                sensors[entry.id] = {
                    "kind": "camera",
                    "status": "failed",
                    "reason": "not synchronised in this run",
                }
                continue
            output = paths.get(f"diagnostics/{entry.id}")
            sensors[entry.id] = _camera(outcome, entry.id in srun.cached, output)
        for sensor in site.sensors:
            done = srun.sensor_outcomes.get(sensor.id)
            sensors[sensor.id] = (
                _sensor(done) if done is not None
                else {"kind": sensor.kind, "status": "failed",
                      "reason": "not synchronised in this run"}
            )  # fmt: skip
    cams = [v["status"] for v in sensors.values() if v["kind"] == "camera"]
    counts = {s: cams.count(s) for s in STATUSES}
    others = [v["status"] for v in sensors.values() if v["kind"] in ("radar", "lidar")]
    units = cams + others
    if srun.error or site is None or not units or units.count("failed") == len(units):
        status = "failed"
    else:
        status = "partial" if "failed" in units else "ok"
    reason = srun.load.error or srun.error
    if reason is None and status == "failed":
        reason = "no camera or sensor was synchronised" if others else "no camera was synchronised"
    return {
        "name": site.name if site is not None else None,
        "site_file": str(srun.load.file),
        "status": status,
        "reason": reason,
        "output": str(out / srun.load.key) if paths else None,
        "cameras": counts,
        "radars_lidars": {s: others.count(s) for s in STATUSES},
        "sensors": sensors,
    }


def city_summary(run: CityRun) -> dict[str, Any]:
    """city.json's content for a finished run."""
    sites = {s.load.key: _site(s, run.out) for s in run.sites}
    cams = [
        v["status"] for s in sites.values() for v in s["sensors"].values() if v["kind"] == "camera"
    ]
    return {
        "roadsync": __version__,
        "city": run.city.name,
        "manifest": str(run.city.path),
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
        "seconds": run.seconds,
        "workers": run.workers,
        "scheduler": run.scheduler,
        "worker_peak_rss_mb": run.worker_peak_rss_mb,
        "summary": {
            "sites": len(sites),
            "sites_by_status": {
                k: sum(1 for s in sites.values() if s["status"] == k)
                for k in ("ok", "partial", "failed")
            },
            "cameras": len(cams),
            **{s: cams.count(s) for s in STATUSES},
            "computed": run.computed,
            "cached": run.cached,
        },
        "sites": sites,
    }


def write_city_json(run: CityRun) -> Path:
    """Write ``DIR/city.json`` (atomically) and return its path."""
    return write_json_atomic(run.out / "city.json", city_summary(run))
