"""SUMO traffic (roadsync.sim.sumo, the [city] extra): a 2x1 grid of signalised
junctions, 60 s of SUMO time; its states on the roads with plausible speeds and headings,
carried into each site's frame, and a site of it that synchronises against its truth."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.geometry.geodesy import wrap_deg
from roadsync.io.site import load_site
from roadsync.sim.truth_eval import Truth, localisation_errors, oracle_camera

HAVE_SUMO = importlib.util.find_spec("sumo") is not None
needs_sumo = pytest.mark.skipif(not HAVE_SUMO, reason="eclipse-sumo (roadsync[city]) not installed")

BLOCK, LANES, LANE_W = 300.0, 2, 3.5


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> tuple[pd.DataFrame, pd.DataFrame]:
    from roadsync.sim.sumo import SumoCity, run_sumo

    city = SumoCity(cols=2, rows=1, block_m=BLOCK, duration_s=60.0, warmup_s=60.0, seed=1)
    return run_sumo(city, tmp_path_factory.mktemp("sumo"))


@pytest.fixture(scope="module")
def sumo_city(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from roadsync.sim.sumo import SumoCity, simulate_sumo_city

    city = SumoCity(cols=2, rows=1, block_m=BLOCK, duration_s=60.0, warmup_s=60.0, seed=2)
    return simulate_sumo_city(tmp_path_factory.mktemp("sumo-city"), sites=1, seed=2, city=city)


@needs_sumo
def test_states_are_on_the_roads_with_plausible_motion(
    grid: tuple[pd.DataFrame, pd.DataFrame],
) -> None:
    junctions, states = grid
    assert len(junctions) == 2 and states["vehicle_id"].nunique() > 30
    assert set(np.round(np.diff(np.unique(states["timestamp"])), 6)) == {0.1}  # 10 Hz
    speed = states["speed_mps"].to_numpy()
    assert speed.min() >= 0.0 and speed.max() < 13.89 * 1.5
    assert (speed < 0.5).mean() > 0.02  # queues at the red lights
    # on a road: the footprint centre within the carriageway of a grid line
    lines_x = np.unique(junctions["x"])
    lines_y = np.unique(junctions["y"])
    dx = np.min(abs(states["x"].to_numpy()[:, None] - lines_x[None]), axis=1)
    dy = np.min(abs(states["y"].to_numpy()[:, None] - lines_y[None]), axis=1)
    off_road = np.minimum(dx, dy) - LANES * LANE_W
    short = states["length_m"].to_numpy() < 6.0
    assert np.all(off_road[short] <= 0.5)
    # a long vehicle's centre (front bumper - half its length along its heading) cuts
    # the corner in a turn
    assert np.all(off_road <= 0.25 * states["length_m"].to_numpy() + 0.5)
    # right-hand traffic: an eastbound vehicle away from junctions is south of its line
    far = np.min(abs(states["x"].to_numpy()[:, None] - lines_x[None]), axis=1) > 30.0
    heading = np.degrees(
        np.arctan2(states["front_x"] - states["x"], states["front_y"] - states["y"])
    )
    east = far & (abs(wrap_deg(heading.to_numpy() - 90.0)) < 5.0)
    off = lines_y[0] - states["y"].to_numpy()[east]
    assert east.sum() > 100 and np.all((off > 0) & (off < LANES * LANE_W))


@needs_sumo
def test_site_frame_keeps_the_motion(grid: tuple[pd.DataFrame, pd.DataFrame]) -> None:
    from roadsync.sim.sumo import site_traffic

    junctions, states = grid
    j = junctions.iloc[1]
    site = site_traffic(states, (j.x, j.y), (30.0, 120.0), BLOCK)
    assert len(site) > 1000
    assert site[["east_m", "north_m"]].abs().max().max() <= BLOCK + 1.0
    # the site plane at the junction against SUMO's plane: same offsets within 2 cm here
    near = states[(abs(states["x"] - j.x) <= BLOCK) & (abs(states["y"] - j.y) <= BLOCK)]
    near = near.sort_values(["timestamp", "vehicle_id"], kind="stable")
    assert np.allclose(site["east_m"], near["x"] - j.x, atol=0.02)
    assert np.allclose(site["north_m"], near["y"] - j.y, atol=0.02)
    # the heading is where the vehicle goes: against its displacement over 0.1 s
    site = site.sort_values(["vehicle_id", "timestamp"], kind="stable")
    g = site.groupby("vehicle_id")
    de, dn, dt = g["east_m"].diff(), g["north_m"].diff(), g["timestamp"].diff()
    moving = (dt.round(6) == 0.1) & (site["speed_mps"] > 3.0)
    course = np.degrees(np.arctan2(de[moving], dn[moving]))
    err = abs(wrap_deg(course - site["heading_deg"][moving]))
    assert moving.sum() > 1000 and np.median(err) < 1.0 and np.quantile(err, 0.95) < 10.0
    v = np.hypot(de[moving], dn[moving]) / 0.1
    assert np.median(abs(v - site["speed_mps"][moving])) < 0.5


@needs_sumo
@pytest.mark.slow
def test_sumo_site_synchronises_against_truth(sumo_city: Path) -> None:
    from roadsync.sync import SyncConfig
    from roadsync.sync.pipeline import load_reference, sync_camera

    manifest = yaml.safe_load(sumo_city.read_text())
    assert len(manifest["sites"]) == 1
    site_file = sumo_city.parent / manifest["sites"][0]
    site = load_site(site_file)
    assert 2 <= len(site.cameras) <= 8
    out = sync_camera(site, site.cameras[0], load_reference(site), SyncConfig())
    assert out.camera is not None and out.status == "ok"
    truth = Truth(site_file.parent)
    e = localisation_errors(truth, out.camera, max_dist_m=60.0)
    floor = localisation_errors(truth, oracle_camera(truth, site.cameras[0].id), max_dist_m=60.0)
    assert e["n"] > 500
    # the oracle (true camera) localises within ~0.3 m; the site's pole alone is 1 m off
    assert e["rmse_m"] < floor["rmse_m"] + 1.0


@needs_sumo
@pytest.mark.slow
def test_cli_writes_a_sumo_city(tmp_path: Path) -> None:
    args = ["simulate", "--preset", "city", "--traffic", "sumo", "--sites", "2"]
    res = CliRunner().invoke(app, [*args, "--duration", "10", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    manifest = yaml.safe_load((tmp_path / "city.yaml").read_text())
    assert len(manifest["sites"]) == 2
    cams, no_heading = [], 0
    for s in manifest["sites"]:
        data = yaml.safe_load((tmp_path / s).read_text())
        cams.append(len(data["cameras"]))
        no_heading += sum(c["initial"]["heading_deg"] is None for c in data["cameras"])
        assert data["reference"][0]["id"] == "lidar-1"
        assert (tmp_path / s).parent.joinpath("truth", "truth.json").is_file()
    assert all(2 <= n <= 8 for n in cams) and no_heading >= 1


def test_missing_sumo_names_the_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "sumo", None)  # import sumo raises ImportError
    res = CliRunner().invoke(
        app, ["simulate", "--preset", "city", "--traffic", "sumo", "--out", str(tmp_path)]
    )
    assert res.exit_code == 2 and "roadsync[city]" in res.output
    assert not (tmp_path / "city.yaml").exists()


def test_sumo_traffic_is_for_the_city_preset(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["simulate", "--traffic", "sumo", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--traffic" in res.output


def test_core_does_not_import_sumo(tmp_path: Path) -> None:
    code = (
        "import sys, roadsync, roadsync.cli, roadsync.sim, roadsync.sim.city, roadsync.demo\n"
        "from typer.testing import CliRunner\n"
        "r = CliRunner().invoke(roadsync.cli.app, ['simulate', '--duration', '5', '--out', "
        f"{str(tmp_path)!r}])\n"
        "assert r.exit_code == 0, r.output\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in "
        "('sumo', 'libsumo', 'traci', 'sumolib')]\n"
        "assert not bad, bad\nprint('clean')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "clean" in res.stdout, res.stdout + res.stderr


@needs_sumo
def test_sumo_writes_nothing_outside_its_work_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # randomTrips --validate writes routes.rou.xml into the working folder
    from roadsync.sim.sumo import SumoCity, run_sumo

    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    run_sumo(SumoCity(cols=2, rows=1, duration_s=5.0, warmup_s=5.0), Path("work"))
    assert list(cwd.iterdir()) == [cwd / "work"]
