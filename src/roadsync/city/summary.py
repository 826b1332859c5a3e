"""``DIR/city.json``: every sensor of every site of a city run, with its status.

Per site: its file, status (``ok``: every camera synchronised; ``partial``: some failed;
``failed``: none, or the site could not be read or written, with the ``reason``), its
output folder and per sensor (cameras, radars and LiDARs of ``sensors:``, and reference
sensors) the status, the key figures of the fit, the reason of a failure, whether the
result came from the cache and the camera's diagnostics file. A site's status counts its
cameras, radars and LiDARs alike.

A run that was interrupted (``CityRun.interrupted``) writes city.json too, with
``complete: false`` and its reason under ``interrupted``: every camera and sensor it did
not reach has the status ``not run``, every site it did not finish (so did not publish)
the status ``not run``, its ``output`` then the folder an earlier run published, if any
(``DIR/<site>/`` is only ever replaced by a whole site). city.json always describes the
latest run; so that an interrupted run (or one that synchronised no camera) never takes
away the last good one, the city.json it replaces is first kept as
``city.last-good.json`` when that one was good (complete, at least one camera
synchronised), and ``city.last-good.json`` is removed once a good run is written again.
"""

from __future__ import annotations

import json
import shutil
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roadsync import __version__
from roadsync.io.atomic import atomic_write
from roadsync.io.cameras_json import write_json_atomic

if TYPE_CHECKING:
    from roadsync.city.runner import CityRun, SiteRun
    from roadsync.sync.common import CameraOutcome

__all__ = ["LAST_GOOD", "NOT_RUN", "city_summary", "is_good", "write_city_json"]

STATUSES = ("ok", "degraded", "failed")
NOT_RUN = "not run"  # a camera, sensor or site an interrupted run did not reach or finish
LAST_GOOD = "city.last-good.json"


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


def _not_run(kind: str) -> dict[str, Any]:
    reason = "the run was interrupted before this sensor was synchronised"
    return {"kind": kind, "status": NOT_RUN, "reason": reason, "cached": False}


def _site(srun: SiteRun, out: Path, interrupted: bool) -> dict[str, Any]:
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
                sensors[entry.id] = {**_not_run("camera"), "output": None}
                continue
            output = paths.get(f"diagnostics/{entry.id}")
            sensors[entry.id] = _camera(outcome, entry.id in srun.cached, output)
        for sensor in site.sensors:
            done = srun.sensor_outcomes.get(sensor.id)
            sensors[sensor.id] = _sensor(done) if done is not None else _not_run(sensor.kind)
    cams = [v["status"] for v in sensors.values() if v["kind"] == "camera"]
    counts = {s: cams.count(s) for s in (*STATUSES, NOT_RUN)}
    others = [v["status"] for v in sensors.values() if v["kind"] in ("radar", "lidar")]
    units = cams + others
    site_output = str(out / srun.load.key) if paths else None
    reason = srun.load.error or srun.error
    if srun.error or site is None or (units and units.count("failed") == len(units)):
        status = "failed"
    elif interrupted and srun.paths is None:  # not finished, so not published
        status = NOT_RUN
        reason = "the run was interrupted before this site was complete: not published"
        earlier = out / srun.load.key / "current"
        site_output = str(out / srun.load.key) if earlier.is_symlink() else None
    elif not units:
        status = "failed"
    else:
        status = "partial" if "failed" in units else "ok"
    if reason is None and status == "failed":
        reason = "no camera or sensor was synchronised" if others else "no camera was synchronised"
    return {
        "name": site.name if site is not None else None,
        "site_file": str(srun.load.file),
        "status": status,
        "reason": reason,
        "output": site_output,
        "published": bool(paths),  # by this run (else output is an earlier run's, if any)
        "cameras": counts,
        "radars_lidars": {s: others.count(s) for s in (*STATUSES, NOT_RUN)},
        "sensors": sensors,
    }


def city_summary(run: CityRun) -> dict[str, Any]:
    """city.json's content for a run, finished or interrupted."""
    sites = {s.load.key: _site(s, run.out, run.interrupted is not None) for s in run.sites}
    cams = [
        v["status"] for s in sites.values() for v in s["sensors"].values() if v["kind"] == "camera"
    ]
    return {
        "roadsync": __version__,
        "city": run.city.name,
        "manifest": str(run.city.path),
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
        "complete": run.interrupted is None,
        "interrupted": run.interrupted,
        "seconds": run.seconds,
        "workers": run.workers,
        "scheduler": run.scheduler,
        "worker_peak_rss_mb": run.worker_peak_rss_mb,
        "summary": {
            "sites": len(sites),
            "sites_by_status": {
                k: sum(1 for s in sites.values() if s["status"] == k)
                for k in ("ok", "partial", "failed", NOT_RUN)
            },
            "cameras": len(cams),
            **{s: cams.count(s) for s in STATUSES},
            "not_run": cams.count(NOT_RUN),
            "computed": run.computed,
            "cached": run.cached,
        },
        "sites": sites,
    }


def is_good(content: Any) -> bool:
    """Whether a city.json's content is of a run that finished (an older roadsync wrote
    none other) and synchronised at least one camera."""
    if not isinstance(content, dict) or content.get("complete", True) is not True:
        return False
    summary = content.get("summary") or {}
    return bool((summary.get("ok") or 0) + (summary.get("degraded") or 0))


def _read(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def write_city_json(run: CityRun) -> Path:
    """Write ``DIR/city.json`` (atomically) and return its path; a good city.json that
    a run which is not good replaces is kept first as ``DIR/city.last-good.json``."""
    path, keep = run.out / "city.json", run.out / LAST_GOOD
    content = city_summary(run)
    good = is_good(content)
    if not good and is_good(_read(path)):  # copied whole, then replaced: never lost
        atomic_write(keep, lambda tmp: shutil.copyfile(path, tmp))
    write_json_atomic(path, content)
    if good:
        keep.unlink(missing_ok=True)  # city.json is the last good run again
    return path
