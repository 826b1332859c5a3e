"""Robust least squares of one camera against reference 3D boxes (roadsync's solver).

Like is compared with like: each matched reference box (footprint centre, heading, size,
moved by the clock offset along its velocity) is projected through the camera and its
2D bounding box is compared with the detected one, edge by edge (edges that touch the
image border are left out: they are clipped). scipy's bounded ``least_squares`` with a
soft-L1 (or Huber) loss; the parameter vector is packed and unpacked in one place only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roadsync.geometry.camera import PinholeCamera, headings_in_frame, rotation_enu_to_cam
from roadsync.geometry.distortion import check_coefficients, radius_limit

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
    "aspect",
    "cx",
    "cy",
    "bias_left",
    "bias_top",
    "bias_right",
    "bias_bottom",
    "k1",
    "k2",
)
# the detector's systematic box offset against the projected 3D box: each edge moved
# outwards by this share of the box's width (left, right) or height (top, bottom)
BIAS_NAMES = NAMES[11:15]
LENS_NAMES = NAMES[15:]  # OpenCV's radial distortion k1, k2
NO_BIAS = (0.0, 0.0, 0.0, 0.0)
_WIDE = {
    "aspect": (0.5, 2.0),
    "cx": (-1e5, 1e5),
    "cy": (-1e5, 1e5),
    **dict.fromkeys(BIAS_NAMES, (-0.5, 0.5)),
    "k1": (-1e3, 1e3),
    "k2": (-1e6, 1e6),
}


@dataclass(frozen=True)
class FitSpace:
    """Which parameters are free, their bounds and priors, and the fixed image geometry.

    One entry per NAMES item (tuples of the first 8 are padded: aspect, cx, cy fixed).
    ``prior_mean`` / ``prior_sd``: a Gaussian prior (the installer's value and tolerance)
    on a free parameter, NaN for none; it enters the solve as the residual
    (x - mean) / sd, outside the robust loss (maximum a posteriori).
    """

    width: int
    height: int
    free: tuple[bool, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    prior_mean: tuple[float, ...] = ()
    prior_sd: tuple[float, ...] = ()
    # (name, name, sd): two parameters held alike, the residual (x_a - x_b) / sd
    pair_priors: tuple[tuple[str, str, float], ...] = ()

    def __post_init__(self) -> None:
        n = len(NAMES)
        pad = NAMES[len(self.free) :]
        object.__setattr__(self, "free", tuple(self.free) + (False,) * len(pad))
        lo = tuple(self.lower) + tuple(_WIDE[k][0] for k in NAMES[len(self.lower) :])
        hi = tuple(self.upper) + tuple(_WIDE[k][1] for k in NAMES[len(self.upper) :])
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        nan = (float("nan"),)
        object.__setattr__(
            self, "prior_mean", tuple(self.prior_mean) + nan * (n - len(self.prior_mean))
        )
        object.__setattr__(self, "prior_sd", tuple(self.prior_sd) + nan * (n - len(self.prior_sd)))
        if not all(len(x) == n for x in (self.free, self.lower, self.upper)):
            raise ValueError(f"FitSpace: expected {n} entries per tuple (NAMES)")

    @property
    def free_names(self) -> tuple[str, ...]:
        return tuple(k for k, f in zip(NAMES, self.free, strict=True) if f)

    def pack(
        self, cam: PinholeCamera, time_offset_s: float, bias: tuple[float, ...] = NO_BIAS
    ) -> FloatArray:
        """The free parameters of a camera, in NAMES order (the heading unwrapped to the
        turn of its window: 359 deg is -1 deg in a window of -25 .. 35)."""
        values = self.pack_all(cam, time_offset_s, bias)
        centre = 0.5 * (self.lower[4] + self.upper[4])
        if np.isfinite(centre):
            values[4] = centre + (values[4] - centre + 180.0) % 360.0 - 180.0
        return values[np.array(self.free)]

    def full(
        self,
        x: FloatArray,
        base: PinholeCamera,
        base_offset_s: float,
        base_bias: tuple[float, ...] = NO_BIAS,
    ) -> FloatArray:
        out = self.pack_all(base, base_offset_s, base_bias)
        out[np.array(self.free)] = x
        return out

    @staticmethod
    def pack_all(
        cam: PinholeCamera, time_offset_s: float, bias: tuple[float, ...] = NO_BIAS
    ) -> FloatArray:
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
                cam.aspect,
                float(cam.cx if cam.cx is not None else cam.width / 2.0),
                float(cam.cy if cam.cy is not None else cam.height / 2.0),
                *bias,
                cam.dist[0] if cam.dist else 0.0,
                cam.dist[1] if cam.dist else 0.0,
            ]
        )

    def unpack_bias(
        self, x: FloatArray, base_bias: tuple[float, ...] = NO_BIAS
    ) -> tuple[float, float, float, float]:
        """The detector box bias of a parameter vector (the base's where not free)."""
        m = np.array(self.free)
        v = np.array(base_bias, dtype=float)
        k = np.flatnonzero(m[11:15])
        v[k] = x[np.cumsum(m)[11 + k] - 1]
        return float(v[0]), float(v[1]), float(v[2]), float(v[3])

    def unpack(
        self, x: FloatArray, base: PinholeCamera, base_offset_s: float
    ) -> tuple[PinholeCamera, float]:
        v = self.full(x, base, base_offset_s)
        cam = replace(
            base,
            width=self.width,
            height=self.height,
            focal_px=float(v[0]),
            pitch_deg=float(v[1]),
            roll_deg=float(v[2]),
            height_m=float(v[3]),
            heading_deg=float(v[4]),
            east_m=float(v[5]),
            north_m=float(v[6]),
            aspect=float(v[8]),
            cx=float(v[9]),
            cy=float(v[10]),
            dist=_with_radial(base.dist, float(v[15]), float(v[16])),
        )
        return cam, float(v[7])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        m = np.array(self.free)
        return np.array(self.lower)[m], np.array(self.upper)[m]

    def priors(self) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
        """Indices into the free vector, means and sds of the parameters with a prior."""
        m = np.array(self.free)
        mean = np.array(self.prior_mean, dtype=float)[m]
        sd = np.array(self.prior_sd, dtype=float)[m]
        k = np.flatnonzero(np.isfinite(mean) & np.isfinite(sd) & (sd > 0))
        return k, mean[k], sd[k]

    def _pairs(self) -> list[tuple[int, int, float]]:
        names = self.free_names
        return [
            (names.index(a), names.index(b), sd)
            for a, b, sd in self.pair_priors
            if a in names and b in names and sd > 0
        ]

    def prior_residuals(self, x: FloatArray) -> FloatArray:
        k, mean, sd = self.priors()
        d = x[k] - mean
        heading = np.array(self.free_names)[k] == "heading_deg"
        d = np.where(heading, (d + 180.0) % 360.0 - 180.0, d)
        pairs = [(x[i] - x[j]) / s for i, j, s in self._pairs()]
        return np.concatenate([d / sd, np.asarray(pairs, dtype=float)])

    def prior_jacobian(self, n_free: int) -> FloatArray:
        """The rows of ``prior_residuals`` by the free parameters (constant)."""
        k, _, sd = self.priors()
        pairs = self._pairs()
        jac = np.zeros((len(k) + len(pairs), n_free))
        jac[np.arange(len(k)), k] = 1.0 / sd
        for row, (i, j, s) in enumerate(pairs, start=len(k)):
            jac[row, i], jac[row, j] = 1.0 / s, -1.0 / s
        return jac


def _with_radial(dist: tuple[float, ...], k1: float, k2: float) -> tuple[float, ...]:
    """``dist`` with its k1, k2 replaced (p1, p2, k3 kept); () for no lens at all."""
    rest = tuple(dist[2:5]) if len(dist) >= 4 else (0.0, 0.0, 0.0)
    out = (k1, k2, *rest)
    return out if any(out) else ()


@dataclass(frozen=True)
class BoxData:
    """Matched samples: the detected box and the reference state at camera time.

    Boxes are in ideal pixels (the lens distortion, if any, taken out); ``ground_z_m``
    is the road height under each vehicle in the camera's frame (from the reference's
    ``alt_m``), or None for the camera's road plane.
    """

    boxes_px: FloatArray  # (n, 4) x1 y1 x2 y2
    centre_en: FloatArray  # (n, 2) reference footprint centre at offset 0
    velocity_en: FloatArray  # (n, 2) m/s
    heading_deg: FloatArray  # (n,)
    size_m: FloatArray  # (n, 3) length, width, height
    edge_ok: NDArray[np.bool_]  # (n, 4) edges not clipped by the image border
    track: NDArray  # (n,) camera track id
    sigma_px: FloatArray  # (n,) expected pixel noise of each box (detector and reference)
    ground_z_m: FloatArray | None = None

    def __len__(self) -> int:
        return len(self.boxes_px)


_CORNERS = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (0, 1)])


