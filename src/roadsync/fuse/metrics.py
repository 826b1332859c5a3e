"""Standard multi-object tracking metrics of vehicle tracks on the ground against a
generated scene's truth (``motmetrics``: CLEAR MOT and identity metrics).

Two truths can be scored (``MotConfig.truth``):

- ``"in_view"`` (the default): at each time step every simulated vehicle whose true
  footprint centre lies in some camera's view, i.e. projects, through the TRUE camera of
  the scene's truth (pose, lens, road plane; as it is at the scene's start), in front of
  the camera and inside its image, within ``max_dist_m`` of that camera's true pole (with
  ``view_dist_m`` given: within that of the camera and ``max_dist_m`` of some pole).
  This is independent of the detections: a vehicle in view that no camera detected (hidden
  behind another, lost by the tracker) is a miss. Occlusion is not modelled: a vehicle
  fully hidden behind another is still in view.
- ``"detected"``: every vehicle that some camera detects then (a row of it in a camera's
  file, from the truth's ``<cam>_ids.csv``; false positives and degenerate rows are not
  vehicles), within ``max_dist_m`` of a camera's true pole. This scores the fusion alone
  (what the cameras did not deliver cannot be missed), not the whole system.

In both, a track position matches a true vehicle within ``gate_m`` metres on the ground
(motmetrics' Hungarian matching, identity kept across steps). True vehicles outside the
scored set are left out, and so are track positions that match such a vehicle or that
lie farther than ``max_dist_m`` from every pole (neither hits nor false positives).
``rmse_m`` is the position RMSE of the matched pairs (within ``gate_m``, so it cannot
see an error larger than the gate); ``rmse_wide_m`` that of the pairs the Hungarian
algorithm makes per step within ``wide_gate_m`` (no identity kept), which can.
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
from roadsync.geometry.camera import PinholeCamera
from roadsync.sim.truth_eval import Truth, oracle_camera

__all__ = ["MotConfig", "in_view_vehicles", "mot_metrics", "seen_vehicles"]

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
    truth: str = "in_view"  # or "detected" (see the module's doc)
    wide_gate_m: float = 10.0  # the pairs of rmse_wide_m
    # "in_view": how far from the camera that views it a vehicle may be (None: max_dist_m)
    view_dist_m: float | None = None

    def __post_init__(self) -> None:
        if self.truth not in TRUTHS:
            raise ValueError(f"truth: expected one of {TRUTHS}, got {self.truth!r}")


TRUTHS = ("in_view", "detected")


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
    seen = seen[np.isfinite(en).all(axis=1)].reset_index(drop=True)
    seen["scored"] = _near_pole(en[np.isfinite(en).all(axis=1)], _poles(truth), cfg.max_dist_m)
    return seen


def _poles(truth: Truth, cameras: list[str] | None = None) -> FloatArray:
    cams = truth.meta["cameras"]
    return np.array([[cams[c]["east_m"], cams[c]["north_m"]] for c in cameras or list(cams)])


def _true_camera(truth: Truth, cid: str) -> PinholeCamera:
    """The camera ``cid`` of the truth in the truth's site frame."""
    c = truth.meta["cameras"][cid]
    return oracle_camera(truth, cid).pinhole().with_(east_m=c["east_m"], north_m=c["north_m"])


def in_view_vehicles(
    truth: Truth, cfg: MotConfig, cameras: list[str] | None = None
) -> pd.DataFrame:
    """k, vehicle_id, east_m, north_m and ``scored`` of every simulated vehicle at every
    grid step of its life within ``max_dist_m + gate_m`` of a camera's pole: ``scored``
    where its true footprint centre projects in front of one of the true ``cameras``
    (default: all), inside its image, within ``max_dist_m`` (``view_dist_m``) of it, and
    within ``max_dist_m`` of a pole. Those not scored are kept so that a track on them is
    left out rather than counted a false positive."""
    cams = cameras or list(truth.meta["cameras"])
    poles, site_poles = _poles(truth, cams), _poles(truth)
    view = cfg.max_dist_m if cfg.view_dist_m is None else cfg.view_dist_m
    parts = []
    for vid, g in truth.vehicles.groupby("vehicle_id"):
        t = g["timestamp"].to_numpy(float)
        k = np.arange(np.ceil(t[0] / cfg.step_s - 1e-6), np.floor(t[-1] / cfg.step_s + 1e-6) + 1)
        if len(k) == 0:
            continue
        tt = k * cfg.step_s
        up = g["up_m"].to_numpy(float) if "up_m" in g.columns else np.zeros(len(t))
        parts.append(
            pd.DataFrame(
                {
                    "k": k.astype(np.int64),
                    "vehicle_id": np.int64(vid),
                    "east_m": np.interp(tt, t, g["east_m"].to_numpy(float)),
                    "north_m": np.interp(tt, t, g["north_m"].to_numpy(float)),
                    "up_m": np.interp(tt, t, up),
                }
            )
        )
    cols = ["k", "vehicle_id", "east_m", "north_m", "scored"]
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
    v = pd.concat(parts, ignore_index=True)
    en = v[["east_m", "north_m"]].to_numpy(float)
    v = v[_near_pole(en, site_poles, cfg.max_dist_m + cfg.gate_m)].reset_index(drop=True)
    p = v[["east_m", "north_m", "up_m"]].to_numpy(float)
    scored = np.zeros(len(v), bool)
    for cid, pole in zip(cams, poles, strict=True):
        cam = _true_camera(truth, cid)
        uv = cam.project(p)
        inside = np.isfinite(uv).all(axis=1)
        inside &= (uv[:, 0] >= 0) & (uv[:, 0] <= cam.width)
        inside &= (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height)
        inside &= np.hypot(*(p[:, :2] - pole).T) <= view
        scored |= inside
    v["scored"] = scored & _near_pole(p[:, :2], site_poles, cfg.max_dist_m)
    return v[cols]


