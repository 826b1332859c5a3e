"""Reference (LiDAR) and camera track files: CSV, Parquet, MOTChallenge text.

Readers return pandas DataFrames with the contract's columns, ``track_id`` as string,
sorted by (track_id, timestamp), and a ``row`` column: the 1-based data row of the file
(header excluded). Every refusal names the file, that row and the column.

What is refused, beyond a missing column or a cell that is not a finite number:

- a header that names a column twice, a row with more values than the header has
  names (a trailing comma on every row is fine: it is read as no value);
- a number outside what physics allows (``BOUNDS``): a speed above 120 m/s, a vehicle
  longer than 60 m, a timestamp that is neither scenario time nor UNIX seconds
  (milliseconds are named as such), a pixel more than 100,000 from the image, and, where
  the image size is known (``image_size``), a box edge more than one image size beyond
  the image's border;
- degenerate camera rows (a box of zero or negative size, a box wholly outside the
  image) when they are more than 1 % of the file's rows, or any with ``strict``; up to
  1 % they are dropped and counted per reason (:class:`CameraTracks`).
"""

from __future__ import annotations

import csv
import logging
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from roadsync.errors import InputError, check_input_file
from roadsync.io.trace import MOTION_COLUMNS, motion_from_trace

__all__ = [
    "BOUNDS",
    "CAMERA_COLUMNS",
    "DEGENERATE_MAX_SHARE",
    "REFERENCE_COLUMNS",
    "CameraTracks",
    "read_camera_track_file",
    "read_camera_tracks",
    "read_reference_tracks",
    "table_columns",
    "validate_camera_table",
    "validate_camera_tracks",
    "validate_reference_tracks",
]

log = logging.getLogger(__name__)

REFERENCE_COLUMNS = ("timestamp", "track_id", "lat", "lon", "heading_deg", "speed_mps")
REFERENCE_OPTIONAL = ("length_m", "width_m", "height_m", "alt_m")
CAMERA_COLUMNS = ("timestamp", "track_id", "x1", "y1", "x2", "y2")
CAMERA_OPTIONAL = ("score",)

# Timestamps are seconds: scenario time (from 0, a year either way allowed) or UNIX epoch
# seconds up to 2100-01-01.
_T_LO, _T_HI = -366 * 86400.0, 4_102_444_800.0
_PX = 1e5  # no camera has 100,000 pixels: anything beyond is not a pixel

# column -> (lowest, highest, lowest excluded, what the column holds)
BOUNDS: dict[str, tuple[float, float, bool, str]] = {
    "timestamp": (_T_LO, _T_HI, False, "seconds (scenario time or UNIX epoch up to 2100)"),
    "lat": (-90.0, 90.0, False, ""),
    "lon": (-180.0, 180.0, False, ""),
    "heading_deg": (-360.0, 720.0, False, "degrees"),
    "speed_mps": (0.0, 120.0, False, "a speed >= 0 in metres per second, 432 km/h at most"),
    "length_m": (0.0, 60.0, True, "metres (blank when not known)"),
    "width_m": (0.0, 12.0, True, "metres (blank when not known)"),
    "height_m": (0.0, 12.0, True, "metres (blank when not known)"),
    "alt_m": (-1000.0, 10000.0, False, "metres"),
    "x1": (-_PX, _PX, False, "pixels"),
    "y1": (-_PX, _PX, False, "pixels"),
    "x2": (-_PX, _PX, False, "pixels"),
    "y2": (-_PX, _PX, False, "pixels"),
    "score": (-1000.0, 1000.0, False, "a detection confidence"),
    "frame": (0.0, 1e8, False, "a frame number"),
    "bb_left": (-_PX, _PX, False, "pixels"),
    "bb_top": (-_PX, _PX, False, "pixels"),
    "bb_width": (-_PX, _PX, False, "pixels"),
    "bb_height": (-_PX, _PX, False, "pixels"),
}

DEGENERATE_MAX_SHARE = 0.01  # the contract: up to 1 % of a file's rows are dropped
EMPTY_BOX = "empty_box"  # zero or negative width or height
OUTSIDE_IMAGE = "outside_image"  # wholly outside the image


@dataclass(frozen=True)
class CameraTracks:
    """A camera-track file as read: the usable rows, how many rows the file had, and the
    degenerate rows dropped per reason (``empty_box``, ``outside_image``)."""

    tracks: pd.DataFrame
    rows_read: int
    dropped: dict[str, int] = field(default_factory=dict)


