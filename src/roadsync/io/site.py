"""The site file (``site.yaml``): one site, its reference sensors and its cameras.

Validated with pydantic; every refusal is an :class:`~roadsync.errors.InputError` that
names the file, the line (``row``) and the key path (``column``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from roadsync.errors import InputError, read_text_file

__all__ = [
    "CameraEntry",
    "InitialValues",
    "Intrinsics",
    "ReferenceEntry",
    "Site",
    "Tolerance",
    "load_site",
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class InitialValues(_Strict):
    """Rough values from the installer; every key optional."""

    height_m: float | None = Field(default=None, gt=0, lt=200)
    pitch_deg: float | None = Field(default=None, gt=-90, lt=90)
    roll_deg: float | None = Field(default=None, ge=-90, le=90)
    vfov_deg: float | None = Field(default=None, gt=0, lt=180)
    focal_px: float | None = Field(default=None, gt=0)
    heading_deg: float | None = None

    @field_validator("heading_deg")
    @classmethod
    def _wrap_heading(cls, v: float | None) -> float | None:
        return None if v is None else float(v) % 360.0


class Tolerance(_Strict):
    """How far off each ``initial`` value may be (one standard deviation): the width of
    the Gaussian prior it becomes in the fit. Defaults as the contract gives them."""

    height_m: float = Field(default=1.0, gt=0, le=100)
    pitch_deg: float = Field(default=3.0, gt=0, le=90)
    roll_deg: float = Field(default=2.0, gt=0, le=90)
    vfov_pct: float = Field(default=15.0, gt=0, le=500)
    heading_deg: float = Field(default=5.0, gt=0, le=360)
    position_m: float = Field(default=2.0, gt=0, le=1000)


class Intrinsics(_Strict):
    """A lab calibration of the camera, OpenCV style (pixels; distortion k1 k2 p1 p2 [k3])."""

    fx: float = Field(gt=0, lt=1e6)
    fy: float = Field(gt=0, lt=1e6)
    cx: float = Field(gt=-1e5, lt=1e5)
    cy: float = Field(gt=-1e5, lt=1e5)
    dist: list[float] | None = None

    @field_validator("dist")
    @classmethod
    def _dist(cls, v: list[float] | None) -> list[float] | None:
        if v is None:
            return None
        if len(v) not in (4, 5):
            raise ValueError(
                f"expected 4 or 5 OpenCV coefficients (k1 k2 p1 p2 [k3]), got {len(v)}"
            )
        if not all(math.isfinite(x) and abs(x) < 100 for x in v):
            raise ValueError("expected finite coefficients of magnitude < 100")
        return v

    @model_validator(mode="after")
    def _aspect(self) -> Intrinsics:
        if not 0.2 < self.fx / self.fy < 5.0:
            raise ValueError(f"fx / fy = {self.fx / self.fy:.3g}: expected between 0.2 and 5")
        return self


class ReferenceEntry(_Strict):
    """A sensor that already reports in the global frame (a georeferenced LiDAR...)."""

    id: str
    tracks: str


class CameraEntry(_Strict):
    """One camera of the site, as the installer describes it."""

    id: str
    lat: float = Field(ge=-90, le=90)
    lon: float = Field(ge=-180, le=180)
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    tracks: str | None = None
    video: str | None = None
    fps: float | None = Field(default=None, gt=0)
    start_time: float | None = None
    image: str | None = None
    initial: InitialValues = InitialValues()
    tolerance: Tolerance = Tolerance()
    intrinsics: Intrinsics | None = None

    @model_validator(mode="after")
    def _source(self) -> CameraEntry:
        k = self.intrinsics
        if k is not None and not (0 <= k.cx <= self.width and 0 <= k.cy <= self.height):
            raise ValueError(
                f"intrinsics: principal point ({k.cx:g}, {k.cy:g}) outside the "
                f"{self.width}x{self.height} image"
            )
        if self.tracks is None and self.video is None:
            raise ValueError("a camera needs 'tracks' or 'video'")
        if self.tracks and self.tracks.lower().endswith(".txt") and self.fps is None:
            raise ValueError("MOTChallenge tracks (.txt) need 'fps'")
        return self


class Site(_Strict):
    """A whole site file; ``root`` is the folder that relative paths start from."""

    name: str = "site"
    reference: list[ReferenceEntry] = Field(min_length=1)
    cameras: list[CameraEntry] = Field(min_length=1)
    root: Path = Path(".")

    def duplicate_id(self) -> tuple[str, int, str] | None:
        """(section, index, id) of the first id that an earlier entry of the same section
        already has (camera ids name outputs; reference ids prefix track ids)."""
        for section in ("reference", "cameras"):
            seen: set[str] = set()
            for k, entry in enumerate(getattr(self, section)):
                if entry.id in seen:
                    return section, k, entry.id
                seen.add(entry.id)
        return None

    def path(self, relative: str) -> Path:
        p = Path(relative)
        return p if p.is_absolute() else self.root / p


def _line_of(node: Any, loc: tuple[Any, ...]) -> int | None:
    """1-based line of the YAML node at a pydantic location, if it can be found."""
    line = None
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            match = [v for k, v in node.value if getattr(k, "value", None) == key]
            if not match:
                break
            node = match[0]
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and key < len(node.value):
            node = node.value[key]
        else:
            break
        line = node.start_mark.line + 1
    return line


def _loc_str(loc: tuple[Any, ...]) -> str:
    out = ""
    for key in loc:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out


def load_site(path: str | Path) -> Site:
    """Read and validate a site file."""
    p = Path(path)
    if not p.is_file():
        raise InputError("the site file does not exist", file=str(p))
    text = read_text_file(str(p), "site file")
    if not text.strip():
        raise InputError("the site file is empty", file=str(p))
    try:
        node = yaml.compose(text)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(
            f"not valid YAML: {exc}", file=str(p), row=None if mark is None else mark.line + 1
        ) from None
    if not isinstance(data, dict):
        raise InputError("expected a mapping with 'reference' and 'cameras'", file=str(p))
    try:
        site = Site(**data, root=p.resolve().parent)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        raise InputError(
            f"{err['msg']} (got {err.get('input')!r})",
            file=str(p),
            row=_line_of(node, loc),
            column=_loc_str(loc) or None,
        ) from None
    dup = site.duplicate_id()
    if dup is not None:
        section, k, ident = dup
        loc = (section, k, "id")
        raise InputError(
            f"id {ident!r} appears twice in '{section}'",
            file=str(p),
            row=_line_of(node, loc),
            column=_loc_str(loc),
        )
    return site
