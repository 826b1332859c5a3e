"""Streaming ``localize``: a track file read, checked, localised and written chunk by chunk.

A day of one camera's detections does not fit in memory as one table; this module reads
it in chunks (CSV through pyarrow's streaming reader, Parquet by record batches,
MOTChallenge text like CSV), checks every chunk with the rules of
:mod:`roadsync.io.tracks` (a refusal names the file, the row within the whole file and
the column), localises it and writes its output rows as it goes (CSV or Parquet, by the
output's suffix) into a temporary file that is renamed at the end (:mod:`.atomic`: a
failure leaves neither output nor temporary file).

**Track context.** The localiser uses each track's neighbouring rows (headings of travel
over +-1.5 s, boxes cut by the image border bridged from their track, and whatever a
smoother or size estimate wants), so a chunk is never localised alone
(:class:`ContextWindow`): the rows of the last ``context_s`` seconds before the rows
being written are localised with them (and not written again), and the rows of the last
``lookahead_s`` seconds read so far are held back and written with a later chunk, once
the rows after them are known. Every row is thus localised with at least ``context_s``
of the file before it and ``lookahead_s`` after it (less only at the file's start and
end), and the output is one row per input row, in the input's order. A track that goes
on also keeps its first ``context_s`` seconds (a vehicle queued longer than the context
keeps its approach, where its heading of travel and its size show). What the windows
cannot give is what lies further away: a vehicle that stands for longer than the
look-ahead at the file's (or its track's) start takes its heading from the lane's
traffic within the windows, not from where it drives off minutes later.

**Order.** Streaming needs the rows roughly in time order, as trackers write them. A row
more than ``context_s`` earlier than a row above it (a file sorted by track, say) cannot
be given its context; the file is then localised as one whole table instead (memory
grows with the file, as before streaming), and :class:`StreamSummary` says why.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from roadsync.errors import InputError, OutputError, check_input_file
from roadsync.io.atomic import atomic_write
from roadsync.io.tracks import (
    CAMERA_COLUMNS,
    CAMERA_OPTIONAL,
    MOT_CSV_OPTIONS,
    MOT_FIELDS,
    MOT_LABELS,
    _csv_header,
    _refuse_duplicate_names,
    _table_error,
    check_camera_rows,
    check_mot_fps,
    duplicate_error,
    mot_fields,
    mot_rows,
    mot_table_error,
)

if TYPE_CHECKING:
    import pyarrow as pa

    from roadsync.io.cameras_json import CalibratedCamera

__all__ = [
    "CHUNK_ROWS",
    "CONTEXT_S",
    "LOOKAHEAD_S",
    "ContextWindow",
    "NotInTimeOrder",
    "StreamSummary",
    "localize_stream",
    "read_camera_chunks",
]

log = logging.getLogger(__name__)

CHUNK_ROWS = 500_000  # rows read, checked and localised at a time
# Seconds of rows localised with those written, before them (context) and after them
# (look-ahead, held back until read). A red light's length: a vehicle queued that long
# keeps its approach and its driving off, where its heading and (without a class) its
# size show. Measured (benchmarks/bench_localize_cli.py, 5,000-row chunks: an edge every
# 20 s): 60/60 s within 0.3 % of the whole file's RMSE on the class-free intersection,
# 10/5 s up to 3.5 times it; each call localises these rows once more (at 230 rows/s
# and 500,000-row chunks, 5 % more work).
CONTEXT_S = 60.0
LOOKAHEAD_S = 60.0

OUTPUT_FIRST = ("timestamp", "track_id", "lat", "lon")  # the contract's columns, in order
# the columns read from a camera-track file (others are not the localiser's)
_READ = (*CAMERA_COLUMNS, *CAMERA_OPTIONAL, "class")
# what pandas takes as a missing value (its read_csv defaults), so that the streaming
# reader reads a cell as the whole-file reader does
_PANDAS_NA = (
    "",
    "#N/A",
    "#N/A N/A",
    "#NA",
    "-1.#IND",
    "-1.#QNAN",
    "-NaN",
    "-nan",
    "1.#IND",
    "1.#QNAN",
    "<NA>",
    "N/A",
    "NA",
    "NULL",
    "NaN",
    "None",
    "n/a",
    "nan",
    "null",
)
_BLOCK_BYTES = 1 << 22  # pyarrow's CSV block: about 60,000 rows of a camera-track file


# ------------------------------------------------------------------------ reading


def read_camera_chunks(
    path: str | Path,
    *,
    chunk_rows: int = CHUNK_ROWS,
    fps: float | None = None,
    start_time: float | None = None,
) -> Iterator[pd.DataFrame]:
    """The rows of a camera-track file (CSV, Parquet or MOTChallenge ``.txt``) in chunks
    of about ``chunk_rows``, in the file's order, each checked as
    :func:`~roadsync.io.tracks.read_camera_track_file` with ``keep_degenerate`` checks
    a file (every number, every track id; repeated (timestamp, track_id) pairs are the
    caller's, see :class:`ContextWindow`), with a ``row`` column: the file's 1-based
    data row. An empty file, or one without rows, is refused as that reader refuses it.
    """
    p = Path(path)
    check_input_file(p)
    if p.stat().st_size == 0:
        raise InputError("the file is empty", file=str(p))
    suffix = p.suffix.lower()
    n = max(1, int(chunk_rows))
    labels: dict[str, str] | None = None
    if suffix == ".txt":
        rate = check_mot_fps(p, fps)
        t0 = 0.0 if start_time is None else float(start_time)
        labels = MOT_LABELS
        raw: Iterator[pd.DataFrame] = _mot_chunks(p, n, rate, t0)
    elif suffix in (".parquet", ".pq"):
        raw = _parquet_chunks(p, n)
    else:
        raw = _csv_chunks(p, n)
    rows = 0
    for chunk in raw:
        rows += len(chunk)
        yield check_camera_rows(chunk, str(p), labels=labels)
    if rows == 0:
        raise InputError("the file has a header but no rows", file=str(p))


def _numbered(df: pd.DataFrame, first: int) -> pd.DataFrame:
    """``df`` (a fresh RangeIndex) with ``row``: the file's data rows from ``first + 1``."""
    df = df.reset_index(drop=True)
    df["row"] = np.arange(first + 1, first + len(df) + 1)
    return df


def _rebatch(batches: Iterator[pa.RecordBatch], n: int) -> Iterator[pa.Table]:
    """Record batches as tables of ``n`` rows each (the last one fewer)."""
    import pyarrow as pa

    held: list[pa.RecordBatch] = []
    count = 0
    for b in batches:
        held.append(b)
        count += b.num_rows
        while count >= n:
            table = pa.Table.from_batches(held)
            yield table.slice(0, n)
            rest = table.slice(n)
            held, count = rest.to_batches(), rest.num_rows
    if count:
        yield pa.Table.from_batches(held)


def _to_pandas(table: pa.Table) -> pd.DataFrame:
    return table.to_pandas(split_blocks=True)


def _read_failure(path: Path, exc: Exception, mot: bool = False) -> InputError:
    if isinstance(exc, InputError):
        return exc
    if mot:
        return mot_table_error(path, exc)
    return _table_error(path, exc)


def _csv_chunks(path: Path, n: int) -> Iterator[pd.DataFrame]:
    """CSV through pyarrow's streaming reader; where pyarrow reads a file differently
    from pandas (a trailing comma on every row, a cell that is no number), the rest of
    the file through pandas' chunked reader, as the whole-file reader reads it."""
    import pyarrow as pa

    names = _csv_header(path)
    _refuse_duplicate_names(names, path)
    _check_header(names, path)
    done = 0
    try:
        reader = _open_csv(path, _raw_header(path))
        if reader is not None:
            for table in _rebatch(iter(reader), n):
                df = _to_pandas(table)
                df.columns = [str(c).strip() for c in df.columns]
                yield _numbered(df, done)
                done += len(df)
            return
    except StopIteration:
        return
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, UnicodeDecodeError) as exc:
        # not a failure: pyarrow reads this file otherwise than the whole-file reader
        # (tested: a trailing comma on every row, text in a box); the rest of it goes
        # through pandas below, from the first row not yet yielded
        log.info("%s: read by pandas from row %d on (%s)", path, done + 1, exc)
    except OSError as exc:
        raise _read_failure(path, exc) from None
    yield from _pandas_csv_chunks(path, n, done, names)


