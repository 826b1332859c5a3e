"""Geometric single-image calibration: projected lines of known cameras, the degenerate
views, the real TUMTraf frames (truth, rotation, crops, zoom) and the CLI."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from roadsync.calib.geometric import (  # noqa: E402
    GeometricEstimate,
    estimate_from_segments,
    estimate_geometric,
)
from roadsync.calib.reference import tumtraf_truth  # noqa: E402
from roadsync.geometry.camera import PinholeCamera  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TUMTRAF = ROOT.parent / "shared" / "data" / "tumtraf"
FRAMES = {
    "south2": ("s110_camera_basler_south2_8mm.jpg", "s110_camera_basler_south2_8mm.json"),
    "south2_b": (
        "1651673053_741453105_s110_camera_basler_south2_8mm.jpg",
        "s110_camera_basler_south2_8mm.json",
    ),
    "south1": (
        "1651673069_860530393_s110_camera_basler_south1_8mm.jpg",
        "s110_camera_basler_south1_8mm.json",
    ),
}
needs_tumtraf = pytest.mark.skipif(
    not all((TUMTRAF / f).is_file() for pair in FRAMES.values() for f in pair),
    reason=f"the real TUMTraf frames are absent ({TUMTRAF}; see shared/data/README.md)",
)


# ----------------------------------------------------------------------------- synthetic


def _segments(cam: PinholeCamera, headings: tuple[float, ...], seed: int = 0) -> np.ndarray:
    """Projected posts (vertical, 0-6 m) and ground lines along ``headings``, 0.5 px noise."""
    rng = np.random.default_rng(seed)
    h = math.radians(cam.heading_deg)
    fwd, right = np.array([math.sin(h), math.cos(h), 0.0]), np.array([math.cos(h), -math.sin(h), 0])
    ends = []
    for _ in range(60):  # posts
        dist = rng.uniform(10, 60)
        base = fwd * dist + right * dist * rng.uniform(-0.6, 0.6)
        ends.append((base, base + np.array([0.0, 0.0, 6.0])))
    for head in headings:  # ground lines, 8 m long
        d = np.array([math.sin(math.radians(head)), math.cos(math.radians(head)), 0.0])
        for _ in range(60):
            dist = rng.uniform(8, 60)
            start = fwd * dist + right * dist * rng.uniform(-0.6, 0.6)
            ends.append((start, start + 8.0 * d))
    p = np.array(ends)  # (n, 2, 3)
    uv = cam.project(p)
    ok = np.isfinite(uv).all(axis=(1, 2))
    inside = (uv[..., 0] >= 0) & (uv[..., 0] < cam.width) & (uv[..., 1] >= 0)
    ok &= (inside & (uv[..., 1] < cam.height)).all(axis=1)
    seg = uv[ok].reshape(-1, 4)
    seg = seg[np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) > 30]
    return seg + rng.normal(0.0, 0.5, seg.shape)


def _camera(pitch: float, roll: float, focal: float = 1400.0) -> PinholeCamera:
    return PinholeCamera(1920, 1200, focal, 30.0, pitch, roll, height_m=8.0)


@pytest.mark.parametrize(("pitch", "roll"), [(19.0, -1.5), (30.0, 6.0), (12.0, -8.0)])
def test_recovers_a_known_camera(pitch: float, roll: float) -> None:
    cam = _camera(pitch, roll)
    est = estimate_from_segments(_segments(cam, (35.0, 120.0)), 1920, 1200)
    assert est.status == "ok" and est.focal_status == "estimated"
    assert est.pitch_deg == pytest.approx(pitch, abs=0.3)
    assert est.roll_deg == pytest.approx(roll, abs=0.3)  # sign: clockwise positive
    assert est.focal_px == pytest.approx(1400.0, rel=0.03)
    assert est.vfov_deg == pytest.approx(cam.vfov_deg, rel=0.03)
    for value, sigma in ((est.pitch_deg, est.pitch_sigma_deg), (est.roll_deg, est.roll_sigma_deg)):
        # exact segments: the model's own error (1.2 deg) and little more
        assert sigma is not None and 1.2 <= sigma < 1.5 and value is not None


def test_principal_point_and_known_focal() -> None:
    cam = PinholeCamera(1920, 1200, 1100.0, 30.0, 22.0, 3.0, cx=900.0, cy=640.0)
    seg = _segments(cam, (35.0, 120.0))
    est = estimate_from_segments(seg, 1920, 1200, principal_point_px=(900.0, 640.0))
    assert est.pitch_deg == pytest.approx(22.0, abs=0.3)
    assert est.focal_px == pytest.approx(1100.0, rel=0.03)
    given = estimate_from_segments(seg, 1920, 1200, principal_point_px=(900, 640), focal_px=1100)
    assert given.focal_status == "given" and given.focal_px == 1100.0
    assert given.pitch_deg == pytest.approx(22.0, abs=0.3)


def test_level_camera_leaves_the_focal_undetermined() -> None:
    """Looking level: the posts stay parallel, f is 0 x infinity; say so, never a value."""
    est = estimate_from_segments(_segments(_camera(0.0, 2.0), (35.0, 120.0)), 1920, 1200)
    assert est.status == "ok" and est.focal_status == "undetermined"
    assert est.focal_px is None and est.vfov_deg is None and est.vfov_sigma_deg is None
    assert "focal" in est.reason
    assert est.pitch_deg == pytest.approx(0.0, abs=0.5)
    assert est.roll_deg == pytest.approx(2.0, abs=0.3)
    assert json.loads(json.dumps(est.to_dict()))["focal_px"] is None


def test_lines_parallel_to_the_image_plane_leave_the_focal_undetermined() -> None:
    """Ground lines only across the view (heading 90 deg off the camera's): their vanishing
    point is at infinity and the horizon's offset, hence the focal length, is free."""
    cam = _camera(15.0, 0.0)
    est = estimate_from_segments(_segments(cam, (120.0,)), 1920, 1200)
    assert est.focal_status == "undetermined" and est.focal_px is None
    assert est.pitch_sigma_deg is not None and est.pitch_sigma_deg > 2.0


def test_no_lines_fails_with_a_reason() -> None:
    est = estimate_from_segments(np.zeros((0, 4)), 640, 480)
    assert est.status == "failed" and est.pitch_deg is None and "vanishing" in est.reason
    with pytest.raises(ValueError, match="focal_px"):
        estimate_from_segments(np.zeros((0, 4)), 640, 480, focal_px=-1.0)
    with pytest.raises(ValueError, match="image"):
        estimate_geometric(np.zeros((4, 4, 2), dtype=np.uint8))


# ----------------------------------------------------------------------------- real frames


def _rgb(name: str) -> np.ndarray:
    return np.ascontiguousarray(cv2.imread(str(TUMTRAF / FRAMES[name][0]))[..., ::-1])


@pytest.fixture(scope="module")
def real() -> dict[str, tuple[np.ndarray, GeometricEstimate, dict[str, float]]]:
    out = {}
    for name, (_, calib) in FRAMES.items():
        truth = tumtraf_truth(TUMTRAF / calib, TUMTRAF / "s110_lidar_ouster_south.json")
        rgb = _rgb(name)
        out[name] = (rgb, estimate_geometric(rgb), truth)
    return out


@needs_tumtraf
def test_truth_matches_bench_calib() -> None:
    spec = importlib.util.spec_from_file_location("bench_calib", ROOT / "benchmarks/bench_calib.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    old = bench.tumtraf_truth(TUMTRAF)
    new = tumtraf_truth(TUMTRAF / FRAMES["south2"][1], TUMTRAF / "s110_lidar_ouster_south.json")
    for key in ("pitch_deg", "roll_deg", "vfov_deg"):
        assert new[key] == pytest.approx(old[key], abs=1e-9)


@needs_tumtraf
@pytest.mark.parametrize(
    "name",
    [
        "south2",
        "south2_b",
        pytest.param(
            "south1",
            marks=pytest.mark.xfail(
                strict=True, reason="issue 13 target not met: pitch 2.06 deg low (28.45 vs 30.51)"
            ),
        ),
    ],
)
def test_real_frames_against_truth(real, name: str) -> None:  # type: ignore[no-untyped-def]
    _, est, truth = real[name]
    assert est.focal_status == "estimated" and est.vfov_deg is not None
    assert abs(est.roll_deg - truth["roll_deg"]) <= 2.0
    assert abs(est.vfov_deg / truth["vfov_deg"] - 1.0) <= 0.15
    assert abs(est.pitch_deg - truth["pitch_deg"]) <= 2.0


def _rotate_inscribed(rgb: np.ndarray, angle_deg: float) -> np.ndarray:
    h, w = rgb.shape[:2]
    m = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), angle_deg, 1.0)
    rot = cv2.warpAffine(rgb, m, (w, h), flags=cv2.INTER_LINEAR)
    c, s = abs(math.cos(math.radians(angle_deg))), abs(math.sin(math.radians(angle_deg)))
    k = min(w / (w * c + h * s), h / (w * s + h * c))
    cw, ch = int(w * k) // 2 * 2, int(h * k) // 2 * 2
    x0, y0 = (w - cw) // 2, (h - ch) // 2
    return np.ascontiguousarray(rot[y0 : y0 + ch, x0 : x0 + cw])


