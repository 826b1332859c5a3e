"""YOLOX decoding, letterbox and NMS by hand; refusal of files that are no YOLOX model."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")

from roadsync.errors import InputError
from roadsync.video.detector import (
    COCO_VEHICLES,
    Detector,
    FrameDetections,
    YoloxOnnxDetector,
    decode_yolox,
    letterbox,
    load_detector,
    nms_class_aware,
    postprocess,
    yolox_grid,
)


def test_letterbox_scales_and_pads_bottom_right() -> None:
    frame = np.full((100, 200, 3), 7, np.uint8)
    tensor, ratio = letterbox(frame, (416, 416))
    assert tensor.shape == (1, 3, 416, 416) and tensor.dtype == np.float32
    assert ratio == pytest.approx(2.08)
    assert np.all(tensor[0, :, :208, :] == 7.0)
    assert np.all(tensor[0, :, 208:, :] == 114.0)


def test_grid_order_and_size() -> None:
    grid, stride = yolox_grid((32, 64))
    assert grid.shape == (4 * 8 + 2 * 4 + 1 * 2, 2)
    assert grid[11].tolist() == [3, 1] and stride[11, 0] == 8  # row 1, column 3 at stride 8
    assert grid[32].tolist() == [0, 0] and stride[32, 0] == 16
    assert stride[-1, 0] == 32


def test_decode_by_hand() -> None:
    raw = np.zeros((42, 5 + 3), np.float32)
    raw[11] = [0.5, 0.0, np.log(2.0), 0.0, 0.8, 0.1, 0.5, 0.25]  # stride 8, cell (3, 1)
    boxes, scores = decode_yolox(raw, (32, 64))
    # centre ((0.5 + 3) * 8, (0 + 1) * 8) = (28, 8); size (2 * 8, 1 * 8) = (16, 8)
    np.testing.assert_allclose(boxes[11], [20.0, 4.0, 36.0, 12.0], atol=1e-5)
    np.testing.assert_allclose(scores[11], [0.08, 0.4, 0.2], atol=1e-6)


def test_decode_refuses_wrong_anchor_count() -> None:
    with pytest.raises(ValueError, match="anchors"):
        decode_yolox(np.zeros((41, 8), np.float32), (32, 64))


def test_nms_is_class_aware() -> None:
    xyxy = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [0, 0, 10, 10], [50, 50, 60, 60]], np.float32)
    score = np.array([0.6, 0.9, 0.5, 0.7], np.float32)
    cls = np.array([2, 2, 7, 2], np.int64)
    keep = nms_class_aware(xyxy, score, cls, iou_threshold=0.45)
    assert keep.tolist() == [1, 3, 2]  # box 0 suppressed by box 1 (same class); sorted by score
    assert nms_class_aware(xyxy[:0], score[:0], cls[:0], 0.45).tolist() == []


def test_postprocess_keeps_requested_classes_in_frame_pixels() -> None:
    boxes = np.array([[10, 10, 50, 30], [100, 100, 120, 130], [0, 0, 5, 5]], np.float32)
    scores = np.zeros((3, 80), np.float32)
    scores[0, 2], scores[1, 0], scores[2, 7] = 0.9, 0.95, 0.05  # car, person, weak truck
    dets = postprocess(
        boxes, scores, ratio=0.5, frame_hw=(1000, 1000), score_threshold=0.1,
        iou_threshold=0.45, class_ids=tuple(COCO_VEHICLES),
    )  # fmt: skip
    assert dets.class_id.tolist() == [2]
    np.testing.assert_allclose(dets.xyxy_px, [[20, 20, 100, 60]])


def test_frame_detections_validates_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        FrameDetections(np.zeros((2, 3), np.float32), np.zeros(2, np.float32), np.zeros(2))
    assert len(FrameDetections.empty()) == 0


# --- refusal of bad detector files ----------------------------------------------------------


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _field(number: int, payload: bytes | int) -> bytes:
    if isinstance(payload, int):
        return _varint(number << 3) + _varint(payload)
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def _identity_onnx(shape: tuple[int, ...]) -> bytes:
    """A valid ONNX model (Identity, float input/output of ``shape``), hand-encoded protobuf."""
    dims = b"".join(_field(1, _field(1, d)) for d in shape)
    tensor_type = _field(1, _field(1, 1) + _field(2, dims))  # TypeProto.tensor_type (FLOAT)

    def value_info(name: bytes) -> bytes:
        return _field(1, name) + _field(2, tensor_type)

    node = _field(1, b"x") + _field(2, b"y") + _field(4, b"Identity")
    graph = _field(1, node) + _field(2, b"g") + _field(11, value_info(b"x"))
    graph += _field(12, value_info(b"y"))
    return _field(1, 8) + _field(8, _field(2, 13)) + _field(7, graph)


@pytest.fixture
def identity_model(tmp_path: Path) -> Path:
    path = tmp_path / "identity.onnx"
    path.write_bytes(_identity_onnx((1, 3, 64, 64)))
    return path


def test_non_yolox_onnx_is_refused(identity_model: Path) -> None:
    pytest.importorskip("onnxruntime")
    with pytest.raises(InputError, match="not a YOLOX model") as info:
        YoloxOnnxDetector(identity_model)
    assert info.value.file == str(identity_model)


@pytest.mark.parametrize("content", [None, b"", b"this is not an onnx file" * 10])
def test_missing_empty_or_garbage_model_is_refused(tmp_path: Path, content: bytes | None) -> None:
    pytest.importorskip("onnxruntime")
    path = tmp_path / "model.onnx"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match="model") as info:
        load_detector(path)
    assert info.value.file == str(path)


def test_yolox_nano_reads_its_input_size(yolox_detector: YoloxOnnxDetector) -> None:
    assert yolox_detector.input_hw == (416, 416)
    assert isinstance(yolox_detector, Detector)
    empty = yolox_detector.detect(np.full((480, 640, 3), 114, np.uint8))
    assert len(empty) == 0


# --- the seam for other detectors ----------------------------------------------------------


def test_detector_from_factory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "my_detectors.py").write_text(
        "import numpy as np\n"
        "from roadsync.video import FrameDetections\n"
        "class Fixed:\n"
        "    def __init__(self, label='car'):\n"
        "        self.class_names = {0: label}\n"
        "    def detect(self, frame_bgr):\n"
        "        return FrameDetections(np.array([[1, 2, 3, 4]], np.float32),\n"
        "                               np.array([0.9], np.float32), np.array([0]))\n"
        "def make(label='car'):\n"
        "    return Fixed(label)\n"
        "def junk():\n"
        "    return 42\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    detector = load_detector("my_detectors:make", label="bus")
    assert detector.class_names == {0: "bus"}
    assert load_detector(detector) is detector
    with pytest.raises(InputError, match="lacks class_names"):
        load_detector("my_detectors:junk")
    with pytest.raises(InputError, match="cannot import"):
        load_detector("no_such_module_xyz:make")
    sys.modules.pop("my_detectors", None)
