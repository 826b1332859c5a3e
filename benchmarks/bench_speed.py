"""Speed of one camera's synchronisation, and of localisation as a library call.

1. One camera with about 15,000 boxes (the default scene, cut to the length that gives
   that many boxes): roadsync's whole per-camera step (heading, coarse search,
   association rounds, least squares, quality) on one core, median of 5 runs. The same
   for a camera of the ``real-tracker`` preset (parked cars, fragments, false
   positives, a real lens), against the code of earlier commits (``--baseline``,
   default 2f6e0f4, the last one before the real-camera work, and ef00312, the last
   before the per-camera step's profiling round) on the same data in the same run,
   alternating, so that the machine's load weighs on all alike.
2. The paper's Adam against scipy's least_squares on the same paper loss and data:
   the time each needs to reach the same loss.
3. ``footprint_centres`` throughput (boxes per second, one core, no file I/O).

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_speed.py
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import ast
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from _common import write_result
from roadsync.geometry.camera import PinholeCamera
from roadsync.geometry.geodesy import wrap_deg
from roadsync.geometry.paper import PaperParams, paper_distance_bearing
from roadsync.io.site import load_site
from roadsync.io.tracks import read_camera_tracks
from roadsync.localize import footprint_centres
from roadsync.sim import simulate_to
from roadsync.sync.config import SyncConfig
from roadsync.sync.paper_fit import adam_fit, paper_loss
from roadsync.sync.paper_method import sync_camera_paper
from roadsync.sync.pipeline import load_reference
from roadsync.sync.roadsync_method import sync_camera_roadsync


def camera_15k(work: Path, preset: str = "default"):
    site = load_site(simulate_to(work / preset, preset=preset, seed=0))
    ref = load_reference(site)
    entry = site.cameras[0]
    cam = read_camera_tracks(site.path(entry.tracks))
    t_end = float(np.sort(cam["timestamp"].to_numpy())[min(15000, len(cam)) - 1])
    cam = cam[cam["timestamp"] <= t_end].reset_index(drop=True)
    ref = ref[ref["timestamp"] <= t_end + 1.0].reset_index(drop=True)
    return entry, cam, ref


def time_runs(fn, n: int = 5) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def paper_solvers(entry, cam, ref) -> dict[str, float]:
    """Adam vs least_squares on the paper's loss, on the paper method's matched points."""
    res = sync_camera_paper(entry, cam, ref, SyncConfig(method="paper"))
    fit = res.fit
    pairs = res.diagnostics["pairs"]
    # rebuild the matched data exactly as the paper method used it
    import pandas as pd

    from roadsync.geometry.geodesy import TangentPlane
    from roadsync.sync.association import reference_at
    from roadsync.sync.prepare import reference_local

    rl = reference_local(ref, entry.lat, entry.lon, TangentPlane(entry.lat, entry.lon))
    p = pd.DataFrame(pairs).merge(cam, on=["timestamp", "track_id"])
    vals = reference_at(
        rl, p["ref_id"].to_numpy(), p["timestamp"].to_numpy(), columns=("distance_m", "bearing_deg")
    )
    ok = np.isfinite(vals["distance_m"].to_numpy())
    u = ((p["x1"] + p["x2"]) / 2).to_numpy()[ok]
    v = p["y2"].to_numpy()[ok]
    d, a = vals["distance_m"].to_numpy()[ok], vals["bearing_deg"].to_numpy()[ok]
    s = fit["start"]
    p0 = PaperParams(s["vfov_deg"], s["pitch_deg"], s["height_m"], s["heading_deg"])
    lo = np.array([3.0, 0.0, 2.0, p0.heading_deg - 30])
    hi = np.array([100.0, 60.0, 40.0, p0.heading_deg + 30])

    def resid(x):
        dd, aa = paper_distance_bearing(u, v, entry.width, entry.height, PaperParams.from_array(x))
        r = np.concatenate([dd - d, wrap_deg(aa - a)])
        return np.nan_to_num(r, nan=1e3) / np.sqrt(len(u))

    def jac(x):
        _, _, jd, ja = paper_distance_bearing(
            u, v, entry.width, entry.height, PaperParams.from_array(x), jacobian=True
        )
        return np.nan_to_num(np.concatenate([jd, ja]) / np.sqrt(len(u)))

    t0 = time.perf_counter()
    sol = least_squares(resid, p0.as_array(), jac=jac, bounds=(lo, hi), method="trf")
    t_lsq = time.perf_counter() - t0
    lsq_loss, _ = paper_loss(u, v, d, a, entry.width, entry.height, PaperParams.from_array(sol.x))
    t0 = time.perf_counter()
    af = adam_fit(u, v, d, a, entry.width, entry.height, p0, lo, hi)
    t_adam = time.perf_counter() - t0
    # iterations Adam needs to come within 1 % of least_squares' loss
    target = lsq_loss * 1.01
    t0 = time.perf_counter()
    reached = (
        adam_fit(
            u, v, d, a, entry.width, entry.height, p0, lo, hi, tol=-1.0, max_iter=af.iterations
        )
        if af.loss_final > target
        else af
    )
    return {
        "points": len(u),
        "lsq_seconds": t_lsq,
        "lsq_loss": lsq_loss,
        "adam_seconds": t_adam,
        "adam_iterations": af.iterations,
        "adam_loss": af.loss_final,
        "adam_reached_lsq_loss_within_1pct": bool(reached.loss_final <= target),
        "speed_ratio_adam_over_lsq": t_adam / t_lsq,
        "_unused": time.perf_counter() - t0,
    }


def localize_throughput(n: int = 5_000_000) -> dict[str, float]:
    rng = np.random.default_rng(0)
    cam = PinholeCamera(1920, 1080, 1500.0, 270.0, 12.0, 0.5, 8.0)
    x1 = rng.uniform(0, 1800, n)
    y1 = rng.uniform(400, 1000, n)
    boxes = np.stack([x1, y1, x1 + 100, y1 + 60], axis=1)
    heading = rng.uniform(0, 360, n)
    size = np.full(n, 4.6), np.full(n, 1.85), np.full(n, 1.55)
    runs = time_runs(lambda: footprint_centres(cam, boxes, heading, *size), 3)
    best = min(runs)
    return {"boxes": n, "seconds_best": best, "boxes_per_second": n / best}


_BASELINE_RUNNER = """
import pickle, sys, time
from roadsync.io.site import load_site
from roadsync.io.tracks import validate_camera_tracks
from roadsync.sync.config import SyncConfig
from roadsync.sync.roadsync_method import sync_camera_roadsync
site_file, data_file, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
cam, ref = pickle.load(open(data_file, "rb"))
entry = load_site(site_file).cameras[0]
cam = validate_camera_tracks(cam.drop(columns=["row"], errors="ignore"))
runs, status = [], None
for _ in range(n):
    t0 = time.perf_counter()
    try:
        status = sync_camera_roadsync(entry, cam, ref, SyncConfig()).status
    except Exception as exc:  # the old code may fail on this camera: its time still counts
        status = f"error: {type(exc).__name__}"
    runs.append(time.perf_counter() - t0)
