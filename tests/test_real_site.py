"""The real TUMTraf-I site (shared/data/real/): real vehicles, real camera geometry.

Synchronised on its first 70 %, localised on the later 30 %, against the true footprint
centres; without the cameras' intrinsics (as an installer would run it) and with them
(from the dataset's calibration files).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from roadsync.io.site import load_site
from roadsync.io.tumtraf import decompose_projection, tumtraf_intrinsics
from roadsync.sync import SyncConfig, sync_site

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_real import CALIB, REAL, later_window_errors, real_site  # noqa: E402

pytestmark = pytest.mark.skipif(
    not (REAL / "site" / "site.yaml").is_file(), reason=f"real data not found at {REAL}"
)


@pytest.fixture(scope="module", params=[False, True], ids=["no-intrinsics", "intrinsics"])
def synced(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    site = load_site(real_site(tmp_path_factory.mktemp("real"), request.param))
    return sync_site(site, SyncConfig(), jobs=2)


def test_intrinsics_from_the_dataset_match_its_truth() -> None:
    truth = json.loads((REAL / "truth" / "truth.json").read_text())["cameras"]
    for cam in ("south1", "south2"):
        k = tumtraf_intrinsics(CALIB / f"s110_camera_basler_{cam}_8mm.json")
        t = truth[f"cam-{cam}"]
        for key in ("fx", "fy", "cx", "cy"):
            assert k[key] == pytest.approx(t[key], rel=1e-6)
    p = np.hstack([np.diag([1300.0, 1320.0, 1.0]) @ np.eye(3), np.ones((3, 1))])
    k, r = decompose_projection(3.0 * p)
    np.testing.assert_allclose(k, np.diag([1300.0, 1320.0, 1.0]), atol=1e-9)
    np.testing.assert_allclose(r, np.eye(3), atol=1e-12)


def test_both_cameras_synchronised(synced: Any) -> None:
    """cam-south2 sees 20 vehicles: ok. cam-south1 sees 9 with the LiDAR for more than a
    moment (two more tracks of its 42 s last 0.2 s): ok, or degraded for exactly that
    reason (fewer than 10 matched vehicles), never failed."""
    south2 = synced.outcomes["cam-south2"]
    assert south2.status == "ok", south2.fit["reasons"]
    south1 = synced.outcomes["cam-south1"]
    assert south1.status != "failed", south1.fit.get("reason")
    assert south1.fit["matched_tracks"] >= 9
    for reason in south1.fit["reasons"]:
        assert "matched vehicles" in reason


def test_south2_within_the_acceptance_band(synced: Any) -> None:
    e = later_window_errors(synced.outcomes["cam-south2"].camera, "cam-south2")
    assert e["rmse_60_m"] <= 0.8
    assert e["rmse_all_m"] <= 1.0
    # and every vehicle on its own (a van judged a truck at its track's straight axis was
    # 1.9 m off while the camera stayed within 0.82 m)
    worst = max(t["rmse_m"] for t in e["per_track"].values() if t["rows"] >= 10)
    assert worst <= 1.2


def test_south1_vehicles_in_view(synced: Any) -> None:
    """cam-south1's later window holds two standing heavy vehicles (a tractor, a
    trailer) that the image border cuts for their whole stay, without a class: they
    are 1.5 and 3.3 m off (README); the vehicle in view is within the band."""
    e = later_window_errors(synced.outcomes["cam-south1"].camera, "cam-south1")
    whole = [t for t in e["per_track"].values() if t["cut_by_border"] < 0.5]
    assert whole and all(t["rmse_m"] <= 0.8 for t in whole)
    assert e["rmse_60_m"] < 3.0  # a regression band for the cut ones
