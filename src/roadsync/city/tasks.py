"""What a Dask worker runs: a site's reference tracks, one camera's synchronisation, and
one radar's or LiDAR's (``sync_one_sensor``, as ``sync_site`` runs it).

``sync_one_camera`` wraps ``roadsync.sync.pipeline.sync_camera`` (the per-camera unit that
``sync_site`` runs in its process pool) with the start values that ``sync_site`` computes
for the camera beforehand, so a camera synchronised in a city gives what the same camera
gives in a single-site run. Only plain functions of picklable arguments: they run in
spawned worker processes, possibly on other machines (then the site files' paths must
be the same there).
"""

from __future__ import annotations

import inspect
import logging
import resource
import sys
import time
from typing import Any

import pandas as pd

from roadsync.errors import RoadsyncError
from roadsync.io.site import CameraEntry, SensorEntry, Site
from roadsync.sync import pipeline
from roadsync.sync.common import CameraOutcome
from roadsync.sync.config import SyncConfig

__all__ = ["load_site_reference", "peak_rss_mb", "sync_one_camera", "sync_one_sensor"]

log = logging.getLogger(__name__)


def load_site_reference(site: Site) -> pd.DataFrame:
    """The site's reference tracks in one table (``pipeline.load_reference``)."""
    return pipeline.load_reference(site)


def _uses(cfg: SyncConfig, source: str) -> bool:
    sources = getattr(cfg, "start_sources", None)
    return sources is None or source in sources


def _start_kwargs(site: Site, entry: CameraEntry, cfg: SyncConfig) -> dict[str, Any]:
    """The start values ``sync_site`` hands ``sync_camera`` for this camera (calibration
    network, and the single-image geometric estimate where this roadsync has it),
    computed for this one camera."""
    one = site.model_copy(update={"cameras": [entry]})
    kwargs: dict[str, Any] = {}
    if _uses(cfg, "network"):
        kwargs["network"] = pipeline.network_starts(one).get(entry.id)
    geometric = getattr(pipeline, "geometric_starts", None)
    if geometric is not None and "geometric" in inspect.signature(pipeline.sync_camera).parameters:
        kwargs["geometric"] = geometric(one, cfg).get(entry.id)
    return kwargs


def sync_one_camera(
    site: Site,
    entry: CameraEntry,
    ref: pd.DataFrame,
    cfg: SyncConfig,
    detector: str | None = None,
    strict: bool = False,
) -> CameraOutcome:
    """Synchronise one camera of ``site`` against its reference tracks ``ref``; any error
    becomes a failed outcome with its reason (as in ``sync_camera``)."""
    t0 = time.perf_counter()
    try:
        kwargs = _start_kwargs(site, entry, cfg)
    except Exception as exc:  # start values are computed in sync_site's process there
        log.exception("camera %s: start values failed", entry.id)
        kind = "" if isinstance(exc, RoadsyncError) else f"internal error ({type(exc).__name__}) "
        fit = {"status": "failed", "reason": f"{kind}{exc}", "method": cfg.method}
        return CameraOutcome(entry.id, None, {**fit, "seconds": time.perf_counter() - t0})
    return pipeline.sync_camera(site, entry, ref, cfg, detector=detector, strict=strict, **kwargs)


def sync_one_sensor(site: Site, entry: SensorEntry, ref: pd.DataFrame) -> Any:
    """Synchronise one radar or LiDAR of ``site`` (``sensors:``) against ``ref``
    (``roadsync.sensors.sync_sensor``: never raises for the sensor's own trouble)."""
    from roadsync.sensors import sync_sensor

    return sync_sensor(site, entry, ref)


def peak_rss_mb() -> float:
    """This process's own peak resident memory in MiB: Linux's ``VmHWM``, the high-water
    mark of the memory the process has had since it started. Not ``getrusage``'s
    ``ru_maxrss`` there: it carries the parent's peak over fork and exec, so a worker
    spawned by a client of 400 MB would report 400 MB however little it used. Elsewhere
    ``ru_maxrss`` (bytes on macOS, KiB on the other systems)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024.0
