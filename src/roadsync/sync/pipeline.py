"""PST: every camera of a site synchronised independently and in parallel.

``sync_site`` reads the reference tracks once, then runs one worker per camera (a
process pool, ``jobs`` workers). A camera that fails is reported with ``status: failed``
and its reason; the others go on. ``write_outputs`` builds a whole run (cameras.json,
metrics.json, the per-camera diagnostics, the report) in a staging folder and publishes
it in one atomic step, only once everything has been computed and written.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import pandas as pd

from roadsync.errors import InputError, OutputError, RoadsyncError
from roadsync.io.atomic import write_error
from roadsync.io.cameras_json import write_cameras_json, write_json_atomic
from roadsync.io.names import file_stem
from roadsync.io.outputs import OutputFolder
from roadsync.io.site import CameraEntry, Site
from roadsync.io.tracks import CameraTracks, read_camera_track_file, read_reference_tracks
from roadsync.sync.common import CameraOutcome, StartEstimate, camera_from
from roadsync.sync.config import SyncConfig

__all__ = [
    "SiteSync",
    "geometric_starts",
    "load_reference",
    "sync_camera",
    "sync_site",
    "traffic_start",
    "write_outputs",
]

T = TypeVar("T")

log = logging.getLogger(__name__)


@dataclass
class SiteSync:
    """The result of synchronising a whole site."""

    site: str
    method: str
    outcomes: dict[str, CameraOutcome]
    seconds: float
    jobs: int
    extra: dict[str, Any] = field(default_factory=dict)
    # radars and LiDARs of ``sensors:`` (id -> roadsync.sensors.SensorOutcome)
    sensors: dict[str, Any] = field(default_factory=dict)

    def any_usable(self) -> bool:
        """Whether some camera or sensor was synchronised (``ok`` or ``degraded``)."""
        outcomes = [*self.outcomes.values(), *self.sensors.values()]
        return any(o.status != "failed" for o in outcomes)


def load_reference(site: Site) -> pd.DataFrame:
    """All reference tracks of a site in one table (track ids prefixed by sensor id when
    there are several sensors); a radar entry that ``reports: surface`` with its points
    moved to the vehicles' footprint centres (reference_kind.surface_tracks_to_centres)."""
    frames = []
    for ref in site.reference:
        # a probe log may lack heading and speed: taken from its trace (io.trace)
        motion = "trace" if ref.kind == "gnss" else "required"
        df = read_reference_tracks(site.path(ref.tracks), motion=motion)
        if ref.reports == "surface":  # a radar's reflections, moved to the centres
            from roadsync.sync.reference_kind import surface_tracks_to_centres

            assert ref.lat is not None and ref.lon is not None  # the site model requires them
            df = surface_tracks_to_centres(df, ref.lat, ref.lon)
        if len(site.reference) > 1:
            df["track_id"] = ref.id + ":" + df["track_id"]
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def load_camera_tracks(
    site: Site, entry: CameraEntry, detector: str | None = None, strict: bool = False
) -> CameraTracks:
    """The camera's tracks, from its track file or by detecting and tracking its video;
    degenerate rows (empty boxes, boxes wholly outside the site file's image) dropped and
    counted up to 1 % of the rows, refused above that or with ``strict``."""
    size = (entry.width, entry.height)
    if entry.tracks is not None:
        path = site.path(entry.tracks)
        return read_camera_track_file(
            path, fps=entry.fps, start_time=entry.start_time, image_size=size, strict=strict
        )
    assert entry.video is not None  # the site model guarantees tracks or video
    if detector is None:
        raise InputError(
            "the camera has only 'video'; tracking it needs a detector model "
            "(--detector MODEL.onnx)",
            file=str(site.path(entry.video)),
        )
    from roadsync.io.tracks import validate_camera_table
    from roadsync.video import track_video

    df = track_video(
        site.path(entry.video), detector, fps=entry.fps, start_time=entry.start_time or 0.0
    )
    return validate_camera_table(df, str(site.path(entry.video)), image_size=size, strict=strict)


