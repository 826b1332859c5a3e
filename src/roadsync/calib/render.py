"""Synthetic road scenes rendered from known camera parameters (numpy + OpenCV, CPU).

Each scene is drawn through a :class:`roadsync.geometry.camera.PinholeCamera`, so its
pitch, roll and vfov follow roadsync's conventions exactly (pitch positive looking down,
roll positive = image rotated clockwise to the viewer). The ground is ray-cast per pixel
(asphalt texture, lane lines with dashes, kerbs, grass, a crosswalk), the sky is a
gradient above the true horizon, and boxes (buildings, vehicles, poles) are projected
faces drawn far to near. Lighting, colour, blur and noise are randomised.

**Lens.** ``SceneParams.k1`` (default 0: a pinhole) puts OpenCV's one-term radial
distortion in front of the camera: the scene is rendered as a pinhole on a canvas large
enough for every pixel the lens sees, then resampled (``cv2.remap``) so that an ideal pixel
at normalised radius r lands at r (1 + k1 r^2) about the image centre (``vfov_deg`` is the
pinhole's, K's). Straight 3D lines come out curved, as through a real wide lens; with
k1 = 0 nothing is resampled and the image is the pinhole render, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from roadsync.geometry.camera import PinholeCamera, focal_from_vfov

__all__ = ["SceneParams", "render_scene", "sample_params"]

UInt8Image = NDArray[np.uint8]


@dataclass(frozen=True)
class SceneParams:
    """Camera of one synthetic scene (degrees, metres)."""

    pitch_deg: float
    roll_deg: float
    vfov_deg: float
    height_m: float
    road_angle_deg: float  # road direction relative to the camera heading
    seed: int
    k1: float = 0.0  # OpenCV's radial distortion coefficient (< 0: barrel), 0: a pinhole


def sample_params(rng: np.random.Generator) -> SceneParams:
    """Draw camera parameters of roadside cameras (mostly looking down, small roll)."""
    pitch = float(rng.uniform(-5.0, 34.0)) if rng.random() < 0.9 else float(rng.uniform(-30, 34))
    roll = float(np.clip(rng.normal(0.0, 5.0), -20.0, 20.0))
    if rng.random() < 0.15:
        roll = float(rng.uniform(-33.0, 33.0))
    vfov = float(np.exp(rng.uniform(math.log(16.0), math.log(110.0))))
    height = float(np.exp(rng.uniform(math.log(2.0), math.log(25.0))))
    if rng.random() < 0.8:
        road_angle = float(rng.uniform(-90.0, 90.0))
    else:
        road_angle = float(rng.uniform(0, 360))
    return SceneParams(pitch, roll, vfov, height, road_angle, int(rng.integers(2**31)))


def render_scene(p: SceneParams, width: int, height: int) -> UInt8Image:
    """An RGB uint8 image (height, width, 3) of a road scene seen by the camera ``p``
    (through its lens ``p.k1``, see the module's docstring)."""
    rng = np.random.default_rng(p.seed)
    focal = float(focal_from_vfov(p.vfov_deg, height))
    lens = None if p.k1 == 0.0 else _lens_map(p.k1, focal, width, height)
    pad = (0, 0) if lens is None else lens[2]
    cam = PinholeCamera(
        width=width + 2 * pad[0],
        height=height + 2 * pad[1],
        focal_px=focal,
        heading_deg=0.0,
        pitch_deg=p.pitch_deg,
        roll_deg=p.roll_deg,
        height_m=p.height_m,
        cx=width / 2.0 + pad[0],
        cy=height / 2.0 + pad[1],
    )
    img = _sky(cam, rng)
    _ground(img, cam, p, rng)
    _boxes(img, cam, p, rng)
    if lens is not None:
        img = np.asarray(
            cv2.remap(img, lens[0], lens[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
            dtype=np.float32,
        )
    return _post(img, rng)


def _lens_map(
    k1: float, focal: float, width: int, height: int
) -> tuple[NDArray[np.float32], NDArray[np.float32], tuple[int, int]]:
    """cv2.remap maps (x, y) from each output (distorted) pixel to the pinhole canvas, and
    the canvas's padding (x, y) beyond the output on each side."""
    from roadsync.geometry.distortion import undistort_xy

    if not math.isfinite(k1):
        raise ValueError(f"k1: expected a finite distortion coefficient, got {k1}")
    grid = _pixel_grid(width, height)
    cx, cy = width / 2.0, height / 2.0
    xn, yn = undistort_xy((grid[..., 0] - cx) / focal, (grid[..., 1] - cy) / focal, (k1, 0, 0, 0))
    if not (np.isfinite(xn).all() and np.isfinite(yn).all()):
        raise ValueError(f"k1: {k1} turns the lens back inside the image (no such lens)")
    u, v = xn * focal + cx, yn * focal + cy
    pad_x = max(0, math.ceil(float(max(-u.min(), u.max() - width))) + 2)
    pad_y = max(0, math.ceil(float(max(-v.min(), v.max() - height))) + 2)
    # the canvas's pixel (i, j) has its centre at (i + 0.5, j + 0.5): remap's index is - 0.5
    map_x = (u + pad_x - 0.5).astype(np.float32)
    map_y = (v + pad_y - 0.5).astype(np.float32)
    return map_x, map_y, (pad_x, pad_y)


def _sky(cam: PinholeCamera, rng: np.random.Generator) -> NDArray[np.float32]:
    h, w = cam.height, cam.width
    top = rng.uniform(0.35, 0.95, 3) * np.array([0.6, 0.8, 1.0])
    bottom = np.clip(top + rng.uniform(0.0, 0.35, 3), 0, 1)
    rays = cam.rays_enu(_pixel_grid(w, h))
    elev = rays[..., 2] / np.linalg.norm(rays, axis=-1)
    t = np.clip(elev * 2.5, 0.0, 1.0)[..., None]
    img = (bottom * (1 - t) + top * t).astype(np.float32)
    if rng.random() < 0.5:  # a band of distant hills or haze at the horizon
        band = np.clip(1.0 - np.abs(elev - rng.uniform(0.0, 0.04)) / rng.uniform(0.01, 0.05), 0, 1)
        img = img * (1 - 0.5 * band[..., None]) + 0.5 * band[..., None] * rng.uniform(0.2, 0.6, 3)
    return img.astype(np.float32)


def _pixel_grid(w: int, h: int) -> NDArray[np.float64]:
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    return np.stack([u, v], axis=-1)


def _ground(
    img: NDArray[np.float32], cam: PinholeCamera, p: SceneParams, rng: np.random.Generator
) -> None:
    xyz = cam.ground_from_pixel(_pixel_grid(cam.width, cam.height))
    ok = np.isfinite(xyz[..., 0]) & (np.hypot(xyz[..., 0], xyz[..., 1]) < 2000.0)
    a = math.radians(p.road_angle_deg)
    e, n = xyz[..., 0][ok], xyz[..., 1][ok]
    along = e * math.sin(a) + n * math.cos(a)
    offset = float(rng.uniform(-10.0, 10.0))
    across = e * math.cos(a) - n * math.sin(a) - offset
    lanes = int(rng.integers(1, 4))
    lane_w = float(rng.uniform(3.0, 3.8))
    half = lanes * lane_w
    asphalt = rng.uniform(0.2, 0.5) * np.ones(3) + rng.normal(0, 0.03, 3)
    grass = np.array([rng.uniform(0.2, 0.45), rng.uniform(0.35, 0.6), rng.uniform(0.1, 0.3)])
    if rng.random() < 0.4:
        grass = rng.uniform(0.4, 0.7) * np.ones(3)  # pavement instead of grass
    road = np.abs(across) < half
    if rng.random() < 0.4:  # a crossing road (an intersection)
        road |= np.abs(along - rng.uniform(10.0, 80.0)) < rng.uniform(3.0, 12.0)
    col = np.where(road[:, None], asphalt, grass)
    tex = _value_noise(e, n, rng, cell=float(rng.uniform(0.3, 2.0)))
    col = col * (0.8 + 0.4 * tex)[:, None]
    col = _paint_markings(col, along, across, lanes, lane_w, rng)
    # distance fog hides aliasing far away
    dist = np.hypot(e, n)
    fog = np.clip(dist / rng.uniform(150.0, 600.0), 0, 1)[:, None] ** 1.5
    col = col * (1 - fog) + fog * img[ok]
    img[ok] = col.astype(np.float32)


def _value_noise(
    e: NDArray[np.float64], n: NDArray[np.float64], rng: np.random.Generator, cell: float
) -> NDArray[np.float64]:
    table = rng.random(4096)
    ix = np.floor(e / cell).astype(np.int64)
    iy = np.floor(n / cell).astype(np.int64)
    fine = table[(ix * 73856093 ^ iy * 19349663) % 4096]
    ix2, iy2 = np.floor(e / (cell * 8)).astype(np.int64), np.floor(n / (cell * 8)).astype(np.int64)
    coarse = table[(ix2 * 83492791 ^ iy2 * 2654435761) % 4096]
    return 0.5 * fine + 0.5 * coarse


def _paint_markings(
    col: NDArray[np.float64],
    along: NDArray[np.float64],
    across: NDArray[np.float64],
    lanes: int,
    lane_w: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    white = np.array([0.9, 0.9, 0.88]) * rng.uniform(0.7, 1.0)
    line_w = rng.uniform(0.12, 0.25)
    half = lanes * lane_w
    mark = np.zeros(along.shape, dtype=bool)
    for edge in (-half + 0.3, half - 0.3):  # solid edge lines
        mark |= np.abs(across - edge) < line_w / 2
    dash, gap = rng.uniform(2.0, 6.0), rng.uniform(4.0, 12.0)
    dashed = np.mod(along, dash + gap) < dash
    for k in range(-lanes + 1, lanes):
        near = np.abs(across - k * lane_w) < line_w / 2
        mark |= near & (dashed if k != 0 or rng.random() < 0.5 else True)
    if rng.random() < 0.5:  # a crosswalk
        at = rng.uniform(-30.0, 60.0)
        stripes = (np.abs(along - at) < 2.0) & (np.mod(across, 1.0) < 0.5) & (np.abs(across) < half)
        mark |= stripes
    out = col.copy()
    out[mark] = white
    return out


def _box_faces(
    centre: NDArray[np.float64], size: NDArray[np.float64], yaw: float
) -> list[NDArray[np.float64]]:
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy, dz = size / 2
    corners = np.array(
        [[sx * dx, sy * dy, sz * dz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    )
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    pts = corners @ rot.T + centre
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [pts[list(f)] for f in idx]


def _boxes(
    img: NDArray[np.float32], cam: PinholeCamera, p: SceneParams, rng: np.random.Generator
) -> None:
    a = math.radians(p.road_angle_deg)
    along_dir = np.array([math.sin(a), math.cos(a), 0.0])
    across_dir = np.array([math.cos(a), -math.sin(a), 0.0])
    items = []
    for _ in range(int(rng.integers(0, 14))):  # vehicles on the road
        size = np.array([rng.uniform(1.7, 2.6), rng.uniform(3.8, 12.0), rng.uniform(1.4, 3.5)])
        pos = along_dir * rng.uniform(-20, 150) + across_dir * rng.uniform(-8, 8)
        items.append((pos + np.array([0.0, 0.0, size[2] / 2]), size, a, rng.uniform(0.05, 0.95, 3)))
    for _ in range(int(rng.integers(0, 10))):  # buildings beside the road
        size = np.array([rng.uniform(8, 40), rng.uniform(8, 40), rng.uniform(4, 40)])
        side = rng.choice([-1.0, 1.0])
        pos = along_dir * rng.uniform(-50, 300) + across_dir * side * rng.uniform(20, 120)
        items.append(
            (
                pos + np.array([0.0, 0.0, size[2] / 2]),
                size,
                a + rng.uniform(-0.3, 0.3),
                rng.uniform(0.3, 0.9) * np.ones(3) + rng.normal(0, 0.08, 3),
            )
        )
    for _ in range(int(rng.integers(0, 6))):  # poles
        size = np.array([0.3, 0.3, rng.uniform(4, 10)])
        pos = along_dir * rng.uniform(0, 80) + across_dir * rng.choice([-1, 1]) * rng.uniform(8, 15)
        grey = rng.uniform(0.2, 0.6) * np.ones(3)
        items.append((pos + np.array([0.0, 0.0, size[2] / 2]), size, a, grey))
    centre = cam.centre_enu
    items.sort(key=lambda it: -float(np.linalg.norm(it[0] - centre)))
    scale = 16.0  # sub-pixel precision of cv2.fillConvexPoly
    light = np.array([0.3, 0.6, 0.75])
    for pos, size, yaw, colour in items:
        for face in _box_faces(np.asarray(pos), size, yaw):
            cam_pts = (face - centre) @ cam.R.T
            if np.any(cam_pts[:, 2] < 0.5):
                continue
            uv = cam.project(face)
            if np.any(np.abs(uv) > 1e5):
                continue
            normal = np.cross(face[1] - face[0], face[3] - face[0])
            shade = 0.55 + 0.45 * abs(float(normal @ light) / (np.linalg.norm(normal) + 1e-9))
            cv2.fillConvexPoly(
                img,
                np.round(uv * scale).astype(np.int32),
                tuple(float(x) for x in np.clip(colour * shade, 0, 1)),
                lineType=cv2.LINE_AA,
                shift=4,
            )


def _post(img: NDArray[np.float32], rng: np.random.Generator) -> UInt8Image:
    gain = rng.uniform(0.5, 1.4)
    tint = rng.normal(1.0, 0.08, 3)
    out = np.clip(img * gain * tint, 0, 1) ** rng.uniform(0.7, 1.4)
    if rng.random() < 0.5:
        k = int(rng.choice([3, 5]))
        out = np.asarray(cv2.GaussianBlur(out, (k, k), 0), dtype=np.float64)
    out = out + rng.normal(0, rng.uniform(0.0, 0.05), out.shape)
    return (np.clip(out, 0, 1) * 255).astype(np.uint8)
