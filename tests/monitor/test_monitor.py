"""`roadsync monitor` end to end on a generated scene with a camera that is turned."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera, calibrations_of, read_cameras_file
from roadsync.io.site import load_site
from roadsync.localize.vehicles import localize_tracks
from roadsync.monitor.resync import refit, rotation_refit
from roadsync.sim import preset, simulate, write_site
from roadsync.sim.bump import CameraBump
from roadsync.sync import SyncConfig, sync_site, write_outputs

CHANGE_S = 150.0
LIVE_S = 360.0


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two cameras calibrated on 150 s of traffic; then 360 s of other traffic in which
    cam-north is panned by 0.3 deg at 150 s and cam-east left alone."""
    root = tmp_path_factory.mktemp("monitor")
    base = preset("default", 0)
    base = replace(base, cameras=base.cameras[:2], duration_s=150.0)
    site = write_site(simulate(base), root / "calib")
    out = write_outputs(sync_site(load_site(site), SyncConfig(), jobs=1), root / "calib-out")
    moved = replace(
        base, seed=1, duration_s=LIVE_S, bumps=(CameraBump("cam-north", CHANGE_S, pan_deg=0.3),)
    )
    live = write_site(simulate(moved), root / "live")
    return {"root": root, "cameras": out["cameras"], "site": live}


@pytest.fixture(scope="module")
def monitored(scene: dict[str, Path]) -> tuple[Path, str, int]:
    """``roadsync monitor`` run once over the live scene: (its out folder, its output,
    exit code), for every test of it (none depends on another's having run). With a
    re-fit on 90 s, the second re-fit comes once 180 s after the change are in, before
    the scene's end (360 s)."""
    out = scene["root"] / "mon"
    res = CliRunner().invoke(
        app,
        ["monitor", str(scene["site"]), "--cameras", str(scene["cameras"]), "--out", str(out),
         "--refit-s", "90", "--window-s", "240", "--learn", "100"],
    )  # fmt: skip
    return out, res.output, res.exit_code


@pytest.mark.slow
def test_a_turned_camera_is_found_and_resynchronised(
    scene: dict[str, Path], monitored: tuple[Path, str, int]
) -> None:
    out, output, code = monitored
    assert code == 0, output
    alerts = [json.loads(x) for x in (out / "alerts.jsonl").read_text().splitlines()]
    assert {a["camera"] for a in alerts} == {"cam-north"}  # no false alarm on cam-east
    assert [a["status"] for a in alerts] == ["detected", "resynchronised", "refined"]
    found, done, again = alerts
    assert found["statistic"].startswith("across")
    assert 0.0 <= found["time"] - CHANGE_S < 60.0
    assert abs(found["change_time"] - CHANGE_S) < 30.0
    assert done["changed"]["what"] == "pan"
    assert done["changed"]["pan_deg"] == pytest.approx(0.3, abs=0.15)
    # the second re-fit: on all the data since the change, from the same start
    assert done["refit_to"] - done["refit_from"] == pytest.approx(90.0)
    assert again["refit_from"] == done["refit_from"]
    assert again["refit_to"] - again["refit_from"] >= 180.0
    assert again["changed"]["what"] == "pan"
    assert again["changed"]["pan_deg"] == pytest.approx(0.3, abs=0.1)
    cams = read_cameras_file(out / "cameras.json")
    timeline = calibrations_of(cams, "cam-north", str(out / "cameras.json"))
    assert len(timeline) == 2  # the second re-fit replaces the first, valid from the change
    assert timeline[0].valid_to == timeline[1].valid_from == pytest.approx(found["change_time"])
    # cameras.json holds the second re-fit, not the first
    old = read_cameras_file(scene["cameras"]).cameras["cam-north"]
    turned = (timeline[1].heading_deg - old.heading_deg + 180.0) % 360.0 - 180.0
    assert turned == pytest.approx(again["changed"]["pan_deg"], abs=1e-9)
    assert timeline[1].fit["refit_of"]["valid_from"] == old.valid_from
    assert calibrations_of(cams, "cam-east")[0].valid_from is None  # untouched
    summary = json.loads((out / "monitor.json").read_text())
    assert summary["cameras"]["cam-east"]["state"] == "watching"
    assert summary["cameras"]["cam-east"]["false_alarms_per_year_claimed"] == 1.0
    residuals = pd.read_csv(out / "residuals.csv")
    assert set(residuals["camera"]) == {"cam-north", "cam-east"}
    # the window, not the history: at most the window's 240 s of rows (plus one read)
    ref_rows = len(pd.read_csv(scene["site"].parent / "lidar-1.csv"))
    assert summary["max_rows_held"] < 240.0 / LIVE_S * ref_rows + 20_000 < ref_rows


