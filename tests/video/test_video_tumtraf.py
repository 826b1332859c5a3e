"""YOLOX-Nano on the real TUMTraf frame against the LiDAR labels projected into the image.

Six labelled vehicles are within 60 m of the camera and inside the image: five cars in the
queue on the left and a backlit truck far right. Nano at 416 px finds the five cars
(IoU >= 0.3 with the projected cuboid envelope) and misses the truck (best score 0.05), so
recall is 5/6 = 0.83; the floor 0.8 allows no further loss.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("onnxruntime")

RECALL_FLOOR = 0.8


def test_camera_centre_is_the_null_space(tumtraf_dir: Path, tumtraf_helpers: ModuleType) -> None:
    p = tumtraf_helpers.projection(tumtraf_dir)
    centre = tumtraf_helpers.camera_centre_lidar(p)
    np.testing.assert_allclose(p @ np.r_[centre, 1.0], 0.0, atol=1e-9)
    # the labelled road is 6-9 m below the LiDAR; the camera sits near it on the same pole
    assert np.linalg.norm(centre) < 5.0


def test_projected_cuboid_lands_on_a_detection(
    tumtraf_dir: Path, tumtraf_helpers: ModuleType, yolox_detector: object
) -> None:
    truth = tumtraf_helpers.vehicle_boxes(tumtraf_dir, max_range_m=60.0)
    assert len(truth) == 6
    frame = cv2.imread(str(tumtraf_dir / tumtraf_helpers.IMAGE))
    dets = yolox_detector.detect(frame)  # type: ignore[attr-defined]
    assert set(dets.class_id.tolist()) <= {2, 3, 5, 7}
    confident = dets.xyxy_px[dets.score >= 0.25]
    recall = tumtraf_helpers.recall(truth, confident, min_iou=0.3)
    print(f"TUMTraf south2 recall within 60 m: {recall:.3f} ({len(truth)} vehicles)")
    assert recall >= RECALL_FLOOR
    # the nearest car (lowest box bottom in the image) is found tightly
    nearest = truth[[np.argmax(truth[:, 3])]]
    best = tumtraf_helpers.iou_matrix(nearest, dets.xyxy_px).max()
    assert best > 0.8
