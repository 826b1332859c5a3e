"""Estimates (traffic, geometric) narrow the coarse search, verified by its solve: right
ones save search evaluations and end where the whole search ends; wrong ones are caught
and the camera is searched as from nothing; a misleading Algorithm 1 heading is searched
around, a site heading never."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from roadsync.io.site import CameraEntry, load_site
from roadsync.sync import SyncConfig
from roadsync.sync.common import StartEstimate, start_values
from roadsync.sync.pipeline import load_reference, sync_camera
from roadsync.sync.roadsync_method import search_narrowing
from roadsync.sync.search import estimate_narrowing

CFG = SyncConfig()
CAMERA = "cam-north"


def _entry(**initial: float) -> CameraEntry:
    return CameraEntry(
        id="c", lat=0.0, lon=0.0, width=1920, height=1080, tracks="c.csv", initial=initial
    )


def test_only_estimates_with_a_sigma_narrow() -> None:
    est = StartEstimate(
        "traffic",
        {"pitch_deg": 14.0, "roll_deg": 0.5, "vfov_deg": 44.0, "height_m": 7.0},
        {"pitch_deg": 9.0, "roll_deg": 0.6, "vfov_deg": 30.0, "height_m": 0.8},
    )
    assert estimate_narrowing(start_values(_entry(), CFG, None, [est])) == {
        "pitch_deg",
        "vfov_deg",
        "height_m",
    }
    # a site value is already the grid's centre; the network has no sigma; defaults
    site = start_values(_entry(pitch_deg=10.0), CFG, {"vfov_deg": 50.0}, [])
    assert estimate_narrowing(site) == frozenset()
    no_sigma = StartEstimate("traffic", {"pitch_deg": 14.0}, {})
    assert estimate_narrowing(start_values(_entry(), CFG, None, [no_sigma])) == frozenset()
    # against a LiDAR only, and only when asked
    sv = start_values(_entry(), CFG, None, [est])
    assert search_narrowing(sv, CFG) == {"pitch_deg", "vfov_deg", "height_m"}
    assert search_narrowing(sv, SyncConfig(narrow_search=False)) == frozenset()
    assert search_narrowing(sv, SyncConfig(reference_kind="radar")) == frozenset()
    assert search_narrowing(sv, SyncConfig(reference_sparse=True)) == frozenset()


@pytest.fixture(scope="module")
def bare_site(demo_run: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo scene's cam-north without its ``initial:`` values."""
    src = Path(demo_run["site_file"])
    site = yaml.safe_load(src.read_text())
    cam = next(c for c in site["cameras"] if c["id"] == CAMERA)
    cam.pop("initial")
    cam["tracks"] = str(src.parent / cam["tracks"])
    site["cameras"] = [cam]
    site["reference"][0]["tracks"] = str(src.parent / site["reference"][0]["tracks"])
    out = tmp_path_factory.mktemp("bare") / "site.yaml"
    out.write_text(yaml.safe_dump(site))
    return out


def _truth(demo_run: dict[str, Any]) -> dict[str, float]:
    truth = Path(demo_run["site_file"]).parent / "truth" / "truth.json"
    return json.loads(truth.read_text())["cameras"][CAMERA]


def _sync(site_file: Path, est: StartEstimate, narrow: bool) -> Any:
    site = load_site(site_file)
    cfg = SyncConfig(start_sources=(), narrow_search=narrow)
    return sync_camera(site, site.cameras[0], load_reference(site), cfg, geometric=est)


def _both(site_file: Path, values: dict[str, float], sigma: dict[str, float]) -> tuple[Any, Any]:
    """The camera synchronised from these geometric estimates, narrowed and not."""
    est = StartEstimate("geometric", values, sigma)
    return _sync(site_file, est, narrow=True), _sync(site_file, est, narrow=False)


def _pose(out: Any) -> tuple[float, ...]:
    c = out.camera
    return (c.focal_px, c.pitch_deg, c.roll_deg, c.heading_deg, c.height_m, c.lat, c.lon, c.cx)


def test_right_estimates_save_evaluations_and_end_where_the_whole_search_ends(
    demo_run: dict[str, Any], bare_site: Path
) -> None:
    t = _truth(demo_run)
    narrowed, whole = _both(
        bare_site,
        {"pitch_deg": t["pitch_deg"] + 1.0, "vfov_deg": t["vfov_deg"] * 1.05},
        {"pitch_deg": 1.5, "vfov_deg": 3.0},
    )
    search = narrowed.fit["search"]
    assert search["narrowed"]["accepted"] and search["narrowed"]["by"] == ["pitch_deg", "vfov_deg"]
    assert "narrowed" not in whole.fit["search"]
    assert search["evaluated"] < 0.7 * whole.fit["search"]["evaluated"]
    assert narrowed.status == whole.status == "ok"
    # the same camera within a small part of its own uncertainty
    sd = narrowed.fit["sigma"]
    assert abs(narrowed.camera.pitch_deg - whole.camera.pitch_deg) < 0.3 * sd["pitch_deg"]
    assert abs(narrowed.camera.height_m - whole.camera.height_m) < 0.3 * sd["height_m"]
    assert abs(narrowed.camera.pitch_deg - t["pitch_deg"]) < 0.5


