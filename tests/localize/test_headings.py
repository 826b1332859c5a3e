"""The heading of travel where the velocity of the moment does not tell it (issue 12's
heading): a queued vehicle whose long track turns at one end, a lone box on a two-way
road, and a straight track whose first rows' velocity turns while it seems sure. Tracks
(and their smoothed states) are built by hand, as in ``test_travel``.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_travel import _smoothed, _wrap

from roadsync.localize.motion import lane_directions, nearest_directions, track_headings
from roadsync.localize.vehicles import _travel_heading


def _queued_bus(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A bus that comes in going west (270 degrees) at 3 m/s for 2 s, stands 28 s, moves
    off west, turns right on a quarter circle of 8 m and drives 190 m north at 10 m/s
    (10 Hz, 5 cm of noise): times, positions, true headings."""
    t_in = np.arange(0.0, 2.0, 0.1)
    come = np.stack([12.0 - 3.0 * t_in, np.zeros(len(t_in))], 1)
    stand = np.tile(come[-1] + [-0.1, 0.0], (280, 1))
    turn_s = np.arange(0.0, 0.5 * np.pi * 8.0, 0.5)  # 5 m/s along the arc
    centre = stand[-1] + [0.0, 8.0]
    ang = turn_s / 8.0
    arc = centre + 8.0 * np.stack([-np.sin(ang), -np.cos(ang)], 1)
    north = arc[-1] + np.stack([np.zeros(190), 1.0 + np.arange(190.0)], 1)
    pos = np.concatenate([come, stand, arc, north])
    heading = np.concatenate(
        [np.full(len(come) + len(stand), 270.0), 270.0 + np.degrees(ang), np.zeros(len(north))]
    )
    t = np.arange(len(pos)) * 0.1
    return t, pos + rng.normal(0.0, 0.05, pos.shape), heading % 360.0


def test_a_queued_vehicle_stands_along_the_way_it_came() -> None:
    """Its track runs 190 m straight north after a turn of 8 m at one end, so its axis
    is long and its minor axis under a tenth of it: taken as a straight track's, the
    standing bus pointed north, 90 degrees off (the default scene's queued bus, seed 0,
    cam-south: 73 % of that camera's squared heading error). A straight track's axis
    gives a standing row its heading only where it agrees with the heading the vehicle
    had when it last moved (within ``STRAIGHT_AGREE_DEG``); here the standing rows take
    the heading it came in with."""
    t, pos, truth = _queued_bus(np.random.default_rng(0))
    heading = track_headings(np.zeros(len(t)), t, pos, 0.0)
    standing = (t >= 2.0) & (t < 28.5)  # the last 1.5 s see the turn ahead in their window
    assert np.abs(_wrap(2.0 * (heading[standing] - truth[standing])) / 2.0).max() < 10.0
    # a track that does run straight keeps its axis
    rng = np.random.default_rng(1)
    tt = np.arange(0.0, 30.0, 0.1)
    x = np.where(tt < 5.0, 2.0 * tt, 10.0)  # moves 10 m east, then stands 25 s
    line = np.stack([x, 0.3 * x], 1) + rng.normal(0.0, 0.05, (len(tt), 2))
    h = track_headings(np.zeros(len(tt)), tt, line, 0.0)
    axis = np.degrees(np.arctan2(1.0, 0.3))
    assert np.abs(_wrap(2.0 * (h - axis)) / 2.0).max() < 2.0


