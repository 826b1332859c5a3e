"""The 256 angle bins of the three heads (radians), as in SPEC CamCalib and the paper."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["N_BINS", "PITCH_RANGE_RAD", "ROLL_RANGE_RAD", "VFOV_RANGE_RAD", "bin_centres"]

N_BINS = 256
VFOV_RANGE_RAD = (0.2617, 2.1)  # 15 .. 120.3 deg
PITCH_RANGE_RAD = (-0.6, 0.6)  # +-34.4 deg
ROLL_RANGE_RAD = (-0.6, 0.6)


def bin_centres(lo: float, hi: float, n: int = N_BINS) -> NDArray[np.float64]:
    """``n`` bin centres spread uniformly from ``lo`` to ``hi`` (both included, as SPEC)."""
    return np.linspace(lo, hi, n)
