"""Accuracy on the real TUMTraf-I site (``shared/data/real/tumtraf-s110-1653330``).

Real vehicle positions, sizes and motion (the dataset's 3D labels, the LiDAR), real
camera geometry (non-square pixels, off-centre principal points, a road tilted about
1 degree); boxes are the cuboids projected through the real calibrations. The site's
first 70 % is synchronised, the later 30 % localised and compared with the true
footprint centres: RMSE within 60 m of the camera and over every range, per track too.
Run without the cameras' intrinsics (as an installer would) and with them (``intrinsics:``
from the dataset's calibration files, ``roadsync.io.tumtraf``), for both methods; and
with no ``initial:`` values at all (``no_initial_runs``).
Writes benchmarks/results/real.json.

    python benchmarks/bench_real.py
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from _common import write_result
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import load_site
from roadsync.io.tracks import read_camera_tracks
from roadsync.io.tumtraf import tumtraf_intrinsics
from roadsync.localize import localize_tracks
from roadsync.sync import SyncConfig, sync_site

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
REAL = SHARED / "real" / "tumtraf-s110-1653330"
CALIB = SHARED / "tumtraf"


def real_site(out: Path, with_intrinsics: bool) -> Path:
    """The real site's file with absolute paths, and the dataset's intrinsics if asked."""
    site = yaml.safe_load((REAL / "site" / "site.yaml").read_text())
    for ref in site["reference"]:
        ref["tracks"] = str(REAL / "site" / ref["tracks"])
    for cam in site["cameras"]:
        cam["tracks"] = str(REAL / "site" / cam["tracks"])
        if with_intrinsics:
            name = cam["id"].split("-", 1)[1]
            cam["intrinsics"] = tumtraf_intrinsics(CALIB / f"s110_camera_basler_{name}_8mm.json")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "site.yaml"
    path.write_text(yaml.safe_dump(site, sort_keys=False))
    return path


# the localiser's modes measured beside the default (smoothed, the kind's typical size)
MODES: dict[str, dict[str, Any]] = {
    "per_box": {"smooth": False},
    "causal": {"causal": True},
    # live: after the camera's own earlier rows (see later_window_errors), both ways
    "causal_after_earlier_rows": {"causal": True, "context": True},
    "smoothed_after_earlier_rows": {"context": True},
    "fitted_sizes": {"sizes": "fitted"},
    "car_sizes": {"sizes": "none"},
}


def later_window_errors(
    camera: Any, cam_id: str, *, context: bool = False, **options: Any
) -> dict[str, Any]:
    """Errors of the later window's boxes against their true footprint centres
    (localised by ``localize_tracks`` with ``options``: by default smoothed).
    ``context``: localised after the site's own earlier rows of that camera (their
    class column left out, as the later window has none), as a live localiser running
    since then would (a causal one knows each place's traffic only once it has seen it);
    only the later window's rows are scored."""
    truth = json.loads((REAL / "truth" / "truth.json").read_text())
    boxes = read_camera_tracks(REAL / "truth" / f"{cam_id}-test.csv")
    true = pd.read_csv(REAL / "truth" / f"{cam_id}-test-truth.csv", dtype={"track_id": str})
    rows = boxes.merge(true, on=["timestamp", "track_id"], suffixes=("", "_true"))
    if context:
        before = read_camera_tracks(REAL / "site" / f"{cam_id}.csv")
        before = before[boxes.columns.intersection(before.columns)]
        before = before[before["timestamp"] < rows["timestamp"].min()]
        both = pd.concat([before, rows[before.columns]], ignore_index=True)
        loc = localize_tracks(camera, both, **options).iloc[len(before) :]
        loc = loc.reset_index(drop=True)
    else:
        loc = localize_tracks(camera, rows, **options)
    plane = TangentPlane(*truth["origin"])
    est = plane.enu(loc["lat"].to_numpy(), loc["lon"].to_numpy())
    tru = plane.enu(rows["lat"].to_numpy(), rows["lon"].to_numpy())
    c = truth["cameras"][cam_id]
    dist = np.hypot(*(tru - plane.enu(c["lat"], c["lon"])).T)
    err = np.hypot(*(est - tru).T)
    ok = np.isfinite(err)
    rms = lambda e: float(np.sqrt(np.mean(e**2))) if len(e) else float("nan")  # noqa: E731
    b = rows[["x1", "y1", "x2", "y2"]].to_numpy(float)
    cut = (b[:, 0] <= 4) | (b[:, 1] <= 4) | (b[:, 2] >= 1916) | (b[:, 3] >= 1196)
    per_track = {
        str(t): {
            "rows": int(g.sum()),
            "rmse_m": rms(err[g & ok]),
            "distance_m": [float(dist[g].min()), float(dist[g].max())],
            "cut_by_border": float(cut[g].mean()),
        }
        for t in rows["track_id"].unique()
        for g in [(rows["track_id"] == t).to_numpy()]
    }
    sigma = loc["sigma_m"].to_numpy(float)
    return {
        "rmse_60_m": rms(err[ok & (dist <= 60.0)]),
        "rmse_all_m": rms(err[ok]),
        "within_sigma_m": float(np.mean(err[ok] <= sigma[ok])) if ok.any() else float("nan"),
        "rows": len(err),
        "not_localised": int((~ok).sum()),
        "per_track": per_track,
    }


def parameters(camera: Any, cam_id: str) -> dict[str, Any]:
    truth = json.loads((REAL / "truth" / "truth.json").read_text())["cameras"][cam_id]
    out = {}
    for key in ("height_m", "heading_deg", "pitch_deg", "roll_deg", "focal_px", "cx", "cy"):
        out[key] = {"fitted": float(getattr(camera, key)), "true": float(truth[key])}
    out["aspect"] = {"fitted": camera.aspect, "true": truth["fx"] / truth["fy"]}
    out["box_bias"] = list(camera.box_bias)
    return out


# one real frame of each camera (``image:``), for the geometric start values
FRAMES = {
    "cam-south1": "1651673069_860530393_s110_camera_basler_south1_8mm.jpg",
    "cam-south2": "s110_camera_basler_south2_8mm.jpg",
}


def no_initial_runs() -> list[dict[str, Any]]:
    """The site with no ``initial:`` values at all (roadsync's method, no intrinsics):
    from nothing; from nothing with Algorithm 1's heading trusted and no search verified
    (``narrow_search=False``, the code before); with each camera's real frame as
    ``image:``, the geometric start values (needs the [calib] extra's OpenCV); and with
    the site's (installer's) heading as the only ``initial:`` value, with and without the
    frames."""
    import importlib.util

    rows = []
    # (name, configuration, the real frames as image:, the site's heading kept)
    variants: list[tuple[str, SyncConfig, bool, bool]] = [
        ("nothing", SyncConfig(start_sources=()), False, False),
        (
            "nothing, searches not verified",
            SyncConfig(start_sources=(), narrow_search=False),
            False,
            False,
        ),
        ("the site's heading only", SyncConfig(start_sources=()), False, True),
    ]
    if importlib.util.find_spec("cv2") is not None:
        variants += [
            ("real frame (geometric)", SyncConfig(start_sources=("geometric",)), True, False),
            (
                "real frame (geometric), searches not verified",
                SyncConfig(start_sources=("geometric",), narrow_search=False),
                True,
                False,
            ),
            (
                "the site's heading only, real frame (geometric)",
                SyncConfig(start_sources=("geometric",)),
                True,
                True,
            ),
        ]
    with tempfile.TemporaryDirectory() as tmp:
        for k, (name, cfg, frames, heading) in enumerate(variants):
            path = real_site(Path(tmp) / f"variant-{k}", False)
            site_yaml = yaml.safe_load(path.read_text())
            for cam in site_yaml["cameras"]:
                initial = cam.pop("initial", {})
                if heading:
                    cam["initial"] = {"heading_deg": initial["heading_deg"]}
                if frames:
                    cam["image"] = str(CALIB / FRAMES[cam["id"]])
            path.write_text(yaml.safe_dump(site_yaml, sort_keys=False))
            t0 = time.perf_counter()
            res = sync_site(load_site(path), cfg, jobs=2)
            seconds = time.perf_counter() - t0
            for cid, o in res.outcomes.items():
                search = o.fit.get("search", {})
                row: dict[str, Any] = {
                    "camera": cid,
                    "start": name,
                    "status": o.status,
                    "reasons": o.fit.get("reasons") or [o.fit.get("reason")],
                    "heading_source": o.fit.get("heading_source"),
                    "heading_algorithm1_deg": o.fit.get("heading_algorithm1_deg"),
                    "search_evaluated": search.get("evaluated"),
                    "searches": search.get("searches"),
                    "start_values": {
                        k: o.fit.get("start", {}).get(k)
                        for k in ("pitch_deg", "roll_deg", "vfov_deg", "height_m")
                    },
                    "start_sources": o.fit.get("start", {}).get("source"),
                    "site_seconds": seconds,
                }
                if o.camera is not None:
                    lw = later_window_errors(o.camera, cid)
                    row["later_window"] = {k: v for k, v in lw.items() if k != "per_track"}
                    row["parameters"] = parameters(o.camera, cid)
                rows.append(row)
                print(
                    f"no initial, {name}: {cid} {o.status} "
                    f"{row.get('later_window', {}).get('rmse_60_m', float('nan')):.2f} m within "
                    f"60 m, {row['search_evaluated']} evaluations",
                    flush=True,
                )
    return rows


def main() -> None:
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for with_k in (False, True):
            site = load_site(real_site(Path(tmp) / f"k{int(with_k)}", with_k))
            for method in ("roadsync", "paper"):
                t0 = time.perf_counter()
                res = sync_site(site, SyncConfig(method=method), jobs=2)
                seconds = time.perf_counter() - t0
                for cid, o in res.outcomes.items():
                    row: dict[str, Any] = {
                        "camera": cid,
                        "intrinsics_given": with_k,
                        "method": method,
                        "status": o.status,
                        "reasons": o.fit.get("reasons") or [o.fit.get("reason")],
                        "matched_tracks": o.fit.get("matched_tracks"),
                        "site_seconds": seconds,
                    }
                    if o.camera is not None:
                        row["later_window"] = later_window_errors(o.camera, cid)
                        row["later_window_modes"] = {
                            name: {
                                k: v
                                for k, v in later_window_errors(o.camera, cid, **opts).items()
                                if k != "per_track"
                            }
                            for name, opts in MODES.items()
                        }
                        row["parameters"] = parameters(o.camera, cid)
                    runs.append(row)
                    lw = row.get("later_window", {})
                    print(
                        f"{cid:10s} intrinsics {with_k!s:5s} {method:8s} {o.status:8s} "
                        f"within 60 m {lw.get('rmse_60_m', float('nan')):.2f} m, "
                        f"all {lw.get('rmse_all_m', float('nan')):.2f} m; within 60 m "
                        + ", ".join(
                            f"{k} {v['rmse_60_m']:.2f}"
                            for k, v in row.get("later_window_modes", {}).items()
                        ),
                        flush=True,
                    )
    out = write_result("real", {"site": str(REAL), "runs": runs, "no_initial": no_initial_runs()})
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
