"""Per-track size of class-free tracks (localize/size.py): the kind chosen from the
track's boxes, its fitted size, and a standing vehicle whose heading is a guess."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.geometry.boxes import project_boxes
from roadsync.geometry.camera import PinholeCamera
from roadsync.localize.priors import SIZE_PRIORS
from roadsync.localize.size import track_sizes
from roadsync.localize.vehicles import estimate_vehicles

CAM = PinholeCamera(1920, 1200, 1400.0, 0.0, 14.0, 0.0, 8.0)


def _track(centre: np.ndarray, heading_deg: float, size: list[float], seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    n = len(centre)
    boxes = project_boxes(CAM, centre, np.full(n, heading_deg), np.tile(size, (n, 1)))
    boxes = boxes + rng.normal(0.0, 0.7, boxes.shape)
    assert ((boxes[:, :2] > 10) & (boxes[:, 2:] < [1910, 1190])).all()  # whole boxes
    cols = dict(zip(["x1", "y1", "x2", "y2"], boxes.T, strict=True))
    return pd.DataFrame({"timestamp": np.arange(n) * 0.1, "track_id": "a", **cols})


def _sizes(tracks: pd.DataFrame, heading_deg: float, moving: bool, fitted: bool) -> np.ndarray:
    n = len(tracks)
    _, size, _ = track_sizes(
        CAM,
        tracks,
        tracks[["x1", "y1", "x2", "y2"]].to_numpy(),
        np.full(n, heading_deg),
        np.full(n, moving),
        fitted=fitted,
    )
    return size[0]


def _crossing(size: list[float], seed: int) -> pd.DataFrame:
    t = np.arange(60) * 0.1
    return _track(np.stack([-12.0 + 4.0 * t, np.full(60, 35.0)], axis=1), 90.0, size, seed)


def test_a_moving_truck_is_taken_as_a_truck_and_its_size_fitted() -> None:
    truck = _crossing([10.0, 2.5, 3.4], seed=0)
    np.testing.assert_allclose(_sizes(truck, 90.0, True, False), SIZE_PRIORS["truck"])
    np.testing.assert_allclose(_sizes(truck, 90.0, True, True), [10.0, 2.5, 3.4], atol=0.15)
    car = _crossing([4.3, 1.8, 1.5], seed=1)
    np.testing.assert_allclose(_sizes(car, 90.0, True, False), SIZE_PRIORS["car"])
    np.testing.assert_allclose(_sizes(car, 90.0, True, True), [4.3, 1.8, 1.5], atol=0.15)


def test_a_parked_car_whose_heading_is_a_guess_stays_a_car() -> None:
    """A car parked at 60 degrees, its heading guessed 50 degrees off (its lane's): taken
    at that heading its box looks like a truck's; as a standing vehicle (no heading from
    its motion) the turn is free and the car, the likelier kind, wins. The real site's
    parked van was the same case (55 degrees off)."""
    parked = _track(np.tile([10.0, 45.0], (40, 1)), 60.0, [4.4, 1.8, 1.5], seed=2)
    trusted = _sizes(parked, 10.0, True, False)
    assert trusted[0] > SIZE_PRIORS["van"][0]  # what trusting the guessed heading does
    np.testing.assert_allclose(_sizes(parked, 10.0, False, False), SIZE_PRIORS["car"])
    fitted = _sizes(parked, 10.0, False, True)
    assert abs(fitted[0] - 4.4) < 0.5 and abs(fitted[2] - 1.5) < 0.3


def test_sizes_option() -> None:
    truck = _crossing([10.0, 2.5, 3.4], seed=3)
    est = {s: estimate_vehicles(CAM, truck, sizes=s) for s in ("kind", "fitted", "none")}
    assert est["kind"].length_m[0] == pytest.approx(SIZE_PRIORS["truck"][0])
    assert est["fitted"].length_m[0] == pytest.approx(10.0, abs=0.3)
    assert est["none"].length_m[0] == pytest.approx(SIZE_PRIORS["car"][0])
    with pytest.raises(ValueError, match="sizes"):
        estimate_vehicles(CAM, truck, sizes="unknown")


def test_blank_classes_are_cars() -> None:
    """A blank class cell means "not known" (the contract): a car's prior, also when the
    whole column is blank (pandas keeps NaN through astype(str))."""
    from roadsync.localize.priors import size_prior

    length, _, _ = size_prior(np.array(["truck", None, np.nan, "Car"], dtype=object), 4)
    np.testing.assert_allclose(length, [9.0, 4.6, 4.6, 4.6])
    np.testing.assert_allclose(size_prior(np.array([None, np.nan], dtype=object), 2)[0], 4.6)
    truck = _crossing([10.0, 2.5, 3.4], seed=4).assign(**{"class": np.nan})
    est = estimate_vehicles(CAM, truck, smooth=False)
    np.testing.assert_allclose(est.length_m, SIZE_PRIORS["car"][0])
    assert np.isfinite(est.position_en).all()