def _corners_rel(
    cam: PinholeCamera,
    centre_en: FloatArray,
    heading_deg: FloatArray,
    size_m: FloatArray,
    ground_z_m: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """East, north, up (n, 8 each) of the box corners relative to the optical centre."""
    psi = np.radians(heading_deg)[:, None]
    s, c = np.sin(psi), np.cos(psi)
    lx = _CORNERS[:, 0][None, :] * size_m[:, 0:1]  # (n, 8)
    wy = _CORNERS[:, 1][None, :] * size_m[:, 1:2]
    e = (centre_en[:, 0:1] - cam.east_m) + lx * s + wy * c
    n = (centre_en[:, 1:2] - cam.north_m) + lx * c - wy * s
    up = _CORNERS[:, 2][None, :] * size_m[:, 2:3] - cam.height_m
    if ground_z_m is not None:
        up = up + np.asarray(ground_z_m, dtype=float)[:, None]
    return e, n, up


def _boxes_and_jacobian(
    cam: PinholeCamera,
    centre_en: FloatArray,
    heading_deg: FloatArray,
    size_m: FloatArray,
    velocity_en: FloatArray | None = None,
    ground_z_m: FloatArray | None = None,
    bias: tuple[float, ...] = NO_BIAS,
) -> tuple[FloatArray, FloatArray | None]:
    """As ``_projected``, then as the detector draws the box (``bias``, see BIAS_NAMES),
    with the bias's own derivatives in the last four columns."""
    boxes, jac = _projected(cam, centre_en, heading_deg, size_m, velocity_en, ground_z_m)
    if not any(bias) and jac is None:
        return boxes, None
    b = np.asarray(bias, dtype=float)
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    # x1' = x1 - bl w, y1' = y1 - bt h, x2' = x2 + br w, y2' = y2 + bb h
    mix = np.array(
        [
            [1 + b[0], 0, -b[0], 0],
            [0, 1 + b[1], 0, -b[1]],
            [-b[2], 0, 1 + b[2], 0],
            [0, -b[3], 0, 1 + b[3]],
        ]
    )
    out = boxes @ mix.T
    if jac is None:
        return out, None
    jac = np.einsum("ij,njk->nik", mix, jac)
    jac[:, 0, 11], jac[:, 1, 12], jac[:, 2, 13], jac[:, 3, 14] = -w, -h, w, h
    return out, jac


def _projected(
    cam: PinholeCamera,
    centre_en: FloatArray,
    heading_deg: FloatArray,
    size_m: FloatArray,
    velocity_en: FloatArray | None = None,
    ground_z_m: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray | None]:
    """2D boxes (n, 4) through the camera's lens (the bounding box of the distorted
    corners; ideal pixels without one) and, with ``velocity_en``, their Jacobian
    (n, 4, 17) over NAMES (the bias columns zero), for a camera over a level road (a tilted road's
    camera is solved in the road plane's own frame, see ``PinholeCamera.road_frame``);
    ``ground_z_m``: the road's height under each vehicle above that plane.

    The bounding box edges are the extreme projected corners, so each edge's derivative
    is that corner's: rotations through the 3x3 derivative of R, translations and the
    clock offset (the box moves by -velocity per second) through R, the focal length,
    the pixel aspect and the principal point through the projection.
    """
    e, n, up = _corners_rel(cam, centre_en, heading_deg, size_m, ground_z_m)
    r = rotation_enu_to_cam(cam.heading_deg, cam.pitch_deg, cam.roll_deg)
    xc = r[0, 0] * e + r[0, 1] * n + r[0, 2] * up
    yc = r[1, 0] * e + r[1, 1] * n + r[1, 2] * up
    zc = r[2, 0] * e + r[2, 1] * n + r[2, 2] * up
    zc = np.where(zc > 0.5, zc, np.nan)
    fx, fy = cam.fx, cam.fy
    cx, cy = cam.principal_point
    xn, yn = xc / zc, yc / zc
    lens = bool(cam.dist)
    if lens:
        k1, k2, p1, p2, k3 = check_coefficients(cam.dist)
        r2 = xn * xn + yn * yn
        # beyond the radius where the polynomial turns back the model is no lens
        far = r2 > radius_limit(cam.dist) ** 2
        xn, yn = np.where(far, np.nan, xn), np.where(far, np.nan, yn)
        r2 = np.where(far, np.nan, r2)
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = xn * rad + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
        yd = yn * rad + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
    else:
        xd, yd = xn, yn
    u = fx * xd + cx
    v = fy * yd + cy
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
    f_edge = np.where(is_u, fx, fy)
    jac = np.zeros((*boxes.shape, len(NAMES)))
    if lens:
        xns, yns = xs / zs, ys / zs
        r2s = xns * xns + yns * yns
        rad_s = 1.0 + r2s * (k1 + r2s * (k2 + r2s * k3))
        drad = k1 + r2s * (2.0 * k2 + 3.0 * k3 * r2s)
        d_xx = rad_s + 2.0 * xns * xns * drad + 2.0 * p1 * yns + 6.0 * p2 * xns
        d_xy = 2.0 * xns * yns * drad + 2.0 * p1 * xns + 2.0 * p2 * yns
        d_yy = rad_s + 2.0 * yns * yns * drad + 6.0 * p1 * yns + 2.0 * p2 * xns
        # each edge's coordinate through the lens, and its derivative by (xn, yn)
        d_sel = np.where(is_u, take(xd), take(yd))
        by_x, by_y = np.where(is_u, d_xx, d_xy), np.where(is_u, d_xy, d_yy)
        jac[:, :, 15] = f_edge * np.where(is_u, xns, yns) * r2s
        jac[:, :, 16] = f_edge * np.where(is_u, xns, yns) * r2s * r2s
    else:  # an ideal lens; k1, k2 would still move the corners (from zero)
        d_sel = np.where(is_u, xs, ys) / zs
        by_x, by_y = np.where(is_u, 1.0, 0.0), np.where(is_u, 0.0, 1.0)
        r2s = (xs * xs + ys * ys) / (zs * zs)
        jac[:, :, 15] = f_edge * d_sel * r2s
        jac[:, :, 16] = f_edge * d_sel * r2s * r2s
    jac[:, :, 0] = f_edge / cam.focal_px * d_sel
    # fx = f sqrt(a), fy = f / sqrt(a)
    jac[:, :, 8] = np.where(is_u, 0.5, -0.5) * f_edge / cam.aspect * d_sel
    jac[:, :, 9] = np.where(is_u, 1.0, 0.0)
    jac[:, :, 10] = np.where(is_u, 0.0, 1.0)
    zz = zs * zs

    def edge(dx: FloatArray, dy: FloatArray, dz: FloatArray) -> FloatArray:
        dxn = (dx * zs - xs * dz) / zz
        dyn = (dy * zs - ys * dz) / zz
        return f_edge * (by_x * dxn + by_y * dyn)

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
    cam: PinholeCamera,
    centre_en: FloatArray,
    heading_deg: FloatArray,
    size_m: FloatArray,
    *,
    lens: bool = False,
) -> FloatArray:
    """2D bounding boxes (n, 4: x1 y1 x2 y2) of 3D vehicle boxes standing on the road
    (on a tilted road they stand on its plane, square to it), in ideal pixels, or with
    ``lens`` through the lens distortion (the bounding box of the distorted corners)."""
    centre = np.asarray(centre_en, float).reshape(-1, 2)
    heading = np.asarray(heading_deg, float).reshape(-1)
    size = np.asarray(size_m, float).reshape(-1, 3)
    level, q = cam.road_frame()
    if cam.tilted:
        p = np.column_stack([centre, cam.road_z(centre[:, 0], centre[:, 1])]) @ q.T
        centre = p[:, :2]
        heading = headings_in_frame(heading, q)
    camera = level if lens else level.without_distortion()
    return _boxes_and_jacobian(camera, centre, heading, size)[0]


