"""GeoJSON (RFC 7946, WGS84 [lon, lat, alt]): cameras, their views' ground footprints,
and with ``--tracks`` the localised vehicles.

Per camera: a ``Point`` at its position (properties: id, status, heading, pitch, roll,
height, focal length, fields of view) and a ``Polygon``, the ground footprint of its
field of view: the image border (``samples`` points a side) cast onto the road plane, the
ring counter-clockwise on the ground as RFC 7946 (3.1.6) asks of an exterior ring; a ray
that meets the road beyond ``max_range_m`` (or not at all: above the horizon) is cut
there, along its own bearing. The polygon's properties keep each vertex's pixel and
whether it was cut (``vertex_pixels``, ``vertex_cut``), so that the footprint can be
checked against the camera. ``--tracks`` (a ``roadsync localize`` output: timestamp,
track_id, lat, lon) adds one ``LineString`` a track (rows without a position skipped)
with its first and last timestamps.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pymap3d

from roadsync.errors import InputError, check_input_file, read_text_file
from roadsync.export.frames import ExportSite, header
from roadsync.io.cameras_json import CalibratedCamera, write_json_atomic

__all__ = ["footprint", "geojson_document", "read_geojson", "write_geojson"]


def _border(width: int, height: int, samples: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, samples, endpoint=False)
    w, h = float(width), float(height)
    top = np.stack([s * w, np.zeros_like(s)], -1)
    right = np.stack([np.full_like(s, w), s * h], -1)
    bottom = np.stack([w - s * w, np.full_like(s, h)], -1)
    left = np.stack([np.zeros_like(s), h - s * h], -1)
    return np.concatenate([top, right, bottom, left])


def footprint(
    cam: CalibratedCamera, max_range_m: float = 200.0, samples: int = 16
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ENU points (n, 3) in the camera's frame, their pixels (n, 2), whether each was cut
    at ``max_range_m``) of the footprint's vertices."""
    pin = cam.pinhole()
    uv = _border(cam.width, cam.height, samples)
    ground = pin.ground_from_pixel(uv)
    c = pin.centre_enu
    rng = np.hypot(ground[:, 0] - c[0], ground[:, 1] - c[1])
    cut = ~np.isfinite(rng) | (rng > max_range_m)
    ray = pin.rays_enu(uv)
    bearing = np.arctan2(ray[:, 0], ray[:, 1])
    e = c[0] + max_range_m * np.sin(bearing)
    n = c[1] + max_range_m * np.cos(bearing)
    far = np.stack([e, n, pin.road_z(e, n)], -1)
    pts = np.where(cut[:, None], far, ground)
    keep = np.isfinite(pts).all(axis=1)
    pts, uv, cut = pts[keep], uv[keep], cut[keep]
    if _signed_area(pts[:, 0], pts[:, 1]) < 0.0:  # the image's border runs clockwise
        pts, uv, cut = pts[::-1], uv[::-1], cut[::-1]  # on the ground of a camera
    return pts, uv, cut


def _signed_area(x: np.ndarray, y: np.ndarray) -> float:
    """The shoelace formula: > 0 for a counter-clockwise ring (x east, y north)."""
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _lonlat(site: ExportSite, cam_lat: float, cam_lon: float, enu: np.ndarray) -> list[list[float]]:
    lat, lon, alt = pymap3d.enu2geodetic(
        enu[:, 0], enu[:, 1], enu[:, 2], cam_lat, cam_lon, site.alt_m
    )
    return [[float(a), float(b), float(c)] for a, b, c in zip(lon, lat, alt, strict=True)]


