"""Which way a vehicle goes: the sign of its heading of travel (issue 12's heading).

The localiser's heading is an axis (from the track's motion, the lane's) turned to the
way the vehicle goes. These tests build tracks (and their smoothed states) by hand, so
that each source of that way is checked on its own: the path over metres, a fragment's
uncertain velocity, the lane's one-way traffic, and a box cut by the border whose
smoothed velocity runs backwards.
"""

from __future__ import annotations

import numpy as np

from roadsync.localize.motion import lane_directions, travel_directions
from roadsync.localize.smooth import Smoothed
from roadsync.localize.vehicles import _travel_heading


def _wrap(d: np.ndarray) -> np.ndarray:
    return (np.asarray(d, float) + 180.0) % 360.0 - 180.0


def _lane(n_tracks: int, direction: float, north_m: float, rng: np.random.Generator):
    """Tracks driving east (direction +1) or west (-1) along y = north_m at 3 m/s for
    10 s at 10 Hz, 0.1 m of noise: (ids, times, points)."""
    t = np.arange(0.0, 10.0, 0.1)
    ids, times, pts = [], [], []
    for k in range(n_tracks):
        x = direction * (-15.0 + 3.0 * t) + 7.0 * k
        p = np.stack([x, np.full(len(t), north_m)], 1) + rng.normal(0, 0.1, (len(t), 2))
        ids += [f"{direction:+.0f}{north_m:.0f}-{k}"] * len(t)
        times.append(t)
        pts.append(p)
    return ids, times, pts


def test_travel_directions_are_the_way_the_path_went() -> None:
    rng = np.random.default_rng(0)
    ids, times, pts = _lane(2, +1.0, 0.0, rng)
    i2, t2, p2 = _lane(2, -1.0, 10.0, rng)
    t = np.arange(0.0, 10.0, 0.1)
    ids += i2 + ["stand"] * len(t)
    times += [*t2, t]
    pts += [*p2, np.tile([5.0, 5.0], (len(t), 1)) + rng.normal(0, 0.1, (len(t), 2))]
    ids_a, t_a, p_a = np.array(ids), np.concatenate(times), np.concatenate(pts)
    d = travel_directions(ids_a, t_a, p_a)
    east = ids_a.astype(str).astype("U2") == "+1"
    west = ids_a.astype(str).astype("U2") == "-1"
    # 3 m/s over +-1.5 s: 9 m, more than the 5 m asked, on every row away from the ends
    assert np.isfinite(d[east]).mean() > 0.8 and np.isfinite(d[west]).mean() > 0.8
    assert np.nanmax(np.abs(_wrap(d[east] - 90.0))) < 3.0
    assert np.nanmax(np.abs(_wrap(d[west] - 270.0))) < 3.0
    assert np.isnan(d[ids_a == "stand"]).all()  # 0.1 m of noise is not travel
    # causal: a row's way does not depend on its track's later rows
    c = travel_directions(ids_a, t_a, p_a, causal=True)
    later = east & (t_a > 5.0)
    moved = p_a.copy()
    moved[later] = moved[later][::-1]  # the later half driven backwards
    c2 = travel_directions(ids_a, t_a, moved, causal=True)
    early = ~later
    np.testing.assert_array_equal(c[early], c2[early])
    assert np.nanmax(np.abs(_wrap(c[east & (t_a > 3.0) & (t_a <= 5.0)] - 90.0))) < 3.0


def test_lane_directions_only_where_the_traffic_goes_one_way() -> None:
    rng = np.random.default_rng(1)
    # an eastbound lane at y = 0; at y = 40 a two-way road (both ways in the same cells)
    ids, times, pts = _lane(3, +1.0, 0.0, rng)
    i2, t2, p2 = _lane(3, +1.0, 40.0, rng)
    i3, t3, p3 = _lane(3, -1.0, 41.0, rng)
    ids_a = np.array(ids + i2 + i3)
    t_a = np.concatenate(times + t2 + t3)
    p_a = np.concatenate(pts + p2 + p3)
    d = travel_directions(ids_a, t_a, p_a)
    ok = np.isfinite(d)
    query = np.array([[0.0, 0.5], [0.0, 40.5], [0.0, 200.0]])
    lane = lane_directions(p_a[ok], d[ok], query)
    assert abs(_wrap(lane[0] - 90.0)) < 3.0
    assert np.isnan(lane[1])  # as many each way: no way
    assert np.isnan(lane[2])  # nothing near


def _smoothed(pos: np.ndarray, vel: np.ndarray, vel_sd: np.ndarray) -> Smoothed:
    n = len(pos)
    return Smoothed(
        position_en=pos,
        velocity_en=vel,
        sd_m=np.full((n, 2), 0.2),
        velocity_sd_mps=np.column_stack([vel_sd, vel_sd]),
        axis_en=np.tile([1.0, 0.0], (n, 1)),
        z2=np.ones(n),
        segment=np.zeros(n, np.int64),
    )


def _road(heading_deg: float, origin: tuple[float, float], tag: str, rng: np.random.Generator):
    """Three vehicles along ``heading_deg`` through ``origin``, 3 m/s for 10 s at 10 Hz
    (0.1 m of noise): ids, times, positions, velocities."""
    u = np.array([np.sin(np.radians(heading_deg)), np.cos(np.radians(heading_deg))])
    t = np.arange(0.0, 10.0, 0.1)
    ids, times, pos = [], [], []
    for k in range(3):
        s = -15.0 + 3.0 * t + 7.0 * (k - 1)
        pos.append(np.asarray(origin) + s[:, None] * u + rng.normal(0, 0.1, (len(t), 2)))
        ids += [f"{tag}{k}"] * len(t)
        times.append(t)
    n = len(ids)
    return np.array(ids), np.concatenate(times), np.concatenate(pos), np.tile(3.0 * u, (n, 1))


