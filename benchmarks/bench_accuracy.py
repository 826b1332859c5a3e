"""Accuracy against ground truth on generated scenes, on detections from a later window.

For each scene: simulate, fit on the first ``--fit-s`` seconds, localise the detections of
the rest, and compare footprint centres with the truth (within ``--max-dist`` metres of
the camera; the long-focus scene looks 50-200 m away, so it is measured within 200 m).
Side by side: roadsync's method, the paper's, and the oracle (the same localiser given
the true camera, on the boxes with the simulated detector's systematic bias taken out).
Writes benchmarks/results/accuracy.json.

    python benchmarks/bench_accuracy.py [--seeds 0 1] [--fit-s 90]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import coverage_p90, write_result
from roadsync.demo import _pairs
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import Truth, association_precision, localisation_errors, oracle_camera
from roadsync.sync import SyncConfig, sync_site

SCENES: dict[str, float | None] = {
    "default": 60.0,
    "rotated": 60.0,
    "clock-offset": 60.0,
    "highway": 60.0,
    "long-focus": 200.0,
    "real-tracker": 60.0,
    "sparse-long-focus": None,  # every range (the acceptance: <= 1.5 m over all ranges)
}


def run_scene(preset: str, seed: int, fit_s: float, work: Path) -> dict[str, Any]:
    full = simulate_to(work / f"{preset}-{seed}", preset=preset, seed=seed)
    truth = Truth(full.parent)
    fit_site = load_site(truncate_site(full.parent, work / f"{preset}-{seed}-fit", fit_s))
    max_d = SCENES[preset]
    row: dict[str, Any] = {"preset": preset, "seed": seed, "max_dist_m": max_d, "cameras": {}}
    for method in ("roadsync", "paper"):
        t0 = time.perf_counter()
        res = sync_site(fit_site, SyncConfig(method=method), jobs=2)
        row[f"{method}_seconds"] = time.perf_counter() - t0
        for cid, o in res.outcomes.items():
            cam = row["cameras"].setdefault(cid, {})
            cam[f"{method}_status"] = o.status
            if o.camera is None:
                cam[f"{method}_reason"] = o.fit.get("reason")
                continue
            e = localisation_errors(truth, o.camera, t_min=fit_s, max_dist_m=max_d)
            cam[f"{method}_rmse_m"] = e["rmse_m"]
            cam[f"{method}_p90_m"] = e["p90_m"]
            cam[f"{method}_assoc"] = association_precision(truth, cid, _pairs(o.diagnostics))
            cam[f"{method}_time_offset_s"] = o.camera.time_offset_s
            if method == "roadsync":
                cam["true_time_offset_s"] = truth.meta["cameras"][cid]["clock_offset_s"]
                cam["n_eval"] = e["n"]
                # the oracle: the same localiser given the true camera, on boxes with the
                # detector's systematic bias taken out (on presets without one, the
                # plain boxes); the true camera on the biased boxes is kept beside it
                oracle = oracle_camera(truth, cid)
                orc = localisation_errors(
                    truth, oracle, t_min=fit_s, max_dist_m=max_d, unbiased_boxes=True
                )
                plain = localisation_errors(truth, oracle, t_min=fit_s, max_dist_m=max_d)
                cam["oracle_rmse_m"] = orc["rmse_m"]
                cam["true_camera_on_biased_boxes_rmse_m"] = plain["rmse_m"]
                cam["ratio_to_oracle"] = e["rmse_m"] / orc["rmse_m"]
                # the same box by box (localize --per-box): the calibration's error with
                # the localiser's smoothing taken out of both sides
                box = localisation_errors(
                    truth, o.camera, t_min=fit_s, max_dist_m=max_d, smooth=False
                )
                box_orc = localisation_errors(
                    truth, oracle, t_min=fit_s, max_dist_m=max_d, unbiased_boxes=True, smooth=False
                )
                cam["per_box_rmse_m"] = box["rmse_m"]
                cam["oracle_per_box_rmse_m"] = box_orc["rmse_m"]
                cam["per_box_ratio_to_oracle"] = box["rmse_m"] / box_orc["rmse_m"]
                cam["coverage_p90"] = coverage_p90(o.fit, e)[0]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--fit-s", type=float, default=90.0)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.scenes:
            for seed in args.seeds:
                row = run_scene(preset, seed, args.fit_s, Path(tmp))
                rows.append(row)
                for cid, c in row["cameras"].items():
                    print(
                        f"{preset:12s} seed {seed} {cid:10s} roadsync "
                        f"{c.get('roadsync_rmse_m', float('nan')):.3f} m "
                        f"(oracle {c.get('oracle_rmse_m', float('nan')):.3f}, x"
                        f"{c.get('ratio_to_oracle', float('nan')):.3f}; per box "
                        f"{c.get('per_box_rmse_m', float('nan')):.3f}, x"
                        f"{c.get('per_box_ratio_to_oracle', float('nan')):.3f})  paper "
                        f"{c.get('paper_rmse_m', float('nan')):.3f} m  "
                        f"dt {c.get('roadsync_time_offset_s', float('nan')):+.3f}/"
                        f"{c.get('true_time_offset_s', float('nan')):+.3f} s  "
                        f"cover {c.get('coverage_p90', float('nan')):.2f}",
                        flush=True,
                    )
    out = write_result("accuracy", {"fit_window_s": args.fit_s, "scenes": rows})
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
