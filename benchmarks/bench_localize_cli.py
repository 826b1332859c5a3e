"""`roadsync localize` end to end on a day-sized file: reading, checking, writing.

A camera-track file of ``--rows`` rows (default 5,000,000: about six hours of one busy
intersection camera) is made by tiling one camera of a generated scene in time (each
tile's tracks get new ids), with a cameras.json of that camera (the generator's true
camera). Each measurement is its own process, pinned to one core (``taskset``, with
``OMP_NUM_THREADS=1``); wall time, rows per second and peak memory (the child's
``ru_maxrss``, from ``os.wait4``):

1. ``roadsync localize`` CSV -> CSV and Parquet -> Parquet (the streaming path).
2. The same command's reading, checking, context windows and writing alone: the
   streaming library call with a localiser that only copies its input's boxes into
   the real localiser's output columns (what the command would take with an
   infinitely fast localiser).
3. The whole-file path as ``localize`` was before streaming (the whole file read by
   ``read_camera_track_file``, one ``localize_tracks`` call, ``write_csv_atomic``),
   with this tree's localiser, and ``--baseline``'s command (default: the commit before
   streaming) as it was, from ``git archive``.
4. The library call ``localize_tracks`` in this process on the same rows, in the
   chunks the command gives it (boxes per second; smoothed, the default, and per box
   and causal), and how far the streamed positions
   are from the whole-file path's.
5. Accuracy: on generated scenes (the default intersection, the class-free one with
   queues), the footprint-centre RMSE within 60 m of the true camera's positions when
   each camera's file is localised at once and when it is streamed (the command's
   windows, small chunks).

    OMP_NUM_THREADS=1 python benchmarks/bench_localize_cli.py [--rows N] [--no-baseline]

Writes ``results/localize_cli.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from _common import write_result

if TYPE_CHECKING:
    import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
CAMERA = "cam-east"


# ------------------------------------------------------------------------ data


def make_data(work: Path, rows: int, seed: int, duration_s: float) -> dict[str, Any]:
    """A camera-track CSV and Parquet of ``rows`` rows and its cameras.json."""
    import numpy as np
    import pandas as pd
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    from roadsync.io.cameras_json import write_cameras_json
    from roadsync.io.site import load_site
    from roadsync.sim import simulate_to
    from roadsync.sim.truth_eval import Truth, oracle_camera

    site_file = simulate_to(work / "scene", preset="default", seed=seed, duration_s=duration_s)
    site = load_site(site_file)
    entry = next(c for c in site.cameras if c.id == CAMERA)
    assert entry.tracks is not None
    scene = pd.read_csv(site.path(entry.tracks), dtype={"track_id": str, "class": str})
    codes = pd.factorize(scene["track_id"])[0]
    span = float(np.ceil(scene["timestamp"].max() + 0.1))
    reps = -(-rows // len(scene))
    k = np.repeat(np.arange(reps), len(scene))[:rows]
    src = np.tile(np.arange(len(scene)), reps)[:rows]
    base = scene.iloc[src].reset_index(drop=True)
    ids = codes[src] + 100_000 * k  # a tracker's ids, new for every tile
    table = pa.table(
        {
            "timestamp": np.round(base["timestamp"].to_numpy() + span * k, 3),
            "track_id": pa.array(ids.astype(np.int64)),
            **{c: base[c].to_numpy(float) for c in ("x1", "y1", "x2", "y2", "score")},
            "class": pa.array(base["class"].to_numpy(object)),
        }
    )
    csv_path, pq_path = work / "tracks.csv", work / "tracks.parquet"
    pacsv.write_csv(table, csv_path, pacsv.WriteOptions(quoting_style="none"))
    pq.write_table(table, pq_path)
    cams = write_cameras_json(
        work / "cameras.json", "bench", {CAMERA: oracle_camera(Truth(site_file.parent), CAMERA)}
    )
    return {
        "csv": str(csv_path),
        "parquet": str(pq_path),
        "cameras": str(cams),
        "scene_rows": len(scene),
        "scene_seconds": span,
        "tiles": reps,
        "file_hours": round(span * reps / 3600.0, 2),
        "csv_mb": round(csv_path.stat().st_size / 1e6, 1),
        "parquet_mb": round(pq_path.stat().st_size / 1e6, 1),
    }


# ------------------------------------------------------------------------ children


def run(cmd: list[str], env_path: str | None = None) -> dict[str, Any]:
    """Run ``cmd`` pinned to one core; wall time and its own peak memory."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    if env_path is not None:
        env["PYTHONPATH"] = env_path
    pinned = ["taskset", "-c", "0", *cmd] if shutil.which("taskset") else cmd
    t0 = time.perf_counter()
    proc = subprocess.Popen(pinned, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    out = proc.stdout.read().decode() if proc.stdout else ""
    err = proc.stderr.read().decode() if proc.stderr else ""
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {code}: {err[-2000:]}")
    return {
        "wall_s": round(wall, 2),
        "peak_rss_mb": round(usage.ru_maxrss / 1024.0, 1),  # kilobytes on Linux
        "stdout": out.strip(),
        "pinned_one_core": pinned is not cmd,
    }


def _rate(res: dict[str, Any], rows: int) -> dict[str, Any]:
    return {**res, "stdout": res["stdout"][-300:], "rows_per_s": round(rows / res["wall_s"])}


def copy_localizer(columns: dict[str, str]) -> Any:
    """A stand-in localiser with the real one's output columns (``columns``: name ->
    dtype kind, from the real one on a sample) and no maths: every number a copy of a
    box edge's pixels, scaled, as many digits as a computed value writes."""
    import numpy as np
    import pandas as pd

    def localize(camera: Any, tracks: pd.DataFrame) -> pd.DataFrame:
        b = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
        east, north = 0.05 * (b[:, 0] + b[:, 2]) - 96.0 + 1e-9, 0.1 * b[:, 3] - 50.0 + 1e-9
        made = {
            "timestamp": tracks["timestamp"].to_numpy(float) - camera.time_offset_s,
            "track_id": tracks["track_id"].to_numpy(),
            "lat": camera.lat + north / 111_000.0,
            "lon": camera.lon + east / 96_000.0,
            "flag": np.where(np.isfinite(east), "", "above_horizon"),
        }
        out = {}
        for k, (name, kind) in enumerate(columns.items()):
            if name in made:
                out[name] = made[name]
            elif kind == "f":
                out[name] = (east if k % 2 else north) * (1.0 + 0.1 * k)
            else:
                out[name] = made["flag"]
        return pd.DataFrame(out)

    return localize


def io_only(cameras: str, src: str, out: str, chunk_rows: int) -> None:
    """Child: the streaming path with ``copy_localizer`` in the real localiser's
    columns (learnt from it on the file's first 2,000 rows)."""
    from roadsync.io.cameras_json import read_cameras_file
    from roadsync.io.stream import localize_stream, read_camera_chunks
    from roadsync.sync import localize_tracks

    cam = read_cameras_file(cameras).cameras[CAMERA]
    sample = localize_tracks(cam, next(read_camera_chunks(src, chunk_rows=2000)))
    columns = {str(c): sample[c].dtype.kind for c in sample.columns}
    fake = copy_localizer(columns)
    s = localize_stream(cam, src, out, chunk_rows=chunk_rows, localizer=fake)
    print(f"{s.rows} rows, {s.chunks} chunks, at most {s.max_rows} rows at once; {list(columns)}")


def whole_file(cameras: str, src: str, out: str) -> None:
    """Child: ``localize`` as it was before streaming, with this tree's localiser."""
    from roadsync.io.cameras_json import read_cameras_file
    from roadsync.io.tables import write_csv_atomic
    from roadsync.io.tracks import read_camera_track_file
    from roadsync.sync import localize_tracks

    cam = read_cameras_file(cameras).cameras[CAMERA]
    df = read_camera_track_file(src, keep_degenerate=True).tracks
    write_csv_atomic(localize_tracks(cam, df.sort_values("row")), out)
    print(f"{len(df)} rows")


# ------------------------------------------------------------------------ parts


def library_rate(
    data: dict[str, Any], chunk_rows: int, options: dict[str, Any] | None = None
) -> dict[str, Any]:
    """localize_tracks on the same rows, chunk by chunk as the command calls it (with
    ``options``: another of its modes)."""
    from roadsync.io.cameras_json import read_cameras_file
    from roadsync.io.stream import read_camera_chunks
    from roadsync.sync import localize_tracks

    cam = read_cameras_file(data["cameras"]).cameras[CAMERA]
    seconds, rows = 0.0, 0
    for chunk in read_camera_chunks(data["csv"], chunk_rows=chunk_rows):
        t0 = time.perf_counter()
        localize_tracks(cam, chunk, **(options or {}))
        seconds += time.perf_counter() - t0
        rows += len(chunk)
    return {"boxes": rows, "seconds": round(seconds, 2), "boxes_per_s": round(rows / seconds)}


def position_differences(streamed: Path, whole: Path) -> dict[str, Any]:
    """How far the streamed positions are from the whole-file path's (metres)."""
    import numpy as np
    import pandas as pd

    cols = ["east_m", "north_m"]
    a = pd.read_csv(streamed, usecols=cols, engine="pyarrow")
    b = pd.read_csv(whole, usecols=cols, engine="pyarrow")
    d = np.hypot(*(a[cols].to_numpy(float) - b[cols].to_numpy(float)).T)
    d = d[np.isfinite(d)]
    return {
        "rows": len(d),
        "share_over_1mm": round(float(np.mean(d > 1e-3)), 4),
        "share_over_10cm": round(float(np.mean(d > 0.1)), 4),
        "median_m": float(np.median(d)),
        "p99_m": round(float(np.quantile(d, 0.99)), 4),
        "max_m": round(float(d.max()), 3),
    }


def _streamed(
    work: Path, camera: Any, tracks: pd.DataFrame, windows: tuple[float, float], chunk_rows: int
) -> tuple[pd.DataFrame, str | None]:
    """``tracks`` localised by the streaming path (written in the file's order, read
    back in the order given) and why it was not streamed, if it was not."""
    import numpy as np
    import pandas as pd

    from roadsync.io.stream import localize_stream

    order = np.argsort(tracks["row"].to_numpy(), kind="stable")  # the file's order
    src, dst = work / "acc-tracks.csv", work / "acc-positions.parquet"
    tracks.iloc[order].drop(columns=["row"]).to_csv(src, index=False)
    summary = localize_stream(
        camera, src, dst, chunk_rows=chunk_rows, context_s=windows[0], lookahead_s=windows[1]
    )
    back = np.empty_like(order)
    back[order] = np.arange(len(order))
    return pd.read_parquet(dst).iloc[back].reset_index(drop=True), summary.whole_file


def accuracy(work: Path, presets: list[str], seconds: float, chunk_rows: int) -> dict[str, Any]:
    """Footprint-centre RMSE within 60 m against the generator's truth (the true
    camera), the whole file localised at once against streamed with the command's
    windows (and with 10 s of context and 5 s of look-ahead), chunks of ``chunk_rows``
    (small: many chunk edges), per camera."""
    import numpy as np

    from roadsync.io.stream import CONTEXT_S, LOOKAHEAD_S
    from roadsync.sim import PRESETS, simulate_to
    from roadsync.sim.truth_eval import Truth, camera_truth_rows, localised_rows, oracle_camera

    windows = [(CONTEXT_S, LOOKAHEAD_S), (10.0, 5.0)]
    out: dict[str, Any] = {}
    for preset in [p for p in presets if p in PRESETS]:
        site = simulate_to(work / f"acc-{preset}", preset=preset, seed=0, duration_s=seconds)
        truth = Truth(site.parent)
        per_cam: dict[str, Any] = {}
        for cam_id in truth.meta["cameras"]:
            cam = oracle_camera(truth, cam_id)
            rows = camera_truth_rows(truth, cam_id)
            got = localised_rows(truth, cam, rows=rows)
            near = got["scored"].to_numpy(bool) & (got["distance_m"].to_numpy() <= 60.0)
            whole = float(np.sqrt(np.mean(got.loc[near, "error_m"].to_numpy() ** 2)))
            figures: dict[str, Any] = {"rows": len(rows), "whole_file_rmse_m": round(whole, 4)}
            for w in windows:
                loc, note = _streamed(work, cam, rows_for_localiser(rows), w, chunk_rows)
                got = localised_rows(truth, cam, rows=rows, localize=lambda _c, _t, r=loc: r)
                err = got.loc[near, "error_m"].to_numpy()
                key = f"streamed_{w[0]:g}s_{w[1]:g}s"
                figures[f"{key}_rmse_m"] = round(float(np.sqrt(np.mean(err**2))), 4)
                figures[f"{key}_ratio"] = round(figures[f"{key}_rmse_m"] / whole, 3)
                if note:
                    figures[f"{key}_not_streamed"] = note
            per_cam[cam_id] = figures
        out[preset] = per_cam
    return out


def rows_for_localiser(rows: pd.DataFrame) -> pd.DataFrame:
    """The camera's columns of :func:`camera_truth_rows` (what localised_rows passes)."""
    truth_cols = {"vehicle_id", "kind", "site_t", "distance_m"}
    return rows[[c for c in rows.columns if c not in truth_cols and not c.startswith("true_")]]


def baseline_tree(work: Path, commit: str) -> Path:
    """The source of ``commit`` (git archive: no worktree, nothing changed in .git)."""
    dest = work / f"base-{commit[:10]}"
    dest.mkdir()
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", commit, "src"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest / "src"


def commit_before_streaming() -> str:
    added = subprocess.run(
        ["git", "-C", str(ROOT), "log", "--diff-filter=A", "--format=%H", "--",
         "src/roadsync/io/stream.py"],
        check=True, capture_output=True, text=True,
    ).stdout.split()  # fmt: skip
    first = added[-1] if added else "HEAD"
    return subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", f"{first}~1"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip


def child(argv: list[str]) -> None:
    """The steps run in their own processes (this one stays small: a child's peak
    memory as the kernel reports it includes its parent's at the fork)."""
    kind, *rest = argv
    if kind == "windows":
        from roadsync.io.stream import CHUNK_ROWS, CONTEXT_S, LOOKAHEAD_S

        chunk = {"chunk_rows": CHUNK_ROWS, "context_s": CONTEXT_S, "lookahead_s": LOOKAHEAD_S}
        print(json.dumps(chunk))
    elif kind == "data":
        print(json.dumps(make_data(Path(rest[0]), int(rest[1]), int(rest[2]), float(rest[3]))))
    elif kind == "io":
        io_only(rest[0], rest[1], rest[2], int(rest[3]))
    elif kind == "whole":
        whole_file(*rest)
    elif kind == "library":
        options = json.loads(rest[2]) if len(rest) > 2 else None
        print(json.dumps(library_rate(json.loads(rest[0]), int(rest[1]), options)))
    elif kind == "diff":
        print(json.dumps(position_differences(Path(rest[0]), Path(rest[1]))))
    elif kind == "accuracy":
        found = accuracy(Path(rest[0]), ["default", "class-free"], float(rest[1]), int(rest[2]))
        print(json.dumps(found))


def tree_state() -> dict[str, Any]:
    """The commit measured and the source files changed beside it (other work)."""

    def git(*a: str) -> str:
        return subprocess.run(
            ["git", "-C", str(ROOT), *a], capture_output=True, text=True, check=False
        ).stdout.strip()

    changed = [line[3:] for line in git("status", "--porcelain", "--", "src").splitlines()]
    return {"commit": git("rev-parse", "HEAD"), "uncommitted_src": changed}


# ------------------------------------------------------------------------ main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=5_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene-s", type=float, default=120.0, help="generated scene, tiled")
    ap.add_argument("--chunk-rows", type=int, default=None, help="default: the command's")
    ap.add_argument("--baseline", default=None, help="commit (default: before streaming)")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument(
        "--library-baseline",
        default=None,
        help="commit whose localize_tracks is timed too, in the same run (each mode, "
        "alternating with this tree's, twice): the library call's speed-up",
    )
    ap.add_argument("--no-whole-file", action="store_true")
    ap.add_argument("--no-accuracy", action="store_true")
    ap.add_argument("--accuracy-s", type=float, default=180.0, help="scene length")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child)
        return

    py, me = sys.executable, str(Path(__file__).resolve())
    windows = json.loads(run([py, me, "--child", "windows"])["stdout"])
    chunk_rows = args.chunk_rows or windows["chunk_rows"]
    result: dict[str, Any] = {
        "tree": tree_state(),
        "rows": args.rows,
        "chunk_rows": chunk_rows,
        "context_s": windows["context_s"],
        "lookahead_s": windows["lookahead_s"],
        "threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")},
    }
    with tempfile.TemporaryDirectory(prefix="bench-localize-") as tmp:
        work = Path(tmp)
        t0 = time.perf_counter()
        made = run(
            [py, me, "--child", "data", tmp, str(args.rows), str(args.seed), str(args.scene_s)]
        )
        data = json.loads(made["stdout"])
        result["data"] = {k: v for k, v in data.items() if k not in ("csv", "parquet", "cameras")}
        result["data"]["made_in_s"] = round(time.perf_counter() - t0, 1)
        print("data:", result["data"], flush=True)
        cams = str(data["cameras"])
        cli = [py, "-m", "roadsync", "localize", "--cameras", cams, "--camera", CAMERA]
        cli += ["--chunk-rows", str(chunk_rows)]
        e2e: dict[str, Any] = {}
        for kind in ("csv", "parquet"):
            out = work / f"positions.{kind}"
            res = run([*cli, "--tracks", str(data[kind]), "--out", str(out)])
            e2e[f"{kind}_to_{kind}"] = _rate(res, args.rows)
            print(kind, e2e[f"{kind}_to_{kind}"], flush=True)
        result["end_to_end"] = e2e  # "command" is the invocation (write_result)
        io: dict[str, Any] = {}
        for kind in ("csv", "parquet"):
            out = work / f"io-only.{kind}"
            res = run([py, me, "--child", "io", cams, str(data[kind]), str(out), str(chunk_rows)])
            io[f"{kind}_to_{kind}"] = _rate(res, args.rows)
            print("io only", kind, io[f"{kind}_to_{kind}"], flush=True)
        result["reading_checking_writing_only"] = io
        lib = run([py, me, "--child", "library", json.dumps(data), str(chunk_rows)])
        result["library"] = json.loads(lib["stdout"])
        print("library", result["library"], flush=True)
        modes: dict[str, Any] = {}
        for name, opts in (("per_box", {"smooth": False}), ("causal", {"causal": True})):
            call = [py, me, "--child", "library", json.dumps(data), str(chunk_rows)]
            lib_mode = run([*call, json.dumps(opts)])
            modes[name] = json.loads(lib_mode["stdout"])
            print("library", name, modes[name], flush=True)
        result["library_other_modes"] = modes
        if args.library_baseline:
            src = baseline_tree(work, args.library_baseline)
            compare: dict[str, Any] = {"commit": args.library_baseline}
            for name, opts in (("smoothed", {}), ("per_box", {"smooth": False}),
                               ("causal", {"causal": True})):  # fmt: skip
                call = [py, me, "--child", "library", json.dumps(data), str(chunk_rows)]
                call += [json.dumps(opts)]
                pairs = [
                    (json.loads(run(call, env_path=str(src))["stdout"])["seconds"],
                     json.loads(run(call)["stdout"])["seconds"])
                    for _ in range(2)
                ]  # fmt: skip
                compare[name] = {
                    "baseline_s": [b for b, _ in pairs],
                    "this_tree_s": [t for _, t in pairs],
                    "speedup": [round(b / t, 2) for b, t in pairs],
                }
                print("library vs", args.library_baseline, name, compare[name], flush=True)
            result["library_vs_baseline"] = compare
        lib_s = result["library"]["seconds"]
        result["command_minus_library_s"] = {
            k: round(v["wall_s"] - lib_s, 2) for k, v in e2e.items()
        }
        if not args.no_whole_file:
            whole = work / "whole.csv"
            res = run([py, me, "--child", "whole", cams, str(data["csv"]), str(whole)])
            result["whole_file_path_this_localiser"] = _rate(res, args.rows)
            print("whole file", result["whole_file_path_this_localiser"], flush=True)
            diff = run([py, me, "--child", "diff", str(work / "positions.csv"), str(whole)])
            result["streamed_vs_whole_file_positions"] = json.loads(diff["stdout"])
            print("differences", result["streamed_vs_whole_file_positions"], flush=True)
        if not args.no_baseline:
            commit = args.baseline or commit_before_streaming()
            src = baseline_tree(work, commit)
            out = work / "baseline.csv"
            res = run(
                [py, "-m", "roadsync", "localize", "--cameras", cams, "--camera", CAMERA,
                 "--tracks", str(data["csv"]), "--out", str(out)],
                env_path=str(src),
            )  # fmt: skip
            result["baseline"] = {"commit": commit, **_rate(res, args.rows)}
            result["speedup_csv_vs_baseline"] = round(
                res["wall_s"] / e2e["csv_to_csv"]["wall_s"], 2
            )
            result["peak_memory_ratio_csv_vs_baseline"] = round(
                e2e["csv_to_csv"]["peak_rss_mb"] / res["peak_rss_mb"], 3
            )
            print("baseline", result["baseline"], flush=True)
        if not args.no_accuracy:
            acc = run([py, me, "--child", "accuracy", tmp, str(args.accuracy_s), "5000"])
            result["accuracy_within_60m"] = json.loads(acc["stdout"])
            print("accuracy", result["accuracy_within_60m"], flush=True)
    path = write_result("localize_cli", result)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
