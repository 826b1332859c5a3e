"""Radars and LiDARs that are not georeferenced (issue 15): pose and clock errors against
the generator's truth on the ``radar`` preset (whose radars report the face of a vehicle
nearest to them and whose LiDAR reports the centre of what it sees, not the footprint
centre), seeds 0 and 1.

Per sensor:

* ``model``: the fit as shipped (the measured point modelled on the reference's box),
  from start headings 0, 90 and 180 degrees off the truth (the site file's heading
  replaced);
* ``centre``: the same fit with ``reflection_model=False`` (the sensor's point taken
  for the footprint centre), from the truth's heading: the bias model's on/off figure;
* ``baseline`` (with ``--baseline-src DIR``): the code before this change (a copy of
  its ``src`` folder; it had no bias model and a slower fit), run in a subprocess on the
  same scene files in the same run, from the truth's heading: the "before" of accuracy
  and the speed ratio.

Speed: seconds per fit, the ratio baseline / model (same scene, same start, same
machine, same run) and the ratio of the fit to reading and checking the track file.

    python benchmarks/bench_sensors.py [--seeds 0 1] [--duration 180] [--baseline-src DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import write_result
from roadsync.io.sensor_tracks import read_sensor_tracks
from roadsync.io.site import load_site
from roadsync.sensors import sync_sensor
from roadsync.sensors.command import truth_errors
from roadsync.sync.pipeline import load_reference

WRONG_DEG = (0.0, 90.0, 180.0)


def _fit(site: Any, entry: Any, ref: Any, truth: dict, wrong: float, **cfg: Any) -> dict:
    start = (truth[entry.id]["heading_deg"] + wrong) % 360.0
    kw: dict[str, Any] = {}
    if cfg:
        from roadsync.sensors import SensorConfig

        kw["cfg"] = SensorConfig(**cfg)
    t0 = time.perf_counter()
    out = sync_sensor(site, entry.model_copy(update={"heading_deg": start}), ref, **kw)
    seconds = time.perf_counter() - t0
    return {
        **truth_errors({entry.id: out}, truth)[entry.id],
        "matched_vehicles": out.fit.get("matched_vehicles"),
        "sigma": out.fit.get("sigma"),
        "reasons": out.fit.get("reasons"),
        "start_source": out.fit.get("start_source"),
        "seconds": seconds,
    }


def _worker(site_file: str) -> None:
    """Baseline worker (run with the old code on PYTHONPATH): JSON of one fit per sensor."""
    site = load_site(site_file)
    truth = json.loads((site.root / "truth" / "truth.json").read_text())["sensors"]
    ref = load_reference(site)
    print(json.dumps({e.id: _fit(site, e, ref, truth, 0.0) for e in site.sensors}, default=float))


def _baseline(site_file: Path, src: str | None) -> dict[str, Any]:
    if src is None:
        return {}
    env = {**os.environ, "PYTHONPATH": src}
    run = subprocess.run(
        [sys.executable, __file__, "--worker", str(site_file)],
        env=env, capture_output=True, text=True, check=True, cwd=Path(__file__).parent,
    )  # fmt: skip
    return dict(json.loads(run.stdout.strip().splitlines()[-1]))


def _seed(seed: int, duration: float, folder: Path, src: str | None) -> list[dict[str, Any]]:
    from roadsync.sim import simulate_to

    site_file = simulate_to(folder / f"seed{seed}", "radar", seed, duration)
    site = load_site(site_file)
    truth = json.loads((site.root / "truth" / "truth.json").read_text())["sensors"]
    ref = load_reference(site)
    base = _baseline(site_file, src)
    rows = []
    for entry in site.sensors:
        t0 = time.perf_counter()
        read_sensor_tracks(site.path(entry.tracks), entry.kind)
        read_s = time.perf_counter() - t0
        common = {"seed": seed, "sensor": entry.id, "kind": entry.kind, "read_seconds": read_s}
        runs = [("model", w, _fit(site, entry, ref, truth, w)) for w in WRONG_DEG]
        runs.append(("centre", 0.0, _fit(site, entry, ref, truth, 0.0, reports="centre")))
        if entry.id in base:
            runs.append(("baseline", 0.0, base[entry.id]))
        for variant, wrong, r in runs:
            rows.append({**common, "variant": variant, "start_heading_off_deg": wrong, **r,
                         "time_vs_read": r["seconds"] / read_s})  # fmt: skip
            print({k: rows[-1][k] for k in ("seed", "sensor", "variant", "start_heading_off_deg",
                                            "status", "seconds")},
                  {k: round(v, 4) for k, v in r.items() if k in ("position_m", "heading_deg",
                                                                  "time_offset_s")})  # fmt: skip
    return rows


def _arms(seed: int, duration: float, folder: Path) -> list[dict[str, Any]]:
    """The review's realities on radar-1: a centre-reporting radar (reports=auto), the
    installer 30 m off, the clock 2.5 s off, the range 0.5 m long, 1 % long, both (the
    simulator's option), and 0.5 m long with the range terms off."""
    from dataclasses import replace

    import pandas as pd

    from roadsync.sensors import SensorConfig
    from roadsync.sim.generate import simulate
    from roadsync.sim.presets import preset
    from roadsync.sim.write import write_site

    cfg = replace(preset("radar", seed), duration_s=duration)
    r1 = next(s for s in cfg.sensors if s.id == "radar-1")
    sensors = (r1, replace(r1, id="radar-centre", reflection="centre", first_track_id=50001),
               replace(r1, id="radar-biased", range_bias_m=0.5, range_scale=1.01,
                       first_track_id=60001))  # fmt: skip
    write_site(simulate(replace(cfg, sensors=sensors)), folder / f"arms{seed}")
    site = load_site(folder / f"arms{seed}" / "site.yaml")
    truth = json.loads((site.root / "truth" / "truth.json").read_text())["sensors"]
    ref = load_reference(site)
    e = next(x for x in site.sensors if x.id == "radar-1")
    raw = pd.read_csv(site.path(e.tracks), dtype={"track_id": str})
    rows = []

    def arm(name: str, entry: Any, tracks: Any = None, cfg: Any = None, **upd: Any) -> None:
        s = site
        if tracks is not None:
            tracks.to_csv(folder / f"{name}.csv", index=False)
            s = site.model_copy(update={"root": folder})
            upd["tracks"] = f"{name}.csv"
        t0 = time.perf_counter()
        out = sync_sensor(s, entry.model_copy(update=upd), ref, cfg)
        err = truth_errors({entry.id: out}, truth)[entry.id]
        if name == "clock+2.5s" and out.entry is not None:
            err["time_offset_s"] = abs(
                out.entry["time_offset_s"] - truth[entry.id]["time_offset_s"] - 2.5
            )
        rows.append({"seed": seed, "arm": name, **err, "sigma": out.fit.get("sigma"),
                     "range_bias": out.fit.get("range_bias"),
                     "reports": out.fit.get("reports"), "reasons": out.fit.get("reasons"),
                     "seconds": time.perf_counter() - t0})  # fmt: skip
        print(rows[-1])

    arm("as-is", e)
    arm("centre-reporting (auto)", next(x for x in site.sensors if x.id == "radar-centre"))
    arm("installer 30 m off", e, lat=e.lat + 30.0 / 111_000)
    arm("clock+2.5s", e, raw.assign(timestamp=raw["timestamp"] + 2.5))
    arm("range+0.5m", e, raw.assign(range_m=raw["range_m"] + 0.5))
    arm("range x1.01", e, raw.assign(range_m=raw["range_m"] * 1.01))
    arm("sim range x1.01 +0.5m", next(x for x in site.sensors if x.id == "radar-biased"))
    no_terms = SensorConfig(range_terms=False)
    arm("range+0.5m, terms off", e, raw.assign(range_m=raw["range_m"] + 0.5), cfg=no_terms)
    return rows


def _worst(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if r["status"] == "ok"]
    return {
        "fits": len(rows),
        "ok": len(ok),
        **{k: max((r[k] for r in rows if k in r), default=None)
           for k in ("position_m", "heading_deg", "time_offset_s")},
    }  # fmt: skip


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    seeing = [r for r in rows if r["sensor"] != "radar-blind"]
    out: dict[str, Any] = {}
    for variant in ("model", "centre", "baseline"):
        vr = [r for r in seeing if r["variant"] == variant]
        if vr:
            out[variant] = {"all": _worst(vr), **{k: _worst([r for r in vr if r["kind"] == k])
                                                  for k in ("radar", "lidar")}}  # fmt: skip
    out["blind_failed"] = all(r["status"] == "failed" for r in rows if r["sensor"] == "radar-blind")
    model = {(r["seed"], r["sensor"]): r for r in rows
             if r["variant"] == "model" and r["start_heading_off_deg"] == 0.0}  # fmt: skip
    ratios = [r["seconds"] / model[(r["seed"], r["sensor"])]["seconds"]
              for r in seeing if r["variant"] == "baseline"]  # fmt: skip
    out["seconds_median"] = {v: statistics.median(r["seconds"] for r in rows if r["variant"] == v)
                             for v in ("model", "centre", "baseline")
                             if any(r["variant"] == v for r in rows)}  # fmt: skip
    out["time_vs_read_median"] = statistics.median(
        r["time_vs_read"] for r in seeing if r["variant"] == "model"
    )
    if ratios:
        out["speedup_vs_baseline"] = {"median": statistics.median(ratios), "min": min(ratios),
                                      "max": max(ratios), "n": len(ratios),
                                      "of": "sensors that see traffic"}  # fmt: skip
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--baseline-src", default=None,
                    help="a copy of the old code's src folder (the 'before')")  # fmt: skip
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--name", default="sensors", help="results/<name>.json")
    args = ap.parse_args()
    if args.worker:
        _worker(args.worker)
        return
    with tempfile.TemporaryDirectory() as tmp:
        rows = [r for s in args.seeds
                for r in _seed(s, args.duration, Path(tmp), args.baseline_src)]  # fmt: skip
        arms = [r for s in args.seeds for r in _arms(s, min(args.duration, 60.0), Path(tmp))]
    summary = _summary(rows)
    summary["arms"] = [{k: r.get(k) for k in ("seed", "arm", "status", "reports", "position_m",
                        "heading_deg", "time_offset_s")} | {"sigma_position_m":
                        (r.get("sigma") or {}).get("position_m"),
                        "range_bias": r.get("range_bias")} for r in arms]  # fmt: skip
    print(json.dumps(summary, indent=1, default=float))
    write_result(args.name, {"preset": "radar", "duration_s": args.duration,
                             "baseline": "the code before the bias model and the speed-up "
                             "(a copy of its src folder, run in a subprocess on the same "
                             "scenes)" if args.baseline_src else None,
                             "summary": summary, "runs": rows, "arms": arms})  # fmt: skip


if __name__ == "__main__":
    main()
