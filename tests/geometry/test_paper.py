"""The paper's L_phi: hand-worked values, analytic Jacobian, horizon, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roadsync.geometry.paper import (
    EARTH_ARC_M,
    PaperParams,
    paper_distance_bearing,
    paper_geodetic,
)

W, H_PX = 1920, 1080
PHI = PaperParams(vfov_deg=60.0, pitch_deg=10.0, height_m=8.0, heading_deg=30.0)
LAT_C, LON_C = 30.0, 120.0

# Working shared by the hand-worked cases (w = 1920, h = 1080, vfov = 60, pitch = 10,
# H = 8 m, omega_h = 30):
#   f    = h / (2 tan(vfov / 2)) = 540 / tan(30 deg) = 540 * sqrt(3) = 935.3074 px
#   hfov = 2 atan(tan(30 deg) * 1920 / 1080) = 2 atan(1.026400) = 91.4928 deg
F = 540.0 * math.sqrt(3.0)
HFOV = 2.0 * math.degrees(math.atan(math.tan(math.radians(30.0)) * 16.0 / 9.0))
M_PER_DEG = 6371.393e3 * 2.0 * math.pi / 360.0  # 111 201.79 m per degree of arc


def test_working_constants() -> None:
    assert pytest.approx(935.3074, abs=1e-4) == F
    assert pytest.approx(91.4928, abs=1e-4) == HFOV
    assert pytest.approx(111_201.79, abs=0.01) == M_PER_DEG
    assert EARTH_ARC_M == 6371.393e3


def _lat_lon(d: float, bearing_deg: float) -> tuple[float, float]:
    # lat_v = lat_c + D cos(omega_d) / M ; lon_v = lon_c + D sin(omega_d) / (M cos(lat_v))
    lat = LAT_C + d * math.cos(math.radians(bearing_deg)) / M_PER_DEG
    lon = LON_C + d * math.sin(math.radians(bearing_deg)) / (
        M_PER_DEG * math.cos(math.radians(lat))
    )
    return lat, lon


# (x, y, D, omega_d) worked by hand
CASES = [
    # 1. image centre (960, 540): omega_c = hfov/w (960 - 960) = 0;
    #    atan((540 - 540)/f) = 0 -> Y = 8 tan(90 - 10) = 8 tan 80 = 45.3703 m;
    #    D = Y / cos 0 = H / tan(pitch) = 45.3703; omega_d = 30 + 0 = 30
    (960.0, 540.0, 8.0 / math.tan(math.radians(10.0)), 30.0),
    # 2. (960, 540 + f tan 10 = 704.9186): atan((540 - y)/f) = -10 deg
    #    -> Y = 8 tan(90 - 10 - 10) = 8 tan 70 = 21.9798 m; D = 21.9798; omega_d = 30
    (960.0, 540.0 + F * math.tan(math.radians(10.0)), 8.0 * math.tan(math.radians(70.0)), 30.0),
    # 3. bottom row, three quarters across (1440, 1080): omega_c = hfov/1920 * 480 = hfov/4
    #    = 22.8732 deg; atan((540 - 1080)/f) = atan(-1/sqrt 3) = -30 deg
    #    -> Y = 8 tan(90 - 10 - 30) = 8 tan 50 = 9.5341 m; D = 9.5341 / cos(22.8732)
    #    = 10.3477 m; omega_d = 30 + 22.8732 = 52.8732
    (
        1440.0,
        1080.0,
        8.0 * math.tan(math.radians(50.0)) / math.cos(math.radians(HFOV / 4)),
        30.0 + HFOV / 4,
    ),
    # 4. bottom-left corner (0, 1080): omega_c = -hfov/2 = -45.7464; Y = 9.5341 as in 3;
    #    D = 9.5341 / cos(45.7464) = 13.6623 m; omega_d = 30 - 45.7464 = -15.7464 (unwrapped)
    (
        0.0,
        1080.0,
        8.0 * math.tan(math.radians(50.0)) / math.cos(math.radians(HFOV / 2)),
        30.0 - HFOV / 2,
    ),
]


def test_hand_worked_numbers() -> None:
    assert CASES[0][2] == pytest.approx(45.3703, abs=1e-4)
    assert CASES[1][2] == pytest.approx(21.9798, abs=1e-4)
    assert CASES[2][2] == pytest.approx(10.3477, abs=1e-4)
    assert CASES[2][3] == pytest.approx(52.8732, abs=1e-4)
    assert CASES[3][2] == pytest.approx(13.6623, abs=1e-4)


@pytest.mark.parametrize(("x", "y", "d_ref", "bearing_ref"), CASES)
def test_l_phi_hand_worked(x: float, y: float, d_ref: float, bearing_ref: float) -> None:
    d, bearing = paper_distance_bearing(x, y, W, H_PX, PHI)
    assert float(d) == pytest.approx(d_ref, rel=1e-10)
    assert float(bearing) == pytest.approx(bearing_ref, abs=1e-10)
    lat, lon = paper_geodetic(d, bearing, LAT_C, LON_C)
    lat_ref, lon_ref = _lat_lon(d_ref, bearing_ref)
    assert float(lat) == pytest.approx(lat_ref, abs=1e-12)
    assert float(lon) == pytest.approx(lon_ref, abs=1e-12)


def test_geodetic_reference_directions() -> None:
    # 1000 m due north: lat grows by 1000 / 111200.74 deg, lon unchanged
    lat, lon = paper_geodetic(1000.0, 0.0, LAT_C, LON_C)
    assert float(lat) == pytest.approx(LAT_C + 1000.0 / M_PER_DEG, abs=1e-12)
    assert float(lon) == pytest.approx(LON_C, abs=1e-12)
    # due east at the equator: lon grows by the same amount
    lat, lon = paper_geodetic(1000.0, 90.0, 0.0, 0.0)
    assert float(lat) == pytest.approx(0.0, abs=1e-12)
    assert float(lon) == pytest.approx(1000.0 / M_PER_DEG, abs=1e-12)


def test_vectorised_matches_scalar() -> None:
    x = np.array([c[0] for c in CASES])
    y = np.array([c[1] for c in CASES])
    d, b = paper_distance_bearing(x, y, W, H_PX, PHI)
    np.testing.assert_allclose(d, [c[2] for c in CASES], rtol=1e-10)
    np.testing.assert_allclose(b, [c[3] for c in CASES], atol=1e-10)
    d0, _ = paper_distance_bearing(np.zeros(0), np.zeros(0), W, H_PX, PHI)
    assert d0.shape == (0,)


def test_nan_at_and_above_horizon() -> None:
    horizon = H_PX / 2 - F * math.tan(math.radians(PHI.pitch_deg))  # 375.08
    y = np.array([0.0, horizon - 1.0, horizon - 1e-3, horizon + 1.0, 1080.0])
    d, _ = paper_distance_bearing(np.full(5, 960.0), y, W, H_PX, PHI)
    assert np.isnan(d[:3]).all()
    assert np.isfinite(d[3:]).all() and (d[3:] > 0).all()
    # with a jacobian: the same D, finite derivatives below the horizon
    d_j, _, jd, _ = paper_distance_bearing(np.full(5, 960.0), y, W, H_PX, PHI, jacobian=True)
    np.testing.assert_array_equal(np.isnan(d_j), np.isnan(d))
    assert np.isfinite(jd[3:]).all()


def test_analytic_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(0, W, 40)
    y = rng.uniform(450, H_PX, 40)
    phi = PaperParams(vfov_deg=50.0, pitch_deg=12.0, height_m=7.5, heading_deg=200.0)
    d, _, jd, ja = paper_distance_bearing(x, y, W, H_PX, phi, jacobian=True)
    assert jd.shape == (40, 4) and ja.shape == (40, 4)
    assert np.isfinite(d).all()
    base = phi.as_array()
    for k in range(4):
        step = 1e-4 * max(1.0, abs(base[k]) * 0.01)
        hi, lo = base.copy(), base.copy()
        hi[k] += step
        lo[k] -= step
        d_hi, b_hi = paper_distance_bearing(x, y, W, H_PX, PaperParams.from_array(hi))
        d_lo, b_lo = paper_distance_bearing(x, y, W, H_PX, PaperParams.from_array(lo))
        np.testing.assert_allclose(
            jd[:, k], (d_hi - d_lo) / (2 * step), rtol=1e-5, atol=1e-9, err_msg=f"dD/d{k}"
        )
        np.testing.assert_allclose(
            ja[:, k], (b_hi - b_lo) / (2 * step), rtol=1e-5, atol=1e-9, err_msg=f"domega/d{k}"
        )


def test_params_pack_round_trip() -> None:
    p = PaperParams.from_array(PHI.as_array())
    assert p == PHI
    np.testing.assert_array_equal(p.as_array(), [60.0, 10.0, 8.0, 30.0])


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"vfov_deg": 0.0}, "vfov_deg"),
        ({"vfov_deg": 180.0}, "vfov_deg"),
        ({"vfov_deg": float("nan")}, "vfov_deg"),
        ({"height_m": 0.0}, "height_m"),
        ({"height_m": -1.0}, "height_m"),
        ({"pitch_deg": float("inf")}, "pitch_deg"),
        ({"heading_deg": float("nan")}, "heading_deg"),
    ],
)
def test_params_validation(kw: dict[str, float], name: str) -> None:
    args = {"vfov_deg": 60.0, "pitch_deg": 10.0, "height_m": 8.0, "heading_deg": 0.0, **kw}
    with pytest.raises(ValueError, match=name):
        PaperParams(**args)
