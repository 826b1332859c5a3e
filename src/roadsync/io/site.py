"""The site file (``site.yaml``): one site, its reference sensors and its cameras.

Validated with pydantic; every refusal is an :class:`~roadsync.errors.InputError` that
names the file, the line (``row``) and the key path (``column``).

Paths (every path key: a reference's ``tracks``, a camera's ``tracks``, ``video`` and
``image``) follow one rule: a relative path is taken from the site file's folder, an
absolute path as it is; a relative path whose ``..`` leads out of the site file's folder
is refused unless ``allow_outside_paths`` (``--allow-outside-paths``); symbolic links
inside the folder are followed. The resolved path of each is logged. Site files over
1 MB are refused before they are read, and YAML aliases (``*name``) before anything is
built from them when they would expand the document beyond 100,000 values (an "alias
bomb" of a few lines stands for billions) or refer to their own node.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from roadsync.errors import InputError, check_input_file, read_text_file

__all__ = [
    "MAX_SITE_BYTES",
    "MAX_SITE_NODES",
    "PATH_KEYS",
    "CameraEntry",
    "InitialValues",
    "Intrinsics",
    "ReferenceEntry",
    "SensorEntry",
    "Site",
    "Tolerance",
    "load_site",
]

log = logging.getLogger(__name__)

MAX_SITE_BYTES = 1_000_000  # a site file of a hundred cameras is 30 kB
MAX_SITE_NODES = 100_000  # values, aliases written out; a hundred cameras are ~5,000
PATH_KEYS = {
    "reference": ("tracks",),
    "cameras": ("tracks", "video", "image"),
    "sensors": ("tracks",),
}
_T_LO, _T_HI = -366 * 86400.0, 4_102_444_800.0  # as the track files' timestamps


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
        if not all(math.isfinite(x) and abs(x) < 1e6 for x in v):
            raise ValueError("expected finite coefficients (long lenses have |k2| in the hundreds)")
        return v

    @model_validator(mode="after")
    def _aspect(self) -> Intrinsics:
        if not 0.2 < self.fx / self.fy < 5.0:
            raise ValueError(f"fx / fy = {self.fx / self.fy:.3g}: expected between 0.2 and 5")
        return self


class ReferenceEntry(_Strict):
    """A sensor that already reports in the global frame: ``kind`` ``lidar`` (a
    georeferenced LiDAR, the default), ``gnss`` (probe vehicles reporting their own GNSS
    fixes: few vehicles, 1-10 Hz, metres of noise) or ``radar`` (a georeferenced radar).
    ``sigma_m`` (an extension of the contract, optional): the per-axis standard
    deviation of its position error in metres, slow bias included, and ``bias_tau_s``
    the time constant of that bias in seconds (defaults by kind:
    :data:`roadsync.sync.reference_kind.DEFAULT_SIGMA_M`, ``DEFAULT_TAU_S``).
    ``reports`` (an extension, optional): which point of a vehicle its tracks give,
    ``centre`` (the footprint centre, the default: a LiDAR tracker's box, a radar
    tracker that models the object's extent) or ``surface`` (a radar's reflection on the
    vehicle's face nearest it; needs the radar's ``lat``/``lon``: each point is then
    moved to the footprint centre, :func:`roadsync.sync.reference_kind.surface_to_centre`)."""

    id: str
    tracks: str
    kind: Literal["lidar", "gnss", "radar"] = "lidar"
    sigma_m: float | None = Field(default=None, gt=0, le=100)
    bias_tau_s: float | None = Field(default=None, gt=0, le=86400)
    reports: Literal["centre", "surface"] = "centre"
    lat: float | None = Field(default=None, ge=-90, le=90)
    lon: float | None = Field(default=None, ge=-180, le=180)

    @model_validator(mode="after")
    def _surface(self) -> ReferenceEntry:
        if (self.lat is None) != (self.lon is None):
            raise ValueError("lat and lon: give both (the sensor's position) or neither")
        if self.reports == "surface" and (self.kind != "radar" or self.lat is None):
            raise ValueError(
                "reports: surface is a radar's reflection: it needs kind: radar and the "
                "radar's lat and lon"
            )
        return self


class CameraEntry(_Strict):
    """One camera of the site, as the installer describes it."""

    id: str
    lat: float = Field(ge=-90, le=90)
    lon: float = Field(ge=-180, le=180)
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    tracks: str | None = None
    video: str | None = None
    fps: float | None = Field(default=None, gt=0, le=1000)
    start_time: float | None = Field(default=None, ge=_T_LO, le=_T_HI)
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


class SensorEntry(_Strict):
    """A radar, or a LiDAR that is not georeferenced (the contract's ``sensors:``): its
    rough position and heading (boresight or x axis; absent = searched) from the
    installer, and its track file (:mod:`roadsync.io.sensor_tracks`)."""

    id: str
    kind: Literal["radar", "lidar"]
    lat: float = Field(ge=-90, le=90)
    lon: float = Field(ge=-180, le=180)
    heading_deg: float | None = None
    tracks: str
    # roadsync extension: the point on a vehicle the sensor reports: "surface" (a radar's
    # nearest face, a LiDAR tracker's centre of the visible outline), "centre" (the
    # footprint centre, as many trackers output) or "auto" (both fitted, the better kept)
    reports: Literal["surface", "centre", "auto"] = "auto"

    @field_validator("heading_deg")
    @classmethod
    def _wrap_heading(cls, v: float | None) -> float | None:
        if v is not None and not math.isfinite(v):
            raise ValueError("expected a finite heading in degrees")
        return None if v is None else float(v) % 360.0


class Site(_Strict):
    """A whole site file; ``root`` is the folder that relative paths start from. A site
    has at least one camera or one sensor."""

    name: str = "site"
    reference: list[ReferenceEntry] = Field(min_length=1)
    cameras: list[CameraEntry] = Field(default_factory=list)
    sensors: list[SensorEntry] = Field(default_factory=list)
    root: Path = Path(".")

    @model_validator(mode="after")
    def _something_to_sync(self) -> Site:
        if not self.cameras and not self.sensors:
            raise ValueError("a site needs at least one camera ('cameras:') or sensor ('sensors:')")
        return self

    def duplicate_id(self) -> tuple[str, int, str] | None:
        """(section, index, id) of the first id that an earlier entry of the same section
        already has (camera ids name outputs; reference ids prefix track ids); cameras and
        sensors share one set of ids (both name what a run publishes)."""
        seen: set[str] = set()
        for section in ("reference", "cameras", "sensors"):
            if section != "sensors":
                seen = set()
            for k, entry in enumerate(getattr(self, section)):
                if entry.id in seen:
                    return section, k, entry.id
                seen.add(entry.id)
        return None

    def input_paths(self) -> dict[str, Path]:
        """Every path key of the site (``cameras[0].tracks``, ...) and its resolved path."""
        out = {}
        for section, keys in PATH_KEYS.items():
            for k, entry in enumerate(getattr(self, section)):
                for key in keys:
                    if getattr(entry, key) is not None:
                        out[f"{section}[{k}].{key}"] = self.path(getattr(entry, key))
        return out

    def path(self, relative: str) -> Path:
        """A path of the site file as an absolute path (relative ones from ``root``)."""
        p = Path(relative)
        return Path(os.path.normpath(p if p.is_absolute() else self.root / p))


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


_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _expanded(node: Any, memo: dict[int, int], open_: set[int]) -> int:
    """How many nodes ``node`` stands for once every alias is written out."""
    key = id(node)
    if key in memo:
        return memo[key]
    if key in open_:
        raise ValueError("an alias refers to the node that contains it")
    open_.add(key)
    if isinstance(node, yaml.SequenceNode):
        n = 1 + sum(_expanded(c, memo, open_) for c in node.value)
    elif isinstance(node, yaml.MappingNode):
        n = 1 + sum(_expanded(k, memo, open_) + _expanded(v, memo, open_) for k, v in node.value)
    else:
        n = 1
    open_.discard(key)
    memo[key] = n
    return n


def _yaml(text: str, file: str) -> tuple[Any, Any]:
    """(node tree, data) of the YAML text. Aliases (``*name``) are refused before anything
    is built from them when they refer to their own node, or when written out they would
    make the document larger than ``MAX_SITE_NODES`` (an "alias bomb")."""
    try:
        node = yaml.compose(text, Loader=_LOADER)
        if node is not None and "*" in text:
            try:
                size = _expanded(node, {}, set())
            except ValueError as exc:
                raise InputError(f"YAML aliases: {exc}", file=file) from None
            if size > MAX_SITE_NODES:
                raise InputError(
                    f"YAML aliases expand this site file to {size:,} values, more than the "
                    f"{MAX_SITE_NODES:,} a site file may have: write the values out",
                    file=file,
                )
        data = yaml.load(text, Loader=_LOADER)
    except InputError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(
            f"not valid YAML: {exc}", file=file, row=None if mark is None else mark.line + 1
        ) from None
    except (ValueError, OverflowError, RecursionError) as exc:  # a date out of range, ...
        raise InputError(f"not valid YAML: {type(exc).__name__}: {exc}", file=file) from None
    return node, data


def _check_paths(site: Site, node: Any, file: str, allow_outside: bool) -> None:
    """Every path key of the site under the one rule of the module docstring."""
    for section, keys in PATH_KEYS.items():
        for k, entry in enumerate(getattr(site, section)):
            for key in keys:
                value = getattr(entry, key)
                if value is None:
                    continue
                loc = (section, k, key)
                where = {"file": file, "row": _line_of(node, loc), "column": _loc_str(loc)}
                if not value.strip() or "\0" in value:
                    raise InputError(f"expected a path, got {value!r}", **where)  # type: ignore[arg-type]
                rel = Path(value)
                norm = os.path.normpath(value)
                if not rel.is_absolute() and norm.split(os.sep)[0] == ".." and not allow_outside:
                    raise InputError(
                        f"{value!r} leads out of the site file's folder ({site.root}) to "
                        f"{site.path(value)}; paths are relative to the site file's folder or "
                        "absolute (pass --allow-outside-paths to allow '..' out of it)",
                        **where,  # type: ignore[arg-type]
                    )
                log.info("%s %s: %s", file, _loc_str(loc), site.path(value))


def load_site(path: str | Path, *, allow_outside_paths: bool = False) -> Site:
    """Read and validate a site file (paths: see the module docstring)."""
    p = Path(path)
    check_input_file(p, "site file")
    size = p.stat().st_size
    if size > MAX_SITE_BYTES:
        raise InputError(
            f"the site file is {size / 1e6:.1f} MB, more than the {MAX_SITE_BYTES / 1e6:g} MB "
            "a site file may be (tracks belong in their own files)",
            file=str(p),
        )
    text = read_text_file(str(p), "site file")
    if not text.strip():
        raise InputError("the site file is empty", file=str(p))
    node, data = _yaml(text, str(p))
    if not isinstance(data, dict):
        raise InputError("expected a mapping with 'reference' and 'cameras'", file=str(p))
    if "root" in data or not all(isinstance(k, str) for k in data):
        bad = "root" if "root" in data else next(k for k in data if not isinstance(k, str))
        raise InputError(f"unknown key {bad!r}", file=str(p), column=str(bad))
    try:
        site = Site.model_validate({**data, "root": p.resolve().parent})
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        got = repr(err.get("input"))
        got = got if len(got) <= 80 else got[:77] + "..."
        raise InputError(
            f"{err['msg']} (got {got})",
            file=str(p),
            row=_line_of(node, loc),
            column=_loc_str(loc) or None,
        ) from None
    dup = site.duplicate_id()
    if dup is not None:
        section, k, ident = dup
        loc = (section, k, "id")
        raise InputError(
            f"id {ident!r} appears twice in '{section}'"
            if section != "sensors" or ident not in {c.id for c in site.cameras}
            else f"id {ident!r} of a sensor is already a camera's (ids name the outputs)",
            file=str(p),
            row=_line_of(node, loc),
            column=_loc_str(loc),
        )
    _check_paths(site, node, str(p), allow_outside_paths)
    return site