@needs_tumtraf
@pytest.mark.parametrize("name", list(FRAMES))
def test_rotation_moves_roll(real, name: str) -> None:  # type: ignore[no-untyped-def]
    """cv2's +8 deg turns the picture counter-clockwise: roll -8 (and +8 for -8); the
    cut keeps the principal point at the centre."""
    rgb, base, _ = real[name]
    for angle in (8.0, -8.0):
        est = estimate_geometric(_rotate_inscribed(rgb, angle))
        assert est.roll_deg - base.roll_deg == pytest.approx(-angle, abs=1.5)


def _centre_horizon_row(est: GeometricEstimate) -> float:
    hz = est.horizon_px()
    assert hz is not None
    return 0.5 * (hz[0][1] + hz[1][1])


@needs_tumtraf
@pytest.mark.parametrize("name", list(FRAMES))
def test_cutting_the_bottom_keeps_the_horizon_row(real, name: str) -> None:  # type: ignore[no-untyped-def]
    """The principal point is assumed at the new centre; the horizon row in the original's
    pixels stays put (within 1 deg at the focal length), while pitch moves with it."""
    rgb, base, _ = real[name]
    est = estimate_geometric(np.ascontiguousarray(rgb[: rgb.shape[0] * 3 // 4]))
    moved = _centre_horizon_row(est) - _centre_horizon_row(base)
    assert abs(math.degrees(math.atan(moved / base.focal_px))) <= 1.0


def _crop_top(rgb: np.ndarray) -> tuple[np.ndarray, int]:
    q = rgb.shape[0] // 4
    return np.ascontiguousarray(rgb[q:]), q


def _zoom(rgb: np.ndarray) -> np.ndarray:
    h, w = rgb.shape[:2]
    crop = rgb[h // 4 : h // 4 + h // 2, w // 4 : w // 4 + w // 2]
    return np.ascontiguousarray(cv2.resize(crop, (w, h), interpolation=cv2.INTER_CUBIC))


@pytest.fixture(scope="module")
def cut_and_zoomed(real):  # type: ignore[no-untyped-def]
    """Each real frame without its top quarter, and its centre half zoomed 2x."""
    return {
        name: (estimate_geometric(_crop_top(rgb)[0]), estimate_geometric(_zoom(rgb)))
        for name, (rgb, _, _) in real.items()
    }


def _refused(est: GeometricEstimate) -> bool:
    return est.status == "failed" and est.pitch_deg is None and "contested" in est.reason


@needs_tumtraf
@pytest.mark.parametrize("name", list(FRAMES))
def test_cutting_the_top_keeps_the_horizon_row_or_refuses(real, cut_and_zoomed, name: str) -> None:  # type: ignore[no-untyped-def]
    """Without the top quarter (most posts) the horizon row, in the original's pixels,
    stays within 1 deg, or the estimate is refused as contested; never a moved horizon.
    south2 answers (its first hypothesis bent the vertical 14 deg off its posts and is
    passed over); the two labelled frames are refused (bench_calib_geometric)."""
    rgb, base, _ = real[name]
    est = cut_and_zoomed[name][0]
    if name == "south2":
        assert est.status == "ok"
    if _refused(est):
        assert est.explained_share is not None and est.explained_share < 0.5
        return
    moved = _centre_horizon_row(est) + _crop_top(rgb)[1] - _centre_horizon_row(base)
    assert abs(math.degrees(math.atan(moved / base.focal_px))) <= 1.0


@needs_tumtraf
@pytest.mark.parametrize("name", list(FRAMES))
def test_zoom_doubles_the_focal_or_refuses(real, cut_and_zoomed, name: str) -> None:  # type: ignore[no-untyped-def]
    """The centre half upscaled 2x: the focal doubles within 15 % (south2), or the
    estimate is refused as contested (the labelled frames: their drawn boxes and label
    stems make a level camera); an undetermined focal must keep the pitch within 2 sigma."""
    _, base, _ = real[name]
    est = cut_and_zoomed[name][1]
    if name == "south2":
        assert est.focal_status == "estimated"
    if _refused(est):
        return
    assert est.pitch_deg is not None and est.pitch_sigma_deg is not None
    both = math.hypot(base.pitch_sigma_deg, est.pitch_sigma_deg)
    assert abs(est.pitch_deg - base.pitch_deg) <= 2.0 * both
    if est.focal_status == "estimated":
        assert est.focal_px is not None and base.focal_px is not None
        assert est.focal_px / base.focal_px == pytest.approx(2.0, rel=0.15)


def test_overlay_lines_are_refused_not_taken_for_a_level_camera() -> None:
    """A pitched camera's ground lines (three directions, no posts) and, drawn over them,
    exactly image-vertical and -horizontal lines (boxes and label stems): the drawn lines
    alone make a level camera that the ground lines contradict; the answer is a refusal,
    not pitch 0 with a small sigma (what the estimator gave before: 0.0 +- 1.2 deg)."""
    cam = _camera(20.0, 3.0)
    ground = _segments(cam, (35.0, 60.0, 160.0))  # the posts left out: only shallow lines
    ground = ground[np.abs(ground[:, 3] - ground[:, 1]) < 0.5 * np.abs(ground[:, 2] - ground[:, 0])]
    rng = np.random.default_rng(3)
    x, y = rng.uniform(100, 1800, 70), rng.uniform(100, 1000, 70)
    stems = np.stack([x, y, x, y + rng.uniform(60, 160, 70)], axis=1)
    x, y = rng.uniform(100, 1700, 30), rng.uniform(100, 1100, 30)
    edges = np.stack([x, y, x + rng.uniform(60, 160, 30), y], axis=1)
    est = estimate_from_segments(np.concatenate([ground, stems, edges]), 1920, 1200)
    assert _refused(est), (est.status, est.pitch_deg, est.pitch_sigma_deg, est.reason)


# ----------------------------------------------------------------------------- CLI


def _scene_png(folder: Path) -> Path:
    cam = _camera(18.0, 4.0)
    img = np.full((1200, 1920, 3), 90, np.uint8)
    for x1, y1, x2, y2 in _segments(cam, (35.0, 120.0)):
        cv2.line(img, (int(x1), int(y1)), (int(x2), int(y2)), (255, 255, 255), 3, cv2.LINE_AA)
    path = folder / "frame.png"
    cv2.imwrite(str(path), img)
    return path


def test_cli_json_writes_nothing(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from typer.testing import CliRunner

    from roadsync.cli import app

    image = _scene_png(tmp_path)
    image.parent.chmod(0o555)  # a read-only dataset folder
    try:
        result = CliRunner().invoke(app, ["calibrate-image", str(image), "--json"])
    finally:
        image.parent.chmod(0o755)
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["method"] == "geometric" and out["focal_status"] == "estimated"
    for key in ("pitch", "roll", "vfov"):
        assert isinstance(out[f"{key}_deg"], float) and isinstance(out[f"{key}_sigma_deg"], float)
    assert out["roll_deg"] == pytest.approx(4.0, abs=1.0)
    assert out["pitch_deg"] == pytest.approx(18.0, abs=1.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame.png"]


def test_cli_draw_and_refusals(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from typer.testing import CliRunner

    from roadsync.cli import app

    image = _scene_png(tmp_path)
    drawn = tmp_path / "drawn.jpg"
    run = CliRunner().invoke
    result = run(app, ["calibrate-image", str(image), "--draw", str(drawn)])
    assert result.exit_code == 0, result.output
    assert "pitch_deg" in result.output and cv2.imread(str(drawn)).shape == (1200, 1920, 3)
    bad = tmp_path / "not-an-image.png"
    bad.write_text("hello")
    result = run(app, ["calibrate-image", str(bad), "--json"])
    assert result.exit_code == 2 and "not-an-image.png" in result.output
    result = run(app, ["calibrate-image", str(tmp_path / "missing.jpg")])
    assert result.exit_code == 2 and "missing.jpg" in result.output
    result = run(app, ["calibrate-image", str(image), "--model", "x.pt"])
    assert result.exit_code == 2 and "--method network" in result.output
    result = run(app, ["calibrate-image", str(image), "--draw", str(tmp_path / "no" / "d.jpg")])
    assert result.exit_code == 2 and "d.jpg" in result.output
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((200, 300, 3), 128, np.uint8))
    result = run(app, ["calibrate-image", str(blank), "--json"])
    assert result.exit_code == 3 and json.loads(result.stdout)["status"] == "failed"
