"""Traffic-based calibration (roadsync.calib.traffic): VPs from tracks, focal length,
pitch, roll and height against known cameras; degenerate traffic said so."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from roadsync.calib.traffic import (
    angles_from_vps,
    estimate_from_tracks,
    focal_from_vps,
    pitch_from_vp,
    track_lines,
)
from roadsync.geometry.camera import PinholeCamera, focal_from_vfov

W, H = 1920, 1080
CAR = (4.6, 1.85, 1.55)


def _camera(roll: float = 1.5, pitch: float = 13.0, vfov: float = 42.0) -> PinholeCamera:
    f = float(focal_from_vfov(vfov, H))
    return PinholeCamera(W, H, f, 35.0, pitch, roll, 7.0)  # 15 deg off the road


def _boxes(cam: PinholeCamera, centres: np.ndarray, heading_deg: float) -> np.ndarray:
    """Bounding boxes (n, 4) of car-sized 3D boxes at ``centres`` (n, 2, ENU)."""
    h = math.radians(heading_deg)
    along = np.array([math.sin(h), math.cos(h), 0.0])
    across = np.array([math.cos(h), -math.sin(h), 0.0])
    offs = np.array(
        [
            a * CAR[0] * along + c * CAR[1] * across + np.array([0, 0, z * CAR[2]])
            for a in (-0.5, 0.5)
            for c in (-0.5, 0.5)
            for z in (0.0, 1.0)
        ]
    )
    pts = np.column_stack([centres, np.zeros(len(centres))])[:, None, :] + offs
    px = cam.project(pts)
    return np.column_stack(
        [px[..., 0].min(1), px[..., 1].min(1), px[..., 0].max(1), px[..., 1].max(1)]
    )


def _scene_tracks(
    cam: PinholeCamera, crossing: bool = True, noise_px: float = 0.7, seed: int = 0
) -> pd.DataFrame:
    """Cars along a road heading 20 deg (the camera's way) in four lanes, and, with
    ``crossing``, along a crossing street 40 m ahead (heading 110 deg)."""
    rng = np.random.default_rng(seed)
    rows = []
    tid = 0
    h_main, h_cross = math.radians(20.0), math.radians(110.0)
    fwd = np.array([math.sin(h_main), math.cos(h_main)])
    side = np.array([math.cos(h_main), -math.sin(h_main)])
    roads = [(fwd, side * off, 20.0, np.arange(8.0, 110.0, 1.0)) for off in (-5, -1.7, 1.7, 5)]
    if crossing:
        cfw = np.array([math.sin(h_cross), math.cos(h_cross)])
        for off in (-5, -1.7, 1.7, 5):
            roads.append((cfw, fwd * (40.0 + off), 110.0, np.arange(-60.0, 60.0, 1.0)))
    for direction, base, heading, s in roads:
        for k in range(6):  # six cars per lane, each a track
            centres = base + np.outer(s + 0.3 * k, direction)
            b = _boxes(cam, centres, heading) + rng.normal(0, noise_px, (len(s), 4))
            ok = np.isfinite(b).all(1) & (b[:, 0] > 0) & (b[:, 2] < W) & (b[:, 3] < H)
            ok &= b[:, 1] > 0
            for j in np.flatnonzero(ok):
                rows.append((0.1 * j + 20 * k, str(tid), *b[j], 1.0, "car"))
            tid += 1
    cols = ["timestamp", "track_id", "x1", "y1", "x2", "y2", "score", "class"]
    return pd.DataFrame(rows, columns=cols)


def _rotate(tracks: pd.DataFrame, deg: float, w: float = W, h: float = H) -> pd.DataFrame:
    """The boxes' corners rotated by ``deg`` about the image centre (clockwise on the
    screen for deg > 0: image y points down) and boxed again."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    b = tracks[["x1", "y1", "x2", "y2"]].to_numpy(float)
    xs = np.stack([b[:, 0], b[:, 2], b[:, 2], b[:, 0]], 1) - w / 2
    ys = np.stack([b[:, 1], b[:, 1], b[:, 3], b[:, 3]], 1) - h / 2
    xr, yr = c * xs - s * ys + w / 2, s * xs + c * ys + h / 2
    out = tracks.copy()
    out["x1"], out["x2"] = xr.min(1), xr.max(1)
    out["y1"], out["y2"] = yr.min(1), yr.max(1)
    return out


