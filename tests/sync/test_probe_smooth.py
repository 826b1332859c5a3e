"""Probe fixes smoothed along each pass (sync.probe_smooth): error bands against the
truth of a pass whose noise is known, the bias kept, what is left alone."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import load_site
from roadsync.sync.config import SyncConfig
from roadsync.sync.probe_smooth import smooth_probe_fixes
from roadsync.sync.reference_kind import for_reference, smooth_sparse_entries, white_noise_m

LAT0, LON0 = 48.15, 11.57
PLANE = TangentPlane(LAT0, LON0)


def _pass(seed: int, rate_hz: float = 1.0, white: float = 1.0, bias=(1.5, -1.0)):
    """A vehicle driving east at 10 m/s, turning north through a quarter circle of 20 m
    radius, then north; fixes at ``rate_hz`` with a constant bias and white noise; its
    Doppler velocity with 0.15 m/s per axis. Returns the fixes and the true positions."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 30.0, 1.0 / rate_hz)
    v, r = 10.0, 20.0
    t1, t2 = 10.0, 10.0 + 0.5 * np.pi * r / v
    e, n, ve, vn = (np.zeros_like(t) for _ in range(4))
    for i, ti in enumerate(t):
        if ti < t1:
            e[i], n[i], ve[i], vn[i] = v * ti, 0.0, v, 0.0
        elif ti < t2:
            a = (ti - t1) * v / r
            e[i], n[i] = v * t1 + r * np.sin(a), r * (1 - np.cos(a))
            ve[i], vn[i] = v * np.cos(a), v * np.sin(a)
        else:
            e[i], n[i], ve[i], vn[i] = v * t1 + r, r + v * (ti - t2), 0.0, v
    true = np.column_stack([e, n])
    noisy = true + np.asarray(bias) + rng.normal(0.0, white, true.shape)
    vel = np.column_stack([ve, vn]) + rng.normal(0.0, 0.15, true.shape)
    lat, lon = PLANE.geodetic(noisy[:, 0], noisy[:, 1])
    fixes = pd.DataFrame(
        {
            "timestamp": t + 100.0,
            "track_id": "7",
            "lat": lat,
            "lon": lon,
            "heading_deg": np.degrees(np.arctan2(vel[:, 0], vel[:, 1])) % 360.0,
            "speed_mps": np.hypot(vel[:, 0], vel[:, 1]),
        }
    )
    return fixes, true


def _errors(fixes: pd.DataFrame, true: np.ndarray, bias=(1.5, -1.0)) -> np.ndarray:
    en = np.asarray(PLANE.enu(fixes["lat"].to_numpy(), fixes["lon"].to_numpy()))
    return en - true - np.asarray(bias)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_white_noise_falls_and_the_bias_stays(seed: int) -> None:
    fixes, true = _pass(seed)
    raw = _errors(fixes, true)
    out = smooth_probe_fixes(fixes, 1.0)
    smooth = _errors(out, true)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    # the white part at most 60 % of what it was (measured: 40-50 %) through the turn too
    assert rms(smooth) <= 0.6 * rms(raw)
    # the bias is the fit's to solve, not the smoother's: its mean error stays about it
    assert np.all(np.abs(smooth.mean(axis=0)) < 0.5)
    # everything else as it was, rows in their order
    pd.testing.assert_frame_equal(
        out.drop(columns=["lat", "lon"]), fixes.drop(columns=["lat", "lon"])
    )


def test_the_velocity_helps_and_a_derived_one_is_not_used() -> None:
    fixes, true = _pass(3)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    with_v = rms(_errors(smooth_probe_fixes(fixes, 1.0), true))
    no_v = rms(_errors(smooth_probe_fixes(fixes, 1.0, False), true))
    raw = rms(_errors(fixes, true))
    assert with_v < no_v < raw
    # the columns' absence is the same as velocities not measured
    bare = fixes.drop(columns=["heading_deg", "speed_mps"])
    out = smooth_probe_fixes(bare, 1.0)
    assert rms(_errors(out, true)) == pytest.approx(no_v)


