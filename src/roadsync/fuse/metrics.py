"""Standard multi-object tracking metrics of vehicle tracks on the ground against a
generated scene's truth (``motmetrics``: CLEAR MOT and identity metrics).

The truth at a time step: every vehicle that some camera detects then (a row of it in a
camera's file, from the truth's ``<cam>_ids.csv``; false positives and degenerate rows
are not vehicles), at its true footprint centre. A track position matches a true vehicle
within ``gate_m`` metres on the ground (motmetrics' Hungarian matching, identity kept
across steps). Only the region within ``max_dist_m`` of a camera's true pole is scored:
true vehicles outside it are left out, and so are track positions that match such a
vehicle or that lie outside it themselves (they are neither hits nor false positives).
Position RMSE is that of the matched pairs (within the gate).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from roadsync.errors import RoadsyncError
from roadsync.sim.truth_eval import Truth

__all__ = ["MotConfig", "mot_metrics", "seen_vehicles"]

FloatArray = NDArray[np.float64]

METRICS = (
    "mota",
    "idf1",
    "idp",
    "idr",
    "precision",
    "recall",
    "num_switches",
    "num_false_positives",
    "num_misses",
    "num_matches",
    "num_objects",
    "num_unique_objects",
    "mostly_tracked",
    "num_fragmentations",
)


@dataclass(frozen=True)
class MotConfig:
    gate_m: float = 2.0  # a track position farther than this from a vehicle cannot match it
    max_dist_m: float = 60.0  # scored region: within this of a camera's true pole
    step_s: float = 0.1  # the evaluation's time grid (the fused tracks' step)


def _motmetrics() -> Any:
    try:
        import motmetrics
    except ImportError:  # pragma: no cover - the [fuse] extra installs it
        raise RoadsyncError(
            "the MOT metrics need motmetrics: pip install 'roadsync[fuse]'"
        ) from None
    return motmetrics


def seen_vehicles(truth: Truth, cfg: MotConfig, cameras: list[str] | None = None) -> pd.DataFrame:
    """k (grid step), vehicle_id, east_m, north_m (truth's site ENU) of every vehicle at
    every step at which one of ``cameras`` (default: all) has a row of it."""
    parts = []
    for cid in cameras or list(truth.meta["cameras"]):
        ids = truth.camera_ids(cid)
        ids = ids[(ids["vehicle_id"] >= 0) & (ids["kind"] != "degenerate")]
        offset = float(truth.meta["cameras"][cid].get("clock_offset_s", 0.0))
        k = np.round((ids["timestamp"].to_numpy(float) - offset) / cfg.step_s).astype(np.int64)
        parts.append(pd.DataFrame({"k": k, "vehicle_id": ids["vehicle_id"].to_numpy(np.int64)}))
    seen = pd.concat(parts, ignore_index=True).drop_duplicates().reset_index(drop=True)
    en = truth.vehicle_at(seen["vehicle_id"].to_numpy(), seen["k"].to_numpy() * cfg.step_s)
    seen["east_m"], seen["north_m"] = en[:, 0], en[:, 1]
    return seen[np.isfinite(en).all(axis=1)].reset_index(drop=True)


def _near_pole(en: FloatArray, poles: FloatArray, max_dist_m: float) -> NDArray[np.bool_]:
    if len(en) == 0:
        return np.zeros(0, bool)
    return np.asarray(cdist(en, poles).min(axis=1) <= max_dist_m)


def _frame(
    gt: pd.DataFrame, hyp: pd.DataFrame, poles: FloatArray, cfg: MotConfig
) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
    """One step's scored truth ids, track ids and squared distances (NaN beyond the gate)."""
    g = gt[["east_m", "north_m"]].to_numpy(float)
    h = hyp[["east_m", "north_m"]].to_numpy(float)
    g_in = _near_pole(g, poles, cfg.max_dist_m)
    h_keep = _near_pole(h, poles, cfg.max_dist_m)
    if len(g) and len(h):
        d = cdist(g, h)
        r, c = linear_sum_assignment(np.where(d <= cfg.gate_m, d, 1e9))
        ok = d[r, c] <= cfg.gate_m
        h_keep[c[ok]] = g_in[r[ok]]  # a match decides: scored with its vehicle, or not
    g, h = g[g_in], h[h_keep]
    d2 = cdist(g, h, "sqeuclidean") if len(g) and len(h) else np.zeros((len(g), len(h)))
    d2[d2 > cfg.gate_m**2] = np.nan
    return (
        gt["vehicle_id"].to_numpy(np.int64)[g_in],
        hyp["track"].to_numpy(np.int64)[h_keep],
        d2,
    )


def mot_metrics(
    tracks: pd.DataFrame,
    truth: Truth,
    cfg: MotConfig | None = None,
    *,
    seen: pd.DataFrame | None = None,
) -> dict[str, float]:
    """MOTA, IDF1, ... and ``rmse_m`` of ``tracks`` (``timestamp`` on the site
    clock, an integer ``track`` id, ``lat``, ``lon``) against the truth vehicles ``seen``
    (default: :func:`seen_vehicles` of every camera)."""
    mm = _motmetrics()
    cfg = cfg or MotConfig()
    seen = seen_vehicles(truth, cfg) if seen is None else seen
    en = truth.plane.enu(tracks["lat"].to_numpy(float), tracks["lon"].to_numpy(float))
    hyp = pd.DataFrame(
        {
            "k": np.round(tracks["timestamp"].to_numpy(float) / cfg.step_s).astype(np.int64),
            "track": tracks["track"].to_numpy(np.int64),
            "east_m": np.asarray(en)[:, 0],
            "north_m": np.asarray(en)[:, 1],
        }
    )
    hyp = hyp[np.isfinite(hyp[["east_m", "north_m"]].to_numpy()).all(axis=1)]
    hyp = hyp.drop_duplicates(["k", "track"])
    poles = np.array([[c["east_m"], c["north_m"]] for c in truth.meta["cameras"].values()])
    acc = mm.MOTAccumulator(auto_id=False)
    gt_by, hyp_by = dict(tuple(seen.groupby("k"))), dict(tuple(hyp.groupby("k")))
    empty_g, empty_h = seen.iloc[:0], hyp.iloc[:0]
    for k in sorted(set(gt_by) | set(hyp_by)):
        o, t, d2 = _frame(gt_by.get(k, empty_g), hyp_by.get(k, empty_h), poles, cfg)
        if len(o) or len(t):
            acc.update(o, t, d2, frameid=int(k))
    summary = mm.metrics.create().compute(acc, metrics=list(METRICS), name="all")
    out = {m: float(summary[m].iloc[0]) for m in METRICS}
    ev = acc.mot_events
    d2 = ev.loc[ev["Type"].isin(["MATCH", "SWITCH"]), "D"].to_numpy(float)
    out["rmse_m"] = float(np.sqrt(np.mean(d2))) if len(d2) else float("nan")
    out["motp_m"] = float(np.mean(np.sqrt(d2))) if len(d2) else float("nan")
    out["gate_m"], out["max_dist_m"] = cfg.gate_m, cfg.max_dist_m
    return out