@pytest.fixture(scope="module")
def scene() -> tuple[PinholeCamera, pd.DataFrame]:
    cam = _camera()
    return cam, _scene_tracks(cam)


def test_vp_formulas_by_hand() -> None:
    # a level camera (pitch 0, roll 0) looking at 45 deg between two orthogonal roads:
    # their VPs lie on the centre row at +-f
    pp = (960.0, 540.0)
    assert focal_from_vps((1960.0, 540.0), (-40.0, 540.0), pp) == pytest.approx(1000.0)
    assert math.isnan(focal_from_vps((1960.0, 540.0), (2960.0, 540.0), pp))
    pitch, roll = angles_from_vps((1960.0, 540.0), (-40.0, 540.0), 1000.0, pp)
    assert pitch == pytest.approx(0.0, abs=1e-9) and roll == pytest.approx(0.0, abs=1e-9)
    # the horizon 1000 px above the centre with f = 1000: looking down by 45 deg
    assert pitch_from_vp((960.0, -460.0), 1000.0, pp) == pytest.approx(45.0)


def test_angles_from_vps_match_a_known_camera() -> None:
    cam = _camera(roll=2.0, pitch=15.0)
    far = 1e6
    v1 = cam.project(np.array([far * math.sin(0.3), far * math.cos(0.3), 0.0]))
    v2 = cam.project(
        np.array([far * math.sin(0.3 + math.pi / 2), far * math.cos(0.3 + math.pi / 2), 0.0])
    )
    pp = cam.principal_point
    f = focal_from_vps(tuple(v1), tuple(v2), pp)
    assert f == pytest.approx(cam.focal_px, rel=1e-4)
    pitch, roll = angles_from_vps(tuple(v1), tuple(v2), f, pp)
    assert pitch == pytest.approx(15.0, abs=1e-3) and roll == pytest.approx(2.0, abs=1e-3)


def test_intersection_tracks_give_the_camera(scene: tuple[PinholeCamera, pd.DataFrame]) -> None:
    cam, tracks = scene
    est = estimate_from_tracks(tracks, W, H, n_boot=10)
    assert not est.degenerate and est.focal_source == "traffic"
    assert est.tracks_vp1 >= 10 and est.tracks_vp2 >= 10
    assert est.focal_px == pytest.approx(cam.focal_px, rel=0.05)
    assert est.pitch_deg == pytest.approx(13.0, abs=0.7)
    assert est.roll_deg == pytest.approx(1.5, abs=0.3)
    assert est.height_m == pytest.approx(7.0, rel=0.1)
    for name in ("pitch_deg", "roll_deg", "vfov_deg", "height_m", "focal_px"):
        assert 0 < est.sigma[name] < 10 * max(1.0, abs(getattr(est, name) or 1.0))


def test_rotating_the_image_moves_the_roll(scene: tuple[PinholeCamera, pd.DataFrame]) -> None:
    _, tracks = scene
    base = estimate_from_tracks(tracks, W, H, n_boot=0)
    turned = estimate_from_tracks(_rotate(tracks, 4.0), W, H, n_boot=0)
    assert base.roll_deg is not None and turned.roll_deg is not None
    assert turned.roll_deg - base.roll_deg == pytest.approx(4.0, abs=0.4)
    assert turned.pitch_deg == pytest.approx(base.pitch_deg, abs=0.5)
    assert turned.focal_px == pytest.approx(base.focal_px, rel=0.03)
    # the convention: the same as a camera rolled by 4 more degrees
    rolled = estimate_from_tracks(_scene_tracks(_camera(roll=5.5)), W, H, n_boot=0)
    assert rolled.roll_deg == pytest.approx(turned.roll_deg, abs=0.4)


