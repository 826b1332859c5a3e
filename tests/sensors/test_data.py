"""The reference as the sensor fit uses it: each track smoothed in time (a straight path
kept exactly, independent noise reduced) and one box size per track."""

from __future__ import annotations

import numpy as np
import pandas as pd

from roadsync.sensors.data import _smoothed


def _track(tid: str, n: int, rng: np.random.Generator, noise: float) -> pd.DataFrame:
    t = np.arange(n) * 0.1
    h = np.radians(30.0)
    return pd.DataFrame({
        "timestamp": t, "track_id": tid,
        "east_m": 5.0 + 8.0 * t * np.sin(h) + rng.normal(0, noise, n),
        "north_m": -3.0 + 8.0 * t * np.cos(h) + rng.normal(0, noise, n),
        "fwd_e": np.sin(h) + rng.normal(0, noise, n), "fwd_n": np.cos(h) + rng.normal(0, noise, n),
        "length_m": 4.5 + rng.normal(0, noise, n), "width_m": 1.8 + rng.normal(0, noise, n),
    })  # fmt: skip


def test_straight_track_kept_and_noise_reduced() -> None:
    rng = np.random.default_rng(0)
    exact = _track("a", 60, rng, 0.0)
    num = [c for c in exact.columns if c != "track_id"]
    np.testing.assert_allclose(_smoothed(exact, 7)[num].to_numpy(float), exact[num].to_numpy(float),
                               atol=1e-9)  # fmt: skip
    noisy = pd.concat([_track("b", 200, rng, 0.1), _track("c", 4, rng, 0.1)], ignore_index=True)
    noisy = noisy.sample(frac=1.0, random_state=1)  # any row order
    out = _smoothed(noisy, 7)
    b_in = noisy[noisy.track_id == "b"].sort_values("timestamp")
    b_out = out[out.track_id == "b"].sort_values("timestamp")
    truth = _track("b", 200, np.random.default_rng(0), 0.0)
    err_in = (b_in["east_m"].to_numpy() - truth["east_m"].to_numpy()).std()
    err_out = (b_out["east_m"].to_numpy() - truth["east_m"].to_numpy()).std()
    assert err_out < 0.7 * err_in
    assert b_out["length_m"].nunique() == 1 and abs(b_out["length_m"].iloc[0] - 4.5) < 0.03
    c_out = out[out.track_id == "c"].sort_values("timestamp")
    assert len(c_out) == 4 and np.isfinite(c_out["east_m"]).all()  # short: as it was
    assert _smoothed(noisy, 0) is noisy
