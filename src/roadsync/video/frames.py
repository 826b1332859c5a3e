"""Streaming frame readers: a video file (OpenCV/FFmpeg) or a folder of images.

:func:`open_frames` checks the source up front (missing, empty, corrupt, no frames) and
returns a :class:`FrameSource` whose ``frames()`` yields one :class:`Frame` at a time, so
memory stays flat however long the video is. Timestamps are ``start_time + index / fps``
when ``fps`` is given, otherwise the container's presentation time plus ``start_time``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from roadsync.errors import InputError

__all__ = ["IMAGE_SUFFIXES", "Frame", "FrameSource", "open_frames"]

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"})


@dataclass(frozen=True)
class Frame:
    """One decoded frame: 0-based ``index``, ``timestamp`` in seconds, ``(H, W, 3)`` BGR."""

    index: int
    timestamp: float
    image_bgr: npt.NDArray[np.uint8]


@dataclass(frozen=True)
class FrameSource:
    """A checked video file or image folder; iterate ``frames()`` to decode lazily."""

    path: Path
    fps: float | None  # given by the user, else the container's (None for a folder)
    start_time: float
    frame_count: int | None  # best guess, for the progress bar; None when unknown
    use_container_time: bool

    def frames(self) -> Iterator[Frame]:
        """Decode the frames one by one."""
        if self.path.is_dir():
            yield from self._folder_frames()
        else:
            yield from self._video_frames()

    def _folder_frames(self) -> Iterator[Frame]:
        import cv2

        assert self.fps is not None  # checked by open_frames
        for index, image_path in enumerate(_image_files(self.path)):
            image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
            if image is None:
                raise InputError("cannot decode image", file=str(image_path))
            yield Frame(index, self.start_time + index / self.fps, np.asarray(image, np.uint8))

    def _video_frames(self) -> Iterator[Frame]:
        import cv2

        capture = cv2.VideoCapture(str(self.path))
        try:
            index = 0
            while True:
                ok, image = capture.read()
                if not ok:
                    break
                yield Frame(index, self._timestamp(index, capture), np.asarray(image, np.uint8))
                index += 1
        finally:
            capture.release()
        if index == 0:
            raise InputError("no frame could be decoded (corrupt video?)", file=str(self.path))

    def _timestamp(self, index: int, capture: object) -> float:
        if not self.use_container_time:
            assert self.fps is not None
            return self.start_time + index / self.fps
        import cv2

        return self.start_time + float(capture.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0  # type: ignore[attr-defined]


def open_frames(
    path: str | Path, *, fps: float | None = None, start_time: float = 0.0
) -> FrameSource:
    """Check a video file or image folder and return its lazy :class:`FrameSource`.

    ``fps`` (frames per second) overrides the container's timing; a folder needs it.
    ``start_time`` (seconds) is the timestamp of the first frame.
    """
    path = Path(path)
    if fps is not None and not fps > 0:
        raise InputError(f"fps must be positive, got {fps}", file=str(path))
    if not path.exists():
        raise InputError("video file or frame folder not found", file=str(path))
    if path.is_dir():
        return _open_folder(path, fps, start_time)
    return _open_video(path, fps, start_time)


def _open_folder(path: Path, fps: float | None, start_time: float) -> FrameSource:
    count = len(_image_files(path))
    if count == 0:
        raise InputError(
            f"frame folder holds no image ({', '.join(sorted(IMAGE_SUFFIXES))})", file=str(path)
        )
    if fps is None:
        raise InputError("a folder of frames needs fps (--fps) to give timestamps", file=str(path))
    return FrameSource(path, fps, start_time, count, use_container_time=False)


def _open_video(path: Path, fps: float | None, start_time: float) -> FrameSource:
    import cv2

    if path.stat().st_size == 0:
        raise InputError("video file is empty", file=str(path))
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise InputError("cannot open video (corrupt or unsupported format)", file=str(path))
        ok, _ = capture.read()
        if not ok:
            raise InputError("no frame could be decoded (corrupt video?)", file=str(path))
        container_fps = float(capture.get(cv2.CAP_PROP_FPS)) or None
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) or None
    finally:
        capture.release()
    return FrameSource(
        path,
        fps if fps is not None else container_fps,
        start_time,
        count if count and count > 0 else None,
        use_container_time=fps is None,
    )


def _image_files(folder: Path) -> list[Path]:
    """Images of a folder in natural order (frame2 before frame10)."""
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    return sorted(files, key=_natural_key)


def _natural_key(path: Path) -> list[int | str]:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]
