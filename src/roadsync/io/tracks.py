"""Reference (LiDAR) and camera track files: CSV, Parquet, MOTChallenge text.

Readers return pandas DataFrames with the contract's columns, ``track_id`` as string,
sorted by (track_id, timestamp). Every refusal names the file, the 1-based data row
(header excluded) and the column.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from roadsync.errors import InputError

__all__ = [
    "CAMERA_COLUMNS",
    "REFERENCE_COLUMNS",
    "read_camera_tracks",
    "read_reference_tracks",
    "validate_camera_tracks",
    "validate_reference_tracks",
]

REFERENCE_COLUMNS = ("timestamp", "track_id", "lat", "lon", "heading_deg", "speed_mps")
REFERENCE_OPTIONAL = ("length_m", "width_m", "height_m")
CAMERA_COLUMNS = ("timestamp", "track_id", "x1", "y1", "x2", "y2")
CAMERA_OPTIONAL = ("score",)


def _read_table(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise InputError("the file does not exist", file=str(path))
    if path.stat().st_size == 0:
        raise InputError("the file is empty", file=str(path))
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path, dtype={"track_id": str, "class": str})
    except (ValueError, OSError, pd.errors.ParserError) as exc:
        raise InputError(f"cannot be read as a table: {exc}", file=str(path)) from None
    if len(df) == 0:
        raise InputError("the file has a header but no rows", file=str(path))
    df.columns = [str(c).strip() for c in df.columns]
    return df


def _numeric(df: pd.DataFrame, columns: Sequence[str], file: str, required: bool) -> None:
    for col in columns:
        if col not in df.columns:
            if required:
                raise InputError(
                    f"missing required column (expected columns {', '.join(columns)}; "
                    f"got {', '.join(map(str, df.columns))})",
                    file=file,
                    column=col,
                )
            continue
        kind = df[col].dtype.kind
        if kind in "mMb":  # datetimes, durations, booleans: not numbers in the contract's units
            raise InputError(
                f"expected numbers, got a column of {df[col].dtype} "
                "(timestamps are seconds, boxes pixels, sizes metres)",
                file=file,
                row=1,
                column=col,
            )
        values = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if not required:  # a blank optional cell means "not known": the prior is used
            bad &= ~df[col].isna().to_numpy()
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"expected a finite number, got {df[col].iloc[i]!r}",
                file=file,
                row=i + 1,
                column=col,
            )
        df[col] = values


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _check_ids(df: pd.DataFrame, file: str) -> None:
    if "track_id" not in df.columns:
        raise InputError("missing required column", file=file, column="track_id")
    ids = df["track_id"]
    missing = ids.isna().to_numpy() | (ids.astype(str).str.strip() == "").to_numpy()
    if missing.any():
        raise InputError("empty track_id", file=file, row=_first(missing) + 1, column="track_id")
    df["track_id"] = ids.astype(str).str.strip()
    dup = df.duplicated(["timestamp", "track_id"]).to_numpy()
    if dup.any():
        i = _first(dup)
        raise InputError(
            f"duplicate row for track {df['track_id'].iloc[i]!r} at timestamp "
            f"{df['timestamp'].iloc[i]!r}",
            file=file,
            row=i + 1,
            column="track_id",
        )


def _finish(df: pd.DataFrame) -> pd.DataFrame:
    df = df.reset_index(drop=True)
    df["row"] = np.arange(1, len(df) + 1)
    return df.sort_values(["track_id", "timestamp"], kind="stable").reset_index(drop=True)


def validate_reference_tracks(df: pd.DataFrame, file: str = "<reference>") -> pd.DataFrame:
    """Check and normalise a reference-track table (a copy is returned)."""
    df = df.copy()
    if len(df) == 0:
        raise InputError("no rows", file=file)
    _numeric(df, [c for c in REFERENCE_COLUMNS if c != "track_id"], file, required=True)
    _numeric(df, REFERENCE_OPTIONAL, file, required=False)
    for col, lo, hi in (("lat", -90.0, 90.0), ("lon", -180.0, 180.0)):
        bad = (df[col] < lo) | (df[col] > hi)
        if bad.any():
            i = _first(bad.to_numpy())
            raise InputError(
                f"expected a value in [{lo:g}, {hi:g}], got {df[col].iloc[i]!r}",
                file=file,
                row=i + 1,
                column=col,
            )
    bad = (df["speed_mps"] < 0).to_numpy()
    if bad.any():
        raise InputError(
            "expected a speed >= 0", file=file, row=_first(bad) + 1, column="speed_mps"
        )
    df["heading_deg"] = df["heading_deg"] % 360.0
    _check_ids(df, file)
    return _finish(df)


def validate_camera_tracks(df: pd.DataFrame, file: str = "<camera>") -> pd.DataFrame:
    """Check and normalise a camera-track table (a copy is returned)."""
    df = df.copy()
    if len(df) == 0:
        raise InputError("no rows", file=file)
    _numeric(df, [c for c in CAMERA_COLUMNS if c != "track_id"], file, required=True)
    _numeric(df, CAMERA_OPTIONAL, file, required=False)
    for lo, hi in (("x1", "x2"), ("y1", "y2")):
        bad = (df[lo] >= df[hi]).to_numpy()
        if bad.any():
            i = _first(bad)
            raise InputError(
                f"expected {lo} < {hi}, got {lo}={df[lo].iloc[i]!r}, {hi}={df[hi].iloc[i]!r}",
                file=file,
                row=i + 1,
                column=lo,
            )
    _check_ids(df, file)
    return _finish(df)


def read_reference_tracks(path: str | Path) -> pd.DataFrame:
    """Read a reference-track file (CSV or Parquet)."""
    p = Path(path)
    return validate_reference_tracks(_read_table(p), str(p))


def _read_mot(path: Path, fps: float | None, start_time: float) -> pd.DataFrame:
    if fps is None or not fps > 0:
        raise InputError(
            "MOTChallenge frames need 'fps' (> 0) in the site file", file=str(path), column="fps"
        )
    if not path.is_file():
        raise InputError("the file does not exist", file=str(path))
    if path.stat().st_size == 0:
        raise InputError("the file is empty", file=str(path))
    try:
        raw = pd.read_csv(path, header=None, dtype=str, skipinitialspace=True)
    except (ValueError, pd.errors.ParserError) as exc:
        raise InputError(f"cannot be read as MOTChallenge text: {exc}", file=str(path)) from None
    if raw.shape[1] < 6:
        raise InputError(
            f"expected at least 6 comma-separated fields "
            f"(frame,id,bb_left,bb_top,bb_width,bb_height), got {raw.shape[1]}",
            file=str(path),
        )
    names = ["frame", "track_id", "bb_left", "bb_top", "bb_width", "bb_height", "conf"]
    raw = raw.iloc[:, : min(7, raw.shape[1])]
    raw.columns = names[: raw.shape[1]]
    _numeric(raw, ["frame", "bb_left", "bb_top", "bb_width", "bb_height"], str(path), True)
    for col in ("bb_width", "bb_height"):
        bad = (raw[col] <= 0).to_numpy()
        if bad.any():
            raise InputError(
                "expected a box size > 0", file=str(path), row=_first(bad) + 1, column=col
            )
    out = pd.DataFrame(
        {
            "timestamp": start_time + (raw["frame"] - 1.0) / fps,
            "track_id": raw["track_id"],
            "x1": raw["bb_left"],
            "y1": raw["bb_top"],
            "x2": raw["bb_left"] + raw["bb_width"],
            "y2": raw["bb_top"] + raw["bb_height"],
        }
    )
    if "conf" in raw.columns:
        out["score"] = pd.to_numeric(raw["conf"], errors="coerce")
    return out


def read_camera_tracks(
    path: str | Path, *, fps: float | None = None, start_time: float | None = None
) -> pd.DataFrame:
    """Read a camera-track file: CSV, Parquet or MOTChallenge text (``.txt``)."""
    p = Path(path)
    if p.suffix.lower() == ".txt":
        df = _read_mot(p, fps, 0.0 if start_time is None else start_time)
    else:
        df = _read_table(p)
    return validate_camera_tracks(df, str(p))
