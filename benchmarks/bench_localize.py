"""The localiser against ground truth (issue 12): per box, smoothed along the track, causal.

Every camera's tracks of a generated scene are localised with the TRUE camera (the
oracle: this measures the localiser, not the calibration; on presets with a detector
bias the boxes have that bias taken out, as bench_accuracy's oracle) three ways:

* ``per_box``:  ``localize_tracks(cam, tracks, smooth=False)``
* ``smoothed``: ``localize_tracks(cam, tracks)`` (``smooth=True``, the default)
* ``causal``:   ``localize_tracks(cam, tracks, smooth=True, causal=True)``

and, on the class-free preset, also with the FITTED camera of a real ``sync_site`` run
(fitted on the first ``--fit-s`` seconds, evaluated on the rest, the oracle beside it on
the same rows): the end-to-end result.

Per camera and mode (rows of vehicles only: no false positives, no degenerate rows):

* ``within_60m``: RMSE, median, p90 and n of the 2D footprint-centre error (true
  distance from the pole <= 60 m); speed RMSE and heading RMSE (wrapped) on the rows of
  moving vehicles (true speed > 1 m/s); sigma coverage (below);
* ``within_60m_after_warmup``: the same but sigma on the rows after the call's first
  ``WARMUP_S`` (40 s): a strictly causal localiser knows each place's traffic only once
  it has seen it, as a live one running all day does; ``causal_over_smoothed_60m`` and
  ``..._after_warmup`` the causal mode's RMSE over the smoothed one's on those rows;
* ``band_160_200m`` (long-focus presets): the same figures on 160-200 m (true distance);
* ``bands_m``: RMSE per 20 m of true distance;
* ``worst_track``: among tracks with >= 10 scored rows within 60 m, the one with the
  highest median error (its class, distance, share of rows standing / cut by the bottom
  edge), and how many tracks have a median above 1.5 m;
* ``by_class_rmse_60m``: RMSE within 60 m per true class;
* ``standing_cut_heavy``: rows of trucks, buses and trailers standing (true speed
  < 0.1 m/s) with their box on the image's bottom edge: count by class and their RMSE;
* sigma coverage, against the localiser's ``sigma_m``: ``radial_le_sigma`` (share of
  rows with 2D error <= sigma_m: 63 % for a Gaussian error if sigma_m is the RMS of the
  2D error, sqrt(sigma_e^2 + sigma_n^2); 39 % if it is one axis' sigma),
  ``axis_le_sigma_over_sqrt2`` (share of |error_e| and |error_n| <= sigma_m / sqrt 2:
  68 % if sigma_m is the 2D RMS), ``axis_le_sigma`` (share of |error_e|, |error_n| <=
  sigma_m: 68 % if sigma_m is one axis' sigma, 84 % if the 2D RMS) and ``z_rms``
  (sqrt(mean(error^2 / sigma_m^2)): 1 if sigma_m is the 2D RMS, sqrt 2 if per axis).

Modes and columns the installed localiser does not have are reported as null (before
issue 12's smoothing lands: ``localize_tracks(cam, tracks)`` is the per-box mode).
``acceptance`` lists issue 12's targets against the measured figures (the targets are
the issue's, not tuned here). Writes benchmarks/results/localize.json (``--quick``:
localize-quick.json, one seed and fewer scenes, for a fast check).

    python benchmarks/bench_localize.py [--quick] [--seeds 0 1 2] [--fit-s 90]
"""

from __future__ import annotations

import argparse
import functools
import inspect
import itertools
import math
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from _common import write_result
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import load_site
from roadsync.localize import localize_tracks
from roadsync.sim import simulate_to
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import (
    Truth,
    camera_truth_rows,
    localised_rows,
    oracle_camera,
    standing_cut_by_bottom,
)
from roadsync.sync import SyncConfig, sync_site

HEAVY = ("truck", "bus", "trailer")
LONG_FOCUS = ("long-focus", "sparse-long-focus")
# the scenes: class-free first (issue 12's scene), then the long lenses, then the
# earlier intersection presets
SCENES = (
    "class-free",
    "long-focus",
    "sparse-long-focus",
    "default",
    "rotated",
    "clock-offset",
    "real-tracker",
)
QUICK_SCENES = ("class-free", "long-focus", "default")
MODES: dict[str, dict[str, bool]] = {
    "per_box": {"smooth": False},
    "smoothed": {"smooth": True},
    "causal": {"smooth": True, "causal": True},
}
# the seconds of a call after which a causal localiser is judged as live (it has seen
# each place's traffic: a strictly causal lane knows nothing before)
WARMUP_S = 40.0
NEW_COLUMNS = ("speed_mps", "heading_deg", "length_m", "width_m", "height_m", "sigma_m")