def box_residuals(
    cam: PinholeCamera, time_offset_s: float, data: BoxData, bias: tuple[float, ...] = NO_BIAS
) -> FloatArray:
    """Predicted minus detected box edges (n, 4) in pixels (through the camera's lens);
    NaN for clipped edges."""
    centre = data.centre_en - data.velocity_en * time_offset_s
    pred = _boxes_and_jacobian(
        cam, centre, data.heading_deg, data.size_m, None, data.ground_z_m, bias
    )[0]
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
    covariance: FloatArray  # over the free parameters (posterior, with the priors)
    jacobian_rank: int
    residuals_px: FloatArray  # (n, 4)
    residuals_sigma: FloatArray  # (n, 4), divided by the expected noise of each box
    free_names: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    # per free parameter with a prior: 1 - posterior / prior variance (1: the data alone
    # determined it, 0: only the prior did)
    data_share: dict[str, float] = field(default_factory=dict)
    box_bias: tuple[float, float, float, float] = NO_BIAS


def _split_loss(kind: str, n_data: int) -> Callable[[FloatArray], FloatArray]:
    """scipy's robust ``kind`` on the first ``n_data`` residuals, plain squares on the
    rest (the priors: a Gaussian prior is not an outlier to be down-weighted)."""

    def rho(z: FloatArray) -> FloatArray:
        out = np.empty((3, len(z)))
        zd = z[:n_data]
        if kind == "soft_l1":
            t = 1.0 + zd
            out[0, :n_data] = 2.0 * (np.sqrt(t) - 1.0)
            out[1, :n_data] = 1.0 / np.sqrt(t)
            out[2, :n_data] = -0.5 * t**-1.5
        elif kind == "cauchy":
            out[0, :n_data] = np.log1p(zd)
            out[1, :n_data] = 1.0 / (1.0 + zd)
            out[2, :n_data] = -1.0 / (1.0 + zd) ** 2
        elif kind == "huber":
            small = zd <= 1.0
            out[0, :n_data] = np.where(small, zd, 2.0 * np.sqrt(zd) - 1.0)
            out[1, :n_data] = np.where(small, 1.0, 1.0 / np.sqrt(np.maximum(zd, 1e-300)))
            out[2, :n_data] = np.where(small, 0.0, -0.5 * np.maximum(zd, 1e-300) ** -1.5)
        elif kind == "linear":
            out[0, :n_data], out[1, :n_data], out[2, :n_data] = zd, 1.0, 0.0
        else:
            raise ValueError(f"loss: expected soft_l1, cauchy, huber or linear, got {kind!r}")
        out[0, n_data:], out[1, n_data:], out[2, n_data:] = z[n_data:], 1.0, 0.0
        return out

    return rho


