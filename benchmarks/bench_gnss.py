"""Cameras synchronised against probe vehicles' GNSS (``kind: gnss``) instead of a LiDAR.

For each setting (passes, fix rate, noise per axis) and seed: simulate the ``gnss-probes``
preset (the default intersection and its four cameras, the LiDAR replaced by probe
passes: see roadsync.sim.probes), synchronise every camera against the probes over the
whole scene (180 s: the probes are the only reference there is), and compare every
localised detection within 60 m of the camera with the truth (as bench_accuracy.py:
``localisation_errors``). Per camera: RMSE, the predicted 90 % bound at 60 m, the
share of the detections within the predicted bound at their distance (``coverage``),
the status, the matched passes and the association's precision. Writes
benchmarks/results/gnss.json.

The 10 Hz setting runs on the base setting's seeds: a seed's 1 Hz fixes are a subset of
its 10 Hz ones with the same errors (roadsync.sim.probes), so the two differ by the rate
alone and are compared camera by camera (``paired``: the 10 Hz RMSE minus the 1 Hz one).
So is ``motion: trace``: the same probe files without their ``heading_deg`` and
``speed_mps`` columns (a position logger's), heading and speed derived from the trace by
the reader (roadsync.io.trace).

``--unsmoothed``: the probes' fixes as reported, not smoothed along their passes
(``SyncConfig.smooth_probes=False``, the code before roadsync.sync.probe_smooth), written
to ``gnss-unsmoothed.json``; other seeds than the default write ``gnss-seeds-A-B.json``
(held-out seeds: the default file keeps the acceptance seeds).

    python benchmarks/bench_gnss.py [--seeds 0 1 2 3 4 5] [--grid-seeds 0 1] [--unsmoothed]
    (--grid-seeds with no seed: the grid skipped, for iterating)
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from _common import coverage_p90, write_result
from roadsync.demo import _pairs
from roadsync.io.site import load_site
from roadsync.sim import simulate, write_site
from roadsync.sim.presets import gnss_probes
from roadsync.sim.truth_eval import (
    Truth,
    association_precision,
    localisation_errors,
    oracle_camera,
)
from roadsync.sync import SyncConfig, sync_site

BASE = {"passes": 5, "rate_hz": 1.0, "sigma_m": 2.0}  # the acceptance setting
# on the base seeds, compared camera by camera: 10 Hz; a log without heading and speed
PAIRED: list[dict[str, Any]] = [{"rate_hz": 10.0}, {"motion": "trace"}]
GRID: list[dict[str, float]] = [
    {"passes": 3},
    {"passes": 10},
    {"sigma_m": 1.0},
    {"sigma_m": 3.0},
]
MAX_DIST_M = 60.0
DEFAULT_SEEDS = [0, 1, 2, 3, 4, 5]


def run(
    setting: dict[str, Any], seed: int, work: Path, smooth_probes: bool = True
) -> dict[str, Any]:
    kw = {**BASE, **setting}
    motion = kw.pop("motion", "receiver")
    folder = work / f"probes-{seed}-{kw['passes']}-{kw['rate_hz']:g}-{kw['sigma_m']:g}-{motion}"
    site = write_site(
        simulate(gnss_probes(seed, int(kw["passes"]), kw["rate_hz"], kw["sigma_m"])), folder
    )
    if motion == "trace":  # a position logger's file: heading and speed from the trace
        probes = folder / "probes-1.csv"
        pd.read_csv(probes).drop(columns=["heading_deg", "speed_mps"]).to_csv(probes, index=False)
    truth = Truth(folder)
    t0 = time.perf_counter()
    res = sync_site(load_site(site), SyncConfig(smooth_probes=smooth_probes), jobs=2)
    row: dict[str, Any] = {
        **kw,
        "motion": motion,
        "seed": seed,
        "seconds": time.perf_counter() - t0,
        "white_noise": white_noise_left(folder, kw["sigma_m"], motion),
        "cameras": {},
    }
    for cid, o in res.outcomes.items():
        cam: dict[str, Any] = {"status": o.status, "reasons": o.fit.get("reasons")}
        row["cameras"][cid] = cam
        # for scale: the true camera, and the true camera on the site file's pole position
        oracle = oracle_camera(truth, cid)
        true_c = truth.meta["cameras"][cid]
        on_pole = replace(oracle, lat=true_c["reported_lat"], lon=true_c["reported_lon"])
        cam["oracle_rmse_m"] = localisation_errors(truth, oracle, max_dist_m=MAX_DIST_M)["rmse_m"]
        cam["true_angles_on_site_pole_rmse_m"] = localisation_errors(
            truth, on_pole, max_dist_m=MAX_DIST_M
        )["rmse_m"]
        if o.camera is None:
            cam["reasons"] = [o.fit.get("reason")]
            continue
        try:
            e = localisation_errors(truth, o.camera, max_dist_m=MAX_DIST_M)
        except np.linalg.LinAlgError as exc:
            # the localiser's track smoother fails on some cameras (a banded Cholesky that
            # is not positive definite; not this benchmark's subject): box by box instead
            cam["smoother_error"] = f"{type(exc).__name__}: {exc}"
            e = localisation_errors(truth, o.camera, max_dist_m=MAX_DIST_M, smooth=False)
        unc = o.fit["uncertainty"]
        cover, inside = coverage_p90(o.fit, e)
        assoc = association_precision(truth, cid, _pairs(o.diagnostics))
        cam.update(
            rmse_m=e["rmse_m"],
            p90_m=e["p90_m"],
            n_eval=e["n"],
            within_bound=inside,
            predicted_p90_at_60_m=dict(zip(unc["distance_m"], unc["p90_m"], strict=True)).get(60.0),
            coverage_p90=cover,
            matched_passes=o.fit.get("matched_tracks"),
            association_correct=assoc["correct"],
            association_pairs=assoc["pairs"],
            time_offset_s=o.camera.time_offset_s,
            errors=camera_errors(o.camera, oracle),
        )
    return row


def white_noise_left(folder: Path, sigma_m: float, motion: str) -> dict[str, float]:
    """RMS per axis (m) of the probes' white error (error minus bias, from the truth) in
    the fixes as reported and after ``smooth_probe_fixes`` (the receiver's velocity used
    where the file has it; ``motion: trace``: the positions alone)."""
    from roadsync.geometry.geodesy import TangentPlane
    from roadsync.sync.probe_smooth import smooth_probe_fixes
    from roadsync.sync.reference_kind import white_noise_m

    fixes = pd.read_csv(folder / "probes-1.csv", dtype={"track_id": str})
    truth = pd.read_csv(folder / "truth" / "probes.csv", dtype={"track_id": str})
    origin = Truth(folder).meta["origin"]
    plane = TangentPlane(origin["lat"], origin["lon"])

    def rms(df: pd.DataFrame) -> float:
        m = df.merge(truth, on=["timestamp", "track_id"])
        en = np.asarray(plane.enu(m["lat"].to_numpy(), m["lon"].to_numpy()))
        de = en[:, 0] - m["true_east_m"] - m["bias_e_m"]
        dn = en[:, 1] - m["true_north_m"] - m["bias_n_m"]
        return float(np.sqrt(np.mean(np.r_[de, dn] ** 2)))

    white = white_noise_m(fixes, sigma_m)
    measured = np.full(len(fixes), motion == "receiver")
    smoothed = smooth_probe_fixes(fixes, white, measured)
    return {"reported_m": rms(fixes), "smoothed_m": rms(smoothed), "measured_m": white}


def camera_errors(fitted: Any, true: Any) -> dict[str, float]:
    """The fitted camera minus the true one: angles (degrees), height and the pole's
    east / north (metres, on the true pole's tangent plane)."""
    from roadsync.geometry.geodesy import TangentPlane

    east, north = np.asarray(TangentPlane(true.lat, true.lon).enu(fitted.lat, fitted.lon))[:2]
    return {
        "vfov_deg": float(fitted.vfov_deg - true.vfov_deg),
        "pitch_deg": float(fitted.pitch_deg - true.pitch_deg),
        "roll_deg": float(fitted.roll_deg - true.roll_deg),
        "heading_deg": float((fitted.heading_deg - true.heading_deg + 180.0) % 360.0 - 180.0),
        "height_m": float(fitted.height_m - true.height_m),
        "east_m": float(east),
        "north_m": float(north),
    }


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Over every camera of the rows: median and share <= 1.5 m of the RMSE, pooled
    coverage (detections within their bound / all), statuses; and the same over the
    cameras whose status is ok."""
    cams = [c for r in rows for c in r["cameras"].values()]
    fitted = [c for c in cams if "rmse_m" in c]
    ok = [c for c in fitted if c["status"] == "ok"]

    def stats(cs: list[dict[str, Any]]) -> dict[str, Any]:
        if not cs:
            return {"cameras": 0}
        rmse = np.array([c["rmse_m"] for c in cs])
        n = sum(c["n_eval"] for c in cs)
        return {
            "cameras": len(cs),
            "rmse_median_m": float(np.median(rmse)),
            "rmse_max_m": float(np.max(rmse)),
            "share_rmse_le_1_5_m": float(np.mean(rmse <= 1.5)),
            "coverage_pooled": sum(c["within_bound"] for c in cs) / n if n else float("nan"),
            "coverage_median": float(np.median([c["coverage_p90"] for c in cs])),
            "share_cameras_coverage_ge_0_8": float(np.mean([c["coverage_p90"] >= 0.8 for c in cs])),
            "wrong_pairs": sum(c["association_pairs"] - c["association_correct"] for c in cs),
            "pairs": sum(c["association_pairs"] for c in cs),
            # the fitted cameras' mean and median errors (fitted minus true)
            "vfov_error_mean_deg": float(np.mean([c["errors"]["vfov_deg"] for c in cs])),
            "vfov_error_median_deg": float(np.median([c["errors"]["vfov_deg"] for c in cs])),
            "pitch_error_mean_deg": float(np.mean([c["errors"]["pitch_deg"] for c in cs])),
            "height_error_mean_m": float(np.mean([c["errors"]["height_m"] for c in cs])),
        }

    statuses: dict[str, int] = {}
    for c in cams:
        statuses[c["status"]] = statuses.get(c["status"], 0) + 1
    white = {
        k: float(np.mean([r["white_noise"][k] for r in rows])) for k in ("reported_m", "smoothed_m")
    }
    return {"all": stats(fitted), "ok": stats(ok), "statuses": statuses, "white_noise": white}


def _all_right(c: dict[str, Any]) -> bool:
    return bool(c.get("association_pairs")) and c["association_correct"] == c["association_pairs"]


def paired(base: list[dict[str, Any]], other: list[dict[str, Any]]) -> dict[str, Any]:
    """Camera by camera on the same seeds: the other setting's RMSE minus the base's
    (median, and how many cameras are worse or better by more than 0.5 m); the same over
    the cameras whose every pair is right in both (what the rate does to the fit, the
    association's flips left out)."""
    by_seed = {r["seed"]: r for r in base}
    both = [
        (by_seed[r["seed"]]["cameras"][cid], c)
        for r in other
        if r["seed"] in by_seed
        for cid, c in r["cameras"].items()
        if "rmse_m" in c and "rmse_m" in by_seed[r["seed"]]["cameras"].get(cid, {})
    ]
    if not both:
        return {"cameras": 0}
    d = np.array([c["rmse_m"] - b["rmse_m"] for b, c in both])
    right = np.array(
        [c["rmse_m"] - b["rmse_m"] for b, c in both if _all_right(b) and _all_right(c)]
    )
    return {
        "cameras": len(d),
        "base_rmse_median_m": float(np.median([b["rmse_m"] for b, _ in both])),
        "other_rmse_median_m": float(np.median([c["rmse_m"] for _, c in both])),
        "rmse_diff_median_m": float(np.median(d)),
        "worse_by_0_5_m": int(np.sum(d > 0.5)),
        "better_by_0_5_m": int(np.sum(d < -0.5)),
        "all_pairs_right_in_both": len(right),
        "all_pairs_right_rmse_diff_median_m": float(np.median(right)) if len(right) else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=DEFAULT_SEEDS)
    ap.add_argument(
        "--grid-seeds", type=int, nargs="*", default=[0, 1], help="none: the grid is skipped"
    )
    ap.add_argument("--unsmoothed", action="store_true", help="the fixes as reported")
    args = ap.parse_args()
    settings: list[tuple[dict[str, float], list[int]]] = [({}, args.seeds)]
    settings += [(g, args.seeds) for g in PAIRED]
    settings += [(g, args.grid_seeds) for g in GRID if args.grid_seeds]
    out: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for setting, seeds in settings:
            rows = []
            for seed in seeds:
                row = run(setting, seed, Path(tmp), smooth_probes=not args.unsmoothed)
                rows.append(row)
                for cid, c in row["cameras"].items():
                    print(
                        f"{row['passes']:2d} passes {row['rate_hz']:4g} Hz {row['sigma_m']:g} m "
                        f"seed {seed} {cid:10s} {c['status']:8s} "
                        f"rmse {c.get('rmse_m', float('nan')):5.2f} m  bound@60 "
                        f"{c.get('predicted_p90_at_60_m') or float('nan'):5.2f} m  cover "
                        f"{c.get('coverage_p90', float('nan')):.2f}  passes "
                        f"{c.get('matched_passes')}  assoc {c.get('association_correct')}/"
                        f"{c.get('association_pairs')}",
                        flush=True,
                    )
            s = summary(rows)
            if setting in PAIRED:
                s["paired_with_base"] = paired(out[0]["runs"], rows)
            print("  summary", s, flush=True)
            out.append({"setting": {**BASE, **setting}, "summary": s, "runs": rows})
    name = "gnss" + ("-unsmoothed" if args.unsmoothed else "")
    if args.seeds != DEFAULT_SEEDS:
        name += f"-seeds-{min(args.seeds)}-{max(args.seeds)}"
    path = write_result(
        name,
        {
            "max_dist_m": MAX_DIST_M,
            "fit_window": "whole scene",
            "smooth_probes": not args.unsmoothed,
            "settings": out,
        },
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
