"""Read an export back and check it against roadsync's own cameras.

Every rotation read back must be one (max |R^T R - I| and |det R - 1|), and the site's
points projected through the exported numbers (OpenCV's model: K, k1 k2 p1 p2 k3, R, t
from the map frame) must land where roadsync's camera puts them. The points: the
reference vehicles that the fit matched (``diagnostics/<camera>.json``'s ``pairs`` and
metrics.json's reference file): their footprint centres on the road plane and their
roofs, in the camera's own ENU frame (as roadsync places them: the tangent plane of the
camera's position), plus a grid of road points over the image; each is taken into the
map frame exactly (pymap3d; pyproj for UTM) and projected both ways: through the
exported numbers with ``cv2.projectPoints`` where OpenCV is installed (an implementation
independent of roadsync's; ``projector`` in the figures says which), and through
roadsync's camera. A GeoJSON export's headings are checked against the direction of
roadsync's optical axis (the rotation's third row), not against the number they were
written from.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pymap3d

from roadsync.errors import RoadsyncError
from roadsync.export.common import Readback, projector
from roadsync.export.frames import ExportSite
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera

__all__ = ["check_geojson", "check_readback", "site_points"]


def _grid(cam: CalibratedCamera, n: int = 12) -> np.ndarray:
    pin = cam.pinhole()
    u, v = np.meshgrid(np.linspace(0, cam.width, n), np.linspace(0, cam.height, n))
    g = pin.ground_from_pixel(np.stack([u.ravel(), v.ravel()], -1))
    c = pin.centre_enu
    far = np.hypot(g[:, 0] - c[0], g[:, 1] - c[1]) > 300.0
    return np.asarray(g[np.isfinite(g).all(axis=1) & ~far])


def matched_points(site: ExportSite, cam: CalibratedCamera, limit: int = 2000) -> np.ndarray:
    """The camera's matched reference vehicles (footprint centres and roofs) in its ENU
    frame; empty where the folder has no diagnostics or reference to read."""
    try:
        diag = json.loads((site.folder / "diagnostics" / f"{cam.id}.json").read_text())
        metrics = json.loads((site.folder / "metrics.json").read_text())
        inputs = metrics.get("inputs")
        if not inputs and metrics.get("site_file"):  # a run from Python: the site file's
            from roadsync.io.site import load_site

            inputs = {k: str(v) for k, v in load_site(metrics["site_file"]).input_paths().items()}
        ref_path = next(v for k, v in (inputs or {}).items() if k.startswith("reference"))
        from roadsync.io.tracks import read_reference_tracks

        ref = read_reference_tracks(ref_path)
    except (OSError, ValueError, StopIteration, RoadsyncError, AttributeError):
        return np.zeros((0, 3))
    ids = {str(v) for v in (diag.get("pairs") or {}).values()}
    rows = ref[ref["track_id"].astype(str).isin(ids)]
    if len(rows) > limit:
        rows = rows.iloc[np.linspace(0, len(rows) - 1, limit).astype(int)]
    en = TangentPlane(cam.lat, cam.lon).enu(rows["lat"].to_numpy(), rows["lon"].to_numpy())
    pin = cam.pinhole()
    z = pin.road_z(en[:, 0], en[:, 1])
    h = rows["height_m"].to_numpy(float) if "height_m" in rows else np.full(len(rows), 1.5)
    h = np.where(np.isfinite(h), h, 1.5)
    ground = np.stack([en[:, 0], en[:, 1], z], -1)
    roof = np.stack([en[:, 0], en[:, 1], z + h], -1)
    return np.concatenate([ground, roof])


def site_points(site: ExportSite, cam: CalibratedCamera) -> np.ndarray:
    """Matched points and a road grid, those roadsync projects into the image."""
    pts = np.concatenate([matched_points(site, cam), _grid(cam)])
    uv = cam.pinhole().project(pts)
    inside = (
        np.isfinite(uv).all(axis=1)
        & (uv[:, 0] >= 0)
        & (uv[:, 0] <= cam.width)
        & (uv[:, 1] >= 0)
        & (uv[:, 1] <= cam.height)
    )
    return np.asarray(pts[inside])


def rotation_errors(r: np.ndarray) -> tuple[float, float]:
    r = np.asarray(r, dtype=float)
    return float(np.abs(r.T @ r - np.eye(3)).max()), float(abs(np.linalg.det(r) - 1.0))


def check_readback(
    site: ExportSite, back: Readback, points: dict[str, np.ndarray] | None = None
) -> dict[str, Any]:
    """Per camera and overall: the rotation errors, the matched points used and the
    largest reprojection difference (px) against roadsync; every exported camera must
    come back."""
    out: dict[str, Any] = {"cameras": {}, "sensors": {}, "projector": projector()}
    missing = sorted(set(site.cameras) - set(back.cameras))
    if missing:
        raise RoadsyncError(f"the export lacks cameras {missing}")
    for cid, cam in site.cameras.items():
        ex = back.cameras[cid]
        pts = points[cid] if points and cid in points else site_points(site, cam)
        pin = cam.pinhole()
        mine = pin.project(pts)
        theirs = ex.project(site.local_to_map(cam.lat, cam.lon, pts))
        ortho, det = rotation_errors(ex.R)
        diff = np.abs(theirs - mine).max(axis=1) if len(pts) else np.zeros(0)
        road = np.abs(pts[:, 2] - pin.road_z(pts[:, 0], pts[:, 1])) < 1e-6
        out["cameras"][cid] = {
            "points": len(pts),
            "max_RtR_minus_I": ortho,
            "det_error": det,
            "max_reprojection_px": float(diff.max()) if len(pts) else None,
            # on the road (footprints, the grid) and above it (roofs): UTM keeps heights
            "max_reprojection_road_px": float(diff[road].max()) if road.any() else None,
            "max_reprojection_above_road_px": float(diff[~road].max()) if (~road).any() else None,
            "size_ok": (ex.width, ex.height) == (cam.width, cam.height),
        }
    for sid, s in site.sensors.items():
        if sid in back.sensors:
            r, t = back.sensors[sid]
            pose = site.sensor_pose(s)
            ortho, det = rotation_errors(r)
            out["sensors"][sid] = {
                "max_RtR_minus_I": ortho,
                "det_error": det,
                "max_pose_difference": float(
                    max(np.abs(r - pose.R).max(), np.abs(t - pose.t).max())
                ),
            }
    cams = list(out["cameras"].values()) + list(out["sensors"].values())
    reproj = [
        c["max_reprojection_px"]
        for c in out["cameras"].values()
        if c["max_reprojection_px"] is not None
    ]
    out["max_RtR_minus_I"] = max(c["max_RtR_minus_I"] for c in cams)
    out["max_det_error"] = max(c["det_error"] for c in cams)
    out["max_reprojection_px"] = max(reproj) if reproj else None
    for key in ("max_reprojection_road_px", "max_reprojection_above_road_px"):
        part = [c[key] for c in out["cameras"].values() if c[key] is not None]
        out[key] = max(part) if part else None
    return out


def check_geojson(site: ExportSite, back: dict[str, Any]) -> dict[str, Any]:
    """Camera positions (degrees) and footprint vertices (each uncut one projected back
    through roadsync's camera onto its border pixel) of a GeoJSON export."""
    pos, reproj, head = 0.0, 0.0, 0.0
    for cid, cam in site.cameras.items():
        lon, lat, heading = back["cameras"][cid]
        pos = max(pos, abs(lon - cam.lon), abs(lat - cam.lat))
        axis = cam.pinhole().R[2]  # the optical axis in the camera's ENU frame
        if math.hypot(axis[0], axis[1]) > 1e-6:  # not a camera looking straight down
            bearing = math.degrees(math.atan2(axis[0], axis[1]))
            head = max(head, abs((heading - bearing + 180.0) % 360.0 - 180.0))
        ring, uv, cut = back["footprints"][cid]
        keep = ~cut.astype(bool)
        e, n, u = pymap3d.geodetic2enu(
            ring[keep, 1], ring[keep, 0], ring[keep, 2], cam.lat, cam.lon, site.alt_m
        )
        px = cam.pinhole().project(np.stack([e, n, u], -1))
        if keep.any():
            reproj = max(reproj, float(np.abs(px - uv[keep]).max()))
    return {
        "max_position_deg": pos,
        "max_heading_deg": head,
        "max_footprint_reprojection_px": reproj,
    }
