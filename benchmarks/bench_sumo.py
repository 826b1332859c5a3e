"""A city on SUMO traffic next to the built-in generator's city of the same size.

Both cities (``roadsync.sim.sumo.simulate_sumo_city``: a grid of signalised junctions,
2-8 cameras a site, SUMO's traffic; ``roadsync.sim.city.simulate_city``: four-camera
intersections of the built-in presets) are simulated with ``--sites`` sites of
``--duration`` seconds and synchronised by ``sync_city`` on a LocalCluster of
``--workers`` processes (no cache, no reports), one after the other in this run. Per
city: time to simulate, time to synchronise, cameras, every camera's status, and each
camera's footprint error against the truth within ``--max-dist`` metres of its pole
(``roadsync.sim.truth_eval.localisation_errors``: RMSE per camera; median and p90 of
those RMSEs over the cameras, by status, and by lens kind for the cameras not failed).
Needs the [city] extra. Writes benchmarks/results/sumo.json (``--tag T``: sumo-T.json).

    python benchmarks/bench_sumo.py --sites 50 --duration 30 --workers 2
    python benchmarks/bench_sumo.py --sites 50 --duration 60 --workers 2 --tag 60s
"""

from __future__ import annotations

import argparse
import logging
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from _common import write_result
from roadsync.city import sync_city
from roadsync.sim.city import simulate_city
from roadsync.sim.sumo import simulate_sumo_city
from roadsync.sim.truth_eval import Truth, localisation_errors
from roadsync.sync.config import SyncConfig


def _quantiles(values: list[float]) -> dict[str, float | None]:
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return {"median": None, "p90": None, "n": 0}
    return {
        "median": round(float(np.median(v)), 3),
        "p90": round(float(np.quantile(v, 0.9)), 3),
        "n": len(v),
    }


def _lens(vfov_deg: float) -> str:
    return "long" if vfov_deg < 27.5 else "wide" if vfov_deg > 50.0 else "standard"


def run_city(
    kind: str,
    make: Callable[[Path], Path],
    work: Path,
    workers: int,
    max_d: float,
    cfg: SyncConfig | None = None,
) -> dict[str, Any]:
    t0 = time.perf_counter()
    manifest = make(work / kind)
    simulate_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    run = sync_city(
        manifest, work / f"out-{kind}", workers=workers, cache=False, report=False, cfg=cfg
    )
    sync_s = time.perf_counter() - t0
    statuses: list[str] = []
    by_status: dict[str, list[float]] = {}
    by_lens: dict[str, list[float]] = {}  # cameras not failed
    no_heading: list[float] = []  # cameras not failed
    lens_status: dict[str, dict[str, int]] = {}
    for srun in run.sites:
        truth = Truth(Path(srun.load.file).parent)
        for cid, o in srun.outcomes.items():
            statuses.append(o.status)
            true_c = truth.meta["cameras"][cid]
            lens = _lens(float(true_c["vfov_deg"])) + ("-out" if cid.endswith("-out") else "")
            counts = lens_status.setdefault(lens, {"ok": 0, "degraded": 0, "failed": 0})
            counts[o.status] += 1
            if o.camera is None:
                continue
            e = localisation_errors(truth, o.camera, max_dist_m=max_d)["rmse_m"]
            by_status.setdefault(o.status, []).append(e)
            if o.status == "failed":
                continue
            by_lens.setdefault(lens, []).append(e)
            if true_c["initial"]["heading_deg"] is None:
                no_heading.append(e)
    cams = len(statuses)
    return {
        "sites": len(run.sites),
        "cameras": cams,
        "cameras_per_site": {
            "min": min(len(s.outcomes) for s in run.sites),
            "max": max(len(s.outcomes) for s in run.sites),
        },
        "simulate_s": round(simulate_s, 1),
        "sync_s": round(sync_s, 1),
        "cameras_per_s": round(cams / sync_s, 3),
        "status": {k: statuses.count(k) for k in ("ok", "degraded", "failed")},
        # per-camera RMSE (m) against truth within max_dist_m: median and p90 over cameras
        "rmse_m_ok": _quantiles(by_status.get("ok", [])),
        "rmse_m_ok_or_degraded": _quantiles(
            by_status.get("ok", []) + by_status.get("degraded", [])
        ),
        "rmse_m_failed_with_a_camera": _quantiles(by_status.get("failed", [])),
        # lens kind (by true vfov; -out: the outward cameras near the box), not failed
        "rmse_m_by_lens": {k: _quantiles(v) for k, v in sorted(by_lens.items())},
        "status_by_lens": dict(sorted(lens_status.items())),
        "rmse_m_without_initial_heading": _quantiles(no_heading),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sites", type=int, default=50)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-dist", type=float, default=60.0)
    ap.add_argument("--work", default=None, help="Folder for the cities (default: temporary)")
    ap.add_argument("--tag", default="", help="Results file sumo<-tag>.json (default sumo.json)")
    ap.add_argument(
        "--unverified",
        action="store_true",
        help="Algorithm 1's heading trusted, no search verified (SyncConfig.narrow_search="
        "False: the code before the verified searches), for comparison",
    )
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-sumo-"))
    result: dict[str, Any] = {
        "sites": args.sites,
        "duration_s": args.duration,
        "workers": args.workers,
        "max_dist_m": args.max_dist,
        "unverified": args.unverified,
    }
    makers: dict[str, Callable[[Path], Path]] = {
        "sumo": lambda d: simulate_sumo_city(d, args.sites, seed=0, duration_s=args.duration),
        "builtin": lambda d: simulate_city(d, args.sites, seed=0, duration_s=args.duration),
    }
    for kind, make in makers.items():
        cfg = SyncConfig(narrow_search=False) if args.unverified else None
        result[kind] = run_city(kind, make, work, args.workers, args.max_dist, cfg)
        print(kind, result[kind], flush=True)
    s, b = result["sumo"], result["builtin"]
    result["sumo_over_builtin"] = {
        "simulate_s_per_site": round(s["simulate_s"] / b["simulate_s"], 3),
        "sync_s_per_camera": round((s["sync_s"] / s["cameras"]) / (b["sync_s"] / b["cameras"]), 3),
    }
    print(write_result("sumo" + (f"-{args.tag}" if args.tag else ""), result))


if __name__ == "__main__":
    main()
