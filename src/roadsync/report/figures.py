"""The report's figures (matplotlib, drawn off-screen; this is the only module that
imports it). Every map is in metres east/north of the site origin, one colour per
camera, before and after on the same axes limits.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, MaxNLocator
from numpy.typing import NDArray

from roadsync.geometry.camera import PinholeCamera
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.report.data import CameraView, SiteView, camera_to_site, fov_polygon
from roadsync.sync.config import SyncConfig

__all__ = [
    "association",
    "camera_birdseye",
    "camera_frame",
    "error_distance",
    "fused_birdseye",
    "heading_estimate",
    "site_overview",
]

FloatArray = NDArray[np.float64]
DPI = 110
LIDAR_GREY = "#b0b0b0"
MATCHED_GREY = "#505050"
MAX_LINE_POINTS = 40_000
MAX_PAIRS_DRAWN = 10


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight", pil_kwargs={"compress_level": 3})
    return path


def _polyline(df: pd.DataFrame, max_gap_s: float = 1.0) -> tuple[FloatArray, FloatArray]:
    """east, north of many tracks as one line with NaN breaks between tracks and gaps."""
    if df is None or df.empty:
        return np.zeros(0), np.zeros(0)
    d = df.sort_values(["track_id", "timestamp"], kind="stable")
    step = max(1, len(d) // MAX_LINE_POINTS)
    d = d.iloc[::step]
    e, n = d["east_m"].to_numpy(float), d["north_m"].to_numpy(float)
    ids, t = d["track_id"].to_numpy(), d["timestamp"].to_numpy(float)
    brk = np.flatnonzero((ids[1:] != ids[:-1]) | (np.diff(t) > max_gap_s * step)) + 1
    return np.insert(e, brk, np.nan), np.insert(n, brk, np.nan)


def _tracks(ax: Axes, df: pd.DataFrame | None, **kw: Any) -> None:
    if df is not None and not df.empty:
        ax.plot(*_polyline(df), **kw)


def _map_axes(ax: Axes, view: SiteView, limits: tuple[float, float, float, float]) -> None:
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("east of site origin (m)")
    ax.set_ylabel("north of site origin (m)")
    ax.grid(True, color="#e0e0e0", lw=0.6)
    ax.set_axisbelow(True)


def _draw_camera(
    ax: Axes,
    view: SiteView,
    cam: CameraView,
    camera: CalibratedCamera | None,
    label: bool = True,
    fov: bool = True,
) -> None:
    """Pole, heading arrow and the field of view on the ground."""
    if camera is None:
        return
    pole = view.site_en(camera.lat, camera.lon)
    if fov:
        poly = fov_polygon(camera.pinhole())
        if len(poly):
            p = camera_to_site(view, camera, poly)
            ax.fill(
                p[:, 0],
                p[:, 1],
                facecolor=to_rgba(cam.colour, 0.10),
                edgecolor=to_rgba(cam.colour, 0.8),
                lw=1.0,
                ls="--",
                zorder=2,
            )
    h = np.radians(camera.heading_deg)
    pole_xy = (float(pole[0]), float(pole[1]))
    ax.annotate(
        "",
        xy=(pole[0] + 15 * np.sin(h), pole[1] + 15 * np.cos(h)),
        xytext=pole_xy,
        arrowprops={"arrowstyle": "-|>", "color": cam.colour, "lw": 2},
        zorder=6,
    )
    ax.plot(*pole, marker="o", ms=8, mfc=cam.colour, mec="black", zorder=7, ls="none")
    if label:
        ax.annotate(
            cam.id,
            pole_xy,
            xytext=(-6, 6),
            textcoords="offset points",
            ha="right",
            fontsize=9,
            fontweight="bold",
            color=cam.colour,
            zorder=8,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
        )


def _limits(
    spread: list[FloatArray],
    keep: list[FloatArray] | None = None,
    pad_m: float = 10.0,
    pct: float = 1.0,
) -> tuple[float, float, float, float]:
    """Limits around robust extents (percentiles) of ``spread`` points and all of ``keep``."""

    def stack(points: list[FloatArray]) -> FloatArray:
        arrs = [np.asarray(p, float).reshape(-1, 2) for p in points]
        pts = np.concatenate(arrs) if arrs else np.zeros((0, 2))
        return pts[np.isfinite(pts).all(axis=1)]

    a, b = stack(spread), stack(keep or [])
    ends = [b.min(axis=0), b.max(axis=0)] if len(b) else []
    if len(a):
        ends += [np.percentile(a, pct, axis=0), np.percentile(a, 100 - pct, axis=0)]
    if not ends:
        ends = [np.zeros(2)]
    lo, hi = np.min(ends, axis=0) - pad_m, np.max(ends, axis=0) + pad_m
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _layout(
    limits: tuple[float, float, float, float], n_maps: int, other: bool = False, width: float = 14.0
) -> tuple[Figure, list[Axes]]:
    """Map panels (equal aspect) side by side, or stacked when the area is wide; ``other``
    adds one non-map panel after them."""
    ratio = (limits[3] - limits[2]) / max(limits[1] - limits[0], 1e-6)
    n = n_maps + int(other)
    if ratio < 0.7:  # wide area: panels stacked, each the full width
        map_h = 0.9 * width * ratio
        heights = [map_h] * n_maps + ([5.0] if other else [])
        top, bottom, gap = 0.93 if n > 1 else 0.88, 0.08, 0.3
        fig_h = (sum(heights) * (1 + gap)) / (top - bottom)
        fig = Figure(figsize=(width, fig_h))
        axes = fig.subplots(n, 1, height_ratios=heights, squeeze=False)[:, 0]
        fig.subplots_adjust(left=0.08, right=0.98, top=top, bottom=bottom, hspace=gap)
    else:
        gap = 0.18
        panel_w = width * 0.92 / (n + gap * (n - 1))
        map_h = min(panel_w * ratio, 9.0)
        fig = Figure(figsize=(width, max(map_h, 4.5) / 0.76))
        axes = fig.subplots(1, n, squeeze=False)[0]
        fig.subplots_adjust(left=0.06, right=0.98, top=0.88, bottom=0.12, wspace=gap)
    return fig, list(axes)


def _en(df: pd.DataFrame | None) -> FloatArray:
    if df is None or df.empty:
        return np.zeros((0, 2))
    return df[["east_m", "north_m"]].to_numpy(float)


def _legend_handles(cams: list[CameraView], extra: list[Line2D]) -> list[Line2D]:
    return extra + [Line2D([], [], color=c.colour, lw=2, label=c.id) for c in cams]


def site_overview(view: SiteView, path: Path) -> Path:
    """The whole site: LiDAR trajectories, every camera's localised trajectories before and
    after, the cameras and their fields of view."""
    poles = [
        view.site_en(c.lat, c.lon)[None]
        for cam in view.cameras
        for c in (cam.calibrated, cam.start)
        if c is not None
    ]
    limits = _limits([_en(view.reference)], poles, pad_m=15.0, pct=0.5)
    fig, axes = _layout(limits, 2, width=15.0)
    for ax, when in zip(axes, ("before", "after"), strict=True):
        _tracks(ax, view.reference, color=LIDAR_GREY, lw=2.2, zorder=1)
        for cam in view.cameras:
            df = cam.before if when == "before" else cam.after
            _tracks(ax, df, color=cam.colour, lw=0.6, alpha=0.8, zorder=3)
            _draw_camera(ax, view, cam, cam.start if when == "before" else cam.calibrated)
        _map_axes(ax, view, limits)
        ax.set_title(
            "before optimisation (start values, reported pole position)"
            if when == "before"
            else "after optimisation (calibrated cameras)"
        )
    lidar = Line2D([], [], color=LIDAR_GREY, lw=2, label="LiDAR trajectories")
    fov = Line2D([], [], color="black", lw=1, ls="--", label="field of view (to 80 m)")
    fig.legend(
        handles=_legend_handles(view.cameras, [lidar, fov]),
        loc="lower center",
        ncol=min(8, len(view.cameras) + 2),
        frameon=False,
        bbox_to_anchor=(0.5, -0.04),
    )
    fig.suptitle(f"{view.name}: camera trajectories (colour) on the LiDAR trajectories (grey)")
    return _save(fig, path)


def camera_birdseye(view: SiteView, cam: CameraView, path: Path) -> Path:
    """One camera: its localised trajectories on the LiDAR's, before and after."""
    camera = cam.calibrated or cam.start
    assert camera is not None
    poly = camera_to_site(view, camera, fov_polygon(camera.pinhole()))
    poles = [view.site_en(c.lat, c.lon)[None] for c in (cam.calibrated, cam.start) if c is not None]
    limits = _limits([_en(cam.after)], [poly, *poles], pad_m=10.0)
    fig, axes = _layout(limits, 2)
    matched = None
    if view.reference is not None and cam.pairs:
        matched = view.reference[view.reference["track_id"].isin(set(cam.pairs.values()))]
    outside = ""
    for ax, when in zip(axes, ("before", "after"), strict=True):
        df = cam.before if when == "before" else cam.after
        _tracks(ax, view.reference, color=LIDAR_GREY, lw=0.6, zorder=1)
        _tracks(ax, matched, color=MATCHED_GREY, lw=0.9, zorder=2)
        _tracks(ax, df, color=cam.colour, lw=1.0, alpha=0.9, zorder=3)
        _draw_camera(ax, view, cam, cam.start if when == "before" else cam.calibrated)
        _map_axes(ax, view, limits)
        sub = cam.fit.get(when) or {}
        err = sub.get("rmse_l_m")
        ax.set_title(f"{when} optimisation" + (f": RMSE {err:.2f} m" if err is not None else ""))
        if when == "before" and df is not None and len(df):
            e = _en(df)
            ok = np.isfinite(e).all(axis=1)
            inside = (
                (e[:, 0] >= limits[0])
                & (e[:, 0] <= limits[1])
                & (e[:, 1] >= limits[2])
                & (e[:, 1] <= limits[3])
            )
            frac = 1.0 - inside[ok].mean() if ok.any() else 0.0
            if frac > 0.01:
                outside = f" ({frac:.0%} of the 'before' points lie outside this view)"
    handles = [
        Line2D([], [], color=LIDAR_GREY, lw=2, label="LiDAR trajectories"),
        Line2D([], [], color=MATCHED_GREY, lw=2, label="LiDAR, matched to this camera"),
        Line2D([], [], color=cam.colour, lw=2, label=f"{cam.id}, localised"),
        Line2D([], [], color=cam.colour, lw=1, ls="--", label="field of view (to 80 m)"),
    ]
    fig.legend(
        handles=handles, loc="lower center", ncol=4, frameon=False, bbox_to_anchor=(0.5, -0.04)
    )
    fig.suptitle(f"{cam.id}: bird's-eye view{outside}")
    return _save(fig, path)


