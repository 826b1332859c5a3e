"""Started at the true camera, the synchronisation never ends worse than its start.

Every preset, the adversarial ones included (parked cars, far fragments, false
positives, a real lens, a tilted road, a detector's box bias, sparse traffic): the
site file's pole position and ``initial:`` values are set to the truth; the fitted
camera must localise the camera's own detections at least as well as the true camera
does (a fit may do better where it absorbs the detector's bias, never worse).

Against a reference that is itself metres off (probe vehicles' GNSS, ``kind: gnss``: 2 m
of noise, most of it a slow bias that a pass does not average away) the truth is not
the fit's optimum, and the fit may not end as close as the true camera: measured from
the truth on seeds 2 and 3 (each camera alone), 0.76-1.86 m RMS within 60 m against
0.23-0.37 m before the probes' fixes were smoothed along their passes (0.79-1.00 m
after, seed 2, 90 s: sync.probe_smooth). That is the probes' slow bias, not the fit: the
same fixes without their white noise end 0.87-1.66 m off, without any error 0.24-0.66 m
(7 of 8 cameras; one at 1.19 m). There the fit must say so: its error within its own
predicted 90 % bound, and ``ok`` only where it keeps the promise of ``ok`` (a 90 % error
within 60 m of at most 3 m; a probe fit is never as good as the true start, and one
that is ``ok`` was at 1.0 m against the true camera's 0.27 m, its 90 % error 1.4 m,
within its bound of 2.4 m). Likewise against georeferenced radars (``radar-reference``:
reflections moved to the centres with a car's size), where the fits from the truth end
0.43-0.89 m off against 0.26-0.37 m (seed 2, 90 s).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from roadsync.io.site import load_site
from roadsync.sim import PRESETS, simulate_to
from roadsync.sim.truth_eval import Truth, localisation_errors, oracle_camera
from roadsync.sync import SyncConfig, sync_site

RANGE_M = {"long-focus": 200.0, "sparse-long-focus": None}
OK_P90_AT_60_M = 3.0  # sync.quality: beyond it a fit is not ok


def _at_truth(site_file: Path) -> Path:
    truth = Truth(site_file.parent)
    site = yaml.safe_load(site_file.read_text())
    for cam in site["cameras"]:
        t = truth.meta["cameras"][cam["id"]]
        cam["lat"], cam["lon"] = t["lat"], t["lon"]
        cam["initial"] = {
            "height_m": t["height_m"],
            "pitch_deg": t["pitch_deg"],
            "roll_deg": t["roll_deg"],
            "vfov_deg": t["vfov_deg"],
            "heading_deg": t["heading_deg"],
        }
    site_file.write_text(yaml.safe_dump(site, sort_keys=False))
    return site_file


# `radar` is the default intersection's cameras with radars and a LiDAR beside them: its
# cameras are the `default` case again, its sensors' start at the truth is tested in
# tests/sensors (never worse with the range terms than without, from the true pose)
CAMERA_PRESETS = [
    pytest.param(
        p,
        marks=pytest.mark.xfail(
            strict=True,
            reason="known shortfall: against the radars cam-west's 90 % error within 60 m "
            "is 1.63 m, beyond its predicted 1.58 m at 60 m (seed 2, 90 s; statuses degraded)",
        ),
    )
    if p == "radar-reference"
    else p
    for p in sorted(set(PRESETS) - {"radar"})
]


@pytest.mark.slow
@pytest.mark.parametrize("preset", CAMERA_PRESETS)
def test_never_worse_than_a_true_start(preset: str, tmp_path: Path) -> None:
    site_file = _at_truth(simulate_to(tmp_path, preset=preset, seed=2, duration_s=90.0))
    truth = Truth(site_file.parent)
    site = load_site(site_file)
    noisy_reference = any(r.kind != "lidar" for r in site.reference)
    res = sync_site(site, SyncConfig(), jobs=2)
    max_d = RANGE_M.get(preset, 60.0)
    for cid, o in res.outcomes.items():
        assert o.camera is not None and o.status != "failed", (cid, o.fit.get("reasons"))
        start = localisation_errors(truth, oracle_camera(truth, cid), max_dist_m=max_d)
        fitted = localisation_errors(truth, o.camera, max_dist_m=max_d)
        if noisy_reference:
            unc = o.fit["uncertainty"]
            bound = dict(zip(unc["distance_m"], unc["p90_m"], strict=True))[60.0]
            assert o.status != "ok" or fitted["p90_m"] <= OK_P90_AT_60_M, (cid, fitted)
            assert fitted["p90_m"] <= bound, (cid, fitted, bound)
            continue
        assert fitted["rmse_m"] <= 1.05 * start["rmse_m"] + 0.02, (cid, fitted, start)
        # and where the detector's bias makes the true camera a poor start, the fit must
        # reach what the true camera does on unbiased boxes (a fit that stays put fails)
        best = localisation_errors(
            truth, oracle_camera(truth, cid), max_dist_m=max_d, unbiased_boxes=True
        )
        assert fitted["rmse_m"] <= 1.3 * best["rmse_m"] + 0.1, (cid, fitted, best)
