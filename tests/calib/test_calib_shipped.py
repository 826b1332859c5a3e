"""The model shipped in roadsync/calib/models: signs, error bands, CLI, the TUMTraf frame."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")
cv2 = pytest.importorskip("cv2")
torch.set_num_threads(1)

from roadsync.calib import CalibEstimate, estimate_from_image  # noqa: E402
from roadsync.calib.infer import default_model_path  # noqa: E402
from roadsync.calib.render import SceneParams, render_scene, sample_params  # noqa: E402

pytestmark = pytest.mark.skipif(
    not default_model_path().is_file(), reason="the shipped calibration model is not built"
)

TUMTRAF = Path(__file__).resolve().parents[3] / "shared" / "data" / "tumtraf"


def _scene(pitch: float, roll: float, vfov: float, seed: int = 11) -> np.ndarray:
    p = SceneParams(
        pitch_deg=pitch, roll_deg=roll, vfov_deg=vfov, height_m=7.0, road_angle_deg=10.0, seed=seed
    )
    return render_scene(p, 400, 240)


def test_signs_on_rendered_scenes_of_known_truth() -> None:
    """Pitch down comes out positive and ordered; clockwise roll comes out positive."""
    down = [estimate_from_image(_scene(15.0, 15.0, 50.0, seed=100 + s)) for s in range(3)]
    assert isinstance(down[0], CalibEstimate)
    assert np.mean([e.pitch_deg for e in down]) > 10.0
    assert np.mean([e.roll_deg for e in down]) > 8.0
    up = estimate_from_image(_scene(-5.0, 0.0, 45.0))
    assert up.pitch_deg < np.mean([e.pitch_deg for e in down]) - 10.0
    level = estimate_from_image(_scene(15.0, 0.0, 50.0, seed=100))
    assert abs(level.roll_deg) < 5.0


@pytest.mark.xfail(reason="known defect of the shipped model: negative roll reads as ~0 deg")
def test_negative_roll_is_detected() -> None:
    rolled = [estimate_from_image(_scene(15.0, -15.0, 50.0, seed=100 + s)) for s in range(3)]
    assert np.mean([e.roll_deg for e in rolled]) < -8.0


def test_held_out_error_bands() -> None:
    rng = np.random.default_rng(777)
    errs = []
    for _ in range(16):
        p = sample_params(rng)
        est = estimate_from_image(render_scene(p, 320, 200))
        errs.append(
            [est.pitch_deg - p.pitch_deg, est.roll_deg - p.roll_deg, est.vfov_deg - p.vfov_deg]
        )
    med = np.median(np.abs(errs), axis=0)
    assert med[0] < 6.0, med
    assert med[1] < 4.0, med
    assert med[2] < 15.0, med


def test_cli_calibrate_image(tmp_path) -> None:
    from typer.testing import CliRunner

    from roadsync.cli import app

    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), _scene(15.0, 0.0, 40.0)[..., ::-1])
    result = CliRunner().invoke(app, ["calibrate-image", str(image), "--method", "network"])
    assert result.exit_code == 0, result.output
    for key in ("pitch_deg", "roll_deg", "vfov_deg", "focal_px"):
        assert key in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame.png"]  # nothing written
    args = ["calibrate-image", str(image), "--method", "network", "--json", "--draw"]
    result = CliRunner().invoke(app, [*args, str(tmp_path / "drawn.jpg")])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["method"] == "network" and out["pitch_sigma_deg"] is None
    assert out["focal_px"] == pytest.approx(
        out["height"] / 2 / math.tan(math.radians(out["vfov_deg"]) / 2), rel=1e-3
    )
    drawn = cv2.imread(str(tmp_path / "drawn.jpg"))
    assert drawn is not None and drawn.shape == (240, 400, 3)


@pytest.mark.skipif(not TUMTRAF.is_dir(), reason="../shared/data/tumtraf is absent")
def test_tumtraf_frame_runs() -> None:
    est = estimate_from_image(TUMTRAF / "s110_camera_basler_south2_8mm.jpg")
    assert (est.width, est.height) == (1920, 1200)
    assert -34.5 < est.pitch_deg < 34.5 and 15.0 <= est.vfov_deg <= 120.3


def test_cli_calibrate_image_refuses_an_unreadable_image(tmp_path) -> None:
    from typer.testing import CliRunner

    from roadsync.cli import app

    bad = tmp_path / "not-an-image.png"
    bad.write_text("hello")
    result = CliRunner().invoke(app, ["calibrate-image", str(bad)])
    assert result.exit_code == 2
    assert "not-an-image.png" in result.output and "cannot be read" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["not-an-image.png"]