def test_scaling_the_image_doubles_the_focal(scene: tuple[PinholeCamera, pd.DataFrame]) -> None:
    _, tracks = scene
    base = estimate_from_tracks(tracks, W, H, n_boot=0)
    big = tracks.copy()
    for c in ("x1", "y1", "x2", "y2"):
        big[c] = 2.0 * big[c]
    twice = estimate_from_tracks(big, 2 * W, 2 * H, n_boot=0)
    assert base.focal_px is not None and twice.focal_px is not None
    assert twice.focal_px / base.focal_px == pytest.approx(2.0, rel=0.02)
    assert twice.pitch_deg == pytest.approx(base.pitch_deg, abs=0.2)
    assert twice.vfov_deg == pytest.approx(base.vfov_deg, abs=0.3)


def test_one_direction_leaves_the_focal_undetermined() -> None:
    cam = _camera()
    tracks = _scene_tracks(cam, crossing=False)
    est = estimate_from_tracks(tracks, W, H, n_boot=5)
    assert est.vp1_px is not None and est.vp2_px is None
    assert est.degenerate and est.focal_source is None
    assert est.focal_px is None and est.pitch_deg is None and est.roll_deg is None
    assert est.height_m is None and est.values() == {}
    assert any("undetermined" in n for n in est.notes)
    # given the focal length, the horizon through the road's VP gives the pitch (roll 0)
    given = estimate_from_tracks(tracks, W, H, focal_px=cam.focal_px, n_boot=5)
    assert given.focal_source == "given" and given.roll_deg is None
    assert given.pitch_deg == pytest.approx(13.0, abs=1.0)  # the 1.5 deg roll unmodelled
    assert "vfov_deg" not in given.values()


def test_no_traffic_and_bad_input() -> None:
    empty = pd.DataFrame(columns=["timestamp", "track_id", "x1", "y1", "x2", "y2"])
    est = estimate_from_tracks(empty, W, H)
    assert est.vp1_px is None and est.degenerate and est.values() == {}
    assert track_lines(empty, W, H).empty
    with pytest.raises(ValueError, match="missing columns"):
        estimate_from_tracks(pd.DataFrame({"x1": [1.0]}), W, H)
    with pytest.raises(ValueError, match="image size"):
        estimate_from_tracks(empty, 0, H)


def test_parked_cars_and_turns_are_not_lines(scene: tuple[PinholeCamera, pd.DataFrame]) -> None:
    _, tracks = scene
    parked = pd.DataFrame(
        {
            "timestamp": np.arange(50) * 0.1,
            "track_id": "parked",
            "x1": 500.0,
            "y1": 700.0,
            "x2": 700.0,
            "y2": 800.0,
        }
    )
    t = np.linspace(0, math.pi / 2, 60)
    arc = pd.DataFrame(
        {
            "timestamp": t,
            "track_id": "turn",
            "x1": 900 + 400 * np.cos(t),
            "y1": 300 + 400 * np.sin(t),
            "x2": 1000 + 400 * np.cos(t),
            "y2": 400 + 400 * np.sin(t),
        }
    )
    lines = track_lines(pd.concat([tracks, parked, arc]), W, H)
    assert "parked" not in set(lines.track_id) and "turn" not in set(lines.track_id)


