"""Write fused tracks: GeoParquet (one point per vehicle and time step) and GeoJSON (one
line per vehicle), each written whole or not at all (:func:`roadsync.io.atomic.atomic_write`).

GeoParquet 1.1: a WKB ``geometry`` column of points (shapely encodes them) and the file's
``geo`` metadata; no ``crs`` key, which the specification reads as OGC:CRS84 (WGS84,
longitude then latitude). GeoJSON (RFC 7946) coordinates are [lon, lat] likewise.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from roadsync import __version__
from roadsync.errors import InputError, RoadsyncError
from roadsync.io.atomic import atomic_write

__all__ = ["read_fused", "write_geojson", "write_geoparquet"]

GEO_VERSION = "1.1.0"


def _shapely() -> Any:
    try:
        import shapely
    except ImportError:  # pragma: no cover - the [fuse] extra installs it
        raise RoadsyncError(
            "writing GeoParquet needs shapely: pip install 'roadsync[fuse]'"
        ) from None
    return shapely


def _table(fused: pd.DataFrame) -> pa.Table:
    shapely = _shapely()
    lon, lat = fused["lon"].to_numpy(float), fused["lat"].to_numpy(float)
    wkb = shapely.to_wkb(shapely.points(np.stack([lon, lat], -1)), output_dimension=2)
    table = pa.Table.from_pandas(fused, preserve_index=False)
    table = table.append_column("geometry", pa.array(list(wkb), type=pa.binary()))
    column: dict[str, Any] = {"encoding": "WKB", "geometry_types": ["Point"]}
    if len(fused):  # optional in GeoParquet 1.1; an empty file has none
        column["bbox"] = [float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())]
    geo = {
        "version": GEO_VERSION,
        "primary_column": "geometry",
        "columns": {"geometry": column},
        "creator": {"library": "roadsync", "version": __version__},
    }
    meta = dict(table.schema.metadata or {})
    meta[b"geo"] = json.dumps(geo).encode()
    return table.replace_schema_metadata(meta)


def write_geoparquet(fused: pd.DataFrame, path: str | Path) -> Path:
    """``fused`` (with ``lat``, ``lon``) as GeoParquet at ``path``."""
    table = _table(fused)
    return atomic_write(path, lambda tmp: pq.write_table(table, tmp))


def read_fused(path: str | Path) -> pd.DataFrame:
    """A fused-tracks GeoParquet written by :func:`write_geoparquet` (without geometry)."""
    p = Path(path)
    if not p.is_file():
        raise InputError("the file does not exist (run roadsync fuse first)", file=str(p))
    try:
        df = pq.read_table(p).to_pandas()
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise InputError(f"not a fused-tracks GeoParquet: {exc}", file=str(p)) from None
    missing = [c for c in ("global_id", "timestamp", "lat", "lon") if c not in df.columns]
    if missing:
        raise InputError("not a fused-tracks file (no such column)", file=str(p), column=missing[0])
    return df.drop(columns=["geometry"], errors="ignore")


def _features(fused: pd.DataFrame) -> list[dict[str, Any]]:
    feats = []
    for gid, g in fused.groupby("global_id", sort=True):
        g = g.sort_values("timestamp")
        coords = np.round(g[["lon", "lat"]].to_numpy(float), 8).tolist()
        srcs = sorted({s for row in g["sources"] for s in str(row).split(";") if s})
        geometry = (
            {"type": "LineString", "coordinates": coords}
            if len(coords) > 1
            else {"type": "Point", "coordinates": coords[0]}
        )
        feats.append(
            {
                "type": "Feature",
                "geometry": geometry,
                "properties": {
                    "global_id": int(gid),
                    "t_start": float(g["timestamp"].iloc[0]),
                    "t_end": float(g["timestamp"].iloc[-1]),
                    "timestamps": np.round(g["timestamp"].to_numpy(float), 3).tolist(),
                    "sources": srcs,
                    "median_sigma_m": float(np.median(g["sigma_m"])),
                },
            }
        )
    return feats


def write_geojson(fused: pd.DataFrame, path: str | Path) -> Path:
    """One GeoJSON Feature per vehicle: its track as a LineString ([lon, lat]), its
    timestamps and sources as properties."""
    doc = {"type": "FeatureCollection", "features": _features(fused)}
    text = json.dumps(doc, separators=(",", ":"))
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