def _network_start(site: Site, entry: CameraEntry) -> dict[str, float] | None:
    """Calibration-network start values for a camera with an image and no initial values."""
    init = entry.initial
    if entry.image is None or (
        init.pitch_deg is not None and (init.vfov_deg is not None or init.focal_px is not None)
    ):
        return None
    try:
        from roadsync.calib import estimate_from_image
    except ImportError:
        log.info("camera %s: roadsync[calib] not installed; no network start values", entry.id)
        return None
    path = site.path(entry.image)
    try:
        est = estimate_from_image(path)
    except ImportError as exc:
        log.info("camera %s: no network start values (%s)", entry.id, exc)
        return None
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot use the camera's image: {exc}", file=str(path)) from None
    return {"pitch_deg": est.pitch_deg, "roll_deg": est.roll_deg, "vfov_deg": est.vfov_deg}


def network_starts(site: Site) -> dict[str, dict[str, float] | RoadsyncError]:
    """Network start values of every camera that needs them, computed here, in the parent
    process: the model is loaded once and torch never runs in a forked worker."""
    return _each_camera(site, site.cameras, _network_start)


def _each_camera(
    site: Site, entries: list[CameraEntry], start: Callable[[Site, CameraEntry], T | None]
) -> dict[str, T | RoadsyncError]:
    """``start`` of each camera: its value, or the input error it raised (the camera
    then fails with it); cameras it gives nothing for are left out."""
    out: dict[str, T | RoadsyncError] = {}
    for entry in entries:
        try:
            value = start(site, entry)
        except RoadsyncError as exc:
            out[entry.id] = exc
            continue
        if value is not None:
            out[entry.id] = value
    return out


def _geometric_start(site: Site, entry: CameraEntry) -> StartEstimate | None:
    """Single-image geometric start values (pitch, roll, vfov with sigmas from the
    frame's line segments: ``roadsync.calib.geometric``) of a camera with an ``image:``;
    None when the module is not there or the image says nothing."""
    if entry.image is None:
        return None
    try:  # the hook: the estimator lives in roadsync.calib.geometric (needs OpenCV)
        from roadsync.calib.geometric import estimate_geometric
    except ImportError as exc:
        log.info("camera %s: no geometric start values (%s)", entry.id, exc)
        return None
    k = entry.intrinsics
    path = site.path(entry.image)
    try:
        est = estimate_geometric(
            path,
            principal_point_px=(k.cx, k.cy) if k is not None else None,
            focal_px=k.fy if k is not None else None,
        )
    except ImportError as exc:
        log.info("camera %s: no geometric start values (%s)", entry.id, exc)
        return None
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot use the camera's image: {exc}", file=str(path)) from None
    return _geometric_estimate(est)


def _geometric_estimate(est: Any) -> StartEstimate | None:
    """A ``GeometricEstimate`` as start values: the angles it determined, with sigmas
    (the field of view only where it estimated the focal length itself)."""
    if getattr(est, "status", "ok") != "ok":
        return None
    values, sigma = {}, {}
    for name, sd_name in (("pitch_deg", "pitch_sigma_deg"), ("roll_deg", "roll_sigma_deg")):
        value, sd = getattr(est, name, None), getattr(est, sd_name, None)
        if value is not None and sd is not None:
            values[name], sigma[name] = float(value), float(sd)
    if getattr(est, "focal_status", "") == "estimated" and est.vfov_deg is not None:
        if est.vfov_sigma_deg is not None:
            values["vfov_deg"], sigma["vfov_deg"] = float(est.vfov_deg), float(est.vfov_sigma_deg)
    if not values:
        return None
    return StartEstimate("geometric", values, sigma, {"focal_status": est.focal_status})


def geometric_starts(
    site: Site, cfg: SyncConfig | None = None
) -> dict[str, StartEstimate | RoadsyncError]:
    """Geometric start values of every camera with an ``image:`` (in the parent process,
    as ``network_starts``)."""
    cfg = cfg or SyncConfig()
    if "geometric" not in cfg.start_sources or cfg.method != "roadsync":
        return {}  # the paper's method has no use for them
    return _each_camera(site, [e for e in site.cameras if leaves_open(e)], _geometric_start)


