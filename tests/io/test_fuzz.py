"""Fuzzing every reader of the data contract with hypothesis.

Each reader (reference tracks, camera tracks, site file, cameras.json) gets random
bytes, random text shaped like its format, and valid files with one bad cell, in each
format it reads: at least 2,100 examples per reader (``EXAMPLES``). Every input must be
read correctly (the result checked against the contract) or refused with an InputError
that names the file: never another exception, never a hang (a hard alarm per example
besides hypothesis' deadline). The examples are derandomised, so CI sees the same ones
each run; ``HYPOTHESIS_PROFILE=explore`` draws new ones (and five times as many).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import signal
from collections.abc import Callable, Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from roadsync.errors import InputError
from roadsync.io.cameras_json import read_cameras_file
from roadsync.io.site import Site, load_site
from roadsync.io.tracks import read_camera_track_file, read_reference_tracks

# examples per test: (strategies x formats) of each reader add up to 2,100 a reader
EXAMPLES = {"reference": 350, "camera": 234, "site": 700, "cameras": 700}
settings.register_profile(
    "ci",
    deadline=timedelta(seconds=3),
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.register_profile(
    "explore",
    deadline=timedelta(seconds=3),
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
_PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
_SCALE = 5 if _PROFILE == "explore" else 1


def _examples(reader: str) -> settings:
    return settings(settings.get_profile(_PROFILE), max_examples=_SCALE * EXAMPLES[reader])


REF_N, CAM_N, SITE_N, JSON_N = (_examples(r) for r in ("reference", "camera", "site", "cameras"))
HARD_LIMIT_S = 10  # a reader that takes this long on a file of a few kB hangs

REF = ["timestamp", "track_id", "lat", "lon", "heading_deg", "speed_mps", "length_m", "class"]
CAM = ["timestamp", "track_id", "x1", "y1", "x2", "y2", "score", "class"]
BAD_CELLS = [
    "", " ", "abc", "nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e400", "9" * 400,
    "0x10", "1,5", '"', '"a,b"', "\n", "\r", "\x00", "é", "-0", "0", "-1", "1e-320",
    "95", "-200", "4e9", "1.7e12", "True", "None", "[]", "{}", "1_000", " 3 ", "١٢",
]  # fmt: skip


@contextlib.contextmanager
def _alarm(seconds: int) -> Iterator[None]:
    def fire(signum: int, frame: Any) -> None:
        raise TimeoutError(f"a reader ran past {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _read_or_refuse(read: Callable[[Path], Any], path: Path, check: Callable[[Any], None]) -> None:
    """The one property: read correctly, or an InputError naming ``path``."""
    with _alarm(HARD_LIMIT_S):
        try:
            result = read(path)
        except InputError as err:
            assert err.file is not None and str(path) in str(err), str(err)
            event("refused")
            return
    check(result)
    event("read")


# ------------------------------------------------------------------ seeds
# Inputs of the adversarial review and of earlier fuzzing, each in its strategy's domain,
# tried before the random ones.
HUGE = "9" * 400  # an integer no float holds
REF_HUGE = f"{','.join(REF[:6])}\n0.0,1,30.27,120.15,90,{HUGE}\n"
CAM_HUGE = f"{','.join(CAM[:6])}\n0.0,1,10,20,{HUGE},40\n"
MOT_HUGE = f"{'9' * 96},1,10,20,30,40,0.9\n"  # frame 1e96: a timestamp of 1e95 s
SITE_NOT_STR_KEYS = "1: 2\nreference: []\n"  # a key that is not text
SITE_ROOT = "root: /etc\nreference: []\ncameras: []\n"  # the model's own field


def _parquet_bytes(columns: dict[str, list[Any]]) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(pa.table(columns), buf)
    return buf.getvalue()


REF_PARQUET_FAST = _parquet_bytes(  # a speed of 1e308 m/s
    {"timestamp": [0.0], "track_id": ["1"], "lat": [30.27], "lon": [120.15],
     "heading_deg": [90.0], "speed_mps": [1e308]}
)  # fmt: skip
CAM_PARQUET_FAR = _parquet_bytes(  # a box edge 1e308 pixels away
    {"timestamp": [0.0], "track_id": ["1"], "x1": [10.0], "y1": [20.0], "x2": [1e308],
     "y2": [40.0]}
)  # fmt: skip


# ------------------------------------------------------------------ what "correct" is


def _check_rows(df: pd.DataFrame) -> None:
    assert len(df) > 0
    assert df["timestamp"].between(-366 * 86400.0, 4.2e9).all()  # seconds, not 1e95
    assert df["track_id"].map(lambda v: isinstance(v, str) and v.strip() == v and v).all()
    rows = df["row"].to_numpy()
    assert rows.min() >= 1 and len(set(rows)) == len(rows)
    assert not df.duplicated(["timestamp", "track_id"]).any()


def _check_reference(df: pd.DataFrame) -> None:
    _check_rows(df)
    for col in ("timestamp", "lat", "lon", "heading_deg", "speed_mps"):
        assert df[col].dtype == float and np.isfinite(df[col]).all(), col
    assert df["lat"].between(-90, 90).all() and df["lon"].between(-180, 180).all()
    assert df["heading_deg"].between(0, 360).all() and df["speed_mps"].between(0, 120).all()
    if "length_m" in df.columns:
        known = df["length_m"].dropna()
        assert (known > 0).all() and (known <= 60).all()


def _check_camera(tracks: Any) -> None:
    df = tracks.tracks
    _check_rows(df)
    box = df[["x1", "y1", "x2", "y2"]].to_numpy(float)
    assert np.isfinite(box).all() and (np.abs(box) <= 1e5).all()
    assert (box[:, 0] < box[:, 2]).all() and (box[:, 1] < box[:, 3]).all()
    assert np.isfinite(df["timestamp"].to_numpy(float)).all()
    assert sum(tracks.dropped.values()) <= 0.01 * tracks.rows_read


def _check_site(site: Site) -> None:
    assert site.reference and site.cameras
    for entry in [*site.reference, *site.cameras]:  # one rule for every path
        for key in ("tracks", "video", "image"):
            value = getattr(entry, key, None)
            inside = value is None or Path(value).is_absolute()
            assert inside or os.path.normpath(value).split(os.sep)[0] != "..", value
    for path in site.input_paths().values():
        assert path.is_absolute()


def _check_cameras(f: Any) -> None:
    for cid, cam in f.cameras.items():
        assert cam.id == cid and math.isfinite(cam.focal_px) and cam.width > 0
        assert np.isfinite(cam.pinhole().K).all()


# ------------------------------------------------------------------ inputs

CELL = st.one_of(
    st.sampled_from(BAD_CELLS),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.text(alphabet=st.characters(codec="utf-8"), max_size=6),
)


def _csv_text(names: list[str]) -> st.SearchStrategy[str]:
    header = st.lists(st.sampled_from([*names, "x", "", "timestamp"]), min_size=0, max_size=10)
    row = st.lists(CELL, min_size=0, max_size=10)
    sep = st.sampled_from([",", ",", ",", ";", "\t", ",,"])
    end = st.sampled_from(["\n", "\r\n", ",\n", "\n\n", ""])

    @st.composite
    def build(draw: st.DrawFn) -> str:
        s, e = draw(sep), draw(end)
        lines = [s.join(draw(header))] + [s.join(draw(row)) for _ in range(draw(st.integers(0, 8)))]
        return e.join(lines) + (e if draw(st.booleans()) else "")

    return build()


def _valid_reference(n: int, k: int) -> dict[str, list[str]]:
    return {
        "timestamp": [f"{0.1 * r:.1f}" for r in range(n)],
        "track_id": [str(r % 3) for r in range(n)],
        "lat": [f"{30.27 + 1e-5 * (r + k):.6f}" for r in range(n)],
        "lon": [f"{120.15 + 1e-5 * r:.6f}" for r in range(n)],
        "heading_deg": [f"{(37.0 * (r + k)) % 360:.1f}" for r in range(n)],
        "speed_mps": [f"{(r + k) % 20:.1f}" for r in range(n)],
        "length_m": [f"{3 + (r + k) % 9:.1f}" for r in range(n)],
        "class": ["car"] * n,
    }


def _valid_camera(n: int, k: int) -> dict[str, list[str]]:
    x1 = [(97.0 * (r + k)) % 1800 for r in range(n)]
    y1 = [(53.0 * (r + k)) % 1000 for r in range(n)]
    return {
        "timestamp": [f"{0.1 * r:.1f}" for r in range(n)],
        "track_id": [str(r % 3) for r in range(n)],
        "x1": [f"{x:.1f}" for x in x1],
        "y1": [f"{y:.1f}" for y in y1],
        "x2": [f"{x + 5 + (r * 7) % 90:.1f}" for r, x in enumerate(x1)],
        "y2": [f"{y + 5 + (r * 5) % 50:.1f}" for r, y in enumerate(y1)],
        "score": [f"{(r % 10) / 10:.1f}" for r in range(n)],
        "class": ["car"] * n,
    }


@st.composite
def _one_bad_cell(
    draw: st.DrawFn, make: Callable[[int, int], dict[str, list[str]]]
) -> dict[str, list[str]]:
    """A valid table (column -> cells as text) with one cell replaced."""
    n = draw(st.integers(1, 12))
    table = make(n, draw(st.integers(0, 1000)))
    col = draw(st.sampled_from(list(table)))
    table[col][draw(st.integers(0, n - 1))] = draw(CELL)
    return table


def _write_bytes(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _write_csv_table(path: Path, table: dict[str, list[str]]) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table)
    w.writerows(zip(*table.values(), strict=True))
    path.write_text(buf.getvalue(), encoding="utf-8", errors="surrogatepass")
    return path


def _write_parquet_table(path: Path, table: dict[str, list[str]], numeric: bool) -> Path:
    """Text columns, or (``numeric``) float columns where every cell parses, as a tool
    that writes typed Parquet would."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = {}
    for name, cells in table.items():
        floats = [_as_float(c) for c in cells] if numeric else None
        use = floats is not None and None not in floats
        cols[name] = pa.array(
            floats if use else [c.encode("utf-8", "replace").decode() for c in cells]
        )
    pq.write_table(pa.table(cols), path)
    return path


