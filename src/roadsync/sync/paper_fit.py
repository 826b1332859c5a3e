"""The paper's optimisation: Adam on phi = {vfov, pitch, H, omega_h}.

loss = mean((a_hat - a)^2 + (d_hat - d)^2) with bearings a in degrees and distances d in
metres; learning rate 1e-3 in those units (degrees and metres); bounds are enforced by
projection after each step. Gradients are analytic (see geometry.paper), so no torch is
needed. Instead of a fixed 30,000 epochs the loop stops once the loss has stopped falling
(the best loss improved by less than ``tol`` relatively over the last ``window``
iterations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from roadsync.geometry.geodesy import wrap_deg
from roadsync.geometry.paper import PaperParams, paper_distance_bearing

__all__ = ["PaperFit", "adam_fit", "paper_loss"]


@dataclass(frozen=True)
class PaperFit:
    params: PaperParams
    loss_initial: float
    loss_final: float
    iterations: int
    converged: bool


def paper_loss(
    x_px: NDArray,
    y_px: NDArray,
    d_ref: NDArray,
    a_ref: NDArray,
    width: int,
    height: int,
    p: PaperParams,
) -> tuple[float, NDArray]:
    """The loss and its gradient with respect to (vfov, pitch, H, heading)."""
    d, a, jd, ja = paper_distance_bearing(x_px, y_px, width, height, p, jacobian=True)
    ok = np.isfinite(d)
    if not ok.any():
        return float("inf"), np.zeros(4)
    rd = d[ok] - d_ref[ok]
    ra = wrap_deg(a[ok] - a_ref[ok])
    n = ok.sum()
    loss = float((rd @ rd + ra @ ra) / n)
    grad = 2.0 * (jd[ok].T @ rd + ja[ok].T @ ra) / n
    return loss, grad


def adam_fit(
    x_px: NDArray,
    y_px: NDArray,
    d_ref: NDArray,
    a_ref: NDArray,
    width: int,
    height: int,
    start: PaperParams,
    lower: NDArray,
    upper: NDArray,
    *,
    lr: float = 1e-3,
    max_iter: int = 30000,
    tol: float = 1e-5,
    window: int = 500,
) -> PaperFit:
    """Projected Adam from ``start`` within [lower, upper]."""
    x = np.clip(start.as_array(), lower, upper)
    m = np.zeros(4)
    v = np.zeros(4)
    b1, b2, eps = 0.9, 0.999, 1e-8
    loss0, _ = paper_loss(x_px, y_px, d_ref, a_ref, width, height, PaperParams.from_array(x))
    best_hist = np.empty(max_iter + 1)
    best_hist[0] = loss0
    best_x, best = x.copy(), loss0
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        loss, g = paper_loss(x_px, y_px, d_ref, a_ref, width, height, PaperParams.from_array(x))
        if loss < best:
            best, best_x = loss, x.copy()
        best_hist[it] = best
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        step = lr * (m / (1 - b1**it)) / (np.sqrt(v / (1 - b2**it)) + eps)
        x = np.clip(x - step, lower, upper)
        if it > window and np.isfinite(best_hist[it - window]):
            if best_hist[it - window] - best <= tol * max(abs(best), 1e-12):
                converged = True
                break
    return PaperFit(PaperParams.from_array(best_x), loss0, best, it, converged)
