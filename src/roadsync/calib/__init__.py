"""Single-image camera calibration: pitch, roll and vertical field of view from one frame.

The network follows the paper (and SPEC CamCalib): a ResNet backbone, global average
pooling and three 256-bin classification heads whose softmax expectation gives the angle.
Needs the ``[calib]`` extra (torch, torchvision, pillow); torch is imported lazily.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__all__ = ["CalibEstimate", "estimate_from_image", "load_model"]

if TYPE_CHECKING:
    from roadsync.calib.infer import CalibEstimate, estimate_from_image, load_model


def __getattr__(name: str) -> Any:
    if name in __all__:
        from roadsync.calib import infer

        return getattr(infer, name)
    raise AttributeError(f"module 'roadsync.calib' has no attribute {name!r}")