def test_the_way_of_a_fragment_a_lone_box_and_a_cut_entry() -> None:
    """Roads along the 45-225 degree axis (whose sign-free axis reads 45): (a) a
    fragment of 4 rows on a two-way road, whose velocity (4 m/s towards 225, 3 m/s of
    error: under twice its error) is the only thing that tells its way; (b) a single
    box, no velocity, in a lane whose traffic all goes towards 225; (c) a vehicle that
    enters cut by the image's border (2 s of cut rows whose smoothed velocity runs
    backwards, towards 225, sure) and then drives on towards 45, whole, over 20 m."""
    rng = np.random.default_rng(2)
    parts = [
        _road(45.0, (0.0, 0.0), "up", rng),
        _road(225.0, (0.0, 0.0), "down", rng),  # the two-way road
        _road(225.0, (300.0, 0.0), "lane", rng),  # one way
    ]
    u = np.array([np.sin(np.radians(45.0)), np.cos(np.radians(45.0))])
    tf = np.arange(4) * 0.1
    frag_pos = (5.0 - 4.0 * tf[:, None]) * u  # 4 m/s towards 225
    parts.append((np.array(["frag"] * 4), tf, frag_pos, np.tile(-4.0 * u, (4, 1))))
    parts.append((np.array(["lone"]), np.array([5.0]), np.array([[300.0, 0.0]]), np.zeros((1, 2))))
    tc = np.arange(0.0, 9.0, 0.1)
    vc = np.tile(3.0 * u, (len(tc), 1))
    cut_c = tc < 2.0
    vc[cut_c] = -3.0 * u
    pc = np.array([-300.0, -300.0]) + (3.0 * tc)[:, None] * u
    parts.append((np.array(["entry"] * len(tc)), tc, pc, vc))
    ids = np.concatenate([p[0] for p in parts])
    times = np.concatenate([p[1] for p in parts])
    pos = np.concatenate([p[2] for p in parts])
    vel = np.concatenate([p[3] for p in parts])
    vel_sd = np.where(ids == "frag", 3.0, np.where(ids == "lone", 50.0, 0.1))
    weak = (ids == "entry") & np.isin(times, tc[cut_c])
    heading, own = _travel_heading(ids, times, _smoothed(pos, vel, vel_sd), 0.0, False, weak)
    assert np.abs(_wrap(heading[ids == "frag"] - 225.0)).max() < 3.0
    assert np.abs(_wrap(heading[ids == "lone"] - 225.0)).max() < 3.0
    entry = ids == "entry"
    assert np.abs(_wrap(heading[entry] - 45.0)).max() < 3.0
    assert not own[entry & weak].any()  # its backward velocity is not taken
    assert own[entry & ~weak].all()
    for tag, way in (("up", 45.0), ("down", 225.0), ("lane", 225.0)):
        sel = np.char.startswith(ids.astype(str), tag)
        assert np.abs(_wrap(heading[sel] - way)).max() < 1.0, tag


def test_a_fragment_goes_its_lane_way_a_long_track_its_own() -> None:
    """A one-way lane towards 225 degrees. (a) A fragment of 5 rows in it whose velocity
    points against the lane at twice its error (3 m/s towards 45, 1.5 m/s of error: a
    real tracker's entering or re-identified box jitters like that) goes the lane's
    way: many vehicles' paths over metres outweigh half a second of one box's
    velocity. (b) A vehicle that drives the wrong way along a lane over 20 m keeps its
    own way: its path says so. (c) Causally the fragment keeps its velocity's way."""
    rng = np.random.default_rng(3)
    lane = _road(225.0, (300.0, 0.0), "lane", rng)
    u = np.array([np.sin(np.radians(45.0)), np.cos(np.radians(45.0))])
    tf = np.arange(5) * 0.1
    frag_pos = np.array([300.0, 0.0]) + (2.0 + 3.0 * tf)[:, None] * u
    frag = (np.array(["frag"] * 5), tf, frag_pos, np.tile(3.0 * u, (5, 1)))
    tw = np.arange(0.0, 8.0, 0.1)
    wrong_pos = np.array([600.0, 0.0]) + (-12.0 + 3.0 * tw)[:, None] * u
    wrong = (np.array(["wrong"] * len(tw)), tw, wrong_pos, np.tile(3.0 * u, (len(tw), 1)))
    other = _road(225.0, (600.0, 0.0), "lane-b", rng)  # the same lane, farther along
    parts = [lane, frag, wrong, other]
    ids = np.concatenate([p[0] for p in parts])
    times = np.concatenate([p[1] for p in parts])
    pos = np.concatenate([p[2] for p in parts])
    vel = np.concatenate([p[3] for p in parts])
    vel_sd = np.where(ids == "frag", 1.5, 0.1)
    weak = np.zeros(len(ids), bool)
    heading, _ = _travel_heading(ids, times, _smoothed(pos, vel, vel_sd), 0.0, False, weak)
    assert np.abs(_wrap(heading[ids == "frag"] - 225.0)).max() < 3.0
    assert np.abs(_wrap(heading[ids == "wrong"] - 45.0)).max() < 3.0
    sel = np.char.startswith(ids.astype(str), "lane")
    assert np.abs(_wrap(heading[sel] - 225.0)).max() < 1.0
    # causal: where vehicles enter the view the lanes hold mostly the traffic leaving
    # it, so there the velocity at twice its error comes before the lane
    smoothed = _smoothed(pos, vel, vel_sd)
    heading, _ = _travel_heading(ids, times, smoothed, 0.0, True, weak)
    assert np.abs(_wrap(heading[ids == "frag"] - 45.0)).max() < 3.0
