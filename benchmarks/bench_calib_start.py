"""How much starting the synchronisation from the calibration network helps.

The default intersection (seed 0) three ways: the site file's rough initial values
("site"), no initial values at all ("nothing": defaults, Algorithm 1 and the coarse
search), and no initial values but one frame per camera (``image:``) so that pitch, roll
and vfov come from the shipped calibration network ("network"). The frames are rendered
by roadsync.calib.render from each camera's true pitch, roll, vfov and height (the same
synthetic domain the network was trained on; real frames are harder). Both methods;
errors against the generator's truth within 60 m. Needs the [calib] extra.

    python benchmarks/bench_calib_start.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import yaml

from _common import write_result
from roadsync.calib import estimate_from_image
from roadsync.calib.render import SceneParams, render_scene
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sim.truth_eval import Truth, localisation_errors
from roadsync.sync import SyncConfig, sync_site


def variants(site_file: Path, truth: Truth) -> dict[str, Path]:
    base = yaml.safe_load(site_file.read_text())
    out = {}
    for name in ("site", "nothing", "network"):
        site = yaml.safe_load(yaml.safe_dump(base))
        for cam in site["cameras"]:
            if name != "site":
                cam.pop("initial", None)
            if name == "network":
                t = truth.meta["cameras"][cam["id"]]
                img = render_scene(
                    SceneParams(
                        t["pitch_deg"], t["roll_deg"], t["vfov_deg"], t["height_m"], 0.0, 7
                    ),
                    cam["width"],
                    cam["height"],
                )
                path = site_file.parent / f"{cam['id']}.jpg"
                cv2.imwrite(str(path), img[..., ::-1])
                cam["image"] = path.name
        p = site_file.parent / f"site-{name}.yaml"
        p.write_text(yaml.safe_dump(site))
        out[name] = p
    return out


def main() -> None:
    rows: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        site_file = simulate_to(Path(tmp) / "scene", preset="default", seed=0)
        truth = Truth(site_file.parent)
        files = variants(site_file, truth)
        net = {}
        for cam in load_site(files["network"]).cameras:
            est = estimate_from_image(site_file.parent / str(cam.image))
            t = truth.meta["cameras"][cam.id]
            net[cam.id] = {
                "pitch_err_deg": est.pitch_deg - t["pitch_deg"],
                "roll_err_deg": est.roll_deg - t["roll_deg"],
                "vfov_err_deg": est.vfov_deg - t["vfov_deg"],
            }
        rows["network_estimates"] = net
        for name, path in files.items():
            for method in ("roadsync", "paper"):
                t0 = time.perf_counter()
                res = sync_site(load_site(path), SyncConfig(method=method), jobs=2)
                cams = {}
                for cid, o in res.outcomes.items():
                    row: dict[str, Any] = {"status": o.status}
                    if o.camera is not None:
                        row["truth_rmse_m"] = localisation_errors(truth, o.camera)["rmse_m"]
                        row["start_source"] = o.fit.get("start", {}).get("source")
                        row["starts_tried"] = o.fit.get("search", {}).get("starts_tried")
                    else:
                        row["reason"] = o.fit.get("reason")
                    cams[cid] = row
                rows[f"{name}/{method}"] = {"seconds": time.perf_counter() - t0, "cameras": cams}
                print(
                    name,
                    method,
                    {
                        c: (r["status"], round(r.get("truth_rmse_m", float("nan")), 2))
                        for c, r in cams.items()
                    },
                    flush=True,
                )
    print(f"wrote {write_result('calib_start', rows)}")


if __name__ == "__main__":
    main()
