"""The public surface is deliberate: listed, sorted, importable, and light."""

from __future__ import annotations

import subprocess
import sys

import roadsync


def test_all_is_sorted_and_importable() -> None:
    assert roadsync.__all__ == sorted(roadsync.__all__)
    for name in roadsync.__all__:
        assert getattr(roadsync, name) is not None


def test_import_does_not_pull_heavy_parts() -> None:
    code = (
        "import sys, roadsync, roadsync.cli; "
        "print(sorted(m for m in ('matplotlib', 'torch', 'onnxruntime', 'cv2') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