def _near_pole(en: FloatArray, poles: FloatArray, max_dist_m: float) -> NDArray[np.bool_]:
    if len(en) == 0:
        return np.zeros(0, bool)
    return np.asarray(cdist(en, poles).min(axis=1) <= max_dist_m)


def _frame(
    gt: pd.DataFrame, hyp: pd.DataFrame, poles: FloatArray, cfg: MotConfig
) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray]:
    """One step's scored truth ids, track ids, squared distances (NaN beyond the gate)
    and the squared distances of the step's pairs within the wide gate."""
    g = gt[["east_m", "north_m"]].to_numpy(float)
    h = hyp[["east_m", "north_m"]].to_numpy(float)
    g_in = (
        gt["scored"].to_numpy(bool)
        if "scored" in gt.columns
        else _near_pole(g, poles, cfg.max_dist_m)
    )
    h_keep = _near_pole(h, poles, cfg.max_dist_m)
    if len(g) and len(h):
        d = cdist(g, h)
        r, c = linear_sum_assignment(np.where(d <= cfg.gate_m, d, 1e9))
        ok = d[r, c] <= cfg.gate_m
        h_keep[c[ok]] = g_in[r[ok]]  # a match decides: scored with its vehicle, or not
    g, h = g[g_in], h[h_keep]
    d2 = cdist(g, h, "sqeuclidean") if len(g) and len(h) else np.zeros((len(g), len(h)))
    wide = np.zeros(0)
    if d2.size:
        r, c = linear_sum_assignment(np.where(d2 <= cfg.wide_gate_m**2, d2, 1e12))
        wide = d2[r, c][d2[r, c] <= cfg.wide_gate_m**2]
    d2[d2 > cfg.gate_m**2] = np.nan
    return (
        gt["vehicle_id"].to_numpy(np.int64)[g_in],
        hyp["track"].to_numpy(np.int64)[h_keep],
        d2,
        wide,
    )


def mot_metrics(
    tracks: pd.DataFrame,
    truth: Truth,
    cfg: MotConfig | None = None,
    *,
    seen: pd.DataFrame | None = None,
) -> dict[str, float]:
    """MOTA, IDF1, ..., ``rmse_m`` and ``rmse_wide_m`` of ``tracks`` (``timestamp`` on the
    site clock, an integer ``track`` id, ``lat``, ``lon``) against the truth vehicles
    ``seen`` (k, vehicle_id, east_m, north_m, and ``scored``, else: within ``max_dist_m``
    of a pole; default: ``cfg.truth``'s of every camera, :func:`in_view_vehicles` or
    :func:`seen_vehicles`)."""
    mm = _motmetrics()
    cfg = cfg or MotConfig()
    if seen is None:
        pick = in_view_vehicles if cfg.truth == "in_view" else seen_vehicles
        seen = pick(truth, cfg)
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
    poles = _poles(truth)
    acc = mm.MOTAccumulator(auto_id=False)
    gt_by, hyp_by = dict(tuple(seen.groupby("k"))), dict(tuple(hyp.groupby("k")))
    empty_g, empty_h = seen.iloc[:0], hyp.iloc[:0]
    wide: list[FloatArray] = []
    for k in sorted(set(gt_by) | set(hyp_by)):
        o, t, d2, w = _frame(gt_by.get(k, empty_g), hyp_by.get(k, empty_h), poles, cfg)
        wide.append(w)
        if len(o) or len(t):
            acc.update(o, t, d2, frameid=int(k))
    summary = mm.metrics.create().compute(acc, metrics=list(METRICS), name="all")
    out = {m: float(summary[m].iloc[0]) for m in METRICS}
    ev = acc.mot_events
    d2 = ev.loc[ev["Type"].isin(["MATCH", "SWITCH"]), "D"].to_numpy(float)
    out["rmse_m"] = float(np.sqrt(np.mean(d2))) if len(d2) else float("nan")
    out["motp_m"] = float(np.mean(np.sqrt(d2))) if len(d2) else float("nan")
    w2 = np.concatenate(wide) if wide else np.zeros(0)
    out["rmse_wide_m"] = float(np.sqrt(np.mean(w2))) if len(w2) else float("nan")
    out["num_pairs_wide"] = float(len(w2))
    out["gate_m"], out["max_dist_m"] = cfg.gate_m, cfg.max_dist_m
    out["wide_gate_m"] = cfg.wide_gate_m
    return out
