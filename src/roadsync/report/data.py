"""What the report shows, computed from the outputs of ``roadsync sync`` (no plotting here).

Everything is put into one site ENU frame: metres east/north of the mean camera
position. The camera's trajectories are localised twice: "before" with the start values
of the optimisation at the reported pole position, "after" with the calibrated camera.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.errors import InputError, RoadsyncError
from roadsync.geometry.camera import PinholeCamera, focal_from_vfov
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.names import file_stem
from roadsync.io.site import CameraEntry, Site, load_site

__all__ = [
    "CameraView",
    "SiteView",
    "association_matrix",
    "camera_to_site",
    "fov_polygon",
    "load_site_view",
    "start_camera",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

MAX_RANGE_M = 250.0  # localised points farther from their camera are not drawn
FOV_FAR_M = 80.0  # the far edge of the field of view drawn on the ground

# one colour per camera, the same in every figure (matplotlib's tab10, as hex)
PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


@dataclass
class CameraView:
    """One camera as the report draws it; positions in the site ENU frame (metres)."""

    id: str
    colour: str
    status: str
    metrics: dict[str, Any]
    diagnostics: dict[str, Any]
    entry: CameraEntry | None = None
    calibrated: CalibratedCamera | None = None
    start: CalibratedCamera | None = None
    pairs: dict[str, str] = field(default_factory=dict)
    before: pd.DataFrame | None = None  # timestamp (site clock), track_id, east_m, north_m
    after: pd.DataFrame | None = None
    errors: pd.DataFrame | None = None  # distance_m, before_m, after_m of matched rows
    image: Path | None = None

    @property
    def fit(self) -> dict[str, Any]:
        return dict(self.diagnostics.get("fit") or self.metrics)


@dataclass
class SiteView:
    """The whole site: its frame, reference tracks and cameras."""

    name: str
    method: str
    out_dir: Path
    plane: TangentPlane
    metrics: dict[str, Any]
    cameras: list[CameraView]
    site_file: Path | None = None
    reference: pd.DataFrame | None = None  # timestamp, track_id, east_m, north_m (site ENU)
    notes: list[str] = field(default_factory=list)

    def site_en(self, lat: Any, lon: Any) -> FloatArray:
        """Site ENU (..., 2) of WGS84 points."""
        return np.asarray(self.plane.enu(lat, lon), dtype=float)[..., :2]


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise InputError("the file does not exist (run roadsync sync first)", file=str(path))
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", file=str(path), row=exc.lineno) from None
    if not isinstance(data, dict):
        raise InputError("expected a JSON object", file=str(path))
    return data


def _find_site(out_dir: Path, metrics: dict[str, Any], site_path: str | Path | None) -> Path | None:
    if site_path is not None:
        p = Path(site_path)
        if not p.is_file():
            raise InputError("the site file does not exist", file=str(p))
        return p
    named = metrics.get("site_file")
    if named:
        p = Path(named)
        if not p.is_absolute():
            p = out_dir / p
        if p.is_file():
            return p
        log.warning("metrics.json names site file %s, which does not exist", p)
    return None


def start_camera(entry: CameraEntry, fit: dict[str, Any], method: str) -> CalibratedCamera | None:
    """The camera the optimisation started from, at the reported pole position."""
    s = fit.get("start") or {}
    heading = s.get("heading_deg")
    if heading is None:
        heading = (fit.get("search") or {}).get("heading_deg")
    vfov, pitch, height = s.get("vfov_deg"), s.get("pitch_deg"), s.get("height_m")
    if heading is None or vfov is None or pitch is None or height is None:
        return None
    try:
        return CalibratedCamera(
            id=entry.id,
            lat=entry.lat,
            lon=entry.lon,
            width=entry.width,
            height=entry.height,
            height_m=float(height),
            heading_deg=float(heading) % 360.0,
            pitch_deg=float(pitch),
            roll_deg=float(s.get("roll_deg") or 0.0),
            focal_px=float(focal_from_vfov(float(vfov), entry.height)),
            cx=entry.width / 2.0,
            cy=entry.height / 2.0,
            model="paper-lphi" if method == "paper" else "pinhole-ground-plane",
        )
    except ValueError:
        return None


def _pairs(diag: dict[str, Any]) -> dict[str, str]:
    """camera track id -> reference track id, for both methods' diagnostics."""
    pairs = diag.get("pairs") or {}
    if isinstance(pairs, dict) and {"track_id", "ref_id"} <= set(pairs):
        votes: dict[str, Counter[str]] = {}
        for cid, rid in zip(pairs["track_id"], pairs["ref_id"], strict=False):
            votes.setdefault(str(cid), Counter())[str(rid)] += 1
        return {cid: c.most_common(1)[0][0] for cid, c in votes.items()}
    return {str(k): str(v) for k, v in pairs.items()}


