"""The exported frames: every camera and sensor as a rigid pose in one map frame.

``roadsync sync`` writes each camera in its own ENU frame (anchored at the camera's
``lat``/``lon`` on the road surface, see ``cameras.json``). An export puts every camera
(and every sensor of an optional ``sensors.json``) into ONE map frame:

- ``enu``: a WGS84-anchored east-north-up frame at ``origin`` (default: the mean of the
  cameras' positions) and ``alt_m``; the camera's own ENU frame goes into it exactly
  (pymap3d through ECEF: a rigid transform, no approximation);
- ``utm``: the UTM zone of the origin's longitude (pyproj, EPSG:326zz / 327zz, heights
  ellipsoidal). UTM is a conformal map projection, not a rigid frame: the camera's
  position goes through pyproj exactly, its height above its anchor is scaled by the
  grid's point scale factor k (as the grid scales the road) and its rotation turns by
  the grid convergence at the camera; road points then project as in the camera's own
  frame but for the earth's curvature over the view, points above the road keep
  (k - 1) x their height: reported by the round trip (``roundtrip.py``), not hidden.

Every camera's anchor is at ``alt_m`` (the contract's cameras.json has no altitude: the
road surface under the camera is the datum; give the site's ellipsoidal road height with
``--alt-m`` where it matters, e.g. to place the cameras in a UTM/ellipsoidal map).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

from roadsync import __version__
from roadsync.errors import InputError, RoadsyncError, read_text_file
from roadsync.io.cameras_json import CalibratedCamera, read_cameras_file

__all__ = [
    "ExportSite",
    "MapFrame",
    "Pose",
    "SensorPose",
    "load_export_site",
    "utm_zone",
]

FloatArray = NDArray[np.float64]


def utm_zone(lat_deg: float, lon_deg: float) -> tuple[int, bool]:
    """(zone number, northern hemisphere) of a WGS84 position (standard 6-degree zones;
    Norway's and Svalbard's exceptions included, as the UTM standard has them)."""
    zone = int((lon_deg + 180.0) // 6.0) % 60 + 1
    if 56.0 <= lat_deg < 64.0 and 3.0 <= lon_deg < 12.0:
        zone = 32
    if 72.0 <= lat_deg < 84.0 and lon_deg >= 0.0:
        for z, lo, hi in ((31, 0.0, 9.0), (33, 9.0, 21.0), (35, 21.0, 33.0), (37, 33.0, 42.0)):
            if lo <= lon_deg < hi:
                zone = z
    return zone, lat_deg >= 0.0


def _transformer(epsg: int) -> Any:
    try:
        from pyproj import Transformer
    except ImportError:  # pragma: no cover - pyproj is in the [export] and [test] extras
        raise RoadsyncError(
            "a UTM frame needs pyproj: pip install 'roadsync[export]' (or use --frame enu)"
        ) from None
    return Transformer.from_crs("EPSG:4979", f"EPSG:{epsg}", always_xy=True)


@dataclass(frozen=True)
class MapFrame:
    """The one frame every pose is exported in: ``kind`` ``enu`` (anchored at
    ``lat0``/``lon0``/``alt0``) or ``utm`` (the zone of ``lon0``; ``alt0`` unused)."""

    kind: str
    lat0: float
    lon0: float
    alt0: float = 0.0
    _proj: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in ("enu", "utm"):
            raise RoadsyncError(f"--frame: expected enu or utm, got {self.kind!r}")
        if self.kind == "utm":
            object.__setattr__(self, "_proj", _transformer(self.epsg))

    @property
    def zone(self) -> tuple[int, bool]:
        return utm_zone(self.lat0, self.lon0)

    @property
    def epsg(self) -> int:
        number, north = self.zone
        return (32600 if north else 32700) + number

    @property
    def name(self) -> str:
        """The frame's id in the exports (OpenLABEL coordinate system, ROS frame_id)."""
        if self.kind == "utm":
            number, north = self.zone
            return f"utm_{number}{'N' if north else 'S'}"
        return "map_enu"

    def describe(self) -> dict[str, Any]:
        """The frame's georeference, written beside every export."""
        if self.kind == "utm":
            number, north = self.zone
            return {
                "kind": "utm",
                "epsg": self.epsg,
                "zone": number,
                "hemisphere": "N" if north else "S",
                "datum": "WGS84",
                "heights": "ellipsoidal metres",
            }
        return {
            "kind": "enu",
            "datum": "WGS84",
            "lat": self.lat0,
            "lon": self.lon0,
            "alt_m": self.alt0,
            "axes": "x east, y north, z up (metres)",
        }

    def factors(self, lat: float, lon: float) -> dict[str, float]:
        """UTM only: the projection's point scale factor and meridian convergence (the
        angle from true to grid north, degrees) at a WGS84 position (pyproj's
        ``Proj.get_factors``), what no rigid pose in the grid can hold over a view."""
        if self.kind != "utm":
            return {}
        from pyproj import Proj

        f = Proj(f"EPSG:{self.epsg}").get_factors(lon, lat)
        return {
            "point_scale_factor": float(f.meridional_scale),
            "meridian_convergence_deg": float(f.meridian_convergence),
        }

    def from_geodetic(self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike) -> FloatArray:
        """Map coordinates (..., 3) of WGS84 points."""
        if self.kind == "utm":
            e, n, h = self._proj.transform(
                np.asarray(lon, dtype=float), np.asarray(lat, dtype=float), np.asarray(alt, float)
            )
            return np.stack(np.broadcast_arrays(e, n, h), axis=-1).astype(float)
        e, n, u = pymap3d.geodetic2enu(
            np.asarray(lat, dtype=float),
            np.asarray(lon, dtype=float),
            np.asarray(alt, dtype=float),
            self.lat0,
            self.lon0,
            self.alt0,
        )
        return np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(float)

    def from_local(self, points_enu: ArrayLike, lat: float, lon: float, alt: float) -> FloatArray:
        """Map coordinates (..., 3) of points in the ENU frame anchored at lat/lon/alt."""
        p = np.asarray(points_enu, dtype=float)
        if self.kind == "enu":  # through ECEF, closed form both ways (no geodetic step)
            x, y, z = pymap3d.enu2ecef(p[..., 0], p[..., 1], p[..., 2], lat, lon, alt)
            e, n, u = pymap3d.ecef2enu(x, y, z, self.lat0, self.lon0, self.alt0)
            return np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(float)
        la, lo, h = pymap3d.enu2geodetic(p[..., 0], p[..., 1], p[..., 2], lat, lon, alt)
        return self.from_geodetic(la, lo, h)

    def rotation_from_local(self, lat: float, lon: float, alt: float) -> FloatArray:
        """Rotation (3 x 3) of vectors of the ENU frame at lat/lon/alt into this frame:
        exact for ``enu`` (both frames are rigid in ECEF); for ``utm`` the grid
        convergence at that point (the rotation part of pyproj's Jacobian there)."""
        if self.kind == "enu":
            return _ecef_to_enu(self.lat0, self.lon0) @ _ecef_to_enu(lat, lon).T
        h = 1.0
        pts = np.array([[h, 0.0, 0.0], [-h, 0.0, 0.0], [0.0, h, 0.0], [0.0, -h, 0.0]])
        m = self.from_local(pts, lat, lon, alt)
        de = (m[0] - m[1]) / (2 * h)  # image of east
        theta = math.atan2(de[1], de[0])
        c, s = math.cos(theta), math.sin(theta)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ecef_to_enu(lat: float, lon: float) -> FloatArray:
    la, lo = math.radians(lat), math.radians(lon)
    return np.array(
        [
            [-math.sin(lo), math.cos(lo), 0.0],
            [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)],
            [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)],
        ]
    )


