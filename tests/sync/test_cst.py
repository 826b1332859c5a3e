"""CST, the cascaded baseline (roadsync.sync.cst), next to PST on a short generated scene."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sim.split import truncate_site
from roadsync.sim.truth_eval import Truth, localisation_errors
from roadsync.sync import SyncConfig, sync_site
from roadsync.sync.cst import pseudo_reference, sync_child, sync_site_cst

FIT_S = 40.0


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The default intersection (seed 0, 60 s) fitted on its first 40 s by both methods."""
    work = Path(tmp_path_factory.mktemp("cst"))
    full = simulate_to(work / "full", "default", 0, duration_s=60.0)
    site = load_site(truncate_site(full.parent, work / "fit", FIT_S))
    pst = sync_site(site, SyncConfig(), jobs=2)
    cst = sync_site_cst(site, SyncConfig(), jobs=2)
    return {"site": site, "truth": Truth(full.parent), "pst": pst, "cst": cst}


def _rmse(scene: dict[str, Any], cam: Any) -> float:
    return float(localisation_errors(scene["truth"], cam, t_min=FIT_S, max_dist_m=60.0)["rmse_m"])


def test_chain_structure(scene: dict[str, Any]) -> None:
    cst = scene["cst"]
    chain = cst.extra["cst"]["chain"]
    assert sorted(chain) == sorted(cst.outcomes)
    assert cst.method == "cst"
    for k, cid in enumerate(chain):
        info = cst.outcomes[cid].fit["cst"]
        assert info["depth"] == k  # no failure on this scene: a plain chain
        assert info["parent"] == (chain[k - 1] if k else None)
        assert cst.outcomes[cid].status != "failed"
        assert cst.outcomes[cid].camera.fit["cst"] == info  # cameras.json's fit.cst


def test_root_is_psts_calibration_and_most_matched(scene: dict[str, Any]) -> None:
    pst, cst = scene["pst"], scene["cst"]
    root = cst.extra["cst"]["chain"][0]
    matched = {c: o.fit["matched_tracks"] for c, o in pst.outcomes.items()}
    assert matched[root] == max(matched.values())
    a, b = pst.outcomes[root].camera, cst.outcomes[root].camera
    for name in ("lat", "lon", "height_m", "heading_deg", "pitch_deg", "roll_deg", "focal_px"):
        assert getattr(a, name) == getattr(b, name), name
    assert a.time_offset_s == b.time_offset_s


def test_links_are_calibrated_and_error_accumulates(scene: dict[str, Any]) -> None:
    pst, cst = scene["pst"], scene["cst"]
    rows = []
    for cid, o in cst.outcomes.items():
        assert o.camera is not None
        rows.append(
            (o.fit["cst"]["depth"], _rmse(scene, pst.outcomes[cid].camera), _rmse(scene, o.camera))
        )
    for depth, e_pst, e_cst in rows:
        if depth == 1:  # calibrated: within a band of PST (one link inherits little)
            assert e_cst < 2.0
            assert e_cst >= e_pst - 0.4
    deep = [(p, c) for d, p, c in rows if d >= 2]
    assert deep
    assert np.mean([c for _, c in deep]) > np.mean([p for p, _ in deep])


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
    chain = scene["cst"].extra["cst"]["chain"]
    assert {c: cams[c].fit["cst"]["depth"] for c in chain} == {c: k for k, c in enumerate(chain)}
    assert json.loads((out / "metrics.json").read_text())["method"] == "cst"
    bad = CliRunner().invoke(app, ["sync", str(site_file), "--out", str(out), "--method", "x"])
    assert bad.exit_code != 0 and "cst" in bad.output


def test_explicit_chain(scene: dict[str, Any]) -> None:
    """A given chain: only its root against the LiDAR (PST's fit of it), then the links."""
    site, pst = scene["site"], scene["pst"]
    chain = list(reversed(scene["cst"].extra["cst"]["chain"]))
    res = sync_site_cst(site, SyncConfig(), chain=chain, jobs=2)
    assert res.extra["cst"]["chain"] == chain
    assert [res.outcomes[c].fit["cst"]["depth"] for c in chain] == [0, 1, 2, 3]
    a, b = pst.outcomes[chain[0]].camera, res.outcomes[chain[0]].camera
    assert b.heading_deg == pytest.approx(a.heading_deg, abs=1e-6)
    assert b.lat == pytest.approx(a.lat, abs=1e-9)
    assert all(o.status != "failed" for o in res.outcomes.values())
    with pytest.raises(ValueError, match="every camera"):
        sync_site_cst(site, SyncConfig(), chain=chain[:2])
