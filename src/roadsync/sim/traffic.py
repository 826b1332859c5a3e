"""Vectorised traffic: routes as polylines, IDM car following, signal stop lines.

A *route* is one path through the site (an inbound lane, a straight or turning arc through
the box, an outbound lane) sampled every metre. Vehicles on routes that start in the same
inbound lane (one *group*) follow each other by arc length; a red (or amber, when the vehicle
can still stop) signal puts a standing obstacle at the route's stop line. All vehicles are
stepped together, so a 180 s scene with a few hundred vehicles takes well under a second.
Conflicts inside the box (a left turn crossing oncoming traffic) are not modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.sim.scenario import ScenarioConfig, SignalPlan

__all__ = ["Route", "highway_routes", "intersection_routes", "signal_red", "simulate_traffic"]

FloatArray = NDArray[np.float64]

_LAT_ACCEL_MPS2 = 2.0  # comfortable lateral acceleration in turns
_COMFORT_DECEL_MPS2 = 2.0  # IDM b
_HEADWAY_S = 1.3  # IDM T
_STANDSTILL_GAP_M = 2.0  # IDM s0
_AMBER_DECEL_MPS2 = 3.0  # a vehicle stops at amber if it can with this deceleration


@dataclass(frozen=True)
class Route:
    """One path through the site, sampled densely; s_m is arc length from its start."""

    group: int  # inbound lane: vehicles of one group follow each other
    signal_group: int  # 0 = N-S, 1 = E-W, -1 = no signal
    movement: str  # straight, left, right
    s_m: FloatArray
    east_m: FloatArray
    north_m: FloatArray
    heading_rad: FloatArray  # compass, unwrapped along the route
    speed_cap_mps: FloatArray  # from curvature, with room to brake for it
    stop_s_m: float  # arc length of the stop line; inf without one

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])


def _route(
    points: FloatArray, group: int, signal_group: int, movement: str, stop_s_m: float
) -> Route:
    """A route from a polyline (n, 2), resampled every ~1 m with headings and speed caps."""
    seg = np.hypot(*np.diff(points, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    s_new = np.linspace(0.0, s[-1], max(int(s[-1]) + 1, 2))
    east, north = np.interp(s_new, s, points[:, 0]), np.interp(s_new, s, points[:, 1])
    heading = np.unwrap(np.arctan2(np.gradient(east), np.gradient(north)))
    curvature = np.abs(np.gradient(heading, s_new))
    with np.errstate(divide="ignore"):
        cap = np.minimum(np.sqrt(_LAT_ACCEL_MPS2 / curvature), 60.0)
    ds = np.diff(s_new)
    for i in range(len(cap) - 2, -1, -1):  # leave room to brake down to the cap ahead
        cap[i] = min(cap[i], math.sqrt(cap[i + 1] ** 2 + 2 * _COMFORT_DECEL_MPS2 * ds[i]))
    return Route(group, signal_group, movement, s_new, east, north, heading, cap, stop_s_m)


def _unit(bearing_deg: float) -> FloatArray:
    b = math.radians(bearing_deg)
    return np.array([math.sin(b), math.cos(b)])


def _line(a: FloatArray, b: FloatArray, n: int) -> FloatArray:
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)


def _bezier(p0: FloatArray, t0: FloatArray, p1: FloatArray, t1: FloatArray) -> FloatArray:
    """A cubic joining p0 (leaving along t0) to p1 (arriving along t1)."""
    chord = float(np.hypot(*(p1 - p0)))
    c = chord / 3.0 if abs(float(t0 @ t1)) > 0.99 else 0.39 * chord  # ~ a quarter circle
    u = np.linspace(0.0, 1.0, 40)[:, None]
    q0, q1, q2, q3 = p0, p0 + c * t0, p1 - c * t1, p1
    return (1 - u) ** 3 * q0 + 3 * (1 - u) ** 2 * u * q1 + 3 * (1 - u) * u**2 * q2 + u**3 * q3


def intersection_routes(config: ScenarioConfig) -> list[Route]:
    """Every route of a four-arm intersection, right-hand traffic, arms at rotation + k*90."""
    lanes, w, arm = config.lanes_per_direction, config.lane_width_m, config.arm_length_m
    stop = lanes * w + 2.0  # stop line, metres from the centre
    routes = []
    for a in range(4):
        out_b = config.rotation_deg + 90.0 * a  # bearing of this arm from the centre
        d, r_in = _unit(out_b), _unit(out_b - 90.0)  # right of the inbound direction
        exits = {"straight": a + 2, "left": a + 1, "right": a + 3}
        for k in range(lanes):
            start = arm * d + (k + 0.5) * w * r_in
            at_stop = stop * d + (k + 0.5) * w * r_in
            moves = (
                ["straight"] + (["left"] if k == 0 else []) + (["right"] if k == lanes - 1 else [])
            )
            for move in moves:
                eb = config.rotation_deg + 90.0 * exits[move]
                de, r_e = _unit(eb), _unit(eb - 90.0)
                ex_start = stop * de - (k + 0.5) * w * r_e
                ex_end = arm * de - (k + 0.5) * w * r_e
                pts = np.concatenate(
                    [
                        _line(start, at_stop, 2),
                        _bezier(at_stop, -d, ex_start, de)[1:-1],
                        _line(ex_start, ex_end, 2),
                    ]
                )
                routes.append(_route(pts, a * lanes + k, a % 2, move, arm - stop))
    return routes


def highway_routes(config: ScenarioConfig) -> list[Route]:
    """Straight lanes both ways along the bearing ``rotation_deg``, no signals."""
    lanes, w, half = config.lanes_per_direction, config.lane_width_m, config.arm_length_m
    routes = []
    for direction in range(2):
        b = config.rotation_deg + 180.0 * direction
        d, right = _unit(b), _unit(b + 90.0)
        for k in range(lanes):
            off = (k + 0.5) * w * right
            pts = _line(-half * d + off, half * d + off, 2)
            routes.append(_route(pts, direction * lanes + k, -1, "straight", math.inf))
    return routes


def signal_red(t_s: float, plan: SignalPlan | None) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(red, amber) flags of the two signal groups (0 = N-S, 1 = E-W) at time t_s."""
    red, amber = np.zeros(2, bool), np.zeros(2, bool)
    if plan is None:
        return red, amber
    half = plan.green_s + plan.amber_s + plan.all_red_s
    tc = t_s % plan.cycle_s
    for g in range(2):
        local = (tc - g * half) % plan.cycle_s
        amber[g] = plan.green_s <= local < plan.green_s + plan.amber_s
        red[g] = local >= plan.green_s + plan.amber_s
    return red, amber


