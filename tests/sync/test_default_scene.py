"""Acceptance on the default generated intersection (4 cameras, 1 LiDAR), both methods.

Initial values in the site file are off as far as the paper discusses (height +-1 m,
pitch +-3 deg, vfov +-15 %, heading +-5 deg or unknown for cam-east).
"""

from __future__ import annotations

import json
from typing import Any

import pytest

from roadsync.geometry.geodesy import wrap_deg
from roadsync.io.cameras_json import read_cameras_json

CAMERAS = ("cam-north", "cam-east", "cam-south", "cam-west")


def test_heading_unknown_for_one_camera(demo_run: dict[str, Any]) -> None:
    fit = demo_run["methods"]["paper"]["fit"]["cam-east"]
    assert fit["heading_source"] == "algorithm-1"


@pytest.mark.parametrize("cam", CAMERAS)
def test_algorithm1_heading_within_3_deg(demo_run: dict[str, Any], cam: str) -> None:
    t = demo_run["methods"]["paper"]["truth"][cam]
    assert t["heading_algorithm1_deg"] is not None
    assert abs(float(wrap_deg(t["heading_algorithm1_deg"] - t["true_heading_deg"]))) < 3.0


@pytest.mark.parametrize("method", ["roadsync", "paper"])
def test_optimisation_lowers_rmse_d_on_every_camera(demo_run: dict[str, Any], method: str) -> None:
    for cam, fit in demo_run["methods"][method]["fit"].items():
        if method == "roadsync":
            assert fit["status"] in ("ok", "degraded"), (cam, fit.get("reason"))
        else:  # the paper's fits pass the same checks: one may fail, with its reasons
            assert fit["status"] != "failed" or fit["reasons"], cam
        assert fit["after"]["rmse_d_m"] < fit["before"]["rmse_d_m"], cam


def test_paper_status_is_honest(demo_run: dict[str, Any]) -> None:
    """A paper fit far from the truth is never reported ok (it was, before the paper's
    fits went through the quality checks: cam-west at 18.6 m and cam-north at 5.3 m)."""
    statuses = []
    for cam in CAMERAS:
        fit = demo_run["methods"]["paper"]["fit"][cam]
        truth = demo_run["methods"]["paper"]["truth"][cam]["truth_rmse_m"]
        statuses.append(fit["status"])
        if truth > 4.0:
            assert fit["status"] != "ok", (cam, truth)
    assert "ok" in statuses  # the checks do not condemn every paper fit


@pytest.mark.parametrize("cam", CAMERAS)
def test_roadsync_association_precision(demo_run: dict[str, Any], cam: str) -> None:
    assoc = demo_run["methods"]["roadsync"]["truth"][cam]["association"]
    assert assoc["pairs"] >= 100
    assert assoc["precision"] >= 0.95


def test_paper_association_precision_band(demo_run: dict[str, Any]) -> None:
    # the paper's first-frame association from rough initial values confuses vehicles
    # of one queue; this band records what it achieves (see README), so that a
    # regression fails
    precision = [
        demo_run["methods"]["paper"]["truth"][c]["association"]["precision"] for c in CAMERAS
    ]
    assert min(precision) >= 0.5
    assert sum(precision) / len(precision) >= 0.75


@pytest.mark.parametrize("cam", CAMERAS)
def test_roadsync_error_bands(demo_run: dict[str, Any], cam: str) -> None:
    fit = demo_run["methods"]["roadsync"]["fit"][cam]
    truth = demo_run["methods"]["roadsync"]["truth"][cam]
    assert fit["status"] == "ok", fit["reasons"]
    assert 0.3 < fit["after"]["rmse_l_m"] < 4.0  # every matched box, far ones too
    assert fit["after"]["rmse_a_deg"] < 2.5
    assert truth["truth_rmse_m"] < 1.0  # footprint centres within 60 m
    assert truth["truth_rmse_m"] < 1.15 * truth["oracle_rmse_m"]


@pytest.mark.parametrize("cam", CAMERAS)
def test_paper_error_bands(demo_run: dict[str, Any], cam: str) -> None:
    fit = demo_run["methods"]["paper"]["fit"][cam]
    # the paper reports RMSE-D 4.06 m and RMSE-A 3.59 deg after optimisation
    assert fit["after"]["rmse_d_m"] < 9.0
    assert fit["after"]["rmse_a_deg"] < 5.0
    assert fit["iterations"] < 30000 or not fit["converged"]


def test_roadsync_beats_paper_against_truth(demo_run: dict[str, Any]) -> None:
    for cam in CAMERAS:
        ours = demo_run["methods"]["roadsync"]["truth"][cam]["truth_rmse_m"]
        paper = demo_run["methods"]["paper"]["truth"][cam]["truth_rmse_m"]
        assert ours < 0.5 * paper, cam


def test_outputs_written(demo_run: dict[str, Any]) -> None:
    out = demo_run["out"]
    cams = read_cameras_json(out / "roadsync" / "cameras.json")
    assert set(cams) == set(CAMERAS)
    metrics = json.loads((out / "roadsync" / "metrics.json").read_text())
    assert metrics["summary"]["ok"] + metrics["summary"]["degraded"] == 4
    for cam in CAMERAS:
        m = metrics["cameras"][cam]
        assert {"matched_tracks", "points", "before", "after", "seconds"} <= set(m)
        assert {"rmse_d_m", "rmse_a_deg", "rmse_l_m"} <= set(m["after"])
    paper = read_cameras_json(out / "paper" / "cameras.json")
    assert all(c.model == "paper-lphi" for c in paper.values())
    assert (out / "demo.json").is_file()


def test_report_of_the_paper_method(demo_run: dict[str, Any]) -> None:
    from roadsync.report import build_report

    page = build_report(demo_run["out"] / "paper", demo_run["site_file"], progress=False)
    html = page.read_text()
    assert "cam-east" in html and "paper" in html
    for img in (demo_run["out"] / "paper" / "report").glob("*.png"):
        assert img.stat().st_size > 1000
