"""Straight line segments of an image, for the geometric calibration.

OpenCV's Line Segment Detector (``cv2.createLineSegmentDetector``, von Gioi et al.) is
used where the installed OpenCV has it (it was missing from some 4.x builds for licence
reasons and is back since 4.5.1). Without it the fallback is Canny edges and the
probabilistic Hough transform (``cv2.HoughLinesP``), which finds the same long straight
edges less precisely (its segments are fitted to edge pixels at 1 px / 0.5 deg steps).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["detect_segments", "lsd_available"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


def lsd_available() -> bool:
    """Whether the installed OpenCV has a working Line Segment Detector."""
    import cv2

    try:
        cv2.createLineSegmentDetector().detect(np.zeros((8, 8), np.uint8))
    except (AttributeError, cv2.error):
        return False
    return True


def detect_segments(
    gray: NDArray[np.uint8], min_length_px: float, max_segments: int = 800
) -> FloatArray:
    """Segments (n, 4: x1 y1 x2 y2, pixels) at least ``min_length_px`` long, longest first,
    at most ``max_segments`` of them."""
    import cv2

    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"gray: expected a uint8 image (H, W), got {gray.dtype} {gray.shape}")
    found: Any
    if lsd_available():
        found = cv2.createLineSegmentDetector().detect(gray)[0]
    else:
        log.info("OpenCV has no LSD: Canny + probabilistic Hough segments instead")
        edges = cv2.Canny(gray, 60, 150)
        found = cv2.HoughLinesP(
            edges, 1, math.pi / 360, 40, minLineLength=int(min_length_px), maxLineGap=3
        )
    seg = np.zeros((0, 4)) if found is None else np.asarray(found, dtype=float).reshape(-1, 4)
    seg = seg[~_on_border(seg, gray.shape[1], gray.shape[0])]
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    order = np.argsort(-length, kind="stable")
    order = order[length[order] >= min_length_px][:max_segments]
    return seg[order]


def _on_border(
    seg: FloatArray, width: int, height: int, margin_px: float = 4.0
) -> NDArray[np.bool_]:
    """Segments that run along the image's border (its frame, a crop's or rotation's
    edge): both ends within ``margin_px`` of the same side."""
    x, y = seg[:, [0, 2]], seg[:, [1, 3]]
    near = [x < margin_px, x > width - 1 - margin_px, y < margin_px, y > height - 1 - margin_px]
    return np.any([side.all(axis=1) for side in near], axis=0)