def _check_header(names: Sequence[str], path: Path) -> None:
    """A required column missing from the header, refused as the whole-file reader
    refuses it (naming every column the file has)."""
    for col in (*[c for c in CAMERA_COLUMNS if c != "track_id"], "track_id"):
        if col not in names:
            if col == "track_id":
                raise InputError("missing required column", file=str(path), column=col)
            need = [c for c in CAMERA_COLUMNS if c != "track_id"]
            raise InputError(
                f"missing required column (expected columns {', '.join(need)}; "
                f"got {', '.join(names)})",
                file=str(path),
                column=col,
            )


def _raw_header(path: Path) -> list[str]:
    """The header's names as pyarrow keys them (not stripped)."""
    with path.open(encoding="utf-8-sig", errors="replace", newline="") as fh:
        for _ in range(1000):
            line = fh.readline(1_000_000)
            if not line:
                break
            if line.strip():
                return next(csv.reader([line]), [])
    return []


def _open_csv(path: Path, raw_names: Sequence[str]) -> Any:
    """pyarrow's streaming CSV reader with the contract's column types, reading only the
    columns the localiser uses; None for a file with no data row."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    def options(keys: Sequence[str]) -> Any:
        types: dict[str, pa.DataType] = {}
        for key in keys:
            name = str(key).strip()
            if name in ("track_id", "class"):
                types[key] = pa.string()
            elif name in _READ:
                types[key] = pa.float64()
        include = [k for k in keys if str(k).strip() in _READ]
        return pacsv.ConvertOptions(
            column_types=types,
            include_columns=include,
            null_values=list(_PANDAS_NA),
            strings_can_be_null=True,
        )

    read = pacsv.ReadOptions(use_threads=False, block_size=_BLOCK_BYTES)
    try:
        reader = pacsv.open_csv(path, read_options=read, convert_options=options(raw_names))
    except StopIteration:
        return None
    seen = list(reader.schema.names)
    if sorted(seen) != sorted(k for k in raw_names if str(k).strip() in _READ):
        # pyarrow saw the header otherwise (a byte-order mark, quotes): key by its names
        header = _arrow_header(path)
        reader = pacsv.open_csv(path, read_options=read, convert_options=options(header))
    return reader


def _arrow_header(path: Path) -> list[str]:
    import pyarrow.csv as pacsv

    read = pacsv.ReadOptions(use_threads=False, block_size=1 << 16)
    reader = pacsv.open_csv(
        path,
        read_options=read,
        convert_options=pacsv.ConvertOptions(column_types={}, strings_can_be_null=True),
    )
    return list(reader.schema.names)


def _pandas_csv_chunks(
    path: Path, n: int, skip: int, names: Sequence[str]
) -> Iterator[pd.DataFrame]:
    """pandas' chunked reader with the whole-file reader's options, from data row
    ``skip + 1`` on."""

    def guarded(read: Callable[[], Any]) -> Any:
        # a value beyond the header's names is an error, as in the whole-file reader
        # (the filter is set around each read only, never while the caller runs)
        with warnings.catch_warnings():
            warnings.simplefilter("error", pd.errors.ParserWarning)
            try:
                return read()
            except pd.errors.ParserWarning:
                raise InputError(
                    "the data rows have more values than the header has column names "
                    f"({len(names)}: {', '.join(names)}); a value without a column name "
                    "would be lost",
                    file=str(path),
                ) from None
            except (InputError, StopIteration):
                raise
            except pd.errors.EmptyDataError:
                raise StopIteration from None
            except Exception as exc:  # a parser's failure on malformed bytes
                raise _read_failure(path, exc) from None

    options: dict[str, Any] = {"dtype": {"track_id": str, "class": str}, "index_col": False}
    try:
        reader = guarded(lambda: pd.read_csv(path, chunksize=n, **options))
    except StopIteration:
        return
    done = 0
    with reader:
        while True:
            try:
                df = guarded(reader.__next__)
            except StopIteration:
                return
            first, done = done, done + len(df)
            if done <= skip:
                continue
            df = df.iloc[max(0, skip - first) :]
            df.columns = [str(c).strip() for c in df.columns]
            yield _numbered(df[[c for c in df.columns if c in _READ]], max(first, skip))


def _parquet_chunks(path: Path, n: int) -> Iterator[pd.DataFrame]:
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path)
        raw = [str(x) for x in pf.schema_arrow.names]
    except Exception as exc:
        raise _table_error(path, exc) from None
    _refuse_duplicate_names([x.strip() for x in raw], path)
    _check_header([x.strip() for x in raw], path)
    columns = [x for x in raw if x.strip() in _READ]
    done = 0
    batches = pf.iter_batches(batch_size=n, columns=columns, use_threads=False)
    while True:
        try:
            batch = next(batches)
        except StopIteration:
            return
        except Exception as exc:
            raise _table_error(path, exc) from None
        df = batch.to_pandas(split_blocks=True)
        df.columns = [str(c).strip() for c in df.columns]
        yield _numbered(df, done)
        done += len(df)


def _mot_chunks(path: Path, n: int, fps: float, start_time: float) -> Iterator[pd.DataFrame]:
    """MOTChallenge text: pyarrow's streaming reader where it reads the file as pandas
    would (every row with the same number of fields), else pandas' chunked reader."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    done = 0
    file = str(path)
    try:
        read = pacsv.ReadOptions(
            use_threads=False, block_size=_BLOCK_BYTES, autogenerate_column_names=True
        )
        reader = pacsv.open_csv(path, read_options=read)  # the number of fields only
        k = len(reader.schema.names)
        if k < 6:
            raise InputError(
                f"expected at least 6 comma-separated fields "
                f"(frame,id,bb_left,bb_top,bb_width,bb_height), got {k}",
                file=file,
            )
        names = [f"f{i}" for i in range(min(7, k))]
        types = {f: (pa.string() if i == 1 else pa.float64()) for i, f in enumerate(names)}
        reader = pacsv.open_csv(
            path,
            read_options=read,
            convert_options=pacsv.ConvertOptions(
                column_types=types,
                include_columns=names,
                null_values=[""],
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
            ),
        )
        for table in _rebatch(iter(reader), n):
            raw = _to_pandas(table)
            raw.columns = list(MOT_FIELDS[: raw.shape[1]])
            yield mot_rows(_numbered(raw, done), file, fps, start_time)
            done += len(raw)
        return
    except StopIteration:
        return
    except InputError:
        raise
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, UnicodeDecodeError) as exc:
        # not a failure: the rest of the file is read by pandas' chunked reader below,
        # from the first row not yet yielded, with the whole-file reader's rules
        log.info("%s: read by pandas from row %d on (%s)", path, done + 1, exc)
    except OSError as exc:
        raise _read_failure(path, exc, mot=True) from None
    try:
        reader = pd.read_csv(path, chunksize=n, **MOT_CSV_OPTIONS)  # type: ignore[call-overload]
        seen = 0
        with reader:
            for raw in reader:
                first, seen = seen, seen + len(raw)
                if seen <= done:
                    continue
                raw = mot_fields(raw.iloc[max(0, done - first) :], path)
                yield mot_rows(_numbered(raw, max(first, done)), file, fps, start_time)
    except pd.errors.EmptyDataError:
        return
    except InputError:
        raise
    except Exception as exc:
        raise _read_failure(path, exc, mot=True) from None


