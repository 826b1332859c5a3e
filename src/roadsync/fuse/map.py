"""The map page of fused tracks: cameras, their fields of view and the vehicles' tracks.

Drawn with folium (Leaflet) on an OpenStreetMap base map when the browser is online.
Leaflet itself comes from a CDN, so the page also carries the same picture as an inline
SVG on a plain metre grid, shown unless Leaflet has loaded: offline (this project's
machines, a control room without internet) the page still shows everything.
"""

from __future__ import annotations

from html import escape
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.errors import RoadsyncError
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.atomic import atomic_write
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.report.data import PALETTE, fov_polygon

__all__ = ["map_html", "write_map"]

FloatArray = NDArray[np.float64]
FOV_M = 60.0  # fields of view drawn to this distance (the range the figures are scored in)
MAX_POINTS = 30_000  # track points drawn, over all vehicles
TRACK_COLOURS = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6")


def _folium() -> Any:
    try:
        import folium
    except ImportError:  # pragma: no cover - the [fuse] extra installs it
        raise RoadsyncError("the map page needs folium: pip install 'roadsync[fuse]'") from None
    return folium


def _fovs(cameras: dict[str, CalibratedCamera]) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Per camera its field of view on the ground (to FOV_M) as (lat, lon) arrays."""
    out = {}
    for cid, cam in cameras.items():
        poly = fov_polygon(cam.pinhole(), far_m=FOV_M)
        if len(poly):
            lat, lon = TangentPlane(cam.lat, cam.lon).geodetic(poly[:, 0], poly[:, 1])
            out[cid] = (np.asarray(lat, float), np.asarray(lon, float))
    return out


def _tracks(fused: pd.DataFrame) -> list[tuple[int, FloatArray]]:
    """(global id, (n, 2) lat/lon) of each vehicle, thinned to MAX_POINTS in all."""
    step = max(1, len(fused) // MAX_POINTS)
    out = []
    for gid, g in fused.sort_values(["global_id", "timestamp"]).groupby("global_id", sort=True):
        pts = g[["lat", "lon"]].to_numpy(float)
        if len(pts) > 2:
            pts = np.vstack([pts[:-1:step], pts[-1:]])
        out.append((int(gid), pts))
    return out


def _svg(
    plane: TangentPlane,
    cameras: dict[str, CalibratedCamera],
    fovs: dict[str, tuple[FloatArray, FloatArray]],
    tracks: list[tuple[int, FloatArray]],
    size_px: int = 900,
) -> str:
    """The same picture on a plain grid of metres (site frame), as inline SVG."""
    pts = [plane.enu(c.lat, c.lon).reshape(1, 2) for c in cameras.values()]
    pts += [plane.enu(lat, lon).reshape(-1, 2) for lat, lon in fovs.values()]
    allpts = np.vstack(pts) if pts else np.zeros((1, 2))
    lo, hi = allpts.min(axis=0) - 15.0, allpts.max(axis=0) + 15.0
    span = float(max(hi - lo))
    scale = size_px / span

    def xy(en: FloatArray) -> str:
        x = (en[:, 0] - lo[0]) * scale
        y = size_px - (en[:, 1] - lo[1]) * scale
        return " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(x, y, strict=True))

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{size_px}" height="{size_px}" '
        f'viewBox="0 0 {size_px} {size_px}" style="background:#fafafa;border:1px solid #ccc">',
    ]
    grid = 10.0 if span < 150 else 20.0 if span < 400 else 50.0
    for v in np.arange(np.ceil(lo[0] / grid) * grid, lo[0] + span, grid):
        x = (v - lo[0]) * scale
        parts.append(f'<line x1="{x:.1f}" y1="0" x2="{x:.1f}" y2="{size_px}" stroke="#ddd"/>')
        parts.append(
            f'<text x="{x + 2:.1f}" y="{size_px - 4}" font-size="10" fill="#888">{v:.0f}</text>'
        )
    for v in np.arange(np.ceil(lo[1] / grid) * grid, lo[1] + span, grid):
        y = size_px - (v - lo[1]) * scale
        parts.append(f'<line x1="0" y1="{y:.1f}" x2="{size_px}" y2="{y:.1f}" stroke="#ddd"/>')
        parts.append(f'<text x="2" y="{y - 2:.1f}" font-size="10" fill="#888">{v:.0f}</text>')
    for n, (cid, (lat, lon)) in enumerate(fovs.items()):
        colour = PALETTE[n % len(PALETTE)] if cid in cameras else "#888"
        parts.append(
            f'<polygon points="{xy(plane.enu(lat, lon).reshape(-1, 2))}" fill="{colour}" '
            f'fill-opacity="0.12" stroke="{colour}" stroke-dasharray="4 3"/>'
        )
    for gid, p in tracks:
        colour = TRACK_COLOURS[gid % len(TRACK_COLOURS)]
        parts.append(
            f'<polyline points="{xy(plane.enu(p[:, 0], p[:, 1]).reshape(-1, 2))}" fill="none" '
            f'stroke="{colour}" stroke-width="2" stroke-opacity="0.8"><title>vehicle {gid}'
            "</title></polyline>"
        )
    for n, (cid, cam) in enumerate(cameras.items()):
        x, y = xy(plane.enu(cam.lat, cam.lon).reshape(1, 2)).split(",")
        colour = PALETTE[n % len(PALETTE)]
        parts.append(f'<circle cx="{x}" cy="{y}" r="7" fill="{colour}" stroke="black"/>')
        parts.append(
            f'<text x="{float(x) + 9:.1f}" y="{float(y) - 9:.1f}" font-size="13" '
            f'font-weight="bold" fill="{colour}">{escape(cid)}</text>'
        )
    parts.append("</svg>")
    return "".join(parts)


def map_html(
    fused: pd.DataFrame,
    cameras: dict[str, CalibratedCamera],
    plane: TangentPlane,
    title: str = "fused vehicle tracks",
) -> str:
    """The page: a folium map with its offline SVG fallback."""
    folium = _folium()
    fovs = _fovs(cameras)
    tracks = _tracks(fused)
    m = folium.Map(location=[plane.lat0_deg, plane.lon0_deg], zoom_start=18, max_zoom=22)
    for n, (cid, (lat, lon)) in enumerate(fovs.items()):
        colour = PALETTE[n % len(PALETTE)]
        folium.Polygon(
            np.stack([lat, lon], -1).tolist(),
            color=colour,
            weight=1,
            dash_array="4 3",
            fill=True,
            fill_opacity=0.12,
            tooltip=f"{cid}: field of view to {FOV_M:.0f} m",
        ).add_to(m)
    for gid, p in tracks:
        folium.PolyLine(
            p.tolist(),
            color=TRACK_COLOURS[gid % len(TRACK_COLOURS)],
            weight=2,
            tooltip=f"vehicle {gid}",
        ).add_to(m)
    for n, (cid, cam) in enumerate(cameras.items()):
        folium.CircleMarker(
            [cam.lat, cam.lon],
            radius=7,
            color="black",
            fill=True,
            fill_color=PALETTE[n % len(PALETTE)],
            fill_opacity=1.0,
            tooltip=f"{cid} (heading {cam.heading_deg:.1f} deg, height {cam.height_m:.1f} m)",
        ).add_to(m)
    fallback = (
        '<div id="roadsync-offline" style="position:absolute;top:0;left:0;right:0;bottom:0;'
        'z-index:100000;background:white;overflow:auto;padding:8px;font-family:sans-serif">'
        f"<h3>{escape(title)}</h3><p>{len(tracks)} vehicles, {len(cameras)} cameras. The base "
        "map could not be loaded (offline): site frame, metres east/north of the mean camera "
        f"position ({plane.lat0_deg:.6f}, {plane.lon0_deg:.6f}).</p>"
        f"{_svg(plane, cameras, fovs, tracks)}</div>"
        "<script>document.addEventListener('DOMContentLoaded',function(){"
        "if(window.L&&window.L.map){document.getElementById('roadsync-offline')"
        ".style.display='none';}});</script>"
    )
    m.get_root().html.add_child(folium.Element(fallback))
    m.get_root().title = title
    return str(m.get_root().render())


def write_map(
    path: str | Path,
    fused: pd.DataFrame,
    cameras: dict[str, CalibratedCamera],
    plane: TangentPlane,
    title: str = "fused vehicle tracks",
) -> Path:
    """Write the map page atomically; returns its path."""
    html = map_html(fused, cameras, plane, title)
    return atomic_write(path, lambda tmp: tmp.write_text(html, encoding="utf-8"))
