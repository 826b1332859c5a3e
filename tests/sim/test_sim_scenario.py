"""Scenario specs and presets: validation, perturbed initial values, rotation, clock offset."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from roadsync import sim
from roadsync.geometry.geodesy import wrap_deg
from roadsync.sim import CameraSpec, ScenarioConfig, preset
from roadsync.sim.scenario import rotate_enu


def test_public_api_is_sorted() -> None:
    # isort-style, as ruff's RUF022 keeps it: constants first, then the rest in order
    assert sim.__all__ == sorted(sim.__all__, key=lambda n: (not n.isupper(), n))
    assert all(hasattr(sim, name) for name in sim.__all__)


def test_rotate_enu_is_clockwise() -> None:
    np.testing.assert_allclose(rotate_enu(0.0, 10.0, 90.0), (10.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(rotate_enu(10.0, 0.0, 90.0), (0.0, -10.0), atol=1e-12)


@pytest.mark.parametrize("name", sorted(sim.PRESETS))
def test_presets_build(name: str) -> None:
    config = preset(name, 3)
    assert config.seed == 3 and config.cameras
    assert preset(name, 3) == config


def test_default_cameras_match_the_brief() -> None:
    config = sim.default_intersection(0)
    assert [c.id for c in config.cameras] == ["cam-north", "cam-east", "cam-south", "cam-west"]
    for c in config.cameras:
        dist = np.hypot(c.east_m, c.north_m)
        assert 45.0 <= dist <= 61.0
        assert 6.0 <= c.height_m <= 10.0 and 8.0 <= c.pitch_deg <= 16.0
        assert 30.0 <= c.vfov_deg <= 50.0 and abs(c.roll_deg) < 3.0
        # faces the centre
        to_centre = np.degrees(np.arctan2(-c.east_m, -c.north_m))
        assert abs(wrap_deg(c.heading_deg - to_centre)) < 15.0
        init = c.initial()
        assert abs(init["height_m"] - c.height_m) <= 1.01
        assert abs(init["pitch_deg"] - c.pitch_deg) <= 3.01
        assert 0.84 <= init["vfov_deg"] / c.vfov_deg <= 1.16
        assert init["roll_deg"] == 0.0
        if init["heading_deg"] is not None:
            assert abs(wrap_deg(init["heading_deg"] - c.heading_deg)) <= 5.01
    assert sum(c.initial()["heading_deg"] is None for c in config.cameras) >= 1


def test_rotated_intersection_turns_the_cameras() -> None:
    base, rot = sim.default_intersection(1), sim.rotated_intersection(1)
    assert rot.rotation_deg == 35.0
    for a, b in zip(base.cameras, rot.cameras, strict=True):
        np.testing.assert_allclose(
            rotate_enu(a.east_m, a.north_m, 35.0), (b.east_m, b.north_m), atol=2e-3
        )
        assert abs(wrap_deg(b.heading_deg - a.heading_deg - 35.0)) < 1e-6


def test_clock_offset_on_one_camera() -> None:
    config = sim.clock_offset_intersection(0)
    offsets = {c.id: c.clock_offset_s for c in config.cameras}
    assert offsets == {"cam-north": 0.3, "cam-east": 0.0, "cam-south": 0.0, "cam-west": 0.0}


def test_long_focus_camera() -> None:
    (cam,) = sim.long_focus_highway(0).cameras
    assert cam.vfov_deg < 10.0 and 5.0 <= cam.height_m <= 6.0


def test_reported_position_is_off_by_the_gnss_error() -> None:
    c = sim.default_intersection(0).cameras[0]
    e, n = c.reported_enu()
    assert np.hypot(e - c.east_m, n - c.north_m) == pytest.approx(c.gnss_error_m)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"lanes_per_direction": 1}, "lanes_per_direction"),
        ({"camera_fps": 3.0}, "camera_fps"),
        ({"layout": "roundabout"}, "layout"),
        ({"duration_s": 0.0}, "duration_s"),
        ({"signal": None}, "signal"),
    ],
)
def test_bad_config_is_refused(changes: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        replace(ScenarioConfig(), **changes)


def test_bad_camera_is_refused() -> None:
    good = {
        "id": "cam-a",
        "east_m": 0.0,
        "north_m": 0.0,
        "height_m": 8.0,
        "heading_deg": 0.0,
        "pitch_deg": 10.0,
        "focal_px": 1500.0,
    }
    CameraSpec(**good)
    with pytest.raises(ValueError, match="id"):
        CameraSpec(**{**good, "id": "a/b"})
    with pytest.raises(ValueError, match="height_m"):
        CameraSpec(**{**good, "height_m": -1.0})
    with pytest.raises(ValueError, match="preset"):
        preset("nope")