# ------------------------------------------------------------------------ context


class NotInTimeOrder(Exception):
    """A row is more than the context earlier than a row above it: the file cannot be
    streamed with its tracks' context."""

    def __init__(self, row: int, t: float, latest: float, context_s: float) -> None:
        self.row, self.t, self.latest, self.context_s = row, t, latest, context_s
        super().__init__(
            f"row {row} (timestamp {t!r}) is {latest - t:.6g} s earlier than a row above "
            f"it (timestamp {latest!r}), more than the {context_s:g} s of context"
        )


class ContextWindow:
    """The rows to localise together, chunk by chunk, so that every row is localised
    with the rows of ``context_s`` seconds before it and ``lookahead_s`` after it.

    ``push(chunk)`` (rows in the file's order, checked, with ``row``) returns the frame
    to localise and the slice of its rows to write now (or None when no row is ready);
    ``finish()`` the same for the rows held back at the end. A row is ready once a row
    ``lookahead_s`` later than it has been read, and only after every row above it (the
    output keeps the input's order). The frame holds the ready rows, the rows written
    before them within ``context_s`` of the earliest ready row, the first
    ``track_start_s`` seconds (default ``context_s``) of every track among those, and
    the rows held back (their look-ahead): at most the chunk, the rows of
    ``context_s + lookahead_s`` seconds and ``track_start_s`` seconds of each track seen
    in that time (for rows in time order).

    A row more than ``context_s`` earlier than a row above it raises
    :class:`NotInTimeOrder`; a row that repeats the (timestamp, track_id) of an earlier
    row an InputError (``file`` names the file). ``context_s`` infinite: every row is
    kept and localised once, by ``finish`` (the whole file as one table).
    """

    def __init__(
        self,
        context_s: float,
        lookahead_s: float,
        file: str = "<camera>",
        *,
        track_start_s: float | None = None,
    ) -> None:
        if not context_s >= 0 or not lookahead_s >= 0:
            raise ValueError("context_s and lookahead_s must be >= 0")
        self.context_s = float(context_s)
        self.lookahead_s = float(lookahead_s)
        # each track that goes on keeps its first seconds (default: the context's)
        self.track_start_s = self.context_s if track_start_s is None else float(track_start_s)
        self.file = file
        self._frame: pd.DataFrame | None = None  # rows kept, in the file's order
        self._written = 0  # how many of them (a prefix) were written
        self._latest = -math.inf  # the latest timestamp read
        self.max_rows = 0  # the most rows held at once (the frame localised)
        self._parts: list[pd.DataFrame] = []  # whole: the chunks, joined by finish()
        self._held = 0

    @property
    def rows_held(self) -> int:
        """How many rows are kept now (written context and rows held back)."""
        return self._held if self.whole else 0 if self._frame is None else len(self._frame)

    @property
    def whole(self) -> bool:
        return math.isinf(self.context_s)

    def push(self, chunk: pd.DataFrame) -> tuple[pd.DataFrame, slice] | None:
        if len(chunk) == 0:
            return None
        t = chunk["timestamp"].to_numpy(float)
        if self.whole:  # everything kept, localised once by finish()
            self._parts.append(chunk)
            self._held += len(chunk)
            self.max_rows = max(self.max_rows, self._held)
            return None
        before = np.maximum.accumulate(np.concatenate([[self._latest], t[:-1]]))
        late = before - t > self.context_s
        if late.any():
            i = int(np.flatnonzero(late)[0])
            raise NotInTimeOrder(
                int(chunk["row"].iloc[i]), float(t[i]), float(before[i]), self.context_s
            )
        self._refuse_repeats(chunk, t)
        self._latest = max(self._latest, float(t.max()))
        frame = chunk if self._frame is None else pd.concat([self._frame, chunk])
        self._frame = frame.reset_index(drop=True)
        self.max_rows = max(self.max_rows, len(self._frame))
        cut = self._latest - self.lookahead_s
        pending = self._frame["timestamp"].to_numpy(float)[self._written :]
        waiting = np.flatnonzero(pending > cut)
        ready = len(pending) if len(waiting) == 0 else int(waiting[0])
        return self._emit(ready)

    def finish(self) -> tuple[pd.DataFrame, slice] | None:
        if self.whole and self._parts:
            frame = pd.concat(self._parts, ignore_index=True)
            self._parts = []
            dup = frame.duplicated(["timestamp", "track_id"]).to_numpy()
            if dup.any():
                raise duplicate_error(frame, int(np.flatnonzero(dup)[0]), self.file)
            self._frame, self._written = frame, 0
        if self._frame is None:
            return None
        return self._emit(len(self._frame) - self._written)

    def _emit(self, ready: int) -> tuple[pd.DataFrame, slice] | None:
        """The frame and the slice of its next ``ready`` rows, then the frame trimmed to
        the context of the rows after them."""
        assert self._frame is not None
        if ready == 0:
            return None
        frame, start = self._frame, self._written
        stop = start + ready
        t = frame["timestamp"].to_numpy(float)
        rest = t[stop:]
        # the rows after these are localised with the written rows of context_s before
        # the earliest of them (or, with none held, before the latest row read minus
        # the look-ahead: no row to come is earlier)
        horizon = min(float(rest.min()) if len(rest) else math.inf, self._latest - self.lookahead_s)
        keep = np.ones(len(frame), dtype=bool)
        keep[:stop] = t[:stop] >= horizon - self.context_s
        if self.track_start_s > 0 and stop > 0:
            keep[:stop] |= self._track_starts(frame, t, keep)[:stop]
        self._frame = frame[keep].reset_index(drop=True)
        self._written = int(keep[:stop].sum())
        return frame, slice(start, stop)

    def _track_starts(self, frame: pd.DataFrame, t: np.ndarray, kept: np.ndarray) -> np.ndarray:
        """Rows of the first ``track_start_s`` seconds of each track that goes on (has a
        row among those ``kept``): a vehicle that stands in a queue longer than the
        context keeps the rows of its approach, where its heading and its size show."""
        codes = pd.factorize(frame["track_id"])[0]
        n = int(codes.max()) + 1
        first = np.full(n, np.inf)
        np.minimum.at(first, codes, t)
        live = np.zeros(n, dtype=bool)
        live[codes[kept]] = True
        return live[codes] & (t <= first[codes] + self.track_start_s)

    def _refuse_repeats(self, chunk: pd.DataFrame, t: np.ndarray) -> None:
        """A row of ``chunk`` with an earlier row's (timestamp, track_id): in the chunk,
        or among the rows kept (a repeat has the same timestamp, so it is among them
        unless it is out of order by more than the context)."""
        cols = ["timestamp", "track_id"]
        parts = [chunk[cols]]
        if self._frame is not None:
            kept = self._frame["timestamp"].to_numpy(float)
            near = (kept >= t.min()) & (kept <= t.max())
            if near.any():
                parts.insert(0, self._frame.loc[near, cols])
        both = pd.concat(parts, ignore_index=True) if len(parts) > 1 else parts[0]
        dup = both.duplicated().to_numpy()[len(both) - len(chunk) :]
        if dup.any():
            raise duplicate_error(chunk, int(np.flatnonzero(dup)[0]), self.file)


