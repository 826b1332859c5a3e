"""Geodesy: geodetic <-> ENU round trips, TangentPlane against pymap3d, bearings."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from roadsync.geometry.geodesy import (
    TangentPlane,
    bearing_distance_from_enu,
    enu_from_geodetic,
    geodetic_from_enu,
    wrap_deg,
)

ANCHORS = [(30.2741, 120.1551), (60.0, 10.0), (-33.87, 151.21), (0.0, -179.9), (48.1, 11.6)]
# 1 mm expressed in degrees of latitude (about 111 km per degree)
MM_DEG = 1e-3 / 111_000.0


def _points(rng: np.random.Generator, n: int, radius_m: float = 2000.0) -> np.ndarray:
    return rng.uniform(-radius_m, radius_m, (n, 2))


@pytest.mark.parametrize(("lat0", "lon0"), ANCHORS)
def test_geodetic_enu_round_trip(lat0: float, lon0: float) -> None:
    rng = np.random.default_rng(0)
    en = _points(rng, 300)
    up = rng.uniform(-5, 30, 300)
    enu = np.column_stack([en, up])
    geo = geodetic_from_enu(enu, lat0, lon0)
    assert geo.shape == (300, 3)
    back = enu_from_geodetic(geo[:, 0], geo[:, 1], lat0, lon0, geo[:, 2])
    np.testing.assert_allclose(back, enu, atol=1e-3)
    # the other way round: lat/lon -> ENU -> lat/lon
    lat = lat0 + rng.uniform(-0.015, 0.015, 50)
    lon = lon0 + rng.uniform(-0.015, 0.015, 50)
    e = enu_from_geodetic(lat, lon, lat0, lon0)
    g = geodetic_from_enu(e, lat0, lon0)
    np.testing.assert_allclose(g[:, 0], lat, atol=MM_DEG)
    np.testing.assert_allclose(
        g[:, 1] * np.cos(np.radians(lat0)), lon * np.cos(np.radians(lat0)), atol=MM_DEG
    )
    np.testing.assert_allclose(g[:, 2], 0.0, atol=1e-3)


def test_enu_of_anchor_is_zero_and_scalar_shapes() -> None:
    np.testing.assert_allclose(
        enu_from_geodetic(60.0, 10.0, 60.0, 10.0), [0.0, 0.0, 0.0], atol=1e-9
    )
    assert enu_from_geodetic(60.001, 10.0, 60.0, 10.0).shape == (3,)
    # 2-column ENU points are on the tangent plane (up = 0)
    g2 = geodetic_from_enu(np.array([[100.0, 200.0]]), 60.0, 10.0)
    g3 = geodetic_from_enu(np.array([[100.0, 200.0, 0.0]]), 60.0, 10.0)
    np.testing.assert_allclose(g2, g3)
    with pytest.raises(ValueError, match="points_enu"):
        geodetic_from_enu(np.zeros((2, 4)), 60.0, 10.0)


@pytest.mark.parametrize(("lat0", "lon0"), ANCHORS)
def test_tangent_plane_agrees_with_pymap3d(lat0: float, lon0: float) -> None:
    plane = TangentPlane(lat0, lon0)
    rng = np.random.default_rng(1)
    en = np.vstack([_points(rng, 400), [[2000.0, 2000.0], [-2000.0, 2000.0], [0.0, 0.0]]])
    lat, lon, _ = pymap3d.enu2geodetic(en[:, 0], en[:, 1], 0.0, lat0, lon0, 0.0)
    lat_p, lon_p = plane.geodetic(en[:, 0], en[:, 1])
    # compare in metres through pymap3d itself
    e_ref, n_ref, _ = pymap3d.geodetic2enu(lat_p, lon_p, 0.0, lat0, lon0, 0.0)
    e_true, n_true, _ = pymap3d.geodetic2enu(lat, lon, 0.0, lat0, lon0, 0.0)
    np.testing.assert_allclose(e_ref, e_true, atol=1e-3)
    np.testing.assert_allclose(n_ref, n_true, atol=1e-3)
    # enu() of pymap3d's lat/lon gives back the ENU point
    np.testing.assert_allclose(plane.enu(lat, lon), en, atol=1e-3)


@pytest.mark.parametrize(("lat0", "lon0"), ANCHORS)
def test_tangent_plane_enu_geodetic_invert_each_other(lat0: float, lon0: float) -> None:
    plane = TangentPlane(lat0, lon0)
    rng = np.random.default_rng(2)
    en = _points(rng, 500)
    lat, lon = plane.geodetic(en[:, 0], en[:, 1])
    np.testing.assert_allclose(plane.enu(lat, lon), en, atol=1e-3)
    back_lat, back_lon = plane.geodetic(*plane.enu(lat, lon).T)
    np.testing.assert_allclose(back_lat, lat, atol=MM_DEG)
    np.testing.assert_allclose(back_lon, lon, atol=MM_DEG / max(np.cos(np.radians(lat0)), 0.1))


def test_tangent_plane_shapes_and_validation() -> None:
    plane = TangentPlane(-33.0, 151.0)
    assert plane.enu(np.zeros((0,)), np.zeros((0,))).shape == (0, 2)
    lat, lon = plane.geodetic(0.0, 0.0)
    assert float(lat) == pytest.approx(-33.0, abs=1e-12)
    assert float(lon) == pytest.approx(151.0, abs=1e-12)
    with pytest.raises(ValueError, match="lat0_deg"):
        TangentPlane(91.0, 0.0)


def test_bearing_distance_reference_values() -> None:
    pts = np.array([[0.0, 10.0], [10.0, 0.0], [0.0, -10.0], [-10.0, 0.0], [-3.0, -3.0]])
    bearing, dist = bearing_distance_from_enu(pts)
    np.testing.assert_allclose(bearing, [0.0, 90.0, 180.0, 270.0, 225.0], atol=1e-12)
    np.testing.assert_allclose(dist, [10.0, 10.0, 10.0, 10.0, 3.0 * np.sqrt(2.0)])
    b, d = bearing_distance_from_enu([3.0, 4.0, 7.0])  # up is ignored
    assert float(b) == pytest.approx(np.degrees(np.arctan2(3.0, 4.0)))
    assert float(d) == pytest.approx(5.0)
    b, _ = bearing_distance_from_enu([[-1e-9, 1.0]])  # just west of north: near 360, in range
    assert 0.0 <= float(b[0]) < 360.0


def test_wrap_deg() -> None:
    np.testing.assert_allclose(
        wrap_deg([0.0, 180.0, -180.0, 190.0, 360.0, -190.0, 725.0]),
        [0.0, -180.0, -180.0, -170.0, 0.0, 170.0, 5.0],
    )
    np.testing.assert_allclose(
        wrap_deg([350.0, 10.0, 190.0], centre_deg=180.0), [350.0, 10.0, 190.0]
    )
    np.testing.assert_allclose(wrap_deg([-10.0, 370.0], centre_deg=180.0), [350.0, 10.0])
    out = wrap_deg(np.linspace(-1000, 1000, 101), centre_deg=30.0)
    assert ((out >= -150.0) & (out < 210.0)).all()
