"""``build_report``: DIR/report.html and its PNGs in DIR/report/, from the outputs of
``roadsync sync`` alone (plus the site's input files, for trajectories)."""

from __future__ import annotations

import errno
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from roadsync.io.names import file_stem
from roadsync.report.data import CameraView, SiteView, association_matrix, load_site_view

__all__ = ["build_report"]

log = logging.getLogger(__name__)


class _Bar:
    """``advance(label)`` and ``add(n)`` on a rich progress bar, or nothing."""

    def __init__(self, bar: Any = None, task: Any = None) -> None:
        self.bar, self.task = bar, task

    def advance(self, label: str) -> None:
        if self.bar is not None:
            self.bar.update(self.task, advance=1, description=label)

    def add(self, n: int) -> None:
        if self.bar is not None:
            total = self.bar.tasks[0].total or 0
            self.bar.update(self.task, total=total + n)


@contextmanager
def _progress(enabled: bool, total: int) -> Iterator[_Bar]:
    """A rich progress bar over the report's steps."""
    if not enabled:
        yield _Bar()
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    with Progress(
        TextColumn("report"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.description}"),
    ) as bar:
        yield _Bar(bar, bar.add_task("reading outputs", total=total))


def _error_scale(cams: list[CameraView]) -> tuple[np.ndarray, tuple[float, float]]:
    """Distance bins and y limits shared by every camera's error plot."""
    errs = [c.errors for c in cams if c.errors is not None and len(c.errors)]
    if not errs:
        return np.arange(0.0, 110.0, 10.0), (0.05, 100.0)
    d = np.concatenate([e["distance_m"].to_numpy() for e in errs])
    v = np.concatenate([e[["before_m", "after_m"]].to_numpy().ravel() for e in errs])
    d, v = d[np.isfinite(d)], v[np.isfinite(v) & (v > 0)]
    from roadsync.report.figures import distance_bins

    edges = distance_bins(float(np.percentile(d, 99.5)) if len(d) else 100.0)
    lo = 10 ** np.floor(np.log10(max(np.percentile(v, 1), 1e-3))) if len(v) else 0.05
    hi = 10 ** np.ceil(np.log10(np.percentile(v, 99.5))) if len(v) else 100.0
    return edges, (float(lo), float(max(hi, lo * 100)))


def _not_drawn(view: SiteView, cam_id: str, kind: str, exc: Exception) -> None:
    log.warning("figure %s of camera %s not drawn: %s", kind, cam_id, exc)
    view.notes.append(f"{cam_id}: figure '{kind}' not drawn ({exc})")


def _camera_jobs(
    view: SiteView, cam: CameraView, fig_dir: Path, scale: Any
) -> list[tuple[str, Callable[[Path], Path]]]:
    """(kind, draw(path)) of every figure this camera has the data for."""
    from roadsync.report import figures as F

    jobs: list[tuple[str, Callable[[Path], Path]]] = []
    has_cam = cam.calibrated is not None or cam.start is not None
    if has_cam:
        jobs.append(("birdseye", lambda p: F.camera_birdseye(view, cam, p)))
    if cam.errors is not None and len(cam.errors):
        jobs.append(("errors", lambda p: F.error_distance(cam, p, *scale)))
    if cam.diagnostics.get("heading") is not None:
        jobs.append(("heading", lambda p: F.heading_estimate(view, cam, p)))
    if has_cam and (cam.pairs or cam.diagnostics.get("associations")):
        jobs.append(
            ("association", lambda p: F.association(view, cam, p, association_matrix(view, cam)))
        )
    if cam.image is not None and cam.calibrated is not None:
        jobs.append(("frame", lambda p: F.camera_frame(cam, view, p)))
    return jobs


