"""The lens-aware geometric calibration (``GeometricConfig(lens="estimate")``): the
renderer's synthetic lens, the division model, the lens recovered from segments and from
renders of known lenses, its degeneracy and contradiction rules, and the real frames."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from test_calib_geometric import _rotate_inscribed  # noqa: E402

from roadsync.calib.geometric import (  # noqa: E402
    GeometricConfig,
    _k1_equivalent,
    estimate_from_segments,
    estimate_geometric,
)
from roadsync.calib.reference import tumtraf_truth  # noqa: E402
from roadsync.calib.render import SceneParams, _lens_map, render_scene  # noqa: E402
from roadsync.calib.vanishing import division_distort, division_undistort  # noqa: E402
from roadsync.geometry.camera import PinholeCamera, focal_from_vfov  # noqa: E402

LENS = GeometricConfig(lens="estimate")
ROOT = Path(__file__).resolve().parents[2]
TUMTRAF = ROOT.parent / "shared" / "data" / "tumtraf"
SOUTH1 = (
    "1651673069_860530393_s110_camera_basler_south1_8mm.jpg",
    "s110_camera_basler_south1_8mm.json",
)
SOUTH2 = ("s110_camera_basler_south2_8mm.jpg", "s110_camera_basler_south2_8mm.json")
needs_tumtraf = pytest.mark.skipif(
    not all((TUMTRAF / f).is_file() for f in (*SOUTH1, *SOUTH2)),
    reason=f"the real TUMTraf frames are absent ({TUMTRAF}; see shared/data/README.md)",
)


# ----------------------------------------------------------------------------- models


def test_division_model_round_trip() -> None:
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.6, 0.6, (200, 2))
    for lam in (-0.3, -0.05, 0.0, 0.1):
        back = division_undistort(division_distort(p, lam), lam)
        assert np.allclose(back, p, atol=1e-12)


def test_render_lens_map_is_opencvs_k1() -> None:
    """Each output pixel samples the pinhole canvas where OpenCV's k1 lens sends it."""
    k1, focal, w, h = -0.16, 700.0, 320, 200
    map_x, map_y, pad = _lens_map(k1, focal, w, h)
    ys, xs = np.mgrid[0:h:37, 0:w:41]
    ideal = np.stack([map_x[ys, xs] + 0.5 - pad[0], map_y[ys, xs] + 0.5 - pad[1]], -1)
    ideal = ideal.reshape(-1, 2) - [w / 2, h / 2]
    k = np.array([[focal, 0, 0], [0, focal, 0], [0, 0, 1.0]])
    obj = np.concatenate([ideal / focal, np.ones((len(ideal), 1))], 1)
    seen = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k, np.array([k1, 0, 0, 0.0]))[0]
    expected = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1) - [w / 2, h / 2]
    assert np.allclose(seen.reshape(-1, 2), expected, atol=2e-3)
    assert pad[0] > 0 and pad[1] > 0  # barrel: the lens sees beyond the pinhole frame


def test_render_without_lens_is_the_pinhole_and_with_lens_bends_the_horizon() -> None:
    p = SceneParams(15.0, 0.0, 45.0, 8.0, 20.0, 4)
    flat = render_scene(p, 320, 200)
    assert np.array_equal(
        flat, render_scene(SceneParams(15.0, 0.0, 45.0, 8.0, 20.0, 4, 0.0), 320, 200)
    )
    bent = render_scene(SceneParams(15.0, 0.0, 45.0, 8.0, 20.0, 4, k1=-0.16), 320, 200)
    assert bent.shape == flat.shape and not np.array_equal(bent, flat)
    with pytest.raises(ValueError, match="k1"):
        render_scene(SceneParams(15.0, 0.0, 100.0, 8.0, 20.0, 4, k1=-0.6), 320, 200)


# ----------------------------------------------------------------------------- segments


