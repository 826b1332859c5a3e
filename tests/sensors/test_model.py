"""The sensor pose: frames, packing and the coarse search's geometry, worked by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.sensors.model import (
    SensorPose,
    enu_from_sensor,
    rotation_enu_to_sensor,
    sensor_from_enu,
    sensor_xy,
)


def test_radar_point_by_hand() -> None:
    # a radar looking east: a target 10 m out, 90 deg clockwise of the boresight is south
    xy = sensor_xy(pd.DataFrame({"range_m": [10.0], "azimuth_deg": [90.0]}), "radar")
    np.testing.assert_allclose(enu_from_sensor(xy, SensorPose(1.0, 2.0, 90.0)), [[1.0, -8.0]],
                               atol=1e-12)  # fmt: skip


def test_round_trip_and_rotation() -> None:
    rng = np.random.default_rng(0)
    pose = SensorPose(3.0, -4.0, 217.0, 0.3)
    xy = rng.normal(0, 50, (20, 2))
    en = enu_from_sensor(xy, pose)
    np.testing.assert_allclose(sensor_from_enu(en, pose), xy, atol=1e-9)
    r = rotation_enu_to_sensor(pose.heading_deg)
    d = np.c_[en - [pose.east_m, pose.north_m], np.zeros(20)]
    np.testing.assert_allclose((r @ d.T).T[:, :2], xy, atol=1e-9)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_pack_unpack() -> None:
    pose = SensorPose(1.5, -2.5, 359.5, -0.25)
    back = SensorPose.unpack(pose.pack())
    assert np.allclose(back.pack(), pose.pack(), atol=1e-12)
    with pytest.raises(ValueError, match="finite"):
        SensorPose(float("nan"), 0.0, 0.0)
