"""The matched-share test inside the monitor: a camera whose tracks stop matching."""

from __future__ import annotations

import numpy as np
import pandas as pd

from roadsync.monitor.command import MonitorConfig, camera_test, track_matches


def _stream(rng: np.random.Generator, t0: float, t1: float, share: float) -> pd.DataFrame:
    """Ended tracks every ~2 s in [t0, t1), each matched with probability ``share``
    (its residual sample then a standard normal one)."""
    t_end = np.sort(rng.uniform(t0, t1, size=round((t1 - t0) / 2.0)))
    return pd.DataFrame(
        {
            "track_id": [f"{t0:.0f}-{i}" for i in range(len(t_end))],
            "t_start": t_end - 8.0,
            "t_end": t_end,
            "matched": rng.random(len(t_end)) < share,
            "rows": 40,
            "along": rng.normal(size=len(t_end)),
            "across": rng.normal(size=len(t_end)),
        }
    )


def test_tracks_that_stop_matching_raise_an_alarm_at_the_right_time() -> None:
    """80 % of the tracks matched for 2 hours, then none (the camera knocked off the
    road the reference sees): no alarm before, a ``matched-`` alarm within 2 minutes
    after, with the change time within 30 s (the residuals' own test has no sample
    after the change)."""
    rng = np.random.default_rng(11)
    change = 2 * 3600.0
    tracks = pd.concat(
        [_stream(rng, 0.0, change, 0.8), _stream(rng, change, change + 600.0, 0.0)],
        ignore_index=True,
    )
    samples = tracks[tracks["matched"]]
    got = camera_test(samples, MonitorConfig(), tracks)
    assert got["false_alarms"] == 1 and got["false_alarms_by_statistic"] == {"matched-": 1}
    t = got["alarm_times_s"][0]
    assert change <= t < change + 120.0
    assert abs(got["change_times_s"][0] - change) < 30.0


def test_track_matches_counts_tracks_with_enough_rows() -> None:
    rows = pd.DataFrame(
        {
            "track_id": ["a"] * 12 + ["b"] * 12 + ["c"] * 3,
            "timestamp": np.r_[np.arange(12.0), 20.0 + np.arange(12.0), [5.0, 6.0, 7.0]] + 0.5,
        }
    )
    vehicles = pd.DataFrame({"track_id": ["a", "c"], "rows": [12, 3]})
    got = track_matches(rows, vehicles, offset_s=0.5, min_rows=10)
    assert got["track_id"].tolist() == ["a", "b"]  # c: too short to count
    assert got["matched"].tolist() == [True, False]
    assert got["t_start"].tolist() == [0.0, 20.0] and got["t_end"].tolist() == [11.0, 31.0]