FUSED_VIEW_M = 80.0  # the fused tracks' figure shows this far around the cameras


def fused_birdseye(view: SiteView, fused: pd.DataFrame, path: Path) -> Path:
    """The fused vehicle tracks (``roadsync fuse``: global_id, timestamp, lat, lon), one
    colour per vehicle, with the cameras and their fields of view."""
    en = view.site_en(fused["lat"].to_numpy(float), fused["lon"].to_numpy(float))
    df = pd.DataFrame(
        {
            "track_id": fused["global_id"].to_numpy(),
            "timestamp": fused["timestamp"].to_numpy(float),
            "east_m": en[:, 0],
            "north_m": en[:, 1],
        }
    )
    cams = [c for c in view.cameras if c.calibrated is not None]
    poles = [view.site_en(c.calibrated.lat, c.calibrated.lon)[None] for c in cams if c.calibrated]
    pts = _en(df)
    if poles:  # the view: where the cameras see (tracks go on far beyond, thinly seen)
        near = np.min([np.hypot(*(pts - p[0]).T) for p in poles], axis=0) <= FUSED_VIEW_M
        pts = pts[near] if near.any() else pts
    limits = _limits([pts], poles, pad_m=10.0, pct=0.5)
    fig, axes = _layout(limits, 1, width=10.0)
    ax = axes[0]
    colours = [to_rgba(f"C{i}") for i in range(10)]
    for n, (_, g) in enumerate(df.groupby("track_id", sort=True)):
        _tracks(ax, g, color=colours[n % 10], lw=0.9, alpha=0.9, zorder=3)
    for cam in cams:
        _draw_camera(ax, view, cam, cam.calibrated)
    _map_axes(ax, view, limits)
    ax.set_title(f"{df['track_id'].nunique()} vehicles (one colour each)")
    fig.suptitle(f"{view.name}: fused vehicle tracks, all cameras")
    return _save(fig, path)