def fit_camera(
    data: BoxData,
    start: PinholeCamera,
    start_offset_s: float,
    space: FitSpace,
    *,
    loss: str = "soft_l1",
    f_scale: float = 2.0,
    max_nfev: int = 200,
    start_bias: tuple[float, ...] = NO_BIAS,
) -> LsqFit:
    """Solve for the free parameters from ``start`` (maximum a posteriori where the space
    has priors)."""
    lo, hi = space.bounds()
    x0 = np.clip(space.pack(start, start_offset_s, start_bias), lo + 1e-9, hi - 1e-9)
    # residuals in units of each box's expected noise, so that near and far boxes, short
    # and long lenses weigh alike and ``f_scale`` is in sigmas
    w = EDGE_WEIGHTS[None, :] / data.sigma_px[:, None]
    free = np.array(space.free)
    mask = data.edge_ok
    n_data = int(mask.sum())
    k_prior, _, sd_prior = space.priors()
    prior_jac = space.prior_jacobian(len(x0))

    def fun(x: FloatArray) -> FloatArray:
        cam, dt = space.unpack(x, start, start_offset_s)
        r = box_residuals(cam, dt, data, space.unpack_bias(x, start_bias)) * w
        return np.concatenate([np.nan_to_num(r[mask], nan=50.0), space.prior_residuals(x)])

    def jac(x: FloatArray) -> FloatArray:
        cam, dt = space.unpack(x, start, start_offset_s)
        centre = data.centre_en - data.velocity_en * dt
        _, j = _boxes_and_jacobian(
            cam,
            centre,
            data.heading_deg,
            data.size_m,
            data.velocity_en,
            data.ground_z_m,
            space.unpack_bias(x, start_bias),
        )
        assert j is not None
        j = (j[:, :, free] * w[:, :, None])[mask]
        return np.vstack([np.nan_to_num(j, nan=0.0, posinf=0.0, neginf=0.0), prior_jac])

    sol = least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lo, hi),
        loss=_split_loss(loss, n_data) if len(prior_jac) else loss,
        f_scale=f_scale,
        x_scale="jac",
        max_nfev=max_nfev,
        method="trf",
    )
    cam, dt = space.unpack(sol.x, start, start_offset_s)
    bias = space.unpack_bias(sol.x, start_bias)
    res = box_residuals(cam, dt, data, bias)
    r = res[data.edge_ok]
    jac_all = np.asarray(sol.jac)
    jac_data = jac_all[:n_data]
    rank = int(np.linalg.matrix_rank(jac_data)) if n_data else 0
    # robust scale (MAD) of the weighted residuals, covariance = s^2 (J^T J)^-1 with the
    # data's rows scaled by s and the priors' as they are
    rw = (res * w)[data.edge_ok]
    rw = rw[np.isfinite(rw)]
    s = 1.4826 * float(np.median(np.abs(rw - np.median(rw)))) if len(rw) else float("nan")
    s = s if np.isfinite(s) and s > 0 else 1.0
    info_data = jac_data.T @ jac_data / (s * s)
    info = info_data + prior_jac.T @ prior_jac
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = np.full(info.shape, np.inf)
    names = space.free_names
    share = {
        names[k]: float(np.clip(1.0 - cov[k, k] * (1.0 / sd) ** 2, 0.0, 1.0))
        for k, sd in zip(k_prior, sd_prior, strict=True)
    }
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
        share,
        bias,
    )
