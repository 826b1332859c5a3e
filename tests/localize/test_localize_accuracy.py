"""The localiser's error bands on generated scenes, with the TRUE camera (issue 12).

The class-free scene (seed 0, 60 s: a trailer and a truck stand cut by the image's
bottom edge, no class column) and the long-focus highway (seed 0, 60 s), localised per
box, smoothed along the track and causally. The bands are what
``benchmarks/bench_localize.py``'s figures give on these scenes (first at 0ecae1d,
re-measured when the default size became the likeliest kind's typical size), with a
margin (each test says both). Issue 12's targets that this localiser
does not meet are strict xfails with the measured figure: they fail once it meets them,
to be made plain tests then.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from roadsync.io.cameras_json import CalibratedCamera
from roadsync.localize import localize_tracks
from roadsync.sim import simulate_to
from roadsync.sim.truth_eval import (
    Truth,
    camera_truth_rows,
    localised_rows,
    oracle_camera,
    standing_cut_by_bottom,
)

HEAVY = ("truck", "bus", "trailer")


def _per_box(cam: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    return localize_tracks(cam, tracks, smooth=False)


def _smoothed(cam: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    return localize_tracks(cam, tracks, smooth=True)


def _causal(cam: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    return localize_tracks(cam, tracks, smooth=True, causal=True)


def _rmse(x: np.ndarray | pd.Series) -> float:
    return float(np.sqrt(np.mean(np.asarray(x, float) ** 2)))


class Scene:
    """A generated site, its truth and each camera's rows beside the truth; localised
    once per (camera, mode) on demand."""

    def __init__(self, site: Path) -> None:
        self.truth = Truth(site.parent)
        self.cams = list(self.truth.meta["cameras"])
        self.rows = {c: camera_truth_rows(self.truth, c) for c in self.cams}
        self._done: dict[tuple[str, str], pd.DataFrame] = {}

    def localised(self, cam_id: str, mode: str) -> pd.DataFrame:
        key = (cam_id, mode)
        if key not in self._done:
            fn = {"per_box": _per_box, "smoothed": _smoothed, "causal": _causal}[mode]
            cam = oracle_camera(self.truth, cam_id)
            self._done[key] = localised_rows(self.truth, cam, localize=fn, rows=self.rows[cam_id])
        return self._done[key]

    def scored(self, cam_id: str, mode: str, max_dist_m: float = 60.0) -> pd.DataFrame:
        r = self.localised(cam_id, mode)
        return r[r["scored"].to_numpy(bool) & (r["distance_m"] <= max_dist_m).to_numpy()]


@pytest.fixture(scope="module")
def class_free(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    """class-free, seed 0, 60 s (about 1 s to generate)."""
    site = simulate_to(tmp_path_factory.mktemp("class-free"), "class-free", 0, duration_s=60.0)
    return Scene(site)


@pytest.fixture(scope="module")
def long_focus(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    """long-focus, seed 0, 60 s (under a second)."""
    site = simulate_to(tmp_path_factory.mktemp("long-focus"), "long-focus", 0, duration_s=60.0)
    return Scene(site)


# ----------------------------------------------------------------------------- the scene
def test_the_scene_has_standing_heavy_vehicles_cut_by_the_bottom(class_free: Scene) -> None:
    """What the smoothed tests below lean on: heavy vehicles standing cut by the image's
    bottom edge (measured: a trailer 146 rows on cam-south, trucks 132 on cam-west and 43
    on cam-north)."""
    per_cam = {}
    for c in class_free.cams:
        rows = class_free.rows[c]
        height = class_free.truth.meta["cameras"][c]["height"]
        cut = standing_cut_by_bottom(rows, height) & rows["true_class"].isin(HEAVY).to_numpy()
        per_cam[c] = int(cut.sum())
        assert "class" not in rows.columns
    assert sum(per_cam.values()) >= 200 and sum(v >= 100 for v in per_cam.values()) >= 2


# ----------------------------------------------------------------------------- per box
def test_per_box_bands_with_the_true_camera(class_free: Scene) -> None:
    """Per box, true camera, within 60 m. Measured (bench_localize's figures on this
    scene): cars 0.35-0.40 m RMS per camera, every row 1.2-2.7 m (the heavy vehicles'
    boxes, cut by the bottom edge or seen from one angle, placed through a generic
    vehicle's size). Bands: cars < 0.55 m, every row < 3.5 m."""
    for c in class_free.cams:
        s = class_free.scored(c, "per_box")
        assert len(s) > 3000, c
        cars = s[s["true_class"] == "car"]
        assert _rmse(cars["error_m"]) < 0.55, c
        assert _rmse(s["error_m"]) < 3.5, c
        # every row of a vehicle within the image gets a position
        loc = class_free.localised(c, "per_box")
        assert len(loc) == len(class_free.rows[c])
        assert np.isfinite(loc["east_m"]).mean() > 0.99, c


# ----------------------------------------------------------------------------- smoothed
def test_smoothed_columns_and_rows(class_free: Scene) -> None:
    c = class_free.cams[0]
    for mode in ("smoothed", "causal"):
        loc = class_free.localised(c, mode)
        assert len(loc) == len(class_free.rows[c])
        np.testing.assert_array_equal(
            loc["track_id"].astype(str), class_free.rows[c]["track_id"].astype(str)
        )
        for col in ("speed_mps", "heading_deg", "length_m", "width_m", "height_m", "sigma_m"):
            assert col in loc.columns, (mode, col)
            assert np.isfinite(loc.loc[loc["scored"], col]).mean() > 0.99, (mode, col)


def test_smoothed_bands_on_the_class_free_scene(class_free: Scene) -> None:
    """Smoothed, true camera, within 60 m, class-free tracks sized as the likeliest
    kind's typical size (the default). Measured: cars 0.19-0.27 m RMS per camera (per box
    0.35-0.40; 0.11-0.18 with ``sizes="fitted"``), 94-99 % of the tracks with a median
    error <= 1.5 m; the heavy vehicles standing cut by the bottom edge on cam-north and
    cam-west, whose tracks have whole boxes, 0.1 and 2.1 m RMS (per box 6.8 and 6.2 m).
    Bands: cars < 0.35 m and under 0.8 x per box, >= 90 % of the tracks <= 1.5 m, those
    cut rows under half their per-box error."""
    cut_smooth: list[float] = []
    cut_box: list[float] = []
    for c in class_free.cams:
        s, b = class_free.scored(c, "smoothed"), class_free.scored(c, "per_box")
        cars, cars_box = s[s["true_class"] == "car"], b[b["true_class"] == "car"]
        assert _rmse(cars["error_m"]) < 0.35, c
        assert _rmse(cars["error_m"]) < 0.8 * _rmse(cars_box["error_m"]), c
        g = s.groupby("track_id")["error_m"]
        med = g.median()[g.size() >= 10]
        assert len(med) >= 30 and (med <= 1.5).mean() >= 0.90, c
        height = class_free.truth.meta["cameras"][c]["height"]
        if c in ("cam-north", "cam-west"):
            for rows, out in ((s, cut_smooth), (b, cut_box)):
                sel = standing_cut_by_bottom(rows, height) & rows["true_class"].isin(HEAVY)
                out.extend(rows.loc[sel.to_numpy(bool), "error_m"])
    assert len(cut_box) >= 150
    assert _rmse(cut_smooth) < 0.5 * _rmse(cut_box)


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="issue 12 target not met: cam-south's trailer, cut by the bottom edge for its "
    "whole stay, is 12.3 m off smoothed as per box (cam-south 2.57 m RMS; worst track "
    "medians 1.7-12.4 m)",
)
def test_issue_12_target_on_the_class_free_scene(class_free: Scene) -> None:
    """Issue 12: <= 1.0 m RMSE within 60 m on every camera, no track's median error above
    1.5 m (tracks with >= 10 rows within 60 m)."""
    for c in class_free.cams:
        s = class_free.scored(c, "smoothed")
        assert _rmse(s["error_m"]) <= 1.0, c
        g = s.groupby("track_id")["error_m"]
        med = g.median()[g.size() >= 10]
        assert med.max() <= 1.5, (c, med.idxmax(), med.max())


