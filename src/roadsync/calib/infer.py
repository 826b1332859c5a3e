"""Use of a calibration network: load a model file, estimate pitch, roll, vfov of an image.

Angle conventions. The network outputs radians in SPEC CamCalib's conventions, which we
take to be roadsync's (shared/spec/data-format.md): pitch positive when the camera looks
down, roll positive when the image appears rotated clockwise to the viewer. For the
shipped model this holds by construction (it is trained on scenes rendered through
:class:`roadsync.geometry.camera.PinholeCamera`, tested in tests/calib). For SPEC's own
checkpoints the pitch sign follows from SPEC's gravity alignment (camera-from-gravity =
Rx(-pitch): a positive pitch tilts the optical axis down); the roll sign is an
assumption, and ``spec_checkpoint.load_spec_checkpoint(roll_sign=-1)`` flips it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from roadsync.geometry.camera import PinholeCamera, focal_from_vfov

__all__ = [
    "CalibEstimate",
    "LoadedModel",
    "default_model_path",
    "draw_horizon",
    "estimate_from_image",
    "load_model",
    "normalise",
    "preprocess",
    "save_model",
]

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
MODEL_DIR = Path(__file__).parent / "models"
DEFAULT_MODEL = "calib_resnet18_small.pt"
FORMAT = "roadsync-calib-1"


@dataclass(frozen=True)
class CalibEstimate:
    """Camera angles estimated from one image (roadsync conventions, degrees, pixels)."""

    pitch_deg: float
    roll_deg: float
    vfov_deg: float
    focal_px: float  # for the original image size
    width: int
    height: int
    model: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def camera(self, height_m: float = 8.0, heading_deg: float = 0.0) -> PinholeCamera:
        """A PinholeCamera with these angles (height and heading are not estimated)."""
        return PinholeCamera(
            width=self.width,
            height=self.height,
            focal_px=self.focal_px,
            heading_deg=heading_deg,
            pitch_deg=self.pitch_deg,
            roll_deg=self.roll_deg,
            height_m=height_m,
        )

    def horizon_px(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Two points (left and right image border) of the horizon line, pixels."""
        v = self.camera().horizon_row(np.array([0.0, float(self.width)]))
        return (0.0, float(v[0])), (float(self.width), float(v[1]))


@dataclass
class LoadedModel:
    """A network with the input size it was trained for."""

    net: Any
    short_side: int
    max_long_side: int
    name: str
    meta: dict[str, Any]


def default_model_path() -> Path:
    """The small model shipped inside the package."""
    return MODEL_DIR / DEFAULT_MODEL


def normalise(images_u8: NDArray[np.uint8]) -> Any:
    """uint8 RGB (B, H, W, 3) or (H, W, 3) -> ImageNet-normalised float tensor (B, 3, H, W)."""
    import torch

    x = np.asarray(images_u8, dtype=np.float32) / 255.0
    if x.ndim == 3:
        x = x[None]
    x = (x - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2)))


def preprocess(image_rgb: NDArray[np.uint8], short_side: int, max_long_side: int) -> Any:
    """Resize so the short side is ``short_side`` (long side at most ``max_long_side``)."""
    import cv2

    h, w = image_rgb.shape[:2]
    scale = short_side / min(h, w)
    if max(h, w) * scale > max_long_side:
        scale = max_long_side / max(h, w)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image_rgb, size, interpolation=interp)
    return normalise(np.asarray(resized, dtype=np.uint8))


def save_model(
    net: Any,
    path: str | Path,
    *,
    short_side: int,
    max_long_side: int,
    meta: dict[str, Any] | None = None,
) -> None:
    """Save fp16 weights + metadata (and a .json sidecar with the metadata)."""
    import torch

    info = {
        "format": FORMAT,
        "backbone": net.backbone_name,
        "short_side": short_side,
        "max_long_side": max_long_side,
        "meta": meta or {},
    }
    state = {
        k: v.detach().to(torch.float16) if v.is_floating_point() else v
        for k, v in net.state_dict().items()
    }
    torch.save({**info, "state_dict": state}, str(path))
    Path(path).with_suffix(".json").write_text(json.dumps(info, indent=1, default=str))


