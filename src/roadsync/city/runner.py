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

A run that is interrupted (KeyboardInterrupt, a lost scheduler, any other exception)
still writes ``DIR/city.json``: what finished, every camera and sensor it did not reach
``not run``, ``complete: false`` (``roadsync.city.summary``). A site is only ever
published whole, so ``DIR/<site>/`` of a site the run did not finish keeps what an earlier
run published there. Cameras finished before the interruption are in the cache, so the
rerun does only the others. A lost scheduler (its futures cancelled) is an interruption,
never a failure of the cameras: their sites are not published with cameras failed for
the cluster's sake, and ``sync_city`` raises :class:`CityInterrupted` once city.json is
written.

Memory: the LocalCluster's workers run without Dask's statistical profiler
(``WORKER_CONFIG``). Left on (Dask's default), it samples each worker's stacks every 10
ms and keeps one tree of them per second of run time, up to an hour of them: a worker's
memory then grows with the run's length, so with the number of cameras. Measured with
one worker on the same city of 25 sites (100 cameras, a machine loaded 12-fold, 900 s a
run): with the profiler a worker grew from 228 MB after its first camera to 385 MB at
the end, without it 205 to 209 MB (217 at most); ``benchmarks/bench_city.py
--dask-defaults`` records both. Results do not pile up: each future is released as soon
as its outcome is read (a pickled outcome is about 50 kB, held by the client until the
run ends), a site's reference tracks as soon as its last camera is done. The workers of
an existing scheduler are the user's to configure
(``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` when starting them).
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

__all__ = ["CityInterrupted", "CityRun", "SiteRun", "sync_city"]

log = logging.getLogger(__name__)

# Dask settings of the LocalCluster's workers (see the module's docstring: the profiler's
# history grew a worker's memory with the run's length, so with the number of cameras)
WORKER_CONFIG: dict[str, Any] = {"distributed.worker.profile.enabled": False}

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
    interrupted: str | None = None  # why the run stopped before its end (None: it did not)

    @property
    def cameras(self) -> int:
        return sum(len(s.load.site.cameras) for s in self.sites if s.load.site is not None)

    @property
    def sensors(self) -> int:
        """Radars and LiDARs (``sensors:``) of the sites that could be read."""
        return sum(len(s.load.site.sensors) for s in self.sites if s.load.site is not None)


class CityInterrupted(RoadsyncError):
    """The run stopped before its end (the scheduler was lost): ``DIR/city.json`` lists
    what finished (``run``); a rerun does only the rest."""

    def __init__(self, message: str, run: CityRun) -> None:
        super().__init__(message)
        self.run = run


class _Lost(Exception):
    """A future was cancelled under the run: the scheduler is gone (or cancelled it)."""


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
    import dask

    n = max(1, workers or os.cpu_count() or 1)
    with dask.config.set(WORKER_CONFIG):  # read by the nannies as they spawn the workers
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
    with cluster, Client(cluster) as client:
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
        self.t0 = time.perf_counter()

    def close(self) -> Path:
        """Write DIR/city.json (once) of what the run did, finished or not."""
        if "city" not in self.run.paths:
            self.run.seconds = time.perf_counter() - self.t0
            self.run.paths["city"] = write_city_json(self.run)
        return self.run.paths["city"]

    def interrupt(self, exc: BaseException) -> None:
        """The run stops on ``exc``: city.json of what finished (best effort: the
        exception that stopped the run is the one the caller gets)."""
        if self.run.interrupted is None:
            what = "interrupted" if isinstance(exc, KeyboardInterrupt) else "stopped by an error"
            self.run.interrupted = f"{what} ({type(exc).__name__}{f': {exc}' if str(exc) else ''})"
        try:
            self.close()
        except Exception as err:  # the disk full, ...: the run's own exception goes on
            log.error("city.json of the interrupted run not written: %s", err)

    def take_cached(self, on_done: Callable[[str, CameraOutcome, bool], None]) -> int:
        """Fill in every camera the cache has; returns how many cameras remain."""
        pending = 0
        for srun in self.run.sites:
            site = srun.load.site
            if site is None:
                continue
            for entry in site.cameras:
                if self.cache is None:  # no cache: the inputs and code are not hashed
                    key = f"{srun.load.index}-{entry.id}-{uuid.uuid4().hex}"
                else:
                    opts = (self.opts["detector"], self.opts["strict"])
                    key = camera_key(site, entry, self.cfg, *opts)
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


def _cancelled(fut: Any) -> str | None:
    """Why a finished future was cancelled (the scheduler lost, ...), or None."""
    from concurrent.futures import CancelledError

    if not fut.cancelled():
        return None
    try:
        fut.result()
    except CancelledError as exc:
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    except Exception:
        pass
    return "cancelled"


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
    with open_client(state.opts["workers"], state.opts["scheduler"]) as client:
        state.run.workers = len(client.scheduler_info()["workers"])
        futures = _submit(client, state)
        try:
            _collect(state, futures, on_done, on_sensor)
        except _Lost as exc:
            state.run.interrupted = f"lost the Dask scheduler ({exc})"
        except BaseException as exc:  # written before the cluster shuts down (seconds)
            state.interrupt(exc)
            raise
        finally:
            futures.clear()  # released: the cluster forgets what is left
        try:
            state.run.worker_peak_rss_mb = dict(client.run(peak_rss_mb))
        except (OSError, TimeoutError) as exc:  # the scheduler is gone
            log.warning("worker memory not read (%s: %s)", type(exc).__name__, exc)


def _collect(
    state: _Run,
    futures: dict[Any, tuple[SiteRun, str, str]],
    on_done: OnDone,
    on_sensor: Callable[[str], None],
) -> None:
    """Take each future's result as it completes (and release it), publish each site
    when its last camera and sensor are in; raise ``_Lost`` at a cancelled future."""
    from distributed import as_completed

    for fut in as_completed(list(futures)):
        srun, entry_id, kind = futures.pop(fut)
        lost = _cancelled(fut)
        if lost is not None:
            raise _Lost(lost)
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
    state.t0 = t0
    try:
        with _progress(progress, run.cameras + run.sensors) as bar:
            total = run.cameras + run.sensors
            task = bar.add_task("synchronising the city's cameras", total=total)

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
    except RoadsyncError as exc:  # no Dask, an unreachable scheduler, ...
        if any(s.outcomes or s.sensor_outcomes for s in run.sites):
            state.interrupt(exc)  # else nothing was done: city.json is left as it was
        raise
    except BaseException as exc:  # KeyboardInterrupt, ...: city.json of what finished
        state.interrupt(exc)
        raise
    path = state.close()
    if run.interrupted is not None:
        again = "what finished is taken from the cache" if store else "without the cache"
        raise CityInterrupted(
            f"{run.interrupted}: {path} lists what finished; run it again to do the rest ({again})",
            run,
        )
    return run
