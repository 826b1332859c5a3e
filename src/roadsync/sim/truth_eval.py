"""Compare a synchronisation with the generator's ground truth.

Footprint-centre errors of localised detections (optionally only those in a time range,
e.g. later than the fitted window), the same localiser given the true camera (the
oracle: true pose, K, distortion and road plane), and the precision of the
camera-to-LiDAR association. False positives (vehicle_id -1) and degenerate rows are
never scored as vehicles: they are localised with the rest (as a user's file would be)
and left out of the errors; a pair whose camera track is a false positive is a wrong one.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import load_site
from roadsync.io.tracks import read_camera_tracks, validate_camera_tracks
from roadsync.localize import localize_tracks

__all__ = [
    "Truth",
    "association_precision",
    "camera_truth_rows",
    "localisation_errors",
    "localised_rows",
    "oracle_camera",
    "standing_cut_by_bottom",
]


class Truth:
    """The truth files of a generated site folder."""

    def __init__(self, site_dir: str | Path) -> None:
        self.dir = Path(site_dir)
        self.meta: dict[str, Any] = json.loads((self.dir / "truth" / "truth.json").read_text())
        self.vehicles = pd.read_parquet(self.dir / "truth" / "vehicles.parquet")
        self.lidar_ids = pd.read_csv(self.dir / "truth" / "lidar_ids.csv", dtype={"track_id": str})
        o = self.meta["origin"]
        self.plane = TangentPlane(o["lat"], o["lon"])

    def camera_ids(self, cam_id: str) -> pd.DataFrame:
        """timestamp, track_id, vehicle_id (-1: a false positive) and kind of every row of
        the camera's file, in its order (kind 'moving' for truth files without it)."""
        ids = pd.read_csv(
            self.dir / "truth" / f"{cam_id}_ids.csv", dtype={"track_id": str, "kind": str}
        )
        if "kind" not in ids.columns:
            ids["kind"] = "moving"
        return ids

    def vehicle_at(self, vehicle_id: np.ndarray, t_site: np.ndarray) -> np.ndarray:
        """True footprint centres (n, 2) in site ENU, interpolated in time."""
        out = np.full((len(t_site), 2), np.nan)
        v = self.vehicles
        for vid, g in v.groupby("vehicle_id"):
            sel = np.flatnonzero(vehicle_id == vid)
            if len(sel) == 0:
                continue
            t = g["timestamp"].to_numpy(float)
            tt = t_site[sel]
            ok = (tt >= t[0] - 1e-6) & (tt <= t[-1] + 1e-6)
            out[sel[ok], 0] = np.interp(tt[ok], t, g["east_m"].to_numpy(float))
            out[sel[ok], 1] = np.interp(tt[ok], t, g["north_m"].to_numpy(float))
        return out

    def state_at(self, vehicle_id: np.ndarray, t_site: np.ndarray) -> pd.DataFrame:
        """True heading_deg (unwrapped along each vehicle, interpolated, in [0, 360)),
        speed_mps, length_m, width_m, height_m and class of the given vehicles at the given
        site times, row by row (NaN / None outside a vehicle's time)."""
        n = len(t_site)
        num = ("heading_deg", "speed_mps", "length_m", "width_m", "height_m")
        out = {c: np.full(n, np.nan) for c in num}
        cls = np.full(n, None, dtype=object)
        for vid, g in self.vehicles.groupby("vehicle_id"):
            sel = np.flatnonzero(vehicle_id == vid)
            if len(sel) == 0:
                continue
            t = g["timestamp"].to_numpy(float)
            tt = t_site[sel]
            ok = (tt >= t[0] - 1e-6) & (tt <= t[-1] + 1e-6)
            for c in num:
                y = g[c].to_numpy(float)
                if c == "heading_deg":
                    y = np.degrees(np.unwrap(np.radians(y)))
                out[c][sel[ok]] = np.interp(tt[ok], t, y)
            cls[sel[ok]] = g["class"].iloc[0]
        out["heading_deg"] = out["heading_deg"] % 360.0
        return pd.DataFrame({**out, "class": cls})