def test_importing_it_does_not_import_torch_or_cv2() -> None:
    code = (
        "import sys, roadsync.calib.traffic, roadsync.sync.pipeline; "
        "print([m for m in ('torch', 'cv2') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_height_from_box_widths_inverts_the_projection() -> None:
    """Cars of known size seen by a camera 7 m up: the height whose boxes are as wide
    as the seen ones is 7 m (no noise: to a millimetre); boxes no height explains are
    left out, not clipped to the search's range."""
    from roadsync.calib.traffic import _height_from_sizes

    cam = _camera()
    heading = 20.0
    d = np.array([math.sin(math.radians(heading)), math.cos(math.radians(heading))])
    side = np.array([d[1], -d[0]])
    centres = np.concatenate([np.outer(np.arange(12.0, 80.0, 4.0), d) + side * o for o in (-3, 3)])
    b = _boxes(cam, centres, heading)
    far = np.append(centres[0] + 1e7 * d, 0.0)
    vp = tuple(cam.project(far[None])[0])
    uv = np.column_stack([0.5 * (b[:, 0] + b[:, 2]), b[:, 3]])
    width = b[:, 2] - b[:, 0]
    size = np.tile(CAR, (len(b), 1))
    track = np.arange(len(b)) % 5
    pp = (cam.cx, cam.cy)
    args = (cam.pitch_deg, cam.roll_deg, cam.fy, pp, (W, H), vp, uv)
    hgt, per_track = _height_from_sizes(*args, width, size, track)
    assert hgt == pytest.approx(7.0, abs=1e-3)
    assert np.allclose(per_track, 7.0, atol=2e-3)
    # boxes 50 times as wide: a camera 0.14 m up, outside 1.5-80 m: no estimate
    hgt, per_track = _height_from_sizes(*args, 50.0 * width, size, track)
    assert math.isnan(hgt) and len(per_track) == 0


@pytest.mark.parametrize(("height", "size"), [(7.0, CAR), (2.5, (12.0, 2.5, 3.5))])
def test_every_box_gives_its_height(height: float, size: tuple[float, float, float]) -> None:
    """Each box alone (one a track): cars 7 m below the camera, and trucks 16-60 m from a
    camera 2.5 m up, whose own depth makes the solve converge slowly (four steps left 2-5
    of these boxes out): every box is kept, each at the camera's height; a box of no
    width gives none."""
    from roadsync.calib.traffic import _height_from_sizes

    cam = PinholeCamera(W, H, float(focal_from_vfov(42.0, H)), 35.0, 13.0, 1.5, height)
    heading = 20.0
    d = np.array([math.sin(math.radians(heading)), math.cos(math.radians(heading))])
    side = np.array([d[1], -d[0]])
    centres = np.concatenate([np.outer(np.arange(16.0, 60.0, 2.0), d) + side * o for o in (-3, 3)])
    lo, c, z = np.meshgrid((-0.5, 0.5), (-0.5, 0.5), (0.0, 1.0), indexing="ij")
    across = np.array([d[1], -d[0], 0.0])
    along = np.array([d[0], d[1], 0.0])
    offs = (
        lo.reshape(-1, 1) * size[0] * along
        + c.reshape(-1, 1) * size[1] * across
        + z.reshape(-1, 1) * size[2] * np.array([0.0, 0.0, 1.0])
    )
    px = cam.project(np.column_stack([centres, np.zeros(len(centres))])[:, None, :] + offs)
    b = np.column_stack(
        [px[..., 0].min(1), px[..., 1].min(1), px[..., 0].max(1), px[..., 1].max(1)]
    )
    seen = np.isfinite(b).all(1) & (b[:, 0] > 0) & (b[:, 2] < W) & (b[:, 3] < H)
    b = b[seen]
    assert len(b) > 20
    far = np.append(centres[0] + 1e7 * d, 0.0)
    vp = tuple(cam.project(far[None])[0])
    uv = np.column_stack([0.5 * (b[:, 0] + b[:, 2]), b[:, 3]])
    width = b[:, 2] - b[:, 0]
    width[0] = 0.0  # a degenerate box
    sizes = np.tile(size, (len(b), 1))
    args = (cam.pitch_deg, cam.roll_deg, cam.fy, (cam.cx, cam.cy), (W, H), vp, uv, width, sizes)
    hgt, per_track = _height_from_sizes(*args, np.arange(len(b)))
    assert len(per_track) == len(b) - 1
    assert np.allclose(per_track, height, rtol=1e-3)
    assert hgt == pytest.approx(height, rel=1e-4)
