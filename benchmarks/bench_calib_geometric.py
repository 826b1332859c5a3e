"""Geometric single-image calibration (vanishing points) against the shipped network, on
the three real TUMTraf frames and transformed copies of them.

Usage::

    .venv/bin/python benchmarks/bench_calib_geometric.py [--no-network] [--no-renders]

Writes benchmarks/results/calib_geometric.json: per frame the truth (from the frame's
calibration file and the LiDAR-to-base transform, :func:`roadsync.calib.reference.tumtraf_truth`),
each method's estimate and error, and the equivariance figures:

- ``rotate_+8`` / ``rotate_-8``: the image rotated by 8 degrees about its centre
  (cv2's sign: + is counter-clockwise, so roll should move by -8 / +8), then cut to the
  largest centred rectangle inside the rotated frame (no black corners), so the
  principal point stays at the centre: roll should move by exactly the rotation, pitch
  and focal should stay;
- ``crop_top`` / ``crop_bottom``: the top or bottom quarter cut off; the principal point
  is assumed at the new image's centre, so the horizon row at the centre column, in the
  original's pixels, should stay put (what is compared; pitch moves with the assumed
  principal point);
- ``zoom_2x``: the centre half (width and height) upscaled by 2: the focal should double
  (pitch and roll stay).

Targets (issue 13): pitch and roll within 2 deg of truth, vfov within 15 %; roll moves
by the rotation within 1.5 deg; focal ratio 2 within 15 % where determined. An estimate
refused as contested (``refused``: the fitted camera explains under half the line
support) counts as neither met nor wrong; ``zoom_2x`` also gives the pitch's move over
both sigmas. ``geometric_undistorted`` is a diagnostic (the frame undistorted with the
dataset's own lens first), not the method.

``geometric_lens``: the same frames and transforms with ``GeometricConfig(lens="estimate")``
(a one-parameter division-model lens estimated from the segments' vanishing points and
taken out first), with the lens estimate; ``lens_probe``: that estimate on the frame
undistorted with the dataset's lens, and on the frame with a known synthetic barrel
(OpenCV k1 = -0.1 at f = 1400 px, about the centre) added on top of its own lens.

``renders`` (skipped with ``--no-renders``): synthetic road scenes
(:func:`roadsync.calib.render.render_scene`, 960 x 600) of known pitch, roll and vfov seen
through no lens and through OpenCV k1 = -0.08 and -0.16, each estimated without and with
the lens estimate: errors per scene, the k1 recovered (the OpenCV k1 that moves the
image's points as the fitted division lens does, at the true focal) and medians per lens.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result
from roadsync.calib.geometric import GeometricConfig, _k1_equivalent, estimate_geometric
from roadsync.calib.reference import tumtraf_truth

ROOT = Path(__file__).resolve().parents[1]
TUMTRAF = ROOT.parent / "shared" / "data" / "tumtraf"
FRAMES = {
    "s110_camera_basler_south2_8mm.jpg": "s110_camera_basler_south2_8mm.json",
    "1651673053_741453105_s110_camera_basler_south2_8mm.jpg": "s110_camera_basler_south2_8mm.json",
    "1651673069_860530393_s110_camera_basler_south1_8mm.jpg": "s110_camera_basler_south1_8mm.json",
}


def rotate_inscribed(rgb: np.ndarray, angle_deg: float) -> np.ndarray:
    """Rotate about the centre (cv2 sign) and cut the largest centred rectangle of the
    same aspect inside the rotated frame."""
    h, w = rgb.shape[:2]
    m = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), angle_deg, 1.0)
    rot = cv2.warpAffine(rgb, m, (w, h), flags=cv2.INTER_LINEAR)
    c, s = abs(math.cos(math.radians(angle_deg))), abs(math.sin(math.radians(angle_deg)))
    k = min(w / (w * c + h * s), h / (w * s + h * c))
    cw, ch = int(w * k) // 2 * 2, int(h * k) // 2 * 2
    x0, y0 = (w - cw) // 2, (h - ch) // 2
    return np.ascontiguousarray(rot[y0 : y0 + ch, x0 : x0 + cw])


def transforms(rgb: np.ndarray) -> dict[str, tuple[np.ndarray, float]]:
    """name -> (image, row offset of the crop in the original's pixels)."""
    h, w = rgb.shape[:2]
    q = h // 4
    zoom = cv2.resize(
        rgb[h // 4 : h // 4 + h // 2, w // 4 : w // 4 + w // 2],
        (w, h),
        interpolation=cv2.INTER_CUBIC,
    )
    return {
        "rotate_+8": (rotate_inscribed(rgb, 8.0), 0.0),
        "rotate_-8": (rotate_inscribed(rgb, -8.0), 0.0),
        "crop_top": (np.ascontiguousarray(rgb[q:]), float(q)),
        "crop_bottom": (np.ascontiguousarray(rgb[: h - q]), 0.0),
        "zoom_2x": (np.ascontiguousarray(zoom), 0.0),
    }


LENS = GeometricConfig(lens="estimate")


def centre_horizon_row(est: Any, offset: float) -> float | None:
    """The image's own row of the horizon at its centre column (through the lens where
    one was estimated), plus the crop's offset."""
    if not hasattr(est, "image_row_of_horizon"):
        return None
    row = est.image_row_of_horizon(0.5 * est.width)
    return None if row is None else float(row) + offset


def summary(est: Any) -> dict[str, Any]:
    keys = (
        "pitch_deg",
        "roll_deg",
        "vfov_deg",
        "focal_px",
        "pitch_sigma_deg",
        "roll_sigma_deg",
        "vfov_sigma_deg",
        "focal_sigma_px",
        "focal_status",
        "status",
        "explained_share",
        "vertical_disagreement_deg",
    )
    out = {k: getattr(est, k, None) for k in keys}
    out = {k: round(v, 3) if isinstance(v, float) else v for k, v in out.items()}
    if getattr(est, "lens", None) is not None:
        out["lens"] = est.lens
    return out


def errors(est: Any, truth: dict[str, float]) -> dict[str, Any]:
    def diff(a: float | None, b: float) -> float | None:
        return None if a is None else round(a - b, 3)

    vfov = getattr(est, "vfov_deg", None)
    return {
        "pitch_deg": diff(est.pitch_deg, truth["pitch_deg"]),
        "roll_deg": diff(est.roll_deg, truth["roll_deg"]),
        "vfov_rel": None if vfov is None else round(vfov / truth["vfov_deg"] - 1.0, 4),
        "vfov_rel_vs_projection_K": None
        if vfov is None
        else round(vfov / truth["vfov_deg_projection"] - 1.0, 4),
    }


def equivariance(
    name: str, base: Any, est: Any, angle_or_offset: float, width: int
) -> dict[str, Any]:
    out: dict[str, Any] = {"estimate": summary(est)}
    if base.pitch_deg is None or est.pitch_deg is None:
        out["note"] = "no estimate"
        out["reason"] = getattr(est, "reason", "")
        out["refused"] = getattr(est, "status", "") == "failed"
        return out
    if name.startswith("rotate"):
        expected = -float(name.split("_")[1])  # cv2 + = counter-clockwise = roll down
        moved = est.roll_deg - base.roll_deg
        out.update(
            roll_moved_deg=round(moved, 3),
            expected_deg=expected,
            error_deg=round(moved - expected, 3),
            ok=abs(moved - expected) <= 1.5,
            pitch_moved_deg=round(est.pitch_deg - base.pitch_deg, 3),
        )
    elif name.startswith("crop"):
        before, after = centre_horizon_row(base, 0.0), centre_horizon_row(est, angle_or_offset)
        if before is not None and after is not None:
            out.update(
                horizon_row_before_px=round(before, 1),
                horizon_row_after_px=round(after, 1),
                moved_px=round(after - before, 1),
                moved_deg_at_focal=_deg(after - before, base.focal_used_px),
            )
            out["ok"] = abs(out["moved_deg_at_focal"]) <= 1.0
    else:
        out["pitch_moved_deg"] = round(est.pitch_deg - base.pitch_deg, 3)
        # the zoom keeps the pitch: its move against both sigmas (a wrong pitch with a
        # small sigma shows here even where the focal is undetermined)
        both = math.hypot(base.pitch_sigma_deg, est.pitch_sigma_deg)
        out["pitch_moved_over_sigma"] = round(out["pitch_moved_deg"] / both, 2)
        if base.focal_px is None or est.focal_px is None:
            out.update(note="focal undetermined", ok=None)
        else:
            ratio = est.focal_px / base.focal_px
            out.update(focal_ratio=round(ratio, 4), ok=abs(ratio / 2.0 - 1.0) <= 0.15)
    return out


def _deg(px: float, focal_px: float) -> float:
    return round(math.degrees(math.atan(px / focal_px)), 3)


def network_estimate(rgb: np.ndarray) -> Any:
    from roadsync.calib.infer import estimate_from_image

    return estimate_from_image(rgb)


def geometric_run(
    rgb: np.ndarray, truth: dict[str, float], config: GeometricConfig | None = None
) -> dict[str, Any]:
    """One frame and its transforms with one configuration of the geometric method."""
    t0 = time.perf_counter()
    base = estimate_geometric(rgb, config=config)
    out: dict[str, Any] = {
        "estimate": summary(base),
        "error": errors(base, truth),
        "reason": base.reason,
        "run_s": round(time.perf_counter() - t0, 3),
        "vanishing_points": base.vanishing_points,
    }
    out["within_targets"] = _within(out["error"])
    out["error_over_sigma"] = {
        k: round(out["error"][f"{k}_deg"] / getattr(base, f"{k}_sigma_deg"), 2)
        for k in ("pitch", "roll")
        if base.pitch_deg is not None
    }
    equi = {}
    for name, (img, offset) in transforms(rgb).items():
        t1 = time.perf_counter()
        est = estimate_geometric(img, config=config)
        entry = equivariance(name, base, est, offset, rgb.shape[1])
        entry["run_s"] = round(time.perf_counter() - t1, 3)
        equi[name] = entry
    return out | {"equivariance": equi}


def run_frame(image: Path, calib: Path, with_network: bool) -> dict[str, Any]:
    truth = tumtraf_truth(calib, TUMTRAF / "s110_lidar_ouster_south.json")
    rgb = np.ascontiguousarray(cv2.imread(str(image))[..., ::-1])
    geo = geometric_run(rgb, truth)
    row: dict[str, Any] = {
        "calibration": calib.name,
        "truth": {k: round(v, 3) for k, v in truth.items()},
        "geometric": {k: v for k, v in geo.items() if k != "equivariance"},
        "equivariance": geo["equivariance"],
    }
    row["geometric_undistorted"] = undistorted(rgb, calib, truth)
    row["geometric_lens"] = geometric_run(rgb, truth, LENS)
    row["lens_probe"] = lens_probe(rgb, calib)
    if with_network:
        t2 = time.perf_counter()
        net = network_estimate(rgb)
        row["network"] = {
            "estimate": summary(net),
            "error": errors(net, truth),
            "run_s": round(time.perf_counter() - t2, 3),
        }
        row["network"]["within_targets"] = _within(row["network"]["error"])
        rolls = {}
        for name, (img, _) in transforms(rgb).items():
            if name.startswith("rotate"):
                rolls[name] = round(network_estimate(img).roll_deg - net.roll_deg, 3)
        row["network"]["roll_moved_deg"] = rolls
    return row


def add_barrel(rgb: np.ndarray, k1: float, focal_px: float) -> np.ndarray:
    """The image seen once more through OpenCV's one-term radial lens ``k1`` about its
    centre (edges replicated where the lens looks beyond the frame)."""
    from roadsync.calib.render import _lens_map

    h, w = rgb.shape[:2]
    map_x, map_y, pad = _lens_map(k1, focal_px, w, h)
    return np.ascontiguousarray(
        cv2.remap(rgb, map_x - pad[0], map_y - pad[1], cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_REPLICATE)
    )  # fmt: skip


def lens_probe(rgb: np.ndarray, calib: Path) -> dict[str, Any]:
    """The lens estimate on the frame undistorted with the dataset's lens (a lens the
    segments still see there is one the dataset's model over- or under-corrects), and on
    the frame with a known barrel (k1 = -0.1 at f = 1400 px) added: the estimate should
    move by about -0.1."""
    cam = json.loads(calib.read_text(encoding="utf-8"))
    k = np.asarray(cam["intrinsic_camera_matrix"], float)
    und = cv2.undistort(rgb, k, np.asarray(cam["dist_coefficients"], float))
    pp = (float(k[0, 2]), float(k[1, 2]))
    out = {}
    for name, img, centre in (
        ("raw", rgb, None),
        ("undistorted_with_dataset_lens", und, pp),
        ("raw_plus_k1_-0.1", add_barrel(rgb, -0.1, 1400.0), None),
    ):
        est = estimate_geometric(img, principal_point_px=centre, config=LENS)
        lens = est.lens or {}
        out[name] = {
            "status": lens.get("status"),
            "k1_equivalent": lens.get("k1_equivalent"),
            "k1_equivalent_sigma": lens.get("k1_equivalent_sigma"),
            "corner_shift": lens.get("corner_shift_fitted"),
            "corner_shift_sigma": lens.get("corner_shift_sigma"),
        }
    return out


def run_renders(n_scenes: int = 16, size: tuple[int, int] = (960, 600)) -> dict[str, Any]:
    """Synthetic scenes through known lenses, estimated without and with the lens estimate."""
    from roadsync.calib.render import SceneParams, render_scene

    rng = np.random.default_rng(13)
    w, h = size
    rows = []
    for i in range(n_scenes):
        p = {
            "pitch_deg": float(rng.uniform(8, 30)),
            "roll_deg": float(rng.normal(0, 3)),
            "vfov_deg": float(rng.uniform(30, 50)),
            "height_m": float(rng.uniform(5, 15)),
            "road_angle_deg": float(rng.uniform(-60, 60)),
            "seed": int(rng.integers(2**31)),
        }
        f_s = h / 2 / math.tan(math.radians(p["vfov_deg"] / 2)) / max(w, h)
        for k1 in (0.0, -0.08, -0.16):
            img = render_scene(SceneParams(**p, k1=k1), w, h)
            row: dict[str, Any] = {"scene": i, "k1": k1, **{k: round(v, 3) for k, v in p.items()}}
            for label, cfg in (("pinhole", None), ("lens", LENS)):
                est = estimate_geometric(img, config=cfg)
                r: dict[str, Any] = {"status": est.status}
                if est.pitch_deg is not None:
                    r["pitch_err"] = round(est.pitch_deg - p["pitch_deg"], 3)
                    r["roll_err"] = round(est.roll_deg - p["roll_deg"], 3)
                    r["vfov_rel"] = (
                        None if est.vfov_deg is None else round(est.vfov_deg / p["vfov_deg"] - 1, 4)
                    )
                if est.lens is not None:
                    lam = est.lens.get("lambda_fitted")
                    r["lens_status"] = est.lens["status"]
                    if lam is not None:
                        sig = est.lens["lambda_sigma"]
                        k1s = [_k1_equivalent(v, f_s, w, h, (w / 2, h / 2))
                               for v in (lam, lam - sig, lam + sig)]  # fmt: skip
                        r["k1_recovered"] = round(k1s[0], 4)
                        r["k1_sigma"] = round(0.5 * abs(k1s[2] - k1s[1]), 4)
                row[label] = r
            rows.append(row)
    return {"scenes": rows, "summary": _render_summary(rows)}


def _render_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k1 in sorted({r["k1"] for r in rows}, reverse=True):
        sel = [r for r in rows if r["k1"] == k1]
        entry: dict[str, Any] = {"scenes": len(sel)}
        for label in ("pinhole", "lens"):
            ok = [r[label] for r in sel if "pitch_err" in r[label]]
            stats: dict[str, Any] = {"answered": len(ok)}
            for key in ("pitch_err", "roll_err", "vfov_rel"):
                v = np.abs([o[key] for o in ok if o.get(key) is not None])
                if len(v):
                    stats[f"{key}_median_abs"] = round(float(np.median(v)), 4)
                    stats[f"{key}_within_target"] = (
                        f"{int(np.sum(v <= (0.15 if key == 'vfov_rel' else 2.0)))} of {len(v)}"
                    )
            if label == "lens":
                k = [
                    r[label]["k1_recovered"]
                    for r in sel
                    if r[label].get("lens_status") == "estimated"
                ]
                stats["lens_estimated"] = len(k)
                if k:
                    stats["k1_recovered_median"] = round(float(np.median(k)), 4)
                    stats["k1_recovered_range"] = [round(min(k), 4), round(max(k), 4)]
            entry[label] = stats
        out[f"k1={k1}"] = entry
    return out


def undistorted(rgb: np.ndarray, calib: Path, truth: dict[str, float]) -> dict[str, Any]:
    """A diagnostic, not the method: the frame undistorted with the dataset's own lens
    (``dist_coefficients``, ``intrinsic_camera_matrix``; principal point from K), to see
    how much of the error the pinhole model's missing lens explains."""
    cam = json.loads(calib.read_text(encoding="utf-8"))
    k = np.asarray(cam["intrinsic_camera_matrix"], float)
    und = cv2.undistort(rgb, k, np.asarray(cam["dist_coefficients"], float))
    est = estimate_geometric(und, principal_point_px=(float(k[0, 2]), float(k[1, 2])))
    return {"estimate": summary(est), "error": errors(est, truth)}


def _within(err: dict[str, Any]) -> dict[str, bool | None]:
    return {
        "pitch_2deg": None if err["pitch_deg"] is None else abs(err["pitch_deg"]) <= 2.0,
        "roll_2deg": None if err["roll_deg"] is None else abs(err["roll_deg"]) <= 2.0,
        "vfov_15pct": None if err["vfov_rel"] is None else abs(err["vfov_rel"]) <= 0.15,
    }


def _targets(frames: dict[str, Any], key: str) -> dict[str, Any]:
    """Issue 13's targets met by one method (``geometric``: the default configuration,
    whose equivariance is kept at the frame's top level)."""
    equi = {n: (f["equivariance"] if key == "geometric" else f[key]["equivariance"])
            for n, f in frames.items()}  # fmt: skip
    checks = [e.get("ok") for eq in equi.values() for e in eq.values()]
    within = [v for f in frames.values() for v in f[key]["within_targets"].values()]
    return {
        "accuracy_met": f"{sum(v is True for v in within)} of {len(within)}",
        "equivariance_met": f"{sum(c is True for c in checks)} of {len(checks)} "
        f"({sum(c is None for c in checks)} undetermined or refused, "
        f"{sum(c is False for c in checks)} wrong)",
        "refused": [
            f"{name[:24]} {t}"
            for name, eq in equi.items()
            for t, e in eq.items()
            if e.get("refused")
        ],
        "explained_share": {
            f"{name[:24]} {t}": e["estimate"]["explained_share"]
            for name, eq in equi.items()
            for t, e in eq.items()
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-network", action="store_true", help="skip the shipped network")
    ap.add_argument("--no-renders", action="store_true", help="skip the synthetic lens renders")
    args = ap.parse_args()
    if not TUMTRAF.is_dir():
        print(f"skipped: {TUMTRAF} not found")
        return
    with_network = not args.no_network
    if with_network:
        import torch

        torch.set_num_threads(1)
    frames = {
        img: run_frame(TUMTRAF / img, TUMTRAF / cal, with_network) for img, cal in FRAMES.items()
    }
    result: dict[str, Any] = {
        "frames": frames,
        "targets": _targets(frames, "geometric"),
        "targets_lens": _targets(frames, "geometric_lens"),
        "notes": [
            "the 1651673053 and 1651673069 frames carry drawn labels (boxes, text, LiDAR "
            "points, tracks) from the dataset's visualisation; their lines are detected too",
            "truth vfov from intrinsic_camera_matrix (raw lens); vfov_rel_vs_projection_K "
            "compares with the projection's own K' (the undistorted image)",
            "the south2 calibration file serves both south2 frames (2022-03 and 2022-05)",
            "sigmas are 1-sigma: fit, bootstrap over segments, leave-one-direction-out; "
            "error_over_sigma shows they miss the systematic errors (lens distortion, drawn "
            "labels, road slope): the real errors are several sigmas",
            "hypotheses: the strongest (vertical, horizontal) pairs are fitted in turn and "
            "the first whose fitted vertical stays within 3 deg of its posts' own vertical "
            "point is kept (crop_top on south2: the first fit had bent the vertical 14 deg "
            "away from the posts, to a horizon tilted by two wrong horizontal points)",
            "refused (status failed, reason 'contested'): the fitted camera explains under "
            "half the line support of all vanishing points; on the labelled frames' zoom_2x "
            "the drawn overlays (2D boxes, label stems: exactly image-vertical and "
            "-horizontal lines) make a level-camera hypothesis while the road's own lines "
            "disagree; on their crop_top the best camera leaves most line families unexplained "
            "(south1: its posts' vertical point is not among the candidates once the top is "
            "cut); explained_share gives each margin (the base frames 0.66-0.86)",
            "pitch and roll sigmas include, in quadrature, the angle between the fitted "
            "vertical and the posts' own vertical point (vertical_disagreement_deg)",
            "target not met: south1 pitch (-2.06 deg); there the fitted vertical is 0.2 deg "
            "from the posts' own point and the focal within 1 %, so the posts and the horizon "
            "agree on the low pitch; the lens is part of the cause: undistorted with the "
            "dataset's own lens (geometric_undistorted, a diagnostic: the method assumes no "
            "lens) its pitch error is about half, while south2's grows",
            "geometric_lens (GeometricConfig(lens='estimate'), an option, not the default): "
            "the lens each frame's own segments tell is slight (OpenCV k1 about +0.01, -0.01, "
            "-0.03, 1-sigma about 0.01), far from the dataset's coefficients: undistorted "
            "with those the segments still see a lens, of the opposite sign (lens_probe), so "
            "the dataset's lens over-corrects these frames; a known barrel added on top "
            "(k1 -0.1) is recovered within about 0.02 (lens_probe raw_plus_k1_-0.1)",
            "lens status 'contradicted': the lens straightened the segments but the camera "
            "fitted through it explained more than 5 points of the line support less than "
            "the pinhole's (e.g. south2's zoom_2x: 23 % against 53 %); then no distortion is "
            "assumed",
        ],
    }
    if not args.no_renders:
        result["renders"] = run_renders()
    print(f"wrote {write_result('calib_geometric', result)}")


if __name__ == "__main__":
    main()