# ------------------------------------------------------------------ reading tables


def _table_error(path: Path, exc: Exception) -> InputError:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if "Expected" in text and "fields" in text:  # C error: Expected 7 fields in line 3, saw 8
        text += (
            " (a row has more values than the header has column names; a comma too many "
            "at the end of some rows only?)"
        )
    return InputError(f"cannot be read as a table: {text}", file=str(path))


def _csv_header(path: Path) -> list[str]:
    """The header row's names as written (pandas would rename a duplicate to 'x.1')."""
    with path.open(encoding="utf-8-sig", errors="replace", newline="") as fh:
        for _ in range(1000):
            line = fh.readline(1_000_000)  # a header is not a megabyte long
            if not line:
                break
            if line.strip():  # pandas skips blank lines before the header too
                return [c.strip() for c in next(csv.reader([line]), [])]
    return []


def _read_csv(path: Path) -> pd.DataFrame:
    names = _csv_header(path)
    _refuse_duplicate_names(names, path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", pd.errors.ParserWarning)
        try:
            # index_col=False: a trailing comma on every row is an empty value at the end,
            # not a shift of every column by one (pandas' default takes it as an index)
            return pd.read_csv(
                path, dtype={"track_id": str, "class": str}, index_col=False, low_memory=False
            )
        except pd.errors.ParserWarning:
            raise InputError(
                "the data rows have more values than the header has column names "
                f"({len(names)}: {', '.join(names)}); a value without a column name "
                "would be lost",
                file=str(path),
            ) from None


def _refuse_duplicate_names(names: Sequence[str], path: Path) -> None:
    seen: set[str] = set()
    for name in names:
        if name in seen and name:
            raise InputError(
                "the header names this column twice (which one holds the data?)",
                file=str(path),
                column=name,
            )
        seen.add(name)


def _read_parquet(path: Path) -> pd.DataFrame:
    import pyarrow.parquet as pq

    names = [str(n).strip() for n in pq.read_schema(path).names]
    _refuse_duplicate_names(names, path)
    return pd.read_parquet(path)


def table_columns(path: str | Path) -> list[str]:
    """The column names of a CSV or Parquet table as its file writes them (its header
    or schema), without reading its rows; [] where the file cannot be read."""
    path = Path(path)
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            return [str(n).strip() for n in pq.read_schema(path).names]
        # pandas reads the header as it reads the file (compressed ones too)
        return [str(c).strip() for c in pd.read_csv(path, nrows=0, index_col=False).columns]
    except Exception:  # missing, unreadable or malformed: no columns to tell
        return []


def _read_table(path: Path) -> pd.DataFrame:
    check_input_file(path)
    if path.stat().st_size == 0:
        raise InputError("the file is empty", file=str(path))
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            df = _read_parquet(path)
        else:
            df = _read_csv(path)
    except InputError:
        raise
    except Exception as exc:  # a parser's failure on malformed bytes: the file is unreadable
        raise _table_error(path, exc) from None
    if len(df) == 0:
        raise InputError("the file has a header but no rows", file=str(path))
    df.columns = [str(c).strip() for c in df.columns]
    _refuse_duplicate_names(list(df.columns), path)
    return df


# ------------------------------------------------------------------ cell checks


def _label(labels: dict[str, str] | None, col: str) -> str:
    return (labels or {}).get(col, col)


def _numeric(
    df: pd.DataFrame,
    columns: Sequence[str],
    file: str,
    required: bool,
    labels: dict[str, str] | None = None,
) -> None:
    """Each column converted to finite floats within ``BOUNDS``, or an InputError naming
    the first bad row. A blank optional cell stays NaN ("not known")."""
    for col in columns:
        if col not in df.columns:
            if required:
                raise InputError(
                    f"missing required column (expected columns {', '.join(columns)}; "
                    f"got {', '.join(map(str, df.columns))})",
                    file=file,
                    column=_label(labels, col),
                )
            continue
        kind = df[col].dtype.kind
        if kind in "mMb":  # datetimes, durations, booleans: not numbers in the contract's units
            raise InputError(
                f"expected numbers, got a column of {df[col].dtype} "
                "(timestamps are seconds, boxes pixels, sizes metres)",
                file=file,
                row=_row_at(df, 0),
                column=_label(labels, col),
            )
        raw = df[col]
        if raw.dtype == object:  # pandas leaves " 1.5" (spaces) as text
            raw = raw.map(lambda v: v.strip() if isinstance(v, str) else v)
        values = _floats(raw)
        bad = ~np.isfinite(values)
        if not required:  # a blank optional cell means "not known": the prior is used
            bad &= ~_blank(df[col])
        if bad.any():
            i = _first(bad)
            raise InputError(
                f"expected a finite number, got {df[col].iloc[i]!r}",
                file=file,
                row=_row_at(df, i),
                column=_label(labels, col),
            )
        _bounded(values, col, file, df, labels)
        df[col] = values


def _floats(s: pd.Series) -> np.ndarray:
    """Floats of a column; NaN where a cell is no number (or one beyond a float)."""
    try:
        return pd.to_numeric(s, errors="coerce").to_numpy(dtype=float)
    except (OverflowError, TypeError, ValueError):  # an integer of 400 digits, ...
        return np.array([_float(v) for v in s], dtype=float)


def _float(v: object) -> float:
    try:
        return float(v)  # type: ignore[arg-type]
    except (OverflowError, TypeError, ValueError):
        return math.nan


def _blank(s: pd.Series) -> np.ndarray:
    blank = s.isna().to_numpy()
    if s.dtype == object:
        blank |= s.map(lambda v: isinstance(v, str) and not v.strip()).to_numpy(dtype=bool)
    return blank


def _bounded(
    values: np.ndarray, col: str, file: str, df: pd.DataFrame, labels: dict[str, str] | None
) -> None:
    if col not in BOUNDS:
        return
    lo, hi, lo_open, what = BOUNDS[col]
    with np.errstate(invalid="ignore"):
        bad = ((values <= lo) if lo_open else (values < lo)) | (values > hi)
    if not bad.any():
        return
    i = _first(bad)
    v = float(values[i])
    hint = ""
    if col == "timestamp" and 1e11 < abs(v) < 1e14:
        hint = "; milliseconds? the contract's timestamps are seconds"
    elif col == "timestamp" and abs(v) >= 1e14:
        hint = "; microseconds or nanoseconds? the contract's timestamps are seconds"
    span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
    raise InputError(
        f"expected a value in {span}{f' ({what})' if what else ''}, got {v!r}{hint}",
        file=file,
        row=_row_at(df, i),
        column=_label(labels, col),
    )


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _row_at(df: pd.DataFrame, i: int) -> int:
    """The file's 1-based data row of the i-th remaining row."""
    return int(df["row"].iloc[i]) if "row" in df.columns else i + 1


def _check_ids(df: pd.DataFrame, file: str) -> None:
    _check_id_cells(df, file)
    dup = df.duplicated(["timestamp", "track_id"]).to_numpy()
    if dup.any():
        raise duplicate_error(df, _first(dup), file)


def _check_id_cells(df: pd.DataFrame, file: str) -> None:
    """Every track_id present and not blank; normalised to stripped strings."""
    if "track_id" not in df.columns:
        raise InputError("missing required column", file=file, column="track_id")
    ids = df["track_id"]
    text = ids.astype(str).str.strip()
    missing = ids.isna().to_numpy() | (text == "").to_numpy()
    if missing.any():
        raise InputError(
            "empty track_id", file=file, row=_row_at(df, _first(missing)), column="track_id"
        )
    df["track_id"] = text


def duplicate_error(df: pd.DataFrame, i: int, file: str) -> InputError:
    """The refusal of the i-th row of ``df``, which repeats an earlier row's
    (timestamp, track_id)."""
    return InputError(
        f"duplicate row for track {df['track_id'].iloc[i]!r} at timestamp "
        f"{float(df['timestamp'].iloc[i])!r}",
        file=file,
        row=_row_at(df, i),
        column="track_id",
    )


def _start(df: pd.DataFrame, file: str) -> pd.DataFrame:
    if len(df) == 0:
        raise InputError("no rows", file=file)
    df = df.reset_index(drop=True)
    df["row"] = np.arange(1, len(df) + 1)
    return df


def _finish(df: pd.DataFrame) -> pd.DataFrame:
    return df.sort_values(["track_id", "timestamp"], kind="stable").reset_index(drop=True)


def validate_reference_tracks(
    df: pd.DataFrame, file: str = "<reference>", *, motion: str = "required"
) -> pd.DataFrame:
    """Check and normalise a reference-track table (a copy is returned). ``motion``:
    "required" (``heading_deg`` and ``speed_mps`` must be columns of the file, as the
    contract says) or "trace" (a probe GNSS log: a column of the two that the file
    lacks is derived from the positions, ``roadsync.io.trace``; one that it has is
    checked as usual)."""
    if motion not in ("required", "trace"):
        raise ValueError(f"motion: expected required or trace, got {motion!r}")
    df = _start(df.copy(), file)
    derive = motion == "trace" and any(c not in df.columns for c in MOTION_COLUMNS)
    given = [c for c in REFERENCE_COLUMNS if c != "track_id"]
    if derive:
        given = [c for c in given if c not in MOTION_COLUMNS or c in df.columns]
    _numeric(df, given, file, required=True)
    _numeric(df, REFERENCE_OPTIONAL, file, required=False)
    _check_ids(df, file)
    if derive:
        df = motion_from_trace(df)
    df["heading_deg"] = df["heading_deg"] % 360.0
    return _finish(df)


# ------------------------------------------------------------------ camera rows


def _degenerate(
    df: pd.DataFrame, image_size: tuple[int, int] | None
) -> tuple[np.ndarray, np.ndarray]:
    """(empty box, wholly outside the image) masks of the rows."""
    x1, y1, x2, y2 = (df[c].to_numpy(float) for c in ("x1", "y1", "x2", "y2"))
    empty = (x1 >= x2) | (y1 >= y2)
    if image_size is None:
        return empty, np.zeros(len(df), dtype=bool)
    w, h = image_size
    outside = ~empty & ((x2 <= 0) | (y2 <= 0) | (x1 >= w) | (y1 >= h))
    return empty, outside


def _degenerate_error(
    df: pd.DataFrame,
    empty: np.ndarray,
    outside: np.ndarray,
    file: str,
    image_size: tuple[int, int] | None,
    labels: dict[str, str] | None,
    why: str,
) -> InputError:
    i = _first(empty | outside)
    r = df.iloc[i]
    if empty[i]:
        lo, hi = ("x1", "x2") if r["x1"] >= r["x2"] else ("y1", "y2")
        if labels:  # MOTChallenge: the size column is at fault
            col = labels["x2" if lo == "x1" else "y2"]
            msg = f"expected a box size > 0, got {col}={float(r[hi] - r[lo])!r}"
        else:
            col = lo
            msg = f"expected {lo} < {hi}, got {lo}={float(r[lo])!r}, {hi}={float(r[hi])!r}"
    else:
        w, h = image_size or (0, 0)
        col = _label(labels, "x1")
        msg = (
            f"box ({r['x1']:g}, {r['y1']:g}, {r['x2']:g}, {r['y2']:g}) lies wholly outside "
            f"the {w}x{h} image of the site file (pixels expected; are width and height "
            "right?)"
        )
    return InputError(f"{msg}; {why}", file=file, row=_row_at(df, i), column=col)


def _drop_degenerate(
    df: pd.DataFrame,
    file: str,
    image_size: tuple[int, int] | None,
    strict: bool,
    labels: dict[str, str] | None,
) -> tuple[pd.DataFrame, dict[str, int]]:
    empty, outside = _degenerate(df, image_size)
    n_bad, n = int(empty.sum() + outside.sum()), len(df)
    if n_bad == 0:
        return df, {}
    if strict:
        why = f"{n_bad} degenerate rows of {n} (--strict refuses any)"
        raise _degenerate_error(df, empty, outside, file, image_size, labels, why)
    if n_bad > DEGENERATE_MAX_SHARE * n:
        why = (
            f"{n_bad} of the file's {n} rows ({100.0 * n_bad / n:.1f} %) are degenerate, "
            f"more than the {100 * DEGENERATE_MAX_SHARE:g} % that are dropped"
        )
        raise _degenerate_error(df, empty, outside, file, image_size, labels, why)
    dropped = {k: int(m.sum()) for k, m in ((EMPTY_BOX, empty), (OUTSIDE_IMAGE, outside))}
    dropped = {k: v for k, v in dropped.items() if v}
    log.warning(
        "%s: dropped %d degenerate rows of %d (%s; first: row %d)",
        file,
        n_bad,
        n,
        ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in dropped.items()),
        _row_at(df, _first(empty | outside)),
    )
    return df[~(empty | outside)].reset_index(drop=True), dropped


