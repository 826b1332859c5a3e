"""roadsync monitor: detection of moved or re-zoomed cameras, re-synchronisation, false
alarms and memory.

1. The default intersection (seed 0, 180 s) is synchronised; its cameras.json is the
   calibration every case starts from.
2. Changes (pan 0.3 deg, tilt 0.3 deg, zoom 5 %, a drift of 0.5 deg pan over 120 s) on
   every camera at t = 300 s of a 1080 s run of the same scene (default traffic): the
   monitor runs over the stream (camera and reference files read in chunks of 10 s);
   per camera the detection delay, the change-time error, and the localisation error
   (truth vehicles, camera rows after the re-fit's data against the rows before the
   change) before and after the re-synchronisation, and of the old calibration with the
   true change applied on the same rows after (what a perfect re-fit of the change
   reaches: ``ratio_to_true_change``), and of the old calibration on the same window of
   the same traffic simulated without the change (the error the camera would have had
   on those vehicles had it not moved: ``ratio_to_unchanged``; a zoomed camera sees
   fewer of them, so for a zoom ``ratio_to_true_change`` is the like-for-like one);
   each case with the default re-fit (rotation and focal length, ``cases``) and, with
   ``--full-refit``, with the whole sync_camera (``cases_full_refit``). The last case
   knocks every camera by 30 deg: its tracks no longer match the reference (the
   matched-share test).
3. False alarms: the unchanged cameras over ``--hours`` of light traffic (150 vehicles
   per hour per inbound lane), concatenated independent 600 s runs (traffic seeds 1...,
   the cameras of seed 0), through the monitor's test; the count against the rate the
   test claims.
4. Memory: peak RSS of ``roadsync monitor`` over streams of growing length.

    python benchmarks/bench_monitor.py [--hours 24] [--quick]
    python benchmarks/bench_monitor.py --only cases   # the cases into the last results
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
from roadsync.monitor.command import MonitorConfig, camera_test, run_monitor, track_matches
from roadsync.monitor.resync import vehicle_residuals
from roadsync.sim import presets
from roadsync.sim.bump import CameraBump
from roadsync.sim.generate import simulate
from roadsync.sim.write import write_site

CHANGE_AT_S = 300.0
# long enough for the second re-fit's data (twice refit_s after the change) and 400 s after
DURATION_S = 1080.0
REFITS = {
    "cases": "rotation: pan, tilt, roll and (where it changed) the focal length re-fitted, "
    "the rest of the old calibration kept (MonitorConfig.refit, the default)",
    "cases_full_refit": "full: the whole sync_camera on the 180 s after the change",
}
CASES = {
    "pan_0.3deg": {"pan_deg": 0.3},
    "tilt_0.3deg": {"tilt_deg": 0.3},
    "zoom_5pct": {"zoom": 1.05},
    "drift_pan_0.5deg_120s": {"pan_deg": 0.5, "ramp_s": 120.0},
    # knocked so far that its tracks no longer match the reference: the matched share
    "knock_pan_30deg": {"pan_deg": 30.0},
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


def with_true_change(cal: CalibratedCamera, bump: dict) -> CalibratedCamera:
    """The old calibration with the simulated change applied (the oracle re-fit)."""
    return replace(
        cal,
        heading_deg=cal.heading_deg + bump.get("pan_deg", 0.0),
        pitch_deg=cal.pitch_deg + bump.get("tilt_deg", 0.0),
        roll_deg=cal.roll_deg + bump.get("roll_deg", 0.0),
        focal_px=cal.focal_px * bump.get("zoom", 1.0),
    )


def change_case(
    work: Path, cameras: Path, name: str, bump: dict, seed: int, refit: str = "rotation"
) -> dict:
    base = presets.preset("default", 0)
    cfg = replace(
        base,
        seed=seed,
        duration_s=DURATION_S,
        bumps=tuple(CameraBump(c.id, CHANGE_AT_S, **bump) for c in base.cameras),
    )
    scene = work / name
    write_site(simulate(cfg), scene)
    # the same traffic (same seed) seen by the cameras as they were: the old calibration
    # on its rows of the same window is "the error before the change" on the same
    # vehicles (the traffic after the change differs from the traffic before it)
    unchanged = work / f"unchanged-{seed}"
    if not (unchanged / "site.yaml").exists():
        write_site(simulate(replace(cfg, bumps=())), unchanged)
    out = work / f"{name}-{refit}-out"
    t0 = time.perf_counter()
    summary = run_monitor(scene / "site.yaml", cameras, out, MonitorConfig(refit=refit))
    seconds = time.perf_counter() - t0
    alerts = [json.loads(x) for x in (out / "alerts.jsonl").read_text().splitlines()]
    cams = read_cameras_file(out / "cameras.json")
    old = read_cameras_file(cameras).cameras
    per_cam = {}
    ramp = bump.get("ramp_s", 0.0)
    cfg_refit_s = MonitorConfig().refit_s
    for cid in old:
        mine = [a for a in alerts if a["camera"] == cid and a["status"] == "detected"]
        done = [a for a in alerts if a["camera"] == cid and a["status"] != "detected"]
        row: dict = {"alerts": len(mine)}
        if mine:
            a = mine[0]
            row["statistic"] = a["statistic"]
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
            # the end of the re-fit's data (later where the camera was still moving)
            last = done[-1]
            end = float(
                last.get("refit_to", float(last.get("refit_from", new.valid_from)) + cfg_refit_s)
            )
            row["refit_data_end_s"] = end
            before = localisation_rmse(old[cid], scene, cid, 0.0, CHANGE_AT_S)
            after = localisation_rmse(new, scene, cid, end, cfg.duration_s)
            # the old calibration with the true change, on the same rows: what a perfect
            # re-fit of the change alone reaches (the traffic after differs from before)
            oracle = localisation_rmse(
                with_true_change(old[cid], bump), scene, cid, end, cfg.duration_s
            )
            same = localisation_rmse(old[cid], unchanged, cid, end, cfg.duration_s)
            row.update(rmse_before_m=before, rmse_after_m=after, ratio=after / before)
            row.update(rmse_after_true_change_m=oracle, ratio_to_true_change=after / oracle)
            row.update(rmse_unchanged_same_window_m=same, ratio_to_unchanged=after / same)
            row["refit_method"] = new.fit.get("method")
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
    # the calibrations without their fits' run times (the same calibration, another run)
    plain = {c: cal.to_dict() for c, cal in cams.items()}
    for d in plain.values():
        if isinstance(d.get("fit"), dict):
            d["fit"] = {k: v for k, v in d["fit"].items() if k != "seconds"}
    key = json.dumps(plain, sort_keys=True, default=str)
    # residuals (and, from v2 on, every camera track, matched or not) of these cameras
    cache = cache / f"v2-{hashlib.sha256(key.encode()).hexdigest()[:16]}"
    cache.mkdir(parents=True, exist_ok=True)
    samples: dict[str, list[pd.DataFrame]] = {c: [] for c in cams}
    tracks: dict[str, list[pd.DataFrame]] = {c: [] for c in cams}
    min_rows = MonitorConfig().min_rows
    for k in range(runs):
        f = cache / f"run{k}.parquet"
        ft = cache / f"tracks{k}.parquet"
        if not (f.exists() and ft.exists()):
            cfg = replace(base, seed=1000 + k, duration_s=600.0, arrival_rate_vph=150.0)
            sc = simulate(cfg)
            ref = sc.lidar_tracks.assign(track_id=sc.lidar_tracks["track_id"].astype(str))
            parts, tparts = [], []
            for cid, cal in cams.items():
                v = vehicle_residuals(cal, sc.camera_tracks[cid], ref).vehicles
                parts.append(v.assign(camera=cid))
                tr = track_matches(sc.camera_tracks[cid], v, cal.time_offset_s, min_rows)
                tparts.append(tr.assign(camera=cid))
            for out_f, frames in ((f, parts), (ft, tparts)):
                tmp = out_f.with_suffix(".tmp")
                pd.concat(frames, ignore_index=True).to_parquet(tmp)
                tmp.replace(out_f)
        df, dt = pd.read_parquet(f), pd.read_parquet(ft)
        # a track cut by a run's start or end is an artefact of concatenating runs
        df = df[(df["t_start"] > 5.0) & (df["t_end"] < 595.0)]
        dt = dt[(dt["t_start"] > 5.0) & (dt["t_end"] < 595.0)]
        shift = k * 600.0
        for cid in cams:
            v = df[df["camera"] == cid]
            samples[cid].append(
                v.assign(**{c: v[c] + shift for c in ("t_start", "t_mid", "t_end")})
            )
            tv = dt[dt["camera"] == cid]
            tracks[cid].append(tv.assign(**{c: tv[c] + shift for c in ("t_start", "t_end")}))
    out, sweep = {}, []
    for cid, parts in samples.items():
        v = pd.concat(parts, ignore_index=True).sort_values("t_end")
        tr = pd.concat(tracks[cid], ignore_index=True).sort_values("t_end")
        out[cid] = camera_test(v, MonitorConfig(), tr)
        # the calibration of the claim: with shorter stated times between false alarms
        # the count seen must match the count claimed
        for days in (1.0 / 24.0, 0.25, 1.0):
            for threshold in ("empirical", "normal"):
                r = camera_test(v, MonitorConfig(false_alarm_days=days, threshold=threshold), tr)
                sweep.append(
                    {
                        "camera": cid,
                        "threshold": threshold,
                        "false_alarm_days": days,
                        "claimed": r["hours"] / (24.0 * days),
                        "seen": r["false_alarms"],
                        "seen_by_statistic": r["false_alarms_by_statistic"],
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
    ap.add_argument(
        "--full-refit",
        action="store_true",
        help="the cases also with the whole sync_camera as the re-fit (cases_full_refit)",
    )
    ap.add_argument(
        "--cameras",
        default="",
        help="a cameras.json of the default intersection, seed 0, to start from instead "
        "of calibrating it again (the false alarms' cached residuals are its)",
    )
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-monitor-"))
    cache = Path(args.cache)
    cameras = Path(args.cameras) if args.cameras else calibrate(work)
    only = set(filter(None, args.only.split(",")))
    cases: dict = {}
    cases_full: dict = {}
    for i, (name, bump) in enumerate(CASES.items()):
        if (args.quick and i > 0) or (only and "cases" not in only):
            break
        refits = (("rotation", cases), ("full", cases_full))
        for refit, into in refits if args.full_refit else refits[:1]:
            into[name] = cached(
                cache,
                f"case-{name}-{refit}",
                lambda n=name, b=bump, r=refit: change_case(work, cameras, n, b, 1, r),
            )
            ratios = {c: v.get("ratio") for c, v in into[name]["cameras"].items()}
            print(name, refit, json.dumps(ratios), flush=True)
    minutes = [5, 10] if args.quick else [5, 15, 45]
    if not only or "memory" in only:
        mem = cached(cache, f"memory-{minutes}", lambda: memory(work, cameras, minutes))
        print("memory", mem, flush=True)
    fa = None
    if not only or "false_alarms" in only:
        fa = false_alarms(cameras, 1.0 if args.quick else args.hours, cache)
        print("false alarms", json.dumps(fa)[:800], flush=True)
    if only in ({"false_alarms"}, {"cases"}) and (RESULTS / "monitor.json").exists():
        # this part again, into the results of the last whole run
        old = json.loads((RESULTS / "monitor.json").read_text())
        parts = old.get("parts", {})
        part = next(iter(only))
        parts[part] = {"command": " ".join(sys.argv), "date": time.ctime()}
        keep = ("change_at_s", "cases", "cases_full_refit", "memory", "bench_peak_rss_mb")
        new = {"false_alarms": fa} if part == "false_alarms" else {}
        if part == "cases":
            new = {"cases": cases, "cases_full_refit": cases_full, "refit": REFITS}
        keep_old = {k: old[k] for k in (*keep, "false_alarms", "refit") if k in old}
        write_result("monitor", {**keep_old, **new, "parts": parts})
        return
    if only:
        return
    write_result(
        "monitor",
        {
            "change_at_s": CHANGE_AT_S,
            "cases": cases,
            "cases_full_refit": cases_full,
            "refit": REFITS,
            "false_alarms": fa,
            "memory": mem,
            "bench_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            # each part's own command and date, so that a later --only run keeps them
            "parts": {
                part: {"command": " ".join(sys.argv), "date": time.ctime()}
                for part in ("cases", "memory", "false_alarms")
            },
        },
    )


if __name__ == "__main__":
    main()
