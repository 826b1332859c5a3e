"""The class-free preset (issue 12): the rotated intersection with a fifth of its traffic
heavy, queues that reach under the cameras so that heavy vehicles stand cut by the
image's bottom edge, and camera files without a ``class`` column."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from roadsync.io import tracks as tracks_io
from roadsync.sim import PRESETS, preset, rotated_intersection, simulate, write_site
from roadsync.sim.truth_eval import Truth, camera_truth_rows, standing_cut_by_bottom

HEAVY = ("truck", "bus", "trailer")


@pytest.fixture(scope="module")
def class_free_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The class-free preset, seed 0, its whole 180 s (about 3 s to generate)."""
    return write_site(simulate(preset("class-free", 0)), tmp_path_factory.mktemp("class-free"))


def test_preset_is_the_rotated_intersection_without_classes() -> None:
    assert "class-free" in PRESETS
    for seed in (0, 1):
        c, base = preset("class-free", seed), rotated_intersection(seed)
        assert not c.camera_class_column and base.camera_class_column
        assert c.cameras == base.cameras and c.rotation_deg == base.rotation_deg == 35.0
        heavy = sum(k.share for k in c.classes if k.name in HEAVY)
        assert heavy == pytest.approx(0.20)
        assert c.arrival_rate_vph > base.arrival_rate_vph
        assert c.signal is not None and base.signal is not None
        assert c.signal.green_s > base.signal.green_s  # longer red for the other phase


def test_camera_files_have_no_class_column(class_free_site: Path) -> None:
    out = class_free_site.parent
    for cam in ("cam-north", "cam-east", "cam-south", "cam-west"):
        header = (out / f"{cam}.csv").read_text().splitlines()[0].split(",")
        assert header == ["timestamp", "track_id", "x1", "y1", "x2", "y2", "score"]
        read = tracks_io.read_camera_tracks(out / f"{cam}.csv")
        assert "class" not in read.columns and len(read) > 10_000
    # the reference still names its classes (a LiDAR's classifier), and so does the truth
    lidar = pd.read_csv(out / "lidar-1.csv")
    assert set(lidar["class"]) >= set(HEAVY)


def test_a_fifth_of_the_vehicles_are_heavy(class_free_site: Path) -> None:
    v = Truth(class_free_site.parent).vehicles
    per_vehicle = v.groupby("vehicle_id")["class"].first()
    share = per_vehicle.isin(HEAVY).mean()
    assert 0.14 <= share <= 0.28, per_vehicle.value_counts()
    assert per_vehicle.isin(["bus"]).sum() >= 5 and per_vehicle.isin(["truck"]).sum() >= 10


def test_heavy_vehicles_stand_cut_by_the_bottom_edge(class_free_site: Path) -> None:
    truth = Truth(class_free_site.parent)
    heavy_rows, vehicles, long_stays = 0, set(), 0
    for cam_id, c in truth.meta["cameras"].items():
        rows = camera_truth_rows(truth, cam_id)
        cut = standing_cut_by_bottom(rows, c["height"])
        heavy = cut & rows["true_class"].isin(HEAVY).to_numpy()
        heavy_rows += int(heavy.sum())
        per_vehicle = rows[heavy].groupby("vehicle_id").size()
        vehicles |= set(per_vehicle.index)
        long_stays += int((per_vehicle >= 50).sum())  # 5 s or more at 10 fps
        # the helper's own rule, checked on the rows it picks: clipped box, standing
        assert (rows.loc[cut, "y2"] >= c["height"] - 0.5).all()
        assert (rows.loc[cut, "true_speed_mps"] < 0.1).all()
        # those vehicles stand close: the bottom row meets the road a few metres ahead
        assert (rows.loc[heavy, "distance_m"] < 40.0).all()
    assert len(vehicles) >= 2 and long_stays >= 2 and heavy_rows >= 200


def test_standing_cut_by_bottom_rule() -> None:
    rows = pd.DataFrame(
        {
            "y2": [1080.0, 1079.8, 1079.0, 1080.0, 1080.0],
            "true_speed_mps": [0.0, 0.05, 0.0, 2.0, np.nan],
        }
    )
    np.testing.assert_array_equal(
        standing_cut_by_bottom(rows, 1080), [True, True, False, False, False]
    )
