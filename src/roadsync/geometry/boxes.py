"""2D boxes of 3D vehicle boxes seen by a camera, and their derivatives (pure maths).

A vehicle is a box standing on the road (footprint centre, heading, length, width,
height); a camera sees it as the bounding rectangle of its eight projected corners
(through the lens, the distorted corners), which a detector draws with its own
systematic offset of each edge. ``boxes_and_jacobian`` gives those boxes and their
derivatives by the camera's parameters in the order ``PARAMS`` (the solver's vector,
see ``roadsync.sync.lsq_fit.FitSpace``), analytic, checked against finite differences
in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from roadsync.geometry.camera import PinholeCamera, headings_in_frame, rotation_enu_to_cam
from roadsync.geometry.distortion import check_coefficients, radius_limit

__all__ = [
    "BIAS_NAMES",
    "LENS_NAMES",
    "NO_BIAS",
    "PARAMS",
    "boxes_and_jacobian",
    "project_boxes",
]

FloatArray = NDArray[np.float64]

PARAMS = (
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
BIAS_NAMES = PARAMS[11:15]
LENS_NAMES = PARAMS[15:]  # OpenCV's radial distortion k1, k2
NO_BIAS = (0.0, 0.0, 0.0, 0.0)

_CORNERS = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (0, 1)])


def _corner_offsets(heading_deg: FloatArray, size_m: FloatArray) -> tuple[FloatArray, ...]:
    """The camera-free terms of ``_corners_rel`` (8, n each), for a caller that projects
    the same vehicles through many cameras (a solver): the length's and the width's
    east and north parts, and the corners' heights above the road."""
    psi = np.radians(heading_deg)[None, :]
    s, c = np.sin(psi), np.cos(psi)
    lx = _CORNERS[:, 0:1] * size_m[:, 0][None, :]  # (8, n)
    wy = _CORNERS[:, 1:2] * size_m[:, 1][None, :]
    return lx * s, wy * c, lx * c, wy * s, _CORNERS[:, 2:3] * size_m[:, 2][None, :]