Localizer = Callable[[CalibratedCamera, pd.DataFrame], pd.DataFrame]


def source() -> dict[str, Any]:
    """Which roadsync was measured: its path, the commit of its checkout and whether
    the localiser's files differ from that commit."""
    import roadsync

    where = Path(roadsync.__file__).resolve().parent
    out: dict[str, Any] = {"roadsync_path": str(where)}
    try:
        git = ["git", "-C", str(where)]
        out["commit"] = subprocess.run(
            [*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            [*git, "status", "--porcelain", "--", str(where / "localize")],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        out["localize_uncommitted_changes"] = bool(dirty)
    except (OSError, subprocess.CalledProcessError):
        out["commit"] = None
    return out


def _call(cam: CalibratedCamera, tracks: pd.DataFrame, kw: dict[str, bool]) -> pd.DataFrame:
    return localize_tracks(cam, tracks, **kw)  # type: ignore[arg-type]


def localizers() -> dict[str, Localizer | None]:
    """Each mode's call, or None where the installed localize_tracks has no such mode
    (before issue 12's smoothing: no keywords, and the plain call places each box)."""
    params = inspect.signature(localize_tracks).parameters
    if "smooth" not in params:
        return {"per_box": localize_tracks, "smoothed": None, "causal": None}
    out: dict[str, Localizer | None] = {}
    for mode, kw in MODES.items():
        if "causal" in kw and "causal" not in params:
            out[mode] = None
            continue
        out[mode] = functools.partial(_call, kw=kw)
    return out


def _rmse(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")


def _wrap_deg(d: np.ndarray) -> np.ndarray:
    return (d + 180.0) % 360.0 - 180.0


def _column(rows: pd.DataFrame, name: str) -> np.ndarray:
    if name not in rows.columns:
        return np.full(len(rows), np.nan)
    return pd.to_numeric(rows[name], errors="coerce").to_numpy(float)


def sigma_coverage(rows: pd.DataFrame) -> dict[str, Any]:
    """How the localiser's sigma_m covers the actual error (see the module)."""
    sigma = _column(rows, "sigma_m")
    ok = np.isfinite(sigma) & (sigma > 0)
    if not ok.any():
        return {"n": 0}
    s = sigma[ok]
    err = rows["error_m"].to_numpy(float)[ok]
    axes = np.abs(np.concatenate([rows["error_e_m"].to_numpy(float)[ok],
                                  rows["error_n_m"].to_numpy(float)[ok]]))  # fmt: skip
    s2 = np.concatenate([s, s])
    return {
        "n": int(ok.sum()),
        "radial_le_sigma": float(np.mean(err <= s)),
        "axis_le_sigma_over_sqrt2": float(np.mean(axes <= s2 / math.sqrt(2.0))),
        "axis_le_sigma": float(np.mean(axes <= s2)),
        "z_rms": float(np.sqrt(np.mean((err / s) ** 2))),
        "median_sigma_m": float(np.median(s)),
    }


def range_figures(rows: pd.DataFrame) -> dict[str, Any]:
    """Position, speed, heading and sigma figures on a set of scored rows."""
    err = rows["error_m"].to_numpy(float)
    if len(err) == 0:
        return {"n": 0}
    moving = rows["true_speed_mps"].to_numpy(float) > 1.0
    speed = _column(rows, "speed_mps")
    heading = _column(rows, "heading_deg")
    d_speed = speed[moving] - rows["true_speed_mps"].to_numpy(float)[moving]
    d_head = _wrap_deg(heading[moving] - rows["true_heading_deg"].to_numpy(float)[moving])
    fast = rows["true_speed_mps"].to_numpy(float)[moving] > 3.0
    a_head = np.abs(d_head[np.isfinite(d_head)])
    return {
        "n": len(err),
        "rmse_m": _rmse(err),
        "median_m": float(np.median(err)),
        "p90_m": float(np.quantile(err, 0.9)),
        "n_moving": int(moving.sum()),
        "speed_rmse_mps": _rmse(d_speed),
        "heading_rmse_deg": _rmse(d_head),
        "speed_rows": int(np.isfinite(d_speed).sum()),
        # where the heading's error comes from: a few flipped rows or all of them
        "heading_median_abs_deg": float(np.median(a_head)) if len(a_head) else float("nan"),
        "heading_share_over_90deg": float(np.mean(a_head > 90.0)) if len(a_head) else float("nan"),
        "heading_rmse_deg_over_3mps": _rmse(d_head[fast]),
        "speed_rmse_mps_over_3mps": _rmse(d_speed[fast]),
        "sigma": sigma_coverage(rows),
    }


def worst_track(rows: pd.DataFrame, image_height: int) -> dict[str, Any]:
    """The track (>= 10 scored rows within 60 m) with the highest median error."""
    g = rows.groupby("track_id")
    n = g.size()
    med = g["error_m"].median()[n >= 10]
    if med.empty:
        return {"tracks": 0}
    tid = med.idxmax()
    t = rows[rows["track_id"] == tid]
    cut = t["y2"].to_numpy(float) >= image_height - 0.5
    return {
        "tracks": len(med),
        "tracks_median_over_1_5m": int((med > 1.5).sum()),
        "track_id": str(tid),
        "median_m": float(med.max()),
        "n": len(t),
        "class": str(t["true_class"].mode().iloc[0]) if t["true_class"].notna().any() else None,
        "median_distance_m": float(t["distance_m"].median()),
        "share_standing": float(np.mean(t["true_speed_mps"].to_numpy(float) < 0.1)),
        "share_cut_by_bottom": float(np.mean(cut)),
    }


_POSITION_KEYS = ("n", "rmse_m", "median_m", "p90_m")


def _rounded(x: Any) -> Any:
    """Floats to 4 decimals (a results file a reader can open), recursively."""
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_rounded(v) for v in x]
    if isinstance(x, float | np.floating):
        return None if not np.isfinite(x) else round(float(x), 4)
    return x


def camera_figures(rows: pd.DataFrame, image_height: int, long_focus: bool) -> dict[str, Any]:
    """Every figure of one camera in one mode (see the module)."""
    scored = rows[rows["scored"].to_numpy(bool)]
    d = scored["distance_m"].to_numpy(float)
    near = scored[d <= 60.0]
    t = rows["timestamp"].to_numpy(float)
    warm = near["timestamp"].to_numpy(float) >= (t.min() if len(t) else 0.0) + WARMUP_S
    out: dict[str, Any] = {
        "within_60m": range_figures(near),
        # after the call's first WARMUP_S: a live (causal) localiser has seen the
        # traffic of each place by then, as one that runs all day has
        "within_60m_after_warmup": {
            k: v for k, v in range_figures(near[warm]).items() if k != "sigma"
        },
        "all": {k: v for k, v in range_figures(scored).items() if k in _POSITION_KEYS},
        "worst_track": worst_track(near, image_height),
        "by_class_rmse_60m": {
            str(k): _rmse(v.to_numpy(float)) for k, v in near.groupby("true_class")["error_m"]
        },
    }
    if long_focus:
        out["band_160_200m"] = range_figures(scored[(d >= 160.0) & (d <= 200.0)])
    edges = np.arange(0.0, max(20.0, float(np.nanmax(d)) if len(d) else 20.0) + 20.0, 20.0)
    bands = {}
    for lo, hi in itertools.pairwise(edges):
        sel = (d >= lo) & (d < hi)
        if sel.sum() >= 20:
            bands[f"{lo:.0f}-{hi:.0f}"] = _rmse(scored["error_m"].to_numpy(float)[sel])
    out["bands_m"] = bands
    cut = standing_cut_by_bottom(scored, image_height) & scored["true_class"].isin(HEAVY)
    out["standing_cut_heavy"] = {
        "rows": int(cut.sum()),
        "by_class": {str(k): int(v) for k, v in scored[cut]["true_class"].value_counts().items()},
        "vehicles": int(scored[cut]["vehicle_id"].nunique()),
        "rmse_m": _rmse(scored["error_m"].to_numpy(float)[cut]),
    }
    return out


def evaluate_camera(
    truth: Truth,
    camera: CalibratedCamera,
    modes: dict[str, Localizer | None],
    long_focus: bool,
    *,
    t_min: float | None = None,
    unbiased_boxes: bool = False,
) -> dict[str, Any]:
    """One camera, every mode: figures, seconds, columns, causal/smoothed and
    smoothed/per-box ratios."""
    height = int(truth.meta["cameras"][camera.id]["height"])
    rows = camera_truth_rows(truth, camera.id, t_min=t_min, unbiased_boxes=unbiased_boxes)
    cut = standing_cut_by_bottom(rows, height)
    out: dict[str, Any] = {
        "rows": len(rows),
        "standing_cut_rows_by_class": {
            str(k): int(v) for k, v in rows[cut]["true_class"].value_counts().items()
        },
    }
    for mode, fn in modes.items():
        if fn is None:
            out[mode] = None
            continue
        t0 = time.perf_counter()
        loc = localised_rows(truth, camera, localize=fn, rows=rows)
        seconds = time.perf_counter() - t0
        fig = camera_figures(loc, height, long_focus)
        fig["seconds"] = seconds
        fig["columns_missing"] = [c for c in NEW_COLUMNS if c not in loc.columns]
        out[mode] = fig

    def ratio(a: str, b: str, key: str) -> float:
        fa, fb = out.get(a), out.get(b)
        if not fa or not fb or key not in fa:
            return float("nan")
        return float(fa[key].get("rmse_m", np.nan) / fb[key].get("rmse_m", np.nan))

    out["causal_over_smoothed_60m"] = ratio("causal", "smoothed", "within_60m")
    out["causal_over_smoothed_60m_after_warmup"] = ratio(
        "causal", "smoothed", "within_60m_after_warmup"
    )
    out["smoothed_over_per_box_60m"] = ratio("smoothed", "per_box", "within_60m")
    if long_focus:
        out["causal_over_smoothed_160_200m"] = ratio("causal", "smoothed", "band_160_200m")
        out["smoothed_over_per_box_160_200m"] = ratio("smoothed", "per_box", "band_160_200m")
    return out


def oracle_scene(preset: str, seed: int, work: Path, modes: dict[str, Localizer | None]) -> dict:
    t0 = time.perf_counter()
    site = simulate_to(work / f"{preset}-{seed}", preset=preset, seed=seed)
    gen_s = time.perf_counter() - t0
    truth = Truth(site.parent)
    row: dict[str, Any] = {"preset": preset, "seed": seed, "generate_s": gen_s, "cameras": {}}
    for cid in truth.meta["cameras"]:
        row["cameras"][cid] = evaluate_camera(
            truth, oracle_camera(truth, cid), modes, preset in LONG_FOCUS, unbiased_boxes=True
        )
    return row


def fitted_scene(
    preset: str, seed: int, fit_s: float, work: Path, modes: dict[str, Localizer | None]
) -> dict[str, Any]:
    """sync_site on the first fit_s seconds, then every mode with the fitted camera (and
    the oracle beside it) on the later rows."""
    full = simulate_to(work / f"fit-{preset}-{seed}", preset=preset, seed=seed)
    truth = Truth(full.parent)
    fit_site = load_site(truncate_site(full.parent, work / f"fit-{preset}-{seed}-fit", fit_s))
    t0 = time.perf_counter()
    res = sync_site(fit_site, SyncConfig(method="roadsync"), jobs=2)
    row: dict[str, Any] = {
        "preset": preset,
        "seed": seed,
        "fit_window_s": fit_s,
        "sync_s": time.perf_counter() - t0,
        "cameras": {},
    }
    for cid, o in res.outcomes.items():
        cam: dict[str, Any] = {"status": o.status}
        if o.camera is None:
            cam["reason"] = o.fit.get("reason")
        else:
            cam["fitted"] = evaluate_camera(truth, o.camera, modes, False, t_min=fit_s)
            cam["oracle"] = evaluate_camera(
                truth, oracle_camera(truth, cid), modes, False, t_min=fit_s, unbiased_boxes=True
            )
        row["cameras"][cid] = cam
    return row


def _get(d: Any, *keys: str) -> float:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return float("nan")
        d = d[k]
    return float(d) if d is not None else float("nan")


def _per_camera(cams: list[tuple[str, int, str, dict[str, Any]]], *keys: str) -> dict[str, float]:
    return {f"{p}/{s}/{cid}": _get(c, *keys) for p, s, cid, c in cams}


def _span(values: dict[str, float]) -> dict[str, Any] | None:
    v = np.array([x for x in values.values() if np.isfinite(x)], float)
    if not len(v):
        return None
    return {"min": float(v.min()), "max": float(v.max()), "cameras": len(v)}


def acceptance(scenes: list[dict[str, Any]]) -> dict[str, Any]:
    """Issue 12's targets against the oracle figures (smoothed mode unless named): the
    span over the cameras and each camera's figure."""
    cams = [(s["preset"], s["seed"], cid, c) for s in scenes for cid, c in s["cameras"].items()]
    cf = [x for x in cams if x[0] == "class-free"]
    lf = [x for x in cams if x[0] in LONG_FOCUS]
    checks = {
        "class_free_rmse_60m_le_1_0_m": (cf, ("smoothed", "within_60m", "rmse_m")),
        "class_free_worst_track_median_le_1_5_m": (cf, ("smoothed", "worst_track", "median_m")),
        "long_focus_160_200m_smoothed_over_per_box_le_0_70": (
            lf,
            ("smoothed_over_per_box_160_200m",),
        ),
        "speed_rmse_60m_le_0_5_mps": (cams, ("smoothed", "within_60m", "speed_rmse_mps")),
        "heading_rmse_60m_le_3_deg": (cams, ("smoothed", "within_60m", "heading_rmse_deg")),
        "sigma_radial_coverage_60m_in_0_60_0_75": (
            cams,
            ("smoothed", "within_60m", "sigma", "radial_le_sigma"),
        ),
        "causal_over_smoothed_60m_le_1_2": (cams, ("causal_over_smoothed_60m",)),
        "causal_over_smoothed_60m_after_warmup_le_1_2": (
            cams,
            ("causal_over_smoothed_60m_after_warmup",),
        ),
    }
    out: dict[str, Any] = {}
    for name, (subset, keys) in checks.items():
        per = _per_camera(subset, *keys)
        out[name] = {"span": _span(per), "per_camera": per}
    return out


def _fmt(x: float, digits: int) -> str:
    return f"{x:.{digits}f}"


def _line(tag: str, c: dict[str, Any]) -> str:
    parts = [f"{tag:34s}"]
    for mode in MODES:
        f = c.get(mode)
        if not f:
            parts.append(f"{mode} -")
            continue
        s = f"{mode} {_fmt(_get(f, 'within_60m', 'rmse_m'), 3)} m"
        s += f" worst {_fmt(_get(f, 'worst_track', 'median_m'), 2)}"
        if "band_160_200m" in f:
            s += f" 160-200 {_fmt(_get(f, 'band_160_200m', 'rmse_m'), 2)}"
        s += f" v {_fmt(_get(f, 'within_60m', 'speed_rmse_mps'), 2)}"
        s += f" h {_fmt(_get(f, 'within_60m', 'heading_rmse_deg'), 1)}"
        s += f" cov {_fmt(_get(f, 'within_60m', 'sigma', 'radial_le_sigma'), 2)}"
        parts.append(s)
    return " | ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed, fewer scenes")
    ap.add_argument("--seeds", type=int, nargs="+", default=None)
    ap.add_argument("--scenes", nargs="+", default=None)
    ap.add_argument("--fit-s", type=float, default=90.0)
    ap.add_argument("--no-fit", action="store_true", help="skip the fitted-camera runs")
    args = ap.parse_args()
    seeds = args.seeds or ([0] if args.quick else [0, 1, 2])
    scenes = args.scenes or list(QUICK_SCENES if args.quick else SCENES)
    modes = localizers()
    print("modes:", {k: v is not None for k, v in modes.items()}, flush=True)
    oracle_rows, fitted_rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in scenes:
            for seed in seeds:
                row = oracle_scene(preset, seed, Path(tmp), modes)
                oracle_rows.append(row)
                for cid, c in row["cameras"].items():
                    print(_line(f"{preset} {seed} {cid}", c), flush=True)
        if not args.no_fit and "class-free" in scenes:
            for seed in seeds:
                row = fitted_scene("class-free", seed, args.fit_s, Path(tmp), modes)
                fitted_rows.append(row)
                for cid, c in row["cameras"].items():
                    if "fitted" in c:
                        print(_line(f"fitted {seed} {cid} {c['status']}", c["fitted"]), flush=True)
                        print(_line("  oracle same rows", c["oracle"]), flush=True)
                    else:
                        print(f"fitted {seed} {cid} {c['status']}: {c.get('reason')}")
    data = {
        "modes_available": {k: v is not None for k, v in modes.items()},
        "localize_tracks_signature": str(inspect.signature(localize_tracks)),
        "source": source(),
        "seeds": seeds,
        "oracle": oracle_rows,
        "fitted": fitted_rows,
        "acceptance": acceptance(oracle_rows),
    }
    out = write_result("localize-quick" if args.quick else "localize", _rounded(data))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
