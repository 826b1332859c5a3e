"""Track files of the contract's other sensors (``sensors:``): radars and LiDARs that are
not georeferenced, CSV or Parquet.

Readers return pandas DataFrames with the contract's columns, ``track_id`` as string,
sorted by (track_id, timestamp), and ``row``: the file's 1-based data row. Every refusal
names the file, the row and the column, as the camera and reference readers do
(:mod:`roadsync.io.tracks`, whose table reading and cell checks these share): a missing
column, a cell that is not a finite number, a number outside ``SENSOR_BOUNDS``, an empty
track id, a (timestamp, track_id) given twice.

Columns (``shared/spec/data-format.md``, "Other sensors' tracks"):

* radar: ``timestamp``, ``track_id``, ``range_m``, ``azimuth_deg`` (clockwise from the
  boresight), optional ``radial_speed_mps`` (range rate: positive moving away),
  ``rcs_dbsm``;
* lidar: ``timestamp``, ``track_id``, ``x_m``, ``y_m`` (x forward along the sensor's
  heading, y to the left), optional ``yaw_deg`` (counter-clockwise from x), ``length_m``,
  ``width_m``, ``height_m``, ``class``. The columns are two-dimensional: a LiDAR's
  height and tilt are not in them (and not estimated).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from roadsync.errors import InputError
from roadsync.io.tracks import (
    _check_ids,
    _finish,
    _first,
    _numeric,
    _read_table,
    _row_at,
    _start,
)

__all__ = [
    "LIDAR_COLUMNS",
    "LIDAR_OPTIONAL",
    "RADAR_COLUMNS",
    "RADAR_OPTIONAL",
    "SENSOR_BOUNDS",
    "read_sensor_tracks",
    "validate_sensor_tracks",
]

RADAR_COLUMNS = ("timestamp", "track_id", "range_m", "azimuth_deg")
RADAR_OPTIONAL = ("radial_speed_mps", "rcs_dbsm")
LIDAR_COLUMNS = ("timestamp", "track_id", "x_m", "y_m")
LIDAR_OPTIONAL = ("yaw_deg", "length_m", "width_m", "height_m")

# column -> (lowest, highest, lowest excluded, what the column holds); the timestamp and
# the box sizes are bounded as in the camera and reference files (roadsync.io.tracks)
SENSOR_BOUNDS: dict[str, tuple[float, float, bool, str]] = {
    "range_m": (0.0, 2000.0, True, "metres from the sensor, > 0"),
    "azimuth_deg": (-180.0, 180.0, False, "degrees clockwise from the boresight"),
    "radial_speed_mps": (-120.0, 120.0, False, "metres per second, positive moving away"),
    "rcs_dbsm": (-100.0, 100.0, False, "dBsm"),
    "x_m": (-2000.0, 2000.0, False, "metres in the sensor frame"),
    "y_m": (-2000.0, 2000.0, False, "metres in the sensor frame"),
    "yaw_deg": (-360.0, 720.0, False, "degrees counter-clockwise from x"),
}


def _columns(kind: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    if kind == "radar":
        return RADAR_COLUMNS, RADAR_OPTIONAL
    if kind == "lidar":
        return LIDAR_COLUMNS, LIDAR_OPTIONAL
    raise ValueError(f"kind: expected 'radar' or 'lidar', got {kind!r}")


def _bounded(df: pd.DataFrame, columns: tuple[str, ...], file: str) -> None:
    """Each present column within ``SENSOR_BOUNDS`` (blank optional cells stay NaN)."""
    for col in columns:
        if col not in df.columns or col not in SENSOR_BOUNDS:
            continue
        lo, hi, lo_open, what = SENSOR_BOUNDS[col]
        v = df[col].to_numpy(float)
        with np.errstate(invalid="ignore"):
            bad = ((v <= lo) if lo_open else (v < lo)) | (v > hi)
        if bad.any():
            i = _first(bad)
            span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
            raise InputError(
                f"expected a value in {span} ({what}), got {float(v[i])!r}",
                file=file,
                row=_row_at(df, i),
                column=col,
            )


def validate_sensor_tracks(df: pd.DataFrame, kind: str, file: str = "<sensor>") -> pd.DataFrame:
    """Check and normalise a radar (``kind='radar'``) or LiDAR (``'lidar'``) track table
    (a copy is returned); refusals as the module says."""
    required, optional = _columns(kind)
    df = _start(df.copy(), file)
    _numeric(df, [c for c in required if c != "track_id"], file, required=True)
    _numeric(df, optional, file, required=False)
    _bounded(df, (*required, *optional), file)
    _check_ids(df, file)
    return _finish(df)


def read_sensor_tracks(path: str | Path, kind: str) -> pd.DataFrame:
    """Read a radar or LiDAR track file (CSV or Parquet) of the contract's columns."""
    _columns(kind)
    p = Path(path)
    return validate_sensor_tracks(_read_table(p), kind, str(p))
