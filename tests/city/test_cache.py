"""The cache key of a camera: the code in it (the import closure of the worker's task
module, checked against a copy of roadsync's sources that the test edits) and the site's
fields in it; an interrupted run's city.json beside the last good one. Without Dask (the
closure against what a worker really loads is checked in test_city_run.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import roadsync
from roadsync.city.cache import camera_key, code_digest, code_files, file_digest
from roadsync.city.manifest import City, load_city, load_sites
from roadsync.city.runner import CityRun
from roadsync.city.summary import LAST_GOOD, write_city_json
from roadsync.sync import SyncConfig


def _digest(root: Path) -> str:
    code_files.cache_clear()
    code_digest.cache_clear()
    return code_digest(root)


def _edit(root: Path, rel: str, text: str = "\n# edited\n") -> None:
    path = root / rel
    path.write_text(path.read_text(encoding="utf-8") + text, encoding="utf-8")


def test_code_in_the_key_is_what_the_task_imports(tmp_path: Path) -> None:
    root = tmp_path / "roadsync"
    shutil.copytree(
        Path(roadsync.__file__).parent, root, ignore=shutil.ignore_patterns("__pycache__", "*.pt")
    )
    try:
        before = _digest(root)
        for rel in ("report/build.py", "cli.py", "city/runner.py", "city/summary.py",
                    "sim/generate.py", "monitor/command.py", "export/command.py"):  # fmt: skip
            _edit(root, rel)
            assert _digest(root) == before, f"{rel} is not run by a camera's task"
        inside = (
            "sync/roadsync_method.py",  # imported inside a function (sync_camera)
            "sync/reference_kind.py",
            "sync/__init__.py",  # a package's __init__ on the way
            "io/stream.py",  # imported by a package's __init__ (roadsync/io)
            "city/tasks.py",
            "calib/models/calib_resnet18_small.json",  # a data file of a package in the closure
        )
        for rel in inside:
            _edit(root, rel)
            after = _digest(root)
            assert after != before, f"{rel} is run by a camera's task"
            before = after
        # a module outside, imported by one inside, is inside from then on: the report
        # and the runner are left out only as write_outputs and city/__init__ import them
        for rel, importer in (("report/html.py", "sync/quality.py"),
                              ("city/runner.py", "sync/filtering.py")):  # fmt: skip
            module = "roadsync." + rel.removesuffix(".py").replace("/", ".")
            _edit(root, importer, f"\n\ndef _uses():\n    import {module}  # noqa\n")
            before = _digest(root)
            _edit(root, rel)
            assert _digest(root) != before, f"{rel}, imported by {importer}"
    finally:
        code_files.cache_clear()
        code_digest.cache_clear()


@pytest.fixture(scope="module")
def site(city: Path) -> roadsync.Site:
    loaded = load_sites(load_city(city))[0].site
    assert loaded is not None and len(loaded.cameras) == 4
    return loaded


def test_key_holds_the_site_fields_a_fit_reads(site: roadsync.Site) -> None:
    entry, cfg = site.cameras[0], SyncConfig()
    key = camera_key(site, entry, cfg, None, False)
    assert camera_key(site.model_copy(), entry, cfg, None, False) == key
    ref = site.reference[0]
    for change in ({"sigma_m": 3.0}, {"kind": "gnss"}, {"bias_tau_s": 30.0}):
        other = site.model_copy(update={"reference": [ref.model_copy(update=change)]})
        assert camera_key(other, entry, cfg, None, False) != key, change
    assert camera_key(site.model_copy(update={"name": "x"}), entry, cfg, None, False) != key
    # its other cameras and the radars and LiDARs of sensors: are not its inputs
    alone = site.model_copy(update={"cameras": [entry], "sensors": []})
    assert camera_key(alone, entry, cfg, None, False) == key
    moved = entry.model_copy(update={"lat": entry.lat + 1e-5})
    assert camera_key(site, moved, cfg, None, False) != key
    assert camera_key(site, entry, SyncConfig(method="paper"), None, False) != key
    assert camera_key(site, entry, cfg, None, True) != key


def test_interrupted_run_keeps_the_last_good_city_json(tmp_path: Path) -> None:
    good = {"complete": True, "summary": {"ok": 3, "degraded": 1}}
    (tmp_path / "city.json").write_text(json.dumps(good))
    run = CityRun(City("c", tmp_path / "city.yaml", ()), tmp_path, [], interrupted="stopped")
    write_city_json(run)
    assert json.loads((tmp_path / LAST_GOOD).read_text()) == good
    written = json.loads((tmp_path / "city.json").read_text())
    assert written["complete"] is False and written["interrupted"] == "stopped"
    write_city_json(run)  # a second interrupted run: the good one stays kept
    assert json.loads((tmp_path / LAST_GOOD).read_text()) == good


def test_a_folder_of_frames_is_hashed_by_its_files(tmp_path: Path) -> None:
    """A video given as a folder of frames: editing, adding or removing a frame changes
    its digest (an unreadable folder would otherwise reuse a stale result)."""
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(3):
        (frames / f"{i:06d}.jpg").write_bytes(bytes([i]) * 10)
    before = file_digest(frames)
    assert before != "missing" and file_digest(frames) == before
    (frames / "000001.jpg").write_bytes(b"edited")
    edited = file_digest(frames)
    (frames / "000003.jpg").write_bytes(b"new")
    added = file_digest(frames)
    (frames / "000000.jpg").unlink()
    removed = file_digest(frames)
    assert len({before, edited, added, removed}) == 4
