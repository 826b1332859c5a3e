"""localize_tracks with the vehicle estimated from its track: the contract's optional
columns, their invariances and their errors against the generator's truth (true camera,
so the localiser alone is judged)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.localize import localize_tracks
from roadsync.localize.vehicles import EXTRA_COLUMNS
from roadsync.sim import simulate_to
from roadsync.sim.truth_eval import Truth, camera_truth_rows, localised_rows, oracle_camera


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Truth, str]:
    site = simulate_to(tmp_path_factory.mktemp("loc") / "s", preset="default", seed=1)
    return Truth(site.parent), "cam-north"


def _rows(scene: tuple[Truth, str]) -> tuple[Truth, pd.DataFrame]:
    truth, cam = scene
    return truth, camera_truth_rows(truth, cam)


def _tracks(rows: pd.DataFrame) -> pd.DataFrame:
    return rows[["timestamp", "track_id", "x1", "y1", "x2", "y2", "score", "class"]]


def test_every_localised_row_has_the_optional_columns(scene: tuple[Truth, str]) -> None:
    truth, rows = _rows(scene)
    cam = oracle_camera(truth, scene[1])
    out = localize_tracks(cam, _tracks(rows))
    assert list(out.columns[:4]) == ["timestamp", "track_id", "lat", "lon"]
    placed = out["lat"].notna()
    for c in EXTRA_COLUMNS:
        assert out.loc[placed, c].notna().all(), c
        assert out.loc[~placed, c].isna().all(), c
    assert (out.loc[placed, "sigma_m"] > 0).all()
    assert out.loc[placed, "heading_deg"].between(0.0, 360.0).all()
    per_box = localize_tracks(cam, _tracks(rows), smooth=False)
    assert per_box["speed_mps"].isna().all()  # no velocity box by box
    assert per_box.loc[placed, "sigma_m"].notna().all()


def test_row_order_does_not_matter(scene: tuple[Truth, str]) -> None:
    truth, rows = _rows(scene)
    cam = oracle_camera(truth, scene[1])
    tracks = _tracks(rows).iloc[:4000]
    base = localize_tracks(cam, tracks)
    perm = np.random.default_rng(0).permutation(len(tracks))
    shuffled = localize_tracks(cam, tracks.iloc[perm]).iloc[np.argsort(perm)]
    # the same rows, to the rounding of sums taken in another order
    np.testing.assert_allclose(shuffled["east_m"], base["east_m"], atol=1e-3)
    np.testing.assert_allclose(shuffled["north_m"], base["north_m"], atol=1e-3)
    for c in EXTRA_COLUMNS:
        np.testing.assert_allclose(
            shuffled[c].to_numpy(float), base[c].to_numpy(float), rtol=1e-3, atol=1e-3
        )


def test_causal_rows_do_not_depend_on_the_later_rows_of_their_track(
    scene: tuple[Truth, str],
) -> None:
    truth, rows = _rows(scene)
    cam = oracle_camera(truth, scene[1])
    tracks = _tracks(rows).reset_index(drop=True)
    # a long moving track; its boxes after its middle moved 40 px right
    moving = rows.groupby("track_id")["true_speed_mps"].min()
    counts = tracks["track_id"].value_counts()
    tid = next(t for t in counts.index if moving.get(t, 0.0) > 3.0 and counts[t] >= 60)
    sel = np.flatnonzero((tracks["track_id"] == tid).to_numpy())
    cut_t = tracks.loc[sel, "timestamp"].median()
    later = sel[tracks.loc[sel, "timestamp"].to_numpy() > cut_t]
    changed = tracks.copy()
    changed.loc[later, ["x1", "x2"]] += 40.0
    a = localize_tracks(cam, tracks, causal=True)
    b = localize_tracks(cam, changed, causal=True)
    early = sel[tracks.loc[sel, "timestamp"].to_numpy() <= cut_t]
    for c in ("east_m", "north_m", "speed_mps", "heading_deg", "sigma_m"):
        np.testing.assert_allclose(a.loc[early, c], b.loc[early, c], rtol=0, atol=1e-6)
    moved = np.hypot(
        a.loc[later, "east_m"] - b.loc[later, "east_m"],
        a.loc[later, "north_m"] - b.loc[later, "north_m"],
    )
    assert moved.max() > 0.5  # the later rows do follow their boxes


@pytest.mark.parametrize("classes", [True, False], ids=["classes", "class-free"])
def test_causal_rows_do_not_depend_on_any_later_row(
    scene: tuple[Truth, str], classes: bool
) -> None:
    """Strictly causal: the call cut at a time gives the rows up to it exactly what the
    whole call gives them (the lanes' and the traffic's directions too, which every
    other track's later rows would otherwise change)."""
    truth, rows = _rows(scene)
    cam = oracle_camera(truth, scene[1])
    tracks = _tracks(rows).reset_index(drop=True)
    if not classes:
        tracks = tracks.drop(columns="class")
    whole = localize_tracks(cam, tracks, causal=True)
    for cut_t in (20.0, 45.0):
        keep = (tracks["timestamp"] <= cut_t).to_numpy()
        part = localize_tracks(cam, tracks[keep].reset_index(drop=True), causal=True)
        early = whole[keep].reset_index(drop=True)
        for c in ("east_m", "north_m", "speed_mps", "heading_deg", *EXTRA_COLUMNS[2:]):
            np.testing.assert_allclose(part[c], early[c], rtol=0, atol=1e-6, err_msg=c)
    # and the smoothed call does read the later rows (the test can tell)
    smoothed = localize_tracks(cam, tracks)
    keep = (tracks["timestamp"] <= 20.0).to_numpy()
    part = localize_tracks(cam, tracks[keep].reset_index(drop=True))
    moved = np.hypot(
        part["east_m"] - smoothed.loc[keep, "east_m"].to_numpy(),
        part["north_m"] - smoothed.loc[keep, "north_m"].to_numpy(),
    )
    assert moved.max() > 0.05


def test_errors_against_truth(scene: tuple[Truth, str]) -> None:
    """Measured on this scene (true camera): within 60 m per box 0.4-0.5 m, smoothed
    0.3 m; speed 0.2 m/s and heading 4 deg RMS for moving vehicles. Bands: smoothing
    never worse than per box, and the figures within about 1.5x of those measured."""
    truth, rows = _rows(scene)
    cam = oracle_camera(truth, scene[1])
    box = localised_rows(
        truth, cam, rows=rows, localize=lambda c, t: localize_tracks(c, t, smooth=False)
    )
    smooth = localised_rows(truth, cam, rows=rows)
    near = lambda d: d[d["scored"] & (d["distance_m"] <= 60.0)]  # noqa: E731
    rmse = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    e_box, e_smooth = rmse(near(box)["error_m"]), rmse(near(smooth)["error_m"])
    assert e_smooth <= e_box, (e_smooth, e_box)
    assert e_smooth <= 0.5, e_smooth
    moving = near(smooth)
    moving = moving[moving["true_speed_mps"] > 1.0]
    assert rmse(moving["speed_mps"] - moving["true_speed_mps"]) <= 0.35
    turn = np.degrees(
        np.angle(np.exp(1j * np.radians(moving["heading_deg"] - moving["true_heading_deg"])))
    )
    assert rmse(turn) <= 6.0
    inside = (near(smooth)["error_m"] <= near(smooth)["sigma_m"]).mean()
    assert 0.55 <= inside <= 0.9, inside


def test_sigma_never_below_what_the_fit_measured_for_smoothed_tracks(
    scene: tuple[Truth, str],
) -> None:
    """A camera whose fit measured 2 m RMS for smoothed positions of its matched vehicles
    at 20-45 m: smoothed rows there get sigma_m >= that (interpolated), rows beyond the
    measured distances and per-box rows keep the model's."""
    from dataclasses import replace

    truth, rows = _rows(scene)
    cam = oracle_camera(truth, scene[1])
    unc = {
        "distance_m": [10.0, 20.0, 30.0, 45.0, 60.0, 80.0],
        "smoothed_rms_m": [None, 2.0, 2.5, 2.0, None, None],
    }
    measured = replace(cam, fit={"uncertainty": unc})
    plain = localize_tracks(cam, _tracks(rows))
    floored = localize_tracks(measured, _tracks(rows))
    dist = np.hypot(plain["east_m"], plain["north_m"])
    inside = ((dist >= 20.0) & (dist <= 45.0)).to_numpy()
    beyond = (dist > 55.0).to_numpy()
    assert inside.sum() > 500 and beyond.sum() > 500
    assert (floored["sigma_m"][inside] >= 2.0 - 1e-9).all()
    assert (plain["sigma_m"][inside] < 2.0).mean() > 0.9  # the floor did something
    np.testing.assert_array_equal(floored["sigma_m"][beyond], plain["sigma_m"][beyond])
    np.testing.assert_array_equal(floored["east_m"], plain["east_m"])  # positions unchanged
    per_box = localize_tracks(measured, _tracks(rows), smooth=False)
    np.testing.assert_array_equal(
        per_box["sigma_m"], localize_tracks(cam, _tracks(rows), smooth=False)["sigma_m"]
    )


def test_causal_sizes_do_not_depend_on_the_later_rows_of_their_track(
    scene: tuple[Truth, str],
) -> None:
    """Without a class column (each track's kind chosen again as it ages): a track's
    first 3 s, then its later boxes grown by 30 % of their width (a bigger vehicle).
    Its early rows, sizes included, must not change (to the rounding of the lanes'
    directions, learnt from the whole call: 1e-3 deg of heading)."""
    truth, rows = _rows(scene)
    cam = oracle_camera(truth, scene[1])
    tracks = _tracks(rows).drop(columns="class").reset_index(drop=True)
    moving = rows.groupby("track_id")["true_speed_mps"].min()
    counts = tracks["track_id"].value_counts()
    tid = next(t for t in counts.index if moving.get(t, 0.0) > 3.0 and counts[t] >= 60)
    sel = np.flatnonzero((tracks["track_id"] == tid).to_numpy())
    ts = tracks.loc[sel, "timestamp"].to_numpy()
    later, early = sel[ts > ts.min() + 3.0], sel[ts <= ts.min() + 3.0]
    changed = tracks.copy()
    w = changed.loc[later, "x2"] - changed.loc[later, "x1"]
    changed.loc[later, "x1"] -= 0.3 * w
    changed.loc[later, "x2"] += 0.3 * w
    a = localize_tracks(cam, tracks, causal=True)
    b = localize_tracks(cam, changed, causal=True)
    for c in ("east_m", "north_m", "speed_mps", "sigma_m", "length_m", "width_m", "height_m"):
        np.testing.assert_allclose(a.loc[early, c], b.loc[early, c], rtol=0, atol=1e-4, err_msg=c)
    np.testing.assert_allclose(a.loc[early, "heading_deg"], b.loc[early, "heading_deg"], atol=1e-3)
    smooth_a = localize_tracks(cam, tracks)
    smooth_b = localize_tracks(cam, changed)
    # the smoother does look ahead: the same change moves its early rows
    assert np.abs(smooth_a.loc[early, "east_m"] - smooth_b.loc[early, "east_m"]).max() > 1e-3


def test_positions_only_places_every_vehicle_where_the_whole_estimate_does(
    scene: tuple[Truth, str],
) -> None:
    """``estimate_vehicles(positions_only=True)`` (the sync's error model) leaves the last
    heading pass out: the same positions, velocities and sizes to the bit."""
    from roadsync.localize import estimate_vehicles

    truth, rows = _rows(scene)
    cam = oracle_camera(truth, scene[1]).pinhole()
    tracks = _tracks(rows).iloc[:6000]
    whole = estimate_vehicles(cam, tracks)
    fast = estimate_vehicles(cam, tracks, positions_only=True)
    for name in ("position_en", "velocity_en", "length_m", "width_m", "height_m"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(whole, name))
    assert np.isnan(fast.heading_deg).all() and np.isnan(fast.sigma_m).all()
    assert np.isfinite(whole.heading_deg).any()