def _localise(view: SiteView, camera: CalibratedCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    from roadsync.localize import localize_tracks

    loc = localize_tracks(camera, tracks)
    en = view.site_en(loc["lat"].to_numpy(), loc["lon"].to_numpy())
    pole = view.site_en(camera.lat, camera.lon)
    far = np.hypot(en[:, 0] - pole[0], en[:, 1] - pole[1]) > MAX_RANGE_M
    en[far] = np.nan
    return pd.DataFrame(
        {
            "timestamp": loc["timestamp"].to_numpy(float),
            "track_id": loc["track_id"].astype(str).to_numpy(),
            "east_m": en[:, 0],
            "north_m": en[:, 1],
        }
    )


def _errors(view: SiteView, cam: CameraView, tracks: pd.DataFrame) -> pd.DataFrame | None:
    """Ground error of every matched row before and after, against its camera distance."""
    from roadsync.sync.association import reference_at

    if view.reference is None or cam.before is None or cam.after is None or not cam.pairs:
        return None
    sel = tracks["track_id"].isin(list(cam.pairs)).to_numpy()
    ref_ids = tracks["track_id"][sel].map(cam.pairs).to_numpy()
    t_cam = tracks["timestamp"].to_numpy(float)[sel]
    assert cam.calibrated is not None
    ref_b = reference_at(view.reference, ref_ids, t_cam, columns=("east_m", "north_m"))
    ref_a = reference_at(
        view.reference, ref_ids, t_cam - cam.calibrated.time_offset_s, columns=("east_m", "north_m")
    )
    rb, ra = ref_b[["east_m", "north_m"]].to_numpy(), ref_a[["east_m", "north_m"]].to_numpy()
    pb = cam.before[["east_m", "north_m"]].to_numpy()[sel]
    pa = cam.after[["east_m", "north_m"]].to_numpy()[sel]
    pole = view.site_en(cam.calibrated.lat, cam.calibrated.lon)
    return pd.DataFrame(
        {
            "distance_m": np.hypot(ra[:, 0] - pole[0], ra[:, 1] - pole[1]),
            "before_m": np.hypot(*(pb - rb).T),
            "after_m": np.hypot(*(pa - ra).T),
        }
    )


def _camera_view(
    view: SiteView,
    site: Site | None,
    cid: str,
    k: int,
    cameras: dict[str, Any],
    failed: dict[str, Any],
) -> CameraView:
    metrics = (view.metrics.get("cameras") or {}).get(cid, {})
    diag_path = view.out_dir / "diagnostics" / f"{file_stem(cid)}.json"
    diag = _read_json(diag_path) if diag_path.is_file() else {}
    status = str(
        metrics.get("status")
        or (failed.get(cid) or {}).get("status")
        or ("ok" if cid in cameras else "failed")
    )
    cam = CameraView(cid, PALETTE[k % len(PALETTE)], status, metrics, diag)
    if cid in cameras:
        cam.calibrated = CalibratedCamera.from_dict(
            cid, cameras[cid], str(view.out_dir / "cameras.json")
        )
    cam.pairs = _pairs(diag)
    entry = next((e for e in site.cameras if e.id == cid), None) if site else None
    if entry is None or site is None:
        return cam
    cam.entry = entry
    cam.start = start_camera(entry, cam.fit, str(cam.fit.get("method", view.method)))
    if entry.image is not None and site.path(entry.image).is_file():
        cam.image = site.path(entry.image)
    if entry.tracks is None:
        return cam
    from roadsync.io.tracks import read_camera_tracks

    try:
        tracks = read_camera_tracks(
            site.path(entry.tracks), fps=entry.fps, start_time=entry.start_time
        )
    except RoadsyncError as exc:
        view.notes.append(f"{cid}: camera tracks not read ({exc})")
        return cam
    if cam.calibrated is not None:
        cam.after = _localise(view, cam.calibrated, tracks)
    if cam.start is not None:
        cam.before = _localise(view, cam.start, tracks)
    cam.errors = _errors(view, cam, tracks)
    return cam


def _site_plane(site: Site | None, cameras: dict[str, Any]) -> TangentPlane:
    if site is not None:
        lat = [e.lat for e in site.cameras]
        lon = [e.lon for e in site.cameras]
    else:
        lat = [c["lat"] for c in cameras.values()]
        lon = [c["lon"] for c in cameras.values()]
    if not lat and site is not None and site.sensors:  # a site of radars/LiDARs only
        lat, lon = [e.lat for e in site.sensors], [e.lon for e in site.sensors]
    if not lat:
        raise InputError("no camera position to anchor the site frame", file="cameras.json")
    return TangentPlane(float(np.mean(lat)), float(np.mean(lon)))


def _reference(view: SiteView, site: Site) -> pd.DataFrame:
    from roadsync.sync.pipeline import load_reference

    ref = load_reference(site)
    en = view.site_en(ref["lat"].to_numpy(), ref["lon"].to_numpy())
    return pd.DataFrame(
        {
            "timestamp": ref["timestamp"].to_numpy(float),
            "track_id": ref["track_id"].astype(str).to_numpy(),
            "east_m": en[:, 0],
            "north_m": en[:, 1],
        }
    )


def load_site_view(
    out_dir: str | Path, site_path: str | Path | None = None, advance: Any = None
) -> SiteView:
    """Read cameras.json, metrics.json, diagnostics/ (and the site's inputs when the site
    file is known) and compute what the figures show. ``advance(label)`` is called after
    each step (for a progress bar)."""
    out = Path(out_dir)
    step = advance or (lambda label: None)
    metrics = _read_json(out / "metrics.json")
    cams_json = _read_json(out / "cameras.json")
    cameras = cams_json.get("cameras") or {}
    failed = cams_json.get("failed") or {}
    site_file = _find_site(out, metrics, site_path)
    outside = bool(metrics.get("allow_outside_paths"))  # as the sync that wrote it allowed
    site = load_site(site_file, allow_outside_paths=outside) if site_file else None
    view = SiteView(
        str(metrics.get("site") or cams_json.get("site") or "site"),
        str(metrics.get("method") or "roadsync"),
        out,
        _site_plane(site, cameras),
        metrics,
        [],
        site_file,
    )
    if site is None:
        view.notes.append(
            "the site file is unknown (pass --site SITE.yaml): trajectories, "
            "errors against distance and camera frames are not drawn"
        )
    else:
        view.reference = _reference(view, site)
    step("reference tracks")
    site_ids = [e.id for e in site.cameras] if site else []
    ids = list(dict.fromkeys([*site_ids, *(metrics.get("cameras") or {}), *cameras, *failed]))
    for k, cid in enumerate(ids):
        view.cameras.append(_camera_view(view, site, cid, k, cameras, failed))
        step(cid)
    return view


def camera_to_site(view: SiteView, camera: CalibratedCamera, en_local: FloatArray) -> FloatArray:
    """Site ENU (..., 2) of points in a camera's own ENU frame."""
    plane = TangentPlane(camera.lat, camera.lon)
    lat, lon = plane.geodetic(en_local[..., 0], en_local[..., 1])
    return view.site_en(lat, lon)


def fov_polygon(cam: PinholeCamera, far_m: float = FOV_FAR_M, n: int = 60) -> FloatArray:
    """The ground the camera sees within ``far_m`` of it, a closed polygon (k, 2) in the
    camera's ENU frame: image bottom edge, up both side edges, an arc at ``far_m``."""
    w, h = float(cam.width), float(cam.height)
    hz = float(np.nanmax(cam.horizon_row(np.array([0.0, w]))))
    top = max(0.0, hz + 2.0) if np.isfinite(hz) else 0.0
    if top >= h:
        return np.zeros((0, 2))
    rows = np.linspace(h, top, n)
    bottom = cam.ground_from_pixel(np.stack([np.linspace(0, w, n), np.full(n, h)], -1))[:, :2]
    right = cam.ground_from_pixel(np.stack([np.full(n, w), rows], -1))[:, :2]
    left = cam.ground_from_pixel(np.stack([np.zeros(n), rows], -1))[::-1, :2]
    pole = np.array([cam.east_m, cam.north_m])

    def near(p: FloatArray) -> FloatArray:
        d = np.hypot(*(p - pole).T)
        return p[np.isfinite(d) & (d <= far_m)]

    right, left = near(right), near(left)
    if len(right) == 0 or len(left) == 0:
        return np.zeros((0, 2))
    b_r = np.arctan2(*(right[-1] - pole))
    b_l = np.arctan2(*(left[0] - pole))
    span = (b_l - b_r) % (2 * np.pi)
    if span > np.pi:  # go the short way round
        span -= 2 * np.pi
    arc_b = b_r + np.linspace(0.0, span, n)
    arc = pole + far_m * np.stack([np.sin(arc_b), np.cos(arc_b)], -1)
    return np.concatenate([near(bottom), right, arc, left, near(bottom)[:1]])


def association_matrix(view: SiteView, cam: CameraView) -> dict[str, Any] | None:
    """The association cost matrix to show: the paper's window with the most pairs, or
    roadsync's trajectory costs recomputed with the calibrated camera (cheap)."""
    windows = cam.diagnostics.get("associations")
    if windows:
        best = max(windows, key=lambda w: len(w.get("pairs") or {}))
        t0, t1 = best.get("window", [float("nan")] * 2)
        matrix = np.array(
            [[np.inf if v is None else v for v in row] for row in best.get("matrix") or []], float
        )
        return {
            "matrix": matrix,
            "camera_ids": [str(c) for c in best["camera_ids"]],
            "reference_ids": [str(r) for r in best["reference_ids"]],
            "pairs": {str(k): str(v) for k, v in (best.get("pairs") or {}).items()},
            "unit": "cost k1|Δd| + k2|Δω|",
            "title": f"cost matrix of window {t0:.0f}-{t1:.0f} s (first common frame)\n"
            "(red circles: matched pairs)",
        }
    if view.reference is None or cam.after is None or not cam.pairs:
        return None
    from roadsync.sync.association import associate_trajectories

    gates = cam.fit.get("gates_m") or [6.0]
    gate = float(gates[-1])
    rows = cam.after[np.isfinite(cam.after["east_m"].to_numpy())]
    step = max(1, len(rows) // 20_000)
    assoc = associate_trajectories(rows.iloc[::step], view.reference, gate_m=gate)
    return {
        "matrix": assoc.matrix,
        "camera_ids": assoc.camera_ids,
        "reference_ids": assoc.reference_ids,
        "pairs": cam.pairs,
        "unit": "mean ground distance (m)",
        "title": f"trajectory costs with the calibrated camera, gate {gate:.1f} m\n"
        "(red circles: the fit's pairs)",
    }