def test_passes_left_alone() -> None:
    fixes, _ = _pass(4)
    # off the epoch grid (two fixes in one period) or too short: as they are
    shift = np.zeros(len(fixes))
    shift[1] = 0.5
    jitter = fixes.assign(timestamp=fixes["timestamp"] + shift)
    for df in (jitter, fixes.iloc[:2]):
        out = smooth_probe_fixes(df, 1.0)
        np.testing.assert_array_equal(out["lat"].to_numpy(), df["lat"].to_numpy())
    assert smooth_probe_fixes(fixes.iloc[:0], 1.0).empty
    # ... also beside a pass that is smoothed: its rows to the bit
    other = fixes.assign(track_id="x")
    mixed = smooth_probe_fixes(pd.concat([jitter, other], ignore_index=True), 1.0)
    np.testing.assert_array_equal(mixed["lat"].to_numpy()[: len(jitter)], jitter["lat"])
    assert not np.array_equal(mixed["lat"].to_numpy()[len(jitter) :], other["lat"])
    # two passes, one of them with a dropout: both smoothed, each on its own
    other = fixes.assign(track_id="8", timestamp=fixes["timestamp"] + 0.3)
    gap = other[(other["timestamp"] < 110) | (other["timestamp"] > 118)]
    both = pd.concat([gap, fixes], ignore_index=True)
    out = smooth_probe_fixes(both, 1.0)
    alone = smooth_probe_fixes(fixes, 1.0)
    np.testing.assert_allclose(
        out["lat"].to_numpy()[len(gap) :], alone["lat"].to_numpy(), rtol=0, atol=1e-12
    )
    moved = np.asarray(PLANE.enu(out["lat"].to_numpy(), out["lon"].to_numpy()))[: len(gap)]
    was = np.asarray(PLANE.enu(gap["lat"].to_numpy(), gap["lon"].to_numpy()))
    assert np.median(np.hypot(*(moved - was).T)) > 0.3  # metres: the dropout's pass too


def _probe_site(tmp_path, fixes: pd.DataFrame) -> object:
    fixes.to_csv(tmp_path / "probes.csv", index=False)
    (tmp_path / "site.yaml").write_text(
        "name: t\n"
        "reference:\n"
        "  - {id: probes, kind: gnss, tracks: probes.csv}\n"
        "cameras:\n"
        "  - {id: cam, lat: 48.15, lon: 11.57, width: 1920, height: 1080, tracks: c.csv}\n"
    )
    return load_site(tmp_path / "site.yaml")


def test_sync_smooths_probes_with_their_own_velocity_only(tmp_path) -> None:
    fixes, true = _pass(5)
    site = _probe_site(tmp_path, fixes)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731

    def used(df: pd.DataFrame, cfg: SyncConfig) -> float:
        tracks, _, _ = for_reference(site, df, cfg)
        # the grid's rows at the fix times
        at = np.rint(tracks["timestamp"].to_numpy() * 10).astype(int)
        rows = np.isin(at, np.rint(df["timestamp"].to_numpy() * 10).astype(int))
        return rms(_errors(tracks[rows], true))

    raw = used(fixes, SyncConfig(smooth_probes=False))
    assert used(fixes, SyncConfig()) < 0.6 * raw
    # a log whose heading and speed the reader derived from the trace (the file has
    # neither): smoothed from its positions only, as if they were not there
    bare = fixes.drop(columns=["heading_deg", "speed_mps"])
    site = _probe_site(tmp_path, bare)
    derived = used(fixes, SyncConfig())  # the table as read: derived columns added
    alone = rms(_errors(smooth_probe_fixes(bare, white_noise_m(fixes, 2.0)), true))
    assert derived == pytest.approx(alone, rel=1e-9)