def _within_image(
    df: pd.DataFrame, file: str, image_size: tuple[int, int], labels: dict[str, str] | None
) -> None:
    """Every box edge within one image size of the image's border (a box cut by the
    border is a vehicle leaving the view; one reaching far beyond it is not a box)."""
    w, h = image_size
    for col, size in (("x1", w), ("x2", w), ("y1", h), ("y2", h)):
        v = df[col].to_numpy(float)
        bad = (v < -size) | (v > 2 * size)
        if bad.any():
            i = _first(bad)
            raise InputError(
                f"expected pixels within one image size of the {w}x{h} image "
                f"([{-size}, {2 * size}]), got {float(v[i])!r}",
                file=file,
                row=_row_at(df, i),
                column=_label(labels, col),
            )


def _validate_camera(
    df: pd.DataFrame,
    file: str,
    image_size: tuple[int, int] | None = None,
    strict: bool = False,
    keep_degenerate: bool = False,
    labels: dict[str, str] | None = None,
) -> CameraTracks:
    if "row" not in df.columns or labels is None:
        df = _start(df.copy(), file)
    _check_camera_cells(df, file, labels)
    n = len(df)
    dropped: dict[str, int] = {}
    if not keep_degenerate:
        df, dropped = _drop_degenerate(df, file, image_size, strict, labels)
        if len(df) == 0:
            raise InputError("no rows left once degenerate boxes are dropped", file=file)
        if image_size is not None:
            _within_image(df, file, image_size, labels)
    _check_ids(df, file)
    return CameraTracks(_finish(df), n, dropped)


