"""From video to camera tracks: detection (YOLOX ONNX or your own) and ByteTrack.

Needs the ``video`` extra (``pip install 'roadsync[video]'``): onnxruntime, OpenCV and
supervision, plus ``trackers`` where supervision no longer ships ByteTrack. The heavy
libraries are imported only when a detector, tracker or frame reader is used.

>>> from roadsync.video import track_video
>>> tracks = track_video("cam-east.mp4", "yolox_nano.onnx", fps=10, start_time=0.0)
"""

from __future__ import annotations

from roadsync.video.detector import (
    COCO_VEHICLES,
    Detector,
    FrameDetections,
    YoloxOnnxDetector,
    load_detector,
)
from roadsync.video.frames import Frame, FrameSource, open_frames
from roadsync.video.pipeline import TRACK_COLUMNS, VEHICLE_CLASSES, track_video, write_tracks
from roadsync.video.tracker import ByteTrack, TrackerConfig, TrackerUnavailableError

__all__ = [
    "COCO_VEHICLES",
    "TRACK_COLUMNS",
    "VEHICLE_CLASSES",
    "ByteTrack",
    "Detector",
    "Frame",
    "FrameDetections",
    "FrameSource",
    "TrackerConfig",
    "TrackerUnavailableError",
    "YoloxOnnxDetector",
    "load_detector",
    "open_frames",
    "track_video",
    "write_tracks",
]