def traffic_start(entry: CameraEntry, tracks: pd.DataFrame) -> StartEstimate | None:
    """Start values from the camera's own traffic (``roadsync.calib.traffic``): pitch,
    roll, field of view and height with bootstrap sigmas, those it determined; None
    when it determines none. A lab calibration's K and lens are used."""
    from roadsync.calib.traffic import estimate_from_tracks

    k = entry.intrinsics
    focal, pp, ideal = None, None, None
    if k is not None:
        lens = camera_from(entry, 40.0, 0.0, 10.0, 0.0, 8.0)
        aspect = k.fx / k.fy

        def ideal(uv: Any) -> Any:  # undistorted, in square pixels of focal fy
            out = lens.ideal_pixels(uv).copy()
            out[..., 0] = k.cx + (out[..., 0] - k.cx) / aspect
            return out

        focal, pp = k.fy, (k.cx, k.cy)
    est = estimate_from_tracks(
        tracks, entry.width, entry.height, focal_px=focal, principal_point=pp, ideal=ideal
    )
    values = est.values()
    if k is not None:
        values.pop("vfov_deg", None)  # the lab's, not ours
    sigma = {n: est.sigma[n] for n in values if n in est.sigma}
    values = {n: v for n, v in values.items() if n in sigma}
    return StartEstimate("traffic", values, sigma, est.as_dict())


def leaves_open(entry: CameraEntry) -> bool:
    """Whether the site file leaves one of the values a start estimate gives (pitch,
    roll, height, the field of view where no lab calibration fixes it) unset: only then
    are the traffic and geometric estimates computed (they cost 0.3-3 s a camera and a
    site value wins over them)."""
    init = entry.initial
    fov_open = entry.intrinsics is None and init.vfov_deg is None and init.focal_px is None
    return fov_open or None in (init.pitch_deg, init.roll_deg, init.height_m)


def _traffic_or_none(entry: CameraEntry, tracks: pd.DataFrame, cfg: SyncConfig) -> list:
    if "traffic" not in cfg.start_sources or cfg.method != "roadsync":
        return []
    if not leaves_open(entry):
        return []
    try:
        est = traffic_start(entry, tracks)
    except Exception:  # a start value is a help: its failure must not fail the camera
        log.exception("camera %s: traffic start values failed", entry.id)
        return []
    return [est] if est is not None else []


_LIMITS: list[object] = []


def one_thread_each() -> None:
    """A pool worker's BLAS/OpenMP to one thread: the workers already share the cores
    (measured on the default scene, 2 cores: jobs=2 took 8.6 s with each worker's BLAS on
    every core, 2.9 s with one thread each; jobs=1 took 5.5-7.5 s)."""
    from threadpoolctl import threadpool_limits

    _LIMITS.append(threadpool_limits(limits=1))  # kept: the limit holds for the process


