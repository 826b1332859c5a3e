"""Vehicle detectors: the :class:`Detector` seam and a YOLOX ONNX implementation.

A detector is anything with a ``class_names`` mapping and a ``detect(frame_bgr)`` method
that returns :class:`FrameDetections` in the frame's pixels. :class:`YoloxOnnxDetector`
runs a YOLOX-format ONNX export (the official ``export_onnx.py`` without decoding in the
graph) through onnxruntime: letterbox, grid/stride decoding, class-aware NMS, all numpy.

Other detectors (a model from a package the user installs) plug in through
:func:`load_detector` with a ``"package.module:factory"`` string, or by passing an object
that satisfies :class:`Detector` to :func:`roadsync.video.track_video`; nothing heavy is
imported here at module level.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from roadsync.errors import InputError

__all__ = [
    "COCO_VEHICLES",
    "Detector",
    "FrameDetections",
    "YoloxOnnxDetector",
    "decode_yolox",
    "letterbox",
    "load_detector",
    "nms_class_aware",
]

COCO_VEHICLES: dict[int, str] = {2: "car", 3: "motorcycle", 5: "bus", 7: "truck"}
"""COCO class ids of the vehicles roadsync keeps, with their contract names."""

YOLOX_STRIDES: tuple[int, ...] = (8, 16, 32)
LETTERBOX_VALUE = 114.0


@dataclass(frozen=True)
class FrameDetections:
    """Detections of one frame as parallel arrays (boxes in frame pixels, x1 < x2, y1 < y2).

    ``xyxy_px`` is ``(N, 4)`` float, ``score`` ``(N,)`` float in [0, 1], ``class_id``
    ``(N,)`` int (keys of the detector's ``class_names``).
    """

    xyxy_px: npt.NDArray[np.float32]
    score: npt.NDArray[np.float32]
    class_id: npt.NDArray[np.int64]

    def __post_init__(self) -> None:
        n = len(self.score)
        if self.xyxy_px.shape != (n, 4) or self.class_id.shape != (n,) or self.score.ndim != 1:
            raise ValueError(
                "FrameDetections needs xyxy_px (N, 4), score (N,), class_id (N,); got "
                f"{self.xyxy_px.shape}, {self.score.shape}, {self.class_id.shape}"
            )

    @classmethod
    def empty(cls) -> FrameDetections:
        """No detection."""
        return cls(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64))

    def __len__(self) -> int:
        return len(self.score)

    def keep(self, mask: npt.NDArray[np.bool_] | npt.NDArray[np.intp]) -> FrameDetections:
        """The subset selected by a boolean mask or an index array."""
        return FrameDetections(self.xyxy_px[mask], self.score[mask], self.class_id[mask])


@runtime_checkable
class Detector(Protocol):
    """What :func:`roadsync.video.track_video` needs from a detector."""

    class_names: Mapping[int, str]
    """Class id -> name; the names ``car``, ``bus``, ``truck``, ``motorcycle`` are kept."""

    def detect(self, frame_bgr: npt.NDArray[np.uint8]) -> FrameDetections:
        """Detect objects in one ``(H, W, 3)`` uint8 BGR frame."""
        ...


# --- pure numpy steps ----------------------------------------------------------------------


def letterbox(
    frame_bgr: npt.NDArray[np.uint8], input_hw: tuple[int, int]
) -> tuple[npt.NDArray[np.float32], float]:
    """YOLOX letterbox: scale to fit ``input_hw`` keeping aspect, pad bottom/right with 114.

    Returns the ``(1, 3, H, W)`` float32 BGR tensor (0..255) and the scale ``ratio``
    (model pixels per frame pixel).
    """
    import cv2

    h, w = frame_bgr.shape[:2]
    ratio = min(input_hw[0] / h, input_hw[1] / w)
    new_w, new_h = round(w * ratio), round(h * ratio)
    resized = cv2.resize(frame_bgr, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    canvas = np.full((*input_hw, 3), LETTERBOX_VALUE, dtype=np.float32)
    canvas[:new_h, :new_w] = resized
    return np.ascontiguousarray(canvas.transpose(2, 0, 1)[None]), ratio


@functools.lru_cache(maxsize=8)
def yolox_grid(
    input_hw: tuple[int, int], strides: tuple[int, ...] = YOLOX_STRIDES
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Anchor-cell offsets ``(A, 2)`` (x, y) and strides ``(A, 1)`` in YOLOX output order.

    Cached per input size; the arrays are read-only.
    """
    grids, scales = [], []
    for s in strides:
        gh, gw = input_hw[0] // s, input_hw[1] // s
        yy, xx = np.meshgrid(np.arange(gh), np.arange(gw), indexing="ij")
        grids.append(np.stack([xx, yy], axis=-1).reshape(-1, 2))
        scales.append(np.full((gh * gw, 1), s))
    grid, stride = (
        np.concatenate(grids).astype(np.float32),
        np.concatenate(scales).astype(np.float32),
    )
    grid.flags.writeable = stride.flags.writeable = False
    return grid, stride


def decode_yolox(
    raw: npt.NDArray[np.float32],
    input_hw: tuple[int, int],
    strides: tuple[int, ...] = YOLOX_STRIDES,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Decode a raw YOLOX head ``(A, 5 + C)`` into boxes ``(A, 4)`` xyxy and scores ``(A, C)``.

    Boxes are in model-input pixels; scores are objectness times class probability.
    """
    grid, stride = yolox_grid(input_hw, strides)
    if raw.shape[0] != grid.shape[0]:
        raise ValueError(f"YOLOX output has {raw.shape[0]} anchors, grid has {grid.shape[0]}")
    centre = (raw[:, :2] + grid) * stride
    half = np.exp(np.clip(raw[:, 2:4], -20.0, 20.0)) * stride / 2.0
    boxes = np.concatenate([centre - half, centre + half], axis=1)
    scores = raw[:, 4:5] * raw[:, 5:]
    return boxes.astype(np.float32), scores.astype(np.float32)


def nms_class_aware(
    xyxy: npt.NDArray[np.float32],
    score: npt.NDArray[np.float32],
    class_id: npt.NDArray[np.int64],
    iou_threshold: float,
) -> npt.NDArray[np.intp]:
    """Indices kept by per-class greedy NMS, highest score first (OpenCV's batched NMS)."""
    import cv2

    if len(score) == 0:
        return np.zeros(0, np.intp)
    xywh = np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], axis=1)
    kept = cv2.dnn.NMSBoxesBatched(
        xywh.astype(np.float64).tolist(),
        score.astype(np.float64).tolist(),
        class_id.astype(np.int32).tolist(),
        score_threshold=0.0,
        nms_threshold=float(iou_threshold),
    )
    keep = np.asarray(kept, dtype=np.intp).reshape(-1)
    return keep[np.argsort(-score[keep], kind="stable")]


def postprocess(
    boxes: npt.NDArray[np.float32],
    scores: npt.NDArray[np.float32],
    *,
    ratio: float,
    frame_hw: tuple[int, int],
    score_threshold: float,
    iou_threshold: float,
    class_ids: tuple[int, ...] | None = None,
) -> FrameDetections:
    """Best class per anchor, threshold, NMS, and boxes back to frame pixels (clipped)."""
    columns = np.arange(scores.shape[1])
    if class_ids is not None:
        columns = np.array(sorted(c for c in class_ids if 0 <= c < scores.shape[1]), np.int64)
    candidates = scores[:, columns]
    best_column = candidates.argmax(axis=1)
    best_score = candidates[np.arange(len(best_column)), best_column]
    best = columns[best_column]
    sel = np.flatnonzero(best_score >= score_threshold)
    xyxy = boxes[sel] / ratio
    xyxy[:, [0, 2]] = xyxy[:, [0, 2]].clip(0, frame_hw[1])
    xyxy[:, [1, 3]] = xyxy[:, [1, 3]].clip(0, frame_hw[0])
    dets = FrameDetections(xyxy.astype(np.float32), best_score[sel], best[sel].astype(np.int64))
    valid = (dets.xyxy_px[:, 2] > dets.xyxy_px[:, 0]) & (dets.xyxy_px[:, 3] > dets.xyxy_px[:, 1])
    dets = dets.keep(valid)
    return dets.keep(nms_class_aware(dets.xyxy_px, dets.score, dets.class_id, iou_threshold))


# --- the onnxruntime detector -------------------------------------------------------------


@dataclass
class YoloxOnnxDetector:
    """A YOLOX-format ONNX model (COCO classes by default) run with onnxruntime on CPU.

    The input size is read from the model. ``score_threshold`` is low on purpose: ByteTrack
    uses low-score boxes in its second association stage. ``class_names`` defaults to the
    COCO vehicles; only those classes are decoded (pass ``None``-free mapping of your own
    model's vehicle ids otherwise).
    """

    path: str | Path
    score_threshold: float = 0.1  # keep low-score boxes for ByteTrack's second stage
    iou_threshold: float = 0.45  # NMS, as in the YOLOX demo
    class_names: Mapping[int, str] = field(default_factory=lambda: dict(COCO_VEHICLES))
    threads: int | None = None  # onnxruntime intra-op threads; None = onnxruntime's choice
    _session: Any = field(init=False, repr=False)
    _input_name: str = field(init=False, repr=False)
    input_hw: tuple[int, int] = field(init=False)

    def __post_init__(self) -> None:
        self._session = _open_session(Path(self.path), self.threads)
        self._input_name, self.input_hw = _check_yolox(self._session, Path(self.path))

    def detect(self, frame_bgr: npt.NDArray[np.uint8]) -> FrameDetections:
        """Detect the ``class_names`` classes in one BGR frame."""
        tensor, ratio = letterbox(frame_bgr, self.input_hw)
        raw = self._session.run(None, {self._input_name: tensor})[0][0]
        boxes, scores = decode_yolox(raw, self.input_hw)
        return postprocess(
            boxes,
            scores,
            ratio=ratio,
            frame_hw=(frame_bgr.shape[0], frame_bgr.shape[1]),
            score_threshold=self.score_threshold,
            iou_threshold=self.iou_threshold,
            class_ids=tuple(self.class_names),
        )


def _open_session(path: Path, threads: int | None) -> Any:
    """An onnxruntime CPU session, or an :class:`InputError` naming the file."""
    try:
        import onnxruntime as ort
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise InputError(
            "onnxruntime is needed for ONNX detectors: pip install 'roadsync[video]'",
            file=str(path),
        ) from exc
    if not path.is_file():
        raise InputError("detector model file not found", file=str(path))
    options = ort.SessionOptions()
    options.log_severity_level = 3
    if threads:
        options.intra_op_num_threads = threads
    try:
        return ort.InferenceSession(
            str(path), sess_options=options, providers=["CPUExecutionProvider"]
        )
    except Exception as exc:  # onnxruntime raises its own, unexported exception types
        raise InputError(f"not a loadable ONNX model ({exc})", file=str(path)) from exc


def _check_yolox(session: Any, path: Path) -> tuple[str, tuple[int, int]]:
    """Input name and (H, W) of a YOLOX model; refuse anything shaped otherwise."""
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if len(inputs) != 1 or len(outputs) < 1:
        raise InputError(
            f"not a YOLOX model: expected 1 image input, got {len(inputs)} inputs", file=str(path)
        )
    shape_in, shape_out = list(inputs[0].shape), list(outputs[0].shape)
    if len(shape_in) != 4 or shape_in[1] != 3 or not all(isinstance(d, int) for d in shape_in[2:]):
        raise InputError(
            f"not a YOLOX model: expected input [1, 3, H, W] with fixed H, W, got {shape_in}",
            file=str(path),
        )
    hw = (int(shape_in[2]), int(shape_in[3]))
    anchors = sum((hw[0] // s) * (hw[1] // s) for s in YOLOX_STRIDES)
    if len(shape_out) != 3 or shape_out[1] != anchors or not _int_at_least(shape_out[2], 6):
        raise InputError(
            f"not a YOLOX model: for input {list(hw)} expected output [1, {anchors}, 5 + classes],"
            f" got {shape_out}",
            file=str(path),
        )
    return inputs[0].name, hw


def _int_at_least(value: object, minimum: int) -> bool:
    return isinstance(value, int) and value >= minimum


def load_detector(spec: str | Path | Detector, **options: Any) -> Detector:
    """A detector from a ``.onnx`` path (YOLOX), a ``"module:factory"`` string, or as is.

    ``"package.module:factory"`` imports ``factory`` and calls it with ``options``; it must
    return an object with ``class_names`` and ``detect`` (see :class:`Detector`).
    """
    if isinstance(spec, Detector):
        return spec
    text = str(spec)
    if ":" in text and not Path(text).exists() and not text.lower().endswith(".onnx"):
        return _detector_from_factory(text, options)
    return YoloxOnnxDetector(Path(text), **options)


def _detector_from_factory(text: str, options: dict[str, Any]) -> Detector:
    module_name, _, attr = text.partition(":")
    try:
        factory = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"cannot import detector factory {text!r} ({exc})") from exc
    detector = factory(**options)
    if not isinstance(detector, Detector):
        raise InputError(
            f"detector factory {text!r} returned {type(detector).__name__}, "
            "which lacks class_names and detect(frame_bgr)"
        )
    return detector