# ------------------------------------------------------------------------ writing


class _Writer:
    """Output tables appended to one CSV or Parquet file (by ``target``'s suffix) at
    ``tmp``; the first table fixes the columns."""

    def __init__(self, tmp: Path, target: Path) -> None:
        self.tmp, self.target = tmp, target
        self.parquet = target.suffix.lower() in (".parquet", ".pq")
        self._fh: Any = None
        self._pq: Any = None
        self.schema: pa.Schema | None = None
        self.rows = 0

    def write(self, df: pd.DataFrame) -> None:
        import pyarrow as pa

        table = pa.Table.from_pandas(df, preserve_index=False)
        if self.schema is None:
            fields = [
                f.with_type(pa.string()) if pa.types.is_null(f.type) else f for f in table.schema
            ]
            self.schema = pa.schema(fields).remove_metadata()
            self._open()
        else:
            if table.schema.names != self.schema.names:
                raise OutputError(
                    f"cannot write {self.target}: the localiser gave the columns "
                    f"{', '.join(table.schema.names)} after {', '.join(self.schema.names)}"
                )
        table = table.cast(self.schema)
        if self.parquet:
            self._pq.write_table(table)
        else:
            self._csv(table)
        self.rows += table.num_rows

    def _open(self) -> None:
        import pyarrow.parquet as pq

        assert self.schema is not None
        if self.parquet:
            self._pq = pq.ParquetWriter(self.tmp, self.schema)
        else:
            self._fh = open(self.tmp, "wb")  # closed by close()
            text = io.StringIO()
            csv.writer(text, lineterminator="\n").writerow(self.schema.names)
            self._fh.write(text.getvalue().encode())

    def _csv(self, table: pa.Table) -> None:
        import pyarrow.csv as pacsv

        # quotes only where a value needs them (pyarrow's "needed" quotes every text)
        style = "needed" if _needs_quotes(table) else "none"
        options = pacsv.WriteOptions(include_header=False, quoting_style=style)
        pacsv.write_csv(table, self._fh, write_options=options)

    def close(self) -> None:
        if self._pq is not None:
            self._pq.close()
            self._pq = None
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def finish(self) -> None:
        if self.schema is None:  # no row at all: nothing was opened
            raise OutputError(f"cannot write {self.target}: no rows to write")
        self.close()


