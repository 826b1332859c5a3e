"""CST, the cascaded baseline (roadsync.sync.cst), next to PST on a short generated scene."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from roadsync.errors import RoadsyncError
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import (
    CameraEntry,
    InitialValues,
    ReferenceEntry,
    SensorEntry,
    Site,
    load_site,
)
from roadsync.sim import simulate_to
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import Truth, localisation_errors
from roadsync.sync import SyncConfig, sync_site
from roadsync.sync.common import CameraOutcome
from roadsync.sync.cst import (
    ChainPlan,
    _calibrated,
    footprint,
    footprint_chain,
    footprint_plan,
    pseudo_reference,
    pst_chain,
    sync_child,
    sync_site_cst,
)

FIT_S = 40.0


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The default intersection (seed 0, 60 s) fitted on its first 40 s by both methods."""
    work = Path(tmp_path_factory.mktemp("cst"))
    full = simulate_to(work / "full", "default", 0, duration_s=60.0)
    site = load_site(truncate_site(full.parent, work / "fit", FIT_S))
    pst = sync_site(site, SyncConfig(), jobs=2)
    cst = sync_site_cst(site, SyncConfig(), jobs=2)
    # a given chain is a path: the footprints' order reversed, each camera to the one before
    path = sync_site_cst(site, SyncConfig(), chain=footprint_chain(site)[::-1], jobs=2)
    return {"site": site, "truth": Truth(full.parent), "pst": pst, "cst": cst, "path": path}


def _rmse(scene: dict[str, Any], cam: Any) -> float:
    return float(localisation_errors(scene["truth"], cam, t_min=FIT_S, max_dist_m=60.0)["rmse_m"])


def test_chain_structure(scene: dict[str, Any]) -> None:
    """A tree: each camera joined to the chained camera it is expected to share the most
    vehicles with (no failure on this scene), one deeper than it."""
    site, cst = scene["site"], scene["cst"]
    chain = cst.extra["cst"]["chain"]
    shared = footprint_plan(site).shared
    assert shared is not None
    assert sorted(chain) == sorted(cst.outcomes)
    assert cst.method == "cst"
    depth: dict[str, int] = {}
    for k, cid in enumerate(chain):
        info = cst.outcomes[cid].fit["cst"]
        assert cst.outcomes[cid].status != "failed"
        assert cst.outcomes[cid].camera.fit["cst"] == info  # cameras.json's fit.cst
        if k == 0:
            assert info == {"depth": 0, "parent": None}
        else:
            p = info["parent"]
            assert p in chain[:k]
            assert shared[cid][p] == max(shared[cid][q] for q in chain[:k]) > 0
            assert info["depth"] == depth[p] + 1
        depth[cid] = info["depth"]


def test_parent_falls_back_to_the_next_best() -> None:
    """The planned parent, or with it failed the next best chained camera (ties: the
    shallower); a given chain is a path."""
    shared = {
        "a": {"a": 9.0, "b": 5.0, "c": 1.0, "d": 4.0},
        "b": {"a": 5.0, "b": 9.0, "c": 6.0, "d": 4.0},
        "c": {"a": 1.0, "b": 6.0, "c": 9.0, "d": 0.0},
        "d": {"a": 4.0, "b": 4.0, "c": 0.0, "d": 9.0},
    }
    plan = ChainPlan(["a", "b", "c", "d"], shared)
    depth = {"a": 0, "b": 1, "c": 2}
    assert plan.parent("c", ["a", "b"], depth) == "b"
    assert plan.parent("c", ["a"], depth) == "a"  # b failed
    assert plan.parent("d", ["a", "b", "c"], depth) == "a"  # a tie: the shallower
    assert plan.parent("d", [], depth) is None
    assert ChainPlan(["a", "b", "c"]).parent("c", ["a", "b"], depth) == "b"


def test_root_is_psts_calibration_and_order_needs_no_pst(scene: dict[str, Any]) -> None:
    """The default chain is the footprints' (nothing calibrated for it); its root is
    synchronised against the LiDAR exactly as PST synchronises it."""
    site, pst, cst = scene["site"], scene["pst"], scene["cst"]
    chain = cst.extra["cst"]["chain"]
    assert cst.extra["cst"]["order"] == "footprint"
    assert chain == footprint_chain(site)
    a, b = pst.outcomes[chain[0]].camera, cst.outcomes[chain[0]].camera
    for name in ("lat", "lon", "height_m", "heading_deg", "pitch_deg", "roll_deg", "focal_px"):
        assert getattr(b, name) == pytest.approx(getattr(a, name), abs=1e-6), name
    assert b.time_offset_s == pytest.approx(a.time_offset_s, abs=1e-6)


