"""Scaling of a city run on Dask: cameras per second against workers and cameras.

A simulated city (``roadsync.sim.city.simulate_city``: four-camera intersections of the
built-in presets, ``--duration`` seconds each) is synchronised with ``sync_city`` on a
LocalCluster of 1 and of 2 worker processes, for the first ``--small`` sites and for all
``--sites``, without the cache and without reports. Per run: wall time, cameras per
second, every camera's status, each worker's peak resident memory, and each worker's
resident memory against the number of cameras done (sampled twice a second; its growth
per 100 cameras is the slope of a least-squares line through the samples after the
first tenth of the cameras, the start-up's imports left out), with the load average.
The 1- and 2-worker runs of one size follow each other, so that the machine's load
weighs on both alike; ``--repeat N`` runs N such pairs and reports each pair's speed-up
and their median. ``--dask-defaults`` adds, per size, a 1-worker run with Dask's
default worker settings (its statistical profiler on, which ``sync_city`` turns off):
the memory the profiler's history takes. Some cameras are also synchronised by
``sync_site`` on their own: their fits must be the city's, value for value.

    python benchmarks/bench_city.py --sites 50 --small 12 [--repeat 3] [--dask-defaults]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import psutil  # a dependency of Dask distributed
import yaml

from _common import write_result
from roadsync.city import runner, sync_city
from roadsync.io.site import load_site
from roadsync.sim.city import simulate_city
from roadsync.sync import SyncConfig, sync_site


def _subset(manifest: Path, k: int) -> Path:
    data = yaml.safe_load(manifest.read_text())
    out = manifest.with_name(f"city-{k}.yaml")
    out.write_text(yaml.safe_dump({"name": f"city-{k}", "sites": data["sites"][:k]}))
    return out


def _workers() -> list[psutil.Process]:
    """The LocalCluster's worker processes: this process's children that multiprocessing
    spawned (the nannies run in this process)."""
    found = []
    for p in psutil.Process().children(recursive=True):
        try:
            if "spawn_main" in " ".join(p.cmdline()):
                found.append(p)
        except psutil.Error:
            continue
    return found


@contextmanager
def _memory_trace(done: list[int]) -> Iterator[list[tuple[int, dict[int, float]]]]:
    """Samples (cameras done, {worker pid: resident MiB}) twice a second; pid 0 is this
    process (the client, with the LocalCluster's scheduler and nannies)."""
    trace: list[tuple[int, dict[int, float]]] = []
    me = psutil.Process()
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(0.5):
            rss: dict[int, float] = {0: me.memory_info().rss / 2**20}
            for p in _workers():
                try:
                    rss[p.pid] = p.memory_info().rss / 2**20
                except psutil.Error:
                    continue
            if len(rss) > 1:
                trace.append((done[0], rss))

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield trace
    finally:
        stop.set()
        thread.join()


def _growth(trace: list[tuple[int, dict[int, float]]], cameras: int) -> dict[str, Any]:
    """Per worker (and for the client): resident MiB after the first tenth of the
    cameras, at the end, and the slope against cameras done (MiB per 100 cameras) past
    the first tenth."""
    pids = sorted({pid for _, rss in trace for pid in rss})
    out: list[dict[str, Any]] = []
    client: dict[str, Any] = {}
    for pid in pids:
        pts = [(d, rss[pid]) for d, rss in trace if pid in rss and d >= max(1, cameras // 10)]
        if len(pts) < 3 or len({d for d, _ in pts}) < 2:
            continue
        d, m = np.array(pts).T
        slope = float(np.polyfit(d, m, 1)[0]) * 100.0
        rec = {"rss_mb_after_first_tenth": round(float(m[0]), 1),
               "rss_mb_end": round(float(m[-1]), 1),
               "rss_mb_max": round(float(m.max()), 1),
               "growth_mb_per_100_cameras": round(slope, 1)}  # fmt: skip
        if pid == 0:
            client = rec
        else:
            out.append(rec)
    return {"per_worker": out, "client": client}


@contextmanager
def _dask_defaults(enabled: bool) -> Iterator[None]:
    """The LocalCluster's workers with Dask's own settings (profiler on) while enabled."""
    saved = runner.WORKER_CONFIG
    if enabled:
        runner.WORKER_CONFIG = {}
    try:
        yield
    finally:
        runner.WORKER_CONFIG = saved


def _run(manifest: Path, out: Path, workers: int, dask_defaults: bool = False) -> dict[str, Any]:
    done = [0]

    def count(site: str, outcome: Any, cached: bool) -> None:
        done[0] += 1

    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    with _dask_defaults(dask_defaults), _memory_trace(done) as trace:
        run = sync_city(manifest, out, workers=workers, cache=False, report=False, on_done=count)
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
        "worker_settings": "dask defaults (profiler on)" if dask_defaults else "sync_city's",
        "sites": len(run.sites),
        "cameras": len(statuses),
        "wall_s": round(wall, 2),
        "cameras_per_s": round(len(statuses) / wall, 4),
        "status": {k: statuses.count(k) for k in ("ok", "degraded", "failed")},
        "median_fit_rmse_d_m": round(statistics.median(rmse), 3) if rmse else None,
        "worker_peak_rss_mb": [round(x, 1) for x in rss],
        "worker_rss": _growth(trace, len(statuses)),
        "load_avg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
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
    ap.add_argument(
        "--repeat", type=int, default=1, help="back-to-back 1- and 2-worker pairs per size"
    )
    ap.add_argument("--tag", default=None, help="Write results/city-TAG.json")
    ap.add_argument(
        "--dask-defaults",
        action="store_true",
        help="Also a 1-worker run per size with Dask's default worker settings",
    )
    ap.add_argument("--work", default=None, help="Folder for the city (default: a temporary one)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat: expected 1 or more")
    name = f"city-{args.tag}" if args.tag else "city"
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
        ratios = []
        for rep in range(args.repeat):
            pair = {}
            for workers in (1, 2):
                rec = _run(sub, work / f"out-{k}-{workers}-{rep}", workers)
                rec["repeat"] = rep
                run = rec.pop("run")
                if workers == 2 and k == args.sites and rep == 0:
                    result["same_as_single_site"] = _same_as_single(run, args.check_sites)
                pair[workers] = rec
                result["runs"].append(rec)
                print(rec, flush=True)
            ratios.append(round(pair[2]["cameras_per_s"] / pair[1]["cameras_per_s"], 3))
        # one ratio per back-to-back pair; the median of them (the machine's load moves
        # single runs by 10 % and more, either way)
        result.setdefault("speedup_2_over_1_pairs", {})[str(k)] = ratios
        result.setdefault("speedup_2_over_1", {})[str(k)] = round(statistics.median(ratios), 3)
        if args.dask_defaults:
            rec = _run(sub, work / f"out-{k}-1-dask", 1, dask_defaults=True)
            rec.pop("run")
            result["runs"].append(rec)
            print(rec, flush=True)
        write_result(name, result)
    print(write_result(name, result))


if __name__ == "__main__":
    main()