def _check_camera_cells(df: pd.DataFrame, file: str, labels: dict[str, str] | None) -> None:
    _numeric(df, [c for c in CAMERA_COLUMNS if c != "track_id"], file, True, labels)
    _numeric(df, CAMERA_OPTIONAL, file, required=False)


def check_camera_rows(
    df: pd.DataFrame, file: str, *, labels: dict[str, str] | None = None
) -> pd.DataFrame:
    """Check a part of a camera-track file in place, in the file's order: every number
    and track id as :func:`read_camera_track_file` with ``keep_degenerate`` checks them
    (refusals name ``df['row']``, the file's 1-based data row; ``labels``: the names of
    the file's own columns, MOTChallenge's). Not checked here: rows that repeat an
    earlier row's (timestamp, track_id) anywhere in the file (:func:`duplicate_error`
    names one), which needs the rows before the part. Returns ``df``."""
    _check_camera_cells(df, file, labels)
    _check_id_cells(df, file)
    return df


def validate_camera_table(
    df: pd.DataFrame,
    file: str = "<camera>",
    *,
    image_size: tuple[int, int] | None = None,
    strict: bool = False,
    keep_degenerate: bool = False,
) -> CameraTracks:
    """Check and normalise a camera-track table, with the counts of
    :func:`read_camera_track_file` (same arguments)."""
    return _validate_camera(df, file, image_size, strict, keep_degenerate)


