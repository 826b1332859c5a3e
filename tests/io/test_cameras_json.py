"""cameras.json: round trip, OpenCV matrices usable by hand, atomic writes, failures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roadsync.errors import InputError
from roadsync.io.cameras_json import (
    CalibratedCamera,
    read_cameras_json,
    write_cameras_json,
    write_json_atomic,
)

CAM = CalibratedCamera(
    id="cam-east",
    lat=30.2741,
    lon=120.1551,
    width=1920,
    height=1080,
    height_m=8.31,
    heading_deg=268.9,
    pitch_deg=9.7,
    roll_deg=0.4,
    focal_px=1710.2,
    cx=955.0,
    cy=545.0,
    time_offset_s=0.25,
    fit={"matched_tracks": 12, "points": 1840, "rmse_m": 0.61, "status": "ok"},
)


def test_round_trip(tmp_path: Path) -> None:
    other = CalibratedCamera(
        id="cam-2",
        lat=-33.9,
        lon=151.2,
        width=1280,
        height=720,
        height_m=6.0,
        heading_deg=45.0,
        pitch_deg=12.0,
        roll_deg=-1.0,
        focal_px=900.0,
        cx=640.0,
        cy=360.0,
        model="paper-lphi",
    )
    p = write_cameras_json(tmp_path / "cameras.json", "site-1", {"cam-east": CAM, "cam-2": other})
    back = read_cameras_json(p)
    assert back == {"cam-east": CAM, "cam-2": other}
    data = json.loads(p.read_text())
    assert data["site"] == "site-1"
    assert isinstance(data["roadsync"], str)
    d = data["cameras"]["cam-east"]
    assert d["vfov_deg"] == pytest.approx(CAM.vfov_deg)
    assert d["model"] == "pinhole-ground-plane"
    assert d["time_offset_s"] == 0.25


def test_heading_written_in_range(tmp_path: Path) -> None:
    cam = CalibratedCamera(
        id="c",
        lat=0.0,
        lon=0.0,
        width=100,
        height=100,
        height_m=5.0,
        heading_deg=-30.0,
        pitch_deg=10.0,
        roll_deg=0.0,
        focal_px=100.0,
        cx=50.0,
        cy=50.0,
    )
    p = write_cameras_json(tmp_path / "c.json", "s", {"c": cam})
    assert json.loads(p.read_text())["cameras"]["c"]["heading_deg"] == pytest.approx(330.0)


def test_opencv_matrices_back_project_like_ground_from_pixel(tmp_path: Path) -> None:
    p = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAM})
    d = json.loads(p.read_text())["cameras"]["cam-east"]
    K = np.array(d["K"])
    R = np.array(d["R_enu_to_cam"])
    t = np.array(d["t_enu_to_cam"])
    assert K.shape == (3, 3) and R.shape == (3, 3) and t.shape == (3,)
    rng = np.random.default_rng(0)
    uv = np.stack([rng.uniform(0, 1920, 50), rng.uniform(700, 1080, 50)], -1)
    # as an OpenCV user would: camera centre C = -R^T t, ray = R^T K^-1 [u, v, 1]
    centre = -R.T @ t
    rays = (R.T @ np.linalg.inv(K) @ np.column_stack([uv, np.ones(50)]).T).T
    lam = -centre[2] / rays[:, 2]  # meet the road plane z = 0 (frame anchored on the road)
    assert (lam > 0).all()
    ground = centre + lam[:, None] * rays
    np.testing.assert_allclose(centre, [0.0, 0.0, CAM.height_m], atol=1e-12)
    np.testing.assert_allclose(ground, CAM.pinhole().ground_from_pixel(uv), atol=1e-6)
    # and forwards: x_cam = R x + t, then K
    x_cam = ground @ R.T + t
    proj = x_cam @ K.T
    np.testing.assert_allclose(proj[:, :2] / proj[:, 2:3], uv, atol=1e-6)


def test_atomic_write_leaves_no_temp_files(tmp_path: Path) -> None:
    p = write_cameras_json(tmp_path / "out" / "cameras.json", "s", {"cam-east": CAM})
    assert sorted(x.name for x in p.parent.iterdir()) == ["cameras.json"]
    write_cameras_json(p, "s", {"cam-east": CAM})  # overwrite
    assert sorted(x.name for x in p.parent.iterdir()) == ["cameras.json"]


def test_failing_write_leaves_old_file_untouched(tmp_path: Path) -> None:
    p = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAM})
    before = p.read_bytes()
    bad = CalibratedCamera(**{**CAM.__dict__, "fit": {"status": "ok", "oops": object()}})
    with pytest.raises(TypeError):
        write_cameras_json(p, "s", {"cam-east": bad})
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cameras.json"]
    with pytest.raises(TypeError):
        write_json_atomic(p, {"x": {1, 2}})
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cameras.json"]


def test_nan_becomes_null(tmp_path: Path) -> None:
    p = write_json_atomic(
        tmp_path / "m.json",
        {
            "a": float("nan"),
            "b": [1.0, float("inf")],
            "c": np.float64("nan"),
            "d": np.int64(3),
            "e": {"f": -np.inf},
        },
    )
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": None, "d": 3, "e": {"f": None}}
    cam = CalibratedCamera(
        **{**CAM.__dict__, "fit": {"status": "degraded", "rmse_m": float("nan")}}
    )
    q = write_cameras_json(tmp_path / "cameras.json", "s", {"c": cam})
    assert json.loads(q.read_text())["cameras"]["c"]["fit"]["rmse_m"] is None


def test_failed_cameras_under_failed_and_skipped(tmp_path: Path) -> None:
    failed = {"cam-west": {"status": "failed", "reason": "no matched tracks"}}
    p = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAM}, failed)
    data = json.loads(p.read_text())
    assert list(data["cameras"]) == ["cam-east"]
    assert data["failed"] == failed
    assert list(read_cameras_json(p)) == ["cam-east"]
    # a failed entry left inside "cameras" (no lat) is skipped too
    data["cameras"]["cam-west"] = failed["cam-west"]
    p.write_text(json.dumps(data))
    assert list(read_cameras_json(p)) == ["cam-east"]
    q = write_cameras_json(tmp_path / "none.json", "s", {})
    assert "failed" not in json.loads(q.read_text())
    assert read_cameras_json(q) == {}


@pytest.mark.parametrize(
    "key", ["lat", "lon", "width", "height", "height_m", "heading_deg", "pitch_deg", "focal_px"]
)
def test_missing_key_refused(tmp_path: Path, key: str) -> None:
    p = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAM})
    data = json.loads(p.read_text())
    if key == "lat":
        data["cameras"]["cam-east"][key] = None
    else:
        del data["cameras"]["cam-east"][key]
    p.write_text(json.dumps(data))
    with pytest.raises(InputError) as exc:
        read_cameras_json(p)
    assert exc.value.file == str(p)
    assert exc.value.column == key
    assert repr(key) in str(exc.value) and str(p) in str(exc.value)


def test_bad_model_refused(tmp_path: Path) -> None:
    p = write_cameras_json(tmp_path / "cameras.json", "s", {"cam-east": CAM})
    data = json.loads(p.read_text())
    data["cameras"]["cam-east"]["model"] = "fisheye"
    p.write_text(json.dumps(data))
    with pytest.raises(InputError, match="fisheye") as exc:
        read_cameras_json(p)
    assert exc.value.file == str(p)
    assert exc.value.column == "model"
    assert "'model'" in str(exc.value)


def test_bad_files_refused(tmp_path: Path) -> None:
    missing = tmp_path / "none.json"
    with pytest.raises(InputError, match="does not exist") as exc:
        read_cameras_json(missing)
    assert exc.value.file == str(missing)
    p = tmp_path / "broken.json"
    p.write_text('{"cameras": {\n  "a": [1,\n}')
    with pytest.raises(InputError, match="not valid JSON") as exc:
        read_cameras_json(p)
    assert exc.value.file == str(p) and exc.value.row == 3
    p.write_text('{"site": "s"}')
    with pytest.raises(InputError) as exc:
        read_cameras_json(p)
    assert exc.value.column == "cameras"
