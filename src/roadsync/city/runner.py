"""A whole city in one run: one Dask task per camera and per radar or LiDAR of a site's
``sensors:``, outputs per site, ``city.json``.

``sync_city`` reads the manifest and every site file (a bad one becomes that site's
failure), takes from the result cache every camera whose inputs and settings are
unchanged, and submits the others to Dask distributed: a ``LocalCluster`` of worker
processes (one per core by default) or an existing scheduler. Each site's reference
tracks are read once, by one task, and handed to its camera and sensor tasks (sensors
are not cached: each run synchronises them). As soon as a site's last camera and
sensor are in, the site is published with ``roadsync.sync.write_outputs`` into
``DIR/<site>/``, exactly as a single-site run writes it; ``DIR/city.json`` closes the run.
Dask is imported here only, inside the function that opens the cluster.
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roadsync.city.cache import ResultCache, camera_key
from roadsync.city.manifest import City, SiteLoad, load_city, load_sites
from roadsync.city.summary import write_city_json
from roadsync.city.tasks import (
    load_site_reference,
    peak_rss_mb,
    sync_one_camera,
    sync_one_sensor,
)
from roadsync.errors import RoadsyncError
from roadsync.sync.common import CameraOutcome
from roadsync.sync.config import SyncConfig
from roadsync.sync.pipeline import SiteSync, write_outputs

__all__ = ["CityRun", "SiteRun", "sync_city"]

log = logging.getLogger(__name__)

OnDone = Callable[[str, CameraOutcome, bool], None]  # (site key, outcome, from the cache)


@dataclass
class SiteRun:
    """One site of a city run: what was loaded, synchronised and written."""

    load: SiteLoad
    outcomes: dict[str, CameraOutcome] = field(default_factory=dict)
    cached: set[str] = field(default_factory=set)
    # radars and LiDARs of ``sensors:`` (id -> roadsync.sensors.SensorOutcome)
    sensor_outcomes: dict[str, Any] = field(default_factory=dict)
    result: SiteSync | None = None
    paths: dict[str, Path] | None = None
    error: str | None = None  # why the site as a whole has no outputs


@dataclass
class CityRun:
    """A city run: its sites in manifest order and how it went."""

    city: City
    out: Path
    sites: list[SiteRun]
    seconds: float = 0.0
    workers: int = 0
    scheduler: str | None = None
    computed: int = 0  # cameras synchronised in this run
    cached: int = 0  # cameras taken from the cache
    worker_peak_rss_mb: dict[str, float] = field(default_factory=dict)
    paths: dict[str, Path] = field(default_factory=dict)

    @property
    def cameras(self) -> int:
        return sum(len(s.load.site.cameras) for s in self.sites if s.load.site is not None)

    @property
    def sensors(self) -> int:
        """Radars and LiDARs (``sensors:``) of the sites that could be read."""
        return sum(len(s.load.site.sensors) for s in self.sites if s.load.site is not None)


@contextmanager
def open_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A Dask client: of the scheduler at ``scheduler``, or of a new LocalCluster of
    ``workers`` single-threaded worker processes (default one per core)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise RoadsyncError(
            f"a city manifest runs on Dask distributed, which is not installed ({exc}): "
            "pip install 'roadsync[city]'"
        ) from None
    if scheduler:
        try:
            client = Client(scheduler, timeout="30s")
        except (OSError, TimeoutError) as exc:
            raise RoadsyncError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
        with client:
            yield client
        return
    n = max(1, workers or os.cpu_count() or 1)
    with (
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def _progress(enabled: bool, total: int) -> Any:
    """A rich progress bar over all cameras (or a stand-in that does nothing)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    bar = Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        transient=True,
        disable=not enabled,
    )
    return bar


def _failed(entry_id: str, reason: str, method: str) -> CameraOutcome:
    return CameraOutcome(entry_id, None, {"status": "failed", "reason": reason, "method": method})