def _motion_errors(s: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Speed and heading (wrapped) errors on the rows of moving vehicles (> 1 m/s)."""
    m = s[s["true_speed_mps"] > 1.0]
    d_speed = m["speed_mps"].to_numpy(float) - m["true_speed_mps"].to_numpy(float)
    d_head = m["heading_deg"].to_numpy(float) - m["true_heading_deg"].to_numpy(float) + 180.0
    return d_speed, d_head % 360.0 - 180.0


def test_speed_and_heading_of_moving_vehicles(class_free: Scene) -> None:
    """Moving vehicles (true speed > 1 m/s) within 60 m, smoothed. Measured: speed
    0.21-0.40 m/s RMS, heading 2.3-3.5 deg RMS with a median error of 0.07-0.10 deg, 0-2
    rows in 10,000 turned the wrong way (before a straight track's rows on its line took
    its axis rather than their velocity: median 0.34-0.66 deg; before the way of travel
    came from the path over metres and a fragment's own velocity: 5.6 deg on cam-north,
    8 rows in 10,000 turned, `motion.travel_directions`). Bands: speed < 0.5 m/s (issue
    12's target), heading RMS < 5 deg, median < 0.3 deg, at most 1 row in 2,000 turned
    by over 90 deg."""
    for c in class_free.cams:
        d_speed, d_head = _motion_errors(class_free.scored(c, "smoothed"))
        assert len(d_speed) > 1000, c
        assert np.isfinite(d_speed).all() and np.isfinite(d_head).all(), c
        assert _rmse(d_speed) < 0.5, c
        assert _rmse(d_head) < 5.0, c
        assert np.median(np.abs(d_head)) < 0.3, c
        assert np.mean(np.abs(d_head) > 90.0) <= 5e-4, c


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="issue 12 target not met: heading 3.3-3.5 deg RMS on two cameras",
)
def test_issue_12_heading_target(class_free: Scene) -> None:
    """Issue 12: heading RMSE <= 3 deg for moving vehicles within 60 m."""
    for c in class_free.cams:
        _, d_head = _motion_errors(class_free.scored(c, "smoothed"))
        assert _rmse(d_head) <= 3.0, c


def _coverage(scene: Scene) -> tuple[float, float]:
    """Over every camera's smoothed rows within 60 m: the share with 2D error <=
    sigma_m, and the share of |error_e|, |error_n| <= sigma_m / sqrt 2."""
    err, ax, sig = [], [], []
    for c in scene.cams:
        s = scene.scored(c, "smoothed")
        err.append(s["error_m"].to_numpy(float))
        ax.append(np.abs(s[["error_e_m", "error_n_m"]].to_numpy(float)))
        sig.append(s["sigma_m"].to_numpy(float))
    e, a, sg = np.concatenate(err), np.concatenate(ax), np.concatenate(sig)
    assert (sg > 0).all()
    return float(np.mean(e <= sg)), float(np.mean(a <= (sg / np.sqrt(2.0))[:, None]))


def test_sigma_coverage_band(class_free: Scene) -> None:
    """sigma_m is meant as the 1-sigma of the 2D error (sqrt(sigma_e^2 + sigma_n^2)):
    for a Gaussian error 63 % of rows within it, 68 % of each axis within sigma_m /
    sqrt 2 (a per-axis sigma would give 39 %). Measured: 74 % and 76 % (85 % and 86 %
    before the size's error was carried through each row's view: sigma_m was too wide
    for vehicles seen from the side). Band: 60-90 % (both)."""
    radial, axis = _coverage(class_free)
    assert 0.60 <= radial <= 0.90, radial
    assert 0.60 <= axis <= 0.90, axis


def test_issue_12_sigma_target(class_free: Scene) -> None:
    """Issue 12: 60-75 % of the rows within sigma_m (met on this scene: 74 %)."""
    radial, _ = _coverage(class_free)
    assert 0.60 <= radial <= 0.75, radial


def test_causal_bands(class_free: Scene) -> None:
    """Causal, within 60 m. Measured with each track's kind from its rows so far: RMSE
    0.59-1.00 x per box (0.7-2.7 m; without sizes 1.00-1.05 x), speed 0.9-1.8 m/s RMS.
    Bands: under 1.15 x per box, speed < 2 m/s."""
    for c in class_free.cams:
        causal = class_free.scored(c, "causal")
        assert _rmse(causal["error_m"]) < 1.15 * _rmse(class_free.scored(c, "per_box")["error_m"])
        d_speed, _ = _motion_errors(causal)
        assert np.isfinite(d_speed).all() and _rmse(d_speed) < 2.0, c


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="issue 12 target not met: causal 1.05-3.5 x the smoothed RMSE (a track's kind "
    "from its rows so far: a truck seen whole only after standing cut is a car while it "
    "stands)",
)
def test_issue_12_causal_target(class_free: Scene) -> None:
    """Issue 12: causal mode within 1.2 x the smoothed RMSE."""
    for c in class_free.cams:
        smooth = _rmse(class_free.scored(c, "smoothed")["error_m"])
        causal = _rmse(class_free.scored(c, "causal")["error_m"])
        assert causal <= 1.2 * smooth, (c, causal, smooth)


def test_long_focus_far_band(long_focus: Scene) -> None:
    """Issue 12: the 160-200 m band's RMSE at least 30 % below per box, same camera.
    Measured at 0ecae1d: per box 1.26 m, smoothed 0.44 m (0.35 x), causal 0.66 m
    (0.53 x). Bands: smoothed <= 0.5 x per box, causal <= 0.7 x."""
    (c,) = long_focus.cams
    band = {}
    for mode in ("per_box", "smoothed", "causal"):
        s = long_focus.scored(c, mode, max_dist_m=200.0)
        s = s[s["distance_m"] >= 160.0]
        assert len(s) > 500
        band[mode] = _rmse(s["error_m"])
    assert band["smoothed"] <= 0.5 * band["per_box"], band
    assert band["causal"] <= 0.7 * band["per_box"], band