def _lens_segments(cam: PinholeCamera, headings: tuple[float, ...], seed: int = 0) -> np.ndarray:
    """Posts (0-6 m) and 8 m ground lines along ``headings`` seen through the camera's
    lens, each cut in four pieces (a bent line's segments), 0.3 px noise."""
    rng = np.random.default_rng(seed)
    h = math.radians(cam.heading_deg)
    fwd, right = np.array([math.sin(h), math.cos(h), 0.0]), np.array([math.cos(h), -math.sin(h), 0])
    lines = []
    for _ in range(70):
        dist = rng.uniform(10, 60)
        base = fwd * dist + right * dist * rng.uniform(-0.7, 0.7)
        lines.append((base, base + np.array([0.0, 0.0, 6.0])))
    for head in headings:
        d = np.array([math.sin(math.radians(head)), math.cos(math.radians(head)), 0.0])
        for _ in range(70):
            dist = rng.uniform(8, 60)
            start = fwd * dist + right * dist * rng.uniform(-0.7, 0.7)
            lines.append((start, start + 8.0 * d))
    t = np.linspace(0.0, 1.0, 5)[:, None]
    pieces = []
    for a, b in lines:
        pts = cam.project(a + t * (b - a))
        pieces.extend(np.concatenate([pts[:-1], pts[1:]], axis=1))
    seg = np.array(pieces)
    ok = np.isfinite(seg).all(axis=1)
    ok &= (seg[:, [0, 2]] >= 0).all(1) & (seg[:, [0, 2]] < cam.width).all(1)
    ok &= (seg[:, [1, 3]] >= 0).all(1) & (seg[:, [1, 3]] < cam.height).all(1)
    seg = seg[ok]
    seg = seg[np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) > 20]
    return seg + rng.normal(0.0, 0.3, seg.shape)