class _Run:
    """The bookkeeping of one ``sync_city`` call."""

    def __init__(self, run: CityRun, cfg: SyncConfig, cache: ResultCache | None, **opts: Any):
        self.run, self.cfg, self.cache, self.opts = run, cfg, cache, opts
        self.keys: dict[tuple[int, str], str] = {}

    def take_cached(self, on_done: Callable[[str, CameraOutcome, bool], None]) -> int:
        """Fill in every camera the cache has; returns how many cameras remain."""
        pending = 0
        for srun in self.run.sites:
            site = srun.load.site
            if site is None:
                continue
            for entry in site.cameras:
                key = camera_key(site, entry, self.cfg, self.opts["detector"], self.opts["strict"])
                self.keys[(srun.load.index, entry.id)] = key
                hit = self.cache.get(key) if self.cache is not None else None
                if hit is None:
                    pending += 1
                    continue
                srun.outcomes[entry.id] = hit
                srun.cached.add(entry.id)
                self.run.cached += 1
                on_done(srun.load.key, hit, True)
            pending += len(site.sensors)  # never cached
        return pending

    def site_done(self, srun: SiteRun) -> bool:
        site = srun.load.site
        return (
            site is not None
            and len(srun.outcomes) == len(site.cameras)
            and len(srun.sensor_outcomes) == len(site.sensors)
        )

    def publish(self, srun: SiteRun) -> None:
        """Write a finished site's outputs into DIR/<site>/ (write_outputs)."""
        site = srun.load.site
        assert site is not None
        ordered = {e.id: srun.outcomes[e.id] for e in site.cameras}
        seconds = sum(float(o.fit.get("seconds") or 0.0) for o in ordered.values())
        sensors = {e.id: srun.sensor_outcomes[e.id] for e in site.sensors}
        seconds += sum(float(o.fit.get("seconds") or 0.0) for o in sensors.values())
        result = SiteSync(site.name, self.cfg.method, ordered, seconds, self.run.workers,
                          sensors=sensors)  # fmt: skip
        result.extra["site_file"] = str(srun.load.file)
        result.extra["inputs"] = {k: str(v) for k, v in site.input_paths().items()}
        result.extra["city"] = {
            "name": self.run.city.name,
            "manifest": str(self.run.city.path),
            "seconds": "the sum of the cameras' and sensors' own seconds (one Dask task each)",
            "cached": sorted(srun.cached),
        }
        if self.opts["allow_outside_paths"]:
            result.extra["allow_outside_paths"] = True
        srun.result = result
        try:
            srun.paths = write_outputs(
                result,
                self.run.out / srun.load.key,
                report=self.opts["report"],
                site_file=srun.load.file,
            )
        except RoadsyncError as exc:
            srun.error = f"outputs not written: {exc}"
        except OSError as exc:
            srun.error = f"outputs not written: {exc.strerror or exc} ({exc.filename})"


def _submit(client: Any, state: _Run) -> dict[Any, tuple[SiteRun, str, str]]:
    """One task per site reading its reference tracks (only for sites with cameras or
    sensors left), one task per camera left and per radar or LiDAR; returns each
    future's site, camera or sensor id, and kind ("camera", "radar", "lidar")."""
    futures: dict[Any, tuple[SiteRun, str, str]] = {}
    opts = state.opts
    for srun in state.run.sites:
        site = srun.load.site
        if site is None or state.site_done(srun):
            continue
        ref = client.submit(
            load_site_reference, site, key=f"reference-{srun.load.index}-{uuid.uuid4().hex}"
        )
        for entry in site.cameras:
            if entry.id in srun.outcomes:
                continue
            key = state.keys[(srun.load.index, entry.id)]
            fut = client.submit(
                sync_one_camera,
                site,
                entry,
                ref,
                state.cfg,
                opts["detector"],
                opts["strict"],
                key=f"camera-{key}",
            )
            futures[fut] = (srun, entry.id, "camera")
        for sensor in site.sensors:
            fut = client.submit(
                sync_one_sensor, site, sensor, ref,
                key=f"sensor-{srun.load.index}-{sensor.id}-{uuid.uuid4().hex}",
            )  # fmt: skip
            futures[fut] = (srun, sensor.id, sensor.kind)
    return futures


def _sensor_outcome_of(fut: Any, entry_id: str, kind: str) -> tuple[Any, str | None]:
    """A finished sensor future's outcome (``SensorOutcome``) and, as for a camera, why
    it is not a result of the sensor's inputs where it is not."""
    from roadsync.sensors import SensorOutcome

    try:
        return fut.result(), None
    except RoadsyncError as exc:  # raised by the site's reference task
        reason = f"reference tracks: {exc}"
    except Exception as exc:  # KilledWorker, ...
        log.warning("sensor %s: task failed (%s: %s)", entry_id, type(exc).__name__, exc)
        reason = f"task failed ({type(exc).__name__}: {exc})"
    fit = {"status": "failed", "reason": reason, "reasons": [reason]}
    return SensorOutcome(entry_id, kind, None, fit), reason