def _lanes(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A two-way road along east: eastbound at north 0, westbound at north 3.5, four
    vehicles each at 8 m/s for 10 s (10 Hz, 0.2 m of noise): ids, times, positions,
    velocities."""
    t = np.arange(0.0, 10.0, 0.1)
    ids, times, pos, vel = [], [], [], []
    for way, north in ((1.0, 0.0), (-1.0, 3.5)):
        for k in range(4):
            x = way * (-40.0 + 8.0 * t) + 9.0 * k
            pos.append(np.stack([x, np.full(len(t), north)], 1) + rng.normal(0, 0.2, (len(t), 2)))
            vel.append(np.tile([8.0 * way, 0.0], (len(t), 1)))
            ids += [f"{way:+.0f}-{k}"] * len(t)
            times.append(t)
    return np.array(ids), np.concatenate(times), np.concatenate(pos), np.concatenate(vel)


def test_a_lone_box_on_a_two_way_road_goes_its_lane_way() -> None:
    """The lane cells (metres wide, to hold many vehicles) take in both directions of a
    two-way road, so they tell a lone box nothing, and its sign-free axis read east for
    either lane (the class-free and default scenes' single boxes of seed 0: 31-34 % of
    a camera's squared heading error, turned by 180 degrees). The rows within half a
    lane of it say which way it goes; a fragment's rows vote together. A track whose
    boxes are all cut by the border is placed metres off (here in the other lane): not
    its place but its velocity tells its way (class-free seed 4, cam-east: a trailer cut
    for its whole track took the other lane's way, 5.3 -> 7.2 degrees RMS)."""
    ids, times, pos, vel = _lanes(np.random.default_rng(2))
    lone = (np.array(["lone"]), np.array([4.0]), np.array([[3.0, 3.6]]), np.zeros((1, 2)))
    tf = 4.0 + 0.1 * np.arange(3)
    frag_pos = np.array([[-5.0, 0.1], [-4.9, -0.1], [-4.8, 0.0]])
    frag = (np.array(["frag"] * 3), tf, frag_pos, np.zeros((3, 2)))  # no sure velocity
    tc = 6.0 + 0.1 * np.arange(10)
    cut_pos = np.stack([20.0 + 3.0 * (tc - 6.0), np.full(10, 3.5)], 1)  # in the other lane
    cut = (np.array(["cut"] * 10), tc, cut_pos, np.tile([3.0, 0.0], (10, 1)))
    ids = np.concatenate([ids, lone[0], frag[0], cut[0]])
    times = np.concatenate([times, lone[1], frag[1], cut[1]])
    pos = np.concatenate([pos, lone[2], frag[2], cut[2]])
    vel = np.concatenate([vel, lone[3], frag[3], cut[3]])
    vel_sd = np.where(np.isin(ids, ["lone", "frag"]), 50.0, 0.1)
    road = ~np.isin(ids, ["lone", "frag", "cut"])
    way = np.where(np.char.startswith(ids.astype(str), "+"), 90.0, 270.0)
    assert np.isnan(lane_directions(pos[road], way[road], pos[~road])).all()
    q = np.isin(ids, ["lone", "frag"])
    near = nearest_directions(pos[road], way[road], pos[q], ids[q])
    np.testing.assert_allclose(_wrap(near - np.array([270.0, 90.0, 90.0, 90.0])), 0.0, atol=1.0)
    weak = ids == "cut"
    heading, _ = _travel_heading(ids, times, _smoothed(pos, vel, vel_sd), 0.0, False, weak)
    assert abs(_wrap(heading[ids == "lone"] - 270.0)[0]) < 5.0
    assert np.abs(_wrap(heading[ids == "frag"] - 90.0)).max() < 5.0
    assert np.abs(_wrap(heading[ids == "cut"] - 90.0)).max() < 5.0


def test_a_straight_track_keeps_its_axis_where_its_first_velocity_turns() -> None:
    """A vehicle drives 100 m east at 5 m/s; its first second's velocity turns up to 60
    degrees north while its error is small (the real tracker's boxes entering the
    view: 84-95 % of three cameras' squared heading error in a track's first or last
    second, seed 0). Its rows keep to the line, so they take the track's axis. A
    vehicle that turns at its track's start (a quarter circle of 10 m, then 100 m
    north) keeps its velocity's heading through the turn."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 20.0, 0.1)
    pos = np.stack([5.0 * t, np.zeros(len(t))], 1) + rng.normal(0.0, 0.05, (len(t), 2))
    bend = np.radians(np.clip(60.0 * (1.0 - t), 0.0, None))  # 60 degrees at the start
    vel = 5.0 * np.stack([np.cos(bend), np.sin(bend)], 1)
    ang = np.arange(0.0, 0.5 * np.pi, 0.05)
    arc = np.stack([10.0 * (1.0 - np.cos(ang)), 10.0 * np.sin(ang)], 1) + np.array([1000.0, 0.0])
    arc_vel = 5.0 * np.stack([np.sin(ang), np.cos(ang)], 1)
    north = arc[-1] + np.stack([np.zeros(200), 0.5 * (1.0 + np.arange(200.0))], 1)
    turn_pos = np.concatenate([arc, north])
    turn_vel = np.concatenate([arc_vel, np.tile([0.0, 5.0], (200, 1))])
    turn_truth = np.concatenate([np.degrees(np.arctan2(arc_vel[:, 0], arc_vel[:, 1])),
                                 np.zeros(200)])  # fmt: skip
    tt = np.arange(len(turn_pos)) * 0.1
    ids = np.array(["line"] * len(t) + ["turn"] * len(tt))
    times = np.concatenate([t, tt])
    heading, own = _travel_heading(
        ids,
        times,
        _smoothed(np.concatenate([pos, turn_pos]), np.concatenate([vel, turn_vel]),
                  np.full(len(ids), 0.05)),
        0.0,
        False,
        np.zeros(len(ids), bool),
    )  # fmt: skip
    line = ids == "line"
    assert np.abs(_wrap(heading[line] - 90.0)).max() < 1.0
    assert own[line].all()  # its velocity is sure: the rows still size the vehicle
    turning = ids == "turn"
    assert np.abs(_wrap(heading[turning] - turn_truth)).max() < 1.0


def test_causal_rows_do_not_hear_their_later_rows_on_a_two_way_road() -> None:
    """Causally, a fragment's first rows have the same heading wherever its later rows
    go (the nearest rows' steps pool a track's rows, so they are not causal steps)."""
    ids, times, pos, vel = _lanes(np.random.default_rng(2))

    def early(later_north: float) -> np.ndarray:
        k = np.arange(20)
        frag = np.stack([-5.0 + 0.01 * k, np.where(k < 5, 0.0, later_north)], 1)
        all_ids = np.concatenate([ids, ["frag"] * 20])
        t = np.concatenate([times, 4.0 + 0.1 * k])
        p = np.concatenate([pos, frag])
        v = np.concatenate([vel, np.zeros((20, 2))])
        sd = np.where(all_ids == "frag", 50.0, 0.1)
        weak = np.zeros(len(all_ids), bool)
        h, _ = _travel_heading(all_ids, t, _smoothed(p, v, sd), 0.0, True, weak)
        return h[all_ids == "frag"][:5]

    np.testing.assert_array_equal(early(0.0), early(3.5))


@pytest.mark.parametrize(("radius_m", "length_m"), [(30.0, 20.0), (20.0, 14.0), (60.0, 30.0)])
def test_a_short_turn_is_no_straight_track(radius_m: float, length_m: float) -> None:
    """A piece of a turn that keeps within 0.5 m of its chord (a 20 m piece of a 30 m
    radius) keeps its own tangent headings, not one axis for all its rows."""
    s = np.arange(0.0, length_m, 0.8)  # 10 Hz at 8 m/s
    ang = s / radius_m
    pos = np.stack([radius_m * np.sin(ang), radius_m * (1 - np.cos(ang))], 1)
    true = (90.0 - np.degrees(ang)) % 360.0
    vel = 8.0 * np.stack([np.cos(ang), np.sin(ang)], 1)
    ids, t = np.zeros(len(s)), 0.1 * np.arange(len(s))
    smoothed = _smoothed(pos, vel, np.full(len(s), 0.05))
    h, _ = _travel_heading(ids, t, smoothed, 0.0, False, np.zeros(len(s), bool))
    assert np.max(np.abs(_wrap(h - true))) < 1.0


@pytest.mark.parametrize("standing", [0.0, 0.9])
def test_a_turn_between_two_stops_is_no_straight_track(standing: float) -> None:
    """A vehicle that stands at both ends of a 30 m piece of a turn (its ends 6 degrees
    off its chord) puts most rows on the chord: still no straight track; the same rows
    on a line are one."""
    from roadsync.localize.motion import TrackIndex, straight_axes_sorted

    n, length, turn = 1000, 30.0, np.radians(6.0)
    moving = int((1.0 - standing) * n)
    ends = (n - moving) // 2
    s = np.r_[np.full(ends, -length / 2), np.linspace(-length / 2, length / 2, moving)]
    s = np.r_[s, np.full(n - len(s), length / 2)]
    radius = length / (2.0 * turn)
    arc = np.c_[radius * np.sin(s / radius), radius * (1.0 - np.cos(s / radius))]
    line = np.c_[s, np.zeros(n)]
    index = TrackIndex(np.zeros(n, np.intp), 0.1 * np.arange(n))
    assert np.isnan(straight_axes_sorted(index, arc)[0]).all()
    axis = straight_axes_sorted(index, line)[0]
    assert np.allclose(np.abs(((axis - 90.0) + 90.0) % 180.0 - 90.0), 0.0, atol=1e-6)


def _cells_brute_force(pts, heading, t, query, qt, cell, signed, agreement):
    """The past traffic around each query by explicit integer cells (no keys, no sorting,
    no searchsorted): the rows of the 3 x 3 cells around the query's cell at or before
    its time."""
    c = np.floor(pts / cell).astype(np.int64)
    qc = np.floor(np.nan_to_num(query) / cell).astype(np.int64)
    angle = np.radians((1.0 if signed else 2.0) * heading)
    out = np.full(len(query), np.nan)
    for i in range(len(query)):
        near = (np.abs(c - qc[i]) <= 1).all(axis=1) & (t <= qt[i])
        cs, sn = np.cos(angle[near]).sum(), np.sin(angle[near]).sum()
        length = np.hypot(cs, sn)
        if np.isfinite(query[i]).all() and length > 1e-9:
            if not signed or length >= agreement * near.sum():
                out[i] = (1.0 if signed else 0.5) * np.degrees(np.arctan2(sn, cs))
    return out


@pytest.mark.parametrize("signed", [True, False], ids=["lane-way", "lane-axis"])
def test_the_traffic_by_then_is_the_traffic_before_each_query(signed: bool) -> None:
    """With times, a query hears only the rows at or before its own time in the 3 x 3
    cells around its own: as a brute force over explicit cells finds them (negative
    cells, points on cell edges, ties, a query with no time or an infinite one)."""
    from roadsync.localize.motion import _flow_headings

    rng = np.random.default_rng(3)
    pts = np.round(rng.uniform(-30.0, 30.0, (3000, 2)) / 2.0) * 2.0  # many on edges
    heading = np.where(pts[:, 0] > 0, 90.0, 270.0) + rng.normal(0.0, 20.0, 3000)
    t = np.round(rng.uniform(0.0, 20.0, 3000))  # many ties
    query = np.round(rng.uniform(-34.0, 34.0, (300, 2)) / 2.0) * 2.0
    qt = np.round(rng.uniform(-1.0, 21.0, 300))
    qt[:3], qt[3:6], qt[6:9] = -np.inf, np.nan, np.inf
    query[9:12] = np.nan
    agreement = 0.8 if signed else 0.0
    got = _flow_headings(
        pts, heading, query, 4.0, signed=signed, min_agreement=agreement, times=t, query_times=qt
    )
    want = _cells_brute_force(pts, heading, t, query, qt, 4.0, signed, agreement)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    both = np.isfinite(got)
    assert both.sum() > 100 and np.abs(_wrap(got[both] - want[both])).max() < 1e-7
    assert np.isnan(got[:6]).all() and np.isfinite(got[6:9]).all()


def test_a_causal_heading_follows_a_turn_from_its_latest_sure_chord() -> None:
    """Causal: the heading of the way the vehicle came over the shortest chord the noise
    allows (2 m at least), not over a fixed few seconds: on a right turn of 15 m radius
    at 6 m/s the chord of 3 s (18 m: 69 degrees of turn) lagged by half of that."""
    rng = np.random.default_rng(5)
    dt, v, radius = 0.1, 6.0, 15.0
    s = np.arange(0.0, 0.5 * np.pi * radius + 30.0, v * dt)
    straight = s < 30.0
    ang = np.where(straight, 0.0, (s - 30.0) / radius)
    east = np.where(straight, 0.0, radius * (1.0 - np.cos(ang)))
    north = np.where(straight, s, 30.0 + radius * np.sin(ang))
    pos = np.stack([east, north], 1) + rng.normal(0.0, 0.05, (len(s), 2))
    t = np.arange(len(s)) * dt
    truth = np.degrees(ang)  # 0 (north) turning to 90 (east)
    ids = np.zeros(len(t), int)
    got = track_headings(ids, t, pos, 180.0, causal=True)
    turning = ~straight & (t > t[~straight][0] + 1.0)
    err = np.abs(_wrap(got - truth))[turning]
    # a chord of 2 m spans 7.6 degrees of this turn: it lags by about half of that
    assert np.sqrt(np.mean(err**2)) < 6.0
    # the first rows, before the vehicle has gone 2 m: the default (nothing before)
    assert np.all(got[t < 0.2] == 180.0)
    # and with the rows' noise given, the chord is long enough for it (6 sigma)
    noisy = track_headings(ids, t, pos, 180.0, causal=True, noise_m=np.full(len(t), 1.0))
    np.testing.assert_array_equal(
        track_headings(ids, t, pos, 180.0, causal=True, noise_m=1.0), noisy
    )
    assert np.all(noisy[t < 1.3] == 180.0)  # 8.5 m not yet gone
    assert np.all(np.abs(_wrap(noisy[(t > 1.6) & straight])) < 3.0)  # then the way it went


def test_a_causal_heading_nothing_tells_is_turned_to_the_way_known() -> None:
    """Causal: a slow vehicle (0.3 m/s south, under the chord's 2 m in its 1 s) whose
    track tells no axis takes the camera's heading (0), turned to the way its velocity
    says it goes (180), as the smoothed mode does (a review found it left at 0)."""
    n = 10
    t = np.arange(n) * 0.1
    pos = np.stack([np.zeros(n), 20.0 - 0.3 * t], 1)
    vel = np.tile([0.0, -0.3], (n, 1))
    smoothed = _smoothed(pos, vel, np.full(n, 0.1))
    ids, weak = np.zeros(n, int), np.zeros(n, bool)
    for causal in (True, False):
        h, _ = _travel_heading(ids, t, smoothed, 0.0, causal, weak)
        assert np.all(np.abs(_wrap(h - 180.0)) < 1e-6), (causal, h)


def _bus_boxes(cam, centre, axis, bias=(0.0, 0.0, 0.0, 0.0)):
    """The detected box of a bus standing at ``centre`` along ``axis``: its 3D box's
    bounding box through the camera's lens, with the detector's bias added."""
    from roadsync.geometry.boxes import project_boxes

    size = np.array([[12.0, 2.55, 3.2]])
    box = project_boxes(cam, np.array([centre]), np.array([axis]), size, lens=bool(cam.dist))
    w, h = box[:, 2] - box[:, 0], box[:, 3] - box[:, 1]
    bl, bt, br, bb = bias  # each edge outwards by that share of the box's width or height
    return box + np.column_stack([-bl * w, -bt * h, br * w, bb * h]), size


@pytest.mark.parametrize("true_axis", [90.0, 60.0, 120.0, 160.0])
@pytest.mark.parametrize("lens", [False, True], ids=["pinhole", "lens-and-bias"])
def test_a_standing_vehicle_s_axis_from_its_box_shape(true_axis: float, lens: bool) -> None:
    """A bus standing 43 m from a camera that looks north, 20 degrees off its axis: its
    box is the bounding box of its 3D box, so across the line of sight it is wider than
    end-on. The shape gives its axis, or its mirror image about the line of sight (a box
    seen from one side shows the same turned either way): not the negated axis, not the
    camera's. With a lens and a detector that pads every edge, the same."""
    from roadsync.geometry.camera import PinholeCamera, ideal_boxes
    from roadsync.localize.vehicles import _shape_axes

    dist = (-0.18, 0.02, 0.0, 0.0) if lens else ()
    bias = (0.03, 0.02, 0.04, 0.01) if lens else (0.0, 0.0, 0.0, 0.0)
    cam = PinholeCamera(1920, 1080, 1400.0, 0.0, 10.0, 0.0, 8.0, dist=dist)
    centre = (15.0, 40.0)
    box, size = _bus_boxes(cam, centre, true_axis, bias)
    got = _shape_axes(cam, box, ideal_boxes(cam, box), bias, size)[0]
    los = np.degrees(np.arctan2(*centre))
    off = min(abs(_wrap(2.0 * (got - a)) / 2.0) for a in (true_axis, 2.0 * los - true_axis))
    assert off <= 7.5, (got, true_axis, 2.0 * los - true_axis)


def test_a_box_shape_says_nothing_end_on_or_cut() -> None:
    """End-on along the camera's own axis the camera's heading explains the box: no
    answer; a box the image border cuts shows no shape: no answer."""
    from roadsync.geometry.camera import PinholeCamera
    from roadsync.localize.vehicles import _shape_axes

    cam = PinholeCamera(1920, 1080, 1400.0, 0.0, 10.0, 0.0, 8.0)
    box, size = _bus_boxes(cam, (1.5, 40.0), 0.0)
    assert np.isnan(_shape_axes(cam, box, box, (0.0, 0.0, 0.0, 0.0), size)[0])
    box, size = _bus_boxes(cam, (-22.0, 40.0), 90.0)  # across, half out of the left edge
    assert box[0, 0] < 0.0
    cut = np.clip(box, 0.0, [1920.0, 1080.0, 1920.0, 1080.0])
    assert np.isnan(_shape_axes(cam, cut, cut, (0.0, 0.0, 0.0, 0.0), size)[0])
    # ... unless its size is known (its class's): then its whole edges still tell
    known = _shape_axes(cam, cut, cut, (0.0, 0.0, 0.0, 0.0), size, cut_ok=np.array([True]))[0]
    los = np.degrees(np.arctan2(-22.0, 40.0))
    assert min(abs(_wrap(2.0 * (known - a)) / 2.0) for a in (90.0, 2.0 * los - 90.0)) <= 7.5


def test_a_causal_queued_bus_across_the_view_is_turned_by_its_shape() -> None:
    """A bus queued across the view from a call's first row (no traffic seen there, no
    motion of its own): causally its heading is the axis of its box's shape (or its
    mirror), not the camera's heading 90 degrees off, and it is placed accordingly."""
    import pandas as pd

    from roadsync.geometry.camera import PinholeCamera
    from roadsync.localize.vehicles import estimate_vehicles

    cam = PinholeCamera(1920, 1080, 1400.0, 0.0, 10.0, 0.0, 8.0)
    centre = (15.0, 40.0)
    box, _ = _bus_boxes(cam, centre, 90.0)
    n = 50
    rng = np.random.default_rng(4)
    boxes = box + rng.normal(0.0, 0.5, (n, 4))
    tracks = pd.DataFrame(
        {"timestamp": np.arange(n) * 0.1, "track_id": "bus", "class": "bus"}
        | {c: boxes[:, k] for k, c in enumerate(("x1", "y1", "x2", "y2"))}
    )
    est = estimate_vehicles(cam, tracks, causal=True)
    los = np.degrees(np.arctan2(*centre))
    off = np.minimum(
        np.abs(_wrap(2.0 * (est.heading_deg - 90.0)) / 2.0),
        np.abs(_wrap(2.0 * (est.heading_deg - (2.0 * los - 90.0))) / 2.0),
    )
    assert np.median(off) <= 7.5, est.heading_deg[:5]
    true = np.hypot(est.position_en[:, 0] - centre[0], est.position_en[:, 1] - centre[1])
    assert np.median(true) < 1.5
