"""From a video (or a folder of frames) to camera tracks in the data contract.

:func:`track_video` streams frames, detects vehicles on each, associates them with
ByteTrack and returns one row per tracked box: ``timestamp, track_id, x1, y1, x2, y2,
score, class``. :func:`write_tracks` writes that table as CSV or Parquet.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from roadsync.errors import InputError
from roadsync.video.detector import Detector, FrameDetections, load_detector, nms_class_aware
from roadsync.video.frames import Frame, FrameSource, open_frames
from roadsync.video.tracker import ByteTrack, TrackerConfig

__all__ = ["TRACK_COLUMNS", "VEHICLE_CLASSES", "track_video", "write_tracks"]

logger = logging.getLogger(__name__)

TRACK_COLUMNS = ("timestamp", "track_id", "x1", "y1", "x2", "y2", "score", "class")
VEHICLE_CLASSES = frozenset({"car", "bus", "truck", "motorcycle"})
DEFAULT_FPS = 30.0  # tracker frame rate when neither the user nor the container gives one


def track_video(
    video_path: str | Path,
    detector_path: str | Path | Detector,
    *,
    fps: float | None = None,
    start_time: float = 0.0,
    classes: Iterable[str] = VEHICLE_CLASSES,
    tracker: TrackerConfig | None = None,
    cross_class_iou: float | None = 0.7,
    detector_options: Mapping[str, Any] | None = None,
    progress: bool = False,
    max_frames: int | None = None,
) -> pd.DataFrame:
    """Detect and track the vehicles of a video file or frame folder.

    ``detector_path``: a YOLOX ``.onnx`` file, a ``"module:factory"`` string, or a
    :class:`~roadsync.video.detector.Detector`. ``fps`` and ``start_time`` (seconds) give
    timestamps ``start_time + frame / fps``; without ``fps`` the container's timestamps
    (plus ``start_time``) are used. ``cross_class_iou``: boxes of different vehicle classes
    overlapping more than this are one vehicle (a car also seen as a truck); the weaker is
    dropped so that it cannot start a second track (``None`` keeps both).
    Returns the contract's camera-track columns, sorted by timestamp and track id.
    """
    source = open_frames(video_path, fps=fps, start_time=start_time)
    detector = load_detector(detector_path, **dict(detector_options or {}))
    keep_ids = _class_ids(detector.class_names, set(classes))
    bytetrack = ByteTrack(source.fps or DEFAULT_FPS, tracker)
    rows = _Rows()
    with _progress(source, progress, max_frames) as advance:
        for frame in _limit(source.frames(), max_frames):
            dets = detector.detect(frame.image_bgr)
            dets = _vehicles_only(dets, keep_ids, cross_class_iou)
            tracked, ids = bytetrack.update(dets, frame.timestamp)
            rows.add(frame.timestamp, tracked, ids)
            advance()
    return rows.table(detector.class_names)


def write_tracks(tracks: pd.DataFrame, out: str | Path) -> Path:
    """Write camera tracks to ``.csv`` or ``.parquet`` (by the suffix)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    suffix = out.suffix.lower()
    if suffix == ".parquet":
        tracks.to_parquet(out, index=False)
    elif suffix == ".csv":
        tracks.to_csv(out, index=False)
    else:
        raise InputError(f"output must end in .csv or .parquet, got {suffix!r}", file=str(out))
    return out


def _vehicles_only(
    dets: FrameDetections, keep_ids: np.ndarray, cross_class_iou: float | None
) -> FrameDetections:
    """The wanted classes, with cross-class duplicates suppressed."""
    dets = dets.keep(np.isin(dets.class_id, keep_ids))
    if cross_class_iou is None or len(dets) < 2:
        return dets
    same = np.zeros(len(dets), np.int64)
    return dets.keep(nms_class_aware(dets.xyxy_px, dets.score, same, cross_class_iou))


def _class_ids(class_names: Mapping[int, str], wanted: set[str]) -> np.ndarray:
    ids = [cid for cid, name in class_names.items() if name in wanted]
    if not ids:
        raise InputError(
            f"the detector knows none of the classes {sorted(wanted)}; "
            f"its classes: {sorted(set(class_names.values()))[:20]}"
        )
    return np.asarray(ids, dtype=np.int64)


class _Rows:
    """Per-frame arrays gathered for the final table (only numbers: a few bytes a row)."""

    def __init__(self) -> None:
        self.timestamp: list[np.ndarray] = []
        self.track_id: list[np.ndarray] = []
        self.xyxy: list[np.ndarray] = []
        self.score: list[np.ndarray] = []
        self.class_id: list[np.ndarray] = []

    def add(self, timestamp: float, dets: FrameDetections, ids: np.ndarray) -> None:
        if len(ids):
            self.timestamp.append(np.full(len(ids), timestamp))
            self.track_id.append(ids)
            self.xyxy.append(dets.xyxy_px)
            self.score.append(dets.score)
            self.class_id.append(dets.class_id)

    def table(self, names: Mapping[int, str]) -> pd.DataFrame:
        """The contract's columns, sorted by timestamp then track id."""
        if not self.track_id:
            return _empty_table()
        xyxy = np.concatenate(self.xyxy).astype(np.float64)
        class_id = np.concatenate(self.class_id)
        lookup = np.array([names.get(int(c), str(c)) for c in range(class_id.max() + 1)], object)
        table = pd.DataFrame(
            {
                "timestamp": np.concatenate(self.timestamp),
                "track_id": np.concatenate(self.track_id),
                "x1": xyxy[:, 0],
                "y1": xyxy[:, 1],
                "x2": xyxy[:, 2],
                "y2": xyxy[:, 3],
                "score": np.concatenate(self.score).astype(np.float64),
                "class": lookup[class_id],
            }
        )
        return table.sort_values(["timestamp", "track_id"], kind="stable", ignore_index=True)


def _empty_table() -> pd.DataFrame:
    columns: dict[str, pd.Series] = {c: pd.Series(dtype=np.float64) for c in TRACK_COLUMNS}
    columns["track_id"] = pd.Series(dtype=np.int64)
    columns["class"] = pd.Series(dtype=object)
    return pd.DataFrame(columns)


def _limit(frames: Iterator[Frame], max_frames: int | None) -> Iterator[Frame]:
    for frame in frames:
        if max_frames is not None and frame.index >= max_frames:
            return
        yield frame


@contextmanager
def _progress(source: FrameSource, enabled: bool, max_frames: int | None) -> Iterator[Any]:
    """A rich progress bar with frames per second, or a no-op."""
    start, count = time.perf_counter(), [0]
    if not enabled:
        yield lambda: count.__setitem__(0, count[0] + 1)
    else:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        total = source.frame_count
        if max_frames is not None:
            total = min(total, max_frames) if total else max_frames
        columns = (
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[fps]:.1f} frames/s"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        with Progress(*columns, transient=False) as bar:
            task = bar.add_task(f"tracking {source.path.name}", total=total, fps=0.0)

            def advance() -> None:
                count[0] += 1
                rate = count[0] / max(time.perf_counter() - start, 1e-9)
                bar.update(task, advance=1, fps=rate)

            yield advance
    elapsed = max(time.perf_counter() - start, 1e-9)
    logger.info("%d frames in %.1f s (%.1f frames/s)", count[0], elapsed, count[0] / elapsed)
