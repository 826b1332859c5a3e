"""Multi-object tracking with ByteTrack from a maintained library, not a hand-written one.

Roboflow's ByteTrack lived in ``supervision`` (``sv.ByteTrack``) until supervision 0.26 and
now lives in its sibling package ``trackers`` (``trackers.ByteTrackTracker``), which speaks
``supervision.Detections``. :class:`ByteTrack` wraps whichever is installed (``trackers``
first) behind one ``update(detections, timestamp)`` that returns tracked rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from roadsync.errors import RoadsyncError
from roadsync.video.detector import FrameDetections

__all__ = ["ByteTrack", "TrackerConfig", "TrackerUnavailableError"]


class TrackerUnavailableError(RoadsyncError, ImportError):
    """Neither ``trackers`` nor a supervision with ``ByteTrack`` is installed."""


@dataclass(frozen=True)
class TrackerConfig:
    """ByteTrack settings (defaults tuned for YOLOX-Nano scores on roadside video)."""

    track_activation_threshold: float = 0.3  # score that may start a new track
    high_conf_det_threshold: float = 0.3  # first (high) vs second (low) association stage
    minimum_iou_threshold: float = 0.1  # IoU needed to associate a box with a track
    lost_track_buffer: int = 30  # frames (at 30 fps) a lost track is kept for re-association
    minimum_consecutive_frames: int = 2  # frames before a track gets an id (drops flickers)


class ByteTrack:
    """ByteTrack over :class:`FrameDetections`; ``fps`` scales the lost-track buffer."""

    def __init__(self, fps: float, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._backend, self._kind = _make_backend(fps, self.config)

    def update(
        self, detections: FrameDetections, timestamp: float | None = None
    ) -> tuple[FrameDetections, npt.NDArray[np.int64]]:
        """Associate one frame's detections; returns the tracked ones and their track ids.

        Detections that are not (yet) part of a confirmed track are dropped.
        """
        import supervision as sv

        sv_dets = sv.Detections(
            xyxy=detections.xyxy_px.astype(np.float32).reshape(-1, 4),
            confidence=detections.score.astype(np.float32),
            class_id=detections.class_id.astype(int),
        )
        if self._kind == "trackers":
            out = self._backend.update(sv_dets, timestamp=timestamp)
        else:
            out = self._backend.update_with_detections(sv_dets)
        if len(out) == 0 or out.tracker_id is None:
            return FrameDetections.empty(), np.zeros(0, np.int64)
        ids = np.asarray(out.tracker_id, dtype=np.int64)
        keep = ids >= 0
        tracked = FrameDetections(
            np.asarray(out.xyxy, np.float32)[keep],
            np.asarray(out.confidence, np.float32)[keep],
            np.asarray(out.class_id, np.int64)[keep],
        )
        return tracked, ids[keep]


def _make_backend(fps: float, cfg: TrackerConfig) -> tuple[Any, str]:
    try:
        from trackers import ByteTrackTracker
    except ImportError:
        pass
    else:
        return (
            ByteTrackTracker(
                lost_track_buffer=cfg.lost_track_buffer,
                frame_rate=fps,
                track_activation_threshold=cfg.track_activation_threshold,
                minimum_consecutive_frames=cfg.minimum_consecutive_frames,
                minimum_iou_threshold=cfg.minimum_iou_threshold,
                high_conf_det_threshold=cfg.high_conf_det_threshold,
            ),
            "trackers",
        )
    import supervision as sv

    if not hasattr(sv, "ByteTrack"):
        raise TrackerUnavailableError(
            f"ByteTrack not found: supervision {sv.__version__} moved it to the 'trackers' "
            "package; pip install trackers (or supervision<0.27)"
        )
    return (
        sv.ByteTrack(
            track_activation_threshold=cfg.track_activation_threshold,
            lost_track_buffer=cfg.lost_track_buffer,
            minimum_matching_threshold=1.0 - cfg.minimum_iou_threshold,
            frame_rate=round(fps),
            minimum_consecutive_frames=cfg.minimum_consecutive_frames,
        ),
        "supervision",
    )