def test_wrong_estimates_fall_back_to_the_whole_search(
    demo_run: dict[str, Any], bare_site: Path
) -> None:
    t = _truth(demo_run)
    # far off (a lens or a tilted road the estimator does not model) yet within two of
    # their sigmas, as the traffic's wrong estimates were: the narrowed grid cannot
    # reach the truth
    narrowed, whole = _both(
        bare_site,
        {"pitch_deg": t["pitch_deg"] + 9.0, "vfov_deg": t["vfov_deg"] * 1.6, "height_m": 4.0},
        {"pitch_deg": 6.0, "vfov_deg": 20.0, "height_m": 3.0},
    )
    info = narrowed.fit["search"]["narrowed"]
    assert not info["accepted"]
    # the fallback is the search from nothing: the same camera, value for value, and
    # both searches counted
    assert _pose(narrowed) == _pose(whole)
    assert (
        narrowed.fit["search"]["evaluated"] == whole.fit["search"]["evaluated"] + info["evaluated"]
    )
    assert "kept_after_whole_search" not in info and info["robust_sigma"] > CFG.good_robust_sigma
    tried = narrowed.fit["search"]["starts_tried"]
    assert tried == whole.fit["search"]["starts_tried"] + info["starts_tried"]
    assert narrowed.status == "ok"
    assert abs(narrowed.camera.pitch_deg - t["pitch_deg"]) < 0.5


def test_a_misleading_algorithm_1_heading_is_searched_around(
    demo_run: dict[str, Any], bare_site: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Algorithm 1's heading 120 degrees off (as on the real site's cameras): the search
    at it finds no clearly good camera, every heading is searched, the camera is found
    and the record says so; the "before" figures start from the start that was kept."""
    import dataclasses

    from roadsync.sync import roadsync_method
    from roadsync.sync.heading import estimate_heading

    truth_cam = _truth(demo_run)

    def wrong(ref_local: Any, cfg: SyncConfig) -> Any:
        est = estimate_heading(ref_local, cfg)
        assert est.heading_deg is not None
        return dataclasses.replace(est, heading_deg=(est.heading_deg + 120.0) % 360.0)

    site = load_site(bare_site)
    plain = sync_camera(site, site.cameras[0], load_reference(site), SyncConfig(start_sources=()))
    assert [s["search"] for s in plain.fit["search"]["searches"]] == ["whole"]  # clearly good
    monkeypatch.setattr(roadsync_method, "estimate_heading", wrong)
    out = sync_camera(site, site.cameras[0], load_reference(site), SyncConfig(start_sources=()))
    searches = out.fit["search"]["searches"]
    assert [s["search"] for s in searches] == ["whole", "every heading"]
    assert not searches[0]["accepted"] and searches[1]["accepted"] and searches[1]["kept"]
    assert out.fit["heading_source"] == "search" and out.fit["start"]["heading_source"] == "search"
    assert out.fit["search"]["evaluated"] == sum(s["evaluated"] for s in searches)
    assert out.status == "ok"
    d = (out.camera.heading_deg - truth_cam["heading_deg"] + 180.0) % 360.0 - 180.0
    assert abs(d) < 1.0
    assert abs(out.camera.pitch_deg - plain.camera.pitch_deg) < 0.1
    # the trusted heading alone (the code before) fails
    trusted = sync_camera(
        site,
        site.cameras[0],
        load_reference(site),
        SyncConfig(start_sources=(), narrow_search=False),
    )
    assert (
        trusted.status == "failed"
        or abs((trusted.camera.heading_deg - truth_cam["heading_deg"] + 180.0) % 360.0 - 180.0)
        > 20.0
    )


def test_a_site_heading_is_never_searched_around(
    demo_run: dict[str, Any], bare_site: Path, tmp_path: Path
) -> None:
    """The site's own heading, here 125 degrees wrong: the solve at it is not clearly
    good, and still no every-heading search runs (the installer's value, with its
    tolerance as a prior, is not second-guessed by the grid); the fit is not ``ok``."""
    data = yaml.safe_load(bare_site.read_text())
    wrong = (_truth(demo_run)["heading_deg"] - 125.0) % 360.0
    data["cameras"][0]["initial"] = {"heading_deg": wrong}
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(data))
    site = load_site(path)
    out = sync_camera(site, site.cameras[0], load_reference(site), SyncConfig(start_sources=()))
    searches = out.fit["search"]["searches"]
    assert [s["search"] for s in searches] == ["whole"] and not searches[0]["accepted"]
    assert out.status != "ok"
