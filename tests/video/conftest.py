"""Fixtures of the video tests: the shared real data (skipped when absent) and helpers."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
MODEL = SHARED_DATA / "models" / "yolox_nano.onnx"
TUMTRAF = SHARED_DATA / "tumtraf"


def _load_helpers() -> ModuleType:
    """tests/video/_tumtraf.py, loaded by path (works under any pytest import mode)."""
    name = "roadsync_video_test_tumtraf"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("_tumtraf.py"))
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


@pytest.fixture(scope="session")
def tumtraf_helpers() -> ModuleType:
    return _load_helpers()


@pytest.fixture(scope="session")
def yolox_model() -> Path:
    if not MODEL.is_file():
        pytest.skip(f"shared model {MODEL} is absent (see shared/data/README.md)")
    return MODEL


@pytest.fixture(scope="session")
def tumtraf_dir() -> Path:
    if not (TUMTRAF / "s110_camera_basler_south2_8mm.jpg").is_file():
        pytest.skip(f"shared TUMTraf frame under {TUMTRAF} is absent (see shared/data/README.md)")
    return TUMTRAF


@pytest.fixture(scope="session")
def yolox_detector(yolox_model: Path) -> object:
    pytest.importorskip("onnxruntime")
    pytest.importorskip("cv2")
    from roadsync.video import YoloxOnnxDetector

    return YoloxOnnxDetector(yolox_model)
