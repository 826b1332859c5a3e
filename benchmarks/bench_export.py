"""Exports and imports (issue 16, items 1 and 2).

Exports: a generated site (``real-tracker`` preset: lens distortion, fx != fy, an
off-centre principal point, a tilted road; 60 s, seed 0) and the real-geometry TUMTraf-I
site (``shared/data/real/tumtraf-s110-1653330``) are synchronised, then exported in every
format, in an ENU and a UTM map frame, read back and checked (``roadsync.export.
roundtrip``): per format the largest |R^T R - I|, |det R - 1| and the largest difference
in pixels between roadsync's projection of the site's points (the matched reference
vehicles' footprints and roofs, a road grid) and the exported numbers' (OpenCV's model,
through ``cv2.projectPoints`` where OpenCV is installed: ``projector``). OpenLABEL in
both pose conventions (``tumtraf``, the default, and ``standard``).

Import: 42 s of the real site's labels written in the TUMTraf dataset's format (one
OpenLABEL file per LiDAR frame, cuboids in the south LiDAR's frame: see
tests/importers/tumtraf_frames.py; the one real label frame on disk is too little to
synchronise; the sequence comes from the derived real-geometry site, not from the
dataset's own label files), imported with the real calibration files, synchronised from
the truth rounded, from no start and from a wrong start (heading 20 degrees, height 1 m
off); each camera's status
and its difference from the dataset's calibration (ground points within 60 m: RMS, pose).
Writes benchmarks/results/export.json.

    python benchmarks/bench_export.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import write_result
from bench_real import real_site
from roadsync.export import FORMATS, export_site, load_export_site
from roadsync.importers.evaluate import compare_to_truth
from roadsync.importers.tumtraf import import_tumtraf
from roadsync.io import read_cameras_json
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sync import SyncConfig, sync_site, write_outputs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "importers"))
from tumtraf_frames import TUMTRAF, offset_start, write_frames

EXT = {"openlabel": ".json", "opencv-yaml": ".yaml", "geojson": ".geojson"}


def _sync(site_file: Path, out: Path) -> dict[str, Any]:
    t = time.perf_counter()
    site = load_site(site_file)
    result = sync_site(site, SyncConfig(method="roadsync"), jobs=2)
    result.extra["inputs"] = {k: str(v) for k, v in site.input_paths().items()}  # as the CLI
    write_outputs(result, out, site_file=site_file)
    return {
        "sync_s": round(time.perf_counter() - t, 2),
        "status": {k: o.status for k, o in result.outcomes.items()},
    }


def _exports(folder: Path, tmp: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for frame in ("enu", "utm"):
        site = load_export_site(folder, frame)
        for fmt, conv in [(f, "tumtraf") for f in FORMATS] + [("openlabel", "standard")]:
            name = fmt if conv == "tumtraf" else f"{fmt}-{conv}"
            check = export_site(
                site, fmt, tmp / f"{frame}-{name}{EXT.get(fmt, '')}", convention=conv
            )
            if fmt == "geojson":
                out[f"{fmt}/{frame}"] = check
                continue
            out[f"{name}/{frame}"] = {
                "projector": check["projector"],
                "max_RtR_minus_I": check["max_RtR_minus_I"],
                "max_det_error": check["max_det_error"],
                "max_reprojection_px": check["max_reprojection_px"],
                "max_reprojection_road_px": check["max_reprojection_road_px"],
                "max_reprojection_above_road_px": check["max_reprojection_above_road_px"],
                "points": sum(c["points"] for c in check["cameras"].values()),
                "cameras": len(check["cameras"]),
            }
    return out


def main() -> None:
    results: dict[str, Any] = {"exports": {}, "import": {}}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        sim = simulate_to(tmp / "sim", preset="real-tracker", seed=0, duration_s=60.0)
        results["exports"]["simulated real-tracker"] = {
            **_sync(sim, tmp / "sim-out"),
            **_exports(tmp / "sim-out", tmp / "x1"),
        }
        real = real_site(tmp / "real", with_intrinsics=False)
        results["exports"]["real TUMTraf-I geometry"] = {
            **_sync(real, tmp / "real-out"),
            **_exports(tmp / "real-out", tmp / "x2"),
        }
        calibs = [str(TUMTRAF / f"s110_camera_basler_{c}_8mm.json") for c in ("south1", "south2")]
        t = time.perf_counter()
        files = write_frames(tmp / "frames", t_max=42.0)
        write_s = time.perf_counter() - t
        runs = {
            "intrinsics, rounded initial": {"intrinsics": True, "initial": "rounded"},
            "no intrinsics, rounded initial": {"intrinsics": False, "initial": "rounded"},
            "intrinsics, no initial": {"intrinsics": True, "initial": "none"},
            "intrinsics, off start (heading +20 deg, height +1 m)": {
                "intrinsics": True,
                "initial": "off",
            },
        }
        for name, opts in runs.items():
            t = time.perf_counter()
            off = opts["initial"] == "off"
            site = import_tumtraf(
                [str(tmp / "frames")],
                tmp / f"site-{len(results['import'])}",
                calibs,
                intrinsics=bool(opts["intrinsics"]),
                initial="none" if off else str(opts["initial"]),
            )
            if off:
                offset_start(site, heading_deg=20.0, height_m=1.0)
            import_s = time.perf_counter() - t
            truth = read_cameras_json(site / "truth" / "cameras.json")
            t = time.perf_counter()
            result = sync_site(load_site(site / "site.yaml"), SyncConfig(method="roadsync"), jobs=2)
            cams = {}
            for cid, o in result.outcomes.items():
                row: dict[str, Any] = {
                    "status": o.status,
                    "matched_tracks": o.fit.get("matched_tracks"),
                }
                if o.camera is not None:
                    row.update(compare_to_truth(o.camera, truth[cid]))
                else:
                    row["reasons"] = o.fit.get("reasons")
                cams[cid] = row
            results["import"][name] = {
                "frames": len(files),
                "import_s": round(import_s, 2),
                "sync_s": round(time.perf_counter() - t, 2),
                "cameras": cams,
            }
        results["import_write_frames_s"] = round(write_s, 2)
    print(write_result("export", results))


if __name__ == "__main__":
    main()