def validate_camera_tracks(
    df: pd.DataFrame,
    file: str = "<camera>",
    *,
    image_size: tuple[int, int] | None = None,
    strict: bool = False,
) -> pd.DataFrame:
    """Check and normalise a camera-track table (a copy is returned); degenerate rows
    are dropped (up to 1 %) as the module says."""
    return _validate_camera(df, file, image_size, strict).tracks


def read_reference_tracks(path: str | Path, *, motion: str = "required") -> pd.DataFrame:
    """Read a reference-track file (CSV or Parquet); ``motion`` as for
    :func:`validate_reference_tracks` ("trace" for a ``kind: gnss`` reference)."""
    p = Path(path)
    return validate_reference_tracks(_read_table(p), str(p), motion=motion)


def check_mot_fps(path: Path, fps: float | None) -> float:
    """The frame rate of a MOTChallenge file, or a refusal of it."""
    if fps is None or not 0 < fps <= 1000:
        raise InputError(
            f"MOTChallenge frames need 'fps' (> 0, at most 1000) in the site file, got {fps!r}",
            file=str(path),
            column="fps",
        )
    return float(fps)


MOT_LABELS = {
    "timestamp": "frame",
    "x1": "bb_left",
    "y1": "bb_top",
    "x2": "bb_width",
    "y2": "bb_height",
}