def _needs_quotes(table: pa.Table) -> bool:
    """Whether a text value holds a comma, a quote or a line break (judged on the text's
    whole buffers: a slice's neighbours may say yes, which only costs quotes)."""
    import pyarrow as pa

    for col in table.columns:
        if not (pa.types.is_string(col.type) or pa.types.is_large_string(col.type)):
            continue
        for chunk in col.chunks:
            data = chunk.buffers()[2]
            if data is None:
                continue
            raw = data.to_pybytes()
            if any(raw.find(c) >= 0 for c in (b",", b'"', b"\n", b"\r")):
                return True
    return False


# ------------------------------------------------------------------------ localize


@dataclass(frozen=True)
class StreamSummary:
    """What :func:`localize_stream` did: rows read (and written), rows localised (with
    a lat/lon), chunks read, calls of the localiser, the most rows localised at once,
    and, where the file could not be streamed, why it was localised as a whole."""

    rows: int
    localised: int
    chunks: int
    calls: int
    max_rows: int
    whole_file: str | None = None


Localizer = Callable[..., pd.DataFrame]


def _default_localizer() -> Localizer:
    from roadsync.sync import localize_tracks

    return localize_tracks


def localize_stream(
    camera: CalibratedCamera,
    tracks: str | Path,
    out: str | Path,
    *,
    fps: float | None = None,
    start_time: float | None = None,
    chunk_rows: int = CHUNK_ROWS,
    context_s: float = CONTEXT_S,
    lookahead_s: float = LOOKAHEAD_S,
    localizer: Localizer | None = None,
    **options: Any,
) -> StreamSummary:
    """Localise the camera-track file ``tracks`` with ``camera`` into ``out`` (CSV, or
    Parquet for ``.parquet``) chunk by chunk: one row per input row, in the input's
    order, ``timestamp, track_id, lat, lon`` first and then every other column the
    localiser gives (``localizer``, default ``roadsync.sync.localize_tracks``, called
    with ``options`` as keywords). See the module's description for the context of each
    chunk and the order the rows must have; a file out of time order is localised as a
    whole. Bad input raises InputError naming the file, row and column, and leaves no
    output (nor a temporary file); an earlier ``out`` stays as it was.
    """
    locate = localizer or _default_localizer()
    args = (camera, Path(tracks), Path(out), fps, start_time, int(chunk_rows), locate, options)
    try:
        return _localize_into(*args, context_s, lookahead_s)
    except NotInTimeOrder as exc:
        why = f"{exc}; localised as one whole table (sort the file by timestamp to stream it)"
        log.warning("%s: %s", tracks, why)
        summary = _localize_into(*args, math.inf, math.inf)
        return StreamSummary(**{**summary.__dict__, "whole_file": why})


