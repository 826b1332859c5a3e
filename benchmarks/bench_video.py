"""Speed of video tracking on 1920x1080 frames with YOLOX-Nano, and its recall on TUMTraf.

Measures, on this machine: the detector alone (letterbox, onnxruntime, decode + NMS, in
frames per second), and the whole ``track_video`` pipeline on an mp4 (decode, detect,
ByteTrack, table). Frames are the real TUMTraf frame cropped to 1080 rows and shifted a
little each frame. Writes ``benchmarks/results/video.json``.

    .venv/bin/python benchmarks/bench_video.py [--frames 60] [--repeats 3]
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import onnxruntime

from roadsync.video import YoloxOnnxDetector, track_video
from roadsync.video.detector import decode_yolox, letterbox, postprocess

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
MODEL = DATA / "models" / "yolox_nano.onnx"
TUMTRAF = DATA / "tumtraf"
RESULTS = ROOT / "benchmarks" / "results" / "video.json"


def frames_1080p(n: int) -> list[np.ndarray]:
    """``n`` 1920x1080 frames: the TUMTraf frame, cropped, shifted 4 px per frame."""
    image = cv2.imread(str(TUMTRAF / "s110_camera_basler_south2_8mm.jpg"))[60:1140]
    return [np.roll(image, 4 * i, axis=1) for i in range(n)]


def bench_detector(detector: YoloxOnnxDetector, frames: list[np.ndarray]) -> dict[str, float]:
    """Per-stage milliseconds per frame (mean) and frames per second of ``detect``."""
    stages = {"letterbox_ms": 0.0, "inference_ms": 0.0, "postprocess_ms": 0.0}
    detector.detect(frames[0])  # warm-up
    start = time.perf_counter()
    for frame in frames:
        t0 = time.perf_counter()
        tensor, ratio = letterbox(frame, detector.input_hw)
        t1 = time.perf_counter()
        raw = detector._session.run(None, {detector._input_name: tensor})[0][0]
        t2 = time.perf_counter()
        boxes, scores = decode_yolox(raw, detector.input_hw)
        postprocess(
            boxes, scores, ratio=ratio, frame_hw=frame.shape[:2], score_threshold=0.1,
            iou_threshold=0.45, class_ids=tuple(detector.class_names),
        )  # fmt: skip
        t3 = time.perf_counter()
        for key, dt_s in zip(stages, (t1 - t0, t2 - t1, t3 - t2), strict=True):
            stages[key] += dt_s * 1000.0 / len(frames)
    total = time.perf_counter() - start
    return {"fps": len(frames) / total} | {k: round(v, 2) for k, v in stages.items()}


def bench_pipeline(frames: list[np.ndarray], repeats: int, fps: float = 10.0) -> dict[str, float]:
    """Frames per second of ``track_video`` on an mp4 of the frames (decode included).

    Best and median of ``repeats`` runs: the machine is shared, the best run is the least
    disturbed one.
    """
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mp4"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (1920, 1080))
        for frame in frames:
            writer.write(frame)
        writer.release()
        rates = []
        for _ in range(repeats):
            start = time.perf_counter()
            tracks = track_video(path, MODEL, fps=fps)
            rates.append(len(frames) / (time.perf_counter() - start))
    return {
        "fps": max(rates),
        "fps_median": round(float(np.median(rates)), 2),
        "rows": len(tracks),
        "tracks": int(tracks["track_id"].nunique()),
    }


def tumtraf_recall(detector: YoloxOnnxDetector) -> dict[str, float]:
    """Recall of the labelled vehicles within 60 m (see tests/video/test_video_tumtraf.py)."""
    helpers = _helpers()
    truth = helpers.vehicle_boxes(TUMTRAF, max_range_m=60.0)
    dets = detector.detect(cv2.imread(str(TUMTRAF / helpers.IMAGE)))
    out: dict[str, float] = {"vehicles": len(truth)}
    for min_score in (0.1, 0.25, 0.4):
        boxes = dets.xyxy_px[dets.score >= min_score]
        for min_iou in (0.3, 0.5):
            out[f"recall_score{min_score}_iou{min_iou}"] = round(
                helpers.recall(truth, boxes, min_iou=min_iou), 3
            )
    return out


def _helpers() -> ModuleType:
    spec = importlib.util.spec_from_file_location("_tumtraf", ROOT / "tests/video/_tumtraf.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def machine() -> dict[str, object]:
    cpu = "unknown"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [ln.split(":", 1)[1].strip() for ln in cpuinfo.read_text().splitlines()
                 if ln.startswith("model name")]  # fmt: skip
        cpu = names[0] if names else cpu
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "onnxruntime": onnxruntime.__version__,
        "opencv": cv2.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="frames per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each measurement")
    args = parser.parse_args()
    if not MODEL.is_file():
        sys.exit(f"shared model {MODEL} is absent")
    frames = frames_1080p(args.frames)
    detector = YoloxOnnxDetector(MODEL)
    load_before = os.getloadavg()
    runs = [bench_detector(detector, frames) for _ in range(args.repeats)]
    best = max(runs, key=lambda run: run["fps"])
    best["fps_median"] = round(float(np.median([run["fps"] for run in runs])), 2)
    pipeline = bench_pipeline(frames, args.repeats)
    result = {
        "benchmark": "video tracking, YOLOX-Nano 416 on 1920x1080 frames, CPU",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": " ".join(["python benchmarks/bench_video.py", *sys.argv[1:]]),
        "machine": machine(),
        "load_average_1min_before_after": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
        "frames": args.frames,
        "repeats": args.repeats,
        "note": "fps = best of the repeats (shared 2-core machine); fps_median beside it",
        "detector": best,
        "pipeline_track_video_mp4": pipeline,
        "tumtraf": tumtraf_recall(detector),
    }
    for part in ("detector", "pipeline_track_video_mp4"):
        result[part]["fps"] = round(result[part]["fps"], 2)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
