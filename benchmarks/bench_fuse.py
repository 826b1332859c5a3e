"""Fused tracks against the generator's truth: MOTA, IDF1, position RMSE (issue 16, item 4).

Per scene (default intersection seeds 0 and 1, the rotated one and the real-tracker one,
seed 0): simulate, sync with roadsync's method, localise every camera's boxes, fuse
(``roadsync.fuse``) and score the later half (site time >= half the duration) against
three truths (``TRUTHS``), gate 2 m: the fused tracks, and as the baseline the same localised
tracks without fusion (all cameras together, each camera's track its own vehicle; and
each camera alone against the vehicles that camera sees). Time: localising the four
cameras (the baseline) and associating + fusing them, in the same run.

    python benchmarks/bench_fuse.py [--scenes default:0 default:1 rotated:0 real-tracker:0]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result
from roadsync.fuse import AssociationConfig, fuse_rows, make_tracklets
from roadsync.fuse.metrics import MotConfig, in_view_vehicles, mot_metrics, seen_vehicles
from roadsync.fuse.sources import camera_rows, site_plane
from roadsync.io import load_site, read_cameras_json
from roadsync.sim import simulate_to
from roadsync.sim.truth_eval import Truth
from roadsync.sync import SyncConfig, sync_site, write_outputs

KEYS = (
    "mota",
    "idf1",
    "rmse_m",
    "rmse_wide_m",
    "num_switches",
    "num_false_positives",
    "num_misses",
    "recall",
    "num_objects",
)
# the scored truths (roadsync.fuse.metrics): in view of a true camera within 60 m of it;
# in view of a true camera at any distance, within 60 m of some pole; detected by a camera
TRUTHS = {
    "in_view_60m": {"truth": "in_view"},
    "in_view_any_distance": {"truth": "in_view", "view_dist_m": float("inf")},
    "detected_only": {"truth": "detected"},
}


def _short(m: dict[str, float]) -> dict[str, float]:
    return {k: round(float(m[k]), 4) for k in KEYS}


def _unfused(rows: pd.DataFrame, plane: Any, cfg: AssociationConfig) -> pd.DataFrame:
    """Every camera's tracklets on the grid, each its own vehicle (no fusion)."""
    tr = make_tracklets(rows, cfg)
    rep = np.repeat(np.arange(len(tr)), tr.k1 - tr.k0 + 1)
    k = tr.k0[rep] + (np.arange(len(rep)) - tr.start[rep])
    lat, lon = plane.geodetic(tr.en[:, 0], tr.en[:, 1])
    return pd.DataFrame(
        {
            "timestamp": k * cfg.step_s,
            "track": rep,
            "lat": lat,
            "lon": lon,
            "source": tr.source[rep],
        }
    )


def run_scene(preset: str, seed: int, work: Path) -> dict[str, Any]:
    scene = work / f"{preset}-{seed}"
    site_file = simulate_to(scene, preset=preset, seed=seed)
    out = work / f"{preset}-{seed}-out"
    write_outputs(sync_site(load_site(site_file), SyncConfig(method="roadsync"), jobs=2), out)
    cams = read_cameras_json(out / "cameras.json")
    plane = site_plane(cams)
    t0 = time.perf_counter()
    rows = pd.concat(
        [camera_rows(scene / f"{c}.csv", cam, plane, c) for c, cam in cams.items()],
        ignore_index=True,
    )
    t_localise = time.perf_counter() - t0
    cfg = AssociationConfig()
    t0 = time.perf_counter()
    fused = fuse_rows(rows, plane, cfg)
    t_fuse = time.perf_counter() - t0
    truth = Truth(scene)
    half = float(truth.meta["duration_s"]) / 2.0
    k_half = round(half / cfg.step_s)
    later = fused[fused["timestamp"] >= half - 1e-6].rename(columns={"global_id": "track"})
    base = _unfused(rows, plane, cfg)
    base = base[base["timestamp"] >= half - 1e-6]
    res: dict[str, Any] = {
        "cameras": {c: cam.status for c, cam in cams.items()},
        "vehicles_fused": int(fused["global_id"].nunique()),
        "camera_tracks": int(rows.groupby(["source", "track_id"]).ngroups),
    }
    detected = seen_vehicles(truth, MotConfig(step_s=cfg.step_s))
    detected_keys = set(zip(detected["k"], detected["vehicle_id"], strict=True))
    for name, kw in TRUTHS.items():
        mcfg = MotConfig(step_s=cfg.step_s, **kw)  # type: ignore[arg-type]
        pick = in_view_vehicles if mcfg.truth == "in_view" else seen_vehicles
        seen = pick(truth, mcfg)
        seen = seen[seen["k"] >= k_half]
        scored = seen[seen["scored"]]
        keys = zip(scored["k"], scored["vehicle_id"], strict=True)
        res[name] = {
            # scored true positions that no camera had a row of then: misses the fusion
            # cannot avoid (the rest of num_misses are the association's and fusion's)
            "scored_not_detected_by_any_camera": int(sum(k not in detected_keys for k in keys)),
            "fused": _short(mot_metrics(later, truth, mcfg, seen=seen)),
            "unfused_all_cameras": _short(mot_metrics(base, truth, mcfg, seen=seen)),
        }
        per_cam = {}
        for c in cams:
            sc = pick(truth, mcfg, [c])
            per_cam[c] = _short(
                mot_metrics(base[base["source"] == c], truth, mcfg, seen=sc[sc["k"] >= k_half])
            )
        res[name]["per_camera"] = per_cam
    res["seconds"] = {
        "localise_4_cameras": round(t_localise, 3),
        "associate_and_fuse": round(t_fuse, 3),
        "ratio_fuse_to_localise": round(t_fuse / t_localise, 3),
    }
    print(preset, seed, {n: res[n]["fused"] for n in TRUTHS}, res["seconds"], flush=True)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    scenes = ["default:0", "default:1", "rotated:0", "real-tracker:0"]
    ap.add_argument("--scenes", nargs="+", default=scenes)
    args = ap.parse_args()
    scenes = {}
    with tempfile.TemporaryDirectory() as tmp:
        for s in args.scenes:
            preset, seed = s.split(":")
            scenes[s] = run_scene(preset, int(seed), Path(tmp))
    write_result(
        "fuse",
        {
            "what": "fused tracks vs the truth, later half of each 180 s scene, gate 2 m "
            "(motmetrics), three scored truths: in_view_60m (in a true camera's image within "
            "60 m of it), in_view_any_distance (in a true camera's image, within 60 m of "
            "some pole), detected_only (a camera has a row of it, within 60 m of some pole); "
            "rmse_wide_m: per-step pairs within 10 m; baseline: the same tracks unfused",
            "gate_m": MotConfig().gate_m,
            "wide_gate_m": MotConfig().wide_gate_m,
            "max_dist_m": MotConfig().max_dist_m,
            "scenes": scenes,
        },
    )


if __name__ == "__main__":
    main()