HEADING_BIN_DEG = SyncConfig().heading_bin_deg


def distance_bins(max_distance_m: float) -> FloatArray:
    """Bin edges (m) for errors against distance: 10 m wide, 20 m beyond 100 m of range."""
    top = max(20.0, float(np.ceil(max_distance_m / 10.0) * 10.0))
    step = 10.0 if top <= 100 else 20.0
    return np.arange(0.0, top + step, step)


def error_distance(
    cam: CameraView, path: Path, edges: FloatArray, ylim: tuple[float, float]
) -> Path:
    """Box plots of the ground error per distance bin, before and after, and the
    uncertainty the fit predicts."""
    assert cam.errors is not None
    err = cam.errors[np.isfinite(cam.errors["distance_m"])]
    fig = Figure(figsize=(10, 5))
    ax = fig.subplots()
    centres = 0.5 * (edges[1:] + edges[:-1])
    width = (edges[1] - edges[0]) * 0.36
    k = np.digitize(err["distance_m"].to_numpy(), edges) - 1
    for col, shift, colour in (("before_m", -0.5, "#bbbbbb"), ("after_m", 0.5, cam.colour)):
        data, pos = [], []
        for b, c in enumerate(centres):
            v = err[col].to_numpy()[k == b]
            v = v[np.isfinite(v)]
            if len(v) >= 3:
                data.append(np.clip(v, ylim[0], None))
                pos.append(c + shift * width * 1.1)
        if data:
            ax.boxplot(
                data,
                positions=pos,
                widths=width,
                whis=(5, 95),
                showfliers=False,
                patch_artist=True,
                manage_ticks=False,
                boxprops={"facecolor": colour, "alpha": 0.8},
                medianprops={"color": "black"},
            )
    unc = cam.metrics.get("uncertainty") or cam.fit.get("uncertainty") or {}
    d = np.array([np.nan if x is None else x for x in unc.get("distance_m") or []], float)
    r = np.array([np.nan if x is None else x for x in unc.get("rms_m") or []], float)
    if len(d) and len(d) == len(r) and np.isfinite(r).any():
        ax.plot(
            d, r, color="black", ls=":", marker=".", label="predicted RMS from the fit's covariance"
        )
    ax.set_yscale("log")
    ax.set_ylim(*ylim)
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xticks(edges)
    ax.set_xlabel("distance of the vehicle from the camera (m)")
    ax.set_ylabel("ground position error (m, log scale)")
    ax.grid(True, which="both", color="#e8e8e8", lw=0.6)
    handles = [
        Line2D([], [], color="#bbbbbb", lw=8, label="before optimisation"),
        Line2D([], [], color=cam.colour, lw=8, label="after optimisation"),
    ]
    handles += ax.get_legend_handles_labels()[0]  # type: ignore[arg-type]
    ax.legend(handles=handles, loc="upper left")
    ax.set_title(
        f"{cam.id}: error of matched positions against distance (box 25-75 %, whiskers 5-95 %)"
    )
    return _save(fig, path)