def test_each_piece_on_its_own_grid() -> None:
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    # 10 Hz with 10 ms of timestamp jitter: on its grid, smoothed
    fast, true = _pass(6, rate_hz=10.0)
    jitter = np.random.default_rng(0).uniform(-0.01, 0.01, len(fast))
    fast = fast.assign(timestamp=fast["timestamp"] + jitter)
    out = smooth_probe_fixes(fast, 1.0)
    assert rms(_errors(out, true)) <= 0.5 * rms(_errors(fast, true))
    # a 5 Hz pass among 1 Hz ones: each at its own rate
    slow, _ = _pass(7, rate_hz=1.0)
    five, true5 = _pass(8, rate_hz=5.0)
    five = five.assign(track_id="9")
    both = pd.concat([slow, slow.assign(track_id="8"), five], ignore_index=True)
    out = smooth_probe_fixes(both, 1.0)
    mine = out[out["track_id"] == "9"]
    assert rms(_errors(mine, true5)) <= 0.5 * rms(_errors(five, true5))
    # the same id back a day later: two pieces, each as it would be alone, and quickly
    later = slow.assign(timestamp=slow["timestamp"] + 86_400.0)
    twice = pd.concat([slow, later], ignore_index=True)
    out = smooth_probe_fixes(twice, 1.0)
    alone = smooth_probe_fixes(slow, 1.0)
    for half in (out.iloc[: len(slow)], out.iloc[len(slow) :]):
        np.testing.assert_allclose(half["lat"].to_numpy(), alone["lat"].to_numpy(), atol=1e-12)


def _mixed_site(tmp_path, probes: pd.DataFrame, lidar: pd.DataFrame, name: str, fmt: str):
    """A site with a LiDAR and probes whose entry id holds a ':' (the site file allows
    it), the probes' file as CSV, gzipped CSV or Parquet."""
    if fmt == "parquet":
        probes.to_parquet(tmp_path / "probes.parquet")
        path = "probes.parquet"
    else:
        path = "probes.csv" + (".gz" if fmt == "gz" else "")
        probes.to_csv(tmp_path / path, index=False)
    lidar.to_csv(tmp_path / "lidar.csv", index=False)
    (tmp_path / "site.yaml").write_text(
        "name: t\n"
        "reference:\n"
        "  - {id: lidar, kind: lidar, tracks: lidar.csv}\n"
        f"  - {{id: '{name}', kind: gnss, tracks: {path}}}\n"
        "cameras:\n"
        "  - {id: cam, lat: 48.15, lon: 11.57, width: 1920, height: 1080, tracks: c.csv}\n"
    )
    return load_site(tmp_path / "site.yaml")


@pytest.mark.parametrize("fmt", ["csv", "gz", "parquet"])
def test_only_the_probes_of_a_mixed_site(tmp_path, fmt: str) -> None:
    probes, true = _pass(9)
    lidar, _ = _pass(10, rate_hz=10.0, white=0.1)
    site = _mixed_site(tmp_path, probes, lidar, "fleet:a", fmt)
    # pipeline.load_reference's table: ids prefixed by the entry's id
    table = pd.concat(
        [
            lidar.assign(track_id="lidar:" + lidar["track_id"]),
            probes.assign(track_id="fleet:a:" + probes["track_id"]),
        ],
        ignore_index=True,
    )
    out = smooth_sparse_entries(site, table)
    n = len(lidar)
    np.testing.assert_array_equal(out["lat"].to_numpy()[:n], table["lat"].to_numpy()[:n])
    # the probes' rows smoothed with their own noise and their receiver's velocity
    mine = out.iloc[n:].assign(track_id=probes["track_id"].to_numpy())
    expected = smooth_probe_fixes(probes, white_noise_m(probes, 2.0), True)
    np.testing.assert_allclose(mine["lat"].to_numpy(), expected["lat"].to_numpy(), atol=1e-12)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    assert rms(_errors(mine, true)) < 0.6 * rms(_errors(probes, true))
