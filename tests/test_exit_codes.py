"""Exit codes of `roadsync sync`, from the command line: 0 every camera synchronised,
4 some failed (the others published), 3 none synchronised (the previous outputs kept),
2 bad input or an unusable output folder (nothing changed)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli_checks import flat, output
from outputs_checks import published, small_site
from roadsync.cli import app
from roadsync.sim import simulate_to


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_to(tmp_path_factory.mktemp("scene") / "s", seed=0, duration_s=15.0).parent


def _sync(site: Path, out: Path, *extra: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(
        app, ["sync", str(site), "--out", str(out), "--jobs", "1", "--no-report", *extra]
    )


def _two_row_reference(site: dict, dst: Path) -> None:
    lines = (dst / "lidar-1.csv").read_text().splitlines()
    (dst / "lidar-2rows.csv").write_text("\n".join(lines[:3]) + "\n")
    site["reference"][0]["tracks"] = "lidar-2rows.csv"


def _broken_camera(site: dict, dst: Path) -> None:
    (dst / "broken.csv").write_text("timestamp,track_id,x1,y1,x2,y2\n0.0,1,10,10,5,20\n")
    site["cameras"].append(dict(site["cameras"][0], id="cam-broken", tracks="broken.csv"))


def test_help_documents_the_exit_codes() -> None:
    res = CliRunner().invoke(app, ["sync", "--help"])
    text = flat(res.output)
    assert res.exit_code == 0
    for code in ("0every", "4some", "3no", "2bad"):
        assert code in text, code


def test_every_camera_synchronised_exits_0_then_none_exits_3_and_keeps_the_outputs(
    scene: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    res = _sync(small_site(scene, tmp_path / "good", ("cam-south",)), out)
    assert res.exit_code == 0, output(res)
    run, before = published(out, report=False)
    # a re-run in which every camera fails (a reference of two rows)
    bad = small_site(scene, tmp_path / "bad", ("cam-south",), _two_row_reference)
    res = _sync(bad, out)
    text = flat(output(res))
    assert res.exit_code == 3, text
    assert "nocamerawassynchronised" in text and "previousoutputsarekept" in text
    assert published(out, report=False) == (run, before)  # not replaced
    assert json.loads((out / "cameras.json").read_text())["cameras"]  # the good one
    rejected = json.loads((out / "rejected" / "cameras.json").read_text())
    assert rejected["cameras"] == {} and rejected["failed"]["cam-south"]["status"] == "failed"


def test_some_cameras_failed_exits_4(scene: Path, tmp_path: Path) -> None:
    site = small_site(scene, tmp_path / "s", ("cam-south",), _broken_camera)
    res = _sync(site, tmp_path / "out")
    assert res.exit_code == 4, output(res)
    assert "1of2camerasfailed" in flat(output(res))
    data = json.loads((tmp_path / "out" / "cameras.json").read_text())
    assert set(data["cameras"]) == {"cam-south"} and set(data["failed"]) == {"cam-broken"}


def test_bad_input_exits_2_and_changes_nothing(scene: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert _sync(small_site(scene, tmp_path / "good", ("cam-south",)), out).exit_code == 0
    before = published(out, report=False)
    site = tmp_path / "bad.yaml"
    site.write_text("reference: []\n")
    res = _sync(site, out)
    assert res.exit_code == 2 and "bad.yaml" in flat(output(res))
    assert published(out, report=False) == before
    # an output folder that is a file
    target = tmp_path / "afile"
    target.write_text("x")
    res = _sync(small_site(scene, tmp_path / "good", ("cam-south",)), target)
    assert res.exit_code == 2 and "afile" in flat(output(res)) and target.read_text() == "x"


def test_an_error_message_is_printed_as_text_not_markup(tmp_path: Path) -> None:
    # a path or a message with brackets ("roadsync[city]", a column "[x1]") must come out
    # whole: rich would take "[city]" for a style and drop it
    site = tmp_path / "site[city].yaml"
    site.write_text("reference: []\n")
    res = CliRunner().invoke(app, ["sync", str(site), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and "site[city].yaml" in flat(output(res))
