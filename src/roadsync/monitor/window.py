"""Track files that grow, read as they grow, and the sliding window the monitor keeps.

:class:`GrowingTable` reads a CSV file that a tracker appends to (each poll reads the
complete lines written since the last one) or a folder of chunk files (CSV or Parquet,
each read once, in the order of their names, when it appears). Every new part is
checked with the rules of :mod:`roadsync.io.tracks` (a refusal names the file, the row
within the whole file and the column). :class:`SlidingWindow` keeps the rows of the
last ``span_s`` seconds and nothing older, so memory is bounded by the window however
long the stream runs.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from roadsync.errors import InputError
from roadsync.io.tracks import (
    check_camera_rows,
    read_camera_track_file,
    read_reference_tracks,
    validate_reference_tracks,
)

__all__ = ["GrowingTable", "SlidingWindow"]

Kind = Literal["camera", "reference"]
_SUFFIXES = (".csv", ".parquet", ".pq")


class GrowingTable:
    """New rows of a growing CSV file, or of new chunk files in a folder, at each
    :meth:`poll`; ``kind`` says which rules check them (camera boxes, or reference
    tracks)."""

    def __init__(self, path: str | Path, kind: Kind) -> None:
        self.path = Path(path)
        self.kind = kind
        self._offset = 0  # bytes of the file read (complete lines)
        self._header: list[str] | None = None
        self._rows = 0  # data rows read so far (for row numbers in refusals)
        self._seen: set[str] = set()  # chunk files read

    def poll(self, max_bytes: int = 4 << 20) -> pd.DataFrame | None:
        """The rows added since the last poll (None: none yet): of a file at most
        ``max_bytes`` (the rest at the next poll), of a folder one new chunk file."""
        if self.path.is_dir():
            return self._poll_folder()
        if not self.path.exists():
            return None  # not written yet: a follower waits for it
        return self._poll_file(max_bytes)

    def _poll_folder(self) -> pd.DataFrame | None:
        for f in sorted(self.path.iterdir()):
            if f.name in self._seen or f.suffix.lower() not in _SUFFIXES or f.name[0] == ".":
                continue
            self._seen.add(f.name)
            if self.kind == "camera":
                return read_camera_track_file(f).tracks
            return read_reference_tracks(f)
        return None

    def _poll_file(self, max_bytes: int) -> pd.DataFrame | None:
        with open(self.path, "rb") as fh:
            fh.seek(self._offset)
            data = fh.read(max_bytes)
        end = data.rfind(b"\n")
        if end < 0:
            return None  # no complete line yet
        data = data[: end + 1]
        self._offset += len(data)
        if self._header is None:
            first, _, data = data.partition(b"\n")
            self._header = [c.strip() for c in first.decode("utf-8").split(",")]
        if not data.strip():
            return None
        try:
            df = pd.read_csv(io.BytesIO(data), header=None, names=self._header)
        except (ValueError, pd.errors.ParserError) as exc:
            raise InputError(f"cannot read the new rows: {exc}", file=str(self.path)) from None
        first_row = self._rows
        self._rows += len(df)
        return self._checked(df, first_row)

    def _checked(self, df: pd.DataFrame, first_row: int) -> pd.DataFrame:
        if self.kind == "camera":
            df["row"] = np.arange(first_row + 1, first_row + len(df) + 1)
            return check_camera_rows(df, str(self.path)).drop(columns="row")
        try:
            return validate_reference_tracks(df, str(self.path)).drop(columns="row")
        except InputError as exc:  # its rows count from this part's first
            row = None if exc.row is None else exc.row + first_row
            raise InputError(exc.reason, file=str(self.path), row=row, column=exc.column) from None


class SlidingWindow:
    """The rows of the last ``span_s`` seconds (by ``timestamp``, as given) of a stream."""

    def __init__(self, span_s: float) -> None:
        if not span_s > 0:
            raise ValueError(f"span_s: expected > 0, got {span_s}")
        self.span_s = float(span_s)
        self.rows = pd.DataFrame()
        self.latest = -np.inf
        self.max_rows = 0  # the most rows held at once

    def push(self, df: pd.DataFrame | None) -> None:
        if df is None or df.empty:
            return
        self.latest = max(self.latest, float(df["timestamp"].max()))
        rows = df if self.rows.empty else pd.concat([self.rows, df], ignore_index=True)
        keep = rows["timestamp"].to_numpy(float) >= self.latest - self.span_s
        self.rows = rows[keep].reset_index(drop=True)
        self.max_rows = max(self.max_rows, len(rows))

    def between(self, t0: float, t1: float, offset_s: float = 0.0) -> pd.DataFrame:
        """Rows with ``t0 <= timestamp - offset_s < t1``."""
        if self.rows.empty:
            return self.rows
        t = self.rows["timestamp"].to_numpy(float) - offset_s
        return self.rows[(t >= t0) & (t < t1)]