def heading_estimate(view: SiteView, cam: CameraView, path: Path) -> Path:
    """Algorithm 1: the trajectories it kept, the histogram of their headings, the mode."""
    h = cam.diagnostics.get("heading") or {}
    kept = [str(k) for k in h.get("kept") or []]
    headings = np.asarray(h.get("headings_deg") or [], float)
    mode = h.get("mode_deg")
    camera = cam.calibrated or cam.start
    sel = None
    if view.reference is not None:
        sel = view.reference[view.reference["track_id"].isin(kept)]
    poles = [view.site_en(camera.lat, camera.lon)[None]] if camera is not None else []
    limits = _limits([_en(sel)], poles, pad_m=30.0, pct=0.0)
    fig, (ax_map, ax_hist) = _layout(limits, 1, other=True)
    if sel is not None:
        _tracks(ax_map, view.reference, color=LIDAR_GREY, lw=0.5, zorder=1)
        _tracks(ax_map, sel, color=cam.colour, lw=1.8, zorder=3)
    if camera is not None:
        _draw_camera(ax_map, view, cam, camera, fov=True)
    _map_axes(ax_map, view, limits)
    ax_map.set_title(f"{len(kept)} LiDAR trajectories kept by Algorithm 1")
    ax_map.legend(
        handles=[
            Line2D([], [], color=LIDAR_GREY, lw=2, label="LiDAR trajectories"),
            Line2D([], [], color=cam.colour, lw=2, label="kept (queued, straight)"),
        ],
        loc="lower left",
        fontsize=8,
    )
    final = cam.calibrated.heading_deg if cam.calibrated is not None else None
    if len(headings):
        centre = float(mode if mode is not None else np.median(headings))
        rel = (headings - centre + 180.0) % 360.0 - 180.0
        span = max(10.0, float(np.ceil(np.abs(rel).max() / 5.0) * 5.0) + 5.0)
        bins = np.arange(-span, span + 1e-9, HEADING_BIN_DEG) + centre
        ax_hist.hist(
            centre + rel,
            bins=bins.tolist(),
            color=cam.colour,
            alpha=0.8,
            label="headings of kept trajectories",
        )
        ax_hist.set_xlim(centre - span, centre + span)
        if mode is not None:
            ax_hist.axvline(mode, color="black", lw=2, label=f"mode {mode % 360.0:.1f}°")
        if final is not None:
            f = centre + ((final - centre + 180.0) % 360.0 - 180.0)
            ax_hist.axvline(
                f, color="black", ls="--", lw=1.5, label=f"calibrated heading {final:.1f}°"
            )
        ax_hist.legend(loc="upper right")
    else:
        src = cam.fit.get("heading_source", "another source")
        ax_hist.text(
            0.5,
            0.5,
            f"Algorithm 1 kept no trajectory;\nthe heading came from {src}",
            ha="center",
            va="center",
            transform=ax_hist.transAxes,
            fontsize=12,
        )
    ax_hist.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x % 360.0:g}"))
    ax_hist.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax_hist.set_xlabel("heading (degrees clockwise from north)")
    ax_hist.set_ylabel("trajectories")
    ax_hist.set_title(f"histogram of headings ({HEADING_BIN_DEG:g}° bins, as Algorithm 1)")
    fig.suptitle(f"{cam.id}: heading estimate (Algorithm 1)")
    return _save(fig, path)


