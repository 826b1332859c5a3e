"""Vehicles outside the car-following traffic: parked ones, and those on far roads.

Parked vehicles stand still for the whole scene at the kerb beside the outer lane of a
road (parallel to it) or in a bay (square to it); vehicles on a :class:`FarRoad` drive at
a constant speed, one lane each way, and some stand at its kerbs. Both come as the same
per-``dt_s`` state rows as :func:`roadsync.sim.traffic.simulate_traffic` gives (with
``route`` -1, ``movement`` 'parked' or 'far', ``kind`` 'parked' or 'far').
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.sim.scenario import FarRoad, ScenarioConfig

__all__ = ["far_road_vehicles", "parked_vehicles", "vehicle_sizes"]

FloatArray = NDArray[np.float64]

_KERB_GAP_M = 0.3  # between the outer lane's edge and a parked vehicle's side
_BAY_GAP_M = 0.5
_SLOT_M = 10.0  # kerb slots along the road
_POLE_CLEARANCE_M = 8.0
_PARKED_MAX_LENGTH_M = 9.5
_BAY_MAX_LENGTH_M = 6.0


def _unit(bearing_deg: float) -> FloatArray:
    b = math.radians(bearing_deg)
    return np.array([math.sin(b), math.cos(b)])


def vehicle_sizes(
    config: ScenarioConfig, n: int, rng: np.random.Generator, max_length_m: float = math.inf
) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray]:
    """Classes (indices into config.classes, by share, among those whose mean length is
    at most max_length_m) and drawn (length, width, height) in metres."""
    lengths = np.array([c.length_m[0] for c in config.classes])
    shares = np.array([c.share for c in config.classes]) * (lengths <= max_length_m)
    if shares.sum() <= 0:
        shares = (lengths == lengths.min()).astype(float)
    cls = rng.choice(len(config.classes), size=n, p=shares / shares.sum())
    out = []
    for attr, floor in (("length_m", 3.0), ("width_m", 1.4), ("height_m", 1.2)):
        mean = np.array([getattr(c, attr)[0] for c in config.classes])[cls]
        sd = np.array([getattr(c, attr)[1] for c in config.classes])[cls]
        out.append(np.maximum(rng.normal(mean, sd), floor).round(2))
    out[0] = np.minimum(out[0], max(max_length_m, 3.0))
    return cls, out[0], out[1], out[2]


def _road_axes(config: ScenarioConfig) -> list[tuple[float, float, float]]:
    """(bearing, s_min, s_max) of each straight road of the layout: an intersection's
    arms from beyond the stop line outwards, or the highway end to end (signed s)."""
    if config.layout == "highway":
        half = config.arm_length_m - 5.0
        return [(config.rotation_deg, -half, half)]
    stop = config.lanes_per_direction * config.lane_width_m + 6.0
    return [(config.rotation_deg + 90.0 * a, stop, config.arm_length_m - 5.0) for a in range(4)]


def _kerb_slots(config: ScenarioConfig) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Every kerb slot: (point on the outer lane's edge (n, 2), unit away from the road
    (n, 2), bearing of the traffic beside it (n,))."""
    lo, hi = config.parking.distance_m
    edge = config.lanes_per_direction * config.lane_width_m
    points, away, bearing = [], [], []
    for b, s_min, s_max in _road_axes(config):
        s = np.arange(max(s_min, lo), min(s_max, hi) + 1e-9, _SLOT_M)
        d = _unit(b)
        # right-hand traffic: outbound (bearing b) on the b + 90 side, inbound on b - 90
        for side_b, travel in ((b + 90.0, b), (b - 90.0, b + 180.0)):
            u = _unit(side_b)
            points.append(s[:, None] * d + edge * u)
            away.append(np.tile(u, (len(s), 1)))
            bearing.append(np.full(len(s), travel % 360.0))
    return np.concatenate(points), np.concatenate(away), np.concatenate(bearing)