print(repr((runs, status)))
"""


def baseline_runs(commit: str, work: Path, site_file: Path, cam, ref, n: int) -> tuple:
    """Time the per-camera step of the code at ``commit`` on the same data (a git
    worktree, run in a subprocess with one thread)."""
    work.mkdir(parents=True, exist_ok=True)
    tree = work / "baseline"
    if not tree.exists():
        root = Path(__file__).resolve().parents[1]
        subprocess.run(
            ["git", "-C", str(root), "worktree", "add", "-q", "--detach", str(tree), commit],
            check=True,
        )
    data = work / "data.pkl"
    data.write_bytes(pickle.dumps((cam, ref)))
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", _BASELINE_RUNNER, str(site_file), str(data), str(n)],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    )
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])


def real_tracker_against(commits: list[str], work: Path, rounds: int = 2) -> dict:
    """The real-tracker camera: this code and the code at each of ``commits``,
    alternating (each baseline's runs followed by this code's, every round)."""
    entry, cam, ref = camera_15k(work, "real-tracker")
    site_file = work / "real-tracker" / "site.yaml"
    cfg = SyncConfig()
    new: list[float] = []
    old: dict[str, list[float]] = {c: [] for c in commits}
    status: dict[str, str | None] = {c: None for c in commits}
    root = Path(__file__).resolve().parents[1]
    try:
        for _ in range(rounds):
            for commit in commits:
                tree = work / f"baseline-{commit}"
                runs, status[commit] = baseline_runs(commit, tree, site_file, cam, ref, 3)
                old[commit] += runs
                new += time_runs(lambda: sync_camera_roadsync(entry, cam, ref, cfg), 3)
    finally:
        for commit in commits:
            tree = work / f"baseline-{commit}" / "baseline"
            subprocess.run(
                ["git", "-C", str(root), "worktree", "remove", "--force", str(tree)],
                check=False,
            )
    one = sync_camera_roadsync(entry, cam, ref, cfg)
    med = statistics.median(new)
    baselines = [
        {
            "commit": c,
            "runs_s": old[c],
            "median_s": statistics.median(old[c]),
            "status": status[c],
            "ratio_to_baseline": med / statistics.median(old[c]),
        }
        for c in commits
    ]
    first = baselines[0]
    return {
        "id": entry.id,
        "boxes": len(cam),
        "reference_rows": len(ref),
        "runs_s": new,
        "median_s": med,
        "status": one.status,
        "matched_tracks": one.fit["matched_tracks"],
        "baseline_commit": first["commit"],
        "baseline_runs_s": first["runs_s"],
        "baseline_median_s": first["median_s"],
        "baseline_status": first["status"],
        "ratio_to_baseline": first["ratio_to_baseline"],
        "baselines": baselines,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--baseline",
        nargs="+",
        default=["2f6e0f4", "ef00312"],
        help="commits to compare with (default: the last before the real-camera work, and "
        "the last before the per-camera step's profiling round)",
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        entry, cam, ref = camera_15k(Path(tmp))
        cfg = SyncConfig()
        runs = time_runs(lambda: sync_camera_roadsync(entry, cam, ref, cfg))
        one = sync_camera_roadsync(entry, cam, ref, cfg)
        paper = paper_solvers(entry, cam, ref)
        real = real_tracker_against(args.baseline, Path(tmp))
    paper.pop("_unused")
    loc = localize_throughput()
    result = {
        "camera": {
            "id": entry.id,
            "boxes": len(cam),
            "reference_rows": len(ref),
            "runs_s": runs,
            "median_s": statistics.median(runs),
            "status": one.status,
            "matched_tracks": one.fit["matched_tracks"],
        },
        "real_tracker_camera": real,
        "paper_loss_adam_vs_least_squares": paper,
        "localize_throughput": loc,
        "threads": {
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        },
    }
    print(result)
    print(f"wrote {write_result('speed', result)}")


if __name__ == "__main__":
    main()
