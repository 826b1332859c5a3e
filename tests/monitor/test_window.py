"""Growing track files and the sliding window (roadsync.monitor.window)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from roadsync.errors import InputError
from roadsync.monitor.window import GrowingTable, SlidingWindow

HEADER = "timestamp,track_id,x1,y1,x2,y2\n"


def _rows(t0: int, n: int) -> str:
    return "".join(f"{t0 + i}.0,{i % 3},10,20,30,40\n" for i in range(n))


def test_a_growing_file_is_read_line_by_line(tmp_path: Path) -> None:
    f = tmp_path / "cam.csv"
    f.write_text(HEADER + _rows(0, 4) + "4.0,1,10,2")  # the last line is still being written
    reader = GrowingTable(f, "camera")
    first = reader.poll()
    assert first is not None and list(first["timestamp"]) == [0.0, 1.0, 2.0, 3.0]
    assert reader.poll() is None
    with open(f, "a") as fh:
        fh.write("0,30,40\n" + _rows(5, 2))
    second = reader.poll()
    assert second is not None and list(second["timestamp"]) == [4.0, 5.0, 6.0]
    assert second["track_id"].iloc[0] == "1"


def test_reads_are_bounded(tmp_path: Path) -> None:
    f = tmp_path / "cam.csv"
    f.write_text(HEADER + _rows(0, 1000))
    reader = GrowingTable(f, "camera")
    sizes = []
    while (part := reader.poll(max_bytes=2000)) is not None:
        sizes.append(len(part))
    assert sum(sizes) == 1000 and max(sizes) < 120


def test_a_bad_row_is_named_by_its_row_in_the_whole_file(tmp_path: Path) -> None:
    f = tmp_path / "cam.csv"
    f.write_text(HEADER + _rows(0, 3))
    reader = GrowingTable(f, "camera")
    reader.poll()
    with open(f, "a") as fh:
        fh.write("3.0,1,10,20,oops,40\n")
    with pytest.raises(InputError) as exc:
        reader.poll()
    assert exc.value.row == 4 and exc.value.column == "x2" and str(f) in str(exc.value)


def test_a_reference_row_out_of_range_is_named(tmp_path: Path) -> None:
    f = tmp_path / "ref.csv"
    head = "timestamp,track_id,lat,lon,heading_deg,speed_mps\n"
    f.write_text(head + "0.0,1,30.0,120.0,10,5\n1.0,1,30.0,120.0,10,5\n")
    reader = GrowingTable(f, "reference")
    assert len(reader.poll()) == 2  # type: ignore[arg-type]
    with open(f, "a") as fh:
        fh.write("2.0,1,95.0,120.0,10,5\n")
    with pytest.raises(InputError) as exc:
        reader.poll()
    assert exc.value.row == 3 and exc.value.column == "lat"


def test_a_folder_of_chunks_is_read_file_by_file(tmp_path: Path) -> None:
    d = tmp_path / "chunks"
    d.mkdir()
    reader = GrowingTable(d, "camera")
    assert reader.poll() is None
    (d / "000.csv").write_text(HEADER + _rows(0, 3))
    (d / "001.csv").write_text(HEADER + _rows(3, 2))
    got = [reader.poll(), reader.poll(), reader.poll()]
    assert [len(g) for g in got[:2]] == [3, 2] and got[2] is None  # type: ignore[arg-type]


def test_the_window_keeps_only_its_span() -> None:
    w = SlidingWindow(10.0)
    for t0 in range(0, 100, 5):
        w.push(pd.DataFrame({"timestamp": [t0 + 0.0, t0 + 2.5], "track_id": ["a", "b"]}))
    assert w.rows["timestamp"].min() >= w.latest - 10.0
    assert len(w.rows) <= 10 and w.max_rows <= 10
    assert len(w.between(90.0, 95.0)) == 2