def sync_camera(
    site: Site,
    entry: CameraEntry,
    ref: pd.DataFrame,
    cfg: SyncConfig,
    detector: str | None = None,
    network: dict[str, float] | RoadsyncError | None = None,
    strict: bool = False,
    geometric: StartEstimate | RoadsyncError | None = None,
) -> CameraOutcome:
    """Synchronise one camera; any roadsync error becomes a failed outcome.

    ``network``: start values from the calibration network (see ``network_starts``), or
    the error that computing them raised; ``geometric`` the same of the single-image
    geometric estimate (``geometric_starts``). The start values from the camera's own
    traffic are computed here (``traffic_start``). ``strict``: refuse any degenerate
    row. The outcome's fit carries ``input_rows`` (rows read, degenerate rows dropped
    per reason).
    """
    t0 = time.perf_counter()
    rows: dict[str, Any] = {}
    try:
        if isinstance(network, RoadsyncError):
            raise network
        if isinstance(geometric, RoadsyncError):
            raise geometric
        read = load_camera_tracks(site, entry, detector, strict)
        rows = {"read": read.rows_read, "dropped": read.dropped}
        cam = read.tracks
        _check_time_overlap(site, entry, cam, ref, cfg)
        # a reference other than a LiDAR (probe GNSS, radar): its tracks on the method's
        # time grid and the configuration scaled to its rate and noise
        from roadsync.sync.reference_kind import for_reference

        ref, cfg, _ = for_reference(site, ref, cfg)
        if cfg.method == "paper":
            from roadsync.sync.paper_method import sync_camera_paper

            outcome = sync_camera_paper(entry, cam, ref, cfg, network)
        else:
            from roadsync.sync.roadsync_method import sync_camera_roadsync

            estimates = [*_traffic_or_none(entry, cam, cfg), *([geometric] if geometric else [])]
            outcome = sync_camera_roadsync(entry, cam, ref, cfg, network, tuple(estimates))
        outcome.fit["input_rows"] = rows
        return outcome
    except RoadsyncError as exc:
        log.warning("camera %s failed: %s", entry.id, exc)
        reason = str(exc)
    except Exception as exc:  # one camera's bug or odd input must not stop the others
        log.exception("camera %s failed", entry.id)
        reason = f"internal error while synchronising ({type(exc).__name__}: {exc})"
    return CameraOutcome(
        entry.id,
        None,
        {
            "status": "failed",
            "reason": reason,
            "method": cfg.method,
            "seconds": time.perf_counter() - t0,
            **({"input_rows": rows} if rows else {}),
        },
    )


def _check_time_overlap(
    site: Site, entry: CameraEntry, cam: pd.DataFrame, ref: pd.DataFrame, cfg: SyncConfig
) -> None:
    """Refuse a camera whose tracks do not overlap the reference tracks in time, even
    with the largest clock offset the fit may find."""
    if cam.empty or ref.empty:
        return
    t_cam = cam["timestamp"].to_numpy(float)
    t_ref = ref["timestamp"].to_numpy(float)
    lo, hi = cfg.bounds.time_offset_s
    c0, c1, r0, r1 = t_cam.min(), t_cam.max(), t_ref.min(), t_ref.max()
    # site time = camera time - offset: some offset in [lo, hi] overlaps the reference
    # as long as c1 - lo >= r0 and c0 - hi <= r1
    if c1 - lo < r0 or c0 - hi > r1:
        source = entry.tracks or entry.video or entry.id
        refs = ", ".join(str(r.tracks) for r in site.reference)
        raise InputError(
            f"no overlap in time with the reference tracks ({refs}: {r0:.3f} to {r1:.3f} s; "
            f"this camera: {c0:.3f} to {c1:.3f} s, clock offset allowed {lo:g} to {hi:g} s)",
            file=str(source),
            column="timestamp",
        )


def sync_site(
    site: Site,
    cfg: SyncConfig | None = None,
    *,
    jobs: int | None = None,
    detector: str | None = None,
    on_done: Callable[[CameraOutcome], None] | None = None,
    strict: bool = False,
) -> SiteSync:
    """Synchronise every camera of ``site`` in parallel (``jobs`` processes; default one
    per core, at most one per camera). ``strict``: refuse any degenerate camera row."""
    cfg = cfg or SyncConfig()
    t0 = time.perf_counter()
    ref = load_reference(site)
    nets = network_starts(site) if "network" in cfg.start_sources else {}
    geos = geometric_starts(site, cfg)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(site.cameras)))
    outcomes: dict[str, CameraOutcome] = {}
    if jobs == 1:
        for entry in site.cameras:
            outcomes[entry.id] = sync_camera(
                site, entry, ref, cfg, detector, nets.get(entry.id), strict, geos.get(entry.id)
            )
            if on_done:
                on_done(outcomes[entry.id])
    else:
        with ProcessPoolExecutor(max_workers=jobs, initializer=one_thread_each) as pool:
            futures = {
                pool.submit(
                    sync_camera,
                    site,
                    e,
                    ref,
                    cfg,
                    detector,
                    nets.get(e.id),
                    strict,
                    geos.get(e.id),
                ): e.id
                for e in site.cameras
            }
            for fut in as_completed(futures):
                out = fut.result()
                outcomes[out.camera_id] = out
                if on_done:
                    on_done(out)
    ordered = {e.id: outcomes[e.id] for e in site.cameras}
    sensors: dict[str, Any] = {}
    if site.sensors:  # radars and LiDARs that are not georeferenced (roadsync.sensors)
        from roadsync.sensors import sync_sensors

        sensors = sync_sensors(site, ref)
    return SiteSync(site.name, cfg.method, ordered, time.perf_counter() - t0, jobs, sensors=sensors)