def association(view: SiteView, cam: CameraView, path: Path, assoc: dict[str, Any] | None) -> Path:
    """Matched pairs on the map (one colour per pair) and the association cost matrix."""
    camera = cam.calibrated or cam.start
    assert camera is not None
    poly = camera_to_site(view, camera, fov_polygon(camera.pinhole()))
    pole = view.site_en(camera.lat, camera.lon)[None]
    after = cam.after
    limits = _limits([_en(after)], [poly, pole], pad_m=10.0)
    fig, (ax_map, ax_mat) = _layout(limits, 1, other=True)
    cycle = [f"C{i}" for i in range(10)]
    shown = _longest_pairs(cam, MAX_PAIRS_DRAWN)
    if view.reference is not None and after is not None:
        _tracks(ax_map, view.reference, color=LIDAR_GREY, lw=0.5, zorder=1)
        for i, (cid, rid) in enumerate(shown):
            c = cycle[i % len(cycle)]
            _tracks(
                ax_map,
                view.reference[view.reference["track_id"] == rid],
                color=c,
                lw=3.0,
                alpha=0.35,
                zorder=2,
            )
            _tracks(ax_map, after[after["track_id"] == cid], color=c, lw=1.0, zorder=3)
    _draw_camera(ax_map, view, cam, camera)
    _map_axes(ax_map, view, limits)
    ax_map.set_title(
        f"{len(shown)} of {len(cam.pairs)} matched pairs (longest camera tracks)\n"
        "one colour per pair"
    )
    ax_map.legend(
        handles=[
            Line2D([], [], color="C0", lw=3, alpha=0.35, label="LiDAR track"),
            Line2D([], [], color="C0", lw=1, label="camera track (after)"),
        ],
        loc="lower left",
        fontsize=8,
    )
    if assoc is not None and np.size(assoc["matrix"]):
        _cost_matrix(fig, ax_mat, assoc)
    else:
        ax_mat.text(
            0.5,
            0.5,
            "no cost matrix available",
            ha="center",
            va="center",
            transform=ax_mat.transAxes,
        )
        ax_mat.set_axis_off()
    fig.suptitle(f"{cam.id}: association of camera tracks with LiDAR tracks")
    return _save(fig, path)


def _longest_pairs(cam: CameraView, n: int) -> list[tuple[str, str]]:
    """The ``n`` matched pairs whose camera tracks have the most rows."""
    if cam.after is None:
        return sorted(cam.pairs.items())[:n]
    size = cam.after["track_id"].value_counts()
    ranked = sorted(cam.pairs.items(), key=lambda p: -int(size.get(p[0], 0)))
    return ranked[:n]