@dataclass
class _Fleet:
    """Every vehicle that will arrive, drawn up front, and their state (parallel arrays)."""

    arrive_s: FloatArray
    group: NDArray[np.int64]
    route: NDArray[np.int64]
    cls: NDArray[np.int64]
    length_m: FloatArray
    width_m: FloatArray
    height_m: FloatArray
    v0_mps: FloatArray
    amax_mps2: FloatArray
    s_m: FloatArray
    v_mps: FloatArray
    state: NDArray[np.int8]  # 0 waiting, 1 on the road, 2 gone


def _draw_fleet(routes: list[Route], config: ScenarioConfig, rng: np.random.Generator) -> _Fleet:
    """Arrivals per inbound lane over warm-up + duration, with class, size, route."""
    groups = sorted({r.group for r in routes})
    if config.total_vehicles is None:
        arrive_s, grp = _poisson_arrivals(groups, config, rng)
    else:
        arrive_s, grp = _fixed_arrivals(groups, config, rng)
    order = np.argsort(arrive_s, kind="stable")
    arrive_s, grp = arrive_s[order], grp[order]
    n = len(arrive_s)
    route = _choose_routes(routes, grp, config.turning_fraction, rng)
    shares = np.array([c.share for c in config.classes])
    cls = rng.choice(len(config.classes), size=n, p=shares)
    size = {}
    for attr, floor in (("length_m", 3.0), ("width_m", 1.4), ("height_m", 1.2)):
        mean = np.array([getattr(c, attr)[0] for c in config.classes])[cls]
        sd = np.array([getattr(c, attr)[1] for c in config.classes])[cls]
        size[attr] = np.maximum(rng.normal(mean, sd), floor).round(2)
    factor = np.array([c.speed_factor for c in config.classes])[cls]
    v0 = (
        config.desired_speed_mps
        * factor
        * np.clip(rng.normal(1.0, config.desired_speed_sd, n), 0.7, 1.3)
    )
    amax = np.array([c.max_accel_mps2 for c in config.classes])[cls]
    return _Fleet(
        arrive_s,
        grp,
        route,
        cls,
        size["length_m"],
        size["width_m"],
        size["height_m"],
        v0,
        amax,
        np.zeros(n),
        np.zeros(n),
        np.zeros(n, np.int8),
    )


