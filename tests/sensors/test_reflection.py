"""Where a sensor sees a vehicle: the fit's model of the measured point
(:func:`roadsync.sensors.model.measured_point`) against the generator's own geometry
(:mod:`roadsync.sim.radar`, written apart from it), by hand, and the fast reference
look-up of the fit against :class:`ReferenceTable`."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.sensors.fit import RefLookup
from roadsync.sensors.model import measured_point
from roadsync.sim.radar import SensorSpec, _reflection
from roadsync.sync.association import ReferenceTable

SENSOR = (3.0, -4.0)


def _boxes(n: int, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    obs = pd.DataFrame({"east_m": rng.uniform(-60, 60, n), "north_m": rng.uniform(-60, 60, n),
                        "heading_deg": rng.uniform(0, 360, n), "length_m": rng.uniform(3, 14, n),
                        "width_m": rng.uniform(1.5, 2.6, n)})  # fmt: skip
    obs["box_length_m"] = obs["length_m"]
    far = np.hypot(obs["east_m"] - SENSOR[0], obs["north_m"] - SENSOR[1]) > 9.0
    return obs[far].reset_index(drop=True)


def _model(obs: pd.DataFrame, kind: str, spread: float = 0.0) -> np.ndarray:
    h = np.radians(obs["heading_deg"].to_numpy())
    return measured_point(kind, obs[["east_m", "north_m"]].to_numpy(),
                          np.stack([np.sin(h), np.cos(h)], -1), obs["length_m"].to_numpy(),
                          obs["width_m"].to_numpy(), SENSOR, spread_m=spread)  # fmt: skip


@pytest.mark.parametrize("kind", ["radar", "lidar"])
def test_model_matches_the_generator_without_scatter(kind: str) -> None:
    obs = _boxes(500)
    spec = SensorSpec("s", kind, *SENSOR, 0.0, surface_jitter_m=0.0)  # type: ignore[arg-type]
    sim = _reflection(obs, spec, np.random.default_rng(1))[["east_m", "north_m"]].to_numpy()
    np.testing.assert_allclose(sim, _model(obs, kind), atol=1e-9)
    moved = np.hypot(*(sim - obs[["east_m", "north_m"]].to_numpy()).T)
    assert moved.max() > 2.0  # the point is not the centre: up to half a length off
    centre = obs[["east_m", "north_m"]].to_numpy()
    closer = np.hypot(*(sim - SENSOR).T) <= np.hypot(*(centre - SENSOR).T) + 1e-9
    assert closer.all()  # always towards the sensor


def test_radar_scatter_mean_is_the_modelled_point() -> None:
    obs = _boxes(300, seed=2)
    spec = SensorSpec("s", "radar", *SENSOR, 0.0, surface_jitter_m=0.5)
    rng = np.random.default_rng(3)
    draws = [_reflection(obs, spec, rng)[["east_m", "north_m"]].to_numpy() for _ in range(300)]
    mean = np.mean(draws, axis=0)
    err_model = np.hypot(*(mean - _model(obs, "radar", 0.5)).T)
    err_nearest = np.hypot(*(mean - _model(obs, "radar", 0.0)).T)
    # Monte-Carlo error of a mean of 300 draws of <= 0.5 m scatter: ~0.03 m
    assert np.median(err_model) < 0.03 and err_model.max() < 0.12
    assert np.median(err_nearest) > 2 * np.median(err_model)


def test_radar_point_by_hand() -> None:
    # a car (4 x 2 m) heading north at (0, 20): a radar at (0, 0) sees its rear face
    # centre, at (10, 20) the middle of its right side, at (10, 30) its front right corner
    obs = pd.DataFrame({"east_m": [0.0], "north_m": [20.0], "heading_deg": [0.0],
                        "length_m": [4.0], "width_m": [2.0]})  # fmt: skip
    h = np.zeros(1)
    fwd = np.stack([np.sin(h), np.cos(h)], -1)
    for sensor, want in (((0.0, 0.0), (0.0, 18.0)), ((10.0, 20.0), (1.0, 20.0)),
                         ((10.0, 30.0), (1.0, 22.0))):  # fmt: skip
        got = measured_point("radar", obs[["east_m", "north_m"]].to_numpy(), fwd,
                             np.array([4.0]), np.array([2.0]), sensor)  # fmt: skip
        np.testing.assert_allclose(got[0], want, atol=1e-12)
    # the LiDAR: head-on it sees the rear face only (centre at the face), from the side
    # the whole length but not the width behind the side
    got = measured_point("lidar", obs[["east_m", "north_m"]].to_numpy(), fwd,
                         np.array([4.0]), np.array([2.0]), (0.0, 0.0))  # fmt: skip
    np.testing.assert_allclose(got[0], (0.0, 18.0), atol=1e-12)
    got = measured_point("lidar", obs[["east_m", "north_m"]].to_numpy(), fwd,
                         np.array([4.0]), np.array([2.0]), (10.0, 20.0))  # fmt: skip
    np.testing.assert_allclose(got[0], (1.0, 20.0), atol=1e-12)


def test_lookup_matches_reference_table() -> None:
    rng = np.random.default_rng(4)
    rows = []
    for k in range(6):
        t = np.arange(0.0, 10.0, 0.1) + k
        t = t[rng.random(len(t)) > 0.1]  # gaps
        rows.append(pd.DataFrame({"timestamp": t, "track_id": str(k),
                                  "east_m": rng.normal(0, 10, len(t)),
                                  "north_m": rng.normal(0, 10, len(t)),
                                  "fwd_e": rng.normal(0, 1, len(t)),
                                  "fwd_n": rng.normal(0, 1, len(t)),
                                  "length_m": 4.5, "width_m": 1.8}))  # fmt: skip
    table = ReferenceTable(pd.concat(rows, ignore_index=True))
    ids = rng.integers(0, 7, 400).astype(str)  # "6" is no track
    times = rng.uniform(-1.0, 17.0, 400)
    cols = ("east_m", "north_m", "fwd_e", "fwd_n", "length_m", "width_m")
    want = table.at(ids, times, 0.25, cols)
    lookup = RefLookup(table, ids, 0.25)
    for _ in range(2):  # the second call is answered from the first
        got = lookup.at(times)
        for c in cols:
            np.testing.assert_allclose(got[c], want[c].to_numpy(), equal_nan=True, atol=1e-12)
    assert np.isnan(got["east_m"][ids == "6"]).all()
