"""roadsync fuse on a generated scene: outputs, metrics against the truth, the map page."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from roadsync.cli import app
from roadsync.fuse.metrics import MotConfig, in_view_vehicles, mot_metrics, seen_vehicles
from roadsync.sim.truth_eval import Truth, oracle_camera

pytestmark = pytest.mark.slow
CAMS = ("cam-east", "cam-north", "cam-south", "cam-west")
CHROMIUM = next(
    (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)),
    None,
)


def _fuse(scene: Path, out: Path, dest: Path, *extra: str, cams=CAMS) -> object:
    args = ["fuse", str(out), "--out", str(dest)]
    for c in cams:
        args += ["--tracks", f"{c}={scene / f'{c}.csv'}"]
    return CliRunner().invoke(app, [*args, *extra])


@pytest.fixture(scope="module")
def fused(scene: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    site, out = scene
    dest = tmp_path_factory.mktemp("fused") / "fused.parquet"
    res = _fuse(site, out, dest, "--evaluate", str(site))
    assert res.exit_code == 0, res.output
    assert "IDF1" in res.output
    return dest


def test_outputs_are_geoparquet_and_geojson(fused: Path) -> None:
    import shapely

    table = pq.read_table(fused)
    geo = json.loads(table.schema.metadata[b"geo"])
    assert geo["primary_column"] == "geometry"
    assert geo["columns"]["geometry"]["encoding"] == "WKB"
    df = table.to_pandas()
    pts = shapely.from_wkb(df["geometry"].to_numpy())
    np.testing.assert_allclose(shapely.get_x(pts), df["lon"], atol=1e-9)  # x is longitude
    np.testing.assert_allclose(shapely.get_y(pts), df["lat"], atol=1e-9)
    # one vehicle at a time step at most once
    assert not df.duplicated(["global_id", "timestamp"]).any()
    gj = json.loads(fused.with_suffix(".geojson").read_text())
    feats = {f["properties"]["global_id"]: f for f in gj["features"]}
    assert set(feats) == set(df["global_id"].unique())
    f = next(f for f in gj["features"] if f["geometry"]["type"] == "LineString")
    lon, lat = f["geometry"]["coordinates"][0]
    first = df[df["global_id"] == f["properties"]["global_id"]].sort_values("timestamp").iloc[0]
    assert abs(lon - first["lon"]) < 1e-7 and abs(lat - first["lat"]) < 1e-7
    assert not list(fused.parent.glob(".*.tmp"))


def test_fused_tracks_against_the_truth(scene: tuple[Path, Path], fused: Path) -> None:
    site, _ = scene
    m = json.loads(fused.with_suffix(".metrics.json").read_text())
    assert m["truth"] == "in_view" and "detected_only" in m
    # the targets, against the vehicles in a true camera's view within 60 m of it
    assert m["idf1"] >= 0.9, m
    assert m["mota"] >= 0.9, m
    assert 0.05 < m["rmse_m"] <= 0.6 and m["rmse_m"] <= m["rmse_wide_m"] <= 0.8, m
    # IDF1 alone would let a few wrong merges through: no fused vehicle may hold camera
    # tracks of two true vehicles (unless a camera's own track already does: a tracker's
    # id switch)
    fused_df = pq.read_table(fused).to_pandas()
    mixed, vehicles = _mixed_vehicles(Truth(site), fused_df)
    assert mixed == 0, (mixed, vehicles)
    assert vehicles >= 20
    # fusion beats the same tracks unfused: every camera's track its own vehicle
    truth = Truth(site)
    cfg = MotConfig()
    from roadsync.fuse import AssociationConfig, make_tracklets
    from roadsync.fuse.sources import camera_rows, site_plane
    from roadsync.io import read_cameras_json

    cams = read_cameras_json(scene[1] / "cameras.json")
    plane = site_plane(cams)
    rows = pd.concat([camera_rows(site / f"{c}.csv", cams[c], plane, c) for c in CAMS])
    tr = make_tracklets(rows, AssociationConfig())
    rep = np.repeat(np.arange(len(tr)), tr.k1 - tr.k0 + 1)
    lat, lon = plane.geodetic(tr.en[:, 0], tr.en[:, 1])
    k = tr.k0[rep] + (np.arange(len(rep)) - tr.start[rep])
    base = pd.DataFrame({"timestamp": k * 0.1, "track": rep, "lat": lat, "lon": lon})
    b = mot_metrics(base, truth, cfg)
    assert b["mota"] < m["mota"] - 0.3 and b["idf1"] < m["idf1"] - 0.2


def _mixed_vehicles(truth: Truth, fused: pd.DataFrame) -> tuple[int, int]:
    """(fused vehicles whose camera tracks belong to two or more true vehicles, fused
    vehicles with a camera track of a true one); a camera track that itself holds two
    true vehicles is left out."""
    owner: dict[str, int] = {}
    for c in CAMS:
        ids = truth.camera_ids(c)
        ids = ids[ids["vehicle_id"] >= 0]
        for tid, vids in ids.groupby("track_id")["vehicle_id"]:
            if vids.nunique() == 1:
                owner[f"{c}:{tid}"] = int(vids.iloc[0])
    mixed = total = 0
    for _, srcs in fused.groupby("global_id")["sources"]:
        keys = {k for row in srcs for k in str(row).split(";") if k}
        vs = {owner[k] for k in keys if k in owner}
        total += bool(vs)
        mixed += len(vs) > 1
    return mixed, total


def test_the_scored_truth_is_what_the_true_cameras_see(scene) -> None:
    """The in-view truth: independent of the detections, in no camera's image is never
    scored, and the vehicles detected fill most of it but not all (a miss there counts)."""
    site, _ = scene
    truth = Truth(site)
    cfg = MotConfig()
    view = in_view_vehicles(truth, cfg)
    scored = view[view["scored"]]
    assert len(scored) > 1000
    # every scored position is in a true camera's image within 60 m of its pole
    p = np.c_[scored[["east_m", "north_m"]].to_numpy(), np.zeros(len(scored))]
    seen_by = np.zeros(len(p), bool)
    for c in CAMS:
        cam = oracle_camera(truth, c)
        t = truth.meta["cameras"][c]
        uv = cam.pinhole().with_(east_m=t["east_m"], north_m=t["north_m"]).project(p)
        near = np.hypot(p[:, 0] - t["east_m"], p[:, 1] - t["north_m"]) <= cfg.max_dist_m
        seen_by |= near & (uv >= 0).all(1) & (uv[:, 0] <= cam.width) & (uv[:, 1] <= cam.height)
    assert seen_by.all()
    # the truth itself scores perfectly; the detected vehicles alone miss the rest
    lat, lon = truth.plane.geodetic(scored["east_m"].to_numpy(), scored["north_m"].to_numpy())
    hyp = pd.DataFrame(
        {"timestamp": scored["k"] * 0.1, "track": scored["vehicle_id"], "lat": lat, "lon": lon}
    )
    m = mot_metrics(hyp, truth, cfg, seen=view)
    assert m["mota"] == pytest.approx(1.0) and m["idf1"] == pytest.approx(1.0)
    det = seen_vehicles(truth, cfg)
    det_keys = set(zip(det["k"], det["vehicle_id"], strict=True))
    was_detected = np.array(
        [k in det_keys for k in zip(scored["k"], scored["vehicle_id"], strict=True)]
    )
    assert 0.5 < was_detected.mean() < 1.0
    m2 = mot_metrics(hyp[was_detected], truth, cfg, seen=view)
    assert m2["num_misses"] == (~was_detected).sum() and m2["num_false_positives"] == 0


def test_the_truth_itself_scores_perfectly_and_an_id_swap_does_not(scene) -> None:
    site, _ = scene
    truth = Truth(site)
    cfg = MotConfig()
    seen = seen_vehicles(truth, cfg)
    lat, lon = truth.plane.geodetic(seen["east_m"].to_numpy(), seen["north_m"].to_numpy())
    hyp = pd.DataFrame(
        {"timestamp": seen["k"] * cfg.step_s, "track": seen["vehicle_id"], "lat": lat, "lon": lon}
    )
    m = mot_metrics(hyp, truth, cfg, seen=seen)
    assert m["mota"] == pytest.approx(1.0) and m["idf1"] == pytest.approx(1.0)
    assert m["rmse_m"] < 1e-3 and m["num_switches"] == 0 and m["rmse_wide_m"] < 1e-3
    # two vehicles swap ids half-way and every position moves 0.5 m east
    ids = hyp["track"].unique()[:2]
    late = hyp["timestamp"] > hyp["timestamp"].median()
    swap = hyp["track"].map({ids[0]: ids[1], ids[1]: ids[0]}).fillna(hyp["track"])
    hyp.loc[late, "track"] = swap[late].astype(int)
    en = truth.plane.enu(hyp["lat"], hyp["lon"]) + np.array([0.5, 0.0])
    hyp["lat"], hyp["lon"] = truth.plane.geodetic(en[:, 0], en[:, 1])
    m2 = mot_metrics(hyp, truth, cfg, seen=seen)
    assert m2["idf1"] < 1.0 and m2["num_switches"] >= 1
    assert m2["rmse_m"] == pytest.approx(0.5, abs=0.01)
    # 3 m off: beyond the gate (no match), within the wide one (its RMSE sees it)
    en = truth.plane.enu(hyp["lat"], hyp["lon"]) + np.array([2.5, 0.0])
    hyp["lat"], hyp["lon"] = truth.plane.geodetic(en[:, 0], en[:, 1])
    m3 = mot_metrics(hyp, truth, cfg, seen=seen)
    assert m3["num_matches"] < 0.05 * m["num_matches"]
    assert m3["rmse_wide_m"] == pytest.approx(3.0, abs=0.3)


def test_report_gains_the_fused_view_and_map(scene: tuple[Path, Path], fused: Path) -> None:
    _, out = scene
    res = CliRunner().invoke(app, ["report", str(out), "--fused", str(fused)])
    assert res.exit_code == 0, res.output
    page = (out / "report.html").read_text()
    assert "Fused tracks" in page and "report/map.html" in page
    assert (out / "report" / "fused.png").is_file() and (out / "report" / "map.html").is_file()


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed")
def test_map_page_renders_offline(fused: Path, tmp_path: Path) -> None:
    from matplotlib.image import imread

    page = fused.with_suffix(".html")
    text = page.read_text()
    assert "L.map(" in text and "roadsync-offline" in text  # folium map and its fallback
    shot = tmp_path / "map.png"
    assert CHROMIUM is not None
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--no-first-run",
        "--hide-scrollbars",
        f"--user-data-dir={tmp_path / 'profile'}",
        f"--screenshot={shot}",
        "--window-size=1000,1100",
        page.resolve().as_uri(),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=False)
    assert shot.is_file(), res.stderr[-2000:]
    img = imread(str(shot))[..., :3]
    assert (img < 0.9).any(axis=-1).mean() > 0.05, "the map page is (nearly) blank"
    sat = img.max(axis=-1) - img.min(axis=-1)
    assert (sat > 0.3).mean() > 0.002, "no coloured tracks or cameras drawn"


def test_bad_inputs_are_refused_and_nothing_written(scene, tmp_path: Path) -> None:
    site, out = scene
    dest = tmp_path / "f.parquet"
    res = _fuse(site, out, dest, cams=("cam-nowhere",))
    assert res.exit_code == 2 and "cam-nowhere" in res.output
    bad = tmp_path / "loc.csv"
    bad.write_text("timestamp,track_id,lat,lon\n0.0,1,30.2,120.1\n0.1,1,95.0,120.1\n")
    res = CliRunner().invoke(
        app, ["fuse", str(out), "--tracks", f"cam-east={bad}", "--out", str(dest)]
    )
    assert res.exit_code == 2
    assert "row 2" in res.output and "'lat'" in res.output
    res = CliRunner().invoke(app, ["fuse", str(out), "--tracks", "=x.csv", "--out", str(dest)])
    assert res.exit_code == 2
    assert not list(tmp_path.iterdir())[1:] and not dest.exists()


def test_localised_input_gives_the_same_vehicles(scene, fused: Path, tmp_path: Path) -> None:
    site, out = scene
    loc = tmp_path / "east.parquet"
    res = CliRunner().invoke(
        app,
        ["localize", "--cameras", str(out / "cameras.json"), "--camera", "cam-east",
         "--tracks", str(site / "cam-east.csv"), "--out", str(loc)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    dest = tmp_path / "f.parquet"
    args = ["fuse", str(out), "--out", str(dest), "--tracks", f"cam-east={loc}"]
    for c in CAMS[1:]:
        args += ["--tracks", f"{c}={site / f'{c}.csv'}"]
    assert CliRunner().invoke(app, args).exit_code == 0
    a, b = pq.read_table(dest).to_pandas(), pq.read_table(fused).to_pandas()
    assert a["global_id"].nunique() == b["global_id"].nunique()
    np.testing.assert_allclose(a["lat"], b["lat"], atol=1e-6)