def _poisson_arrivals(
    groups: list[int], config: ScenarioConfig, rng: np.random.Generator
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Poisson arrivals of arrival_rate_vph per inbound lane over warm-up + duration."""
    t0, t1 = -config.warmup_s, config.duration_s
    rate = config.arrival_rate_vph / 3600.0
    arrive, group = [], []
    for g in groups:
        n = rng.poisson(rate * (t1 - t0) * 1.3) + 5
        t = t0 + np.cumsum(rng.exponential(1.0 / rate, n))
        t = t[t < t1]
        arrive.append(t)
        group.append(np.full(len(t), g))
    return np.concatenate(arrive), np.concatenate(group)


def _fixed_arrivals(
    groups: list[int], config: ScenarioConfig, rng: np.random.Generator
) -> tuple[FloatArray, NDArray[np.int64]]:
    """total_vehicles arrivals, uniform in time and over the inbound lanes, timed so that
    each reaches the middle of the site (arm_length_m at the desired speed) during the
    scene: sparse traffic of a known count."""
    n = int(config.total_vehicles or 0)
    reach_s = config.arm_length_m / config.desired_speed_mps
    lo = max(-config.warmup_s, -reach_s)
    hi = max(lo + 1.0, config.duration_s - reach_s)
    return rng.uniform(lo, hi, n), rng.choice(np.asarray(groups, np.int64), size=n)


def _choose_routes(
    routes: list[Route], group: NDArray[np.int64], turning_fraction: float, rng: np.random.Generator
) -> NDArray[np.int64]:
    """A route per vehicle: straight, or the lane's turn with probability turning_fraction."""
    out = np.empty(len(group), np.int64)
    u = rng.random(len(group))
    for g in np.unique(group):
        mine = group == g
        cand = [i for i, r in enumerate(routes) if r.group == g]
        straight = next(i for i in cand if routes[i].movement == "straight")
        turns = [i for i in cand if routes[i].movement != "straight"]
        out[mine] = straight
        if turns:
            pick = mine & (u < turning_fraction)
            out[pick] = rng.choice(turns, size=int(pick.sum()))
    return out


def _idm(
    v: FloatArray, v0: FloatArray, amax: FloatArray, gap_m: FloatArray, dv: FloatArray
) -> FloatArray:
    """Intelligent Driver Model acceleration (m/s^2)."""
    s_star = _STANDSTILL_GAP_M + np.maximum(
        0.0, v * _HEADWAY_S + v * dv / (2.0 * np.sqrt(amax * _COMFORT_DECEL_MPS2))
    )
    free = 1.0 - (v / np.maximum(v0, 0.1)) ** 4
    return amax * (free - (s_star / np.maximum(gap_m, 0.1)) ** 2)


class _RouteTable:
    """All routes concatenated on one axis so one np.interp serves every vehicle."""

    def __init__(self, routes: list[Route]) -> None:
        lengths = np.array([r.length_m for r in routes])
        self.offset = np.concatenate([[0.0], np.cumsum(lengths + 10.0)[:-1]])
        self.s = np.concatenate([o + r.s_m for o, r in zip(self.offset, routes, strict=True)])
        self.east = np.concatenate([r.east_m for r in routes])
        self.north = np.concatenate([r.north_m for r in routes])
        self.heading = np.concatenate([r.heading_rad for r in routes])
        self.cap = np.concatenate([r.speed_cap_mps for r in routes])
        self.length = lengths
        self.stop = np.array([r.stop_s_m for r in routes])
        self.signal_group = np.array([r.signal_group for r in routes])

    def at(self, values: FloatArray, route: NDArray[np.int64], s_m: FloatArray) -> FloatArray:
        return np.interp(self.offset[route] + s_m, self.s, values)


def _spawn(fleet: _Fleet, t_s: float, on_road: NDArray[np.int64]) -> None:
    """Put due vehicles on their lane when the last vehicle there has left room."""
    due = np.flatnonzero((fleet.state == 0) & (fleet.arrive_s <= t_s))
    for g in np.unique(fleet.group[due]):
        j = due[fleet.group[due] == g][0]
        ahead = on_road[fleet.group[on_road] == g]
        v = 0.9 * fleet.v0_mps[j]
        if len(ahead):
            last = ahead[np.argmin(fleet.s_m[ahead])]
            gap = fleet.s_m[last] - (fleet.length_m[last] + fleet.length_m[j]) / 2
            v = min(v, fleet.v_mps[last])
            if gap < _STANDSTILL_GAP_M + v * _HEADWAY_S + 1.0:
                continue
        fleet.state[j], fleet.s_m[j], fleet.v_mps[j] = 1, 0.0, v


def _accelerations(
    fleet: _Fleet,
    idx: NDArray[np.int64],
    table: _RouteTable,
    red: NDArray[np.bool_],
    amber: NDArray[np.bool_],
) -> FloatArray:
    """IDM acceleration of each vehicle in idx behind its leader and any closed stop line."""
    s, v, half = fleet.s_m[idx], fleet.v_mps[idx], fleet.length_m[idx] / 2
    order = np.lexsort((s, fleet.group[idx]))
    g_sorted = fleet.group[idx][order]
    same = np.append(g_sorted[1:] == g_sorted[:-1], False)
    lead_sorted = np.append(order[1:], 0)
    lead = np.empty_like(order)
    has = np.empty(len(idx), bool)
    lead[order], has[order] = lead_sorted, same
    gap = np.where(has, s[lead] - half[lead] - s - half, np.inf)
    dv = np.where(has, v - v[lead], 0.0)
    route = fleet.route[idx]
    v0 = np.minimum(fleet.v0_mps[idx], table.at(table.cap, route, s))
    acc = _idm(v, v0, fleet.amax_mps2[idx], gap, dv)
    stop_gap = table.stop[route] - (s + half)
    sg = table.signal_group[route]
    closed = (sg >= 0) & (stop_gap > -0.5)
    closed &= red[sg] | (amber[sg] & (stop_gap > v**2 / (2 * _AMBER_DECEL_MPS2)))
    acc_stop = _idm(v, v0, fleet.amax_mps2[idx], np.maximum(stop_gap, 0.1), v)
    return np.where(closed, np.minimum(acc, acc_stop), acc)


def simulate_traffic(
    routes: list[Route], config: ScenarioConfig, rng: np.random.Generator
) -> pd.DataFrame:
    """True vehicle states every dt_s over [0, duration_s], footprint centres in site ENU."""
    fleet, table = _draw_fleet(routes, config, rng), _RouteTable(routes)
    dt = config.dt_s
    k0, k1 = -round(config.warmup_s / dt), round(config.duration_s / dt)
    rec: list[tuple[float, NDArray[np.int64], FloatArray, FloatArray]] = []
    for k in range(k0, k1 + 1):
        t = round(k * dt, 6)
        _spawn(fleet, t, np.flatnonzero(fleet.state == 1))
        idx = np.flatnonzero(fleet.state == 1)
        if k >= 0 and len(idx):
            rec.append((t, idx, fleet.s_m[idx].copy(), fleet.v_mps[idx].copy()))
        if not len(idx):
            continue
        red, amber = signal_red(t, config.signal)
        acc = np.maximum(_accelerations(fleet, idx, table, red, amber), -9.0)
        v_new = np.maximum(fleet.v_mps[idx] + acc * dt, 0.0)
        fleet.s_m[idx] += 0.5 * (fleet.v_mps[idx] + v_new) * dt
        fleet.v_mps[idx] = v_new
        gone = idx[fleet.s_m[idx] > table.length[fleet.route[idx]]]
        fleet.state[gone] = 2
    return _states_frame(rec, fleet, table, routes, config)


def _states_frame(
    rec: list[tuple[float, NDArray[np.int64], FloatArray, FloatArray]],
    fleet: _Fleet,
    table: _RouteTable,
    routes: list[Route],
    config: ScenarioConfig,
) -> pd.DataFrame:
    """The recorded states as one DataFrame (vehicle ids from 1 in order of arrival)."""
    if not rec:
        raise ValueError("traffic: no vehicle on the road; raise arrival_rate_vph or duration_s")
    t = np.concatenate([np.full(len(i), tt) for tt, i, _, _ in rec])
    idx = np.concatenate([i for _, i, _, _ in rec])
    s = np.concatenate([x for _, _, x, _ in rec])
    v = np.concatenate([x for _, _, _, x in rec])
    route = fleet.route[idx]
    names = np.array([c.name for c in config.classes], dtype=object)
    return pd.DataFrame(
        {
            "timestamp": t,
            "vehicle_id": idx.astype(np.int64) + 1,
            "east_m": table.at(table.east, route, s),
            "north_m": table.at(table.north, route, s),
            "heading_deg": np.degrees(table.at(table.heading, route, s)) % 360.0,
            "speed_mps": v,
            "length_m": fleet.length_m[idx],
            "width_m": fleet.width_m[idx],
            "height_m": fleet.height_m[idx],
            "class": names[fleet.cls[idx]],
            "route": route.astype(np.int64),
            "movement": np.array([r.movement for r in routes], dtype=object)[route],
            "lane_group": fleet.group[idx].astype(np.int64),
            "s_m": s,
        }
    )
