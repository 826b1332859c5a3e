"""Scaling of a city run on Dask: cameras per second against workers and cameras.

A simulated city (``roadsync.sim.city.simulate_city``: four-camera intersections of the
built-in presets, ``--duration`` seconds each) is synchronised with ``sync_city`` on a
LocalCluster of 1 and of 2 worker processes, for the first ``--small`` sites and for all
``--sites``, without the cache and without reports. Per run: wall time, cameras per
second, every camera's status, each worker's peak resident memory. The 1- and 2-worker
runs of one size follow each other, so that the machine's load weighs on both alike.
Some cameras are also synchronised by ``sync_site`` on their own: their fits must be
the city's, value for value.

    python benchmarks/bench_city.py --sites 50 --small 12
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from _common import write_result
from roadsync.city import sync_city
from roadsync.io.site import load_site
from roadsync.sim.city import simulate_city
from roadsync.sync import SyncConfig, sync_site


def _subset(manifest: Path, k: int) -> Path:
    data = yaml.safe_load(manifest.read_text())
    out = manifest.with_name(f"city-{k}.yaml")
    out.write_text(yaml.safe_dump({"name": f"city-{k}", "sites": data["sites"][:k]}))
    return out


def _run(manifest: Path, out: Path, workers: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    run = sync_city(manifest, out, workers=workers, cache=False, report=False)
    wall = time.perf_counter() - t0
    statuses = [o.status for s in run.sites for o in s.outcomes.values()]
    rmse = [
        o.fit["after"]["rmse_d_m"]
        for s in run.sites
        for o in s.outcomes.values()
        if o.status != "failed" and "after" in o.fit
    ]
    rss = sorted(run.worker_peak_rss_mb.values())
    return {
        "workers": workers,
        "sites": len(run.sites),
        "cameras": len(statuses),
        "wall_s": round(wall, 2),
        "cameras_per_s": round(len(statuses) / wall, 4),
        "status": {k: statuses.count(k) for k in ("ok", "degraded", "failed")},
        "median_fit_rmse_d_m": round(statistics.median(rmse), 3) if rmse else None,
        "worker_peak_rss_mb": [round(x, 1) for x in rss],
        "run": run,
    }


def comparable(outcome: Any) -> tuple[Any, Any]:
    """A camera outcome without its timings (the fit's and the camera's ``seconds``)."""
    fit = {k: v for k, v in outcome.fit.items() if k != "seconds"}
    cam = outcome.camera
    if cam is not None:
        cam = dataclasses.replace(cam, fit={k: v for k, v in cam.fit.items() if k != "seconds"})
    return fit, cam


def _same_as_single(run: Any, sites: int) -> dict[str, Any]:
    """Synchronise the first ``sites`` sites with sync_site; compare fits and cameras."""
    same, compared = True, 0
    for srun in run.sites[:sites]:
        single = sync_site(load_site(srun.load.file), SyncConfig(), jobs=1)
        for cid, o in single.outcomes.items():
            same &= comparable(o) == comparable(srun.outcomes[cid])
            compared += 1
    return {"cameras_compared": compared, "identical": bool(same)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sites", type=int, default=50)
    ap.add_argument("--small", type=int, default=12)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--check-sites", type=int, default=2)
    ap.add_argument("--work", default=None, help="Folder for the city (default: a temporary one)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-city-"))
    t0 = time.perf_counter()
    manifest = simulate_city(work / "city", args.sites, seed=0, duration_s=args.duration)
    result: dict[str, Any] = {
        "city": {
            "sites": args.sites,
            "duration_s": args.duration,
            "simulate_s": round(time.perf_counter() - t0, 1),
        },
        "runs": [],
    }
    sizes = [k for k in (args.small, args.sites) if 0 < k <= args.sites]
    for k in dict.fromkeys(sizes):
        sub = manifest if k == args.sites else _subset(manifest, k)
        pair = {}
        for workers in (1, 2):
            rec = _run(sub, work / f"out-{k}-{workers}", workers)
            run = rec.pop("run")
            if workers == 2 and k == args.sites:
                result["same_as_single_site"] = _same_as_single(run, args.check_sites)
            pair[workers] = rec
            result["runs"].append(rec)
            print(rec, flush=True)
        result.setdefault("speedup_2_over_1", {})[str(k)] = round(
            pair[2]["cameras_per_s"] / pair[1]["cameras_per_s"], 3
        )
        write_result("city", result)
    print(write_result("city", result))


if __name__ == "__main__":
    main()
