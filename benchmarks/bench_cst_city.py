"""CST (the cascaded baseline) next to PST on the same simulated city.

A city of ``--sites`` sites (``--traffic sumo``: ``roadsync.sim.sumo.simulate_sumo_city``,
SUMO's traffic on a grid of signals, 2-8 cameras a site, so chains up to 7 links deep;
``--traffic builtin``: ``roadsync.sim.city.simulate_city``, four-camera intersections of
the built-in presets) is simulated for ``--duration`` seconds; every method fits on the
first ``--fit-s`` seconds (``truncate_site``) and is scored on the later detections:
per camera, the RMSE of its localised vehicles (``localize_tracks``, smoothed) against
the truth within ``--max-dist`` metres of its pole (``localisation_errors``).

Methods, each run over the whole city on one process pool of ``--workers`` processes,
one task per site (a chain's links depend on each other, so a site is one task for
every method; PST runs its site's cameras one after another in that task), one method
after the other in this run, timed from the first task submitted to the last result:

* ``pst``: ``sync_site`` (every camera against the LiDAR);
* ``cst``: ``sync_site_cst`` with its default chain order (``footprint``: a tree grown from
  the site file's poles and initial values and the LiDAR's vehicle positions, nothing
  calibrated for it);
* ``cst-pst-order`` (``--pst-order``): ``sync_site_cst(order="pst")``, the tree grown from
  a PST pass (the cascade's best case; that pass is counted in its time);
* ``cst-path`` (``--path``): the footprints' order as a path, each camera calibrated to
  the one before it (the deepest cascade: the error against depth down to depth 7).

Tabulated by CST's chain depth (0 = root, registered to the LiDAR as PST registers it):
cameras, failed and degraded counts of each method, the median and mean per-camera RMSE
and the RMSE of all rows pooled of each method on the cameras both calibrated, the
median of CST / PST per camera and the share of cameras where CST is worse. The paper's
"relative accuracy" is not defined in the paper (its Table: CST 28 min and 53.5 %, PST
3 min and 85.6 %), so it is not computed. Writes benchmarks/results/cst_city.json
(``--tag T``: cst_city-T.json).

    python benchmarks/bench_cst_city.py --sites 12 --traffic sumo --pst-order --path
    python benchmarks/bench_cst_city.py --sites 12 --traffic builtin --tag builtin
"""

from __future__ import annotations

import argparse
import logging
import math
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from _common import write_result
from roadsync.io.site import load_site
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import Truth, localisation_errors
from roadsync.sync import SyncConfig, sync_site
from roadsync.sync.cst import footprint_chain, sync_site_cst
from roadsync.sync.pipeline import one_thread_each


def _method(name: str) -> Callable[..., Any]:
    if name == "pst":
        return lambda site: sync_site(site, SyncConfig(), jobs=1)
    if name == "cst":
        return lambda site: sync_site_cst(site, SyncConfig(), jobs=1)
    if name == "cst-pst-order":
        return lambda site: sync_site_cst(site, SyncConfig(), order="pst", jobs=1)
    if name == "cst-path":
        return lambda site: sync_site_cst(site, SyncConfig(), chain=footprint_chain(site), jobs=1)
    raise ValueError(name)


def _sync_task(method: str, site_file: str) -> dict[str, Any]:
    """One site by one method; only what the scoring needs travels back."""
    logging.disable(logging.WARNING)
    site = load_site(site_file)
    t0, c0 = time.perf_counter(), time.process_time()
    res = _method(method)(site)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    cams = {}
    for cid, o in res.outcomes.items():
        cst = o.fit.get("cst") or {}
        cams[cid] = {
            "status": o.status,
            "reason": (o.fit.get("reason") or "; ".join(o.fit.get("reasons", [])) or None)
            if o.status != "ok"
            else None,
            "camera": o.camera if o.status != "failed" else None,  # published ones only
            "depth": cst.get("depth"),
            "parent": cst.get("parent"),
        }
    return {
        "site": res.site,
        "seconds": seconds,
        "cpu_seconds": cpu,
        "chain": res.extra.get("cst", {}).get("chain"),
        "cameras": cams,
    }