def load_model(model_path: str | Path | None = None) -> LoadedModel:
    """Load a roadsync model file, or a SPEC CamCalib (Lightning) checkpoint; None = shipped."""
    import torch

    from roadsync.calib.model import CalibNet
    from roadsync.calib.spec_checkpoint import is_spec_checkpoint, load_spec_checkpoint

    path = Path(model_path) if model_path is not None else default_model_path()
    if not path.is_file():
        raise FileNotFoundError(f"model_path: no calibration model file at {path}")
    payload = torch.load(str(path), map_location="cpu", weights_only=False)
    if is_spec_checkpoint(payload):
        return load_spec_checkpoint(payload, name=path.name)
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path}: not a roadsync calibration model nor a SPEC CamCalib checkpoint")
    net = CalibNet(payload["backbone"])
    net.load_state_dict(
        {k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()}
    )
    net.eval()
    return LoadedModel(
        net,
        int(payload["short_side"]),
        int(payload["max_long_side"]),
        path.name,
        payload.get("meta", {}),
    )


def _read_image(image: str | Path | NDArray[np.uint8]) -> NDArray[np.uint8]:
    if isinstance(image, (str, Path)):
        import cv2

        bgr = cv2.imread(str(image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"image_path: cannot read an image from {image}")
        return np.ascontiguousarray(bgr[..., ::-1])
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(
            f"image: expected a uint8 RGB array (H, W, 3), got {arr.dtype} {arr.shape}"
        )
    return arr


_CACHE: dict[str, LoadedModel] = {}


def estimate_from_image(
    image: str | Path | NDArray[np.uint8], model_path: str | Path | LoadedModel | None = None
) -> CalibEstimate:
    """Pitch, roll, vfov (and focal length for the image's size) of one image.

    ``image``: a file path or a uint8 RGB array (H, W, 3). ``model_path``: a roadsync
    model file, a SPEC CamCalib checkpoint, an already loaded model, or None for the
    model shipped with roadsync.
    """
    import torch

    rgb = _read_image(image)
    if isinstance(model_path, LoadedModel):
        model = model_path
    else:
        key = str(model_path)
        if key not in _CACHE:
            _CACHE[key] = load_model(model_path)
        model = _CACHE[key]
    with torch.no_grad():
        out = model.net.angles(preprocess(rgb, model.short_side, model.max_long_side))
    vfov_deg = math.degrees(float(out["vfov"][0]))
    h, w = rgb.shape[:2]
    return CalibEstimate(
        pitch_deg=math.degrees(float(out["pitch"][0])),
        roll_deg=math.degrees(float(out["roll"][0])),
        vfov_deg=vfov_deg,
        focal_px=float(focal_from_vfov(vfov_deg, h)),
        width=w,
        height=h,
        model=model.name,
    )


def draw_horizon(
    image: NDArray[np.uint8], est: CalibEstimate, colour: tuple[int, int, int] = (255, 40, 40)
) -> NDArray[np.uint8]:
    """A copy of the RGB image with the estimated horizon drawn and the angles written."""
    import cv2

    out = np.ascontiguousarray(image.copy())
    (x0, y0), (x1, y1) = est.horizon_px()
    thick = max(2, est.height // 300)
    if np.isfinite([y0, y1]).all():
        clip = 1e6
        p0 = (int(x0), int(np.clip(y0, -clip, clip)))
        p1 = (int(x1), int(np.clip(y1, -clip, clip)))
        cv2.line(out, p0, p1, colour, thick, cv2.LINE_AA)
    text = f"pitch {est.pitch_deg:.1f} roll {est.roll_deg:.1f} vfov {est.vfov_deg:.1f} deg"
    if max(y0, y1) < 0:
        text += " (horizon above the image)"
    elif min(y0, y1) > est.height:
        text += " (horizon below the image)"
    scale = max(0.5, est.height / 1000)
    cv2.putText(
        out,
        text,
        (10, int(30 * scale)),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        colour,
        thick,
        cv2.LINE_AA,
    )
    return out
