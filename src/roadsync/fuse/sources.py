"""The inputs of the fusion: each camera's tracks, raw or already localised, and the
reference's, as rows in one site ENU frame.

A camera's file is told by its columns: boxes (``x1, y1, x2, y2``: the contract's camera
tracks, read and checked by :mod:`roadsync.io.tracks`, then localised with the camera
of cameras.json) or positions (``lat, lon``: what ``roadsync localize`` writes, its
timestamps on the site clock). A localised row without a position (``flag`` set) is left
out; a bad cell is refused by file, row and column.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from roadsync.errors import InputError
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.tracks import BOUNDS, read_camera_tracks, read_reference_tracks
from roadsync.localize import localize_tracks

__all__ = ["ROW_COLUMNS", "camera_rows", "reference_rows", "site_plane"]

ROW_COLUMNS = (
    "source",
    "track_id",
    "timestamp",
    "east_m",
    "north_m",
    "sigma_m",
    "speed_mps",
    "heading_deg",
    "length_m",
    "width_m",
    "height_m",
)
BOX_COLUMNS = ("x1", "y1", "x2", "y2")
LOCALISED_REQUIRED = ("timestamp", "track_id", "lat", "lon")
LOCALISED_OPTIONAL = ("sigma_m", "speed_mps", "heading_deg", "length_m", "width_m", "height_m")


def site_plane(cameras: dict[str, CalibratedCamera]) -> TangentPlane:
    """The site frame: metres east/north of the mean camera position (as the report's)."""
    if not cameras:
        raise InputError("no calibrated camera in cameras.json", column="cameras")
    lat = float(np.mean([c.lat for c in cameras.values()]))
    lon = float(np.mean([c.lon for c in cameras.values()]))
    return TangentPlane(lat, lon)


def _columns(path: Path) -> list[str]:
    """The column names of a CSV or Parquet file (InputError when unreadable)."""
    if not path.is_file():
        raise InputError("the file does not exist or is not a file", file=str(path))
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            return [str(n).strip() for n in pq.read_schema(path).names]
        with path.open(encoding="utf-8", errors="replace") as f:
            return [c.strip() for c in f.readline().split(",")]
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the file: {exc}", file=str(path)) from None


def _read_localised(path: Path) -> pd.DataFrame:
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path, dtype={"track_id": str}, keep_default_na=False, na_values=[""])
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the file: {exc}", file=str(path)) from None
    df.columns = [str(c).strip() for c in df.columns]
    return df


def _numbers(df: pd.DataFrame, col: str, file: str, required: bool) -> np.ndarray:
    """A column as floats within the contract's bounds; blank allowed unless required."""
    raw = df[col]
    v = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(v) & (raw.notna().to_numpy() | required)
    # the localiser's own estimates (a far track's speed) are bounded only below
    lo, hi, open_lo, what = BOUNDS.get(col, (0.0, 1e6, False, "metres"))
    if col in LOCALISED_OPTIONAL:
        lo, hi, what = 0.0, np.inf, "a value >= 0"
    with np.errstate(invalid="ignore"):
        bad |= np.isfinite(v) & ((v < lo) | (v > hi) | ((v <= lo) & open_lo))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"expected a number in [{lo:g}, {hi:g}] ({what or col}), got {str(raw.iloc[i])!r}",
            file=file,
            row=i + 1,
            column=col,
        )
    return v


def _localised_rows(path: Path, source: str, plane: TangentPlane) -> pd.DataFrame:
    df = _read_localised(path)
    file = str(path)
    for col in LOCALISED_REQUIRED:
        if col not in df.columns:
            raise InputError(
                f"missing required column (a localised file has {', '.join(LOCALISED_REQUIRED)})",
                file=file,
                column=col,
            )
    t = _numbers(df, "timestamp", file, required=True)
    if df["track_id"].isna().any():
        i = int(np.flatnonzero(df["track_id"].isna().to_numpy())[0])
        raise InputError("expected a track id, got a blank cell", file=file, row=i + 1)
    lat, lon = _numbers(df, "lat", file, False), _numbers(df, "lon", file, False)
    if (np.isfinite(lat) != np.isfinite(lon)).any():
        i = int(np.flatnonzero(np.isfinite(lat) != np.isfinite(lon))[0])
        raise InputError("lat and lon: one is blank, the other not", file=file, row=i + 1)
    out = pd.DataFrame({"timestamp": t, "track_id": df["track_id"].astype(str).to_numpy()})
    for col in LOCALISED_OPTIONAL:
        out[col] = _numbers(df, col, file, False) if col in df.columns else np.nan
    return _to_site(out, lat, lon, source, plane)


def _to_site(
    df: pd.DataFrame, lat: np.ndarray, lon: np.ndarray, source: str, plane: TangentPlane
) -> pd.DataFrame:
    ok = np.isfinite(lat) & np.isfinite(lon)
    en = np.asarray(plane.enu(lat[ok], lon[ok]), float).reshape(-1, 2)
    out = df[ok].reset_index(drop=True).copy()
    out["east_m"], out["north_m"] = en[:, 0], en[:, 1]
    out["source"] = source
    out["track_id"] = out["track_id"].astype(str)
    for col in ROW_COLUMNS:
        if col not in out.columns:
            out[col] = np.nan
    return out[list(ROW_COLUMNS)]


def camera_rows(
    path: str | Path, camera: CalibratedCamera, plane: TangentPlane, source: str | None = None
) -> pd.DataFrame:
    """One camera's rows in the site frame (``ROW_COLUMNS``): its boxes localised with
    ``camera``, or its localised file as it is."""
    p = Path(path)
    cols = set(_columns(p))
    src = source or camera.id
    if set(BOX_COLUMNS) <= cols:
        tracks = read_camera_tracks(p, image_size=(camera.width, camera.height))
        loc = localize_tracks(camera, tracks)
        lat, lon = loc["lat"].to_numpy(float), loc["lon"].to_numpy(float)
        return _to_site(loc, lat, lon, src, plane)
    if {"lat", "lon"} <= cols:
        return _localised_rows(p, src, plane)
    raise InputError(
        "neither camera tracks (x1, y1, x2, y2) nor localised tracks (lat, lon): "
        f"got columns {', '.join(sorted(cols))}",
        file=str(p),
    )


def reference_rows(
    path: str | Path, source: str, plane: TangentPlane, sigma_m: float
) -> pd.DataFrame:
    """The reference's tracks (the contract's reference format) in the site frame, each
    position with ``sigma_m``."""
    ref = read_reference_tracks(path)
    ref["sigma_m"] = sigma_m
    lat, lon = ref["lat"].to_numpy(float), ref["lon"].to_numpy(float)
    return _to_site(ref, lat, lon, source, plane)