def _score_task(full_dir: str, cams: dict[str, Any], fit_s: float, max_d: float) -> dict[str, Any]:
    truth = Truth(full_dir)
    out = {}
    for cid, cam in cams.items():
        if cam is None:
            out[cid] = {"rmse_m": math.nan, "n": 0, "sse": 0.0}
            continue
        e = localisation_errors(truth, cam, t_min=fit_s, max_dist_m=max_d)
        err = e.get("errors_m")
        out[cid] = {
            "rmse_m": e["rmse_m"],
            "n": int(e["n"]),
            "sse": float(np.sum(np.asarray(err) ** 2)) if err is not None else 0.0,
        }
    return out


def _simulate(traffic: str, sites: int, duration: float, seed: int, out: Path) -> Path:
    if traffic == "sumo":
        from roadsync.sim.sumo import simulate_sumo_city

        return simulate_sumo_city(out, sites=sites, seed=seed, duration_s=duration)
    from roadsync.sim.city import simulate_city

    return simulate_city(out, sites=sites, seed=seed, duration_s=duration)


def _stats(vals: list[float]) -> tuple[float | None, float | None]:
    v = [x for x in vals if math.isfinite(x)]
    return (float(np.median(v)), float(np.mean(v))) if v else (None, None)


def by_depth(cams: list[dict[str, Any]], cst: str) -> dict[str, dict[str, Any]]:
    """Per depth of ``cst``'s chain: counts and errors of PST and of ``cst``."""
    table: dict[str, dict[str, Any]] = {}
    depths = {c[cst]["depth"] for c in cams}  # None: left out (no calibrated camera to join)
    for d in sorted(depths, key=lambda x: math.inf if x is None else x):
        at = [c for c in cams if c[cst]["depth"] == d]
        both = [c for c in at if c["pst"]["n"] > 0 and c[cst]["n"] > 0]
        row: dict[str, Any] = {"cameras": len(at), "scored_both": len(both)}
        for m in ("pst", cst):
            key = "pst" if m == "pst" else "cst"
            row[f"{key}_failed"] = sum(c[m]["status"] == "failed" for c in at)
            row[f"{key}_degraded"] = sum(c[m]["status"] == "degraded" for c in at)
            med, mean = _stats([c[m]["rmse_m"] for c in both])
            row[f"{key}_rmse_m_median"], row[f"{key}_rmse_m_mean"] = med, mean
            n = sum(c[m]["n"] for c in both)
            row[f"{key}_rmse_m_pooled"] = (
                math.sqrt(sum(c[m]["sse"] for c in both) / n) if n else None
            )
        ratio = [c[cst]["rmse_m"] / c["pst"]["rmse_m"] for c in both]
        row["cst_over_pst_median"] = float(np.median(ratio)) if ratio else None
        row["cst_worse_share"] = (
            float(np.mean([c[cst]["rmse_m"] > c["pst"]["rmse_m"] for c in both])) if both else None
        )
        table["unchained" if d is None else str(d)] = row
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sites", type=int, default=16)
    ap.add_argument("--traffic", choices=("sumo", "builtin"), default="sumo")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--fit-s", type=float, default=60.0)
    ap.add_argument("--max-dist", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pst-order", action="store_true", help="also CST with a PST-picked chain")
    ap.add_argument("--path", action="store_true", help="also CST down the footprints' path")
    ap.add_argument("--tag", default=None)
    args = ap.parse_args()
    methods = [
        "pst",
        "cst",
        *(["cst-pst-order"] if args.pst_order else []),
        *(["cst-path"] if args.path else []),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        t0 = time.perf_counter()
        manifest = _simulate(args.traffic, args.sites, args.duration, args.seed, work / "city")
        sim_s = time.perf_counter() - t0
        files = yaml.safe_load(manifest.read_text())["sites"]
        full = [str((manifest.parent / f).parent) for f in files]
        fit = [
            str(truncate_site(d, work / "fit" / Path(d).name, args.fit_s).resolve()) for d in full
        ]
        print(f"simulated {len(full)} sites ({args.traffic}) in {sim_s:.1f} s", flush=True)
        runs: dict[str, dict[str, Any]] = {}
        with ProcessPoolExecutor(args.workers, initializer=one_thread_each) as pool:
            list(pool.map(abs, range(2 * args.workers)))  # the workers started before timing
            for m in methods:
                t0 = time.perf_counter()
                sites = list(pool.map(_sync_task, [m] * len(fit), fit))
                wall = time.perf_counter() - t0
                runs[m] = {"wall_s": wall, "sites": sites}
                print(f"{m}: {wall:.1f} s for the city", flush=True)
            scores: dict[str, list[dict[str, Any]]] = {}
            for m in methods:
                jobs = [{c: v["camera"] for c, v in s["cameras"].items()} for s in runs[m]["sites"]]
                scores[m] = list(
                    pool.map(
                        _score_task,
                        full,
                        jobs,
                        [args.fit_s] * len(full),
                        [args.max_dist] * len(full),
                    )
                )
    cams: list[dict[str, Any]] = []
    for k, d in enumerate(full):
        for cid in runs["pst"]["sites"][k]["cameras"]:
            row: dict[str, Any] = {"site": Path(d).name, "camera": cid}
            for m in methods:
                c = runs[m]["sites"][k]["cameras"][cid]
                row[m] = {
                    "status": c["status"],
                    "reason": c["reason"],
                    "depth": c["depth"],
                    "parent": c["parent"],
                    **scores[m][k][cid],
                }
            cams.append(row)
    tables = {m: by_depth(cams, m) for m in methods if m != "pst"}
    for m, table in tables.items():
        print(f"{m} by chain depth:")
        for d, t in table.items():
            print(f"  {d}: {t}")
    times: dict[str, float] = {m: runs[m]["wall_s"] for m in methods}
    cpu = {m: sum(s["cpu_seconds"] for s in runs[m]["sites"]) for m in methods}
    for m in methods[1:]:
        times[m.replace("-", "_") + "_over_pst"] = times[m] / times["pst"]
        cpu[m.replace("-", "_") + "_over_pst"] = cpu[m] / cpu["pst"]
    print(times, cpu)
    status = {
        m: {s: sum(c[m]["status"] == s for c in cams) for s in ("ok", "degraded", "failed")}
        for m in methods
    }
    print(status)
    for c in cams:  # not JSON: the calibrations stay in the run
        for m in methods:
            c[m].pop("sse")
    out = write_result(
        "cst_city" + (f"-{args.tag}" if args.tag else ""),
        {
            "traffic": args.traffic,
            "sites": len(full),
            "cameras": len(cams),
            "duration_s": args.duration,
            "fit_window_s": args.fit_s,
            "max_dist_m": args.max_dist,
            "workers": args.workers,
            "simulate_s": sim_s,
            "wall_s": times,
            # the workers' own CPU seconds (one thread each), summed over the sites: a
            # ratio that other load on the machine does not move
            "cpu_s": cpu,
            "status": status,
            "by_depth": tables,
            "chains": {
                Path(d).name: {m: runs[m]["sites"][k]["chain"] for m in methods if m != "pst"}
                for k, d in enumerate(full)
            },
            "site_seconds": {
                m: {Path(d).name: runs[m]["sites"][k]["seconds"] for k, d in enumerate(full)}
                for m in methods
            },
            "site_cpu_seconds": {
                m: {Path(d).name: runs[m]["sites"][k]["cpu_seconds"] for k, d in enumerate(full)}
                for m in methods
            },
            "per_camera": cams,
            # quoted from the paper (its Table, its own sites and metric), not measured here
            "paper_table": {
                "CST": {"minutes": 28, "relative_accuracy_pct": 53.5},
                "PST": {"minutes": 3, "relative_accuracy_pct": 85.6},
            },
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
