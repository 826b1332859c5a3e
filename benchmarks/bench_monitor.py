"""roadsync monitor: detection of moved or re-zoomed cameras, re-synchronisation, false
alarms and memory.

1. The default intersection (seed 0, 180 s) is synchronised; its cameras.json is the
   calibration every case starts from.
2. Changes (pan 0.3 deg, tilt 0.3 deg, zoom 5 %, a drift of 0.5 deg pan over 120 s) on
   every camera at t = 300 s of a 780 s run of the same scene (default traffic): the
   monitor runs over the stream (camera and reference files read in chunks of 10 s);
   per camera the detection delay, the change-time error, and the localisation error
   (truth vehicles, camera rows after the re-fit's data against the rows before the
   change) before and after the re-synchronisation.
3. False alarms: the unchanged cameras over ``--hours`` of light traffic (150 vehicles
   per hour per inbound lane), concatenated independent 600 s runs (traffic seeds 1...,
   the cameras of seed 0), through the monitor's test; the count against the rate the
   test claims.
4. Memory: peak RSS of ``roadsync monitor`` over streams of growing length.

    python benchmarks/bench_monitor.py [--hours 24] [--quick]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result
from roadsync.io.cameras_json import CalibratedCamera, read_cameras_file
from roadsync.monitor.command import MonitorConfig, camera_test, run_monitor
from roadsync.monitor.resync import vehicle_residuals
from roadsync.sim import presets
from roadsync.sim.bump import CameraBump
from roadsync.sim.generate import simulate
from roadsync.sim.write import write_site

CHANGE_AT_S = 300.0
CASES = {
    "pan_0.3deg": {"pan_deg": 0.3},
    "tilt_0.3deg": {"tilt_deg": 0.3},
    "zoom_5pct": {"zoom": 1.05},
    "drift_pan_0.5deg_120s": {"pan_deg": 0.5, "ramp_s": 120.0},
}


def calibrate(work: Path) -> Path:
    from roadsync.io.site import load_site
    from roadsync.sync import SyncConfig, sync_site, write_outputs

    site = write_site(simulate(presets.preset("default", 0)), work / "base")
    result = sync_site(load_site(site), SyncConfig(), jobs=1)
    return write_outputs(result, work / "base-out")["cameras"]


def localisation_rmse(
    cal: CalibratedCamera, scene_dir: Path, cam_id: str, t0: float, t1: float
) -> float:
    """RMS error (m) of ``cal``'s localised rows (moving vehicles) in [t0, t1) site time
    against the true vehicle positions."""
    from roadsync.geometry.geodesy import TangentPlane
    from roadsync.localize.vehicles import localize_tracks

    tracks = pd.read_csv(scene_dir / f"{cam_id}.csv")
    ids = pd.read_csv(scene_dir / "truth" / f"{cam_id}_ids.csv")
    truth = pd.read_parquet(scene_dir / "truth" / "vehicles.parquet")
    loc = localize_tracks(cal, tracks)
    sel = (loc["timestamp"] >= t0) & (loc["timestamp"] < t1) & (ids["kind"] == "moving")
    key = pd.DataFrame(
        {"timestamp": ids["timestamp"].round(3), "vehicle_id": ids["vehicle_id"], "k": sel}
    )
    tv = truth.assign(timestamp=truth["timestamp"].round(3))
    m = key.merge(tv[["timestamp", "vehicle_id", "lat", "lon"]], how="left")
    plane = TangentPlane(cal.lat, cal.lon)
    te = np.asarray(plane.enu(m["lat"].to_numpy(float), m["lon"].to_numpy(float)))
    err = np.hypot(te[:, 0] - loc["east_m"], te[:, 1] - loc["north_m"]).to_numpy()
    ok = m["k"].to_numpy(bool) & np.isfinite(err)
    return float(np.sqrt(np.mean(err[ok] ** 2)))


def change_case(work: Path, cameras: Path, name: str, bump: dict, seed: int) -> dict:
    base = presets.preset("default", 0)
    cfg = replace(
        base,
        seed=seed,
        duration_s=780.0,
        bumps=tuple(CameraBump(c.id, CHANGE_AT_S, **bump) for c in base.cameras),
    )
    scene = work / name
    write_site(simulate(cfg), scene)
    out = work / f"{name}-out"
    t0 = time.perf_counter()
    summary = run_monitor(scene / "site.yaml", cameras, out, MonitorConfig())
    seconds = time.perf_counter() - t0
    alerts = [json.loads(x) for x in (out / "alerts.jsonl").read_text().splitlines()]
    cams = read_cameras_file(out / "cameras.json")
    old = read_cameras_file(cameras).cameras
    per_cam = {}
    ramp = bump.get("ramp_s", 0.0)
    for cid in old:
        mine = [a for a in alerts if a["camera"] == cid and a["status"] == "detected"]
        done = [a for a in alerts if a["camera"] == cid and a["status"] != "detected"]
        row: dict = {"alerts": len(mine)}
        if mine:
            a = mine[0]
            row["detection_delay_s"] = a["time"] - CHANGE_AT_S
            row["change_time_error_s"] = a["change_time"] - CHANGE_AT_S
            row["change_time_error_after_ramp_s"] = (
                a["change_time"] - CHANGE_AT_S - ramp if ramp else None
            )
        if done:
            row["resync_status"] = done[-1]["status"]
            row["changed"] = done[-1].get("changed")
        new = cams.cameras.get(cid)
        if new is not None and new.valid_from is not None:
            end = new.valid_from + MonitorConfig().refit_s
            before = localisation_rmse(old[cid], scene, cid, 0.0, CHANGE_AT_S)
            after = localisation_rmse(new, scene, cid, end, cfg.duration_s)
            row.update(rmse_before_m=before, rmse_after_m=after, ratio=after / before)
        per_cam[cid] = row
    return {"cameras": per_cam, "monitor_seconds": seconds, "summary": summary}


def _code_key() -> str:
    """A hash of the monitor's code and this script (cached results are this code's)."""
    import roadsync.monitor

    files = [*sorted(Path(roadsync.monitor.__file__).parent.glob("*.py")), Path(__file__)]
    return hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()[:16]


def cached(cache: Path, name: str, compute: Callable[[], Any]) -> Any:
    """``compute()``, kept in ``cache`` under this code's hash (a rerun after a crash or
    for another part reuses it)."""
    f = cache / f"{name}-{_code_key()}.json"
    if f.exists():
        return json.loads(f.read_text())
    value = compute()
    cache.mkdir(parents=True, exist_ok=True)
    f.write_text(json.dumps(value, default=str))
    return value


def false_alarms(cameras: Path, hours: float, cache: Path) -> dict:
    base = presets.preset("default", 0)
    cams = read_cameras_file(cameras).cameras
    runs = int(np.ceil(hours * 3600.0 / 600.0))
    key = json.dumps({c: cal.to_dict() for c, cal in cams.items()}, sort_keys=True, default=str)
    cache = cache / hashlib.sha256(key.encode()).hexdigest()[:16]  # residuals of these cameras
    cache.mkdir(parents=True, exist_ok=True)
    samples: dict[str, list[pd.DataFrame]] = {c: [] for c in cams}
    for k in range(runs):
        f = cache / f"run{k}.parquet"
        if not f.exists():
            cfg = replace(base, seed=1000 + k, duration_s=600.0, arrival_rate_vph=150.0)
            sc = simulate(cfg)
            ref = sc.lidar_tracks.assign(track_id=sc.lidar_tracks["track_id"].astype(str))
            parts = []
            for cid, cal in cams.items():
                v = vehicle_residuals(cal, sc.camera_tracks[cid], ref).vehicles
                parts.append(v.assign(camera=cid))
            tmp = f.with_suffix(".tmp")
            pd.concat(parts, ignore_index=True).to_parquet(tmp)
            tmp.replace(f)
        df = pd.read_parquet(f)
        # a track cut by a run's start or end is an artefact of concatenating runs
        df = df[(df["t_start"] > 5.0) & (df["t_end"] < 595.0)]
        for cid in cams:
            v = df[df["camera"] == cid]
            shift = k * 600.0
            samples[cid].append(
                v.assign(**{c: v[c] + shift for c in ("t_start", "t_mid", "t_end")})
            )
    out, sweep = {}, []
    for cid, parts in samples.items():
        v = pd.concat(parts, ignore_index=True).sort_values("t_end")
        out[cid] = camera_test(v, MonitorConfig())
        # the calibration of the claim: with shorter stated times between false alarms
        # the count seen must match the count claimed
        for days in (1.0 / 24.0, 0.25, 1.0):
            for threshold in ("empirical", "normal"):
                r = camera_test(v, MonitorConfig(false_alarm_days=days, threshold=threshold))
                sweep.append(
                    {
                        "camera": cid,
                        "threshold": threshold,
                        "false_alarm_days": days,
                        "claimed": r["hours"] / (24.0 * days),
                        "seen": r["false_alarms"],
                    }
                )
    return {"hours": runs * 600.0 / 3600.0, "runs": runs, "cameras": out, "rate_check": sweep}


def memory(work: Path, cameras: Path, minutes: list[int]) -> list[dict]:
    base = presets.preset("default", 0)
    rows = []
    for m in minutes:
        scene = work / f"mem{m}"
        cfg = replace(base, seed=7, duration_s=60.0 * m, arrival_rate_vph=150.0)
        write_site(simulate(cfg), scene)
        cmd = [sys.executable, "-m", "roadsync", "monitor", str(scene / "site.yaml")]
        cmd += ["--cameras", str(cameras), "--out", str(work / f"mem{m}-out")]
        code = (
            "import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
        )
        res = subprocess.run([sys.executable, "-c", code, *cmd], capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(res.stderr[-2000:])
        rss_mb = int(res.stdout.strip().splitlines()[-1]) / 1024.0
        rows.append({"stream_minutes": m, "peak_rss_mb": rss_mb})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--quick", action="store_true", help="one case, 1 h, two lengths")
    ap.add_argument("--cache", default="/tmp/roadsync-bench-monitor")
    ap.add_argument(
        "--only", default="", help="only these parts: cases,memory (cached), false_alarms"
    )
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-monitor-"))
    cache = Path(args.cache)
    cameras = calibrate(work)
    only = set(filter(None, args.only.split(",")))
    cases = {}
    for i, (name, bump) in enumerate(CASES.items()):
        if (args.quick and i > 0) or (only and "cases" not in only):
            break
        cases[name] = cached(
            cache, f"case-{name}", lambda n=name, b=bump: change_case(work, cameras, n, b, 1)
        )
        print(name, json.dumps(cases[name]["cameras"], default=str)[:800], flush=True)
    minutes = [5, 10] if args.quick else [5, 15, 45]
    if not only or "memory" in only:
        mem = cached(cache, f"memory-{minutes}", lambda: memory(work, cameras, minutes))
        print("memory", mem, flush=True)
    fa = None
    if not only or "false_alarms" in only:
        fa = false_alarms(cameras, 1.0 if args.quick else args.hours, cache)
        print("false alarms", json.dumps(fa)[:800], flush=True)
    if only == {"false_alarms"} and (RESULTS / "monitor.json").exists():
        # this part again, into the results of the last whole run
        old = json.loads((RESULTS / "monitor.json").read_text())
        parts = old.get("parts", {})
        parts["false_alarms"] = {"command": " ".join(sys.argv), "date": time.ctime()}
        keep = ("change_at_s", "cases", "memory", "bench_peak_rss_mb")
        write_result("monitor", {**{k: old[k] for k in keep}, "false_alarms": fa, "parts": parts})
        return
    if only:
        return
    write_result(
        "monitor",
        {
            "change_at_s": CHANGE_AT_S,
            "cases": cases,
            "false_alarms": fa,
            "memory": mem,
            "bench_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        },
    )


if __name__ == "__main__":
    main()
