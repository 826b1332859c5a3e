"""Association and fusion on hand-made tracks: known answers."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.fuse import AssociationConfig, associate, fuse_tracklets, make_tracklets

CFG = AssociationConfig()


def _track(source: str, tid: str, t: np.ndarray, e: np.ndarray, n: np.ndarray, sigma: float):
    return pd.DataFrame(
        {
            "source": source,
            "track_id": tid,
            "timestamp": t,
            "east_m": e,
            "north_m": n,
            "sigma_m": sigma,
            "speed_mps": 10.0,
            "heading_deg": 90.0,
            "length_m": 4.5,
            "width_m": 1.8,
            "height_m": 1.5,
        }
    )


def _groups(rows: pd.DataFrame) -> set[frozenset[str]]:
    tr = make_tracklets(rows, CFG)
    labels = associate(tr, CFG)
    out: dict[int, set[str]] = {}
    for i, g in enumerate(labels):
        out.setdefault(int(g), set()).add(f"{tr.source[i]}:{tr.track_id[i]}")
    return {frozenset(v) for v in out.values()}


def test_two_lanes_two_cameras_pair_up_by_position() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 5.0, 0.1)
    rows = []
    for lane, north in (("1", 0.0), ("2", 3.5)):  # side by side, 3.5 m apart
        for src, tid in (("a", lane), ("b", f"x{lane}")):
            e = 10.0 * t + rng.normal(0, 0.2, len(t))
            n = north + rng.normal(0, 0.2, len(t))
            rows.append(_track(src, tid, t, e, n, 0.4))
    groups = _groups(pd.concat(rows, ignore_index=True))
    assert groups == {frozenset({"a:1", "b:x1"}), frozenset({"a:2", "b:x2"})}


def test_two_vehicles_one_camera_sees_together_are_never_merged() -> None:
    # camera a sees two vehicles 1.2 m apart (a van beside a motorbike); camera b sees
    # only one track between them: within the gate of both, it may join one, never both
    t = np.arange(0.0, 4.0, 0.1)
    rows = [
        _track("a", "1", t, 10 * t, np.zeros_like(t), 0.5),
        _track("a", "2", t, 10 * t, np.full_like(t, 1.2), 0.5),
        _track("b", "9", t, 10 * t, np.full_like(t, 0.6), 0.5),
    ]
    groups = _groups(pd.concat(rows, ignore_index=True))
    assert not any({"a:1", "a:2"} <= g for g in groups)
    assert len(groups) == 2


def test_a_far_track_is_not_merged() -> None:
    t = np.arange(0.0, 3.0, 0.1)
    rows = [
        _track("a", "1", t, 10 * t, np.zeros_like(t), 0.3),
        _track("b", "1", t, 10 * t, np.full_like(t, 6.0), 0.3),
    ]
    assert len(_groups(pd.concat(rows, ignore_index=True))) == 2


def test_a_lost_vehicle_is_stitched_along_its_motion_only() -> None:
    t1, t2 = np.arange(0.0, 3.0, 0.1), np.arange(3.8, 6.0, 0.1)  # lost for 0.8 s
    rows = [
        _track("a", "1", t1, 10 * t1, np.zeros_like(t1), 0.3),
        _track("a", "2", t2, 10 * t2, np.zeros_like(t2), 0.3),  # where it drove on to
        _track("a", "3", t2, 10 * t2 - 15.0, np.zeros_like(t2), 0.3),  # 15 m behind
    ]
    groups = _groups(pd.concat(rows, ignore_index=True))
    assert frozenset({"a:1", "a:2"}) in groups
    assert frozenset({"a:3"}) in groups


def test_fusion_weights_by_inverse_variance() -> None:
    t = np.arange(0.0, 2.0, 0.1)
    rows = pd.concat(
        [
            _track("a", "1", t, np.zeros_like(t), np.zeros_like(t), 1.0),
            _track("b", "1", t, np.full_like(t, 2.0), np.zeros_like(t), 2.0),
        ],
        ignore_index=True,
    )
    tr = make_tracklets(rows, CFG)
    fused = fuse_tracklets(tr, associate(tr, CFG), CFG)
    assert fused["global_id"].nunique() == 1
    # (0 / 1 + 2 / 4) / (1 / 1 + 1 / 4) = 0.4; sigma = sqrt(1 / 1.25)
    np.testing.assert_allclose(fused["east_m"], 0.4, atol=1e-9)
    np.testing.assert_allclose(fused["sigma_m"], np.sqrt(1 / 1.25), atol=1e-9)
    assert (fused["n_sources"] == 2).all()
    assert fused["sources"].iloc[0] == "a:1;b:1"
    np.testing.assert_allclose(fused["timestamp"], np.round(t, 6))


def test_config_refuses_nonsense() -> None:
    with pytest.raises(ValueError, match="step_s"):
        AssociationConfig(step_s=0.0)
    with pytest.raises(ValueError, match="gate_p"):
        AssociationConfig(gate_p=1.5)


def test_empty_rows_give_no_tracklets() -> None:
    rows = _track("a", "1", np.zeros(0), np.zeros(0), np.zeros(0), 0.3)
    assert len(make_tracklets(rows, CFG)) == 0