def _seen(config: ScenarioConfig, points_en: FloatArray) -> NDArray[np.bool_]:
    """Which ground points some camera sees (inside its ideal image, within range)."""
    seen = np.zeros(len(points_en), bool)
    up = config.road_slope_e * points_en[:, 0] + config.road_slope_n * points_en[:, 1]
    p = np.column_stack([points_en, up])
    for spec in config.cameras:
        uv = config.true_camera(spec.id).without_distortion().project(p)
        near = np.hypot(*(points_en - [spec.east_m, spec.north_m]).T) < config.max_camera_range_m
        with np.errstate(invalid="ignore"):
            inside = (uv[:, 0] > 0) & (uv[:, 0] < spec.width)
            inside &= (uv[:, 1] > 0) & (uv[:, 1] < spec.height)
        seen |= near & inside
    return seen


def _clear_of_poles(config: ScenarioConfig, points_en: FloatArray) -> NDArray[np.bool_]:
    ok = np.ones(len(points_en), bool)
    poles = [(c.east_m, c.north_m) for c in config.cameras] + [
        (config.lidar.east_m, config.lidar.north_m)
    ]
    for e, n in poles:
        ok &= np.hypot(points_en[:, 0] - e, points_en[:, 1] - n) >= _POLE_CLEARANCE_M
    return ok


class _Vehicle(NamedTuple):
    """One vehicle outside the traffic: standing at ``start`` (east, north), or from
    ``t_in_s`` driving at ``velocity`` (east, north, m/s) for ``travel_s``."""

    vehicle_id: int
    start: FloatArray
    heading_deg: float
    cls: int
    size_m: tuple[float, float, float]
    velocity: FloatArray | None = None
    t_in_s: float = 0.0
    travel_s: float = math.inf


def _spread(
    points: FloatArray, order: NDArray[np.int64], count: int, gap_m: float
) -> NDArray[np.int64]:
    """Up to count of the slots, taken in the given order, each gap_m or more from those
    taken before."""
    taken: list[int] = []
    for i in order:
        if len(taken) == count:
            break
        if not taken or np.hypot(*(points[taken] - points[i]).T).min() >= gap_m:
            taken.append(int(i))
    return np.array(taken, np.int64)


def parked_vehicles(
    config: ScenarioConfig, first_id: int, rng: np.random.Generator
) -> pd.DataFrame | None:
    """``config.parking.count`` parked vehicles (fewer if the kerbs have no more free
    slots), ids from first_id, standing for the whole scene; None without any."""
    spec = config.parking
    if spec.count == 0:
        return None
    points, away, bearing = _kerb_slots(config)
    ok = _clear_of_poles(config, points + 2.0 * away)
    if spec.visible_only:
        ok &= _seen(config, points + 1.5 * away)
    idx = _spread(points, rng.permutation(np.flatnonzero(ok)), spec.count, spec.min_gap_m)
    n = len(idx)
    cls, length, width, height = vehicle_sizes(config, n, rng, _PARKED_MAX_LENGTH_M)
    bay = (rng.random(n) < spec.bay_share) & (length <= _BAY_MAX_LENGTH_M)
    depth = np.where(bay, _BAY_GAP_M + length / 2, _KERB_GAP_M + width / 2)
    centre = points[idx] + depth[:, None] * away[idx]
    away_deg = np.degrees(np.arctan2(away[idx, 0], away[idx, 1]))
    nose_in = rng.random(n) < 0.5
    heading = np.where(bay, np.where(nose_in, away_deg, away_deg + 180.0), bearing[idx]) % 360.0
    vehicles = [
        _Vehicle(first_id + k, centre[k], float(heading[k]), int(cls[k]),
                 (float(length[k]), float(width[k]), float(height[k])))
        for k in range(n)
    ]  # fmt: skip
    return _frame(config, vehicles, "parked")


def far_road_vehicles(
    config: ScenarioConfig, first_id: int, rng: np.random.Generator
) -> pd.DataFrame | None:
    """Every vehicle of every far road (moving and standing), ids from first_id; None
    without any."""
    vehicles: list[_Vehicle] = []
    for road in config.far_roads:
        vehicles += _one_far_road(config, road, first_id + len(vehicles), rng)
    return _frame(config, vehicles, "far") if vehicles else None