def test_pst_chain_root_is_most_matched(scene: dict[str, Any]) -> None:
    site, pst = scene["site"], scene["pst"]
    chain = pst_chain(site, pst)
    assert sorted(chain) == sorted(pst.outcomes)
    matched = {c: o.fit["matched_tracks"] for c, o in pst.outcomes.items()}
    assert matched[chain[0]] == max(matched.values())


def _entry(cid: str, heading: float | None, lat: float = 30.0, lon: float = 120.0) -> CameraEntry:
    initial = InitialValues(height_m=8.0, pitch_deg=12.0, vfov_deg=40.0, heading_deg=heading)
    return CameraEntry(
        id=cid, lat=lat, lon=lon, width=1920, height=1080, tracks=f"{cid}.csv", initial=initial
    )


def test_footprint_sector() -> None:
    """Ahead within the image's ground range: in; behind, beside, too near: out; with no
    heading, the ring weighted by the field of view's share of 360 degrees."""
    east = _entry("a", 90.0)
    pts = np.array([[30.0, 0.0], [-30.0, 0.0], [0.0, 30.0], [3.0, 0.0], [30.0, 5.0]])
    assert footprint(east, pts).tolist() == [1.0, 0.0, 0.0, 0.0, 1.0]
    blind = footprint(_entry("b", None), pts)
    hfov = np.degrees(2 * np.arctan(np.tan(np.radians(20.0)) * 1920 / 1080))
    assert blind.tolist() == pytest.approx([hfov / 360] * 3 + [0.0, hfov / 360])


def test_footprint_chain_follows_the_overlap() -> None:
    """Vehicles east of the poles: the camera that looks east is the root, the one that
    sees them from the side next, the one that looks away last (site order reversed)."""
    away = _entry("away", 270.0)
    side = _entry("side", 180.0, lat=30.0 + 30.0 / 111_000)  # 30 m north, looking south
    east = _entry("east", 90.0)
    site = Site(
        name="s", reference=[ReferenceEntry(id="l", tracks="l.csv")], cameras=[away, side, east]
    )
    plane = TangentPlane(30.0, 120.0)
    e, n = np.meshgrid(np.linspace(15.0, 45.0, 16), np.linspace(-5.0, 5.0, 6))
    lat, lon = plane.geodetic(e.ravel(), n.ravel())
    ref = pd.DataFrame({"lat": lat, "lon": lon})
    assert footprint_chain(site, ref) == ["east", "side", "away"]


def test_a_site_without_cameras_is_refused_by_name() -> None:
    """A site of radars and LiDARs only has nothing to cascade: a RoadsyncError that
    says so, not a crash in the planning."""
    radar = SensorEntry(id="r", kind="radar", lat=30.0, lon=120.0, tracks="r.csv")
    site = Site(
        name="s", reference=[ReferenceEntry(id="l", tracks="l.csv")], cameras=[], sensors=[radar]
    )
    with pytest.raises(RoadsyncError, match="cascades cameras"):
        sync_site_cst(site)


def test_a_failed_fit_is_no_parent() -> None:
    cam = object()  # a failed fit may carry its camera: never chained to
    assert not _calibrated(CameraOutcome("a", cam, {"status": "failed"}))  # type: ignore[arg-type]
    assert not _calibrated(CameraOutcome("a", None, {"status": "ok"}))
    assert _calibrated(CameraOutcome("a", cam, {"status": "degraded"}))  # type: ignore[arg-type]


def _rows(scene: dict[str, Any], *results: Any) -> list[tuple[int, float, float]]:
    """(depth, PST's RMSE, CST's RMSE) of every camera of each of ``results``."""
    pst = {c: _rmse(scene, o.camera) for c, o in scene["pst"].outcomes.items()}
    rows = []
    for res in results:
        for cid, o in res.outcomes.items():
            assert o.camera is not None
            rows.append((o.fit["cst"]["depth"], pst[cid], _rmse(scene, o.camera)))
    return rows


