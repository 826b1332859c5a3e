"""Cameras synchronised against georeferenced radars (``kind: radar``) instead of a LiDAR.

For each seed: the ``radar-reference`` preset (the default intersection, its LiDAR
replaced by four georeferenced radars, one on each camera's pole looking where the
camera looks: reflections on the nearest face, range-growing noise, ghosts, split and
merged targets, parked cars never reported; roadsync.sim.radar.observe_radar_reference)
and the ``default`` preset of the same seed (the same traffic and cameras, the LiDAR as
the reference). Every camera is synchronised over the whole scene (180 s) and every
localised detection within 60 m of the camera compared with the truth (as
bench_accuracy.py: ``localisation_errors``). Per camera: RMSE, the oracle's (the true
camera), the status, the association's precision (a pair with a ghost is wrong).

Variants:

* ``lidar``: the default preset, against its LiDAR;
* ``radar``: against the radars, as the preset's site file describes them (``reports:
  surface`` and each radar's ``lat``/``lon``: every reported point moved to the
  footprint centre with a car's size, roadsync.sync.reference_kind.surface_to_centre),
  taken as a reference that reports all the traffic it sees (searched, associated and
  judged as against a LiDAR, the radar's noise in the box weights and the gates);
* ``radar-points-as-centres``: the same files, the site file without ``reports`` and
  the positions (the reported points taken as footprint centres);
* ``radar-as-before``: that site file, the radars taken as a sparse reference (probe
  vehicles' GNSS: ``SyncConfig.reference_sparse``), as every reference other than a
  LiDAR was taken before (commit e8d81ce): one camera of the first seed only, in a
  child process stopped after ``--before-limit`` seconds (it solves an offset per
  piece of every matched vehicle's pass: hundreds of vehicles).

    python benchmarks/bench_radar_reference.py [--seeds 0 1 2 3] [--before-limit 600]

Writes benchmarks/results/radar_reference.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from _common import coverage_p90, write_result
from roadsync.demo import _pairs
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sim.truth_eval import (
    Truth,
    association_precision,
    localisation_errors,
    oracle_camera,
)
from roadsync.sync import SyncConfig, reference_kind, sync_site

MAX_DIST_M = 60.0
VARIANTS = ("lidar", "radar", "radar-points-as-centres")


def scene(variant: str, seed: int, work: Path) -> Path:
    """The site file of a variant (simulated once per preset and seed)."""
    preset = "default" if variant == "lidar" else "radar-reference"
    folder = work / f"{preset}-{seed}"
    if not (folder / "site.yaml").exists():
        simulate_to(folder, preset=preset, seed=seed)
    if variant in ("lidar", "radar"):
        return folder / "site.yaml"
    doc = yaml.safe_load((folder / "site.yaml").read_text(encoding="utf-8"))
    for r in doc["reference"]:
        for k in ("reports", "lat", "lon"):
            r.pop(k, None)
    out = folder / "site-points-as-centres.yaml"
    out.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return out


def run(variant: str, seed: int, work: Path) -> dict[str, Any]:
    site_file = scene(variant, seed, work)
    truth = Truth(site_file.parent)
    t0 = time.perf_counter()
    res = sync_site(load_site(site_file), SyncConfig(), jobs=1)
    seconds = time.perf_counter() - t0
    row: dict[str, Any] = {"variant": variant, "seed": seed, "seconds": seconds, "cameras": {}}
    for cid, o in res.outcomes.items():
        oracle = oracle_camera(truth, cid)
        cam: dict[str, Any] = {
            "status": o.status,
            "reasons": o.fit.get("reasons") or [o.fit.get("reason")],
            "oracle_rmse_m": localisation_errors(truth, oracle, max_dist_m=MAX_DIST_M)["rmse_m"],
        }
        row["cameras"][cid] = cam
        if o.camera is None:
            continue
        e = localisation_errors(truth, o.camera, max_dist_m=MAX_DIST_M)
        assoc = association_precision(truth, cid, _pairs(o.diagnostics))
        cam.update(
            rmse_m=e["rmse_m"],
            n_eval=e["n"],
            coverage_p90=coverage_p90(o.fit, e)[0],
            matched_vehicles=o.fit.get("matched_tracks"),
            association_correct=assoc["correct"],
            association_pairs=assoc["pairs"],
            association_precision=assoc["precision"],
            time_offset_s=o.camera.time_offset_s,
        )
    return row


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    cams = [c for r in rows for c in r["cameras"].values()]
    fitted = [c for c in cams if "rmse_m" in c]
    statuses: dict[str, int] = {}
    for c in cams:
        statuses[c["status"]] = statuses.get(c["status"], 0) + 1
    rmse = np.array([c["rmse_m"] for c in fitted])
    ratio = np.array([c["rmse_m"] / c["oracle_rmse_m"] for c in fitted])
    pairs = sum(c["association_pairs"] for c in fitted)
    ok = [c for c in fitted if c["status"] == "ok"]
    return {
        "cameras": len(cams),
        "fitted": len(fitted),
        "statuses": statuses,
        "rmse_median_m": float(np.median(rmse)) if len(rmse) else None,
        "rmse_max_m": float(np.max(rmse)) if len(rmse) else None,
        "oracle_ratio_median": float(np.median(ratio)) if len(ratio) else None,
        "oracle_ratio_max": float(np.max(ratio)) if len(ratio) else None,
        "association_precision": (
            sum(c["association_correct"] for c in fitted) / pairs if pairs else None
        ),
        "pairs": pairs,
        "coverage_median": float(np.median([c["coverage_p90"] for c in fitted]))
        if fitted
        else None,
        "coverage_min": float(np.min([c["coverage_p90"] for c in fitted])) if fitted else None,
        "ok_rmse_max_m": float(max(c["rmse_m"] for c in ok)) if ok else None,
        "ok_coverage_min": float(min(c["coverage_p90"] for c in ok)) if ok else None,
        "matched_vehicles_median": float(np.median([c["matched_vehicles"] for c in fitted]))
        if fitted
        else None,
        "seconds_total": float(sum(r["seconds"] for r in rows)),
    }


def before_child(site_file: str, camera: str) -> None:
    """Child: one camera with the radars taken as a sparse reference (as before)."""
    from roadsync.sync.pipeline import load_reference, sync_camera

    reference_kind.SPARSE_KINDS = frozenset({"gnss", "radar"})
    site = load_site(site_file)
    entry = next(c for c in site.cameras if c.id == camera)
    t0 = time.perf_counter()
    o = sync_camera(site, entry, load_reference(site), SyncConfig())
    seconds = time.perf_counter() - t0
    rmse = None
    if o.camera is not None:
        rmse = localisation_errors(Truth(Path(site_file).parent), o.camera, max_dist_m=60.0)
    print(
        json.dumps(
            {
                "seconds": seconds,
                "status": o.status,
                "rmse_m": None if rmse is None else rmse["rmse_m"],
            }
        )
    )


def before(seed: int, work: Path, limit_s: float) -> dict[str, Any]:
    site_file = scene("radar-points-as-centres", seed, work)
    camera = "cam-north"
    t0 = time.perf_counter()
    cmd = [sys.executable, __file__, "--child-before", str(site_file), camera]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=limit_s, check=True)
        got = json.loads(proc.stdout.strip().splitlines()[-1])
        return {"seed": seed, "camera": camera, "finished": True, **got}
    except subprocess.TimeoutExpired:
        return {
            "seed": seed,
            "camera": camera,
            "finished": False,
            "stopped_after_s": round(time.perf_counter() - t0, 1),
        }


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child-before":
        before_child(sys.argv[2], sys.argv[3])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--before-limit", type=float, default=600.0)
    args = ap.parse_args()
    out: dict[str, Any] = {"max_dist_m": MAX_DIST_M, "fit_window": "whole scene", "variants": {}}
    with tempfile.TemporaryDirectory(prefix="bench-radar-ref-") as tmp:
        for variant in VARIANTS:
            rows = [run(variant, s, Path(tmp)) for s in args.seeds]
            out["variants"][variant] = {"summary": summary(rows), "runs": rows}
            print(variant, out["variants"][variant]["summary"], flush=True)
        if args.before_limit > 0:
            out["radar_as_before"] = before(args.seeds[0], Path(tmp), args.before_limit)
            print("before", out["radar_as_before"], flush=True)
    print(write_result("radar_reference", out))


if __name__ == "__main__":
    main()
