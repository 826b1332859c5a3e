"""Loading SPEC CamCalib checkpoints (PyTorch Lightning files) into :class:`CalibNet`.

SPEC's files hold ``{"state_dict": {...}}`` with keys ``model.backbone.*`` (torchvision's
resnet50 without ``fc``), ``model.fc_vfov.*``, ``model.fc_pitch.*`` and ``model.fc_roll.*``.
Their bins are the same as ours (:mod:`roadsync.calib.bins`) and their input is resized
so the short side is 600 px (long side at most 1000), ImageNet-normalised.
"""

from __future__ import annotations

from typing import Any

__all__ = ["is_spec_checkpoint", "load_spec_checkpoint", "spec_state_dict"]

SPEC_SHORT_SIDE = 600
SPEC_MAX_LONG_SIDE = 1000
_HEADS = ("fc_vfov", "fc_pitch", "fc_roll")


def is_spec_checkpoint(payload: Any) -> bool:
    """True for a Lightning checkpoint dict with SPEC CamCalib's key names."""
    if not isinstance(payload, dict) or not isinstance(payload.get("state_dict"), dict):
        return False
    keys = payload["state_dict"].keys()
    return all(f"model.{h}.weight" in keys for h in _HEADS)


def spec_state_dict(payload: dict[str, Any]) -> dict[str, Any]:
    """The ``model.`` entries of a SPEC checkpoint with the prefix removed (no fc of resnet)."""
    out = {
        k.removeprefix("model."): v
        for k, v in payload["state_dict"].items()
        if k.startswith("model.")
    }
    return {k: v for k, v in out.items() if not k.startswith("backbone.fc.")}


def _backbone_of(state: dict[str, Any]) -> str:
    features = int(state["fc_vfov.weight"].shape[1])
    blocks3 = {int(k.split(".")[2]) for k in state if k.startswith("backbone.layer3.")}
    if features == 2048:
        return "resnet101" if len(blocks3) > 6 else "resnet50"
    return "resnet34" if len(blocks3) > 2 else "resnet18"


def load_spec_checkpoint(payload: Any, name: str = "spec-camcalib", roll_sign: float = 1.0) -> Any:
    """A LoadedModel from a SPEC checkpoint (a path or the loaded dict).

    ``roll_sign=-1`` flips the roll head (bins mirrored) should SPEC's roll sign turn out
    opposite to roadsync's; pitch is used as is (positive = looking down in both).
    """
    import torch

    from roadsync.calib.infer import LoadedModel
    from roadsync.calib.model import CalibNet

    if not isinstance(payload, dict):
        name = str(payload)
        payload = torch.load(str(payload), map_location="cpu", weights_only=False)
    if not is_spec_checkpoint(payload):
        raise ValueError(
            f"{name}: expected a SPEC CamCalib checkpoint with state_dict keys "
            "model.fc_vfov.*, model.fc_pitch.*, model.fc_roll.*"
        )
    state = {k: v.float() for k, v in spec_state_dict(payload).items()}
    net = CalibNet(_backbone_of(state))
    net.load_state_dict(state, strict=True)
    if roll_sign < 0:
        net.register_buffer("bins_roll", -torch.as_tensor(net.bins_roll), persistent=False)
    net.eval()
    return LoadedModel(net, SPEC_SHORT_SIDE, SPEC_MAX_LONG_SIDE, name, {"source": "SPEC CamCalib"})
