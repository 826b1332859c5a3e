"""What every importer shares: a dataset's frame placed on WGS84, its labelled boxes as
reference tracks, its calibration as a camera (the truth) and camera tracks, and the site
folder written in the data contract.

A dataset labels vehicles in a Cartesian frame of its own (a LiDAR's, a "virtual LiDAR",
a site base frame); :class:`Georef` places that frame: through UTM (pyproj) where the
dataset publishes the frame's UTM position, or as an ENU frame at a given
``lat, lon, heading`` (pymap3d). Everything in the site is then WGS84, as the contract has
it; the truth (``truth/cameras.json``, the contract's cameras.json format) is the
dataset's calibration taken through the same georeference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pymap3d
import yaml
from numpy.typing import NDArray
from scipy.linalg import rq
from scipy.spatial.transform import Rotation

from roadsync.errors import InputError, RoadsyncError
from roadsync.export.common import write_folder
from roadsync.geometry.camera import angles_from_rotation
from roadsync.io.cameras_json import CalibratedCamera, write_cameras_json
from roadsync.io.tracks import REFERENCE_COLUMNS, REFERENCE_OPTIONAL

__all__ = [
    "CameraTruth",
    "Georef",
    "Labels",
    "boxes_from_cuboids",
    "camera_from_projection",
    "cuboid_corners",
    "parse_origin",
    "reference_rows",
    "write_site",
]

FloatArray = NDArray[np.float64]

# the classes of the datasets that are vehicles, as the contract's class names
VEHICLE_CLASSES = {
    "car": "car",
    "van": "van",
    "truck": "truck",
    "bus": "bus",
    "trailer": "trailer",
    "motorcycle": "motorcycle",
    "motorcyclist": "motorcycle",
    "emergency_vehicle": "car",
    "other_vehicle": "car",
}


@dataclass(frozen=True)
class Georef:
    """Places a dataset's frame on WGS84. ``kind`` ``utm``: a frame point (x, y, z) is at
    UTM (E0, N0) + A (x, y) (``A``: the frame's axes in grid east/north), height
    ``alt0 + z``; ``kind`` ``enu``: the frame is an ENU frame at ``lat0``/``lon0``/``alt0``
    turned so that its x axis points to ``heading_deg`` (clockwise from north)."""

    kind: str
    lat0: float = 0.0
    lon0: float = 0.0
    alt0: float = 0.0
    heading_deg: float = 90.0
    epsg: int = 0
    e0: float = 0.0
    n0: float = 0.0
    axes: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 1.0)
    _proj: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind == "utm":
            try:
                from pyproj import Transformer
            except ImportError:  # pragma: no cover - in the [export] and [test] extras
                raise RoadsyncError("a UTM georeference needs pyproj: roadsync[export]") from None

            object.__setattr__(
                self,
                "_proj",
                Transformer.from_crs(f"EPSG:{self.epsg}", "EPSG:4979", always_xy=True),
            )

    def describe(self) -> dict[str, Any]:
        if self.kind == "utm":
            return {
                "kind": "utm",
                "epsg": self.epsg,
                "E0": self.e0,
                "N0": self.n0,
                "axes_east_north": list(self.axes),
                "alt0_m": self.alt0,
            }
        return {
            "kind": "enu",
            "lat": self.lat0,
            "lon": self.lon0,
            "alt_m": self.alt0,
            "x_axis_heading_deg": self.heading_deg,
        }

    def geodetic(self, xyz: FloatArray) -> FloatArray:
        """(lat, lon, alt) (..., 3) of frame points (..., 3)."""
        p = np.asarray(xyz, dtype=float)
        a = self.axes
        if self.kind == "utm":
            e = self.e0 + a[0] * p[..., 0] + a[1] * p[..., 1]
            n = self.n0 + a[2] * p[..., 0] + a[3] * p[..., 1]
            lon, lat, _ = self._proj.transform(e, n, np.zeros_like(e))
            return np.stack(np.broadcast_arrays(lat, lon, self.alt0 + p[..., 2]), -1)
        h = math.radians(self.heading_deg)
        # x axis at heading h: (east, north) = x (sin h, cos h) + y (-cos h, sin h)
        east = p[..., 0] * math.sin(h) - p[..., 1] * math.cos(h)
        north = p[..., 0] * math.cos(h) + p[..., 1] * math.sin(h)
        lat, lon, alt = pymap3d.enu2geodetic(
            east, north, p[..., 2], self.lat0, self.lon0, self.alt0
        )
        return np.stack(np.broadcast_arrays(lat, lon, alt), -1)

    def to_enu_rotation(self, xyz: FloatArray) -> FloatArray:
        """Rotation (3 x 3) of frame vectors into the ENU frame at the point ``xyz``
        (the nearest rotation to the map's Jacobian there: UTM's scale taken out)."""
        p = np.asarray(xyz, dtype=float).reshape(3)
        pts = np.vstack([p, p + np.eye(3)])
        geo = self.geodetic(pts)
        e, n, u = pymap3d.geodetic2enu(geo[1:, 0], geo[1:, 1], geo[1:, 2], *geo[0])
        jac = np.stack([e, n, u], 0)  # columns: images of the frame's axes
        uu, _, vt = np.linalg.svd(jac)
        return np.asarray(uu @ vt, dtype=float)


def parse_origin(text: str | None) -> tuple[float, float, float] | None:
    """``--origin LAT,LON[,HEADING]`` (HEADING: the frame's x axis, clockwise from north,
    default 90: x east, y north)."""
    if not text:
        return None
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (2, 3) or not (-90 <= vals[0] <= 90 and -180 <= vals[1] <= 180):
        raise RoadsyncError(f"--origin: expected LAT,LON[,HEADING], got {text!r}")
    return vals[0], vals[1], vals[2] if len(vals) == 3 else 90.0


@dataclass
class Labels:
    """Labelled 3D boxes of a dataset in its frame: one row per object per frame with
    ``timestamp``, ``track_id``, ``x``, ``y``, ``z`` (the box's centre), ``qx``, ``qy``,
    ``qz``, ``qw`` (its orientation: x along its length), ``length_m``, ``width_m``,
    ``height_m``, ``class``."""

    rows: pd.DataFrame

    COLUMNS = ("timestamp", "track_id", "x", "y", "z", "qx", "qy", "qz", "qw",
               "length_m", "width_m", "height_m", "class")  # fmt: skip

    @classmethod
    def from_records(cls, records: list[Any]) -> Labels:
        """Labels from rows (dicts or tuples) of :attr:`COLUMNS`."""
        return cls(pd.DataFrame(records, columns=list(cls.COLUMNS)))


def cuboid_corners(rows: pd.DataFrame) -> FloatArray:
    """The 8 corners (n, 8, 3) of each labelled box, in the labels' frame."""
    rot = Rotation.from_quat(rows[["qx", "qy", "qz", "qw"]].to_numpy(float))
    half = 0.5 * rows[["length_m", "width_m", "height_m"]].to_numpy(float)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    local = signs[None, :, :] * half[:, None, :]
    m = rot.as_matrix()  # (n, 3, 3)
    return np.asarray(
        np.einsum("nij,nkj->nki", m, local) + rows[["x", "y", "z"]].to_numpy(float)[:, None, :]
    )


def reference_rows(labels: Labels, to_frame: FloatArray, georef: Georef) -> pd.DataFrame:
    """The contract's reference tracks of the labels: footprint centres (the box's centre
    less half its height along its own up axis) in WGS84, with ``alt_m``, heading of travel
    (the box's long axis, turned round where the track moves the other way), speed,
    size, class. ``to_frame``: 4 x 4 from the labels' frame into the georeferenced one."""
    r = labels.rows.reset_index(drop=True)
    if r.empty:
        # the contract's reference columns (io.tracks), with every optional one written
        return pd.DataFrame(columns=[*REFERENCE_COLUMNS, *REFERENCE_OPTIONAL[:3], "class", "alt_m"])
    rot = Rotation.from_quat(r[["qx", "qy", "qz", "qw"]].to_numpy(float)).as_matrix()
    up = rot[:, :, 2]
    centre = r[["x", "y", "z"]].to_numpy(float) - 0.5 * r["height_m"].to_numpy(float)[:, None] * up
    m = np.asarray(to_frame, dtype=float)
    foot = centre @ m[:3, :3].T + m[:3, 3]
    axis = rot[:, :, 0] @ m[:3, :3].T
    geo = georef.geodetic(foot)
    q0 = georef.to_enu_rotation(foot.mean(axis=0))  # the site spans far less than a degree
    axis_enu = axis @ q0.T
    heading = np.degrees(np.arctan2(axis_enu[:, 0], axis_enu[:, 1])) % 360.0
    out = pd.DataFrame(
        {
            "timestamp": r["timestamp"].to_numpy(float),
            "track_id": r["track_id"].astype(str).to_numpy(),
            "lat": geo[:, 0],
            "lon": geo[:, 1],
            "heading_deg": heading,
            "speed_mps": 0.0,
            "length_m": r["length_m"].to_numpy(float),
            "width_m": r["width_m"].to_numpy(float),
            "height_m": r["height_m"].to_numpy(float),
            "class": r["class"].to_numpy(),
            "alt_m": geo[:, 2],
        }
    )
    enu = foot @ q0.T
    out["_e"], out["_n"] = enu[:, 0], enu[:, 1]
    out = out.sort_values(["track_id", "timestamp"], kind="stable").reset_index(drop=True)
    for _, g in out.groupby("track_id", sort=False):
        if len(g) < 2:
            continue
        t = g["timestamp"].to_numpy(float)
        if np.any(np.diff(t) <= 0):
            continue
        ve = np.gradient(g["_e"].to_numpy(float), t)
        vn = np.gradient(g["_n"].to_numpy(float), t)
        speed = np.hypot(ve, vn)
        travel = np.degrees(np.arctan2(ve, vn))
        h = g["heading_deg"].to_numpy(float)
        flip = (speed > 1.0) & (np.cos(np.radians(travel - h)) < 0.0)
        out.loc[g.index, "heading_deg"] = np.where(flip, (h + 180.0) % 360.0, h)
        out.loc[g.index, "speed_mps"] = np.minimum(speed, 119.0)
    return out.drop(columns=["_e", "_n"])


def split_projection(p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """K (K[2, 2] = 1, positive diagonal), R (a rotation), t of a 3 x 4 projection matrix
    P = s K [R | t] with s > 0 (points in front of the camera have positive depth)."""
    m = np.asarray(p, dtype=float)
    if m.shape != (3, 4) or not np.isfinite(m).all():
        raise ValueError(f"expected a finite 3 x 4 projection matrix, got shape {m.shape}")
    k, r = rq(m[:, :3])
    sign = np.diag(np.sign(np.diag(k)))
    k, r = k @ sign, sign @ r
    if np.linalg.det(r) < 0:
        r, k = -r, -k
    if k[2, 2] < 0:  # s K with a negative s: the same map as -P
        return split_projection(-m)
    t = np.linalg.solve(k, m[:, 3])
    return k / k[2, 2], r, t


@dataclass(frozen=True)
class CameraTruth:
    """A dataset camera: id, image size, K, its projection ``P`` from the labels' frame and
    R, t (labels' frame -> camera, OpenCV)."""

    id: str
    width: int
    height: int
    K: FloatArray
    R: FloatArray
    t: FloatArray
    P: FloatArray


def camera_from_projection(cid: str, width: int, height: int, p: FloatArray) -> CameraTruth:
    k, r, t = split_projection(p)
    return CameraTruth(cid, int(width), int(height), k, r, t, np.asarray(p, dtype=float))


def _hidden_share(
    t: FloatArray, depth: FloatArray, boxes: FloatArray, width: int, height: int, cell: int = 4
) -> FloatArray:
    """Per box, the share of its (clipped) rectangle that nearer boxes of the same moment
    cover (a mask of ``cell``-pixel cells, the boxes drawn nearest first)."""
    out = np.zeros(len(t))
    shape = (height // cell + 1, width // cell + 1)
    cells = np.floor(boxes / cell).astype(int)
    for ts in np.unique(t):
        idx = np.flatnonzero(t == ts)
        mask = np.zeros(shape, dtype=bool)
        for i in idx[np.argsort(depth[idx], kind="stable")]:
            a, b, c, d = cells[i]
            region = mask[b : d + 1, a : c + 1]
            out[i] = float(region.mean()) if region.size else 1.0
            region[...] = True
    return out


def boxes_from_cuboids(
    cam: CameraTruth, labels: Labels, min_visible: float = 0.3, max_hidden: float = 0.8
) -> pd.DataFrame:
    """The contract's camera tracks of labelled 3D boxes projected through the dataset's
    own projection: each box the bounding rectangle of its 8 projected corners, clipped to
    the image; kept where every corner is in front of the camera (depth > 0.5 m), at
    least ``min_visible`` of the rectangle's area is in the image and at most
    ``max_hidden`` of it is covered by the boxes of nearer vehicles at the same moment
    (occlusion by the boxes' rectangles, nearest first; 1 keeps every box)."""
    r = labels.rows.reset_index(drop=True)
    cols = ["timestamp", "track_id", "x1", "y1", "x2", "y2", "score", "class"]
    if r.empty:
        return pd.DataFrame(columns=cols)
    corners = cuboid_corners(r)
    h = np.concatenate([corners, np.ones((*corners.shape[:2], 1))], axis=-1) @ cam.P.T
    depth = (corners @ cam.R.T + cam.t)[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h[..., :2] / h[..., 2:3]
    front = (depth > 0.5).all(axis=1)
    x1, y1 = uv[..., 0].min(axis=1), uv[..., 1].min(axis=1)
    x2, y2 = uv[..., 0].max(axis=1), uv[..., 1].max(axis=1)
    cx1, cy1 = np.clip(x1, 0, cam.width), np.clip(y1, 0, cam.height)
    cx2, cy2 = np.clip(x2, 0, cam.width), np.clip(y2, 0, cam.height)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = ((cx2 - cx1) * (cy2 - cy1)) / ((x2 - x1) * (y2 - y1))
    keep = front & (share >= min_visible) & (cx2 - cx1 >= 2) & (cy2 - cy1 >= 2)
    if max_hidden < 1.0 and keep.any():
        k = np.flatnonzero(keep)
        hidden = _hidden_share(
            r["timestamp"].to_numpy(float)[k],
            depth[k].mean(axis=1),
            np.stack([cx1[k], cy1[k], cx2[k], cy2[k]], -1),
            cam.width,
            cam.height,
        )
        keep[k[hidden > max_hidden]] = False
    out = pd.DataFrame(
        {
            "timestamp": r["timestamp"].to_numpy(float),
            "track_id": r["track_id"].astype(str),
            "x1": cx1,
            "y1": cy1,
            "x2": cx2,
            "y2": cy2,
            "score": 1.0,
            "class": r["class"],
        }
    )[keep]
    return out.sort_values(["timestamp", "track_id"], kind="stable").reset_index(drop=True)


def _plane(points: FloatArray) -> tuple[float, float, float]:
    """z = a x + b y + c through points (robust: soft-L1 least squares, scipy)."""
    from scipy.optimize import least_squares

    p = np.asarray(points, dtype=float)
    a = np.column_stack([p[:, 0], p[:, 1], np.ones(len(p))])
    x0, *_ = np.linalg.lstsq(a, p[:, 2], rcond=None)
    if len(p) < 10:
        return float(x0[0]), float(x0[1]), float(x0[2])
    fit = least_squares(lambda x: a @ x - p[:, 2], x0, loss="soft_l1", f_scale=0.2)
    return float(fit.x[0]), float(fit.x[1]), float(fit.x[2])


def truth_camera(
    cam: CameraTruth, to_frame: FloatArray, georef: Georef, footprints: FloatArray
) -> CalibratedCamera:
    """The dataset's camera in the contract's terms: position (the ground point under its
    centre), height above the road there, heading, pitch, roll against the level, K, the
    road plane (fitted to the labels' footprints, in the camera's ENU frame)."""
    m = np.asarray(to_frame, dtype=float)
    centre_l = -cam.R.T @ cam.t
    centre = m[:3, :3] @ centre_l + m[:3, 3]
    r_frame_to_cam = cam.R @ m[:3, :3].T
    q = georef.to_enu_rotation(centre)
    r_enu = r_frame_to_cam @ q.T
    heading, pitch, roll = angles_from_rotation(r_enu)
    if len(footprints) >= 3:
        a, b, c = _plane(footprints)
        z_road = a * centre[0] + b * centre[1] + c
        n_enu = q @ np.array([-a, -b, 1.0])
        slope_e, slope_n = -n_enu[0] / n_enu[2], -n_enu[1] / n_enu[2]
    else:
        z_road, slope_e, slope_n = (
            float(np.median(footprints[:, 2])) if len(footprints) else 0.0,
            0.0,
            0.0,
        )
    ground = np.array([centre[0], centre[1], z_road])
    lat, lon, _ = georef.geodetic(ground)
    fx, fy = float(cam.K[0, 0]), float(cam.K[1, 1])
    return CalibratedCamera(
        id=cam.id,
        lat=float(lat),
        lon=float(lon),
        width=cam.width,
        height=cam.height,
        height_m=float(centre[2] - z_road),
        heading_deg=heading,
        pitch_deg=pitch,
        roll_deg=roll,
        focal_px=math.sqrt(fx * fy),
        cx=float(cam.K[0, 2]),
        cy=float(cam.K[1, 2]),
        aspect=fx / fy,
        road_slope_e=float(np.clip(slope_e, -0.5, 0.5)),
        road_slope_n=float(np.clip(slope_n, -0.5, 0.5)),
        fit={
            "status": "ok",
            "source": "dataset calibration (truth)",
            "skew_px": float(cam.K[0, 1]),
            "road_alt_m": float(z_road),
        },
    )


def write_site(
    out: str | Path,
    name: str,
    reference: pd.DataFrame,
    cameras: list[tuple[CameraTruth, pd.DataFrame, CalibratedCamera]],
    intrinsics: bool,
    source: dict[str, Any],
    initial: str = "none",
) -> Path:
    """The site folder: ``site.yaml``, ``lidar-1.csv``, ``<camera>.csv`` per camera,
    ``truth/cameras.json`` (the dataset's calibration), ``import.json`` (where it came
    from); built aside and put in place at once."""
    import json

    if reference.empty:
        raise InputError(
            "the labels hold no vehicle to use as reference", file=str(source.get("labels"))
        )
    site: dict[str, Any] = {
        "name": name,
        "reference": [{"id": "lidar-1", "tracks": "lidar-1.csv"}],
        "cameras": [],
    }
    for cam, _, truth in cameras:
        entry: dict[str, Any] = {
            "id": cam.id,
            "lat": truth.lat,
            "lon": truth.lon,
            "width": cam.width,
            "height": cam.height,
            "tracks": f"{cam.id}.csv",
        }
        if initial == "rounded":  # as an installer knows them: the truth, rounded
            entry["initial"] = {
                "height_m": round(truth.height_m * 2.0) / 2.0,
                "pitch_deg": float(round(truth.pitch_deg / 2.0) * 2.0),
                "heading_deg": float(round(truth.heading_deg / 5.0) * 5.0) % 360.0,
            }
        elif initial != "none":
            raise RoadsyncError(f"--initial: expected none or rounded, got {initial!r}")
        if intrinsics:
            entry["intrinsics"] = {
                "fx": float(cam.K[0, 0]),
                "fy": float(cam.K[1, 1]),
                "cx": float(cam.K[0, 2]),
                "cy": float(cam.K[1, 2]),
            }
            if truth.dist:
                entry["intrinsics"]["dist"] = [float(x) for x in truth.dist]
        site["cameras"].append(entry)

    def fill(folder: Path) -> None:
        (folder / "site.yaml").write_text(yaml.safe_dump(site, sort_keys=False), encoding="utf-8")
        reference.to_csv(folder / "lidar-1.csv", index=False, float_format="%.9f")
        for cam, boxes, _ in cameras:
            boxes.to_csv(folder / f"{cam.id}.csv", index=False, float_format="%.6f")
        (folder / "truth").mkdir()
        write_cameras_json(
            folder / "truth" / "cameras.json", name, {cam.id: truth for cam, _, truth in cameras}
        )
        (folder / "import.json").write_text(json.dumps(source, indent=2) + "\n", encoding="utf-8")

    return write_folder(out, fill)
