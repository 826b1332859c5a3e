"""``cameras.json``: the calibrated cameras that ``roadsync sync`` writes.

K, R_enu_to_cam and t_enu_to_cam follow OpenCV (x_cam = R x_enu + t, then K) with the ENU
frame anchored at the camera's ``lat``/``lon`` on the road surface. Writes are atomic:
a temporary file in the same folder, then a rename. Besides ``cameras``, the file may hold
``failed`` (id -> status and reason) and the contract's ``history`` (id -> earlier
calibrations; roadsync keeps there a camera's last good calibration when a later run
fails it, marked ``from_run`` with the run that made it).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roadsync import __version__
from roadsync.errors import InputError, read_text_file
from roadsync.geometry.camera import PinholeCamera
from roadsync.io.atomic import atomic_write

__all__ = [
    "CalibratedCamera",
    "CamerasFile",
    "calibrations_of",
    "read_cameras_file",
    "read_cameras_json",
    "write_cameras_json",
    "write_json_atomic",
]

MODELS = ("pinhole-ground-plane", "paper-lphi")


@dataclass(frozen=True)
class CalibratedCamera:
    """One camera's result. ``lat``/``lon`` is the ground point under the optical centre."""

    id: str
    lat: float
    lon: float
    width: int
    height: int
    height_m: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    focal_px: float
    cx: float
    cy: float
    time_offset_s: float = 0.0
    model: str = "pinhole-ground-plane"
    fit: dict[str, Any] = field(default_factory=dict)
    aspect: float = 1.0  # fx / fy; focal_px = sqrt(fx fy)
    dist: tuple[float, ...] = ()  # OpenCV k1 k2 p1 p2 [k3]
    road_slope_e: float = 0.0  # the road plane z = slope_e e + slope_n n (ENU, metres)
    road_slope_n: float = 0.0
    # the detector's systematic box offset (left, top, right, bottom edge moved out by
    # this share of the box's width or height), taken out before localising
    box_bias: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    # the span of site time this calibration is valid for (None: unbounded), for a camera
    # that was moved or re-zoomed (the contract's ``valid_from``/``valid_to``)
    valid_from: float | None = None
    valid_to: float | None = None

    @property
    def fx(self) -> float:
        return self.focal_px * math.sqrt(self.aspect)

    @property
    def fy(self) -> float:
        return self.focal_px / math.sqrt(self.aspect)

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.fy)))

    @property
    def status(self) -> str:
        return str(self.fit.get("status", "ok"))

    def pinhole(self) -> PinholeCamera:
        """The camera as a :class:`PinholeCamera` in its own ENU frame."""
        return PinholeCamera(
            width=self.width,
            height=self.height,
            focal_px=self.focal_px,
            heading_deg=self.heading_deg,
            pitch_deg=self.pitch_deg,
            roll_deg=self.roll_deg,
            height_m=self.height_m,
            cx=self.cx,
            cy=self.cy,
            aspect=self.aspect,
            dist=self.dist,
            road_slope_e=self.road_slope_e,
            road_slope_n=self.road_slope_n,
        )

    def to_dict(self) -> dict[str, Any]:
        cam = self.pinhole()
        out = {
            "lat": self.lat,
            "lon": self.lon,
            "height_m": self.height_m,
            "heading_deg": self.heading_deg % 360.0,
            "pitch_deg": self.pitch_deg,
            "roll_deg": self.roll_deg,
            "focal_px": self.focal_px,
            "vfov_deg": self.vfov_deg,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "time_offset_s": self.time_offset_s,
            "model": self.model,
            "K": cam.K.tolist(),
            "R_enu_to_cam": cam.R.tolist(),
            "t_enu_to_cam": cam.t.tolist(),
            "fx": cam.fx,
            "fy": cam.fy,
            "dist": list(cam.dist) if cam.dist else [0.0, 0.0, 0.0, 0.0, 0.0],
            "road_slope": [self.road_slope_e, self.road_slope_n],
            "box_bias": list(self.box_bias),
            "fit": self.fit,
        }
        for key in ("valid_from", "valid_to"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out

    @classmethod
    def from_dict(
        cls, cam_id: str, d: dict[str, Any], file: str = "<cameras.json>"
    ) -> CalibratedCamera:
        need = ("lat", "lon", "width", "height", "height_m", "heading_deg", "pitch_deg", "focal_px")
        for key in need:
            if d.get(key) is None:
                raise InputError(f"camera {cam_id!r} has no {key!r}", file=file, column=key)
        model = d.get("model", "pinhole-ground-plane")
        if model not in MODELS:
            raise InputError(
                f"unknown model {model!r} (expected one of {', '.join(MODELS)})",
                file=file,
                column="model",
            )
        _check_numbers(cam_id, d, file)
        aspect = 1.0
        if d.get("fx") is not None or d.get("fy") is not None:
            if d.get("fx") is None or d.get("fy") is None:
                raise InputError(
                    f"camera {cam_id!r}: 'fx' and 'fy' go together", file=file, column="fx"
                )
            aspect = float(d["fx"]) / float(d["fy"])
            if not 0.2 < aspect < 5.0:
                raise InputError(
                    f"camera {cam_id!r}: expected fx / fy between 0.2 and 5, got {aspect:.4g}",
                    file=file,
                    column="fx",
                )
        dist = _number_list(cam_id, d, "dist", (0, 4, 5), file)
        slope = _number_list(cam_id, d, "road_slope", (0, 2), file) or (0.0, 0.0)
        bias = _number_list(cam_id, d, "box_bias", (0, 4), file) or (0.0, 0.0, 0.0, 0.0)
        if max(abs(x) for x in bias) > 0.5 or min(bias[0] + bias[2], bias[1] + bias[3]) < -0.8:
            raise InputError(
                f"camera {cam_id!r}: expected box_bias within +-0.5 (opposite edges not "
                f"shrinking the box by more than 80 %), got {list(bias)}",
                file=file,
                column="box_bias",
            )
        if max(abs(slope[0]), abs(slope[1])) > 0.5:
            raise InputError(
                f"camera {cam_id!r}: expected a road slope within +-0.5, got {list(slope)}",
                file=file,
                column="road_slope",
            )
        fit = d.get("fit", {})
        if not isinstance(fit, dict):
            raise InputError(f"camera {cam_id!r}: 'fit' must be an object", file=file, column="fit")
        return cls(
            id=cam_id,
            lat=float(d["lat"]),
            lon=float(d["lon"]),
            width=int(d["width"]),
            height=int(d["height"]),
            height_m=float(d["height_m"]),
            heading_deg=float(d["heading_deg"]),
            pitch_deg=float(d["pitch_deg"]),
            roll_deg=float(d.get("roll_deg", 0.0)),
            focal_px=(
                math.sqrt(float(d["fx"]) * float(d["fy"]))
                if d.get("fx") is not None
                else float(d["focal_px"])
            ),
            cx=float(d.get("cx", d["width"] / 2.0)),
            cy=float(d.get("cy", d["height"] / 2.0)),
            time_offset_s=float(d.get("time_offset_s", 0.0)),
            model=model,
            fit=dict(fit),
            aspect=aspect,
            dist=tuple(dist) if any(dist) else (),
            road_slope_e=slope[0],
            road_slope_n=slope[1],
            box_bias=(bias[0], bias[1], bias[2], bias[3]),
            valid_from=None if d.get("valid_from") is None else float(d["valid_from"]),
            valid_to=None if d.get("valid_to") is None else float(d["valid_to"]),
        )


def _number_list(
    cam_id: str, d: dict[str, Any], key: str, lengths: tuple[int, ...], file: str
) -> tuple[float, ...]:
    """An optional list of finite numbers of one of ``lengths``, or an InputError."""
    v = d.get(key)
    if v is None:
        return ()
    ok = isinstance(v, list) and len(v) in lengths
    ok = ok and all(
        isinstance(x, int | float) and not isinstance(x, bool) and _finite(x) for x in v
    )
    if not ok:
        raise InputError(
            f"camera {cam_id!r}: expected a list of {' or '.join(map(str, lengths))} finite "
            f"numbers, got {v!r}",
            file=file,
            column=key,
        )
    return tuple(float(x) for x in v)


# (key, lowest, highest, whether the ends themselves are excluded) of a camera's numbers
_NUMBERS = (
    ("lat", -90.0, 90.0, False, False),
    ("lon", -180.0, 180.0, False, False),
    ("width", 0.0, 1e6, True, False),
    ("height", 0.0, 1e6, True, False),
    ("height_m", 0.0, 1e4, True, False),
    ("heading_deg", -360.0, 720.0, False, False),
    ("pitch_deg", -90.0, 90.0, True, True),
    ("roll_deg", -90.0, 90.0, True, True),
    ("focal_px", 0.0, 1e7, True, False),
    ("fx", 0.0, 1e7, True, False),
    ("fy", 0.0, 1e7, True, False),
    ("cx", -1e6, 1e6, False, False),
    ("cy", -1e6, 1e6, False, False),
    ("time_offset_s", -1e6, 1e6, False, False),
    ("valid_from", -1e10, 1e10, False, False),  # site clock: scenario seconds or UNIX time
    ("valid_to", -1e10, 1e10, False, False),
)


def _finite(v: float) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer too large for a float
        return False


def _check_numbers(cam_id: str, d: dict[str, Any], file: str) -> None:
    """Every number of a camera's entry a finite number in its range, or an InputError
    naming the camera and the key."""
    for key, lo, hi, lo_open, hi_open in _NUMBERS:
        if key not in d or (key.startswith("valid_") and d[key] is None):
            continue
        v = d[key]
        ok = isinstance(v, int | float) and not isinstance(v, bool) and _finite(v)
        if ok:
            ok = (lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi)
        if not ok:
            span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
            raise InputError(
                f"camera {cam_id!r}: expected a number in {span}, got {v!r}",
                file=file,
                column=key,
            )


_PLAIN = (int, str, bool, type(None))


def _clean(obj: Any) -> Any:
    """JSON-safe copy: NaN/inf become null, numpy scalars become Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        # the long lists (residuals, ids) are of plain values: one pass, no call per value
        if all(type(v) in _PLAIN or (type(v) is float and math.isfinite(v)) for v in obj):
            return list(obj)
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json_atomic(path: str | Path, data: Any, *, compact: bool = False) -> Path:
    """Write JSON through a temporary file and a rename, so readers never see half a file
    (an error names ``path``, see :mod:`roadsync.io.atomic`). Indented for people to
    read; ``compact``: on one line (machine-read files of long arrays, such as a camera's
    diagnostics: Python's C encoder writes those several times faster than indented)."""
    clean = _clean(data)
    if compact:
        text = json.dumps(clean, allow_nan=False, separators=(",", ":")) + "\n"
    else:
        text = json.dumps(clean, indent=2, allow_nan=False) + "\n"  # fails before a write
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def write_cameras_json(
    path: str | Path,
    site_name: str,
    cameras: dict[str, CalibratedCamera],
    failed: dict[str, dict[str, Any]] | None = None,
    history: dict[str, list[dict[str, Any]]] | None = None,
) -> Path:
    """Write ``cameras.json``. Failed cameras go under the optional top-level key
    ``failed`` (id -> fit with status and reason), so ``cameras`` holds only usable ones;
    ``history`` (id -> earlier calibrations, each a camera's fields with ``valid_from``
    and ``valid_to``) is the contract's optional top-level key."""
    out: dict[str, Any] = {cid: cam.to_dict() for cid, cam in cameras.items()}
    data: dict[str, Any] = {"roadsync": __version__, "site": site_name, "cameras": out}
    if failed:
        data["failed"] = failed
    if history:
        data["history"] = history
    return write_json_atomic(path, data)


@dataclass(frozen=True)
class CamerasFile:
    """The whole of a ``cameras.json``: usable cameras, failed ones (id -> fit with status
    and reason) and earlier calibrations (id -> list of camera objects as written)."""

    site: str
    cameras: dict[str, CalibratedCamera]
    failed: dict[str, dict[str, Any]]
    history: dict[str, list[dict[str, Any]]]


def read_cameras_file(path: str | Path) -> CamerasFile:
    """Read ``cameras.json`` with its ``failed`` and ``history`` maps."""
    p = Path(path)
    try:
        data = json.loads(read_text_file(str(p), "cameras file"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", file=str(p), row=exc.lineno) from None
    except RecursionError:
        raise InputError("not valid JSON: nested too deeply", file=str(p)) from None
    cams = data.get("cameras") if isinstance(data, dict) else None
    if not isinstance(cams, dict):
        raise InputError("expected an object with 'cameras'", file=str(p), column="cameras")
    out = {}
    for cid, d in cams.items():
        if not isinstance(d, dict):
            raise InputError(f"camera {cid!r}: expected an object", file=str(p), column=cid)
        if d.get("status") == "failed" and "lat" not in d:
            continue  # an older file's way of listing a failed camera
        out[cid] = CalibratedCamera.from_dict(cid, d, str(p))
    failed = _objects(data, "failed", str(p))
    for cid, d in cams.items():
        if d.get("status") == "failed" and "lat" not in d:
            failed.setdefault(cid, d)
    history = {
        cid: [h for h in v if isinstance(h, dict)]
        for cid, v in _objects(data, "history", str(p), list).items()
    }
    site = data.get("site")
    return CamerasFile(site if isinstance(site, str) else "", out, failed, history)


def _objects(data: dict[str, Any], key: str, file: str, kind: type = dict) -> dict[str, Any]:
    """An optional top-level map of id -> ``kind``, or an InputError naming the key."""
    v = data.get(key)
    if v is None:
        return {}
    if not isinstance(v, dict) or not all(isinstance(x, kind) for x in v.values()):
        raise InputError(
            f"expected an object of camera id -> {kind.__name__}", file=file, column=key
        )
    return dict(v)


def calibrations_of(
    cams: CamerasFile, camera_id: str, file: str = "<cameras.json>"
) -> list[CalibratedCamera]:
    """A camera's calibrations in time, by ``valid_from`` (None first), the current one
    (``cameras``) last: the entries of ``history`` that a later calibration replaced at a
    known time (``valid_to`` set, as ``roadsync monitor`` writes them). An entry that
    ``sync`` kept because the camera failed a later run (``from_run``, open
    ``valid_to``) is a record, not part of the timeline."""
    out = []
    for k, h in enumerate(cams.history.get(camera_id, [])):
        if "from_run" in h or h.get("valid_to") is None:
            continue
        try:
            out.append(CalibratedCamera.from_dict(camera_id, h, file))
        except InputError as exc:
            raise InputError(
                f"history of {camera_id!r}, entry {k + 1}, {exc.column}: {exc.reason}",
                file=file,
                column="history",
            ) from None
    out.sort(key=lambda c: -math.inf if c.valid_from is None else c.valid_from)
    if camera_id in cams.cameras:
        out.append(cams.cameras[camera_id])
    return out


def read_cameras_json(path: str | Path) -> dict[str, CalibratedCamera]:
    """Read ``cameras.json``; cameras without a result (failed) are left out (see
    :func:`read_cameras_file` for them and for earlier calibrations)."""
    return read_cameras_file(path).cameras
