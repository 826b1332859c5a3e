"""The array forms of the sampling helpers (the per-camera solve's) keep what the frame
forms keep, row for row, whatever codes tell the tracks apart."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.sync.sampling import (
    cap_standing_positions,
    cap_standing_tracks,
    sample_in_time,
    sample_positions,
    standing_codes,
    standing_tracks,
)


def _rows(seed: int) -> pd.DataFrame:
    """Moving and standing tracks, interleaved in time, rows in no particular order."""
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(12):
        n = int(rng.integers(1, 80))
        t = np.sort(rng.uniform(0.0, 30.0, n))
        x = rng.uniform(0, 1800) + (0.0 if k % 3 == 0 else rng.uniform(-20, 20) * t)
        y = np.full(n, rng.uniform(300, 900))
        h = rng.uniform(20, 120)
        parts.append(
            pd.DataFrame(
                {
                    "track_id": f"t{k:02d}",
                    "timestamp": t,
                    "x1": x,
                    "y1": y,
                    "x2": x + 1.5 * h,
                    "y2": y + h,
                }
            )
        )
    df = pd.concat(parts, ignore_index=True)
    return df.iloc[rng.permutation(len(df))].reset_index(drop=True)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_array_forms_keep_the_frame_forms_rows(seed: int) -> None:
    df = _rows(seed)
    t = df["timestamp"].to_numpy(float)
    ids = df["track_id"].to_numpy()
    codes = pd.factorize(ids)[0] * 7 + 3  # any values that tell the tracks apart
    boxes = df[["x1", "y1", "x2", "y2"]].to_numpy(float)
    for step, lo, hi, cap in ((0.5, -np.inf, np.inf, None), (1.0, 5.0, 20.0, 4)):
        kept = sample_in_time(df, step, t_min=lo, t_max=hi, max_per_track=cap)
        pos = sample_positions(t, codes, step, t_min=lo, t_max=hi, max_per_track=cap)
        assert list(kept.index) == list(pos)
    stands = standing_codes(codes, boxes)
    assert set(ids[stands]) == set(standing_tracks(df))
    assert stands.any() and not stands.all()
    kept = cap_standing_tracks(df, 5)
    assert list(kept.index) == list(cap_standing_positions(codes, t, boxes, 5))
    assert len(sample_positions(t, codes, 0.5, t_min=100.0)) == 0
