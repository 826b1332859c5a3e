"""Traffic: signal timing, route geometry, queues at red, free flow on the highway."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.geometry.geodesy import wrap_deg
from roadsync.sim import Scenario, SignalPlan, default_intersection, highway
from roadsync.sim.traffic import highway_routes, intersection_routes, signal_red


def test_signal_phases() -> None:
    plan = SignalPlan(green_s=25.0, amber_s=3.0, all_red_s=2.0)
    assert plan.cycle_s == 60.0
    red, amber = signal_red(10.0, plan)  # N-S green, E-W red
    assert list(red) == [False, True] and not amber.any()
    red, amber = signal_red(26.0, plan)  # N-S amber
    assert list(amber) == [True, False] and list(red) == [False, True]
    red, _ = signal_red(29.0, plan)  # all red
    assert red.all()
    red, _ = signal_red(40.0 + 60.0, plan)  # E-W green, next cycle
    assert list(red) == [True, False]
    red, amber = signal_red(5.0, None)
    assert not red.any() and not amber.any()


def test_intersection_routes() -> None:
    routes = intersection_routes(default_intersection(0))
    assert len(routes) == 4 * (2 + 2)  # per arm: 2 straight, 1 left, 1 right
    for r in routes:
        turn = wrap_deg(np.degrees(r.heading_rad[-1] - r.heading_rad[0]))
        expected = {"straight": 0.0, "left": -90.0, "right": 90.0}[r.movement]
        assert turn == pytest.approx(expected, abs=1.0)
        assert np.all(np.diff(r.s_m) > 0)
        # right-hand traffic: the inbound lane is right of the centre line
        h = r.heading_rad[0]
        right = np.cos(h) * r.east_m[0] - np.sin(h) * r.north_m[0]
        assert right > 0


def test_highway_routes_are_straight() -> None:
    routes = highway_routes(highway(0))
    assert len(routes) == 6
    for r in routes:
        assert np.ptp(r.heading_rad) < 1e-9


def _stopped_runs(v: pd.DataFrame) -> pd.Series:
    return v[v["speed_mps"] < 0.1].groupby("vehicle_id").size() * 0.1


def test_vehicles_queue_at_red_and_leave(default_scene: Scenario) -> None:
    v = default_scene.vehicles
    assert _stopped_runs(v).max() > 10.0
    stop_line = 200.0 - (2 * 3.5 + 2.0)
    stopped = v[v["speed_mps"] < 0.1]
    assert (stopped["s_m"] + stopped["length_m"] / 2 <= stop_line + 0.5).all()
    assert v["speed_mps"].max() > 10.0
    assert set(v["movement"]) == {"straight", "left", "right"}


def test_no_overlap_within_a_lane(default_scene: Scenario) -> None:
    v = default_scene.vehicles.sort_values(["lane_group", "timestamp", "s_m"])
    g, t = v["lane_group"].to_numpy(), v["timestamp"].to_numpy()
    s, half = v["s_m"].to_numpy(), v["length_m"].to_numpy() / 2
    same = (g[1:] == g[:-1]) & (t[1:] == t[:-1])
    gap = (s[1:] - half[1:]) - (s[:-1] + half[:-1])
    assert gap[same].min() > 0.5


def test_highway_never_stops(highway_scene: Scenario) -> None:
    v = highway_scene.vehicles
    assert v["speed_mps"].min() > 5.0
    assert v["vehicle_id"].nunique() > 100
    headings = np.round(v["heading_deg"].to_numpy()) % 360
    assert set(np.unique(headings)) == {0.0, 180.0}