def _as_float(cell: str) -> float | None:
    try:
        return float(cell)
    except (ValueError, OverflowError):
        return None


def _camera_reader(path: Path) -> Any:
    return read_camera_track_file(path, fps=10.0, image_size=(1920, 1080))


# ------------------------------------------------------------------ reference tracks


@REF_N
@given(data=st.binary(max_size=3000))
@example(data=REF_HUGE.encode())
def test_reference_csv_random_bytes(work: Path, data: bytes) -> None:
    _read_or_refuse(read_reference_tracks, _write_bytes(work / "r.csv", data), _check_reference)


@REF_N
@given(text=_csv_text(REF))
@example(text=REF_HUGE)
def test_reference_csv_random_text(work: Path, text: str) -> None:
    path = _write_bytes(work / "r.csv", text.encode("utf-8", "surrogatepass"))
    _read_or_refuse(read_reference_tracks, path, _check_reference)


@REF_N
@given(df=_one_bad_cell(_valid_reference))
def test_reference_csv_one_bad_cell(work: Path, df: dict[str, list[str]]) -> None:
    path = _write_csv_table(work / "r.csv", df)
    _read_or_refuse(read_reference_tracks, path, _check_reference)


@REF_N
@given(data=st.binary(max_size=3000))
@example(data=REF_PARQUET_FAST)
def test_reference_parquet_random_bytes(work: Path, data: bytes) -> None:
    path = _write_bytes(work / "r.parquet", b"PAR1" + data if data[:1] == b"\x00" else data)
    _read_or_refuse(read_reference_tracks, path, _check_reference)


