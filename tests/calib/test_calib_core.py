"""Bins, losses, renderer conventions, network layout and the SPEC checkpoint loader."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")
pytest.importorskip("cv2")
torch.set_num_threads(1)

from roadsync.calib.bins import (  # noqa: E402
    N_BINS,
    PITCH_RANGE_RAD,
    VFOV_RANGE_RAD,
    bin_centres,
)
from roadsync.calib.infer import (  # noqa: E402
    estimate_from_image,
    load_model,
    preprocess,
    save_model,
)
from roadsync.calib.losses import calib_loss, vfov_loss  # noqa: E402
from roadsync.calib.model import CalibNet, softargmax  # noqa: E402
from roadsync.calib.render import SceneParams, render_scene  # noqa: E402
from roadsync.geometry.camera import PinholeCamera, focal_from_vfov  # noqa: E402


def test_bins_match_spec() -> None:
    vfov = bin_centres(*VFOV_RANGE_RAD)
    pitch = bin_centres(*PITCH_RANGE_RAD)
    assert vfov.shape == (N_BINS,) == (256,)
    assert vfov[0] == pytest.approx(0.2617) and vfov[-1] == pytest.approx(2.1)
    assert math.degrees(vfov[-1]) == pytest.approx(120.3, abs=0.05)
    assert pitch[0] == -0.6 and pitch[-1] == 0.6
    assert np.allclose(np.diff(pitch), 1.2 / 255)


def test_softargmax_is_the_expectation() -> None:
    centres = torch.tensor([0.0, 1.0, 2.0])
    logits = torch.log(torch.tensor([[0.25, 0.5, 0.25], [1.0, 1e-9, 1e-9]]))
    assert torch.allclose(softargmax(logits, centres), torch.tensor([1.0, 0.0]), atol=1e-6)


def test_vfov_loss_is_asymmetric_geman_mcclure() -> None:
    truth = torch.tensor([1.0, 1.0, 1.0])
    pred = torch.tensor([0.0, 2.0, 1.0])  # 1 rad too small, 1 rad too large, exact
    assert torch.allclose(vfov_loss(pred, truth), torch.tensor([0.5, 1.0, 0.0]))
    p = {"pitch": torch.tensor([0.1]), "roll": torch.tensor([-0.2]), "vfov": torch.tensor([0.5])}
    t = {"pitch": torch.tensor([0.0]), "roll": torch.tensor([0.0]), "vfov": torch.tensor([1.0])}
    assert float(calib_loss(p, t)) == pytest.approx(0.01 + 0.04 + 0.25 / 1.25)


def _render(pitch_deg: float, roll_deg: float, w: int = 320, h: int = 240) -> np.ndarray:
    p = SceneParams(
        pitch_deg=pitch_deg,
        roll_deg=roll_deg,
        vfov_deg=50.0,
        height_m=6.0,
        road_angle_deg=10.0,
        seed=4,
    )
    return render_scene(p, w, h).astype(float)


def _centre_diff(a: np.ndarray, b: np.ndarray) -> float:
    h, w = a.shape[:2]
    return float(np.abs(a - b)[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4].mean())


def test_rendered_roll_rotates_the_image_clockwise() -> None:
    """roll > 0 renders the roll-0 scene rotated clockwise as seen (data-format.md)."""
    import cv2

    level, rolled = _render(10.0, 0.0), _render(10.0, 8.0)
    centre = (160.0 - 0.5, 120.0 - 0.5)
    # cv2's positive angle turns the picture counter-clockwise on screen
    clockwise = cv2.warpAffine(level, cv2.getRotationMatrix2D(centre, -8.0, 1.0), (320, 240))
    counter = cv2.warpAffine(level, cv2.getRotationMatrix2D(centre, 8.0, 1.0), (320, 240))
    assert _centre_diff(rolled, clockwise) < 0.6 * _centre_diff(rolled, counter)


def test_rendered_pitch_down_moves_the_scene_up() -> None:
    """pitch > 0 (looking down) moves the horizon and the scene up in the image."""
    f = float(focal_from_vfov(50.0, 240))
    shift = round(f * math.tan(math.radians(4.0)))
    level, down = _render(10.0, 0.0), _render(14.0, 0.0)
    up_shifted = np.roll(level, -shift, axis=0)
    down_shifted = np.roll(level, shift, axis=0)
    assert _centre_diff(down, up_shifted) < 0.6 * _centre_diff(down, down_shifted)
    cam = PinholeCamera(width=320, height=240, focal_px=f, heading_deg=0.0, pitch_deg=14.0)
    assert float(cam.horizon_row(160.0)) == pytest.approx(120 - f * math.tan(math.radians(14)))


def test_network_has_spec_layout() -> None:
    net = CalibNet("resnet18")
    keys = set(net.state_dict())
    assert {"fc_vfov.weight", "fc_pitch.bias", "fc_roll.weight"} <= keys
    assert not any(k.startswith("backbone.fc") for k in keys)
    out = net.eval().angles(torch.zeros(2, 3, 64, 96))
    for name, (lo, hi) in {"vfov": VFOV_RANGE_RAD, "pitch": PITCH_RANGE_RAD}.items():
        assert out[name].shape == (2,)
        assert bool(((out[name] >= lo) & (out[name] <= hi)).all())
    with pytest.raises(ValueError, match="backbone"):
        CalibNet("vgg16")


def test_preprocess_sizes() -> None:
    img = np.zeros((1200, 1920, 3), np.uint8)
    assert tuple(preprocess(img, 600, 1000).shape) == (1, 3, 600, 960)
    wide = np.zeros((500, 2000, 3), np.uint8)
    assert tuple(preprocess(wide, 600, 1000).shape) == (1, 3, 250, 1000)


def test_spec_checkpoint_loads_and_matches(tmp_path) -> None:
    """A Lightning-style file with SPEC's key names (resnet50) loads and predicts the same."""
    import torchvision

    torch.manual_seed(0)
    ref = CalibNet("resnet50").eval()
    tv_keys = {k for k in torchvision.models.resnet50().state_dict() if not k.startswith("fc.")}
    ours = {k.removeprefix("backbone.") for k in ref.state_dict() if k.startswith("backbone.")}
    assert ours == tv_keys
    state = {f"model.{k}": v for k, v in ref.state_dict().items()}
    state["model.backbone.fc.weight"] = torch.zeros(1000, 2048)  # SPEC files may keep it; ignored
    ckpt = tmp_path / "camcalib_sa_biased_l2.ckpt"
    torch.save({"epoch": 3, "pytorch-lightning_version": "1.1.8", "state_dict": state}, ckpt)
    model = load_model(ckpt)
    assert model.short_side == 600 and model.max_long_side == 1000
    x = torch.randn(1, 3, 64, 96)
    with torch.no_grad():
        a, b = ref.angles(x), model.net.angles(x)
    for name in ("vfov", "pitch", "roll"):
        assert torch.allclose(a[name], b[name], atol=1e-6)
    from roadsync.calib.spec_checkpoint import load_spec_checkpoint

    flipped = load_spec_checkpoint(ckpt, roll_sign=-1.0)
    with torch.no_grad():
        assert torch.allclose(flipped.net.angles(x)["roll"], -a["roll"], atol=1e-6)
    est = estimate_from_image(np.full((120, 200, 3), 128, np.uint8), model)
    assert est.width == 200 and est.height == 120 and 15.0 <= est.vfov_deg <= 120.3