def oracle_camera(truth: Truth, cam_id: str) -> CalibratedCamera:
    """The true camera as a calibration result (true pole position, clock offset)."""
    c = truth.meta["cameras"][cam_id]
    dist = tuple(float(x) for x in c.get("dist", ()))
    return CalibratedCamera(
        id=cam_id,
        lat=c["lat"],
        lon=c["lon"],
        width=c["width"],
        height=c["height"],
        height_m=c["height_m"],
        heading_deg=c["heading_deg"],
        pitch_deg=c["pitch_deg"],
        roll_deg=c["roll_deg"],
        focal_px=c["focal_px"],
        cx=c["cx"],
        cy=c["cy"],
        time_offset_s=c.get("clock_offset_s", 0.0),
        aspect=c.get("aspect", 1.0),
        dist=dist if any(dist) else (),
        road_slope_e=c.get("road_slope_e", 0.0),
        road_slope_n=c.get("road_slope_n", 0.0),
    )


def _camera_rows(truth: Truth, cam_id: str) -> pd.DataFrame:
    """The camera's rows that the contract's readers keep (a box of zero or negative size
    is dropped: before the readers drop such rows themselves, they would refuse the file),
    with their truth (vehicle_id, kind)."""
    site = load_site(truth.dir / "site.yaml")
    entry = next(c for c in site.cameras if c.id == cam_id)
    if entry.tracks is None:
        raise ValueError(f"camera {cam_id!r}: no tracks file in the site")
    path = site.path(entry.tracks)
    ids = truth.camera_ids(cam_id)
    if path.suffix.lower() == ".csv":
        raw = pd.read_csv(path, dtype={"track_id": str, "class": str})
        ok = ((raw["x2"] > raw["x1"]) & (raw["y2"] > raw["y1"])).to_numpy()
        tracks = validate_camera_tracks(raw[ok], str(path))
    else:
        tracks = read_camera_tracks(path, fps=entry.fps, start_time=entry.start_time)
    return tracks.merge(ids, on=["timestamp", "track_id"], how="inner")


def _without_box_offset(tracks: pd.DataFrame, true_c: dict[str, Any]) -> pd.DataFrame:
    """The boxes with the detector's per-edge offset (a share of the box's width or height
    plus pixels, see roadsync.sim.sensors.detector_boxes) taken out."""
    rel = np.asarray(true_c.get("box_offset_rel", [0.0] * 4), float)
    px = np.asarray(true_c.get("box_offset_px", [0.0] * 4), float)
    if not rel.any() and not px.any():
        return tracks
    out = tracks.copy()
    for lo, hi, a, b in (("x1", "x2", 0, 2), ("y1", "y2", 1, 3)):
        size = (out[hi] - out[lo] - px[a] - px[b]) / (1.0 + rel[a] + rel[b])
        out[lo] = out[lo] + rel[a] * size + px[a]
        out[hi] = out[hi] - rel[b] * size - px[b]
    return out


def camera_truth_rows(
    truth: Truth,
    cam_id: str,
    *,
    t_min: float | None = None,
    t_max: float | None = None,
    unbiased_boxes: bool = False,
) -> pd.DataFrame:
    """The camera's rows that the readers keep (site time in [t_min, t_max]), in the
    file's order, each beside its truth: the file's columns, vehicle_id, kind, site_t,
    true_east_m, true_north_m, true_heading_deg, true_speed_mps, true_length_m,
    true_width_m, true_height_m, true_class (NaN / None for a false positive) and
    distance_m (true footprint centre to the true pole). ``unbiased_boxes`` as in
    :func:`localisation_errors`."""
    out, t_site, true_c = _window_rows(truth, cam_id, t_min, t_max, unbiased_boxes)
    vid = out["vehicle_id"].to_numpy()
    true_en = truth.vehicle_at(vid, t_site)
    out["site_t"] = t_site
    out["true_east_m"], out["true_north_m"] = true_en[:, 0], true_en[:, 1]
    state = truth.state_at(vid, t_site)
    for c in state.columns:
        out[f"true_{c}"] = state[c].to_numpy()
    pole = np.array([true_c["east_m"], true_c["north_m"]])
    out["distance_m"] = np.hypot(*(true_en - pole).T)
    return out


