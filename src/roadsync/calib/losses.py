"""The paper's calibration loss: L2 on pitch and roll, asymmetric Geman-McClure on vfov."""

from __future__ import annotations

from typing import Any

__all__ = ["calib_loss", "vfov_loss"]


def vfov_loss(pred: Any, truth: Any) -> Any:
    """Per-sample vfov loss (radians): Geman-McClure where pred <= truth, L2 otherwise.

    Predicting a smaller field of view (a longer focal length) is penalised less.
    """
    import torch

    d2 = (pred - truth) ** 2
    return torch.where(pred <= truth, d2 / (d2 + 1.0), d2)


def calib_loss(
    pred: dict[str, Any],
    truth: dict[str, Any],
    weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> Any:
    """Mean over the batch of (pitch error)^2 + (roll error)^2 + vfov_loss, radians.

    ``weights`` (pitch, roll, vfov) scale the three terms; (1, 1, 1) is the paper's loss.
    """
    pitch = (pred["pitch"] - truth["pitch"]) ** 2
    roll = (pred["roll"] - truth["roll"]) ** 2
    vfov = vfov_loss(pred["vfov"], truth["vfov"])
    return (weights[0] * pitch + weights[1] * roll + weights[2] * vfov).mean()
