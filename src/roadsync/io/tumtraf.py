"""TUM Traffic (TUMTraf, Providentia++) calibration files: the camera's intrinsics.

A TUMTraf camera file holds the raw camera's ``intrinsic_camera_matrix`` and
``dist_coefficients`` and, per LiDAR, ``projection_from_<lidar>``: the 3 x 4 matrix
from LiDAR coordinates to pixels of the undistorted image. Boxes drawn from that matrix
(as the dataset's 2D labels of projected cuboids are) live in that image: its K is the
upper triangular factor of the matrix's left 3 x 3 block (RQ decomposition), with no
distortion left.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import rq

from roadsync.errors import InputError

__all__ = ["decompose_projection", "tumtraf_intrinsics"]


def decompose_projection(p: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """K (upper triangular, positive diagonal, K[2, 2] = 1) and R (a rotation) of a
    3 x 4 projection matrix P = s K [R | t]."""
    m = np.asarray(p, dtype=float)
    if m.shape != (3, 4) or not np.isfinite(m).all():
        raise ValueError(f"expected a finite 3 x 4 projection matrix, got shape {m.shape}")
    k, r = rq(m[:, :3])
    sign = np.diag(np.sign(np.diag(k)))
    k, r = k @ sign, sign @ r
    if np.linalg.det(r) < 0:
        r = -r
    return k / k[2, 2], r


def tumtraf_intrinsics(path: str | Path, lidar: str = "s110_lidar_ouster_south") -> dict[str, Any]:
    """The site file's ``intrinsics:`` (fx, fy, cx, cy) of the undistorted image that a
    TUMTraf camera's projection from ``lidar`` draws into."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot be read as a TUMTraf calibration: {exc}", file=str(p)) from None
    key = f"projection_from_{lidar}"
    if not isinstance(data, dict) or key not in data:
        raise InputError(f"no {key!r} in the calibration", file=str(p), column=key)
    try:
        k, _ = decompose_projection(data[key])
    except ValueError as exc:
        raise InputError(str(exc), file=str(p), column=key) from None
    return {"fx": float(k[0, 0]), "fy": float(k[1, 1]), "cx": float(k[0, 2]), "cy": float(k[1, 2])}
