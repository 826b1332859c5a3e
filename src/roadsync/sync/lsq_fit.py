"""Robust least squares of one camera against reference 3D boxes (roadsync's solver).

Like is compared with like: each matched reference box (footprint centre, heading, size,
moved by the clock offset along its velocity) is projected through the camera and its
2D bounding box is compared with the detected one, edge by edge (edges that touch the
image border are left out: they are clipped). scipy's bounded ``least_squares`` with a
soft-L1 (or Huber) loss; the parameter vector is packed and unpacked in one place only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roadsync.geometry.camera import PinholeCamera, rotation_enu_to_cam

__all__ = ["BoxData", "FitSpace", "LsqFit", "box_residuals", "fit_camera", "project_boxes"]

FloatArray = NDArray[np.float64]

NAMES = (
    "focal_px",
    "pitch_deg",
    "roll_deg",
    "height_m",
    "heading_deg",
    "east_m",
    "north_m",
    "time_offset_s",
)


@dataclass(frozen=True)
class FitSpace:
    """Which parameters are free, their bounds, and the fixed image geometry."""

    width: int
    height: int
    free: tuple[bool, ...]  # one flag per NAMES entry
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def pack(self, cam: PinholeCamera, time_offset_s: float) -> FloatArray:
        """The free parameters of a camera, in NAMES order."""
        return self.pack_all(cam, time_offset_s)[np.array(self.free)]

    def full(self, x: FloatArray, base: PinholeCamera, base_offset_s: float) -> FloatArray:
        out = self.pack_all(base, base_offset_s)
        out[np.array(self.free)] = x
        return out

    @staticmethod
    def pack_all(cam: PinholeCamera, time_offset_s: float) -> FloatArray:
        return np.array(
            [
                cam.focal_px,
                cam.pitch_deg,
                cam.roll_deg,
                cam.height_m,
                cam.heading_deg,
                cam.east_m,
                cam.north_m,
                time_offset_s,
            ]
        )

    def unpack(
        self, x: FloatArray, base: PinholeCamera, base_offset_s: float
    ) -> tuple[PinholeCamera, float]:
        v = self.full(x, base, base_offset_s)
        cam = PinholeCamera(
            width=self.width,
            height=self.height,
            focal_px=float(v[0]),
            pitch_deg=float(v[1]),
            roll_deg=float(v[2]),
            height_m=float(v[3]),
            heading_deg=float(v[4]),
            east_m=float(v[5]),
            north_m=float(v[6]),
            cx=base.cx,
            cy=base.cy,
        )
        return cam, float(v[7])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        m = np.array(self.free)
        return np.array(self.lower)[m], np.array(self.upper)[m]


@dataclass(frozen=True)
class BoxData:
    """Matched samples: the detected box and the reference state at camera time."""

    boxes_px: FloatArray  # (n, 4) x1 y1 x2 y2
    centre_en: FloatArray  # (n, 2) reference footprint centre at offset 0
    velocity_en: FloatArray  # (n, 2) m/s
    heading_deg: FloatArray  # (n,)
    size_m: FloatArray  # (n, 3) length, width, height
    edge_ok: NDArray[np.bool_]  # (n, 4) edges not clipped by the image border
    track: NDArray  # (n,) camera track id
    sigma_px: FloatArray  # (n,) expected pixel noise of each box (detector and reference)

    def __len__(self) -> int:
        return len(self.boxes_px)


_CORNERS = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (0, 1)])


def _corners_rel(
    cam: PinholeCamera, centre_en: FloatArray, heading_deg: FloatArray, size_m: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """East, north, up (n, 8 each) of the box corners relative to the optical centre."""
    psi = np.radians(heading_deg)[:, None]
    s, c = np.sin(psi), np.cos(psi)
    lx = _CORNERS[:, 0][None, :] * size_m[:, 0:1]  # (n, 8)
    wy = _CORNERS[:, 1][None, :] * size_m[:, 1:2]
    e = (centre_en[:, 0:1] - cam.east_m) + lx * s + wy * c
    n = (centre_en[:, 1:2] - cam.north_m) + lx * c - wy * s
    up = _CORNERS[:, 2][None, :] * size_m[:, 2:3] - cam.height_m
    return e, n, up


def _boxes_and_jacobian(
    cam: PinholeCamera,
    centre_en: FloatArray,
    heading_deg: FloatArray,
    size_m: FloatArray,
    velocity_en: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray | None]:
    """2D boxes (n, 4) and, with ``velocity_en``, their Jacobian (n, 4, 8) over NAMES.

    The bounding box edges are the extreme projected corners, so each edge's derivative
    is that corner's: rotations through the 3x3 derivative of R, translations and the
    clock offset (the box moves by -velocity per second) through R, the focal length
    through the projection.
    """
    e, n, up = _corners_rel(cam, centre_en, heading_deg, size_m)
    r = rotation_enu_to_cam(cam.heading_deg, cam.pitch_deg, cam.roll_deg)
    xc = r[0, 0] * e + r[0, 1] * n + r[0, 2] * up
    yc = r[1, 0] * e + r[1, 1] * n + r[1, 2] * up
    zc = r[2, 0] * e + r[2, 1] * n + r[2, 2] * up
    zc = np.where(zc > 0.5, zc, np.nan)
    f = cam.focal_px
    u = f * xc / zc + cam.cx
    v = f * yc / zc + cam.cy
    with np.errstate(invalid="ignore"):
        sel = np.stack(
            [
                np.nanargmin(np.nan_to_num(u, nan=np.inf), axis=1),
                np.nanargmin(np.nan_to_num(v, nan=np.inf), axis=1),
                np.nanargmax(np.nan_to_num(u, nan=-np.inf), axis=1),
                np.nanargmax(np.nan_to_num(v, nan=-np.inf), axis=1),
            ],
            axis=1,
        )
    boxes = np.stack([u.min(axis=1), v.min(axis=1), u.max(axis=1), v.max(axis=1)], axis=1)
    if velocity_en is None:
        return boxes, None
    take = lambda a: np.take_along_axis(a, sel, axis=1)  # noqa: E731
    es, ns, us, xs, ys, zs = (take(a) for a in (e, n, up, xc, yc, zc))
    is_u = np.array([True, False, True, False])[None, :]
    a_sel = np.where(is_u, xs, ys)
    jac = np.zeros((*boxes.shape, len(NAMES)))
    jac[:, :, 0] = a_sel / zs

    def edge(dx: FloatArray, dy: FloatArray, dz: FloatArray) -> FloatArray:
        return f * (np.where(is_u, dx, dy) * zs - a_sel * dz) / (zs * zs)

    h = 1e-4  # degrees, for the 3x3 rotation derivative
    for k, name in ((1, "pitch_deg"), (2, "roll_deg"), (4, "heading_deg")):
        angles = {
            "heading_deg": cam.heading_deg,
            "pitch_deg": cam.pitch_deg,
            "roll_deg": cam.roll_deg,
        }
        hi = dict(angles, **{name: angles[name] + h})
        lo = dict(angles, **{name: angles[name] - h})
        dr = (
            rotation_enu_to_cam(hi["heading_deg"], hi["pitch_deg"], hi["roll_deg"])
            - rotation_enu_to_cam(lo["heading_deg"], lo["pitch_deg"], lo["roll_deg"])
        ) / (2 * h)
        jac[:, :, k] = edge(
            dr[0, 0] * es + dr[0, 1] * ns + dr[0, 2] * us,
            dr[1, 0] * es + dr[1, 1] * ns + dr[1, 2] * us,
            dr[2, 0] * es + dr[2, 1] * ns + dr[2, 2] * us,
        )
    for k, col in ((3, 2), (5, 0), (6, 1)):  # height, east, north move the centre
        jac[:, :, k] = edge(-r[0, col], -r[1, col], -r[2, col])
    ve, vn = -velocity_en[:, 0:1], -velocity_en[:, 1:2]
    jac[:, :, 7] = edge(
        r[0, 0] * ve + r[0, 1] * vn, r[1, 0] * ve + r[1, 1] * vn, r[2, 0] * ve + r[2, 1] * vn
    )
    return boxes, jac


def project_boxes(
    cam: PinholeCamera, centre_en: FloatArray, heading_deg: FloatArray, size_m: FloatArray
) -> FloatArray:
    """2D bounding boxes (n, 4: x1 y1 x2 y2) of 3D vehicle boxes standing on the road."""
    return _boxes_and_jacobian(
        cam,
        np.asarray(centre_en, float).reshape(-1, 2),
        np.asarray(heading_deg, float).reshape(-1),
        np.asarray(size_m, float).reshape(-1, 3),
    )[0]


def box_residuals(cam: PinholeCamera, time_offset_s: float, data: BoxData) -> FloatArray:
    """Predicted minus detected box edges (n, 4) in pixels; NaN for clipped edges."""
    centre = data.centre_en - data.velocity_en * time_offset_s
    pred = project_boxes(cam, centre, data.heading_deg, data.size_m)
    res = pred - data.boxes_px
    return np.where(data.edge_ok, res, np.nan)


EDGE_WEIGHTS = np.array([1.0, 0.5, 1.0, 1.0])  # the top edge depends on the box height


@dataclass(frozen=True)
class LsqFit:
    camera: PinholeCamera
    time_offset_s: float
    cost: float
    rms_px: float
    nfev: int
    success: bool
    covariance: FloatArray  # over the free parameters
    jacobian_rank: int
    residuals_px: FloatArray  # (n, 4)
    residuals_sigma: FloatArray  # (n, 4), divided by the expected noise of each box
    free_names: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]


def fit_camera(
    data: BoxData,
    start: PinholeCamera,
    start_offset_s: float,
    space: FitSpace,
    *,
    loss: str = "soft_l1",
    f_scale: float = 2.0,
    max_nfev: int = 200,
) -> LsqFit:
    """Solve for the free parameters from ``start``."""
    lo, hi = space.bounds()
    x0 = np.clip(space.pack(start, start_offset_s), lo + 1e-9, hi - 1e-9)
    # residuals in units of each box's expected noise, so that near and far boxes, short
    # and long lenses weigh alike and ``f_scale`` is in sigmas
    w = EDGE_WEIGHTS[None, :] / data.sigma_px[:, None]

    free = np.array(space.free)
    mask = data.edge_ok

    def model(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        cam, dt = space.unpack(x, start, start_offset_s)
        centre = data.centre_en - data.velocity_en * dt
        boxes, jac = _boxes_and_jacobian(
            cam, centre, data.heading_deg, data.size_m, data.velocity_en
        )
        assert jac is not None
        return boxes, jac

    def fun(x: FloatArray) -> FloatArray:
        cam, dt = space.unpack(x, start, start_offset_s)
        r = box_residuals(cam, dt, data) * w
        return np.nan_to_num(r[mask], nan=50.0)

    def jac(x: FloatArray) -> FloatArray:
        _, j = model(x)
        j = j[:, :, free] * w[:, :, None]
        j = j[mask]
        return np.nan_to_num(j, nan=0.0, posinf=0.0, neginf=0.0)

    sol = least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lo, hi),
        loss=loss,
        f_scale=f_scale,
        x_scale="jac",
        max_nfev=max_nfev,
        method="trf",
    )
    cam, dt = space.unpack(sol.x, start, start_offset_s)
    res = box_residuals(cam, dt, data)
    r = res[data.edge_ok]
    jac_sol = np.asarray(sol.jac)
    rank = int(np.linalg.matrix_rank(jac_sol))
    # robust scale (MAD) of the weighted residuals, covariance = s^2 (J^T J)^-1
    rw = (res * w)[data.edge_ok]
    rw = rw[np.isfinite(rw)]
    s = 1.4826 * float(np.median(np.abs(rw - np.median(rw)))) if len(rw) else float("nan")
    jtj = jac_sol.T @ jac_sol
    try:
        cov = np.linalg.inv(jtj) * s * s
    except np.linalg.LinAlgError:
        cov = np.full(jtj.shape, np.inf)
    names = tuple(n for n, f in zip(NAMES, space.free, strict=True) if f)
    bounds = {n: (float(a), float(b)) for n, a, b in zip(names, lo, hi, strict=True)}
    return LsqFit(
        cam,
        dt,
        float(sol.cost),
        float(np.sqrt(np.mean(r * r))) if len(r) else np.nan,
        int(sol.nfev),
        bool(sol.success),
        cov,
        rank,
        res,
        res / data.sigma_px[:, None],
        names,
        bounds,
    )