def _localize_into(
    camera: CalibratedCamera,
    tracks: Path,
    out: Path,
    fps: float | None,
    start_time: float | None,
    chunk_rows: int,
    locate: Localizer,
    options: dict[str, Any],
    context_s: float,
    lookahead_s: float,
) -> StreamSummary:
    window = ContextWindow(context_s, lookahead_s, file=str(tracks))
    counts = {"chunks": 0, "calls": 0, "localised": 0, "rows": 0}

    def write(tmp: Path) -> None:
        writer = _Writer(tmp, out)
        try:

            def emit(step: tuple[pd.DataFrame, slice] | None) -> None:
                if step is None:
                    return
                frame, rows = step
                res = locate(camera, frame, **options)
                counts["calls"] += 1
                part = _output_columns(res.iloc[rows])
                counts["localised"] += int(part["lat"].notna().sum())
                writer.write(part)

            for chunk in read_camera_chunks(
                tracks, chunk_rows=chunk_rows, fps=fps, start_time=start_time
            ):
                counts["chunks"] += 1
                emit(window.push(chunk))
            emit(window.finish())
            writer.finish()
            counts["rows"] = writer.rows
        finally:
            writer.close()

    atomic_write(out, write)
    return StreamSummary(
        rows=counts["rows"],
        localised=counts["localised"],
        chunks=counts["chunks"],
        calls=counts["calls"],
        max_rows=window.max_rows,
    )


def _output_columns(res: pd.DataFrame) -> pd.DataFrame:
    """The contract's columns first, then the localiser's others in its order."""
    missing = [c for c in OUTPUT_FIRST if c not in res.columns]
    if missing:
        raise OutputError(f"the localiser gave no column {', '.join(missing)}")
    rest = [c for c in res.columns if c not in OUTPUT_FIRST]
    return res[[*OUTPUT_FIRST, *rest]]