def _feature(geometry: dict[str, Any], props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": props}


def read_localised(path: str | Path) -> pd.DataFrame:
    """A ``roadsync localize`` output (CSV or Parquet) with timestamp, track_id, lat, lon."""
    p = str(path)
    check_input_file(p, "tracks file")
    try:
        df = pd.read_parquet(p) if p.endswith(".parquet") else pd.read_csv(p)
    except (ValueError, OSError, pd.errors.ParserError) as exc:
        raise InputError(f"cannot be read: {exc}", file=p) from None
    for col in ("timestamp", "track_id", "lat", "lon"):
        if col not in df.columns:
            raise InputError("missing column", file=p, column=col)
    for col, lim in (("lat", 90.0), ("lon", 180.0), ("timestamp", math.inf)):
        v = pd.to_numeric(df[col], errors="coerce")
        bad = (df[col].notna() & v.isna()) | (v.abs() > lim)
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputError(
                f"expected a number{f' in [-{lim:g}, {lim:g}]' if lim < math.inf else ''}, "
                f"got {df[col].iloc[row]!r}",
                file=p,
                row=row + 1,
                column=col,
            )
        df[col] = v
    return df


def geojson_document(
    site: ExportSite, tracks: str | Path | None = None, max_range_m: float = 200.0
) -> dict[str, Any]:
    feats = []
    for cid, cam in site.cameras.items():
        pin = cam.pinhole()
        feats.append(
            _feature(
                {"type": "Point", "coordinates": [cam.lon, cam.lat]},
                {
                    "kind": "camera",
                    "id": cid,
                    "status": cam.status,
                    "heading_deg": cam.heading_deg % 360.0,
                    "pitch_deg": cam.pitch_deg,
                    "roll_deg": cam.roll_deg,
                    "height_m": cam.height_m,
                    "focal_px": cam.focal_px,
                    "hfov_deg": pin.hfov_deg,
                    "vfov_deg": pin.vfov_deg,
                },
            )
        )
        pts, uv, cut = footprint(cam, max_range_m)
        ring = _lonlat(site, cam.lat, cam.lon, pts)
        ring.append(ring[0])
        feats.append(
            _feature(
                {"type": "Polygon", "coordinates": [ring]},
                {
                    "kind": "footprint",
                    "id": cid,
                    "max_range_m": max_range_m,
                    "vertex_pixels": uv.tolist(),
                    "vertex_cut": cut.tolist(),
                },
            )
        )
    for sid, s in site.sensors.items():
        fwd = s.R_enu[0]  # the sensor's x axis (forward) in ENU
        feats.append(
            _feature(
                {"type": "Point", "coordinates": [s.lon, s.lat]},
                {
                    "kind": s.kind,
                    "id": sid,
                    "heading_deg": math.degrees(math.atan2(fwd[0], fwd[1])) % 360.0,
                },
            )
        )
    if tracks is not None:
        df = read_localised(tracks).dropna(subset=["lat", "lon"]).sort_values("timestamp")
        for tid, g in df.groupby("track_id", sort=True):
            coords = [[float(a), float(b)] for a, b in zip(g["lon"], g["lat"], strict=True)]
            geom = (
                {"type": "LineString", "coordinates": coords}
                if len(coords) > 1
                else {"type": "Point", "coordinates": coords[0]}
            )
            feats.append(
                _feature(
                    geom,
                    {
                        "kind": "vehicle",
                        "track_id": str(tid),
                        "rows": len(g),
                        "t_start": float(g["timestamp"].iloc[0]),
                        "t_end": float(g["timestamp"].iloc[-1]),
                    },
                )
            )
    doc: dict[str, Any] = {"type": "FeatureCollection", "features": feats}
    doc["roadsync"] = header(site, "geojson")  # a foreign member (RFC 7946, 6.1)
    return doc


def write_geojson(
    site: ExportSite,
    out: str | Path,
    tracks: str | Path | None = None,
    max_range_m: float = 200.0,
) -> Path:
    return write_json_atomic(out, geojson_document(site, tracks, max_range_m))


def read_geojson(path: str | Path) -> dict[str, Any]:
    """The features of a GeoJSON export by kind: ``cameras`` (id -> (lon, lat, heading)),
    ``footprints`` (id -> (ring [lon, lat, alt], vertex pixels, cut)), ``vehicles``."""
    file = str(path)
    try:
        doc = json.loads(read_text_file(file, "GeoJSON file"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", file=file, row=exc.lineno) from None
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise InputError("expected a FeatureCollection", file=file, column="type")
    out: dict[str, Any] = {"cameras": {}, "footprints": {}, "vehicles": {}}
    for i, f in enumerate(doc.get("features", [])):
        try:
            props, geom = f["properties"], f["geometry"]
            kind = props.get("kind")
            if kind == "camera":
                lon, lat = geom["coordinates"][:2]
                out["cameras"][props["id"]] = (float(lon), float(lat), float(props["heading_deg"]))
            elif kind == "footprint":
                ring = np.asarray(geom["coordinates"][0], dtype=float)[:-1]
                out["footprints"][props["id"]] = (
                    ring,
                    np.asarray(props["vertex_pixels"], float),
                    np.asarray(props["vertex_cut"]),
                )
            elif kind == "vehicle":
                out["vehicles"][props["track_id"]] = np.asarray(geom["coordinates"], float)
        except (KeyError, TypeError, ValueError, IndexError):
            raise InputError(
                "a feature without the geometry and properties of its kind",
                file=file,
                column=f"features[{i}]",
            ) from None
    return out