@REF_N
@given(df=_one_bad_cell(_valid_reference), numeric=st.booleans())
def test_reference_parquet_one_bad_cell(
    work: Path, df: dict[str, list[str]], numeric: bool
) -> None:
    path = _write_parquet_table(work / "r.parquet", df, numeric)
    _read_or_refuse(read_reference_tracks, path, _check_reference)


@REF_N
@given(
    columns=st.lists(st.sampled_from([*REF, "x"]), min_size=1, max_size=9),
    kind=st.sampled_from(["float", "int", "str", "bool", "datetime", "mixed", "last_huge"]),
    n=st.integers(0, 6),
)
@example(columns=REF[:6], kind="last_huge", n=2)
def test_reference_parquet_random_tables(work: Path, columns: list[str], kind: str, n: int) -> None:
    path = _random_table(work / "r.parquet", columns, kind, n)
    _read_or_refuse(read_reference_tracks, path, _check_reference)


def _random_table(path: Path, columns: list[str], kind: str, n: int) -> Path:
    """A Parquet file of ``columns`` (duplicates allowed, as in a file) of one type
    (``last_huge``: column j holds j + 0.5 k, the last column 1e308)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    values: dict[str, Any] = {
        "float": [0.5 * k for k in range(n)],
        "int": list(range(n)),
        "str": [f"v{k}" for k in range(n)],
        "bool": [k % 2 == 0 for k in range(n)],
        "datetime": pd.to_datetime(list(range(n)), unit="s"),
        "mixed": [str(k) if k % 2 else None for k in range(n)],
    }
    if kind == "last_huge":  # column j holds j + 0.5 k, the last one 1e308
        arrays = [pa.array([j + 0.5 * k for k in range(n)]) for j in range(len(columns) - 1)]
        arrays.append(pa.array([1e308] * n))
    else:
        arrays = [pa.array(values[kind]) for _ in columns]
    pq.write_table(pa.table(arrays, names=columns), path)
    return path


# ------------------------------------------------------------------ camera tracks


@CAM_N
@given(data=st.binary(max_size=3000))
@example(data=CAM_HUGE.encode())
def test_camera_csv_random_bytes(work: Path, data: bytes) -> None:
    _read_or_refuse(_camera_reader, _write_bytes(work / "c.csv", data), _check_camera)


@CAM_N
@given(text=_csv_text(CAM))
@example(text=CAM_HUGE)
def test_camera_csv_random_text(work: Path, text: str) -> None:
    path = _write_bytes(work / "c.csv", text.encode("utf-8", "surrogatepass"))
    _read_or_refuse(_camera_reader, path, _check_camera)


@CAM_N
@given(df=_one_bad_cell(_valid_camera))
def test_camera_csv_one_bad_cell(work: Path, df: dict[str, list[str]]) -> None:
    _read_or_refuse(_camera_reader, _write_csv_table(work / "c.csv", df), _check_camera)


@CAM_N
@given(data=st.binary(max_size=3000))
@example(data=CAM_PARQUET_FAR)
def test_camera_parquet_random_bytes(work: Path, data: bytes) -> None:
    _read_or_refuse(_camera_reader, _write_bytes(work / "c.parquet", data), _check_camera)


@CAM_N
@given(df=_one_bad_cell(_valid_camera), numeric=st.booleans())
def test_camera_parquet_one_bad_cell(work: Path, df: dict[str, list[str]], numeric: bool) -> None:
    path = _write_parquet_table(work / "c.parquet", df, numeric)
    _read_or_refuse(_camera_reader, path, _check_camera)


@CAM_N
@given(
    columns=st.lists(st.sampled_from([*CAM, "x"]), min_size=1, max_size=9),
    kind=st.sampled_from(["float", "int", "str", "bool", "datetime", "mixed", "last_huge"]),
    n=st.integers(0, 6),
)
@example(columns=CAM[:6], kind="last_huge", n=2)
def test_camera_parquet_random_tables(work: Path, columns: list[str], kind: str, n: int) -> None:
    path = _random_table(work / "c.parquet", columns, kind, n)
    _read_or_refuse(_camera_reader, path, _check_camera)


# ------------------------------------------------------------------ MOTChallenge text

MOT_FIELDS = ["frame", "id", "bb_left", "bb_top", "bb_width", "bb_height", "conf", "x", "y"]


@CAM_N
@given(data=st.binary(max_size=3000))
@example(data=MOT_HUGE.encode())
def test_mot_random_bytes(work: Path, data: bytes) -> None:
    _read_or_refuse(_camera_reader, _write_bytes(work / "c.txt", data), _check_camera)


@CAM_N
@given(text=_csv_text(MOT_FIELDS))
@example(text=MOT_HUGE)
def test_mot_random_text(work: Path, text: str) -> None:
    path = _write_bytes(work / "c.txt", text.encode("utf-8", "surrogatepass"))
    _read_or_refuse(_camera_reader, path, _check_camera)


@CAM_N
@given(
    n=st.integers(1, 12),
    bad=st.tuples(st.integers(0, 11), st.integers(0, 8), CELL),
    extra=st.integers(0, 3),
)
def test_mot_one_bad_cell(work: Path, n: int, bad: tuple[int, int, str], extra: int) -> None:
    rows = [
        [str(1 + k // 3), str(k % 3), "100", "200", "40", "30", "0.9", "-1", "-1"][: 6 + extra]
        for k in range(n)
    ]
    r, c, cell = bad
    if r < n and c < len(rows[r]):
        rows[r][c] = cell.replace(",", ";").replace("\n", " ")
    path = _write_bytes(work / "c.txt", "\n".join(",".join(x) for x in rows).encode())
    _read_or_refuse(_camera_reader, path, _check_camera)


# ------------------------------------------------------------------ site files

YAML_SCALAR = st.one_of(
    st.sampled_from(BAD_CELLS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**20), 10**20),
    st.booleans(),
    st.none(),
    st.text(max_size=8),
)
YAML_VALUE = st.recursive(
    YAML_SCALAR,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from(["id", "tracks", "lat", "x", "initial"]), inner, max_size=4
        )
    ),
    max_leaves=12,
)
GOOD_SITE: dict[str, Any] = {
    "name": "s",
    "reference": [{"id": "lidar-1", "tracks": "lidar-1.csv"}],
    "cameras": [
        {
            "id": "cam-east",
            "lat": 30.2741,
            "lon": 120.1551,
            "width": 1920,
            "height": 1080,
            "tracks": "cam-east.csv",
            "fps": 10,
            "initial": {"height_m": 8.0, "pitch_deg": 10.0},
        }
    ],
}
SITE_KEYS = [
    ("name",),
    ("reference", 0, "id"),
    ("reference", 0, "tracks"),
    ("cameras", 0, "id"),
    ("cameras", 0, "lat"),
    ("cameras", 0, "width"),
    ("cameras", 0, "tracks"),
    ("cameras", 0, "fps"),
    ("cameras", 0, "start_time"),
    ("cameras", 0, "video"),
    ("cameras", 0, "image"),
    ("cameras", 0, "initial", "pitch_deg"),
    ("cameras", 0, "initial"),
    ("cameras", 0),
    ("cameras",),
    ("reference",),
    ("extra",),
]


def _site(path: Path) -> Site:
    return load_site(path)


@SITE_N
@given(data=st.binary(max_size=3000))
@example(data=SITE_NOT_STR_KEYS.encode())
def test_site_random_bytes(work: Path, data: bytes) -> None:
    _read_or_refuse(_site, _write_bytes(work / "site.yaml", data), _check_site)


@SITE_N
@given(text=st.text(alphabet="ab:- \n[]{},&*!'\"#|>?%@`0.9\t", max_size=400))
@example(text=SITE_ROOT)
def test_site_random_yaml_like_text(work: Path, text: str) -> None:
    _read_or_refuse(_site, _write_bytes(work / "site.yaml", text.encode()), _check_site)


@SITE_N
@given(key=st.sampled_from(SITE_KEYS), value=YAML_VALUE)
@example(key=("cameras", 0, "tracks"), value="../../secret.csv")
def test_site_one_bad_value(work: Path, key: tuple[Any, ...], value: Any) -> None:
    site = json.loads(json.dumps(GOOD_SITE))
    node = site
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    try:
        text = yaml.safe_dump(site, allow_unicode=True)
    except (yaml.YAMLError, ValueError):
        return
    _read_or_refuse(_site, _write_bytes(work / "site.yaml", text.encode()), _check_site)


# ------------------------------------------------------------------ cameras.json

GOOD_CAMERA = {
    "lat": 30.2741, "lon": 120.1551, "height_m": 8.0, "heading_deg": 75.0,
    "pitch_deg": 12.0, "roll_deg": 0.0, "focal_px": 1400.0, "cx": 960.0, "cy": 540.0,
    "width": 1920, "height": 1080, "time_offset_s": 0.5, "model": "pinhole-ground-plane",
    "fx": 1400.0, "fy": 1400.0, "dist": [0.0, 0.0, 0.0, 0.0, 0.0], "road_slope": [0.0, 0.0],
    "fit": {"status": "ok"},
}  # fmt: skip
JSON_VALUE = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**400), 10**400) | st.floats() | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner),
    max_leaves=10,
)


def _json_text(data: Any) -> bytes:
    return json.dumps(data, allow_nan=True).encode()


@JSON_N
@given(data=st.binary(max_size=3000) | st.integers(0, 5000).map(lambda n: b"[" * n))
def test_cameras_json_random_bytes(work: Path, data: bytes) -> None:
    _read_or_refuse(read_cameras_file, _write_bytes(work / "cameras.json", data), _check_cameras)


@JSON_N
@given(data=JSON_VALUE)
@example(data={**GOOD_CAMERA, "lat": 10**400})
def test_cameras_json_random_json(work: Path, data: Any) -> None:
    doc = {"cameras": {"cam": data}} if isinstance(data, dict) else data
    path = _write_bytes(work / "cameras.json", _json_text(doc))
    _read_or_refuse(read_cameras_file, path, _check_cameras)


@JSON_N
@given(
    key=st.sampled_from([*GOOD_CAMERA, "history", "failed", "cameras"]),
    value=JSON_VALUE | st.sampled_from([0, -1, 1e308, -1e308, 10**400, "", None, True]),
)
def test_cameras_json_one_bad_value(work: Path, key: str, value: Any) -> None:
    doc: dict[str, Any] = {"site": "s", "cameras": {"cam-east": dict(GOOD_CAMERA)}}
    if key in ("history", "failed", "cameras"):
        doc[key] = value
    else:
        doc["cameras"]["cam-east"][key] = value
    path = _write_bytes(work / "cameras.json", _json_text(doc))
    _read_or_refuse(read_cameras_file, path, _check_cameras)