@pytest.mark.slow
def test_localize_across_the_change_uses_each_calibration(
    scene: dict[str, Path], monitored: tuple[Path, str, int]
) -> None:
    out, output, code = monitored
    assert code == 0, output
    cams = read_cameras_file(out / "cameras.json")
    _, new = calibrations_of(cams, "cam-north")
    truth_dir = scene["site"].parent
    tracks = pd.read_csv(truth_dir / "cam-north.csv")
    ids = pd.read_csv(truth_dir / "truth" / "cam-north_ids.csv")
    vehicles = pd.read_parquet(truth_dir / "truth" / "vehicles.parquet")
    pos = scene["root"] / "pos.csv"
    res = CliRunner().invoke(
        app,
        ["localize", "--cameras", str(out / "cameras.json"), "--camera", "cam-north",
         "--tracks", str(truth_dir / "cam-north.csv"), "--out", str(pos)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    got = pd.read_csv(pos, dtype={"flag": str})
    assert len(got) == len(tracks)
    truth = ids.assign(timestamp=ids["timestamp"].round(2)).merge(
        vehicles.assign(timestamp=vehicles["timestamp"].round(2))[
            ["timestamp", "vehicle_id", "lat", "lon"]
        ],
        how="left",
    )
    err = np.hypot(
        (got["lat"] - truth["lat"]) * 111_320.0,
        (got["lon"] - truth["lon"]) * 111_320.0 * np.cos(np.radians(truth["lat"])),
    )
    moving = (ids["kind"] == "moving").to_numpy()
    t = got["timestamp"].to_numpy()
    before = moving & (t < CHANGE_S - 5) & (t > 20)
    after = moving & (t > new.valid_from + 120.0)  # type: ignore[operator]
    rmse = [float(np.sqrt(np.nanmean(err[m] ** 2))) for m in (before, after)]
    assert rmse[1] < 1.5 * rmse[0] + 0.2, rmse


def _rmse(cal: CalibratedCamera, scene_dir: Path, cam_id: str, t0: float, t1: float) -> float:
    """RMS error (m) of ``cal``'s localised rows of moving vehicles in [t0, t1) site time
    against the true positions."""
    tracks = pd.read_csv(scene_dir / f"{cam_id}.csv")
    ids = pd.read_csv(scene_dir / "truth" / f"{cam_id}_ids.csv")
    vehicles = pd.read_parquet(scene_dir / "truth" / "vehicles.parquet")
    loc = localize_tracks(cal, tracks)
    truth = ids.assign(timestamp=ids["timestamp"].round(2)).merge(
        vehicles.assign(timestamp=vehicles["timestamp"].round(2))[
            ["timestamp", "vehicle_id", "lat", "lon"]
        ],
        how="left",
    )
    plane = TangentPlane(cal.lat, cal.lon)
    en = np.asarray(plane.enu(truth["lat"].to_numpy(float), truth["lon"].to_numpy(float)))
    err = np.hypot(en[:, 0] - loc["east_m"], en[:, 1] - loc["north_m"]).to_numpy()
    t = loc["timestamp"].to_numpy(float)
    sel = (ids["kind"] == "moving").to_numpy() & (t >= t0) & (t < t1) & np.isfinite(err)
    return float(np.sqrt(np.mean(err[sel] ** 2)))


def _after(scene_dir: Path, cal: CalibratedCamera, t0: float, t1: float) -> tuple:
    cam = pd.read_csv(scene_dir / f"{cal.id}.csv")
    t = cam["timestamp"].to_numpy(float) - cal.time_offset_s
    ref = pd.read_csv(scene_dir / "lidar-1.csv")
    r = ref["timestamp"].to_numpy(float)
    return cam[(t >= t0) & (t < t1)], ref[(r >= t0) & (r < t1)]


@pytest.mark.slow
def test_the_refit_after_a_pan_keeps_what_a_pan_does_not_change(scene: dict[str, Path]) -> None:
    """Re-fitted on the 120 s after a 0.3 deg pan: the pan found, the focal length and
    everything else of the old calibration kept, and the localisation error after it
    within 1.1 x of the old calibration's with the true change applied (the same rows),
    from the old calibration and from that truth alike."""
    old = read_cameras_file(scene["cameras"]).cameras["cam-north"]
    live = scene["site"].parent
    cam, ref = _after(live, old, CHANGE_S + 1.0, CHANGE_S + 121.0)
    new, fit = refit(old, cam, ref)
    assert new is not None, fit
    assert fit["method"] == "roadsync-refit" and fit["zoom_test"]["focal"] == "kept"
    assert new.heading_deg - old.heading_deg == pytest.approx(0.3, abs=0.03)
    assert new.pitch_deg == pytest.approx(old.pitch_deg, abs=0.05)
    for key in ("lat", "lon", "height_m", "focal_px", "cx", "cy", "aspect", "dist", "box_bias"):
        assert getattr(new, key) == getattr(old, key), key
    assert new.time_offset_s == old.time_offset_s
    # the old calibration's predicted error, with the re-fit's own added: never smaller
    old_rms, new_rms = old.fit["uncertainty"]["rms_m"], fit["uncertainty"]["rms_m"]
    assert all(b >= a for a, b in zip(old_rms, new_rms, strict=True))
    truth = replace(old, heading_deg=old.heading_deg + 0.3)
    start_at_truth, _ = rotation_refit(old, cam, ref, start=truth)
    assert start_at_truth is not None
    span = (CHANGE_S + 120.0, LIVE_S)
    oracle = _rmse(truth, live, "cam-north", *span)
    for got in (new, start_at_truth):
        assert _rmse(got, live, "cam-north", *span) <= 1.1 * oracle


@pytest.mark.slow
def test_the_refit_after_a_zoom_re_estimates_the_focal_length(scene: dict[str, Path]) -> None:
    """A 5 % zoom: the focal length re-estimated (the zoom within 0.5 %), the angles
    kept within 0.1 deg, the error after it within 1.1 x of the true change's."""
    old = read_cameras_file(scene["cameras"]).cameras["cam-east"]
    base = preset("default", 0)
    zoomed = replace(
        base,
        cameras=base.cameras[1:2],
        seed=2,
        duration_s=220.0,
        bumps=(CameraBump("cam-east", 20.0, zoom=1.05),),
    )
    live = write_site(simulate(zoomed), scene["root"] / "zoom")
    cam, ref = _after(live.parent, old, 21.0, 141.0)
    new, fit = refit(old, cam, ref)
    assert new is not None, fit
    assert fit["zoom_test"]["focal"] == "re-estimated"
    assert 100.0 * (new.focal_px / old.focal_px - 1.0) == pytest.approx(5.0, abs=0.5)
    assert new.heading_deg == pytest.approx(old.heading_deg, abs=0.1)
    assert new.pitch_deg == pytest.approx(old.pitch_deg, abs=0.1)
    truth = replace(old, focal_px=old.focal_px * 1.05)
    span = (140.0, 220.0)
    assert _rmse(new, live.parent, "cam-east", *span) <= 1.1 * _rmse(
        truth, live.parent, "cam-east", *span
    )