def metrics_of(result: SiteSync) -> dict[str, Any]:
    """The per-camera figures written to metrics.json."""
    cams = {}
    for cid, out in result.outcomes.items():
        f = out.fit
        cams[cid] = {
            k: f.get(k)
            for k in (
                "status",
                "reason",
                "reasons",
                "method",
                "matched_tracks",
                "points",
                "before",
                "after",
                "iterations",
                "seconds",
                "time_offset_s",
                "uncertainty",
                "input_rows",
            )
            if k in f
        }
    statuses = [o.status for o in result.outcomes.values()]
    return {
        "site": result.site,
        "method": result.method,
        "seconds": result.seconds,
        "jobs": result.jobs,
        "cameras": cams,
        "summary": {s: statuses.count(s) for s in ("ok", "degraded", "failed")},
        **_sensor_metrics(result),
        **result.extra,
    }


def _sensor_metrics(result: SiteSync) -> dict[str, Any]:
    """metrics.json's ``sensors`` (per sensor its fit's figures) and their summary."""
    if not result.sensors:
        return {}
    keys = ("status", "reason", "reasons", "matched_vehicles", "rows", "robust_sigma",
            "sigma", "shift_m", "seconds", "input_rows")  # fmt: skip
    statuses = [o.status for o in result.sensors.values()]
    return {
        "sensors": {
            sid: {"kind": o.kind, **{k: o.fit[k] for k in keys if k in o.fit}}
            for sid, o in result.sensors.items()
        },
        "sensor_summary": {s: statuses.count(s) for s in ("ok", "degraded", "failed")},
    }


