"""What every format reads back: a camera's OpenCV numbers in the map frame."""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from roadsync.errors import InputError, OutputError
from roadsync.geometry.distortion import distort
from roadsync.io.atomic import write_error

__all__ = [
    "ExportedCamera",
    "Readback",
    "number_list",
    "project_opencv",
    "projector",
    "write_folder",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ExportedCamera:
    """A camera as an export gives it back: ``K``, OpenCV ``dist`` (k1 k2 p1 p2 k3),
    ``R``/``t`` from the map frame into the camera (OpenCV: x_cam = R x_map + t)."""

    id: str
    width: int
    height: int
    K: FloatArray
    dist: FloatArray
    R: FloatArray
    t: FloatArray

    def project(self, points_map: FloatArray) -> FloatArray:
        return project_opencv(self.K, self.dist, self.R, self.t, points_map)


@dataclass(frozen=True)
class Readback:
    """An export read back: its map frame's name and georeference, cameras, sensors
    (id -> (R, t) map -> sensor)."""

    frame: str
    georeference: dict[str, Any]
    cameras: dict[str, ExportedCamera]
    sensors: dict[str, tuple[FloatArray, FloatArray]] = field(default_factory=dict)


def projector() -> str:
    """Which projector the read-back checks use: ``cv2.projectPoints`` where OpenCV is
    installed (an implementation of the model independent of roadsync's), else
    ``roadsync`` (the same model through roadsync's own distortion)."""
    try:
        import cv2  # noqa: F401
    except ImportError:  # pragma: no cover - opencv is in the video and calib extras
        return "roadsync"
    return "cv2.projectPoints"


def project_opencv(
    k: FloatArray, dist: FloatArray, r: FloatArray, t: FloatArray, points: FloatArray
) -> FloatArray:
    """Pixels of map points through OpenCV's model: ``cv2.projectPoints`` where OpenCV is
    installed (:func:`projector`), else the same model written out here."""
    pts = np.asarray(points, dtype=float)
    if projector() == "cv2.projectPoints" and pts.ndim == 2 and len(pts):
        import cv2

        rvec, _ = cv2.Rodrigues(np.asarray(r, dtype=float))
        uv, _ = cv2.projectPoints(
            pts.reshape(-1, 1, 3),
            rvec,
            np.asarray(t, dtype=float).reshape(3, 1),
            np.asarray(k, dtype=float),
            np.asarray(dist, dtype=float).reshape(-1),
        )
        return np.asarray(uv.reshape(-1, 2), dtype=float)
    return _project_here(k, dist, r, t, pts)


def _project_here(
    k: FloatArray, dist: FloatArray, r: FloatArray, t: FloatArray, points: FloatArray
) -> FloatArray:
    cam = np.asarray(points, dtype=float) @ np.asarray(r).T + np.asarray(t)
    xn = cam[..., :2] / cam[..., 2:3]
    if np.any(dist):
        xn = distort(xn, dist)
    return np.stack(
        [k[0, 0] * xn[..., 0] + k[0, 1] * xn[..., 1] + k[0, 2], k[1, 1] * xn[..., 1] + k[1, 2]],
        axis=-1,
    )


def number_list(v: Any, n: int | tuple[int, ...], file: str, where: str) -> FloatArray:
    """A flat list of ``n`` finite numbers (nested lists flattened), or an InputError
    naming the file and the key."""
    sizes = (n,) if isinstance(n, int) else n
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if v is None or isinstance(v, str) or a.size not in sizes or not np.isfinite(a).all():
        raise InputError(
            f"expected {' or '.join(map(str, sizes))} finite numbers, got {v!r}",
            file=file,
            column=where,
        )
    return a


def write_folder(path: str | Path, fill: Callable[[Path], object]) -> Path:
    """Build a folder output in a staging folder beside it, then put it in place (an
    earlier folder is swapped out and removed): never a half-written folder at ``path``."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"cannot write {p}: it is a file (a folder output)")
    stage = p.parent / f".{p.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    old = p.parent / f".{p.name}.{os.getpid()}.{secrets.token_hex(4)}.old"
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        stage.mkdir()
        fill(stage)
        if p.exists():
            os.replace(p, old)
        os.replace(stage, p)
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        if old.exists() and not p.exists():
            os.replace(old, p)
        raise write_error(exc, p) from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)
    return p
