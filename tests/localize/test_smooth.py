"""The track smoother against references it must equal, and its invariants.

The banded smoother is the forward-backward (RTS) smoother of a constant-acceleration
model: on evenly sampled rows it must agree with simdkalman's smoother of that model;
its posterior variance must be the diagonal of the system's inverse; the causal filter
must be simdkalman's filter. A rotation of the scene rotates every output; a jump no
vehicle makes splits a track; the noise factor is recovered from the residuals.
"""

from __future__ import annotations

import numpy as np
import pytest
import simdkalman
from scipy.linalg import cho_solve_banded, cholesky_banded

from roadsync.localize.smooth import (
    JERK,
    _band,
    _inverse_band,
    noise_scale,
    smooth_tracks,
)


def _track(n: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A vehicle turning at 8 m/s (times, true positions, noisy positions, 0.3 m)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    heading = 0.3 + 0.15 * t
    v = np.stack([8.0 * np.sin(heading), 8.0 * np.cos(heading)], axis=1)
    truth = np.cumsum(v, axis=0) * 0.1 + np.array([5.0, 30.0])
    return t, truth, truth + rng.normal(0.0, 0.3, truth.shape)


def _ca_model(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    f = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    qq = q * np.array(
        [
            [dt**5 / 20, dt**4 / 8, dt**3 / 6],
            [dt**4 / 8, dt**3 / 3, dt**2 / 2],
            [dt**3 / 6, dt**2 / 2, dt],
        ]
    )
    return f, qq


def test_inverse_band_is_the_inverse() -> None:
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0, 30, 250))
    seg = np.repeat([0, 1, 2], [90, 100, 60])
    w = 1.0 / rng.uniform(0.1, 3.0, 250) ** 2
    ab = _band(t, seg, w, JERK**2)
    factor = cholesky_banded(ab, lower=False)
    inv = cho_solve_banded((factor, False), np.eye(250))  # every column, LAPACK
    diag, band = _inverse_band(factor, seg)
    np.testing.assert_allclose(diag, np.diag(inv), rtol=1e-6)
    for m in range(1, band.shape[1] + 1):
        np.testing.assert_allclose(band[:-m, m - 1], np.diag(inv, m), rtol=1e-6, atol=1e-12)


def test_smoother_is_the_rts_smoother_of_its_model() -> None:
    """Evenly sampled: the smoothed positions of simdkalman's constant-acceleration
    smoother (the discrete penalty is that model's prior up to its end rows and the
    divided difference's weighting: within a tenth of the 0.3 m noise away from the
    ends, and as close to the truth)."""
    t, truth, meas = _track()
    mine = smooth_tracks(np.zeros(len(t)), t, meas, 0.3)
    f, qq = _ca_model(0.1, JERK**2)
    kf = simdkalman.KalmanFilter(f, qq, np.array([[1.0, 0.0, 0.0]]), 0.09)
    ref = kf.compute(
        meas.T,
        0,
        initial_value=np.zeros(3),
        initial_covariance=np.diag([1e4, 1e4, 1e4]),
        smoothed=True,
    ).smoothed.observations.mean.T
    inner = slice(30, -30)
    assert np.abs(mine.position_en[inner] - ref[inner]).max() < 0.03
    err = np.hypot(*(mine.position_en - truth).T)[inner]
    err_ref = np.hypot(*(ref - truth).T)[inner]
    rmse, rmse_ref = np.sqrt(np.mean(err**2)), np.sqrt(np.mean(err_ref**2))
    assert rmse <= 1.1 * rmse_ref, (rmse, rmse_ref)
    assert rmse < 0.5 * 0.3 * np.sqrt(2)  # it halves the noise or better


def test_causal_mode_is_the_kalman_filter_of_its_model() -> None:
    t, _, meas = _track(200)
    mine = smooth_tracks(np.zeros(len(t)), t, meas, 0.3, causal=True)
    f, qq = _ca_model(0.1, JERK**2)
    kf = simdkalman.KalmanFilter(f, qq, np.array([[1.0, 0.0, 0.0]]), 0.09)
    for axis in (0, 1):
        ref = kf.compute(
            meas[:, axis],
            0,
            initial_value=[meas[0, axis], 0.0, 0.0],
            initial_covariance=np.diag([0.09, 15.0**2, 3.0**2]),
            filtered=True,
            smoothed=False,
        ).filtered.observations.mean
        np.testing.assert_allclose(mine.position_en[:, axis], ref, atol=1e-6)