def _cam(k1: float, pitch: float = 18.0, roll: float = 3.0) -> PinholeCamera:
    return PinholeCamera(1920, 1200, 1400.0, 30.0, pitch, roll, 8.0, dist=(k1, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("k1", [-0.17, -0.08])
def test_lens_recovered_from_segments_and_the_camera_with_it(k1: float) -> None:
    cam = _cam(k1)
    seg = _lens_segments(cam, (35.0, 120.0))
    plain = estimate_from_segments(seg, 1920, 1200)
    est = estimate_from_segments(seg, 1920, 1200, config=LENS)
    assert est.status == "ok" and est.lens is not None and est.lens["status"] == "estimated"
    # the division model's lambda is OpenCV's k1 to first order (at the fitted focal)
    assert est.lens["k1_equivalent"] == pytest.approx(k1, abs=0.03)
    assert est.lens["k1_equivalent_sigma"] < 0.03
    assert est.pitch_deg == pytest.approx(18.0, abs=0.4)
    assert est.roll_deg == pytest.approx(3.0, abs=0.3)
    assert est.focal_px == pytest.approx(1400.0, rel=0.04)
    # the pinhole fit of the same segments is off by more (and the lens's sigma is carried)
    worst_plain = max(abs(plain.pitch_deg - 18.0), abs(plain.focal_px / 1400.0 - 1.0) * 20)
    worst_lens = max(abs(est.pitch_deg - 18.0), abs(est.focal_px / 1400.0 - 1.0) * 20)
    assert worst_lens < worst_plain
    assert est.lens["sigma_carried"]["pitch_deg"] >= 0.0
    assert json.loads(json.dumps(est.to_dict()))["lens"]["status"] == "estimated"


def test_no_lens_changes_nothing_material() -> None:
    seg = _lens_segments(_cam(0.0), (35.0, 120.0))
    plain = estimate_from_segments(seg, 1920, 1200)
    est = estimate_from_segments(seg, 1920, 1200, config=LENS)
    assert est.lens is not None and abs(est.lens["lambda_fitted"]) < 3 * est.lens["lambda_sigma"]
    if est.lens["status"] == "estimated":
        assert abs(est.lens["k1_equivalent"]) < 0.01
    assert est.pitch_deg == pytest.approx(plain.pitch_deg, abs=0.15)
    assert est.roll_deg == pytest.approx(plain.roll_deg, abs=0.1)
    assert est.focal_px == pytest.approx(plain.focal_px, rel=0.01)
    assert "lens" not in plain.to_dict()  # no lens considered: the output as before


def test_a_lens_the_segments_cannot_tell_is_not_assumed() -> None:
    """Only the centre of the image (radius under a tenth of its long side): the lens
    moves nothing there that the vanishing points cannot absorb; no distortion is
    assumed and the reason says so."""
    cam = _cam(-0.17)
    seg = _lens_segments(cam, (35.0, 120.0), seed=2)
    mid = 0.5 * (seg[:, :2] + seg[:, 2:]) - [960.0, 600.0]
    seg = seg[np.hypot(mid[:, 0], mid[:, 1]) < 190.0]
    est = estimate_from_segments(seg, 1920, 1200, config=LENS)
    assert est.lens is not None and est.lens["status"] == "undetermined"
    assert est.lens["lambda"] is None and "no distortion assumed" in est.lens["reason"]
    plain = estimate_from_segments(seg, 1920, 1200)
    assert est.pitch_deg == plain.pitch_deg


def test_unknown_lens_setting_is_refused() -> None:
    with pytest.raises(ValueError, match="lens"):
        estimate_from_segments(np.zeros((0, 4)), 640, 480, config=GeometricConfig(lens="k1"))


# ----------------------------------------------------------------------------- renders


@pytest.mark.parametrize("k1", [0.0, -0.16])
def test_render_through_a_known_lens(k1: float) -> None:
    """A rendered road scene (pitch 25.9, roll -0.74, vfov 38.8: scene 2 of the bench's
    renders) through no lens and a strong barrel: the lens is recovered and pitch, roll,
    vfov come out within the targets; with no lens the estimate stays near the pinhole's."""
    truth = {"pitch_deg": 25.9005, "roll_deg": -0.7419, "vfov_deg": 38.7656}
    p = SceneParams(**truth, height_m=13.177, road_angle_deg=-10.952, seed=1893314293, k1=k1)
    img = render_scene(p, 960, 600)
    est = estimate_geometric(img, config=LENS)
    plain = estimate_geometric(img)
    assert est.status == "ok" and est.lens is not None
    f_s = float(focal_from_vfov(truth["vfov_deg"], 600)) / 960
    k1_found = _k1_equivalent(est.lens["lambda_fitted"], f_s, 960, 600, (480.0, 300.0))
    assert k1_found == pytest.approx(k1, abs=0.04)
    assert est.pitch_deg == pytest.approx(truth["pitch_deg"], abs=1.0)
    assert est.roll_deg == pytest.approx(truth["roll_deg"], abs=1.0)
    assert est.vfov_deg == pytest.approx(truth["vfov_deg"], rel=0.08)
    if k1 == 0.0:
        assert est.pitch_deg == pytest.approx(plain.pitch_deg, abs=0.5)
    else:
        assert abs(est.pitch_deg - truth["pitch_deg"]) < abs(plain.pitch_deg - truth["pitch_deg"])


# ----------------------------------------------------------------------------- real frames


def _rgb(name: str) -> np.ndarray:
    return np.ascontiguousarray(cv2.imread(str(TUMTRAF / name))[..., ::-1])


@needs_tumtraf
@pytest.mark.parametrize("frame", [SOUTH1, SOUTH2], ids=["south1", "south2"])
def test_real_frames_with_the_lens_estimate(frame: tuple[str, str]) -> None:
    """Both within issue 13's targets (bench_calib_geometric, geometric_lens); the lens
    each frame's segments tell is slight (OpenCV k1 -0.03 and +0.01)."""
    truth = tumtraf_truth(TUMTRAF / frame[1], TUMTRAF / "s110_lidar_ouster_south.json")
    est = estimate_geometric(_rgb(frame[0]), config=LENS)
    assert est.status == "ok" and est.lens is not None and est.vfov_deg is not None
    assert abs(est.lens["k1_equivalent"]) < 0.06
    assert abs(est.pitch_deg - truth["pitch_deg"]) <= 2.0
    assert abs(est.roll_deg - truth["roll_deg"]) <= 2.0
    assert abs(est.vfov_deg / truth["vfov_deg"] - 1.0) <= 0.15


@needs_tumtraf
def test_a_barrel_added_to_a_real_frame_is_recovered() -> None:
    """The south2 frame seen once more through OpenCV k1 = -0.1 (f = 1400 px, about the
    centre): the estimate moves by that lens (within 0.03)."""
    rgb = _rgb(SOUTH2[0])
    map_x, map_y, pad = _lens_map(-0.1, 1400.0, rgb.shape[1], rgb.shape[0])
    bent = cv2.remap(rgb, map_x - pad[0], map_y - pad[1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
    base = estimate_geometric(rgb, config=LENS).lens
    more = estimate_geometric(np.ascontiguousarray(bent), config=LENS).lens
    assert base is not None and more is not None and more["status"] == "estimated"
    # k1 at each fit's own focal: compare at the true focal instead

    def k1(lam: float) -> float:
        return _k1_equivalent(lam, 1400.0 / 1920.0, 1920, 1200, (960.0, 600.0))

    moved = k1(more["lambda_fitted"]) - k1(base["lambda_fitted"])
    assert moved == pytest.approx(-0.1, abs=0.03)


@needs_tumtraf
def test_rotation_moves_roll_with_the_lens_estimate() -> None:
    rgb = _rgb(SOUTH1[0])
    base = estimate_geometric(rgb, config=LENS)
    for angle in (8.0, -8.0):
        est = estimate_geometric(_rotate_inscribed(rgb, angle), config=LENS)
        assert est.roll_deg - base.roll_deg == pytest.approx(-angle, abs=1.5)


def test_horizon_row_through_the_lens() -> None:
    """With a lens the horizon of the undistorted image is carried back into the image: at
    the centre column its row is the division model's image of the straight line's row;
    without one it is the straight line's."""
    cam = _cam(-0.17)
    seg = _lens_segments(cam, (35.0, 120.0))
    est = estimate_from_segments(seg, 1920, 1200, config=LENS)
    plain = estimate_from_segments(seg, 1920, 1200)
    assert est.lens is not None and est.lens["lambda"] is not None
    hz = est.horizon_px()
    assert hz is not None
    straight = 0.5 * (hz[0][1] + hz[1][1])
    ideal = np.array([[0.0, (straight - 600.0) / 1920.0]])
    seen = division_distort(ideal, est.lens["lambda"])[0, 1] * 1920.0 + 600.0
    assert est.image_row_of_horizon(960.0) == pytest.approx(seen, abs=0.5)
    # the true horizon row at the centre column, through the camera's lens
    true_row = cam.distorted_pixels(np.array([960.0, cam.horizon_row(np.array([960.0]))[0]]))[1]
    assert abs(est.image_row_of_horizon(960.0) - true_row) < abs(
        plain.image_row_of_horizon(960.0) - true_row
    )
    phz = plain.horizon_px()
    assert phz is not None
    assert plain.image_row_of_horizon(960.0) == pytest.approx(0.5 * (phz[0][1] + phz[1][1]))


def test_cli_lens_option(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``calibrate-image --lens estimate`` reports the lens; the default output has none;
    a wrong value or the option with the network is refused."""
    from typer.testing import CliRunner

    from roadsync.cli import app

    rgb = render_scene(SceneParams(18.0, 2.0, 50.0, 8.0, 20.0, seed=5, k1=-0.12), 1280, 800)
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    run = CliRunner().invoke
    plain = run(app, ["calibrate-image", str(image), "--json"])
    assert plain.exit_code in (0, 3), plain.output
    assert "lens" not in json.loads(plain.stdout)
    lensed = run(app, ["calibrate-image", str(image), "--json", "--lens", "estimate"])
    assert lensed.exit_code in (0, 3), lensed.output
    found = json.loads(lensed.stdout)["lens"]
    assert found["status"] == "estimated", found
    assert found["k1_equivalent"] == pytest.approx(-0.12, abs=0.04)
    bad = run(app, ["calibrate-image", str(image), "--lens", "fisheye"])
    assert bad.exit_code == 2 and "--lens" in bad.output
    net = run(app, ["calibrate-image", str(image), "--method", "network", "--lens", "estimate"])
    assert net.exit_code == 2 and "--method geometric" in net.output


@pytest.mark.parametrize("lens", ["none", "estimate"])
def test_degenerate_segments_give_an_answer_not_an_exception(lens: str) -> None:
    """Segments without a length, with NaN or inf ends, or none at all: an estimate (or
    a refusal), never an exception; a refused camera never reports a lens as estimated."""
    seg = _lens_segments(_cam(-0.12), (35.0, 120.0))
    cfg = GeometricConfig(lens=lens)
    zero = seg.copy()
    zero[: int(0.6 * len(zero)), 2:] = zero[: int(0.6 * len(zero)), :2]
    bad = seg.copy()
    bad[::7] = np.nan
    bad[::9] = np.inf
    for s in (zero, bad, seg[:3], np.zeros((0, 4))):
        est = estimate_from_segments(s, 1920, 1200, config=cfg)
        json.dumps(est.to_dict())
        if est.status != "ok" and est.lens is not None:
            assert est.lens["status"] != "estimated"
