"""Cameras that are knocked, turned or zoomed while the scene runs (known truth for the
monitor's tests).

A :class:`CameraBump` changes one camera at ``time_s`` (site clock): pan (heading),
tilt (pitch, positive looking further down), roll by the given degrees and the focal
length by the factor ``zoom``; with ``ramp_s`` > 0 the change is a slow drift, linear
from ``time_s`` to ``time_s + ramp_s`` (simulated in steps of ``step_s``). Bumps of one
camera add up in time order. The camera's pole (position, height), its lens and its
clock do not change.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from roadsync.sim.scenario import CameraSpec

__all__ = ["CameraBump", "bumps_truth", "camera_segments", "spec_at"]


@dataclass(frozen=True)
class CameraBump:
    """One change of one camera's pose or zoom (see the module's description)."""

    camera_id: str
    time_s: float
    pan_deg: float = 0.0
    tilt_deg: float = 0.0
    roll_deg: float = 0.0
    zoom: float = 1.0
    ramp_s: float = 0.0
    step_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("time_s", "pan_deg", "tilt_deg", "roll_deg", "ramp_s", "step_s"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: expected a finite number, got {getattr(self, name)}")
        if not 0.2 < self.zoom < 5.0:
            raise ValueError(f"zoom: expected a focal-length factor in (0.2, 5), got {self.zoom}")
        if self.ramp_s < 0 or self.step_s <= 0:
            raise ValueError(
                f"ramp_s >= 0 and step_s > 0 expected, got {self.ramp_s}, {self.step_s}"
            )

    def share_at(self, t_s: float) -> float:
        """How much of the change has happened at site time ``t_s`` (0 to 1)."""
        if t_s < self.time_s:
            return 0.0
        if self.ramp_s == 0:
            return 1.0
        steps = math.floor((t_s - self.time_s) / self.step_s) + 1  # piecewise constant
        return min(1.0, steps * self.step_s / self.ramp_s)

    def kind(self) -> str:
        """'drift', 'zoom', 'pan', 'tilt', 'roll' or 'pose' (several angles)."""
        if self.ramp_s > 0:
            return "drift"
        angles = [n for n in ("pan", "tilt", "roll") if getattr(self, f"{n}_deg") != 0.0]
        if self.zoom != 1.0:
            return "zoom" if not angles else "pose+zoom"
        return angles[0] if len(angles) == 1 else "pose"


def spec_at(spec: CameraSpec, bumps: tuple[CameraBump, ...], t_s: float) -> CameraSpec:
    """The camera as it is at site time ``t_s`` after its bumps."""
    pan = tilt = roll = 0.0
    zoom = 1.0
    for b in bumps:
        if b.camera_id != spec.id:
            continue
        s = b.share_at(t_s)
        pan, tilt, roll = pan + s * b.pan_deg, tilt + s * b.tilt_deg, roll + s * b.roll_deg
        zoom *= b.zoom**s
    if pan == tilt == roll == 0.0 and zoom == 1.0:
        return spec
    return replace(
        spec,
        heading_deg=spec.heading_deg + pan,
        pitch_deg=spec.pitch_deg + tilt,
        roll_deg=spec.roll_deg + roll,
        focal_px=spec.focal_px * zoom,
    )


def _change_times(bumps: tuple[CameraBump, ...], t0: float, t1: float) -> list[float]:
    times: set[float] = set()
    for b in bumps:
        n = 1 if b.ramp_s == 0 else math.ceil(b.ramp_s / b.step_s)
        times.update(b.time_s + k * b.step_s for k in range(n))
    return sorted(t for t in times if t0 < t <= t1)


def camera_segments(
    spec: CameraSpec, bumps: tuple[CameraBump, ...], t0_s: float, t1_s: float
) -> list[tuple[float, float, CameraSpec]]:
    """The spans [start, end) of site time over [t0_s, t1_s] in which the camera stays
    as it is, each with its spec."""
    mine = tuple(b for b in bumps if b.camera_id == spec.id)
    edges = [t0_s, *_change_times(mine, t0_s, t1_s), math.inf]
    return [(a, b, spec_at(spec, mine, a)) for a, b in itertools.pairwise(edges)]


def bumps_truth(config: Any) -> list[dict[str, Any]]:
    """truth.json's ``bumps``: each bump with the camera's pose and focal length after it
    (after the whole ramp, for a drift)."""
    out = []
    bumps = tuple(getattr(config, "bumps", ()))
    for b in sorted(bumps, key=lambda b: b.time_s):
        after = spec_at(config.camera(b.camera_id), bumps, b.time_s + b.ramp_s + b.step_s)
        out.append(
            {
                **asdict(b),
                "kind": b.kind(),
                "after": {
                    "heading_deg": after.heading_deg,
                    "pitch_deg": after.pitch_deg,
                    "roll_deg": after.roll_deg,
                    "focal_px": after.focal_px,
                },
            }
        )
    return out
