"""Accuracy of the single-image calibration network: held-out synthetic scenes and TUMTraf.

Usage::

    .venv-calib/bin/python benchmarks/bench_calib.py [--model PATH] [--n 300]

Writes benchmarks/results/calib.json. Held-out scenes use a seed (10_000+) that training
never draws (training uses seed 0 of one generator). The TUMTraf truth comes from the
calibration files (see :func:`tumtraf_truth`).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TUMTRAF = ROOT.parent / "shared" / "data" / "tumtraf"


def tumtraf_truth(folder: Path = TUMTRAF) -> dict[str, float]:
    """Pitch, roll (roadsync conventions) and vfov of the south2 camera from its calibration.

    The 3x4 ``projection_from_s110_lidar_ouster_south`` P = K' [R | t] is split by an RQ
    decomposition into intrinsics K' and the LiDAR-to-camera rotation R (its K' matches the
    file's ``optimal_intrinsic_camera_matrix``, not ``intrinsic_camera_matrix``). The camera
    rotation relative to the site base frame (z up) is R_base_to_cam = R @ R_lidar_to_base^T.
    Its third row is the optical axis in the base frame: pitch = asin(-axis_z). Roll is the
    angle of the camera's x axis about the optical axis, relative to the level right
    vector, as in roadsync.geometry.camera.rotation_enu_to_cam. vfov = 2 atan(h / (2 fy))
    with fy of ``intrinsic_camera_matrix`` (and, for reference, with fy of P's own K').
    """
    import scipy.linalg

    cam = json.loads((folder / "s110_camera_basler_south2_8mm.json").read_text())
    lidar = json.loads((folder / "s110_lidar_ouster_south.json").read_text())
    p = np.array(cam["projection_from_s110_lidar_ouster_south"])
    k_p, r = scipy.linalg.rq(p[:, :3])
    d = np.diag(np.sign(np.diag(k_p)))
    k_p, r = k_p @ d, d @ r
    k_p = k_p / k_p[2, 2]
    if np.linalg.det(r) < 0:
        r = -r
    r_l2b = np.array(lidar["transformation_matrix_s110_lidar_ouster_south_to_s110_base"])[:3, :3]
    u, _, vt = np.linalg.svd(r_l2b)
    r_b2c = r @ (u @ vt).T
    axis = r_b2c[2]
    pitch = math.asin(-axis[2])
    heading = math.atan2(axis[0], axis[1])
    right = np.array([math.cos(heading), -math.sin(heading), 0.0])
    level = np.array([math.sin(heading), math.cos(heading), 0.0])
    down_p = -math.sin(pitch) * level + math.cos(pitch) * np.array([0.0, 0.0, -1.0])
    roll = math.atan2(-float(r_b2c[0] @ down_p), float(r_b2c[0] @ right))
    h = float(cam["image_height"])
    fy = float(np.array(cam["intrinsic_camera_matrix"])[1][1])
    return {
        "pitch_deg": math.degrees(pitch),
        "roll_deg": math.degrees(roll),
        "vfov_deg": math.degrees(2 * math.atan(h / (2 * fy))),
        "vfov_deg_from_projection_K": math.degrees(2 * math.atan(h / (2 * k_p[1, 1]))),
        "heading_deg_base_frame": math.degrees(heading) % 360.0,
        "fy_px": fy,
    }


def _stats(err: np.ndarray) -> dict[str, float]:
    a = np.abs(err)
    return {
        "median_abs_deg": round(float(np.median(a)), 2),
        "p90_abs_deg": round(float(np.percentile(a, 90)), 2),
        "mean_signed_deg": round(float(np.mean(err)), 2),
    }


def synthetic_eval(model: object, n: int, seed: int = 10_000) -> dict[str, object]:
    """Errors on ``n`` held-out rendered scenes at a few image sizes and aspect ratios."""
    from roadsync.calib.infer import estimate_from_image
    from roadsync.calib.render import render_scene, sample_params

    rng = np.random.default_rng(seed)
    sizes = [(640, 480), (960, 540), (720, 480), (800, 500)]
    truth, pred = [], []
    for i in range(n):
        p = sample_params(rng)
        w, h = sizes[i % len(sizes)]
        est = estimate_from_image(render_scene(p, w, h), model)  # type: ignore[arg-type]
        truth.append([p.pitch_deg, p.roll_deg, p.vfov_deg])
        pred.append([est.pitch_deg, est.roll_deg, est.vfov_deg])
    t, e = np.array(truth), np.array(pred)
    inside = (np.abs(t[:, 0]) < 34.4) & (np.abs(t[:, 1]) < 34.4)
    prior = np.median(t, axis=0)  # a blind guess: the median truth, for comparison
    return {
        "n": n,
        "seed": seed,
        "image_sizes": sizes,
        "pitch": _stats(e[:, 0] - t[:, 0]),
        "roll": _stats(e[:, 1] - t[:, 1]),
        "vfov": _stats(e[:, 2] - t[:, 2]),
        "all_inside_bins": bool(inside.all()),
        "blind_guess_baseline": {
            "guess_deg": [round(float(x), 2) for x in prior],
            "pitch": _stats(prior[0] - t[:, 0]),
            "roll": _stats(prior[1] - t[:, 1]),
            "vfov": _stats(prior[2] - t[:, 2]),
        },
    }


def main() -> None:
    import torch

    from roadsync.calib.infer import default_model_path, estimate_from_image, load_model

    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=None)
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "calib.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_model(args.model)
    t0 = time.time()
    synth = synthetic_eval(model, args.n)
    synth_s = time.time() - t0
    result: dict[str, object] = {
        "benchmark": "calib",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": sys.version.split()[0],
            "torch": torch.__version__,
            "torch_threads": 1,
        },
        "command": "python benchmarks/bench_calib.py " + " ".join(sys.argv[1:]),
        "model": str(args.model or default_model_path().name),
        "model_meta": {k: v for k, v in model.meta.items() if k != "history"},
        "synthetic_held_out": synth,
        "synthetic_eval_s": round(synth_s, 1),
    }
    image = TUMTRAF / "s110_camera_basler_south2_8mm.jpg"
    if image.is_file():
        truth = tumtraf_truth()
        t1 = time.time()
        est = estimate_from_image(image, model)
        result["tumtraf_south2"] = {
            "truth": {k: round(v, 2) for k, v in truth.items()},
            "estimate": {
                "pitch_deg": round(est.pitch_deg, 2),
                "roll_deg": round(est.roll_deg, 2),
                "vfov_deg": round(est.vfov_deg, 2),
                "focal_px": round(est.focal_px, 1),
            },
            "error_deg": {
                "pitch": round(est.pitch_deg - truth["pitch_deg"], 2),
                "roll": round(est.roll_deg - truth["roll_deg"], 2),
                "vfov": round(est.vfov_deg - truth["vfov_deg"], 2),
            },
            "inference_s": round(time.time() - t1, 2),
            "note": "raw (distorted) frame; truth derived in bench_calib.tumtraf_truth",
        }
    else:
        result["tumtraf_south2"] = f"skipped: {image} not found"
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
