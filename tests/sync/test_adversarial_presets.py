"""Error bands on the scenes made as real trackers and cameras make them (issue 10).

``real-tracker``: parked cars, far fragments, id fragmentation, false positives, 0.5 %
degenerate rows, a real lens (fx != fy, off-centre principal point, barrel distortion),
a detector's box bias, a tilted road, a camera that sees beyond the LiDAR; here with the
LiDAR's ``alt_m``, so the road plane is estimated. ``sparse-long-focus``: a long lens on a
5-6 m pole, vehicles 40-250 m away, 10-15 of them in three minutes. Fitted on the first
part, evaluated on the later detections against the generator's truth.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from roadsync.demo import _pairs
from roadsync.io.site import load_site
from roadsync.sim.generate import simulate
from roadsync.sim.presets import preset
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import Truth, association_precision, localisation_errors, oracle_camera
from roadsync.sim.write import write_site
from roadsync.sync import SyncConfig, sync_site

FIT_S = 90.0


def _run(tmp: Path, name: str, seed: int, **changes: Any) -> tuple[Truth, Any]:
    config = preset(name, seed)
    config = replace(config, **{"duration_s": 150.0, **changes})
    full = write_site(simulate(config), tmp / "full").parent
    fit = truncate_site(full, tmp / "fit", FIT_S)
    return Truth(full), sync_site(load_site(fit), SyncConfig(), jobs=2)


@pytest.fixture(scope="module")
def real_tracker(tmp_path_factory: pytest.TempPathFactory) -> tuple[Truth, Any]:
    config = preset("real-tracker", 3)
    lidar = replace(config.lidar, report_alt_m=True)
    return _run(tmp_path_factory.mktemp("rt"), "real-tracker", 3, lidar=lidar)


@pytest.mark.slow
def test_real_tracker_error_bands(real_tracker: tuple[Truth, Any]) -> None:
    truth, res = real_tracker
    for cid, o in res.outcomes.items():
        assert o.camera is not None and o.status != "failed", (cid, o.fit.get("reasons"))
        e = localisation_errors(truth, o.camera, t_min=FIT_S)
        best = localisation_errors(
            truth, oracle_camera(truth, cid), t_min=FIT_S, unbiased_boxes=True
        )
        assert e["rmse_m"] <= 1.0, (cid, e["rmse_m"])
        assert e["rmse_m"] <= 1.25 * best["rmse_m"], (cid, e["rmse_m"], best["rmse_m"])
        assoc = association_precision(truth, cid, _pairs(o.diagnostics))
        assert assoc["precision"] >= 0.95, (cid, assoc)


@pytest.mark.slow
def test_road_plane_from_the_lidar_heights(real_tracker: tuple[Truth, Any]) -> None:
    truth, res = real_tracker
    true_slope = np.array(
        [truth.meta["config"]["road_slope_e"], truth.meta["config"]["road_slope_n"]]
    )
    assert np.hypot(*true_slope) > 0.015  # the preset's road is tilted 1-2 degrees
    for cid, o in res.outcomes.items():
        plane = o.fit["road_plane"]
        assert plane is not None, cid
        np.testing.assert_allclose([plane["slope_e"], plane["slope_n"]], true_slope, atol=0.003)
        cam = o.camera
        np.testing.assert_allclose([cam.road_slope_e, cam.road_slope_n], true_slope, atol=0.003)
        # pitch and roll are against the level, as the contract says: the true camera's
        t = truth.meta["cameras"][cid]
        assert abs(cam.pitch_deg - t["pitch_deg"]) < 1.5, cid


@pytest.mark.slow
def test_fragments_of_one_vehicle_count_once(real_tracker: tuple[Truth, Any]) -> None:
    _, res = real_tracker
    for cid, o in res.outcomes.items():
        pairs = o.diagnostics["pairs"]
        assert o.fit["matched_camera_tracks"] > o.fit["matched_tracks"], cid  # fragments exist
        assert o.fit["matched_tracks"] <= len(set(pairs.values())), cid


@pytest.mark.slow
def test_sparse_long_focus_error_band(tmp_path: Path) -> None:
    """Seed 2: nine LiDAR vehicles in the fitted 90 s, two of them parked. It failed (one
    matched vehicle, 69 m) while a parked car matched for the whole window outweighed
    the moving traffic in the choice of start; the README gives the figures of every
    seed measured, the 1.5 m target is not met on all of them."""
    truth, res = _run(tmp_path, "sparse-long-focus", 2, duration_s=180.0)
    o = res.outcomes["cam-long"]
    assert o.camera is not None and o.status != "failed", o.fit.get("reasons")
    e = localisation_errors(truth, o.camera, t_min=FIT_S, max_dist_m=None)
    assert e["rmse_m"] <= 1.6, e["rmse_m"]
    # the calibration against the best a camera can do, box by box (smoothing averages
    # the boxes' noise away, not the calibration's error)
    e = localisation_errors(truth, o.camera, t_min=FIT_S, max_dist_m=None, smooth=False)
    best = localisation_errors(
        truth,
        oracle_camera(truth, "cam-long"),
        t_min=FIT_S,
        max_dist_m=None,
        unbiased_boxes=True,
        smooth=False,
    )
    assert e["rmse_m"] <= 1.6 * best["rmse_m"], (e["rmse_m"], best["rmse_m"])
