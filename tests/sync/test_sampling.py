"""Time-based sampling: a track counts by how long it is seen, not one vote per id."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.sync.sampling import sample_in_time


def _tracks() -> pd.DataFrame:
    # a long track at 10 Hz over 60 s, a short fragment of 2 s, a track at 25 Hz
    rows = [("long", t) for t in np.arange(0.0, 60.0, 0.1)]
    rows += [("frag", t) for t in np.arange(30.0, 32.0, 0.1)]
    rows += [("fast", t) for t in np.arange(10.0, 20.0, 0.04)]
    df = pd.DataFrame(rows, columns=["track_id", "timestamp"])
    return df.sort_values(["track_id", "timestamp"]).reset_index(drop=True)


def test_one_row_per_step_of_each_track() -> None:
    out = sample_in_time(_tracks(), 0.5)
    counts = out["track_id"].value_counts()
    assert counts["long"] == 120 and counts["frag"] == 4 and counts["fast"] == 20
    for _, g in out.groupby("track_id"):  # the first row of each 0.5 s bin: one frame of play
        step = np.diff(g["timestamp"].to_numpy())
        assert np.all(step > 0.5 - 0.1 - 1e-9) and np.all(step < 0.5 + 0.1 + 1e-9)


def test_only_rows_inside_the_time_range_and_order_kept() -> None:
    df = _tracks()
    out = sample_in_time(df, 1.0, t_min=25.0, t_max=35.0)
    assert out["timestamp"].between(25.0, 35.0).all()
    assert out["track_id"].value_counts()["long"] == 11  # 25, 26, ..., 35
    assert list(out.index) == sorted(out.index)


def test_cap_spreads_evenly_over_the_track() -> None:
    out = sample_in_time(_tracks(), 0.5, max_per_track=10)
    g = out[out["track_id"] == "long"]["timestamp"].to_numpy()
    assert len(g) == 10
    assert g[0] == pytest.approx(0.0) and g[-1] == pytest.approx(59.5)
    assert np.ptp(np.diff(g)) < 0.6  # even steps
    assert (out["track_id"] == "frag").sum() == 4  # short tracks keep what they have


def test_long_real_track_keeps_its_samples_where_the_reference_sees_it() -> None:
    """The failure that sampling a fixed 8 boxes per track had on a real camera: a
    vehicle seen for 60 s by the camera and 10 s by the LiDAR kept 1-2 of its 8 samples
    in the LiDAR's span and never became a candidate, while fragments kept all 8."""
    df = _tracks()
    out = sample_in_time(df, 0.5, t_min=40.0, t_max=50.0)
    assert (out["track_id"] == "long").sum() == 21


def test_empty_and_bad_step() -> None:
    df = _tracks()
    assert sample_in_time(df, 0.5, t_min=100.0).empty
    with pytest.raises(ValueError, match="step_s"):
        sample_in_time(df, 0.0)


@pytest.mark.parametrize("cap", [1, 2, 3, 5, 7, 24])
def test_cap_never_keeps_more_than_cap(cap: int) -> None:
    for n in range(1, 40):
        df = pd.DataFrame({"track_id": ["a"] * n, "timestamp": np.arange(n, dtype=float)})
        out = sample_in_time(df, 0.5, max_per_track=cap)
        assert len(out) == min(n, cap), (n, cap)
        assert out["timestamp"].iloc[0] == 0.0
        assert n == 1 or out["timestamp"].iloc[-1] == n - 1 or cap == 1