def test_roundtrip_fp16_file_and_bad_input(tmp_path) -> None:
    net = CalibNet("resnet18").eval()
    path = tmp_path / "m.pt"
    save_model(net, path, short_side=64, max_long_side=120, meta={"note": "test"})
    assert (tmp_path / "m.json").is_file()
    model = load_model(path)
    assert (model.short_side, model.max_long_side) == (64, 120)
    img = np.random.default_rng(0).integers(0, 255, (90, 160, 3), dtype=np.uint8)
    est = estimate_from_image(img, model)
    with torch.no_grad():
        ref = net.angles(preprocess(img, 64, 120))
    assert est.pitch_deg == pytest.approx(math.degrees(float(ref["pitch"][0])), abs=0.3)
    assert est.focal_px == pytest.approx(float(focal_from_vfov(est.vfov_deg, 90)))
    with pytest.raises(ValueError, match="uint8 RGB"):
        estimate_from_image(np.zeros((10, 10)), model)
    with pytest.raises(FileNotFoundError, match="image_path"):
        estimate_from_image(tmp_path / "missing.jpg", model)
    with pytest.raises(FileNotFoundError, match="model_path"):
        load_model(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"")
    torch.save({"x": 1}, tmp_path / "junk.pt")
    with pytest.raises(ValueError, match="not a roadsync"):
        load_model(tmp_path / "junk.pt")