def test_causal_never_looks_ahead() -> None:
    t, _, meas = _track(200)
    full = smooth_tracks(np.zeros(200), t, meas, 0.3, causal=True)
    changed = meas.copy()
    changed[120:] += 5.0
    part = smooth_tracks(np.zeros(200), t, changed, 0.3, causal=True)
    np.testing.assert_array_equal(full.position_en[:120], part.position_en[:120])
    assert not np.allclose(full.position_en[120:], part.position_en[120:])


@pytest.mark.parametrize("causal", [False, True])
def test_rotation_rotates_every_output(causal: bool) -> None:
    t, _, meas = _track(150)
    a = np.radians(37.0)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    base = smooth_tracks(np.zeros(150), t, meas, 0.4, lateral_m=0.1, causal=causal)
    turned = smooth_tracks(np.zeros(150), t, meas @ rot.T, 0.4, lateral_m=0.1, causal=causal)
    np.testing.assert_allclose(turned.position_en, base.position_en @ rot.T, atol=1e-8)
    np.testing.assert_allclose(turned.velocity_en, base.velocity_en @ rot.T, atol=1e-7)
    np.testing.assert_allclose(turned.sigma_m, base.sigma_m, rtol=1e-8)


def test_an_impossible_jump_splits_the_track() -> None:
    """Two vehicles under one id (a tracker's id switch 40 m away): two segments, and
    neither is pulled towards the other."""
    t, truth, meas = _track(200)
    meas[100:] += np.array([40.0, 0.0])
    truth = truth.copy()
    truth[100:] += np.array([40.0, 0.0])
    r = smooth_tracks(np.zeros(200), t, meas, 0.3)
    assert len(np.unique(r.segment)) == 2
    assert np.abs(r.position_en - truth).max() < 1.2


def test_noise_scale_recovers_the_noise_given_wrong() -> None:
    t, _, meas = _track(3000, seed=3)
    for given in (0.15, 0.3, 0.9):
        r = smooth_tracks(np.zeros(len(t)), t, meas, given)
        assert noise_scale(r.z2) == pytest.approx(0.3 / given, rel=0.1)


def test_sigma_covers_the_error_of_pure_noise() -> None:
    """The RMS-radius sigma of a 2D Gaussian holds 63 % of its errors (1 - 1/e)."""
    rows = [_track(300, seed=s) for s in range(20)]
    ids = np.repeat(np.arange(20), 300)
    t = np.concatenate([r[0] for r in rows])
    truth = np.concatenate([r[1] for r in rows])
    meas = np.concatenate([r[2] for r in rows])
    out = smooth_tracks(ids, t, meas, 0.3)
    inside = np.hypot(*(out.position_en - truth).T) <= out.sigma_m
    assert 0.55 <= inside.mean() <= 0.72, inside.mean()


def test_rows_without_position_stay_out() -> None:
    t, _, meas = _track(50)
    meas[10] = np.nan
    r = smooth_tracks(np.zeros(50), t, meas, 0.3)
    assert np.isnan(r.position_en[10]).all() and r.segment[10] == -1
    assert np.isfinite(r.position_en[np.arange(50) != 10]).all()


def test_a_track_of_horizon_boxes_does_not_break_the_smoother() -> None:
    # seen on a fitted camera: a fragment of 4 boxes at the horizon placed 1e3-1e6 km
    # away with 1-sigma up to 4e9 m made the banded system singular (LinAlgError)
    t, truth, meas = _track(60)
    far_t = np.array([2.0, 2.1, 2.3, 2.5])
    far_p = np.array([[-1.03e6, -1.12e5], [-2.03e4, -2.2e3], [-7.2e3, -7.9e2], [-1.7e4, -1.8e3]])
    far_s = np.array([3.9e9, 1.5e6, 1.9e5, 1.0e6])
    ids = np.r_[np.zeros(60), np.ones(4)]
    r = smooth_tracks(
        ids, np.r_[t, far_t], np.vstack([meas, far_p]), np.r_[np.full(60, 0.3), far_s]
    )
    assert np.isnan(r.position_en[60:]).all()
    err = np.hypot(*(r.position_en[:60] - truth).T)
    assert np.sqrt(np.mean(err**2)) < 0.3  # the real track smoothed as before


def test_an_unfactorable_system_falls_back_to_the_filter(monkeypatch: pytest.MonkeyPatch) -> None:
    import roadsync.localize.smooth as sm

    t, _, meas = _track(80)
    causal = smooth_tracks(np.zeros(80), t, meas, 0.3, causal=True)

    def refuse(*args: object, **kwargs: object) -> None:
        raise np.linalg.LinAlgError("3-th leading minor not positive definite")

    monkeypatch.setattr(sm, "cholesky_banded", refuse)
    r = smooth_tracks(np.zeros(80), t, meas, 0.3)
    np.testing.assert_allclose(r.position_en, causal.position_en)
