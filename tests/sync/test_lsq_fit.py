"""The solver's parameter packing, its analytic Jacobian, and recovery of a known camera."""

from __future__ import annotations

import numpy as np
import pytest

from roadsync.geometry.camera import PinholeCamera
from roadsync.sync.lsq_fit import NAMES, BoxData, FitSpace, _boxes_and_jacobian, fit_camera

CAM = PinholeCamera(
    1920, 1080, 1500.0, 270.0, 11.0, 0.8, 8.0, east_m=0.4, north_m=-0.3, aspect=0.97, cx=944.0
)
LENS = CAM.with_(dist=(-0.15, 0.08, 0.001, -0.002, 0.0))  # type: ignore[arg-type]
SPACE = FitSpace(
    1920,
    1080,
    (True,) * 17,
    (300, 0, -15, 2, 240, -3, -3, -2, 0.8, 800, 400, -0.3, -0.3, -0.3, -0.3, -0.6, -0.6),
    (8000, 60, 15, 40, 300, 3, 3, 2, 1.2, 1100, 700, 0.3, 0.3, 0.3, 0.3, 0.6, 0.6),
)
BIAS = (0.05, -0.03, 0.08, 0.1)


def _vehicles(n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    centre = np.stack([-rng.uniform(12, 90, n), rng.uniform(-9, 9, n)], axis=1)
    heading = rng.choice([90.0, 270.0], n) + rng.normal(0, 3, n)
    size = np.stack([rng.uniform(4, 5, n), rng.uniform(1.7, 2, n), rng.uniform(1.4, 1.7, n)], 1)
    speed = rng.uniform(3, 15, n)
    vel = np.stack([speed * np.sin(np.radians(heading)), speed * np.cos(np.radians(heading))], 1)
    return centre, heading, size, vel


def test_pack_unpack_round_trip() -> None:
    x = SPACE.pack(CAM, 0.25, BIAS)
    cam, dt = SPACE.unpack(x, CAM, 0.0)
    assert np.allclose(SPACE.pack(cam, dt, SPACE.unpack_bias(x)), x)
    assert dt == 0.25 and cam == CAM and SPACE.unpack_bias(x) == BIAS
    sub = FitSpace(
        1920, 1080, (True, True, False, True, True, False, False, False), SPACE.lower, SPACE.upper
    )
    assert sub.free[8:] == (False,) * 9  # aspect, principal point, box bias, lens fixed
    assert sub.unpack_bias(x + 1.0, BIAS) == BIAS
    x = sub.pack(CAM, 0.25)
    assert len(x) == 4
    cam, dt = sub.unpack(x + 1.0, CAM, 0.25)
    assert cam.roll_deg == CAM.roll_deg and cam.east_m == CAM.east_m and dt == 0.25
    assert cam.focal_px == CAM.focal_px + 1.0


@pytest.mark.parametrize("cam0", [CAM, LENS], ids=["pinhole", "lens"])
def test_analytic_jacobian_matches_finite_differences(cam0: PinholeCamera) -> None:
    centre, heading, size, vel = _vehicles(30)
    _, jac = _boxes_and_jacobian(cam0, centre, heading, size, vel, None, BIAS)
    assert jac is not None
    base = SPACE.pack_all(cam0, 0.0, BIAS)
    for k, name in enumerate(NAMES):
        h = 1e-5 * max(1.0, abs(base[k]))

        def boxes(delta: float, k: int = k) -> np.ndarray:
            v = base.copy()
            v[k] += delta
            cam, dt = SPACE.unpack(v, cam0, 0.0)
            bias = SPACE.unpack_bias(v)
            return _boxes_and_jacobian(cam, centre - vel * dt, heading, size, None, None, bias)[0]

        fd = (boxes(h) - boxes(-h)) / (2 * h)
        assert np.allclose(fd, jac[:, :, k], rtol=1e-4, atol=1e-5), name


@pytest.mark.parametrize("cam0", [CAM, LENS], ids=["pinhole", "lens"])
def test_jacobian_of_some_parameters_is_those_rows_of_the_whole(cam0: PinholeCamera) -> None:
    """The solver asks for its free parameters' derivatives only, from the corners its
    residuals projected: the same numbers as the whole Jacobian's rows, zero elsewhere."""
    from roadsync.geometry.boxes import _biased, _boxes_and_jacobian_by_param, _jacobian, _project

    centre, heading, size, vel = _vehicles(30, seed=3)
    whole_boxes, whole = _boxes_and_jacobian_by_param(cam0, centre, heading, size, vel, None, BIAS)
    assert whole is not None
    p = _project(cam0, centre, heading, size)
    for rows in ([0, 1, 2, 3, 4], [5, 6, 7, 11, 12, 13, 14], [8, 9, 10, 15, 16]):
        boxes, part = _biased(p.boxes, _jacobian(p, vel, np.array(rows)), BIAS)
        assert part is not None
        assert np.array_equal(boxes, whole_boxes, equal_nan=True)
        assert np.array_equal(part[rows], whole[rows], equal_nan=True)
        others = np.setdiff1d(np.arange(len(NAMES)), [*rows, 11, 12, 13, 14])
        assert not part[others].any()


def test_recovers_a_known_camera_from_noisy_boxes() -> None:
    centre, heading, size, vel = _vehicles(400, seed=1)
    true_dt = 0.2
    boxes, _ = _boxes_and_jacobian(CAM, centre - vel * true_dt, heading, size)
    rng = np.random.default_rng(2)
    boxes = boxes + rng.normal(0, 1.0, boxes.shape)
    boxes[:20] += 60.0  # some wrong matches
    ok = np.isfinite(boxes).all(axis=1)
    data = BoxData(
        boxes[ok],
        centre[ok],
        vel[ok],
        heading[ok],
        size[ok],
        np.ones((ok.sum(), 4), bool),
        np.arange(ok.sum()).astype(str),
        np.full(ok.sum(), 1.0),
    )
    start = CAM.with_(
        focal_px=1700.0,
        pitch_deg=13.0,
        roll_deg=0.0,
        height_m=7.0,
        heading_deg=272.0,
        east_m=0.0,
        north_m=0.0,
    )
    space = FitSpace(1920, 1080, (True,) * 9, SPACE.lower, SPACE.upper)  # principal point known
    fit = fit_camera(data, start.with_(aspect=1.0), 0.0, space, max_nfev=100)
    c = fit.camera
    assert c.aspect == pytest.approx(CAM.aspect, abs=0.003)
    assert c.focal_px == pytest.approx(CAM.focal_px, rel=0.01)
    assert c.pitch_deg == pytest.approx(CAM.pitch_deg, abs=0.05)
    assert c.roll_deg == pytest.approx(CAM.roll_deg, abs=0.05)
    assert c.height_m == pytest.approx(CAM.height_m, abs=0.05)
    assert c.heading_deg == pytest.approx(CAM.heading_deg, abs=0.05)
    assert fit.time_offset_s == pytest.approx(true_dt, abs=0.01)
    assert np.all(np.isfinite(np.diag(fit.covariance)))


def _data_from(cam: PinholeCamera, n: int, seed: int, noise_px: float = 1.0) -> BoxData:
    centre, heading, size, vel = _vehicles(n, seed=seed)
    boxes, _ = _boxes_and_jacobian(cam, centre, heading, size)
    boxes = boxes + np.random.default_rng(seed + 1).normal(0, noise_px, boxes.shape)
    ok = np.isfinite(boxes).all(axis=1)
    m = int(ok.sum())
    return BoxData(
        boxes[ok],
        centre[ok],
        vel[ok],
        heading[ok],
        size[ok],
        np.ones((m, 4), bool),
        np.arange(m).astype(str),
        np.full(m, noise_px),
    )


def test_prior_holds_a_parameter_the_data_cannot_see() -> None:
    """Height and pitch trade off almost perfectly with a handful of distant boxes; a
    prior on the height (the installer's value) holds it, and the fit says the prior did
    most of the work; without the prior the same data let it wander."""
    data = _data_from(CAM, 6, seed=5, noise_px=2.0)
    free = (False, True, False, True, False, False, False, False)
    start = CAM.with_(height_m=9.0, pitch_deg=12.0)
    loose = FitSpace(1920, 1080, free, SPACE.lower, SPACE.upper)
    held = FitSpace(
        1920,
        1080,
        free,
        SPACE.lower,
        SPACE.upper,
        prior_mean=(np.nan, np.nan, np.nan, 8.2),
        prior_sd=(np.nan, np.nan, np.nan, 0.3),
    )
    fit = fit_camera(data, start, 0.0, held, loss="linear")
    assert abs(fit.camera.height_m - CAM.height_m) < 0.5
    assert set(fit.data_share) == {"height_m"}
    assert 0.0 <= fit.data_share["height_m"] < 1.0
    many = fit_camera(_data_from(CAM, 400, seed=6), start, 0.0, held, loss="linear")
    assert many.data_share["height_m"] > fit.data_share["height_m"]  # more data, less prior
    assert abs(many.camera.height_m - CAM.height_m) < 0.05
    free_fit = fit_camera(data, start, 0.0, loose, loss="linear")
    assert np.sqrt(free_fit.covariance[1, 1]) > np.sqrt(fit.covariance[1, 1])


def test_prior_residuals_are_outside_the_robust_loss() -> None:
    """The solve minimises sum(soft_l1 of the data) + sum(prior residual^2): the prior is
    a Gaussian term even when far from the data (a robust loss would cap its pull)."""
    from scipy.optimize import minimize_scalar

    from roadsync.sync.lsq_fit import EDGE_WEIGHTS, box_residuals

    data = _data_from(CAM, 10, seed=7, noise_px=0.5)
    free = (False, True, False, False, False, False, False, False)
    space = FitSpace(
        1920,
        1080,
        free,
        SPACE.lower,
        SPACE.upper,
        prior_mean=(np.nan, 14.0),
        prior_sd=(np.nan, 0.01),
    )
    c = 2.0

    def objective(pitch: float) -> float:
        r = box_residuals(CAM.with_(pitch_deg=pitch), 0.0, data) * EDGE_WEIGHTS / 0.5
        z = (r[np.isfinite(r)] / c) ** 2
        return float(np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)) * c * c + ((pitch - 14.0) / 0.01) ** 2)

    best = minimize_scalar(
        objective, bounds=(10.0, 15.0), method="bounded", options={"xatol": 1e-7}
    )
    fit = fit_camera(data, CAM, 0.0, space, loss="soft_l1", f_scale=c)
    assert fit.camera.pitch_deg == pytest.approx(best.x, abs=2e-4)
    assert 11.2 < best.x < 13.9  # a real compromise between the data and the prior