def standing_cut_by_bottom(
    rows: pd.DataFrame, image_height: int, *, max_speed_mps: float = 0.1, margin_px: float = 0.5
) -> NDArray[np.bool_]:
    """Rows (of :func:`camera_truth_rows`) of a vehicle standing (true speed below
    ``max_speed_mps``) whose box touches the image's bottom edge (y2 within
    ``margin_px``: the detector's box is clipped there, the vehicle's lowest corner
    unseen)."""
    y2 = rows["y2"].to_numpy(float)
    speed = rows["true_speed_mps"].to_numpy(float)
    with np.errstate(invalid="ignore"):
        return (y2 >= image_height - margin_px) & (speed < max_speed_mps)


def localised_rows(
    truth: Truth,
    camera: CalibratedCamera,
    *,
    t_min: float | None = None,
    t_max: float | None = None,
    unbiased_boxes: bool = False,
    localize: Callable[[CalibratedCamera, pd.DataFrame], pd.DataFrame] | None = None,
    rows: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Every camera row of :func:`camera_truth_rows` localised (``localize(camera,
    tracks)``, by default ``localize_tracks``) and set beside its truth, in the file's
    order: the localiser's columns (timestamp on the site clock, track_id, lat, lon,
    east_m, north_m, flag and whatever else it returns), then vehicle_id, kind, the box
    (x1..y2), site_t, the true_* columns, distance_m, error_e_m, error_n_m, error_m (2D)
    and ``scored``: a row of a vehicle (no false positive or degenerate row) with a
    finite estimate and truth. ``rows``: the camera's :func:`camera_truth_rows` made
    before (to localise them several ways; then t_min, t_max and unbiased_boxes are
    those rows' own)."""
    if rows is None:
        rows = camera_truth_rows(
            truth, camera.id, t_min=t_min, t_max=t_max, unbiased_boxes=unbiased_boxes
        )
    truth_cols = {"vehicle_id", "kind", "site_t", "distance_m"}
    tracks = rows[[c for c in rows.columns if c not in truth_cols and not c.startswith("true_")]]
    loc = (localize or localize_tracks)(camera, tracks).reset_index(drop=True)
    est_en = truth.plane.enu(loc["lat"].to_numpy(), loc["lon"].to_numpy())
    true_en = rows[["true_east_m", "true_north_m"]].to_numpy(float)
    extra = ["vehicle_id", "kind", "x1", "y1", "x2", "y2", "site_t"]
    extra += [c for c in rows.columns if c.startswith("true_")] + ["distance_m"]
    out = pd.concat([loc, rows[[c for c in extra if c not in loc.columns]]], axis=1)
    err = est_en - true_en
    out["error_e_m"], out["error_n_m"] = err[:, 0], err[:, 1]
    out["error_m"] = np.hypot(err[:, 0], err[:, 1])
    ok = np.isfinite(est_en).all(axis=1) & np.isfinite(true_en).all(axis=1)
    vid = rows["vehicle_id"].to_numpy()
    out["scored"] = ok & (vid >= 0) & (rows["kind"] != "degenerate").to_numpy()
    return out


def _window_rows(
    truth: Truth,
    cam_id: str,
    t_min: float | None,
    t_max: float | None,
    unbiased_boxes: bool,
) -> tuple[pd.DataFrame, NDArray[np.float64], dict[str, Any]]:
    """The camera's rows with site time in [t_min, t_max] (the detector's bias taken out
    with ``unbiased_boxes``), their site times and the camera's truth."""
    tracks = _camera_rows(truth, cam_id)
    true_c = truth.meta["cameras"][cam_id]
    if unbiased_boxes:
        tracks = _without_box_offset(tracks, true_c)
    t_site = tracks["timestamp"].to_numpy(float) - true_c.get("clock_offset_s", 0.0)
    keep = np.ones(len(tracks), bool)
    if t_min is not None:
        keep &= t_site >= t_min
    if t_max is not None:
        keep &= t_site <= t_max
    return tracks[keep].reset_index(drop=True), t_site[keep], true_c


def localisation_errors(
    truth: Truth,
    camera: CalibratedCamera,
    *,
    t_min: float | None = None,
    t_max: float | None = None,
    max_dist_m: float | None = 60.0,
    unbiased_boxes: bool = False,
    smooth: bool = True,
) -> dict[str, float]:
    """RMSE, median and p90 (m) of footprint centres against truth, on the camera's rows
    with site time in [t_min, t_max] and true distance from the pole <= max_dist_m
    (localised by ``localize_tracks``, its tracks smoothed unless ``smooth`` is False).

    With ``unbiased_boxes`` the camera's detector bias (truth's box_offset_rel/px) is
    taken out of the boxes first: the localiser's own error, as with a perfect detector.
    """
    tracks, t_site, true_c = _window_rows(truth, camera.id, t_min, t_max, unbiased_boxes)
    true_en = truth.vehicle_at(tracks["vehicle_id"].to_numpy(), t_site)
    loc = localize_tracks(camera, tracks, smooth=smooth)
    est_en = truth.plane.enu(loc["lat"].to_numpy(), loc["lon"].to_numpy())
    pole = np.array([true_c["east_m"], true_c["north_m"]])
    dist = np.hypot(*(true_en - pole).T)
    ok = np.isfinite(est_en).all(axis=1) & np.isfinite(true_en).all(axis=1)
    ok &= (tracks["vehicle_id"].to_numpy() >= 0) & (tracks["kind"] != "degenerate").to_numpy()
    if max_dist_m is not None:
        ok &= dist <= max_dist_m
    err = np.hypot(*(est_en[ok] - true_en[ok]).T)
    if len(err) == 0:
        return {"rmse_m": float("nan"), "median_m": float("nan"), "p90_m": float("nan"), "n": 0}
    return {
        "rmse_m": float(np.sqrt(np.mean(err**2))),
        "median_m": float(np.median(err)),
        "p90_m": float(np.quantile(err, 0.9)),
        "n": len(err),
        "errors_m": err,
        "distance_m": dist[ok],
    }  # type: ignore[dict-item]


def association_precision(truth: Truth, cam_id: str, pairs: dict[str, str]) -> dict[str, float]:
    """Share of matched (camera track, LiDAR track) pairs that are the same vehicle (a
    camera track is the vehicle most of its rows are; one of a vehicle's fragments is that
    vehicle). A false positive's track is no vehicle: its pairs are wrong, and counted
    apart as ``false_positive_pairs``."""
    ids = truth.camera_ids(cam_id)
    ids = ids[ids["kind"] != "degenerate"]
    major = ids.groupby("track_id")["vehicle_id"].agg(lambda s: s.value_counts().index[0])
    lidar = dict(zip(truth.lidar_ids["track_id"], truth.lidar_ids["vehicle_id"], strict=True))
    good = false_pos = 0
    for c, r in pairs.items():
        vid = major.get(c)
        if vid is not None and vid < 0:
            false_pos += 1
        elif vid is not None and lidar.get(r.split(":")[-1]) == vid:
            good += 1
    return {
        "pairs": len(pairs),
        "correct": good,
        "false_positive_pairs": false_pos,
        "precision": good / len(pairs) if pairs else float("nan"),
    }
