"""PST: every camera of a site synchronised independently and in parallel.

``sync_site`` reads the reference tracks once, then runs one worker per camera (a
process pool, ``jobs`` workers). A camera that fails is reported with ``status: failed``
and its reason; the others go on. ``write_outputs`` writes cameras.json, metrics.json and
the per-camera diagnostics atomically, only once everything has been computed.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from roadsync.errors import InputError, RoadsyncError
from roadsync.io.cameras_json import write_cameras_json, write_json_atomic
from roadsync.io.names import file_stem
from roadsync.io.site import CameraEntry, Site
from roadsync.io.tracks import read_camera_tracks, read_reference_tracks
from roadsync.sync.common import CameraOutcome
from roadsync.sync.config import SyncConfig

__all__ = ["SiteSync", "load_reference", "sync_camera", "sync_site", "write_outputs"]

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


def load_reference(site: Site) -> pd.DataFrame:
    """All reference tracks of a site in one table (track ids prefixed by sensor id when
    there are several sensors)."""
    frames = []
    for ref in site.reference:
        df = read_reference_tracks(site.path(ref.tracks))
        if len(site.reference) > 1:
            df["track_id"] = ref.id + ":" + df["track_id"]
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def load_camera_tracks(site: Site, entry: CameraEntry, detector: str | None = None) -> pd.DataFrame:
    """The camera's tracks: from its track file, or by detecting and tracking its video."""
    if entry.tracks is not None:
        path = site.path(entry.tracks)
        df = read_camera_tracks(path, fps=entry.fps, start_time=entry.start_time)
        _check_in_image(df, entry, str(path))
        return df
    assert entry.video is not None  # the site model guarantees tracks or video
    if detector is None:
        raise InputError(
            "the camera has only 'video'; tracking it needs a detector model "
            "(--detector MODEL.onnx)",
            file=str(site.path(entry.video)),
        )
    from roadsync.io.tracks import validate_camera_tracks
    from roadsync.video import track_video

    df = track_video(
        site.path(entry.video), detector, fps=entry.fps, start_time=entry.start_time or 0.0
    )
    return validate_camera_tracks(df, str(site.path(entry.video)))


def _check_in_image(df: pd.DataFrame, entry: CameraEntry, file: str) -> None:
    """Refuse a box that lies wholly outside the image the site file describes (a box
    partly outside is a vehicle cut by the border, and fine)."""
    if df.empty:
        return
    outside = (
        (df["x2"].to_numpy() <= 0)
        | (df["y2"].to_numpy() <= 0)
        | (df["x1"].to_numpy() >= entry.width)
        | (df["y1"].to_numpy() >= entry.height)
    )
    if outside.any():
        i = int(outside.argmax())
        row = df.iloc[i]
        raise InputError(
            f"box ({row['x1']:g}, {row['y1']:g}, {row['x2']:g}, {row['y2']:g}) lies wholly "
            f"outside the {entry.width}x{entry.height} image of the site file (pixels "
            "expected; are width and height right?)",
            file=file,
            row=int(row["row"]) if "row" in df.columns else i + 1,
            column="x1",
        )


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
    out: dict[str, dict[str, float] | RoadsyncError] = {}
    for entry in site.cameras:
        try:
            value = _network_start(site, entry)
        except RoadsyncError as exc:
            out[entry.id] = exc
            continue
        if value is not None:
            out[entry.id] = value
    return out


def sync_camera(
    site: Site,
    entry: CameraEntry,
    ref: pd.DataFrame,
    cfg: SyncConfig,
    detector: str | None = None,
    network: dict[str, float] | RoadsyncError | None = None,
) -> CameraOutcome:
    """Synchronise one camera; any roadsync error becomes a failed outcome.

    ``network``: start values from the calibration network (see ``network_starts``), or
    the error that computing them raised.
    """
    t0 = time.perf_counter()
    try:
        if isinstance(network, RoadsyncError):
            raise network
        cam = load_camera_tracks(site, entry, detector)
        _check_time_overlap(site, entry, cam, ref, cfg)
        if cfg.method == "paper":
            from roadsync.sync.paper_method import sync_camera_paper

            return sync_camera_paper(entry, cam, ref, cfg, network)
        from roadsync.sync.roadsync_method import sync_camera_roadsync

        return sync_camera_roadsync(entry, cam, ref, cfg, network)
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
    if c1 - hi < r0 or c0 - lo > r1:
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
) -> SiteSync:
    """Synchronise every camera of ``site`` in parallel (``jobs`` processes; default one
    per core, at most one per camera)."""
    cfg = cfg or SyncConfig()
    t0 = time.perf_counter()
    ref = load_reference(site)
    nets = network_starts(site)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(site.cameras)))
    outcomes: dict[str, CameraOutcome] = {}
    if jobs == 1:
        for entry in site.cameras:
            outcomes[entry.id] = sync_camera(site, entry, ref, cfg, detector, nets.get(entry.id))
            if on_done:
                on_done(outcomes[entry.id])
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {
                pool.submit(sync_camera, site, e, ref, cfg, detector, nets.get(e.id)): e.id
                for e in site.cameras
            }
            for fut in as_completed(futures):
                out = fut.result()
                outcomes[out.camera_id] = out
                if on_done:
                    on_done(out)
    ordered = {e.id: outcomes[e.id] for e in site.cameras}
    return SiteSync(site.name, cfg.method, ordered, time.perf_counter() - t0, jobs)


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
        **result.extra,
    }


def write_outputs(result: SiteSync, out_dir: str | Path) -> dict[str, Path]:
    """Write cameras.json, metrics.json and diagnostics/<camera>.json into ``out_dir``.

    Everything is written into a staging folder first and moved into place only once all
    of it is written, so a failure leaves ``out_dir`` as it was. Cameras whose fit failed
    go under cameras.json's ``failed`` key, never under ``cameras``.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("the output folder is a file", file=str(out))
    usable = {
        cid: o.camera
        for cid, o in result.outcomes.items()
        if o.camera is not None and o.status != "failed"
    }
    failed = {cid: o.fit for cid, o in result.outcomes.items() if cid not in usable}
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".roadsync-", dir=out))
    try:
        names: dict[str, Path] = {}
        for cid, o in result.outcomes.items():
            rel = Path("diagnostics") / f"{file_stem(cid)}.json"
            write_json_atomic(stage / rel, {"camera": cid, "fit": o.fit, **o.diagnostics})
            names[f"diagnostics/{cid}"] = rel
        write_json_atomic(stage / "metrics.json", metrics_of(result))
        names["metrics"] = Path("metrics.json")
        write_cameras_json(stage / "cameras.json", result.site, usable, failed)  # type: ignore[arg-type]
        names["cameras"] = Path("cameras.json")
        for rel in names.values():  # each a rename within one file system
            target = out / rel
            if target.is_dir():
                raise InputError("an output file's place is taken by a folder", file=str(target))
        old = out / "diagnostics"
        if old.is_dir():  # diagnostics of cameras no longer in the site would mislead
            keep = {rel.name for rel in names.values()}
            for f in old.glob("*.json"):
                if f.name not in keep:
                    f.unlink()
        for rel in names.values():
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / rel, out / rel)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return {key: out / rel for key, rel in names.items()}