def _read_mot(path: Path, fps: float | None, start_time: float) -> pd.DataFrame:
    """MOTChallenge text as a table of the contract's columns (with ``row``)."""
    fps = check_mot_fps(path, fps)
    check_input_file(path)
    if path.stat().st_size == 0:
        raise InputError("the file is empty", file=str(path))
    try:
        raw = pd.read_csv(path, **MOT_CSV_OPTIONS)
    except Exception as exc:  # a parser's failure on malformed bytes: the file is unreadable
        raise mot_table_error(path, exc) from None
    return mot_rows(_start(mot_fields(raw, path), str(path)), str(path), fps, start_time)


# how pandas reads MOTChallenge text: every field as text, nothing taken as "missing"
MOT_CSV_OPTIONS: dict[str, object] = {
    "header": None,
    "dtype": str,
    "skipinitialspace": True,
    "keep_default_na": False,
}
MOT_FIELDS = ("frame", "track_id", "bb_left", "bb_top", "bb_width", "bb_height", "conf")


def mot_table_error(path: Path, exc: Exception) -> InputError:
    """A parser's failure on a MOTChallenge file, naming the file."""
    msg = _table_error(path, exc).reason.replace("as a table", "as MOTChallenge text")
    return InputError(msg, file=str(path))


def mot_fields(raw: pd.DataFrame, path: Path) -> pd.DataFrame:
    """The first seven fields of MOTChallenge rows read without a header, named
    (``MOT_FIELDS``); fewer than six are refused."""
    if raw.shape[1] < 6:
        raise InputError(
            f"expected at least 6 comma-separated fields "
            f"(frame,id,bb_left,bb_top,bb_width,bb_height), got {raw.shape[1]}",
            file=str(path),
        )
    raw = raw.iloc[:, : min(7, raw.shape[1])].copy()
    raw.columns = list(MOT_FIELDS[: raw.shape[1]])
    return raw


def mot_rows(raw: pd.DataFrame, file: str, fps: float, start_time: float) -> pd.DataFrame:
    """MOTChallenge fields (``mot_fields``, numbered by ``row``) as the contract's
    camera columns: frames to timestamps, widths and heights to box corners."""
    _numeric(raw, ["frame", "bb_left", "bb_top", "bb_width", "bb_height"], file, True)
    out = pd.DataFrame(
        {
            "timestamp": start_time + (raw["frame"] - 1.0) / fps,
            "track_id": raw["track_id"],
            "x1": raw["bb_left"],
            "y1": raw["bb_top"],
            "x2": raw["bb_left"] + raw["bb_width"],
            "y2": raw["bb_top"] + raw["bb_height"],
            "row": raw["row"],
        }
    )
    if "conf" in raw.columns:
        conf = raw["conf"].where(~_blank(raw["conf"]), None)
        out["score"] = _floats(conf)
        bad = out["score"].isna().to_numpy() & ~_blank(raw["conf"])
        if bad.any():
            i = _first(bad)
            raise InputError(
                f"expected a finite number, got {raw['conf'].iloc[i]!r}",
                file=file,
                row=_row_at(raw, i),
                column="conf",
            )
    return out


def read_camera_track_file(
    path: str | Path,
    *,
    fps: float | None = None,
    start_time: float | None = None,
    image_size: tuple[int, int] | None = None,
    strict: bool = False,
    keep_degenerate: bool = False,
) -> CameraTracks:
    """Read a camera-track file (CSV, Parquet or MOTChallenge ``.txt``) with the count of
    rows read and of degenerate rows dropped per reason.

    ``image_size`` (width, height): boxes wholly outside it are degenerate and box edges
    must lie within one image size of it. ``strict``: refuse any degenerate row.
    ``keep_degenerate``: keep every row (for ``localize``, which answers every row and
    flags the ones it cannot place).
    """
    p = Path(path)
    if p.suffix.lower() == ".txt":
        t0 = 0.0 if start_time is None else start_time
        df = _read_mot(p, fps, t0)
        labels: dict[str, str] | None = MOT_LABELS
    else:
        df, labels = _read_table(p), None
    return _validate_camera(df, str(p), image_size, strict, keep_degenerate, labels)


def read_camera_tracks(
    path: str | Path,
    *,
    fps: float | None = None,
    start_time: float | None = None,
    image_size: tuple[int, int] | None = None,
    strict: bool = False,
) -> pd.DataFrame:
    """Read a camera-track file: CSV, Parquet or MOTChallenge text (``.txt``); degenerate
    rows dropped up to 1 % (see :func:`read_camera_track_file` for the counts)."""
    return read_camera_track_file(
        path, fps=fps, start_time=start_time, image_size=image_size, strict=strict
    ).tracks
