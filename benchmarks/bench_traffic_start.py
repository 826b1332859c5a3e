"""Traffic-based start values: how good they are, and what they save the synchronisation.

1. The estimate itself (``roadsync.calib.traffic.estimate_from_tracks`` on each camera's
   whole track file, no LiDAR) against the truth: pitch, roll, vfov and height errors and
   their sigmas, for every camera of the default, real-tracker and highway presets
   (seeds 0 and 1) and of the real TUMTraf s110 site (true values from its truth.json).
2. roadsync's sync of the default and real-tracker presets with the ``initial:`` block
   removed, fitted on the first ``--fit-s`` seconds: from nothing (defaults, Algorithm
   1 and the coarse search: ``start_sources=()``) and from the traffic start
   (``start_sources=("traffic",)``), which first searches around the estimates and keeps
   that only when its solve is clearly good, and from the traffic start with the whole
   grid searched (``narrow_search=False``). Per camera: RMSE of the later detections against
   truth within 60 m, the coarse search's evaluations, the starts solved, the final
   least squares' evaluations and seconds.

    python benchmarks/bench_traffic_start.py [--fit-s 90] [--seeds 0 1]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from _common import write_result
from roadsync.calib.traffic import estimate_from_tracks
from roadsync.io.site import load_site
from roadsync.io.tracks import read_camera_track_file
from roadsync.sim import simulate_to
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import Truth, localisation_errors
from roadsync.sync import SyncConfig, sync_site

REAL = Path("/work/shared/data/real/tumtraf-s110-1653330")
NAMES = ("pitch_deg", "roll_deg", "vfov_deg", "height_m")


def estimate_errors(site_file: Path, truth_cams: dict[str, Any]) -> dict[str, Any]:
    """The traffic estimate of every camera of a site against its truth."""
    site = load_site(site_file)
    out: dict[str, Any] = {}
    for e in site.cameras:
        assert e.tracks is not None
        tracks = read_camera_track_file(
            site.path(e.tracks), fps=e.fps, start_time=e.start_time, image_size=(e.width, e.height)
        ).tracks
        t0 = time.perf_counter()
        est = estimate_from_tracks(tracks, e.width, e.height)
        row: dict[str, Any] = {"seconds": time.perf_counter() - t0}
        t = truth_cams[e.id]
        for n in NAMES:
            v = getattr(est, n)
            row[n] = v
            row[f"{n}_true"] = t[n]
            row[f"{n}_err"] = None if v is None else v - t[n]
            row[f"{n}_sigma"] = est.sigma.get(n)
        row.update(
            focal_source=est.focal_source,
            degenerate=est.degenerate,
            tracks_used=est.tracks_used,
            tracks_vp1=est.tracks_vp1,
            tracks_vp2=est.tracks_vp2,
            notes=est.notes,
        )
        out[e.id] = row
        errs = {n: row[f"{n}_err"] for n in NAMES}
        print(site_file.parent.name, e.id, {k: v and round(v, 2) for k, v in errs.items()})
    return out


def without_initial(site_file: Path) -> Path:
    data = yaml.safe_load(site_file.read_text())
    for cam in data["cameras"]:
        cam.pop("initial", None)
    out = site_file.parent / "site-no-initial.yaml"
    out.write_text(yaml.safe_dump(data))
    return out


def sync_compare(preset: str, seed: int, fit_s: float, work: Path) -> dict[str, Any]:
    full = simulate_to(work / f"{preset}-{seed}", preset=preset, seed=seed)
    truth = Truth(full.parent)
    fit_dir = truncate_site(full.parent, work / f"{preset}-{seed}-fit", fit_s)
    bare = without_initial(Path(fit_dir))
    row: dict[str, Any] = {"cameras": {}}
    for name, sources, narrow in (
        ("nothing", (), True),
        ("traffic", ("traffic",), True),
        ("traffic_whole_search", ("traffic",), False),
    ):
        cfg = SyncConfig(start_sources=sources, narrow_search=narrow)
        t0 = time.perf_counter()
        res = sync_site(load_site(bare), cfg, jobs=2)
        row[f"{name}_seconds"] = time.perf_counter() - t0
        for cid, o in res.outcomes.items():
            cam = row["cameras"].setdefault(cid, {})
            f = o.fit
            search = f.get("search", {})
            r: dict[str, Any] = {
                "status": o.status,
                "search_evaluated": search.get("evaluated"),
                "narrowed": search.get("narrowed"),
                "starts_tried": search.get("starts_tried"),
                "nfev": f.get("nfev"),
                "seconds": f.get("seconds"),
                "start_source": f.get("start", {}).get("source"),
                "start_priors": f.get("start", {}).get("priors"),
            }
            start = f.get("start", {})
            true_cam = truth.meta["cameras"][cid]
            # the start values the sync used (estimated on the fitted window) against the
            # truth, in their own sigmas
            r["start_errors_sigma"] = {
                n: (start[n] - true_cam[n]) / start["sigma"][n]
                for n in ("pitch_deg", "vfov_deg", "height_m")
                if n in start.get("priors", []) and start.get("sigma", {}).get(n)
            }
            r["start_errors"] = {
                n: start[n] - true_cam[n]
                for n in ("pitch_deg", "vfov_deg", "height_m")
                if n in start.get("priors", [])
            }
            if o.camera is not None:
                e = localisation_errors(truth, o.camera, t_min=fit_s, max_dist_m=60.0)
                r["rmse_m"], r["p90_m"] = e["rmse_m"], e["p90_m"]
            else:
                r["reason"] = f.get("reason")
            cam[name] = r
            print(
                preset,
                name,
                cid,
                {
                    k: r.get(k)
                    for k in ("status", "rmse_m", "search_evaluated", "starts_tried", "seconds")
                },
                flush=True,
            )
    return row


def summary(sync: dict[str, Any]) -> dict[str, Any]:
    """Per mode over every camera: search evaluations, cameras narrowed and kept, the
    largest RMSE difference from the fit from nothing, the sites' seconds."""
    out: dict[str, Any] = {}
    for mode in ("nothing", "traffic", "traffic_whole_search"):
        cams = [c[mode] for site in sync.values() for c in site["cameras"].values()]
        base = [c["nothing"] for site in sync.values() for c in site["cameras"].values()]
        diffs = [
            abs(c["rmse_m"] - b["rmse_m"])
            for c, b in zip(cams, base, strict=True)
            if c.get("rmse_m") is not None and b.get("rmse_m") is not None
        ]
        z = [abs(v) for c in cams for v in (c.get("start_errors_sigma") or {}).values()]
        out[mode] = {
            "start_values_within_2_sigma": sum(v <= 2 for v in z),
            "start_values_beyond_3_sigma": sum(v > 3 for v in z),
            "start_values_with_a_sigma": len(z),
            "start_error_sigmas_max": max(z) if z else None,
            "cameras": len(cams),
            "ok": sum(c["status"] == "ok" for c in cams),
            "search_evaluated": sum(c["search_evaluated"] or 0 for c in cams),
            "narrowed": sum(c.get("narrowed") is not None for c in cams),
            "narrowed_kept": sum(bool((c.get("narrowed") or {}).get("accepted")) for c in cams),
            "max_rmse_diff_from_nothing_m": max(diffs) if diffs else None,
            "sites_seconds": sum(site[f"{mode}_seconds"] for site in sync.values()),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fit-s", type=float, default=90.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    args = ap.parse_args()
    rows: dict[str, Any] = {"fit_s": args.fit_s, "seeds": args.seeds, "estimates": {}, "sync": {}}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if REAL.is_dir():
            real_truth = json.loads((REAL / "truth" / "truth.json").read_text())["cameras"]
            rows["estimates"]["tumtraf-s110"] = estimate_errors(
                REAL / "site" / "site.yaml", real_truth
            )
        for seed in args.seeds:
            for preset in ("default", "real-tracker", "highway"):
                site_file = simulate_to(work / f"est-{preset}-{seed}", preset=preset, seed=seed)
                cams = Truth(site_file.parent).meta["cameras"]
                rows["estimates"][f"{preset}/{seed}"] = estimate_errors(site_file, cams)
            for preset in ("default", "real-tracker"):
                rows["sync"][f"{preset}/{seed}"] = sync_compare(preset, seed, args.fit_s, work)
    rows["summary"] = summary(rows["sync"])
    print(json.dumps(rows["summary"], indent=1))
    print(f"wrote {write_result('traffic_start', rows)}")


if __name__ == "__main__":
    main()
