"""Reference values interpolated at the camera's times."""

from __future__ import annotations

import numpy as np
import pandas as pd

from roadsync.sync.association import reference_at


def _table() -> pd.DataFrame:
    t = np.arange(0.0, 2.01, 0.1)
    rows = [
        pd.DataFrame(
            {
                "timestamp": t,
                "track_id": tid,
                "east_m": 10.0 * k + 5.0 * t,
                "north_m": np.full(len(t), float(k)),
                "heading_deg": np.full(len(t), 355.0 if k else 90.0) + 10.0 * t,
            }
        )
        for k, tid in enumerate(["b", "a"])
    ]
    return pd.concat(rows, ignore_index=True).sample(frac=1.0, random_state=0)  # unsorted


def test_values_are_interpolated_per_track_and_on_the_circle() -> None:
    ref = _table()
    out = reference_at(ref, np.array(["a", "b", "a", "zz"]), np.array([0.55, 1.0, 5.0, 1.0]))
    assert np.isclose(out["east_m"][0], 10.0 + 5.0 * 0.55)
    assert np.isclose(out["east_m"][1], 5.0)
    assert np.isclose(out["heading_deg"][0], (355.0 + 5.5) % 360.0)  # across north
    assert out.iloc[2:].isna().all().all()  # outside the track's time, unknown track