def _previous_cameras(run: Path | None) -> dict[str, Any]:
    """The published run's cameras.json as plain JSON ({} when there is none or it cannot
    be read: a history is then not kept, with a warning)."""
    if run is None or not (run / "cameras.json").is_file():
        return {}
    try:
        data = json.loads((run / "cameras.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        log.warning("previous run %s: cameras.json unreadable (%s); no history kept", run, exc)
        return {}
    return data if isinstance(data, dict) else {}


def history_of(
    result: SiteSync, usable: set[str], previous: Path | None, run_id: str
) -> dict[str, list[dict[str, Any]]]:
    """cameras.json's ``history``: for every camera that failed in this run, its last good
    calibration (from the previous run's ``cameras``, or carried over from its
    ``history``), marked ``from_run`` and ``kept_because``. A camera synchronised again
    keeps only history that roadsync did not put there for this reason."""
    prev = _previous_cameras(previous)
    cams, hist = (v if isinstance(v := prev.get(k), dict) else {} for k in ("cameras", "history"))
    out: dict[str, list[dict[str, Any]]] = {}
    for cid, outcome in result.outcomes.items():
        earlier = [h for h in hist.get(cid) or [] if isinstance(h, dict)]
        if cid in usable:
            kept = [h for h in earlier if "from_run" not in h]
        else:
            kept = earlier
            old = cams.get(cid)
            if isinstance(old, dict) and previous is not None:
                reason = outcome.fit.get("reason") or "; ".join(outcome.fit.get("reasons", []))
                entry = {
                    **old,
                    "valid_from": old.get("valid_from"),
                    "valid_to": None,
                    "from_run": previous.name,
                    "kept_because": f"the camera failed in run {run_id}: {reason}",
                }
                kept = [entry, *(h for h in earlier if h.get("from_run") != previous.name)]
        if kept:
            out[cid] = kept
    return out


def _write_run(
    result: SiteSync, stage: Path, previous: Path | None, run_id: str
) -> dict[str, Path]:
    """cameras.json, metrics.json and diagnostics/ of a run, into ``stage``."""
    usable = {
        cid: o.camera
        for cid, o in result.outcomes.items()
        if o.camera is not None and o.status != "failed"
    }
    history = history_of(result, set(usable), previous, run_id)
    failed = {
        cid: {**o.fit, **({"earlier_calibration": "history"} if cid in history else {})}
        for cid, o in result.outcomes.items()
        if cid not in usable
    }
    names: dict[str, Path] = {}
    for cid, o in result.outcomes.items():
        rel = Path("diagnostics") / f"{file_stem(cid)}.json"
        write_json_atomic(stage / rel, {"camera": cid, "fit": o.fit, **o.diagnostics}, compact=True)
        names[f"diagnostics/{cid}"] = rel
    metrics = metrics_of(result)
    metrics["run"] = run_id
    metrics["previous_run"] = previous.name if previous is not None else None
    write_json_atomic(stage / "metrics.json", metrics)
    names["metrics"] = Path("metrics.json")
    write_cameras_json(stage / "cameras.json", result.site, usable, failed, history)  # type: ignore[arg-type]
    names["cameras"] = Path("cameras.json")
    if result.sensors:  # the contract's sensors.json, in the same run
        from roadsync.sensors import write_sensors_json

        write_sensors_json(stage / "sensors.json", result.site, result.sensors)
        names["sensors"] = Path("sensors.json")
    return names


def _staging_error(exc: OSError, stage: Path, out: Path) -> OutputError:
    """A write error in the staging folder, naming the output's place in ``out``."""
    name = Path(str(exc.filename)) if exc.filename else out
    try:
        name = out / name.relative_to(stage)
    except ValueError:
        name = out if str(name).startswith(str(stage)) else name
    return write_error(exc, name, f"the previous run in {out} is kept")


def write_outputs(
    result: SiteSync,
    out_dir: str | Path | OutputFolder,
    *,
    report: bool = False,
    site_file: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Path]:
    """Write a run (cameras.json, metrics.json, diagnostics/<camera>.json and, with
    ``report``, report.html and report/) and publish it in one step.

    The run is built in a staging folder and published by switching ``DIR/current`` to
    it (see :mod:`roadsync.io.outputs`): any failure, a full disk included, leaves the
    previous run in place. Cameras whose fit failed go under cameras.json's ``failed``
    key, never under ``cameras``; their last good calibration under ``history``. A run
    that synchronised no camera is not published over an earlier run: it is kept as
    ``DIR/rejected`` (the returned paths then point there, under the key ``rejected``).
    Returns the outputs' paths under ``DIR`` and ``run`` (the run's own folder).
    """
    folder = out_dir if isinstance(out_dir, OutputFolder) else OutputFolder(out_dir)
    held = folder.held
    if not held:
        folder.acquire()
    try:
        previous = folder.current_run()
        stage = folder.stage()
        run_id = stage.name.removeprefix(".staging-")
        try:
            names = _write_run(result, stage, previous, run_id)
            if report:
                from roadsync.report import build_report

                build_report(stage, site_file, progress=progress)
                names["report"] = Path("report.html")
        except OSError as exc:  # a full disk, ...: named as the output it was writing
            folder.discard(stage)
            raise _staging_error(exc, stage, folder.path) from None
        except OutputError as exc:  # the same, from an atomic writer: never the stage's name
            folder.discard(stage)
            raise OutputError(str(exc).replace(str(stage), str(folder.path))) from None
        except BaseException:
            folder.discard(stage)
            raise
        any_usable = any(
            o.camera is not None and o.status != "failed" for o in result.outcomes.values()
        ) or any(o.status != "failed" for o in result.sensors.values())
        run = folder.publish(stage, make_current=any_usable or previous is None)
    finally:
        if not held:
            folder.release()
    base = folder.path if folder.current_run() == run else run
    paths = {key: base / rel for key, rel in names.items()}
    paths["run"] = run
    if base == run:
        paths["rejected"] = run
    return paths