@dataclass(frozen=True)
class Pose:
    """A sensor in the map frame: ``R`` and ``t`` take map points into the sensor's frame
    (x_sensor = R x_map + t, OpenCV's extrinsics for a camera); ``centre`` is the sensor's
    position in the map frame."""

    R: FloatArray
    t: FloatArray

    @property
    def centre(self) -> FloatArray:
        return np.asarray(-self.R.T @ self.t, dtype=float)

    def matrix_to_sensor(self) -> FloatArray:
        """4 x 4: map -> sensor."""
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = self.R, self.t
        return m

    def matrix_wrt_parent(self) -> FloatArray:
        """4 x 4: the sensor's pose in the map (sensor -> map), OpenLABEL's and tf's."""
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = self.R.T, self.centre
        return m


@dataclass(frozen=True)
class SensorPose:
    """A sensor of ``sensors.json`` (``R_enu_to_sensor``, ``t_enu_to_sensor`` in the ENU
    frame anchored at its ``lat``/``lon``)."""

    id: str
    kind: str
    lat: float
    lon: float
    R_enu: FloatArray
    t_enu: FloatArray
    entry: dict[str, Any]


@dataclass(frozen=True)
class ExportSite:
    """A sync output folder read for exporting: cameras, sensors, the map frame."""

    folder: Path
    site: str
    cameras: dict[str, CalibratedCamera]
    sensors: dict[str, SensorPose]
    frame: MapFrame
    alt_m: float

    def camera_pose(self, cam: CalibratedCamera) -> Pose:
        """The camera's map -> camera transform (exact for ``enu``)."""
        pin = cam.pinhole()
        return self._pose(pin.R, pin.centre_enu, cam.lat, cam.lon)

    def sensor_pose(self, s: SensorPose) -> Pose:
        centre = -s.R_enu.T @ s.t_enu
        return self._pose(s.R_enu, centre, s.lat, s.lon)

    def _pose(self, r_enu: FloatArray, centre_enu: FloatArray, lat: float, lon: float) -> Pose:
        q = self.frame.rotation_from_local(lat, lon, self.alt_m)
        centre = self.frame.from_local(centre_enu, lat, lon, self.alt_m)
        if self.frame.kind == "utm":
            # the grid draws the road k times its size (the point scale factor) and keeps
            # heights: seen from a pose in the grid, the road would look k times wider
            # than the pole is tall. The sensor's height above its anchor (the road) is
            # scaled by k too, so that about the road the grid is the ENU frame scaled
            # (which no projection sees): road points project as roadsync projects them
            # (what is left is the earth's curvature and the change of k and of the
            # convergence over the view); the height is off by (k - 1) x the height,
            # millimetres (``georeference`` gives k at each sensor)
            k = self.frame.factors(lat, lon)["point_scale_factor"]
            anchor = self.frame.from_local(np.zeros(3), lat, lon, self.alt_m)
            centre = centre.copy()
            centre[2] = anchor[2] + k * (centre[2] - anchor[2])
        r = r_enu @ q.T
        r = _orthonormal(r)
        return Pose(R=r, t=-r @ centre)

    def local_to_map(self, cam_lat: float, cam_lon: float, points: ArrayLike) -> FloatArray:
        """Map coordinates of points in a camera's (or sensor's) own ENU frame."""
        return self.frame.from_local(points, cam_lat, cam_lon, self.alt_m)


