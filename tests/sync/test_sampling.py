"""Time-based sampling: a track counts by how long it is seen, not one vote per id."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.sync.sampling import sample_in_time, standing_tracks, track_motion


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


def test_track_motion_is_the_range_of_centres_and_the_median_height() -> None:
    # interleaved tracks (order of first appearance kept), odd and even counts, a box
    # with a NaN edge left out of its track's figures, a track of that box alone
    rng = np.random.default_rng(3)
    ids = np.array([*list("abcab" * 40), "d"], dtype=object)
    b = rng.uniform(0.0, 500.0, (len(ids), 4))
    b[:, 2:] = b[:, :2] + rng.uniform(5.0, 80.0, (len(ids), 2))
    b[7, 1] = np.nan
    b[-1, 0] = np.nan
    ids[-2] = "e"
    tracks, codes, moves, heights = track_motion(ids, b)
    assert list(tracks) == ["a", "b", "c", "e", "d"]
    assert (tracks[codes] == ids).all()
    df = pd.DataFrame(
        {
            "t": ids,
            "cx": 0.5 * (b[:, 0] + b[:, 2]),
            "cy": 0.5 * (b[:, 1] + b[:, 3]),
            "h": b[:, 3] - b[:, 1],
        }
    )
    df = df[np.isfinite(b).all(axis=1)]
    g = df.groupby("t")
    want_move = np.hypot(g["cx"].max() - g["cx"].min(), g["cy"].max() - g["cy"].min())
    want_h = g["h"].median()
    for k, t in enumerate(tracks[:4]):
        assert moves[k] == pytest.approx(want_move[t], rel=1e-12)
        assert heights[k] == pytest.approx(want_h[t], rel=1e-12)
    assert np.isnan(moves[4]) and np.isnan(heights[4])  # "d": its only box has a NaN edge
    # a track that moves less than half its box height stands
    stand = pd.DataFrame(
        {
            "track_id": ["p"] * 5 + ["m"] * 5,
            "x1": [100.0, 101, 100, 102, 101, 100.0, 130, 160, 190, 220],
            "y1": [50.0] * 10,
            "x2": [140.0, 141, 140, 142, 141, 140.0, 170, 200, 230, 260],
            "y2": [80.0] * 10,
        }
    )
    assert list(standing_tracks(stand)) == ["p"]