def _corners_rel(
    cam: PinholeCamera,
    centre_en: FloatArray,
    heading_deg: FloatArray,
    size_m: FloatArray,
    ground_z_m: FloatArray | None = None,
    offsets: tuple[FloatArray, ...] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """East, north, up (8, n each: corner by vehicle, so that the reductions over the
    corners run along whole rows) of the box corners relative to the optical centre
    (``offsets``: ``_corner_offsets(heading_deg, size_m)``, when the caller keeps them)."""
    ls, wc, lc, ws, hz = _corner_offsets(heading_deg, size_m) if offsets is None else offsets
    e = (centre_en[:, 0] - cam.east_m)[None, :] + ls + wc
    n = (centre_en[:, 1] - cam.north_m)[None, :] + lc - ws
    up = hz - cam.height_m
    if ground_z_m is not None:
        up = up + np.asarray(ground_z_m, dtype=float)[None, :]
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
    with the bias's own derivatives in the last four columns; the Jacobian (n, 4, 17)."""
    boxes, jac = _boxes_and_jacobian_by_param(
        cam, centre_en, heading_deg, size_m, velocity_en, ground_z_m, bias
    )
    return boxes, None if jac is None else jac.transpose(2, 1, 0)


def _boxes_and_jacobian_by_param(
    cam: PinholeCamera,
    centre_en: FloatArray,
    heading_deg: FloatArray,
    size_m: FloatArray,
    velocity_en: FloatArray | None = None,
    ground_z_m: FloatArray | None = None,
    bias: tuple[float, ...] = NO_BIAS,
) -> tuple[FloatArray, FloatArray | None]:
    """As ``_boxes_and_jacobian``, the Jacobian laid out (17, 4, n): PARAMS by edge by
    box (contiguous per parameter, for a solver that takes some of them; a solver that
    has the corners projected already calls ``_jacobian`` and ``_biased`` itself)."""
    p = _project(cam, centre_en, heading_deg, size_m, ground_z_m)
    return _biased(p.boxes, None if velocity_en is None else _jacobian(p, velocity_en), bias)


def _biased(
    boxes: FloatArray, jac: FloatArray | None, bias: tuple[float, ...]
) -> tuple[FloatArray, FloatArray | None]:
    """Boxes (and their (17, 4, n) Jacobian) as the detector draws them (``bias``)."""
    if not any(bias):
        if jac is None:
            return boxes, None
        out = boxes
    else:
        b = np.asarray(bias, dtype=float)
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
        jac = np.einsum("ij,kjn->kin", mix, jac)
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    jac[11, 0], jac[12, 1], jac[13, 2], jac[14, 3] = -w, -h, w, h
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
    (17, 4, n: PARAMS by edge by box, the bias rows zero), for a camera over a level road
    (a tilted road's camera is solved in the road plane's own frame, see
    ``PinholeCamera.road_frame``); ``ground_z_m``: the road's height under each vehicle
    above that plane.

    The bounding box edges are the extreme projected corners, so each edge's derivative
    is that corner's: rotations through the 3x3 derivative of R, translations and the
    clock offset (the box moves by -velocity per second) through R, the focal length,
    the pixel aspect and the principal point through the projection.
    """
    p = _project(cam, centre_en, heading_deg, size_m, ground_z_m)
    return p.boxes, None if velocity_en is None else _jacobian(p, velocity_en)


@dataclass(frozen=True)
class _Projection:
    """The corners of vehicles projected by one camera (8, n each), with the boxes."""

    cam: PinholeCamera
    e: FloatArray
    n: FloatArray
    up: FloatArray
    r: FloatArray
    xc: FloatArray
    yc: FloatArray
    zc: FloatArray
    xd: FloatArray
    yd: FloatArray
    u: FloatArray
    v: FloatArray
    boxes: FloatArray


def _project(
    cam: PinholeCamera,
    centre_en: FloatArray,
    heading_deg: FloatArray,
    size_m: FloatArray,
    ground_z_m: FloatArray | None = None,
    offsets: tuple[FloatArray, ...] | None = None,
) -> _Projection:
    """The corners through the camera and its lens, and their bounding boxes (n, 4)
    (``offsets``: see ``_corners_rel``)."""
    e, n, up = _corners_rel(cam, centre_en, heading_deg, size_m, ground_z_m, offsets)
    r = rotation_enu_to_cam(cam.heading_deg, cam.pitch_deg, cam.roll_deg)
    xc = r[0, 0] * e + r[0, 1] * n + r[0, 2] * up
    yc = r[1, 0] * e + r[1, 1] * n + r[1, 2] * up
    zc = r[2, 0] * e + r[2, 1] * n + r[2, 2] * up
    zc = np.where(zc > 0.5, zc, np.nan)
    fx, fy = cam.fx, cam.fy
    cx, cy = cam.principal_point
    xn, yn = xc / zc, yc / zc
    if cam.dist:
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
    # a box with a corner behind the camera (or beyond the lens model) is NaN
    return _Projection(cam, e, n, up, r, xc, yc, zc, xd, yd, u, v, _bounding(u, v))


def _bounding(u: FloatArray, v: FloatArray) -> FloatArray:
    """The bounding boxes (n, 4) of corners (8, n) in pixels."""
    return np.stack([u.min(axis=0), v.min(axis=0), u.max(axis=0), v.max(axis=0)], axis=1)


def _jacobian(
    p: _Projection, velocity_en: FloatArray, rows: NDArray[np.intp] | None = None
) -> FloatArray:
    """The boxes' Jacobian (17, 4, n) by PARAMS (see ``_projected``); with ``rows``, only
    those parameters' derivatives (the bias rows are ``_biased``'s)."""
    cam, e, n, up, r, xc, yc, zc, xd, yd, u, v = (
        p.cam, p.e, p.n, p.up, p.r, p.xc, p.yc, p.zc, p.xd, p.yd, p.u, p.v,
    )  # fmt: skip
    want = np.ones(len(PARAMS), bool)
    if rows is not None:
        want[:] = False
        want[rows] = True
    fx, fy = cam.fx, cam.fy
    lens = bool(cam.dist)
    if lens:
        k1, k2, p1, p2, k3 = check_coefficients(cam.dist)
    bad = np.isnan(u)
    if bad.any():  # each edge's corner among those that project
        lo_u, lo_v = np.where(bad, np.inf, u), np.where(bad, np.inf, v)
        hi_u, hi_v = np.where(bad, -np.inf, u), np.where(bad, -np.inf, v)
    else:
        lo_u, lo_v, hi_u, hi_v = u, v, u, v
    sel = np.stack(
        [lo_u.argmin(axis=0), lo_v.argmin(axis=0), hi_u.argmax(axis=0), hi_v.argmax(axis=0)]
    )  # (4, n): the corner of each edge
    # each edge's corner of each box, (4, n), gathered by one flat index for every array
    flat = sel * sel.shape[1] + np.arange(sel.shape[1])
    take = lambda a: a.reshape(-1)[flat]  # noqa: E731
    es, ns, us, xs, ys, zs = (take(a) for a in (e, n, up, xc, yc, zc))
    is_u = np.array([True, False, True, False])[:, None]
    f_edge = np.where(is_u, fx, fy)
    jac = np.zeros((len(PARAMS), *sel.shape))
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
        if want[15] or want[16]:
            jac[15] = f_edge * np.where(is_u, xns, yns) * r2s
            jac[16] = f_edge * np.where(is_u, xns, yns) * r2s * r2s
    else:  # an ideal lens; k1, k2 would still move the corners (from zero)
        d_sel = np.where(is_u, xs, ys) / zs
        by_x, by_y = np.where(is_u, 1.0, 0.0), np.where(is_u, 0.0, 1.0)
        if want[15] or want[16]:
            r2s = (xs * xs + ys * ys) / (zs * zs)
            jac[15] = f_edge * d_sel * r2s
            jac[16] = f_edge * d_sel * r2s * r2s
    if want[0]:
        jac[0] = f_edge / cam.focal_px * d_sel
    # fx = f sqrt(a), fy = f / sqrt(a)
    if want[8]:
        jac[8] = np.where(is_u, 0.5, -0.5) * f_edge / cam.aspect * d_sel
    if want[9]:
        jac[9] = np.where(is_u, 1.0, 0.0)
    if want[10]:
        jac[10] = np.where(is_u, 0.0, 1.0)
    zz = zs * zs

    def edge(dx: FloatArray, dy: FloatArray, dz: FloatArray) -> FloatArray:
        dxn = (dx * zs - xs * dz) / zz
        dyn = (dy * zs - ys * dz) / zz
        return f_edge * (by_x * dxn + by_y * dyn)

    h = 1e-4  # degrees, for the 3x3 rotation derivative
    for k, name in ((1, "pitch_deg"), (2, "roll_deg"), (4, "heading_deg")):
        if not want[k]:
            continue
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
        jac[k] = edge(
            dr[0, 0] * es + dr[0, 1] * ns + dr[0, 2] * us,
            dr[1, 0] * es + dr[1, 1] * ns + dr[1, 2] * us,
            dr[2, 0] * es + dr[2, 1] * ns + dr[2, 2] * us,
        )
    for k, col in ((3, 2), (5, 0), (6, 1)):  # height, east, north move the centre
        if want[k]:
            jac[k] = edge(-r[0, col], -r[1, col], -r[2, col])
    if want[7]:
        ve, vn = -velocity_en[:, 0][None, :], -velocity_en[:, 1][None, :]
        jac[7] = edge(
            r[0, 0] * ve + r[0, 1] * vn, r[1, 0] * ve + r[1, 1] * vn, r[2, 0] * ve + r[2, 1] * vn
        )
    return jac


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
    level, centre, heading, size = _in_road_frame(cam, centre_en, heading_deg, size_m)
    camera = level if lens else level.without_distortion()
    return _boxes_and_jacobian(camera, centre, heading, size)[0]


def project_boxes_both(
    cam: PinholeCamera, centre_en: FloatArray, heading_deg: FloatArray, size_m: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``project_boxes`` in ideal pixels and through the lens, from one projection of
    the corners: (ideal, lens), each (n, 4)."""
    level, centre, heading, size = _in_road_frame(cam, centre_en, heading_deg, size_m)
    p = _project(level, centre, heading, size)
    if not level.dist:
        return p.boxes, p.boxes
    cx, cy = level.principal_point
    return _bounding(level.fx * (p.xc / p.zc) + cx, level.fy * (p.yc / p.zc) + cy), p.boxes


def _in_road_frame(
    cam: PinholeCamera, centre_en: FloatArray, heading_deg: FloatArray, size_m: FloatArray
) -> tuple[PinholeCamera, FloatArray, FloatArray, FloatArray]:
    """The camera over a level road and the vehicles' centres and headings in the road
    plane's own frame (as given on a level road), with their sizes as arrays."""
    centre = np.asarray(centre_en, float).reshape(-1, 2)
    heading = np.asarray(heading_deg, float).reshape(-1)
    size = np.asarray(size_m, float).reshape(-1, 3)
    level, q = cam.road_frame()
    if cam.tilted:
        p = np.column_stack([centre, cam.road_z(centre[:, 0], centre[:, 1])]) @ q.T
        centre = p[:, :2]
        heading = headings_in_frame(heading, q)
    return level, centre, heading, size


boxes_and_jacobian = _boxes_and_jacobian
