"""The built-in demonstration: simulate the default intersection, synchronise it with
roadsync's method and the paper's, and compare both with the generator's truth."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from roadsync.geometry.camera import focal_from_vfov
from roadsync.io.cameras_json import CalibratedCamera, write_json_atomic
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sim.truth_eval import Truth, association_precision, localisation_errors, oracle_camera
from roadsync.sync.config import SyncConfig
from roadsync.sync.pipeline import SiteSync, sync_site, write_outputs

__all__ = ["compare_with_truth", "run_demo"]


def _pairs(diag: dict[str, Any]) -> dict[str, str]:
    pairs = diag.get("pairs", {})
    if isinstance(pairs, dict) and "ref_id" in pairs:  # paper: columns of matched rows
        return dict(zip(pairs["track_id"], pairs["ref_id"], strict=True))
    return dict(pairs)


def start_camera(
    fit: dict[str, Any], truth: Truth, cam_id: str, model: str
) -> CalibratedCamera | None:
    """The camera as the optimisation started it (start values at the reported pole)."""
    start = fit.get("start") or {}
    heading = start.get("heading_deg")
    if heading is None:
        heading = (fit.get("search") or {}).get("heading_deg")
    if heading is None or start.get("vfov_deg") is None:
        return None
    t = truth.meta["cameras"][cam_id]
    return CalibratedCamera(
        id=cam_id,
        lat=t["reported_lat"],
        lon=t["reported_lon"],
        width=t["width"],
        height=t["height"],
        height_m=start["height_m"],
        heading_deg=heading,
        pitch_deg=start["pitch_deg"],
        roll_deg=start.get("roll_deg", 0.0),
        focal_px=float(focal_from_vfov(start["vfov_deg"], t["height"])),
        cx=t["width"] / 2,
        cy=t["height"] / 2,
        model=model,
    )


def compare_with_truth(result: SiteSync, truth: Truth) -> dict[str, dict[str, Any]]:
    """Per camera: localisation error within 60 m against truth, oracle, association."""
    out: dict[str, dict[str, Any]] = {}
    for cid, o in result.outcomes.items():
        row: dict[str, Any] = {"status": o.status}
        if o.camera is not None:
            err = localisation_errors(truth, o.camera)
            orc = localisation_errors(truth, oracle_camera(truth, cid))
            before = start_camera(o.fit, truth, cid, o.camera.model)
            if before is not None:
                row["truth_before_rmse_m"] = localisation_errors(truth, before)["rmse_m"]
            row.update(
                truth_rmse_m=err["rmse_m"],
                truth_p90_m=err["p90_m"],
                oracle_rmse_m=orc["rmse_m"],
                association=association_precision(truth, cid, _pairs(o.diagnostics)),
            )
            true_h = truth.meta["cameras"][cid]["heading_deg"]
            row["true_heading_deg"] = true_h
            row["heading_algorithm1_deg"] = o.fit.get("heading_algorithm1_deg")
        out[cid] = row
    return out


def run_demo(
    out_dir: str | Path = "roadsync-demo",
    *,
    seed: int = 0,
    jobs: int | None = None,
    compare_paper: bool = True,
    duration_s: float | None = None,
    report: bool = False,
) -> dict[str, Any]:
    """Simulate, synchronise and compare; writes DIR/site (the scene), DIR/roadsync and
    DIR/paper (outputs of each method) and DIR/demo.json (the comparison)."""
    out = Path(out_dir)
    t0 = time.perf_counter()
    site_file = simulate_to(out / "site", preset="default", seed=seed, duration_s=duration_s)
    t_sim = time.perf_counter() - t0
    site = load_site(site_file)
    truth = Truth(Path(site_file).parent)
    summary: dict[str, Any] = {
        "site_file": str(site_file),
        "seed": seed,
        "simulate_s": t_sim,
        "methods": {},
    }
    for method in ("roadsync", "paper") if compare_paper else ("roadsync",):
        res = sync_site(site, SyncConfig(method=method), jobs=jobs)
        res.extra["site_file"] = str(Path(site_file).resolve())
        write_outputs(res, out / method)
        if report:
            from roadsync.report import build_report

            build_report(out / method, site_file, progress=False)
        summary["methods"][method] = {
            "seconds": res.seconds,
            "fit": {cid: o.fit for cid, o in res.outcomes.items()},
            "truth": compare_with_truth(res, truth),
        }
    summary["seconds"] = time.perf_counter() - t0
    write_json_atomic(out / "demo.json", summary)
    return summary
