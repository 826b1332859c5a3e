"""Error bands of roadsync's method on the other generated scene types (issue "Beyond the
paper"), fitted on an early window and evaluated on later detections."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import Truth, localisation_errors, oracle_camera
from roadsync.sync import SyncConfig, sync_site

FIT_S = 60.0


def _run(tmp: Path, preset: str, duration_s: float = 120.0) -> tuple[Truth, Any]:
    full = simulate_to(tmp / preset, preset=preset, seed=3, duration_s=duration_s)
    site = load_site(truncate_site(full.parent, tmp / f"{preset}-fit", FIT_S))
    return Truth(full.parent), sync_site(site, SyncConfig(), jobs=1)


def _check(truth: Truth, res: Any, max_dist_m: float, rmse_max: float) -> None:
    for cid, o in res.outcomes.items():
        assert o.status == "ok", (cid, o.fit.get("reasons"), o.fit.get("reason"))
        e = localisation_errors(truth, o.camera, t_min=FIT_S, max_dist_m=max_dist_m)
        orc = localisation_errors(
            truth, oracle_camera(truth, cid), t_min=FIT_S, max_dist_m=max_dist_m
        )
        assert e["n"] > 200
        assert e["rmse_m"] < rmse_max, cid
        assert e["rmse_m"] < 1.15 * orc["rmse_m"], cid
        # predicted 90 % bound covers about 90 % of the actual errors
        unc = o.fit["uncertainty"]
        bound = np.interp(e["distance_m"], unc["distance_m"], unc["p90_m"])
        assert 0.75 < float(np.mean(e["errors_m"] <= bound)) < 0.99, cid


def test_clock_offset_estimated(tmp_path: Path) -> None:
    truth, res = _run(tmp_path, "clock-offset")
    for cid, o in res.outcomes.items():
        true_dt = truth.meta["cameras"][cid]["clock_offset_s"]
        assert o.camera.time_offset_s == pytest.approx(true_dt, abs=0.03), cid
    assert truth.meta["cameras"]["cam-north"]["clock_offset_s"] == pytest.approx(0.3)
    _check(truth, res, 60.0, 1.0)


def test_highway_without_stopping_vehicles(tmp_path: Path) -> None:
    truth, res = _run(tmp_path, "highway")
    # Algorithm 1 has nothing to work with: no vehicle ever stands still
    assert all(o.fit["heading_algorithm1_deg"] is None for o in res.outcomes.values())
    _check(truth, res, 60.0, 1.0)


def test_long_focus_camera(tmp_path: Path) -> None:
    truth, res = _run(tmp_path, "long-focus")
    o = res.outcomes["cam-long"]
    assert o.camera.vfov_deg < 10.0
    # it looks 50-200 m down the road: measured within 200 m
    # 1 px of row is ~0.8 m of range at 180 m: the error there is mostly pixel noise
    _check(truth, res, 200.0, 1.5)


def test_rotated_intersection(tmp_path: Path) -> None:
    truth, res = _run(tmp_path, "rotated", duration_s=120.0)
    _check(truth, res, 60.0, 1.0)