def _one_far_road(
    config: ScenarioConfig, road: FarRoad, first_id: int, rng: np.random.Generator
) -> list[_Vehicle]:
    d, right = _unit(road.heading_deg), _unit(road.heading_deg + 90.0)
    mid = np.array([road.east_m, road.north_m])
    travel_s = road.length_m / road.speed_mps
    moving = []
    rate = road.rate_vph / 3600.0
    for sign in (1.0, -1.0):  # one lane each way, right-hand traffic, 2 s apart at least
        n = rng.poisson(rate * (config.duration_s + travel_s) * 1.3) + 3 if rate > 0 else 0
        gaps = rng.exponential(1.0 / rate, n) + 2.0 if n else np.zeros(0)
        start = mid - sign * d * road.length_m / 2 + sign * right * road.lane_width_m / 2
        moving += [
            (float(t), start, sign) for t in -travel_s + np.cumsum(gaps) if t < config.duration_s
        ]
    n_all = len(moving) + road.parked
    cls, length, width, height = vehicle_sizes(config, n_all, rng, _PARKED_MAX_LENGTH_M)
    s = rng.uniform(-0.45, 0.45, road.parked) * road.length_m
    side = np.where(rng.random(road.parked) < 0.5, 1.0, -1.0)
    out = []
    for k in range(n_all):
        size = (float(length[k]), float(width[k]), float(height[k]))
        if k < len(moving):
            t_in, start, sign = moving[k]
            heading = (road.heading_deg + (0.0 if sign > 0 else 180.0)) % 360.0
            out.append(
                _Vehicle(first_id + k, start, heading, int(cls[k]), size,
                         sign * d * road.speed_mps, t_in, travel_s)
            )  # fmt: skip
            continue
        j = k - len(moving)
        off = road.lane_width_m + _KERB_GAP_M + width[k] / 2
        heading = (road.heading_deg + (0.0 if side[j] > 0 else 180.0)) % 360.0
        centre = mid + s[j] * d + side[j] * off * right
        out.append(_Vehicle(first_id + k, centre, heading, int(cls[k]), size))
    return out


def _frame(config: ScenarioConfig, vehicles: list[_Vehicle], kind: str) -> pd.DataFrame | None:
    """State rows every dt_s over [0, duration_s], in the columns of the traffic."""
    if not vehicles:
        return None
    dt = config.dt_s
    t_all = np.round(np.arange(0, round(config.duration_s / dt) + 1) * dt, 6)
    t_parts, idx_parts = [], []
    for i, v in enumerate(vehicles):
        on = (t_all >= v.t_in_s - 1e-9) & (t_all <= v.t_in_s + v.travel_s + 1e-9)
        t_parts.append(t_all[on])
        idx_parts.append(np.full(int(on.sum()), i))
    t, idx = np.concatenate(t_parts), np.concatenate(idx_parts)
    if not len(t):
        return None
    start = np.array([v.start for v in vehicles])[idx]
    vel = np.array([np.zeros(2) if v.velocity is None else v.velocity for v in vehicles])[idx]
    t_in = np.array([0.0 if v.velocity is None else v.t_in_s for v in vehicles])[idx]
    en = start + (t - t_in)[:, None] * vel
    size = np.array([v.size_m for v in vehicles])[idx]
    names = np.array([c.name for c in config.classes], dtype=object)
    return pd.DataFrame(
        {
            "timestamp": t,
            "vehicle_id": np.array([v.vehicle_id for v in vehicles], np.int64)[idx],
            "east_m": en[:, 0],
            "north_m": en[:, 1],
            "heading_deg": np.array([v.heading_deg for v in vehicles])[idx],
            "speed_mps": np.hypot(vel[:, 0], vel[:, 1]),
            "length_m": size[:, 0],
            "width_m": size[:, 1],
            "height_m": size[:, 2],
            "class": names[np.array([v.cls for v in vehicles], np.int64)[idx]],
            "route": np.full(len(t), -1, np.int64),
            "movement": np.full(len(t), kind, dtype=object),
            "lane_group": np.full(len(t), -1, np.int64),
            "s_m": np.full(len(t), np.nan),
            "kind": np.full(len(t), kind, dtype=object),
        }
    )