def test_links_are_calibrated_within_a_band_of_pst(scene: dict[str, Any]) -> None:
    """Every link, of the tree and down the path (depths 1-3), calibrated near PST's
    result: never much better than the camera registered to the LiDAR itself, and not
    metres off. (That the error grows with depth is measured, on a city, by
    benchmarks/bench_cst_city.py; that a link inherits its parent's error is the next
    test's.)"""
    rows = _rows(scene, scene["cst"], scene["path"])
    assert sorted({d for d, _, _ in rows}) == [0, 1, 2, 3]
    for depth, e_pst, e_cst in rows:
        if depth == 0:
            assert e_cst == pytest.approx(e_pst, abs=1e-6)
        assert e_pst - 0.4 <= e_cst < e_pst + 1.5


def test_pseudo_reference_in_contract(scene: dict[str, Any]) -> None:
    site, cst = scene["site"], scene["cst"]
    root = cst.extra["cst"]["chain"][0]
    entry = next(e for e in site.cameras if e.id == root)
    ref = pseudo_reference(site, entry, cst.outcomes[root].camera)
    for col in ("timestamp", "track_id", "lat", "lon", "heading_deg", "speed_mps"):
        assert col in ref and ref[col].notna().all(), col
    assert ref["track_id"].astype(str).str.startswith(root + ":").all()
    assert len(ref) > 1000


def test_child_follows_a_perturbed_parent(scene: dict[str, Any]) -> None:
    """Shift the parent's calibration 3 m north: the child, calibrated to it, follows."""
    site, cst = scene["site"], scene["cst"]
    chain = cst.extra["cst"]["chain"]
    entries = {e.id: e for e in site.cameras}
    parent, child = chain[0], chain[1]
    pcam = cst.outcomes[parent].camera
    plane = TangentPlane(pcam.lat, pcam.lon)
    lat, lon = plane.geodetic(0.0, 3.0)
    moved = dataclasses.replace(pcam, lat=float(lat), lon=float(lon))
    cfg = SyncConfig()
    base = sync_child(site, entries[child], entries[parent], pcam, cfg)
    pert = sync_child(site, entries[child], entries[parent], moved, cfg)
    assert base.camera is not None and pert.camera is not None
    # the unperturbed link is the one sync_site_cst made
    assert base.camera.lat == pytest.approx(cst.outcomes[child].camera.lat, abs=1e-9)
    east, north = np.asarray(
        TangentPlane(base.camera.lat, base.camera.lon).enu(pert.camera.lat, pert.camera.lon)
    ).ravel()[:2]
    assert north == pytest.approx(3.0, abs=0.6)
    assert abs(east) < 0.6
    assert _rmse(scene, pert.camera) > _rmse(scene, base.camera) + 1.5


def test_cli_method_cst(scene: dict[str, Any], tmp_path: Path) -> None:
    """``roadsync sync SITE --method cst``: cameras.json in the contract, with fit.cst."""
    from typer.testing import CliRunner

    from roadsync.cli import app
    from roadsync.io.cameras_json import read_cameras_json

    site_file = scene["site"].root / "site.yaml"
    out = tmp_path / "out"
    args = ["sync", str(site_file), "--out", str(out), "--method", "cst", "--jobs", "2"]
    res = CliRunner().invoke(app, [*args, "--no-report"])
    assert res.exit_code == 0, res.output
    cams = read_cameras_json(out / "cameras.json")
    cst = scene["cst"].outcomes
    assert {c: cams[c].fit["cst"] for c in cst} == {c: o.fit["cst"] for c, o in cst.items()}
    assert json.loads((out / "metrics.json").read_text())["method"] == "cst"
    bad = CliRunner().invoke(app, ["sync", str(site_file), "--out", str(out), "--method", "x"])
    assert bad.exit_code != 0 and "cst" in bad.output


def test_explicit_chain(scene: dict[str, Any]) -> None:
    """A given chain: only its root against the LiDAR (PST's fit of it), then the links."""
    site, pst, res = scene["site"], scene["pst"], scene["path"]
    chain = footprint_chain(site)[::-1]
    assert res.extra["cst"]["chain"] == chain
    assert res.extra["cst"]["order"] == "given"
    assert [res.outcomes[c].fit["cst"]["depth"] for c in chain] == [0, 1, 2, 3]
    a, b = pst.outcomes[chain[0]].camera, res.outcomes[chain[0]].camera
    assert b.heading_deg == pytest.approx(a.heading_deg, abs=1e-6)
    assert b.lat == pytest.approx(a.lat, abs=1e-9)
    assert all(o.status != "failed" for o in res.outcomes.values())
    with pytest.raises(ValueError, match="every camera"):
        sync_site_cst(site, SyncConfig(), chain=chain[:2])
