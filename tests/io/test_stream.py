"""Streaming `localize` (roadsync.io.stream): chunked reading with the whole-file reader's
rules, track context across chunks, output in the input's order, atomic writes."""

from __future__ import annotations

import functools
import inspect
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from io_checks import assert_names_place as _check
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.errors import InputError
from roadsync.io.cameras_json import CalibratedCamera, write_cameras_json
from roadsync.io.site import load_site
from roadsync.io.stream import (
    ContextWindow,
    NotInTimeOrder,
    localize_stream,
    read_camera_chunks,
)
from roadsync.io.tracks import read_camera_track_file
from roadsync.sim import simulate_to
from roadsync.sim.truth_eval import Truth, oracle_camera
from roadsync.sync import localize_tracks

BOX = ["timestamp", "track_id", "x1", "y1", "x2", "y2"]

# The localiser's per-box mode, where it has one: each row's position depends only on
# its own track's rows nearby (and, for a vehicle never seen moving, its lane's), so a
# chunk localised with enough context gives exactly the whole file's numbers. Smoothing
# (the default) also scales its noise model by the residuals of all the rows of a call
# (``noise_scale``), which moves positions by millimetres between one call on the whole
# file and one per chunk (test_smoothed_stream_is_within_millimetres).
PER_BOX = (
    functools.partial(localize_tracks, smooth=False)
    if "smooth" in inspect.signature(localize_tracks).parameters
    else localize_tracks
)


# ------------------------------------------------------------------------ scenes


@pytest.fixture(scope="module")
def highway(tmp_path_factory: pytest.TempPathFactory) -> tuple[CalibratedCamera, pd.DataFrame]:
    """A camera of the highway preset (no vehicle stops) and its tracks cut into pieces of
    1.5-3 s (new ids): every row's whole track lies within 3 s of it, so a context and a
    look-ahead of 5 s give each row all that the whole-file localiser gives it."""
    site_file = simulate_to(tmp_path_factory.mktemp("hw") / "s", "highway", 0, 30.0)
    site = load_site(site_file)
    entry = site.cameras[0]
    cam = oracle_camera(Truth(site_file.parent), entry.id)
    assert entry.tracks is not None
    df = pd.read_csv(site.path(entry.tracks), dtype={"track_id": str, "class": str})
    t0 = df.groupby("track_id")["timestamp"].transform("min")
    piece = np.floor((df["timestamp"] - t0) / 3.0).astype(int)
    df["track_id"] = df["track_id"] + "/" + piece.astype(str)
    span = df.groupby("track_id")["timestamp"].transform(lambda s: s.max() - s.min())
    return cam, df[span >= 1.5].reset_index(drop=True)


