"""CST (the cascaded baseline, ``roadsync.sync.cst``) next to PST (roadsync's method).

For each generated intersection (4 cameras): simulate, fit on the first ``--fit-s``
seconds with both methods (the same solver; CST calibrates each non-root camera to its
parent's pseudo-LiDAR), localise the later detections and score them against the truth
within ``--max-dist`` metres of the camera. CST twice: as ``sync_site_cst`` grows it (a
tree, each camera joined to the chained camera it shares the most with) and as a path
(the same order, each camera calibrated to the one before it: the deepest cascade). Per
camera: the RMSEs and each CST's chain depth (0 = root, registered to the LiDAR as PST);
tabulated by depth; each method's wall time in the same run (CST's split into its root's
fit, or with ``--order pst`` the PST pass that picks the chain and the root, and the
sequential chain). ``--order``: CST's chain order (``footprint``, the default: from the
site file and the LiDAR's positions only; ``pst``: from a PST pass). Writes
benchmarks/results/cst.json (``--order pst``: cst-pst-order.json). For a whole city:
bench_cst_city.py.

    python benchmarks/bench_cst.py [--seeds 0 1] [--presets default rotated] [--fit-s 90]
                                   [--order footprint|pst]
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
    preset: str, seed: int, fit_s: float, max_d: float, jobs: int, work: Path, order: str
) -> dict[str, Any]:
    full = simulate_to(work / f"{preset}-{seed}", preset=preset, seed=seed)
    truth = Truth(full.parent)
    site = load_site(truncate_site(full.parent, work / f"{preset}-{seed}-fit", fit_s))
    t0 = time.perf_counter()
    pst = sync_site(site, SyncConfig(), jobs=jobs)
    pst_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    cst = sync_site_cst(site, SyncConfig(), order=order, jobs=jobs)
    cst_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    path = sync_site_cst(site, SyncConfig(), chain=cst.extra["cst"]["chain"], jobs=jobs)
    path_s = time.perf_counter() - t0
    row: dict[str, Any] = {
        "preset": preset,
        "seed": seed,
        "pst_seconds": pst_s,
        "cst_seconds": cst_s,
        "cst_root_pass_seconds": cst.extra["cst"]["root_seconds"],
        "cst_chain_seconds": cst.extra["cst"]["chain_seconds"],
        "path_seconds": path_s,
        "chain": cst.extra["cst"]["chain"],
        "cameras": {},
    }
    for cid in pst.outcomes:
        cam: dict[str, Any] = {}
        for name, res in (("pst", pst), ("cst", cst), ("path", path)):
            o = res.outcomes[cid]
            cam[f"{name}_status"] = o.status
            if name != "pst":
                cam[f"{name}_depth"] = o.fit["cst"]["depth"]
                cam[f"{name}_parent"] = o.fit["cst"]["parent"]
            if o.camera is None:
                cam[f"{name}_rmse_m"] = float("nan")
                cam[f"{name}_reason"] = o.fit.get("reason")
                continue
            e = localisation_errors(truth, o.camera, t_min=fit_s, max_dist_m=max_d)
            cam[f"{name}_rmse_m"] = e["rmse_m"]
            cam[f"{name}_n"] = e["n"]
        row["cameras"][cid] = cam
    return row


def by_depth(rows: list[dict[str, Any]], m: str = "cst") -> dict[str, dict[str, Any]]:
    """Per depth of ``m`` (``cst`` or ``path``): cameras, mean RMSE of PST and of ``m``
    (as ``cst_*``), mean CST/PST ratio, failures."""
    table: dict[str, dict[str, Any]] = {}
    cams = [c for r in rows for c in r["cameras"].values()]
    depths = {c[f"{m}_depth"] for c in cams}  # None: left out of the chain
    for d in sorted(depths, key=lambda x: np.inf if x is None else x):
        at = [c for c in cams if c[f"{m}_depth"] == d]
        both = [c for c in at if np.isfinite(c["pst_rmse_m"]) and np.isfinite(c[f"{m}_rmse_m"])]
        ratio = [c[f"{m}_rmse_m"] / c["pst_rmse_m"] for c in both]
        table["unchained" if d is None else str(d)] = {
            "cameras": len(at),
            "cst_failed": sum(c[f"{m}_status"] == "failed" for c in at),
            "pst_rmse_m_mean": float(np.mean([c["pst_rmse_m"] for c in both])) if both else None,
            "cst_rmse_m_mean": (float(np.mean([c[f"{m}_rmse_m"] for c in both])) if both else None),
            "cst_over_pst_mean": float(np.mean(ratio)) if both else None,
            "cst_worse_share": (
                float(np.mean([c[f"{m}_rmse_m"] > c["pst_rmse_m"] for c in both])) if both else None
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
    ap.add_argument("--order", choices=("footprint", "pst"), default="footprint")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            for seed in args.seeds:
                row = run_scene(
                    preset, seed, args.fit_s, args.max_dist, args.jobs, Path(tmp), args.order
                )
                rows.append(row)
                print(
                    f"{preset} seed {seed}: PST {row['pst_seconds']:.1f} s, CST "
                    f"{row['cst_seconds']:.1f} s (chain {row['cst_chain_seconds']:.1f} s), "
                    f"CST path {row['path_seconds']:.1f} s",
                    flush=True,
                )
                for cid, c in row["cameras"].items():
                    print(
                        f"  {cid:10s} PST {c['pst_rmse_m']:.3f} m  CST depth {c['cst_depth']} "
                        f"{c['cst_rmse_m']:.3f} m ({c['cst_status']}), path depth "
                        f"{c['path_depth']} {c['path_rmse_m']:.3f} m ({c['path_status']})",
                        flush=True,
                    )
    table, path_table = by_depth(rows), by_depth(rows, "path")
    for d, t in table.items():
        print(f"depth {d}: {t}")
    for d, t in path_table.items():
        print(f"path depth {d}: {t}")
    times = {
        "pst_seconds_total": sum(r["pst_seconds"] for r in rows),
        "cst_seconds_total": sum(r["cst_seconds"] for r in rows),
        "cst_chain_seconds_total": sum(r["cst_chain_seconds"] for r in rows),
        "path_seconds_total": sum(r["path_seconds"] for r in rows),
    }
    print(times)
    out = write_result(
        "cst" if args.order == "footprint" else "cst-pst-order",
        {
            "order": args.order,
            "fit_window_s": args.fit_s,
            "max_dist_m": args.max_dist,
            "jobs": args.jobs,
            "by_depth": table,
            "path_by_depth": path_table,
            "times": times,
            "scenes": rows,
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