def _outcome_of(fut: Any, entry_id: str, method: str) -> tuple[CameraOutcome, str | None]:
    """A finished camera future's outcome and, when it is not a result of the camera's
    inputs (never cached then), why: the site's reference tracks that cannot be read, or
    the cluster (workers that kept dying, a lost scheduler)."""
    try:
        return fut.result(), None
    except RoadsyncError as exc:  # raised by the site's reference task
        reason = f"reference tracks: {exc}"
    except Exception as exc:  # KilledWorker, ...
        log.warning("camera %s: task failed (%s: %s)", entry_id, type(exc).__name__, exc)
        reason = f"task failed ({type(exc).__name__}: {exc})"
    return _failed(entry_id, reason, method), reason


def _run_cluster(
    state: _Run, on_done: OnDone, pending: int, on_sensor: Callable[[str], None]
) -> None:
    from distributed import as_completed

    with open_client(state.opts["workers"], state.opts["scheduler"]) as client:
        state.run.workers = len(client.scheduler_info()["workers"])
        futures = _submit(client, state)
        for fut in as_completed(list(futures)):
            srun, entry_id, kind = futures.pop(fut)
            if kind != "camera":
                sensor, trouble = _sensor_outcome_of(fut, entry_id, kind)
                fut.release()
                if trouble is not None and trouble.startswith("reference tracks"):
                    srun.error = trouble
                srun.sensor_outcomes[entry_id] = sensor
                on_sensor(srun.load.key)
                if state.site_done(srun) and srun.error is None:
                    state.publish(srun)
                continue
            outcome, trouble = _outcome_of(fut, entry_id, state.cfg.method)
            fut.release()
            if trouble is not None and trouble.startswith("reference tracks"):
                srun.error = trouble  # the site as a whole: no outputs, as a single site
            if trouble is None and state.cache is not None:
                state.cache.put(state.keys[(srun.load.index, entry_id)], outcome)
            srun.outcomes[entry_id] = outcome
            state.run.computed += 1
            on_done(srun.load.key, outcome, False)
            if state.site_done(srun) and srun.error is None:
                state.publish(srun)
        state.run.worker_peak_rss_mb = dict(client.run(peak_rss_mb))


def sync_city(
    manifest: str | Path | City,
    out_dir: str | Path,
    cfg: SyncConfig | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    cache: str | Path | bool = True,
    report: bool = False,
    detector: str | None = None,
    strict: bool = False,
    allow_outside_paths: bool = False,
    progress: bool = False,
    on_done: OnDone | None = None,
) -> CityRun:
    """Synchronise every camera of every site of a city manifest on Dask distributed and
    write ``DIR/<site>/`` per site and ``DIR/city.json``.

    ``workers``: processes of the LocalCluster (default one per core); ``scheduler``: the
    address of a running scheduler instead (``tcp://HOST:PORT``; its workers must see the
    site files at the same paths). ``cache``: a folder for per-camera results (True:
    ``DIR/.cache``; False: none). ``on_done(site, outcome, cached)`` after each camera.
    """
    t0 = time.perf_counter()
    city = manifest if isinstance(manifest, City) else load_city(manifest)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = cfg or SyncConfig()
    store = None if cache is False else ResultCache(out / ".cache" if cache is True else cache)
    run = CityRun(
        city, out, [SiteRun(s) for s in load_sites(city, allow_outside_paths=allow_outside_paths)]
    )
    run.scheduler = scheduler
    state = _Run(
        run,
        cfg,
        store,
        workers=workers,
        scheduler=scheduler,
        report=report,
        detector=detector,
        strict=strict,
        allow_outside_paths=allow_outside_paths,
    )
    with _progress(progress, run.cameras + run.sensors) as bar:
        task = bar.add_task("synchronising the city's cameras", total=run.cameras + run.sensors)

        def done(site_key: str, outcome: CameraOutcome, cached: bool) -> None:
            bar.advance(task)
            if on_done is not None:
                on_done(site_key, outcome, cached)

        pending = state.take_cached(done)
        for srun in run.sites:  # sites whose cameras all came from the cache
            if state.site_done(srun):
                state.publish(srun)
        if pending:
            _run_cluster(state, done, pending, lambda _site: bar.advance(task))
    run.seconds = time.perf_counter() - t0
    run.paths["city"] = write_city_json(run)
    return run
