"""Streaming frame readers: video files and frame folders, timestamps, bad input."""

from __future__ import annotations

from pathlib import Path
from types import GeneratorType

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from roadsync.errors import InputError  # noqa: E402
from roadsync.video.frames import open_frames  # noqa: E402


def _write_video(path: Path, n: int = 6, fps: float = 10.0) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (64, 48))
    assert writer.isOpened()
    for i in range(n):
        writer.write(np.full((48, 64, 3), 20 * i, np.uint8))
    writer.release()
    return path


def test_video_container_timestamps(tmp_path: Path) -> None:
    source = open_frames(_write_video(tmp_path / "v.mp4"), start_time=100.0)
    assert source.fps == pytest.approx(10.0) and source.frame_count == 6
    frames = source.frames()
    assert isinstance(frames, GeneratorType)  # streamed, not loaded
    stamps = [f.timestamp for f in frames]
    np.testing.assert_allclose(stamps, 100.0 + np.arange(6) / 10.0, atol=1e-6)


def test_video_fps_overrides_container(tmp_path: Path) -> None:
    source = open_frames(_write_video(tmp_path / "v.mp4"), fps=5.0, start_time=2.0)
    frames = list(source.frames())
    assert [f.index for f in frames] == list(range(6))
    np.testing.assert_allclose([f.timestamp for f in frames], 2.0 + np.arange(6) / 5.0)
    assert frames[3].image_bgr.shape == (48, 64, 3)
    assert abs(float(frames[3].image_bgr.mean()) - 60.0) < 3.0


def test_folder_in_natural_order(tmp_path: Path) -> None:
    for i in (10, 2, 1):
        cv2.imwrite(str(tmp_path / f"frame{i}.png"), np.full((8, 8, 3), i, np.uint8))
    (tmp_path / "notes.txt").write_text("not a frame")
    frames = list(open_frames(tmp_path, fps=2.0).frames())
    assert [int(f.image_bgr[0, 0, 0]) for f in frames] == [1, 2, 10]
    assert [f.timestamp for f in frames] == [0.0, 0.5, 1.0]


def test_folder_needs_fps_and_images(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no image"):
        open_frames(tmp_path, fps=10.0)
    cv2.imwrite(str(tmp_path / "0.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(InputError, match="needs fps"):
        open_frames(tmp_path)


def test_undecodable_image_in_folder(tmp_path: Path) -> None:
    (tmp_path / "0.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(InputError, match="cannot decode image") as info:
        list(open_frames(tmp_path, fps=1.0).frames())
    assert info.value.file == str(tmp_path / "0.jpg")


@pytest.mark.parametrize(
    ("content", "message"),
    [(None, "not found"), (b"", "empty"), (b"\x00garbage" * 500, "cannot open|no frame")],
)
def test_missing_empty_or_corrupt_video(
    tmp_path: Path, content: bytes | None, message: str
) -> None:
    path = tmp_path / "cam.mp4"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=message) as info:
        open_frames(path)
    assert info.value.file == str(path)


def test_truncated_video_is_refused(tmp_path: Path) -> None:
    good = _write_video(tmp_path / "good.mp4").read_bytes()
    path = tmp_path / "cut.mp4"
    path.write_bytes(good[: len(good) // 3])  # mp4 without its index ('moov') at the end
    with pytest.raises(InputError) as info:
        list(open_frames(path).frames())
    assert info.value.file == str(path)


def test_bad_fps(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="fps must be positive"):
        open_frames(_write_video(tmp_path / "v.mp4"), fps=0.0)
