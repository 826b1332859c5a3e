"""A probe GNSS log without heading or speed: both derived from its trace."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_site_reference_kind import SITE

from roadsync.errors import InputError
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import load_site
from roadsync.io.trace import motion_from_trace
from roadsync.io.tracks import read_reference_tracks, validate_reference_tracks
from roadsync.sync.pipeline import load_reference

PLANE = TangentPlane(30.2741, 120.1551)


def _trace(
    t: np.ndarray, e: np.ndarray, n: np.ndarray, tid: str = "1", noise_m: float = 0.0, seed: int = 0
) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    e = e + rng.normal(0.0, noise_m, len(t))
    n = n + rng.normal(0.0, noise_m, len(t))
    lat, lon = PLANE.geodetic(e, n)
    return pd.DataFrame({"timestamp": t, "track_id": tid, "lat": lat, "lon": lon})


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0


def test_straight_drive_at_one_hertz_with_metres_of_noise() -> None:
    t = np.arange(0.0, 40.0)
    heading = 60.0
    ue, un = np.sin(np.radians(heading)), np.cos(np.radians(heading))
    errs_v, errs_h = [], []
    for seed in range(5):
        df = motion_from_trace(_trace(t, 10.0 * t * ue, 10.0 * t * un, noise_m=0.9, seed=seed))
        errs_v.append(df["speed_mps"].to_numpy() - 10.0)
        errs_h.append(_angle(df["heading_deg"].to_numpy(), heading))
    # fix-to-fix noise 0.9 m per axis, 1.3 m/s in a single difference: the spline does
    # far better (the ends, with one side only, included)
    assert np.sqrt(np.mean(np.square(errs_v))) < 0.6
    assert np.sqrt(np.mean(np.square(errs_h))) < 3.0


@pytest.mark.parametrize("turn_deg", [0.0, 90.0, 200.0])
def test_heading_turns_with_the_trace(turn_deg: float) -> None:
    """A quarter circle (r 30 m, 8 m/s) rotated about the site's centre: the headings
    rotate with it, the speeds stay."""
    t = np.arange(0.0, 12.0, 0.5)
    phi = 8.0 * t / 30.0  # angle travelled (rad), counter-clockwise in (east, north)
    e, n = 30.0 * np.cos(phi), 30.0 * np.sin(phi)
    rot = np.radians(-turn_deg)  # clockwise by turn_deg, as headings count
    er, nr = e * np.cos(rot) - n * np.sin(rot), e * np.sin(rot) + n * np.cos(rot)
    df = motion_from_trace(_trace(t, er, nr))
    true_heading = (np.degrees(np.arctan2(-np.sin(phi), np.cos(phi))) + turn_deg) % 360.0
    assert np.abs(_angle(df["heading_deg"], true_heading))[1:-1].max() < 1.0
    assert np.abs(df["speed_mps"].to_numpy()[1:-1] - 8.0).max() < 0.2


def test_no_motion_across_a_dropout_and_a_lone_fix_stands() -> None:
    """Two pieces of one track 30 s apart: each has its own velocity (none made up across
    the gap); a lone fix gets speed 0 (the preparation gives it a neighbour's heading)."""
    t1 = np.arange(0.0, 10.0)
    a = _trace(t1, 5.0 * t1, 0.0 * t1)  # east at 5 m/s
    t2 = np.arange(40.0, 50.0)
    b = _trace(t2, 0.0 * t2 + 50.0, -7.0 * (t2 - 40.0))  # then south at 7 m/s
    lone = _trace(np.array([100.0]), np.array([0.0]), np.array([0.0]), tid="2")
    df = motion_from_trace(pd.concat([a, b, lone], ignore_index=True))
    one = df[df["track_id"] == "1"]
    assert np.allclose(one["speed_mps"].iloc[:10], 5.0, atol=0.05)
    assert np.allclose(_angle(one["heading_deg"].iloc[:10], 90.0), 0.0, atol=0.5)
    assert np.allclose(one["speed_mps"].iloc[10:], 7.0, atol=0.05)
    assert np.allclose(_angle(one["heading_deg"].iloc[10:], 180.0), 0.0, atol=0.5)
    assert df.loc[df["track_id"] == "2", "speed_mps"].item() == 0.0


def test_a_column_the_file_has_is_kept() -> None:
    t = np.arange(0.0, 10.0)
    df = _trace(t, 5.0 * t, 0.0 * t).assign(speed_mps=3.0)
    out = validate_reference_tracks(df, motion="trace")
    assert (out["speed_mps"] == 3.0).all()  # the receiver's own
    assert np.allclose(_angle(out["heading_deg"], 90.0), 0.0, atol=0.5)  # derived


def test_a_lidar_file_still_needs_both(tmp_path: Path) -> None:
    t = np.arange(0.0, 10.0)
    p = tmp_path / "ref.csv"
    _trace(t, 5.0 * t, 0.0 * t).to_csv(p, index=False)
    with pytest.raises(InputError) as exc:
        read_reference_tracks(p)
    assert exc.value.column == "heading_deg" and str(p) in str(exc.value)
    assert len(read_reference_tracks(p, motion="trace")) == 10


def test_a_bad_position_is_refused_by_row_before_any_derivation(tmp_path: Path) -> None:
    t = np.arange(0.0, 10.0)
    df = _trace(t, 5.0 * t, 0.0 * t)
    df.loc[4, "lat"] = np.nan
    with pytest.raises(InputError) as exc:
        validate_reference_tracks(df, "probes.csv", motion="trace")
    assert (exc.value.row, exc.value.column) == (5, "lat")


def test_site_with_a_gnss_log_of_positions_only(tmp_path: Path) -> None:
    t = np.arange(0.0, 20.0)
    _trace(t, 6.0 * t, 2.0 * t).to_csv(tmp_path / "ref-1.csv", index=False)
    (tmp_path / "cam-1.csv").write_text("timestamp,track_id,x1,y1,x2,y2\n", encoding="utf-8")
    for kind in ("gnss", "lidar"):
        site_text = SITE.format(extra=f"    kind: {kind}\n")
        (tmp_path / "site.yaml").write_text(site_text, encoding="utf-8")
        site = load_site(tmp_path / "site.yaml")
        if kind == "lidar":
            with pytest.raises(InputError, match="missing required column"):
                load_reference(site)
            continue
        ref = load_reference(site)
        assert np.allclose(ref["speed_mps"], np.hypot(6.0, 2.0), atol=0.05)
        assert np.allclose(_angle(ref["heading_deg"], np.degrees(np.arctan2(6, 2))), 0, atol=0.5)
