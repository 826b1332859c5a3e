"""The paper's Adam optimisation on data made with L_phi itself."""

from __future__ import annotations

import numpy as np
import pytest

from roadsync.geometry.paper import PaperParams, paper_distance_bearing
from roadsync.sync.paper_fit import adam_fit, paper_loss

TRUE = PaperParams(vfov_deg=36.0, pitch_deg=11.0, height_m=8.5, heading_deg=271.0)


def _data(n: int = 400) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(0)
    x = rng.uniform(100, 1820, n)
    y = rng.uniform(600, 1070, n)
    d, a = paper_distance_bearing(x, y, 1920, 1080, TRUE)
    return x, y, d, a


def test_gradient_matches_finite_differences() -> None:
    x, y, d, a = _data()
    p = PaperParams(40.0, 12.0, 8.0, 268.0)
    _, g = paper_loss(x, y, d, a, 1920, 1080, p)
    for k in range(4):
        h = 1e-5
        v = p.as_array()
        v[k] += h
        lp, _ = paper_loss(x, y, d, a, 1920, 1080, PaperParams.from_array(v))
        v[k] -= 2 * h
        lm, _ = paper_loss(x, y, d, a, 1920, 1080, PaperParams.from_array(v))
        assert g[k] == pytest.approx((lp - lm) / (2 * h), rel=1e-4)


def test_adam_lowers_the_loss_and_approaches_the_truth() -> None:
    x, y, d, a = _data()
    start = PaperParams(36.0 * 1.15, 11.0 - 3.0, 8.5 + 1.0, 271.0 + 2.0)
    lo = np.array([3.0, 0.0, 2.0, 241.0])
    hi = np.array([100.0, 60.0, 40.0, 301.0])
    fit = adam_fit(x, y, d, a, 1920, 1080, start, lo, hi)
    assert fit.loss_final < 0.01 * fit.loss_initial
    assert fit.iterations <= 30000
    assert fit.params.heading_deg == pytest.approx(TRUE.heading_deg, abs=0.3)
    assert fit.params.pitch_deg == pytest.approx(TRUE.pitch_deg, abs=1.0)