def build_report(
    out_dir: str | Path,
    site_path: str | Path | None = None,
    *,
    progress: bool = True,
    fused: str | Path | None = None,
) -> Path:
    """Write ``out_dir/report.html`` and the PNGs it shows in ``out_dir/report/``.

    ``out_dir`` holds what ``roadsync sync`` wrote (cameras.json, metrics.json,
    diagnostics/). The site file (``site_path``, else metrics.json's ``site_file``) gives
    the input tracks needed to draw trajectories and errors; without it the report shows
    what the outputs alone allow. Returns the path of report.html. On an output folder
    of ``roadsync sync`` (runs published through ``DIR/current``) the report is drawn into
    a new run, published in one step like any run (:mod:`roadsync.io.outputs`); a write
    error (a full disk) fails the whole report. ``fused``: the GeoParquet of ``roadsync
    fuse``, drawn as a bird's-eye view of all vehicles and as a map page
    (``report/map.html``, extra ``[fuse]``).
    """
    from roadsync.io.outputs import OutputFolder, is_managed

    if is_managed(out_dir):
        with OutputFolder(out_dir) as folder:
            folder.rebuild(
                lambda stage: _build(stage, site_path, progress, fused),
                keep=lambda name: name not in ("report.html", "report"),
            )
        return Path(out_dir) / "report.html"
    return _build(Path(out_dir), site_path, progress, fused)


# errors of a write (not of a figure's data): they fail the report, never a figure alone
_WRITE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO, errno.EROFS)


def _fused(view: SiteView, fused: str | Path, fig_dir: Path) -> dict[str, str]:
    """The fused tracks' bird's-eye figure and map page (relative paths by kind)."""
    from roadsync.fuse.map import write_map
    from roadsync.fuse.sources import site_plane
    from roadsync.fuse.write import read_fused
    from roadsync.report import figures as F

    df = read_fused(fused)
    F.fused_birdseye(view, df, fig_dir / "fused.png")
    cams = {c.id: c.calibrated for c in view.cameras if c.calibrated is not None}
    write_map(fig_dir / "map.html", df, cams, site_plane(cams), f"{view.name}: fused tracks")
    return {"birdseye": "report/fused.png", "map": "report/map.html"}


def _build(
    out: Path, site_path: str | Path | None, progress: bool, fused: str | Path | None = None
) -> Path:
    fig_dir = out / "report"
    from roadsync.report.data import _read_json

    n_cams = len(_read_json(out / "metrics.json").get("cameras") or {})
    with _progress(progress, total=1 + n_cams) as bar:
        view = load_site_view(out, site_path, advance=bar.advance)
        from roadsync.report import figures as F
        from roadsync.report.html import render_html

        fig_dir.mkdir(parents=True, exist_ok=True)
        for old in fig_dir.glob("*.png"):
            old.unlink()
        scale = _error_scale(view.cameras)
        jobs = {cam.id: _camera_jobs(view, cam, fig_dir, scale) for cam in view.cameras}
        bar.add(1 + sum(len(j) for j in jobs.values()) + len(view.cameras) - n_cams)
        site_fig = None
        if view.cameras:
            F.site_overview(view, fig_dir / "site.png")
            site_fig = "report/site.png"
        bar.advance("site overview")
        figs: dict[str, dict[str, str]] = {}
        for cam in view.cameras:
            figs[cam.id] = {}
            for kind, draw in jobs[cam.id]:
                name = f"{file_stem(cam.id)}-{kind}.png"
                bar.advance(f"{cam.id} {kind}")
                try:
                    draw(fig_dir / name)
                except OSError as exc:
                    if exc.errno in _WRITE_ERRNOS:
                        raise
                    _not_drawn(view, cam.id, kind, exc)
                    continue
                except Exception as exc:  # one broken figure must not lose the report
                    _not_drawn(view, cam.id, kind, exc)
                    continue
                figs[cam.id][kind] = f"report/{name}"
        fused_figs = _fused(view, fused, fig_dir) if fused is not None else None
        page = out / "report.html"
        tmp = page.with_suffix(".html.tmp")
        tmp.write_text(render_html(view, site_fig, figs, fused_figs), encoding="utf-8")
        tmp.replace(page)
    return page