def _orthonormal(r: FloatArray) -> FloatArray:
    """The nearest rotation (SVD): a product of rotations stays one to 1e-15."""
    u, _, vt = np.linalg.svd(r)
    out = u @ vt
    if np.linalg.det(out) < 0:  # pragma: no cover - a product of rotations
        u[:, -1] *= -1
        out = u @ vt
    return np.asarray(out, dtype=float)


def _matrix(v: Any, shape: tuple[int, ...], file: str, sid: str, key: str) -> FloatArray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.size != int(np.prod(shape)) or not np.isfinite(a).all():
        raise InputError(
            f"sensor {sid!r}: expected {' x '.join(map(str, shape))} finite numbers, got {v!r}",
            file=file,
            column=key,
        )
    return a.reshape(shape)


def read_sensors_json(path: Path) -> dict[str, SensorPose]:
    """``sensors.json`` (the contract's: per sensor lat, lon, heading_deg, time_offset_s,
    R_enu_to_sensor, t_enu_to_sensor, fit), the sensors under ``sensors`` (or at the top
    level); a failed one (no R) is left out."""
    file = str(path)
    try:
        data = json.loads(read_text_file(file, "sensors file"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", file=file, row=exc.lineno) from None
    if not isinstance(data, dict):
        raise InputError("expected an object of sensors", file=file)
    sensors = data.get("sensors", data)
    if not isinstance(sensors, dict):
        raise InputError("expected an object of sensor id -> sensor", file=file, column="sensors")
    out: dict[str, SensorPose] = {}
    for sid, d in sensors.items():
        if not isinstance(d, dict) or sid in ("roadsync", "site"):
            continue
        if d.get("R_enu_to_sensor") is None:
            continue  # a sensor that was not synchronised has no pose
        for key in ("lat", "lon"):
            v = d.get(key)
            lim = 90.0 if key == "lat" else 180.0
            if not isinstance(v, int | float) or isinstance(v, bool) or not abs(v) <= lim:
                raise InputError(
                    f"sensor {sid!r}: expected a number in [-{lim:g}, {lim:g}], got {v!r}",
                    file=file,
                    column=key,
                )
        r = _matrix(d.get("R_enu_to_sensor"), (3, 3), file, sid, "R_enu_to_sensor")
        if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
            raise InputError(
                f"sensor {sid!r}: R_enu_to_sensor is not a rotation",
                file=file,
                column="R_enu_to_sensor",
            )
        t = _matrix(d.get("t_enu_to_sensor"), (3,), file, sid, "t_enu_to_sensor")
        out[str(sid)] = SensorPose(
            str(sid),
            str(d.get("kind", "sensor")),
            float(d["lat"]),
            float(d["lon"]),
            _orthonormal(r),
            t,
            dict(d),
        )
    return out


def load_export_site(
    folder: str | Path,
    frame: str = "enu",
    origin: tuple[float, float] | None = None,
    alt_m: float = 0.0,
) -> ExportSite:
    """Read ``DIR/cameras.json`` (and ``DIR/sensors.json`` if there) for an export in
    ``frame`` (``enu`` at ``origin``, default the cameras' mean position, or ``utm``)."""
    d = Path(folder)
    path = d / "cameras.json" if d.is_dir() else d
    if d.is_dir() and not path.exists():
        raise InputError("no cameras.json in the folder (a roadsync sync output?)", file=str(path))
    cams_file = read_cameras_file(path)
    cameras = cams_file.cameras
    sensors_path = path.parent / "sensors.json"
    sensors = read_sensors_json(sensors_path) if sensors_path.exists() else {}
    if not cameras and not sensors:
        raise InputError("no synchronised camera or sensor to export", file=str(path))
    if origin is None:
        lats = [c.lat for c in cameras.values()] + [s.lat for s in sensors.values()]
        lons = [c.lon for c in cameras.values()] + [s.lon for s in sensors.values()]
        origin = (float(np.mean(lats)), float(np.mean(lons)))
    lat0, lon0 = origin
    if not (-90.0 <= lat0 <= 90.0 and -180.0 <= lon0 <= 180.0):
        raise RoadsyncError(
            f"--origin: expected lat in [-90, 90], lon in [-180, 180], got {origin}"
        )
    return ExportSite(
        folder=path.parent,
        site=cams_file.site,
        cameras=cameras,
        sensors=sensors,
        frame=MapFrame(frame, lat0, lon0, alt_m),
        alt_m=alt_m,
    )


def georeference(site: ExportSite) -> dict[str, Any]:
    """The map frame's georeference; for UTM also the projection's point scale factor
    and meridian convergence at each camera and sensor (``at``)."""
    geo = site.frame.describe()
    if site.frame.kind == "utm":
        at = {cid: site.frame.factors(c.lat, c.lon) for cid, c in site.cameras.items()}
        at.update({sid: site.frame.factors(s.lat, s.lon) for sid, s in site.sensors.items()})
        geo["at"] = at
    return geo


def header(site: ExportSite, fmt: str) -> dict[str, Any]:
    """What every export says about where it comes from."""
    return {
        "exported_by": f"roadsync {__version__}",
        "format": fmt,
        "site": site.site,
        "frame": site.frame.name,
        "georeference": georeference(site),
    }
