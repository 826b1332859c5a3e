"""Detection + ByteTrack on generated videos: ids stay put and boxes follow the planted path.

Two scenes: rendered boxes found by a colour detector (the :class:`Detector` seam, no model),
and real cars cropped from the TUMTraf frame moving over its empty road (YOLOX-Nano).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("supervision")

from roadsync.errors import InputError  # noqa: E402
from roadsync.video import TRACK_COLUMNS, FrameDetections, track_video, write_tracks  # noqa: E402
from roadsync.video.tracker import ByteTrack, TrackerUnavailableError  # noqa: E402

try:
    ByteTrack(10.0)
except TrackerUnavailableError as exc:  # pragma: no cover - depends on the environment
    pytest.skip(f"no ByteTrack implementation installed: {exc}", allow_module_level=True)

N_FRAMES, FPS, STEP_PX = 20, 10.0, 10


class ColourBoxDetector:
    """Finds saturated blobs: red ones are cars, blue ones are buses (score 0.9)."""

    def __init__(self) -> None:
        self.class_names = {0: "car", 1: "bus", 2: "person"}

    def detect(self, frame_bgr: np.ndarray) -> FrameDetections:
        boxes, classes = [], []
        for cls, channel in ((0, 2), (1, 0)):
            mask = (frame_bgr[:, :, channel] > 200) & (frame_bgr.sum(axis=2) < 400)
            _, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8))
            for x, y, w, h, area in stats[1:]:
                if area > 50:
                    boxes.append([x, y, x + w, y + h])
                    classes.append(cls)
        xyxy = np.asarray(boxes, np.float32).reshape(-1, 4)
        return FrameDetections(xyxy, np.full(len(xyxy), 0.9, np.float32), np.asarray(classes))


def _planted(i: int, start: tuple[int, int], size: tuple[int, int], step: int) -> np.ndarray:
    x, y = start[0] + step * i, start[1]
    return np.array([x, y, x + size[0], y + size[1]], float)


def _rendered_video(path: Path, n_frames: int = N_FRAMES) -> list[list[np.ndarray]]:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (320, 240))
    truth = []
    for i in range(n_frames):
        frame = np.full((240, 320, 3), 90, np.uint8)
        car = _planted(i, (10, 30), (40, 24), STEP_PX)
        bus = _planted(i, (260, 150), (50, 30), -STEP_PX)
        for box, colour in ((car, (0, 0, 255)), (bus, (255, 0, 0))):
            x1, y1, x2, y2 = box.astype(int)
            frame[y1:y2, x1:x2] = colour
        writer.write(frame)
        truth.append([car, bus])
    writer.release()
    return truth


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lo, hi = np.maximum(a[:, :2], b[:2]), np.minimum(a[:, 2:], b[2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=1)
    area = lambda z: (z[..., 2] - z[..., 0]) * (z[..., 3] - z[..., 1])  # noqa: E731
    return inter / (area(a) + area(b) - inter)


def _ids_along(tracks: pd.DataFrame, truth: list[list[np.ndarray]], k: int) -> list[int]:
    """Track id matched (IoU >= 0.5) to planted object ``k`` in each frame where one is."""
    ids = []
    for i, boxes in enumerate(truth):
        rows = tracks[np.isclose(tracks["timestamp"], i / FPS)]
        if len(rows):
            iou = _iou(rows[["x1", "y1", "x2", "y2"]].to_numpy(), boxes[k])
            if iou.max() >= 0.5:
                ids.append(int(rows["track_id"].iloc[int(iou.argmax())]))
    return ids


def test_rendered_boxes_keep_ids_and_classes(tmp_path: Path) -> None:
    truth = _rendered_video(tmp_path / "boxes.mp4")
    tracks = track_video(tmp_path / "boxes.mp4", ColourBoxDetector(), classes=["car", "bus"])
    assert list(tracks.columns) == list(TRACK_COLUMNS)
    car_ids, bus_ids = _ids_along(tracks, truth, 0), _ids_along(tracks, truth, 1)
    assert len(set(car_ids)) == 1 and len(set(bus_ids)) == 1 and car_ids[0] != bus_ids[0]
    assert len(car_ids) >= N_FRAMES - 1 and len(bus_ids) >= N_FRAMES - 1  # first frame: unconfirmed
    assert tracks["track_id"].nunique() == 2
    by_id = tracks.groupby("track_id")["class"].agg(set)
    assert by_id[car_ids[0]] == {"car"} and by_id[bus_ids[0]] == {"bus"}
    car = tracks[tracks["track_id"] == car_ids[0]]
    slope = np.polyfit(car["timestamp"] * FPS, car["x1"], 1)[0]
    assert slope == pytest.approx(STEP_PX, abs=0.5)


def test_real_car_crops_keep_ids(tmp_path: Path, tumtraf_dir: Path, yolox_model: Path) -> None:
    pytest.importorskip("onnxruntime")
    image = cv2.imread(str(tumtraf_dir / "s110_camera_basler_south2_8mm.jpg"))
    background = image[660:1140, 1000:1640]  # empty road, 640 x 480
    car = image[462:598, 234:384]  # the nearest car of the queue, 150 x 136
    cars = (car, cv2.flip(car, 1))
    starts = ((20, 60), (640 - 20 - 150, 270))
    folder = tmp_path / "frames"
    folder.mkdir()
    truth = []
    for i in range(N_FRAMES):
        frame, boxes = background.copy(), []
        for crop, start, step in zip(cars, starts, (STEP_PX, -STEP_PX), strict=True):
            box = _planted(i, start, (150, 136), step)
            x1, y1, x2, y2 = box.astype(int)
            frame[y1:y2, x1:x2] = crop
            boxes.append(box)
        cv2.imwrite(str(folder / f"{i:04d}.jpg"), frame)
        truth.append(boxes)
    tracks = track_video(folder, yolox_model, fps=FPS, start_time=0.0)
    for k in (0, 1):
        ids = _ids_along(tracks, truth, k)
        assert len(ids) >= N_FRAMES - 2, f"car {k} found in {len(ids)} of {N_FRAMES} frames"
        assert len(set(ids)) == 1, f"car {k} changed id: {ids}"
    first, second = _ids_along(tracks, truth, 0)[0], _ids_along(tracks, truth, 1)[0]
    assert first != second
    for track_id, k in ((first, 0), (second, 1)):
        rows = tracks[tracks["track_id"] == track_id]
        frames = np.rint(rows["timestamp"].to_numpy() * FPS).astype(int)
        planted = np.array([truth[f][k] for f in frames])
        centre_err = np.abs(
            (rows[["x1", "y1"]].to_numpy() + rows[["x2", "y2"]].to_numpy()) / 2
            - (planted[:, :2] + planted[:, 2:]) / 2
        )
        assert np.median(centre_err) < 8.0
    assert set(tracks["class"]) <= {"car", "truck", "bus", "motorcycle"}
    assert tracks["score"].between(0, 1).all()


def test_non_yolox_detector_file_is_refused(tmp_path: Path) -> None:
    _rendered_video(tmp_path / "v.mp4")
    bad = tmp_path / "model.onnx"
    bad.write_text("not a model")
    with pytest.raises(InputError) as info:
        track_video(tmp_path / "v.mp4", bad)
    assert info.value.file == str(bad)


def test_empty_result_has_contract_columns(tmp_path: Path) -> None:
    writer = cv2.VideoWriter(
        str(tmp_path / "v.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (64, 48)
    )
    for _ in range(3):
        writer.write(np.full((48, 64, 3), 90, np.uint8))
    writer.release()
    tracks = track_video(tmp_path / "v.mp4", ColourBoxDetector())
    assert tracks.empty and list(tracks.columns) == list(TRACK_COLUMNS)
    out = write_tracks(tracks, tmp_path / "out" / "t.parquet")
    assert list(pd.read_parquet(out).columns) == list(TRACK_COLUMNS)
    with pytest.raises(InputError, match=r"\.csv or \.parquet"):
        write_tracks(tracks, tmp_path / "t.json")


def test_unknown_classes_are_refused(tmp_path: Path) -> None:
    _rendered_video(tmp_path / "v.mp4")
    with pytest.raises(InputError, match="none of the classes"):
        track_video(tmp_path / "v.mp4", ColourBoxDetector(), classes=["tram"])


def test_cli_track(tmp_path: Path, yolox_model: Path) -> None:
    pytest.importorskip("onnxruntime")
    from typer.testing import CliRunner

    from roadsync.cli import app

    _rendered_video(tmp_path / "v.mp4", n_frames=4)
    out = tmp_path / "tracks.csv"
    args = ["track", str(tmp_path / "v.mp4"), "--detector", str(yolox_model), "--out", str(out)]
    result = CliRunner().invoke(app, [*args, "--fps", "5", "--start-time", "10"])
    assert result.exit_code == 0, result.output
    assert list(pd.read_csv(out).columns) == list(TRACK_COLUMNS)
    assert "written to" in result.output
    bad = CliRunner().invoke(app, ["track", str(tmp_path / "missing.mp4"), *args[2:]])
    assert bad.exit_code == 2
    assert "not found" in bad.output


def test_tracker_backend_choice(monkeypatch: pytest.MonkeyPatch) -> None:
    import supervision as sv

    monkeypatch.setitem(sys.modules, "trackers", None)  # as if 'trackers' were not installed
    if hasattr(sv, "ByteTrack"):  # supervision < 0.27 still ships it
        assert ByteTrack(10.0)._kind == "supervision"
    else:
        with pytest.raises(TrackerUnavailableError, match="pip install trackers"):
            ByteTrack(10.0)


def test_tracker_drops_unconfirmed_and_keeps_classes() -> None:
    tracker = ByteTrack(10.0)
    seen = []
    for i in range(4):
        boxes = np.array([[10 + 5 * i, 10, 50 + 5 * i, 40], [200, 100, 240, 140]], np.float32)
        dets = FrameDetections(boxes, np.array([0.9, 0.8], np.float32), np.array([2, 7]))
        tracked, ids = tracker.update(dets, timestamp=i / 10.0)
        seen.append((ids.tolist(), tracked.class_id.tolist()))
    assert seen[0] == ([], [])  # a track needs two frames before it gets an id
    ids, classes = seen[-1]
    assert len(set(ids)) == 2 and sorted(classes) == [2, 7]
    assert all(sorted(s[0]) == sorted(ids) for s in seen[1:])
    empty, no_ids = tracker.update(FrameDetections.empty(), timestamp=0.4)
    assert len(empty) == 0 and len(no_ids) == 0
