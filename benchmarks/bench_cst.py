"""CST (the cascaded baseline, ``roadsync.sync.cst``) next to PST (roadsync's method).

For each generated intersection (4 cameras): simulate, fit on the first ``--fit-s``
seconds with both methods (the same solver; CST calibrates each non-root camera to its
parent's pseudo-LiDAR), localise the later detections and score them against the truth
within ``--max-dist`` metres of the camera. Per camera: both RMSEs and CST's chain depth
(0 = root, registered to the LiDAR as PST); tabulated by depth; each method's wall time
in the same run (CST's split into its PST pass, used to pick the chain and the root, and
the sequential chain). Writes benchmarks/results/cst.json.

    python benchmarks/bench_cst.py [--seeds 0 1] [--presets default rotated] [--fit-s 90]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from _common import write_result
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import Truth, localisation_errors
from roadsync.sync import SyncConfig, sync_site
from roadsync.sync.cst import sync_site_cst


def run_scene(
    preset: str, seed: int, fit_s: float, max_d: float, jobs: int, work: Path
) -> dict[str, Any]:
    full = simulate_to(work / f"{preset}-{seed}", preset=preset, seed=seed)
    truth = Truth(full.parent)
    site = load_site(truncate_site(full.parent, work / f"{preset}-{seed}-fit", fit_s))
    t0 = time.perf_counter()
    pst = sync_site(site, SyncConfig(), jobs=jobs)
    pst_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    cst = sync_site_cst(site, SyncConfig(), jobs=jobs)
    cst_s = time.perf_counter() - t0
    row: dict[str, Any] = {
        "preset": preset,
        "seed": seed,
        "pst_seconds": pst_s,
        "cst_seconds": cst_s,
        "cst_root_pass_seconds": cst.extra["cst"]["root_seconds"],
        "cst_chain_seconds": cst.extra["cst"]["chain_seconds"],
        "chain": cst.extra["cst"]["chain"],
        "cameras": {},
    }
    for cid in pst.outcomes:
        cam: dict[str, Any] = {}
        for name, res in (("pst", pst), ("cst", cst)):
            o = res.outcomes[cid]
            cam[f"{name}_status"] = o.status
            if o.camera is None:
                cam[f"{name}_rmse_m"] = float("nan")
                cam[f"{name}_reason"] = o.fit.get("reason")
                continue
            e = localisation_errors(truth, o.camera, t_min=fit_s, max_dist_m=max_d)
            cam[f"{name}_rmse_m"] = e["rmse_m"]
            cam[f"{name}_n"] = e["n"]
        cam["depth"] = cst.outcomes[cid].fit["cst"]["depth"]
        cam["parent"] = cst.outcomes[cid].fit["cst"]["parent"]
        row["cameras"][cid] = cam
    return row


def by_depth(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per chain depth: cameras, mean RMSE of each method, mean CST/PST ratio, failures."""
    table: dict[str, dict[str, Any]] = {}
    cams = [c for r in rows for c in r["cameras"].values()]
    for d in sorted({c["depth"] for c in cams}):
        at = [c for c in cams if c["depth"] == d]
        both = [c for c in at if np.isfinite(c["pst_rmse_m"]) and np.isfinite(c["cst_rmse_m"])]
        table[str(d)] = {
            "cameras": len(at),
            "cst_failed": sum(c["cst_status"] == "failed" for c in at),
            "pst_rmse_m_mean": float(np.mean([c["pst_rmse_m"] for c in both])) if both else None,
            "cst_rmse_m_mean": float(np.mean([c["cst_rmse_m"] for c in both])) if both else None,
            "cst_over_pst_mean": (
                float(np.mean([c["cst_rmse_m"] / c["pst_rmse_m"] for c in both])) if both else None
            ),
            "cst_worse_share": (
                float(np.mean([c["cst_rmse_m"] > c["pst_rmse_m"] for c in both])) if both else None
            ),
        }
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--presets", nargs="+", default=["default", "rotated"])
    ap.add_argument("--fit-s", type=float, default=90.0)
    ap.add_argument("--max-dist", type=float, default=60.0)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            for seed in args.seeds:
                row = run_scene(preset, seed, args.fit_s, args.max_dist, args.jobs, Path(tmp))
                rows.append(row)
                print(
                    f"{preset} seed {seed}: PST {row['pst_seconds']:.1f} s, CST "
                    f"{row['cst_seconds']:.1f} s (chain {row['cst_chain_seconds']:.1f} s)",
                    flush=True,
                )
                for cid, c in row["cameras"].items():
                    print(
                        f"  {cid:10s} depth {c['depth']} PST {c['pst_rmse_m']:.3f} m  CST "
                        f"{c['cst_rmse_m']:.3f} m ({c['cst_status']})",
                        flush=True,
                    )
    table = by_depth(rows)
    for d, t in table.items():
        print(f"depth {d}: {t}")
    times = {
        "pst_seconds_total": sum(r["pst_seconds"] for r in rows),
        "cst_seconds_total": sum(r["cst_seconds"] for r in rows),
        "cst_chain_seconds_total": sum(r["cst_chain_seconds"] for r in rows),
    }
    print(times)
    out = write_result(
        "cst",
        {
            "fit_window_s": args.fit_s,
            "max_dist_m": args.max_dist,
            "jobs": args.jobs,
            "by_depth": table,
            "times": times,
            "scenes": rows,
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
