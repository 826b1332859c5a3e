"""The localiser's per-track bookkeeping: rows sorted once by (track, time), read once.

``TrackRows`` / ``TrackIndex`` (motion), ``finite_rows``, ``factorize_ids``, the estimator's
sorted rows (``vehicles._sorted_rows``) and its output columns: each must give exactly
what the plain numpy / pandas expressions they replace give, on the edge cases (no rows,
one row, one track, single-row tracks, NaN positions, rows out of order).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.localize import motion
from roadsync.localize.motion import TrackRows, factorize_ids, finite_rows
from roadsync.localize.priors import PRIOR_COLUMNS, PRIOR_SD_COLUMNS, with_size_prior
from roadsync.localize.size import known_class, unknown_class
from roadsync.localize.smooth import smooth_tracks
from roadsync.localize.vehicles import _as_column, _flag_column, _sorted_rows


def _tracks(n_tracks: int, rows_per: int, rng: np.random.Generator):
    """Tracks driving at 5 m/s, some rows NaN, some tracks of one row; shuffled rows."""
    ids, times, pts = [], [], []
    for k in range(n_tracks):
        m = 1 if k % 3 == 2 else rows_per
        t = np.round(np.sort(rng.uniform(0.0, 10.0, m)), 1)
        p = np.stack([5.0 * t + 7.0 * k, np.full(m, 2.0 * k)], 1) + rng.normal(0, 0.05, (m, 2))
        ids += [f"t{k}"] * m
        times.append(t)
        pts.append(p)
    ids_a, t_a, p_a = np.array(ids, object), np.concatenate(times), np.concatenate(pts)
    p_a[rng.uniform(size=len(p_a)) < 0.05] = np.nan
    perm = rng.permutation(len(ids_a))
    return ids_a[perm], t_a[perm], p_a[perm]


def test_factorize_ids_is_pandas_factorize() -> None:
    rng = np.random.default_rng(0)
    cases = [
        np.zeros(0, np.int64),
        np.array([5]),
        np.array([3, 3, 3]),
        np.sort(rng.integers(-5, 50, 300)),  # sorted ints: the one-pass path
        rng.integers(0, 50, 300),  # unsorted ints
        np.array(["b", "a", "b", "c"], object),
    ]
    for ids in cases:
        expected = pd.factorize(ids)[0]
        got = factorize_ids(ids)
        assert got.dtype == np.intp
        assert np.array_equal(got, expected)


def test_finite_rows_is_isfinite_all() -> None:
    a = np.array([[0.0, 1.0], [np.nan, 1.0], [1.0, np.inf], [-np.inf, np.nan], [2.0, 3.0]])
    assert np.array_equal(finite_rows(a), np.isfinite(a).all(axis=1))
    assert finite_rows(np.zeros((0, 4))).shape == (0,)
    b = np.arange(12.0).reshape(3, 4)
    b[1, 3] = np.nan
    assert np.array_equal(finite_rows(b), [True, False, True])


def test_unique_inverse_is_numpy_unique() -> None:
    rng = np.random.default_rng(1)
    for key in (
        np.zeros(0, np.int64),
        np.array([7]),
        rng.integers(-3, 3, 500) * 1_000_003 + rng.integers(-3, 3, 500),
    ):
        u, inv = np.unique(key, return_inverse=True)
        u2, inv2 = motion._unique_inverse(key)
        assert np.array_equal(u, u2) and np.array_equal(inv, inv2)


@pytest.mark.parametrize("causal", [False, True])
def test_track_rows_in_any_order_give_the_sorted_answers(causal: bool) -> None:
    """The same rows shuffled and sorted by (track, time) give the same values per row
    (the sorted ones take the one-pass path: no order, no copies)."""
    rng = np.random.default_rng(2)
    ids, t, p = _tracks(7, 40, rng)
    order = np.lexsort((t, pd.factorize(ids)[0]))
    shuffled = TrackRows(ids, t)
    assert shuffled.order is not None
    ordered = TrackRows(ids[order], t[order])
    assert ordered.order is None
    values = np.where(rng.uniform(size=len(t)) < 0.5, np.nan, rng.normal(size=len(t)))
    reliable = rng.uniform(size=len(t)) < 0.7
    pairs = {
        "headings": (
            shuffled.headings(p, 10.0, causal=causal),
            ordered.headings(p[order], 10.0, causal=causal),
        ),
        "directions": (
            shuffled.directions(p, causal=causal),
            ordered.directions(p[order], causal=causal),
        ),
        "fill": (
            shuffled.fill_forward(values, backward=not causal),
            ordered.fill_forward(values[order], backward=not causal),
        ),
        "near": (
            shuffled.near_reliable(reliable, 1.0, after=not causal),
            ordered.near_reliable(reliable[order], 1.0, after=not causal),
        ),
        "bridge": (shuffled.bridge(p, reliable), ordered.bridge(p[order], reliable[order])),
    }
    for name, (got, want) in pairs.items():
        assert np.array_equal(got[order], want, equal_nan=True), name
    # the public functions are these
    assert np.array_equal(
        motion.track_headings(ids, t, p, 10.0, causal=causal),
        shuffled.headings(p, 10.0, causal=causal),
        equal_nan=True,
    )
    # a subset numbered again, as the functions on the subset's own ids
    keep = rng.uniform(size=len(t)) < 0.6
    assert np.array_equal(
        shuffled.subset(keep).directions(p[keep]),
        motion.travel_directions(ids[keep], t[keep], p[keep]),
        equal_nan=True,
    )
    assert np.array_equal(
        ordered.subset(keep[order]).directions(p[order][keep[order]]),
        motion.travel_directions(
            ids[order][keep[order]], t[order][keep[order]], p[order][keep[order]]
        ),
        equal_nan=True,
    )


def test_track_rows_of_no_row_one_row_and_one_track() -> None:
    empty = TrackRows(np.zeros(0, np.int64), np.zeros(0))
    assert len(empty) == 0 and empty.order is None
    assert empty.headings(np.zeros((0, 2)), 5.0).shape == (0,)
    assert empty.fill_forward(np.zeros(0)).shape == (0,)
    one = TrackRows(np.array(["a"], object), np.array([1.0]))
    assert np.array_equal(one.headings(np.array([[1.0, 2.0]]), 5.0), [5.0])
    assert np.array_equal(one.near_reliable(np.array([True]), 1.0), [True])
    t = np.arange(0.0, 5.0, 0.1)
    track = TrackRows(np.zeros(len(t), np.int64), t[::-1].copy())  # one track, backwards
    p = np.stack([3.0 * t[::-1], np.zeros(len(t))], 1)
    assert np.allclose(track.headings(p, 0.0), 90.0)
    assert np.array_equal(track.index.lo, np.zeros(len(t))) and (track.index.hi == len(t) - 1).all()


def test_smooth_tracks_in_order_is_smooth_tracks_shuffled() -> None:
    rng = np.random.default_rng(3)
    ids, t, p = _tracks(6, 60, rng)
    noise = rng.uniform(0.2, 1.0, len(t))
    codes = pd.factorize(ids)[0]
    order = np.lexsort((t, codes))
    a = smooth_tracks(ids, t, p, noise, lateral_m=0.5 * noise)
    b = smooth_tracks(codes[order], t[order], p[order], noise[order], lateral_m=0.5 * noise[order])
    for field in a.__dataclass_fields__:
        x, y = np.asarray(getattr(a, field))[order], np.asarray(getattr(b, field))
        assert np.array_equal(x, y, equal_nan=True), field
    full = smooth_tracks(codes[order], t[order], np.nan_to_num(p[order]), noise[order])
    assert (full.segment >= 0).all()


def test_sorted_rows_read_the_priors_and_classes_as_the_frame_functions() -> None:
    rng = np.random.default_rng(4)
    n = 200
    classes = np.array(["car", "Truck", "BUS", "tram", None, "van", "car"], object)
    tracks = pd.DataFrame(
        {
            "timestamp": np.round(rng.uniform(0, 20, n), 1),
            "track_id": rng.integers(0, 15, n).astype(str),
            "x1": rng.uniform(0, 100, n),
            "y1": rng.uniform(0, 100, n),
            "x2": rng.uniform(100, 200, n),
            "y2": rng.uniform(100, 200, n),
            "class": classes[rng.integers(0, len(classes), n)],
        }
    )
    ok = rng.uniform(size=n) < 0.8
    order, rows = _sorted_rows(tracks, ok)
    sub = tracks[ok]
    codes = pd.factorize(sub["track_id"].to_numpy())[0]
    expected_order = np.lexsort((sub["timestamp"].to_numpy(float), codes))
    assert order is not None and np.array_equal(order, expected_order)
    inner = sub.iloc[expected_order].reset_index(drop=True)
    prior = with_size_prior(inner)
    for k, c in enumerate(PRIOR_COLUMNS):
        assert np.array_equal(rows.prior[k], prior[c].to_numpy(float))
    for k, c in enumerate(PRIOR_SD_COLUMNS):
        assert np.array_equal(rows.spread[k], prior[c].to_numpy(float))
    inner_inferred = pd.DataFrame({"class": inner["class"].to_numpy()})
    assert np.array_equal(rows.unknown, unknown_class(inner_inferred))
    firsts = inner["class"].to_numpy()[np.r_[0, np.flatnonzero(np.diff(rows.tracks.codes)) + 1]]
    assert list(rows.known) == [known_class(str(x)) for x in firsts]
    assert len(rows.known) == len(np.unique(codes))
    assert np.array_equal(rows.boxes, inner[["x1", "y1", "x2", "y2"]].to_numpy(float))
    # without a class column: every row unknown, a car's prior
    _, rows2 = _sorted_rows(tracks.drop(columns="class"))
    assert rows2.unknown.all() and set(rows2.known) == {""}
    assert np.array_equal(rows2.prior[0], np.full(n, 4.6))


def test_output_columns_are_as_the_frame_infers_them() -> None:
    codes = np.array([0, 1, 2, 3, 0, 3], np.int8)
    got = pd.DataFrame({"flag": _flag_column(codes)})["flag"]
    names = np.array(["", "empty_box", "outside_image", "above_horizon"])[codes]
    expected = pd.DataFrame({"flag": names})["flag"]
    assert got.dtype == expected.dtype and got.equals(expected)
    for column in (
        pd.Series(["1", "2", None], dtype="str"),
        pd.Series([1, 2, 3]),
        pd.Series(["a", None, "b"], dtype=object),
        pd.Series(["a", None], dtype="string"),
    ):
        got = pd.DataFrame({"t": _as_column(column)})["t"]
        expected = pd.DataFrame({"t": column.to_numpy()})["t"]
        assert got.dtype == expected.dtype and got.equals(expected)
