"""The report of a generated scene: every figure it references exists, no network."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from roadsync.errors import InputError
from roadsync.geometry.camera import PinholeCamera, focal_from_vfov
from roadsync.report import build_report
from roadsync.report.data import fov_polygon


def _sources(page: Path) -> list[str]:
    return re.findall(r'<img[^>]*\ssrc="([^"]+)"', page.read_text(encoding="utf-8"))


def test_report_references_existing_non_empty_images(report: Path) -> None:
    srcs = _sources(report)
    assert srcs, "the report shows no image"
    for src in set(srcs):
        path = report.parent / src
        assert path.is_file(), f"{src} is referenced but missing"
        assert path.stat().st_size > 1000, f"{src} is (nearly) empty"
    names = {Path(s).name for s in srcs}
    assert "site.png" in names
    for cam in ("cam-north", "cam-east", "cam-south", "cam-west"):
        for kind in ("birdseye", "errors", "heading", "association"):
            assert f"{cam}-{kind}.png" in names
    assert "cam-east-frame.png" in names  # the only camera with an image
    assert "cam-north-frame.png" not in names


def test_report_opens_without_network(report: Path) -> None:
    html = report.read_text(encoding="utf-8")
    assert "<script" not in html
    assert not re.search(r'(src|href)="(https?:)?//', html)
    assert all(not Path(s).is_absolute() for s in _sources(report))


def test_report_table_has_every_camera_and_summary(report: Path) -> None:
    html = report.read_text(encoding="utf-8")
    for cam in ("cam-north", "cam-east", "cam-south", "cam-west"):
        assert f'id="{cam}"' in html
    assert "±" in html  # uncertainties
    assert "RMSE before → after" in html
    assert html.index('class="summary"') < html.index("<table")


def test_report_from_outputs_alone(synced: tuple[Path, Path], tmp_path: Path) -> None:
    """Without a site file: the figures the outputs allow, and a note saying what is missing."""
    _, out = synced
    copy = tmp_path / "out"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("report*"))
    for name in ("metrics.json", "cameras.json"):  # one camera keeps the test short
        data = json.loads((copy / name).read_text())
        data["cameras"] = {"cam-east": data["cameras"]["cam-east"]}
        (copy / name).write_text(json.dumps(data))
    page = build_report(copy, progress=False)
    html = page.read_text(encoding="utf-8")
    assert "site file is unknown" in html
    for src in _sources(page):
        assert (page.parent / src).stat().st_size > 1000
    assert "cam-east-heading.png" in html and "cam-east-birdseye.png" in html
    assert "cam-east-errors.png" not in html and "cam-east-frame.png" not in html


def test_cli_report_finds_site_file_in_metrics(synced: tuple[Path, Path], tmp_path: Path) -> None:
    from roadsync.cli import app

    site_file, out = synced
    copy = tmp_path / "out"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("report*"))
    # a site file with one camera keeps the test short: the others come from outputs alone
    data = yaml.safe_load(site_file.read_text())
    data["cameras"] = [c for c in data["cameras"] if c["id"] == "cam-west"]
    one = site_file.with_name("site-west.yaml")
    one.write_text(yaml.safe_dump(data))
    metrics = json.loads((copy / "metrics.json").read_text())
    metrics["site_file"] = str(one.resolve())
    (copy / "metrics.json").write_text(json.dumps(metrics))
    res = CliRunner().invoke(app, ["report", str(copy)])
    assert res.exit_code == 0, res.output
    assert "report written to" in res.output
    html = (copy / "report.html").read_text(encoding="utf-8")
    assert "cam-west-birdseye.png" in html and "site file is unknown" not in html
    assert "cam-west-errors.png" in html and "cam-north-errors.png" not in html
    assert 'id="cam-north"' in html  # still in the table, from cameras.json


def test_cli_report_refuses_a_folder_without_outputs(tmp_path: Path) -> None:
    from roadsync.cli import app

    res = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2
    assert "metrics.json" in res.output
    with pytest.raises(InputError, match=r"metrics\.json"):
        build_report(tmp_path, progress=False)


def test_fov_polygon_lies_in_front_within_range() -> None:
    cam = PinholeCamera(
        1920,
        1080,
        float(focal_from_vfov(40.0, 1080)),
        heading_deg=90.0,
        pitch_deg=12.0,
        height_m=8.0,
    )
    poly = fov_polygon(cam, far_m=80.0)
    assert len(poly) > 10
    assert np.allclose(poly[0], poly[-1])  # closed
    assert (poly[:, 0] > 0).all()  # looking east: everything east of the pole
    assert np.hypot(poly[:, 0], poly[:, 1]).max() <= 80.0 + 1e-6
    half = np.degrees(np.arctan2(np.abs(poly[:, 1]), poly[:, 0])).max()
    # the bottom corners see wider than the horizontal field of view, never narrower
    assert cam.hfov_deg / 2.0 - 0.5 <= half <= cam.hfov_deg / 2.0 + 5.0


def test_matplotlib_is_imported_only_to_draw() -> None:
    code = (
        "import sys, roadsync.report, roadsync.cli; "
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
