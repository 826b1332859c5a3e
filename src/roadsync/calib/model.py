"""The calibration network: torchvision ResNet, global average pooling, three 256-bin heads.

Attribute names match SPEC CamCalib (``backbone``, ``fc_vfov``, ``fc_pitch``, ``fc_roll``)
so its checkpoints load directly (see :mod:`roadsync.calib.spec_checkpoint`). The heads
output logits; :meth:`CalibNet.angles` turns them into the softmax expectation over the
bin centres (radians, SPEC's conventions = roadsync's, see ``infer.py``).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from roadsync.calib.bins import N_BINS, PITCH_RANGE_RAD, ROLL_RANGE_RAD, VFOV_RANGE_RAD, bin_centres

__all__ = ["BACKBONES", "CalibNet"]

BACKBONES = {"resnet18": 512, "resnet34": 512, "resnet50": 2048, "resnet101": 2048}


class CalibNet(nn.Module):
    """ResNet backbone (no fc) + fc_vfov, fc_pitch, fc_roll (features -> 256 logits)."""

    def __init__(self, backbone: str = "resnet50") -> None:
        super().__init__()
        import torchvision

        if backbone not in BACKBONES:
            raise ValueError(f"backbone: expected one of {sorted(BACKBONES)}, got {backbone!r}")
        net = getattr(torchvision.models, backbone)(weights=None)
        net.fc = nn.Identity()
        self.backbone_name = backbone
        self.backbone = net
        features = BACKBONES[backbone]
        self.fc_vfov = nn.Linear(features, N_BINS)
        self.fc_pitch = nn.Linear(features, N_BINS)
        self.fc_roll = nn.Linear(features, N_BINS)
        for name, rng in (
            ("vfov", VFOV_RANGE_RAD),
            ("pitch", PITCH_RANGE_RAD),
            ("roll", ROLL_RANGE_RAD),
        ):
            centres = torch.tensor(bin_centres(*rng), dtype=torch.float32)
            self.register_buffer(f"bins_{name}", centres, persistent=False)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Logits (vfov, pitch, roll), each (batch, 256), of normalised images (B, 3, H, W)."""
        f = self.backbone(x)  # torchvision's resnet ends in global average pooling + flatten
        return self.fc_vfov(f), self.fc_pitch(f), self.fc_roll(f)

    def angles(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Expected vfov, pitch, roll (radians, (batch,)) under each head's softmax."""
        vfov, pitch, roll = self(x)
        return {
            "vfov": softargmax(vfov, self.bins_vfov),
            "pitch": softargmax(pitch, self.bins_pitch),
            "roll": softargmax(roll, self.bins_roll),
        }


def softargmax(logits: torch.Tensor, centres: Any) -> torch.Tensor:
    """Expectation of the bin centres under softmax(logits) over the last axis."""
    return (torch.softmax(logits, dim=-1) * centres).sum(dim=-1)