@pytest.fixture(scope="module")
def intersection(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[CalibratedCamera, pd.DataFrame]:
    """A camera of the default intersection (queues at the lights) and its tracks as
    written (rows in time order)."""
    site_file = simulate_to(tmp_path_factory.mktemp("ix") / "s", "default", 0, 20.0)
    site = load_site(site_file)
    entry = site.cameras[1]
    assert entry.tracks is not None
    df = pd.read_csv(site.path(entry.tracks), dtype={"track_id": str, "class": str})
    return oracle_camera(Truth(site_file.parent), entry.id), df


def _write(df: pd.DataFrame, path: Path) -> Path:
    if path.suffix == ".parquet":
        df.to_parquet(path, index=False)
    else:
        df.to_csv(path, index=False)
    return path


def _whole_file(
    cam: CalibratedCamera, path: Path, localizer: object = PER_BOX, **kw: float
) -> pd.DataFrame:
    """What `localize` gave before streaming: the whole file read, then localised."""
    tracks = read_camera_track_file(path, keep_degenerate=True, **kw).tracks  # type: ignore[arg-type]
    return localizer(cam, tracks.sort_values("row"))  # type: ignore[operator,no-any-return]


def _read_out(path: Path) -> pd.DataFrame:
    if path.suffix == ".parquet":
        return pd.read_parquet(path)
    return pd.read_csv(
        path,
        dtype={"track_id": str, "flag": str},
        keep_default_na=False,
        na_values={"lat": [""], "lon": [""], "east_m": [""], "north_m": [""]},
    )


def _same_rows(out: pd.DataFrame, whole: pd.DataFrame, atol: float = 1e-9) -> None:
    assert list(out.columns) == list(whole.columns)
    assert len(out) == len(whole)
    assert out["track_id"].astype(str).tolist() == whole["track_id"].astype(str).tolist()
    np.testing.assert_allclose(out["timestamp"], whole["timestamp"], rtol=0, atol=1e-12)
    for col in ("lat", "lon"):
        a, b = out[col].to_numpy(float), whole[col].to_numpy(float)
        assert (np.isnan(a) == np.isnan(b)).all(), col
        np.testing.assert_allclose(a, b, rtol=0, atol=atol, equal_nan=True)
    assert out["flag"].fillna("").tolist() == whole["flag"].fillna("").tolist()


def _no_leftovers(folder: Path, expected: set[str]) -> None:
    assert {p.name for p in folder.iterdir()} == expected


# ------------------------------------------------------------------------ equality


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
@pytest.mark.parametrize("chunk_rows", [137, 700, 100_000])
def test_stream_equals_whole_file_with_context_and_lookahead(
    highway: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path, suffix: str, chunk_rows: int
) -> None:
    """Chunks that split tracks (137 rows: under a second; 700: about 5 s), each row
    given 5 s of context and 5 s of look-ahead, which hold its whole track: the same
    lat/lon, row for row, as the whole file localised at once, CSV and Parquet."""
    cam, df = highway
    src = _write(df, tmp_path / f"tracks{suffix}")
    out = tmp_path / f"pos{suffix}"
    summary = localize_stream(
        cam, src, out, chunk_rows=chunk_rows, context_s=5.0, lookahead_s=5.0, localizer=PER_BOX
    )
    assert summary.rows == len(df) and summary.whole_file is None
    assert summary.chunks == math.ceil(len(df) / chunk_rows)
    _same_rows(_read_out(out), _whole_file(cam, src))


def test_context_and_lookahead_are_what_makes_it_equal(
    highway: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    """The control: without context or without look-ahead, rows at the chunks' edges
    are placed from part of their track (the test above would see a broken window)."""
    cam, df = highway
    src = _write(df, tmp_path / "tracks.csv")
    whole = _whole_file(cam, src)
    for context_s, lookahead_s in ((0.0, 5.0), (5.0, 0.0)):
        out = tmp_path / f"pos-{context_s}-{lookahead_s}.csv"
        localize_stream(
            cam,
            src,
            out,
            chunk_rows=700,
            context_s=context_s,
            lookahead_s=lookahead_s,
            localizer=PER_BOX,
        )
        diff = np.abs(_read_out(out)["lat"].to_numpy() - whole["lat"].to_numpy())
        assert np.nanmax(diff) > 1e-7, (context_s, lookahead_s)


def test_intersection_with_queues_equals_whole_file_given_its_span(
    intersection: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    """Queued vehicles take their heading from when they last moved (or will move), any
    time away: with context and look-ahead over the file's span, small chunks change
    nothing; windows of 10 s and 5 s stay within centimetres for most rows."""
    cam, df = intersection
    src = _write(df, tmp_path / "tracks.csv")
    whole = _whole_file(cam, src)
    out = tmp_path / "pos.csv"
    localize_stream(
        cam, src, out, chunk_rows=611, context_s=30.0, lookahead_s=30.0, localizer=PER_BOX
    )
    _same_rows(_read_out(out), whole)
    localize_stream(
        cam, src, out, chunk_rows=611, context_s=10.0, lookahead_s=5.0, localizer=PER_BOX
    )
    got = _read_out(out)
    moved = np.hypot(got["east_m"] - whole["east_m"], got["north_m"] - whole["north_m"])
    assert np.nanquantile(moved, 0.9) < 0.05


def test_smoothed_stream_is_within_millimetres(
    highway: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    """The localiser as the command calls it (smoothed tracks, where it smooths): the
    chunks' context keeps it to millimetres of the whole file; without it, rows at the
    chunks' edges are smoothed from part of their track."""
    cam, df = highway
    src = _write(df, tmp_path / "tracks.csv")
    whole = _whole_file(cam, src, localize_tracks)
    moved = {}
    for context_s in (5.0, 0.0):
        out = tmp_path / f"pos-{context_s}.csv"
        localize_stream(cam, src, out, chunk_rows=700, context_s=context_s, lookahead_s=context_s)
        got = _read_out(out)
        assert list(got.columns) == list(whole.columns)
        d = np.hypot(got["east_m"] - whole["east_m"], got["north_m"] - whole["north_m"])
        moved[context_s] = (float(np.nanquantile(d, 0.99)), float(np.nanmax(d)))
    assert moved[5.0][0] < 0.01 and moved[5.0][1] < 0.05, moved
    assert moved[0.0][1] > 10 * moved[5.0][1], moved


def test_mot_text_streams_too(
    highway: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    cam, df = highway
    fps = 10.0
    ids = pd.factorize(df["track_id"])[0] + 1
    mot = pd.DataFrame(
        {
            "frame": np.rint(df["timestamp"] * fps).astype(int) + 1,
            "id": ids,
            "left": df["x1"],
            "top": df["y1"],
            "w": df["x2"] - df["x1"],
            "h": df["y2"] - df["y1"],
            "conf": 0.9,
            "x": -1,
            "y": -1,
            "z": -1,
        }
    )
    src = tmp_path / "tracks.txt"
    mot.to_csv(src, index=False, header=False)
    out = tmp_path / "pos.csv"
    summary = localize_stream(
        cam,
        src,
        out,
        fps=fps,
        start_time=0.0,
        chunk_rows=500,
        context_s=5.0,
        lookahead_s=5.0,
        localizer=PER_BOX,
    )
    assert summary.chunks == math.ceil(len(mot) / 500)
    _same_rows(_read_out(out), _whole_file(cam, src, fps=fps, start_time=0.0))


def test_file_out_of_time_order_is_localised_whole(
    intersection: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    """A file sorted by track goes back in time by a track's length again and again:
    localised as one table (the output as before streaming), and the summary says why."""
    cam, df = intersection
    by_track = df.sort_values(["track_id", "timestamp"], kind="stable").reset_index(drop=True)
    src = _write(by_track, tmp_path / "tracks.csv")
    out = tmp_path / "pos.csv"
    summary = localize_stream(
        cam, src, out, chunk_rows=500, context_s=5.0, lookahead_s=5.0, localizer=PER_BOX
    )
    assert summary.whole_file is not None and "earlier than a row above it" in summary.whole_file
    assert summary.calls == 1
    _same_rows(_read_out(out), _whole_file(cam, src))
    _no_leftovers(tmp_path, {"tracks.csv", "pos.csv"})


# ------------------------------------------------------------------------ refusals


def _bad_later_row(df: pd.DataFrame, row: int, column: str, value: object) -> pd.DataFrame:
    bad = df.astype({column: object})
    bad.loc[row - 1, column] = value
    return bad


@pytest.mark.parametrize(
    ("suffix", "column", "value"),
    [
        (".csv", "x1", "oops"),  # not a number: pyarrow stops, pandas names it
        (".csv", "y2", 1e6),  # beyond any image
        (".csv", "timestamp", float("nan")),
        (".parquet", "x2", 2e5),
        (".csv", "track_id", ""),
    ],
)
def test_bad_row_in_a_later_chunk_names_the_file_row_and_leaves_nothing(
    highway: tuple[CalibratedCamera, pd.DataFrame],
    tmp_path: Path,
    suffix: str,
    column: str,
    value: object,
) -> None:
    cam, df = highway
    row = 3 * 500 + 123  # in the fourth chunk, after three were localised and written
    src = _write(_bad_later_row(df, row, column, value), tmp_path / f"bad{suffix}")
    out = tmp_path / f"pos{suffix}"
    calls: list[int] = []

    def counting(camera: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
        calls.append(len(tracks))
        return localize_tracks(camera, tracks)

    with pytest.raises(InputError) as exc:
        localize_stream(
            cam, src, out, chunk_rows=500, context_s=5.0, lookahead_s=5.0, localizer=counting
        )
    _check(exc, src, row, column)
    assert len(calls) >= 2  # earlier chunks had been written
    _no_leftovers(tmp_path, {src.name})


def test_failure_keeps_an_earlier_output_as_it_was(
    highway: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    cam, df = highway
    src = _write(_bad_later_row(df, 2000, "x1", "oops"), tmp_path / "bad.csv")
    out = tmp_path / "pos.csv"
    out.write_text("earlier,output\n")
    with pytest.raises(InputError):
        localize_stream(cam, src, out, chunk_rows=500)
    assert out.read_text() == "earlier,output\n"
    _no_leftovers(tmp_path, {"bad.csv", "pos.csv"})


def test_repeated_row_across_chunks_is_refused_by_its_row(
    highway: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    """A (timestamp, track_id) repeated across a chunk boundary: the whole-file reader's
    refusal, naming the later row."""
    cam, df = highway
    dup = pd.concat([df.iloc[:1000], df.iloc[[998]], df.iloc[1000:]], ignore_index=True)
    src = _write(dup, tmp_path / "dup.csv")
    with pytest.raises(InputError, match="duplicate row") as exc:
        localize_stream(cam, src, tmp_path / "pos.csv", chunk_rows=1000)
    _check(exc, src, 1001, "track_id")
    with pytest.raises(InputError) as whole:
        read_camera_track_file(src, keep_degenerate=True)
    assert whole.value.row == 1001


def test_mot_bad_value_in_a_later_chunk(tmp_path: Path) -> None:
    lines = [f"{k // 3 + 1},{k % 3 + 1},{100 + k % 7},200,50,40,0.9,-1,-1,-1" for k in range(3000)]
    lines[2500] = "834,2,105,200,-0x1,40,0.9,-1,-1,-1"
    src = tmp_path / "t.txt"
    src.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as exc:
        list(read_camera_chunks(src, chunk_rows=400, fps=10.0))
    _check(exc, src, 2501, "bb_width")


# ------------------------------------------------------------------------ reader


READER_CASES = {
    "plain": "timestamp,track_id,x1,y1,x2,y2,score\n0,1,10,20,30,40,0.5\n0.1,1,11,21,31,41,\n",
    "trailing comma on every row": "timestamp,track_id,x1,y1,x2,y2\n0,1,1,2,3,4,\n0,a,1,2,3,4,\n",
    "spaces and quotes": 'timestamp, track_id ,x1,y1,x2,y2\n 0 ,"7", 10,20,30,40\n0.1,8,1,2,3,4\n',
    "ids as text": "timestamp,track_id,x1,y1,x2,y2\n0,007,10,20,30,40\n0.1,1e3,1,2,3,4\n",
    "byte-order mark": "\ufefftimestamp,track_id,x1,y1,x2,y2,class\n0,1,10,20,30,40,bus\n",
    "blank lines": "\ntimestamp,track_id,x1,y1,x2,y2\n\n0,1,10,20,30,40\n\n0.2,1,10,20,30,40\n",
    "extra columns": "a,timestamp,track_id,x1,y1,x2,y2,b\nz,0,1,10,20,30,40,q\n",
    "NA track id": "timestamp,track_id,x1,y1,x2,y2\n0,1,10,20,30,40\n0.1,NA,1,2,3,4\n",
    "text in a box": "timestamp,track_id,x1,y1,x2,y2\n0,1,10,20,30,40\n0.1,1,1,two,3,4\n",
    "blank score is unknown": "timestamp,track_id,x1,y1,x2,y2,score\n0,1,10,20,30,40, \n",
    "ms timestamps": "timestamp,track_id,x1,y1,x2,y2\n1700000000000,1,10,20,30,40\n",
    "more values than names": "timestamp,track_id,x1,y1,x2,y2\n0,1,10,20,30,40\n0,2,1,2,3,4,5,6\n",
    "missing column": "timestamp,track_id,x1,y1,x2\n0,1,10,20,30\n",
    "header only": "timestamp,track_id,x1,y1,x2,y2\n",
    "twice the same name": "timestamp,track_id,x1,y1,x2,y2,x1\n0,1,10,20,30,40,5\n",
    "degenerate boxes kept": "timestamp,track_id,x1,y1,x2,y2\n0,1,30,20,10,40\n0,2,5,5,5,5\n",
}


@pytest.mark.parametrize("case", sorted(READER_CASES))
@pytest.mark.parametrize("chunk_rows", [1, 1000])
def test_chunk_reader_reads_as_the_whole_file_reader(
    tmp_path: Path, case: str, chunk_rows: int
) -> None:
    src = tmp_path / "t.csv"
    src.write_text(READER_CASES[case], encoding="utf-8")
    try:
        whole = read_camera_track_file(src, keep_degenerate=True).tracks.sort_values("row")
    except InputError as exc:
        with pytest.raises(InputError) as got:
            list(read_camera_chunks(src, chunk_rows=chunk_rows))
        assert (got.value.file, got.value.row, got.value.column) == (
            exc.file,
            exc.row,
            exc.column,
        ), (str(got.value), str(exc))
        return
    chunks = list(read_camera_chunks(src, chunk_rows=chunk_rows))
    assert all(len(c) <= chunk_rows for c in chunks)
    streamed = pd.concat(chunks, ignore_index=True)
    cols = [c for c in (*BOX, "score", "class", "row") if c in whole.columns]
    assert [c for c in cols if c not in streamed.columns] == []
    a = streamed[cols].reset_index(drop=True)
    b = whole[cols].reset_index(drop=True)
    for col in cols:
        if col in ("track_id", "class"):
            assert a[col].astype(object).tolist() == b[col].astype(object).tolist(), col
        else:
            np.testing.assert_array_equal(a[col].to_numpy(float), b[col].to_numpy(float))


def test_chunks_have_the_asked_size_and_number_the_files_rows(tmp_path: Path) -> None:
    lines = ["timestamp,track_id,x1,y1,x2,y2"] + [
        f"{k * 0.1:.1f},{k % 5},10,20,30,40" for k in range(2345)
    ]
    src = tmp_path / "t.csv"
    src.write_text("\n".join(lines) + "\n")
    for path in (src, _write(pd.read_csv(src), tmp_path / "t.parquet")):
        chunks = list(read_camera_chunks(path, chunk_rows=1000))
        assert [len(c) for c in chunks] == [1000, 1000, 345]
        rows = np.concatenate([c["row"].to_numpy() for c in chunks])
        np.testing.assert_array_equal(rows, np.arange(1, 2346))


# ------------------------------------------------------------------------ the window


def _ordered_rows(n_tracks: int, seconds: float, fps: float, seed: int = 0) -> pd.DataFrame:
    """Rows in time order: each track seen for 2-20 s somewhere in ``seconds``."""
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(n_tracks):
        start = rng.uniform(0, seconds)
        t = start + np.arange(int(rng.uniform(2, 20) * fps)) / fps
        parts.append(pd.DataFrame({"timestamp": t[t < seconds], "track_id": str(k)}))
    df = pd.concat(parts).sort_values("timestamp", kind="stable").reset_index(drop=True)
    df["row"] = np.arange(1, len(df) + 1)
    return df


def _max_rows_within(t: np.ndarray, span: float) -> int:
    """The most rows with timestamps within ``span`` seconds of each other."""
    s = np.sort(t)
    return int(np.max(np.searchsorted(s, s + span, side="right") - np.arange(len(s))))


def _max_tracks_within(df: pd.DataFrame, span: float) -> int:
    """The most tracks seen within ``span`` seconds before any row."""
    g = df.groupby("track_id")["timestamp"]
    start, end = g.min().to_numpy(), g.max().to_numpy()
    t = df["timestamp"].to_numpy()[:, None]
    return int(((start[None, :] <= t) & (end[None, :] >= t - span)).sum(axis=1).max())


@pytest.mark.parametrize(
    ("tracks", "chunk", "context_s", "lookahead_s"),
    [(200, 500, 10, 5), (200, 1000, 3, 0), (30, 7, 2, 2)],
)
def test_window_holds_chunk_plus_context_and_gives_each_row_its_context(
    tracks: int, chunk: int, context_s: float, lookahead_s: float
) -> None:
    fps = 10.0
    df = _ordered_rows(tracks, 120.0 if tracks > 30 else 20.0, fps)
    window = ContextWindow(context_s, lookahead_s)
    written: list[int] = []
    # memory: the chunk, the rows of context_s + lookahead_s, and the first context_s
    # seconds of each track seen in that time (a standing vehicle's approach)
    span = context_s + lookahead_s
    starts = _max_tracks_within(df, span) * (context_s * fps + 1)
    bound = chunk + _max_rows_within(df["timestamp"].to_numpy(), span) + starts
    t_all = df["timestamp"].to_numpy()
    steps = [window.push(df.iloc[i : i + chunk]) for i in range(0, len(df), chunk)]
    steps.append(window.finish())
    for step in steps:
        if step is None:
            continue
        frame, rows = step
        assert len(frame) <= bound
        assert window.rows_held <= bound
        out = frame.iloc[rows]
        written.extend(out["row"].tolist())
        # every row written has the rows of context_s before it and lookahead_s after
        # it in its frame (the file's ends aside), and the first rows of its track
        have = set(frame["row"].tolist())
        for t in out["timestamp"].to_numpy()[:: max(1, len(out) // 20)]:
            need = df["row"][(t_all >= t - context_s) & (t_all <= t + lookahead_s)]
            assert set(need.tolist()) <= have
        first = df.groupby("track_id")["row"].min()
        assert set(first[out["track_id"].unique()].tolist()) <= have
    assert written == df["row"].tolist()  # each row once, in the input's order
    assert window.max_rows <= bound


def test_a_long_standing_track_keeps_its_first_seconds_until_it_ends() -> None:
    """A vehicle queued for 60 s, far longer than the context: every frame that writes
    its rows holds its approach (its first context_s seconds); once it is gone, its rows
    are let go."""
    fps, context_s = 10.0, 5.0
    other = _ordered_rows(40, 100.0, fps, seed=1)
    queued = pd.DataFrame({"timestamp": np.arange(10.0, 70.0, 1 / fps), "track_id": "queued"})
    df = pd.concat([other.drop(columns="row"), queued]).sort_values("timestamp", kind="stable")
    df = df.reset_index(drop=True).assign(row=lambda d: np.arange(1, len(d) + 1))
    approach = set(df.loc[(df["track_id"] == "queued") & (df["timestamp"] <= 15.0), "row"])
    window = ContextWindow(context_s, 2.0)
    seen_late = False
    for i in range(0, len(df), 300):
        step = window.push(df.iloc[i : i + 300])
        if step is None:
            continue
        frame, rows = step
        if (frame.iloc[rows]["track_id"] == "queued").any():
            assert approach <= set(frame["row"])
            seen_late |= bool(frame.iloc[rows]["timestamp"].max() > 40.0)
        if frame.iloc[rows]["timestamp"].min() > 70.0 + context_s + 2.0:
            assert not approach & set(frame["row"])
    assert seen_late


def test_window_refuses_rows_back_in_time_beyond_the_context() -> None:
    df = _ordered_rows(20, 60.0, 5.0)
    window = ContextWindow(10.0, 5.0)
    window.push(df.iloc[:300])
    late = df.iloc[[0]].assign(row=301, track_id="late")
    late["timestamp"] = float(df["timestamp"].iloc[299]) - 10.5
    with pytest.raises(NotInTimeOrder, match="row 301"):
        window.push(late)
    ok = late.assign(timestamp=float(df["timestamp"].iloc[299]) - 9.5)
    window.push(ok)  # within the context: streamed


def test_whole_window_localises_once() -> None:
    df = _ordered_rows(20, 60.0, 5.0)
    window = ContextWindow(math.inf, math.inf)
    assert all(window.push(df.iloc[i : i + 100]) is None for i in range(0, len(df), 100))
    step = window.finish()
    assert step is not None
    frame, rows = step
    assert len(frame) == len(df) and rows == slice(0, len(df))


# ------------------------------------------------------------------------ output


def test_extra_columns_pass_through_after_the_contracts(
    highway: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    cam, df = highway
    src = _write(df, tmp_path / "t.csv")

    def richer(camera: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
        res = localize_tracks(camera, tracks)
        res["speed_mps"] = np.where(res["track_id"].astype(str).str.len() > 3, 1.5, np.nan)
        res["sigma_m"] = 0.25
        first = ["sigma_m", "lon", "timestamp", "lat", "track_id"]  # another order
        return res[first + [c for c in res.columns if c not in first]]

    for suffix in (".csv", ".parquet"):
        out = tmp_path / f"pos{suffix}"
        localize_stream(cam, src, out, chunk_rows=999, lookahead_s=5.0, localizer=richer)
        got = _read_out(out)
        assert list(got.columns[:5]) == ["timestamp", "track_id", "lat", "lon", "sigma_m"]
        assert {"speed_mps", "east_m", "north_m", "flag"} <= set(got.columns)
        assert len(got) == len(df)
    assert pq.ParquetFile(tmp_path / "pos.parquet").metadata.num_row_groups > 1


def test_text_that_needs_quotes_is_quoted(tmp_path: Path) -> None:
    cam = CalibratedCamera(
        id="c", lat=30.0, lon=120.0, width=1920, height=1080, height_m=8.0,
        heading_deg=0.0, pitch_deg=12.0, roll_deg=0.0, focal_px=1400.0, cx=960.0, cy=540.0,
    )  # fmt: skip
    src = tmp_path / "t.csv"
    src.write_text(
        'timestamp,track_id,x1,y1,x2,y2\n0,"a,b",900,700,1000,760\n0,"say ""hi""",10,700,90,760\n'
    )
    out = tmp_path / "pos.csv"
    localize_stream(cam, src, out)
    got = pd.read_csv(out, dtype={"track_id": str})
    assert got["track_id"].tolist() == ["a,b", 'say "hi"']
    header = out.read_text().splitlines()[0]
    assert header.startswith("timestamp,track_id,lat,lon,") and '"' not in header


# ------------------------------------------------------------------------ the command


def test_cli_streams_and_notes_a_file_out_of_order(
    intersection: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    cam, df = intersection
    cams = write_cameras_json(tmp_path / "cameras.json", "site", {cam.id: cam})
    src = _write(df, tmp_path / "t.csv")
    out = tmp_path / "pos.parquet"
    args = ["localize", "--cameras", str(cams), "--camera", cam.id, "--tracks", str(src)]
    res = CliRunner().invoke(app, [*args, "--out", str(out), "--chunk-rows", "700"])
    assert res.exit_code == 0, res.output
    assert f"{len(df)} rows" in res.output and "note:" not in res.output
    assert len(pd.read_parquet(out)) == len(df)
    by_track = _write(df.sort_values(["track_id", "timestamp"]), tmp_path / "sorted.csv")
    res = CliRunner().invoke(
        app, [*args[:-1], str(by_track), "--out", str(tmp_path / "p2.csv"), "--context-s", "5"]
    )
    assert res.exit_code == 0, res.output
    assert "note:" in res.output and "whole table" in res.output


def test_cli_defaults_are_the_librarys() -> None:
    import typer.main

    from roadsync.io import stream

    command: Any = typer.main.get_command(app)
    params = {p.name: p.default for p in command.commands["localize"].params}
    assert params["chunk_rows"] == stream.CHUNK_ROWS
    assert params["context_s"] == stream.CONTEXT_S
    assert params["lookahead_s"] is None  # stream.LOOKAHEAD_S, or 0 with --causal


def test_cli_causal_needs_a_localiser_with_a_causal_mode(
    intersection: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    import inspect

    cam, df = intersection
    cams = write_cameras_json(tmp_path / "cameras.json", "site", {cam.id: cam})
    src = _write(df, tmp_path / "t.csv")
    out = tmp_path / "pos.csv"
    res = CliRunner().invoke(
        app,
        ["localize", "--cameras", str(cams), "--camera", cam.id, "--tracks", str(src),
         "--out", str(out), "--causal"],
    )  # fmt: skip
    if "causal" in inspect.signature(localize_tracks).parameters:
        assert res.exit_code == 0, res.output
        assert len(pd.read_csv(out)) == len(df)
    else:
        assert res.exit_code == 2
        assert "causal" in res.output and not out.exists()


def test_cli_per_box_and_sizes(
    intersection: tuple[CalibratedCamera, pd.DataFrame], tmp_path: Path
) -> None:
    cam, df = intersection
    df = df.drop(columns="class")  # as most trackers write them
    cams = write_cameras_json(tmp_path / "cameras.json", "site", {cam.id: cam})
    src = _write(df, tmp_path / "t.csv")
    base = ["localize", "--cameras", str(cams), "--camera", cam.id, "--tracks", str(src)]
    got = {}
    for name, extra in (
        ("smoothed", []),
        ("per_box", ["--per-box"]),
        ("none", ["--sizes", "none"]),
    ):
        out = tmp_path / f"{name}.csv"
        res = CliRunner().invoke(app, [*base, "--out", str(out), *extra])
        assert res.exit_code == 0, res.output
        got[name] = pd.read_csv(out)
        assert len(got[name]) == len(df)
    placed = got["smoothed"]["lat"].notna()
    assert got["smoothed"].loc[placed, "speed_mps"].notna().all()
    assert got["per_box"].loc[placed, "speed_mps"].isna().all()  # nothing smoothed
    expected = localize_tracks(cam, df, smooth=False)
    np.testing.assert_allclose(got["per_box"]["east_m"], expected["east_m"], atol=1e-6)
    np.testing.assert_allclose(got["none"]["length_m"][placed], 4.6)  # a car's, every track
    assert (got["smoothed"]["length_m"][placed] > 5.0).any()  # some kinds other than cars
    for extra in (["--sizes", "huge"], ["--per-box", "--causal"]):
        out = tmp_path / "bad.csv"
        res = CliRunner().invoke(app, [*base, "--out", str(out), *extra])
        assert res.exit_code == 2 and not out.exists(), res.output