def _cost_matrix(fig: Figure, ax: Axes, assoc: dict[str, Any]) -> None:
    m = np.asarray(assoc["matrix"], float)
    cids, rids = list(assoc["camera_ids"]), list(assoc["reference_ids"])
    rows = np.flatnonzero(np.isfinite(m).any(axis=1))
    cols = np.flatnonzero(np.isfinite(m).any(axis=0))
    m = m[np.ix_(rows, cols)]
    cids, rids = [cids[i] for i in rows], [rids[j] for j in cols]
    col_of = {r: j for j, r in enumerate(rids)}
    pairs = assoc["pairs"]
    order = sorted(range(len(cids)), key=lambda i: (col_of.get(pairs.get(cids[i]), 1e9), i))
    m = m[order]
    cids = [cids[i] for i in order]
    shown = np.ma.masked_invalid(m)
    im = ax.imshow(shown, aspect="auto", cmap="viridis_r", interpolation="nearest")
    fig.colorbar(im, ax=ax, label=assoc.get("unit", "cost"))
    pr = [(i, col_of[pairs[c]]) for i, c in enumerate(cids) if pairs.get(c) in col_of]
    if pr:
        y, x = np.array(pr).T
        ax.scatter(x, y, s=8, facecolors="none", edgecolors="red", lw=1.0, label="matched pair")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_facecolor("#f4f4f4")
    ax.set_xlabel(f"LiDAR tracks with a candidate ({len(rids)})")
    ax.set_ylabel(f"camera tracks with a candidate ({len(cids)})")
    for axis, labels in ((ax.xaxis, rids), (ax.yaxis, cids)):
        if len(labels) <= 40:
            axis.set_ticks(range(len(labels)), labels, fontsize=6)
    if len(rids) <= 40:
        ax.tick_params(axis="x", labelrotation=90)
    ax.set_title(assoc.get("title", "cost matrix (grey: not a candidate)"))


def camera_frame(cam: CameraView, view: SiteView, path: Path) -> Path:
    """The camera's image with the estimated horizon and a 10 m ground grid (site frame)."""
    from matplotlib.image import imread

    assert cam.image is not None and cam.calibrated is not None
    img = imread(str(cam.image))
    camera = cam.calibrated
    pin = camera.pinhole()
    fig = Figure(figsize=(12, 12 * camera.height / camera.width + 0.6))
    ax = fig.subplots()
    ax.imshow(img, extent=(0, camera.width, camera.height, 0))
    _ground_grid(ax, view, camera, pin)
    u = np.array([0.0, float(camera.width)])
    ax.plot(u, pin.horizon_row(u), color="yellow", lw=2, label="estimated horizon")
    if cam.start is not None:
        ax.plot(
            u,
            cam.start.pinhole().horizon_row(u),
            color="white",
            lw=1.2,
            ls="--",
            label="horizon of the start values",
        )
    ax.set_xlim(0, camera.width)
    ax.set_ylim(camera.height, 0)
    ax.set_xlabel("image x (px)")
    ax.set_ylabel("image y (px)")
    ax.legend(
        handles=[
            *ax.get_legend_handles_labels()[0],  # type: ignore[list-item]
            Line2D([], [], color="cyan", lw=1, label="ground grid, 10 m squares"),
        ],
        loc="lower right",
        fontsize=9,
    )
    ax.set_title(f"{cam.id}: frame through the calibrated camera")
    return _save(fig, path)


def _ground_grid(
    ax: Axes,
    view: SiteView,
    camera: CalibratedCamera,
    pin: PinholeCamera,
    spacing_m: float = 10.0,
    far_m: float = 150.0,
) -> None:
    """Lines east = const and north = const of the site frame, projected into the image."""
    from roadsync.geometry.geodesy import TangentPlane

    pole = view.site_en(camera.lat, camera.lon)
    lo = np.floor((pole - far_m) / spacing_m) * spacing_m
    hi = np.ceil((pole + far_m) / spacing_m) * spacing_m
    s = np.linspace(0.0, 1.0, 400)
    lines = []
    for x in np.arange(lo[0], hi[0] + 1e-9, spacing_m):
        lines.append(np.stack([np.full_like(s, x), lo[1] + s * (hi[1] - lo[1])], -1))
    for y in np.arange(lo[1], hi[1] + 1e-9, spacing_m):
        lines.append(np.stack([lo[0] + s * (hi[0] - lo[0]), np.full_like(s, y)], -1))
    site_pts = np.stack(lines)  # (L, S, 2) in the site frame
    lat, lon = view.plane.geodetic(site_pts[..., 0], site_pts[..., 1])
    local = np.asarray(TangentPlane(camera.lat, camera.lon).enu(lat, lon), float)[..., :2]
    far = np.hypot(local[..., 0], local[..., 1]) > far_m
    uv = pin.project(np.concatenate([local, np.zeros((*local.shape[:-1], 1))], -1))
    uv[far] = np.nan
    for line in uv:
        ax.plot(line[:, 0], line[:, 1], color="cyan", lw=0.8, alpha=0.8)
