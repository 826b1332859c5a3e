"""Probe vehicles' GNSS as the reference (roadsync.sim.probes): rates, noise, bias."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import load_site
from roadsync.io.tracks import read_reference_tracks
from roadsync.sim import simulate, write_site
from roadsync.sim.presets import PRESETS, gnss_probes
from roadsync.sim.probes import ProbeSpec, gauss_markov, observe_probes


@pytest.fixture(scope="module")
def traffic() -> tuple[pd.DataFrame, object]:
    """The default intersection's traffic (no cameras: only the probes are observed)."""
    config = replace(gnss_probes(0), cameras=())
    return simulate(config).vehicles, config


def _probes(traffic: tuple[pd.DataFrame, object], **kw: float) -> tuple[pd.DataFrame, ...]:
    vehicles, config = traffic
    return observe_probes(vehicles, ProbeSpec(**kw), config, np.random.default_rng(5))  # type: ignore[arg-type]


def test_gauss_markov_level_and_correlation() -> None:
    t = np.arange(40_000, dtype=float)
    x = gauss_markov(t, 2.0, 20.0, np.random.default_rng(1))
    assert x.std(axis=0) == pytest.approx([2.0, 2.0], rel=0.08)
    lag = 10
    corr = [np.corrcoef(x[:-lag, k], x[lag:, k])[0, 1] for k in range(2)]
    assert corr == pytest.approx([np.exp(-lag / 20.0)] * 2, abs=0.05)
    assert abs(np.corrcoef(x[:, 0], x[:, 1])[0, 1]) < 0.05  # the axes are independent


@pytest.mark.parametrize("rate_hz", [1.0, 10.0])
def test_passes_and_rate(traffic: tuple[pd.DataFrame, object], rate_hz: float) -> None:
    tracks, ids, truth = _probes(traffic, passes=6, rate_hz=rate_hz, dropouts=0, epoch_drop_prob=0)
    assert tracks["track_id"].nunique() == 6 and len(ids) == 6
    assert ids["vehicle_id"].is_unique
    for _, g in tracks.groupby("track_id"):
        dt = np.diff(g["timestamp"].to_numpy())
        assert np.allclose(dt, 1.0 / rate_hz, atol=1e-6)
    assert len(truth) == len(tracks)


def test_noise_level_bias_and_truth(traffic: tuple[pd.DataFrame, object]) -> None:
    tracks, _, truth = _probes(traffic, passes=40, sigma_m=2.0, bias_share=0.8, bias_tau_s=60.0)
    vehicles, config = traffic
    plane = TangentPlane(config.origin_lat_deg, config.origin_lon_deg)  # type: ignore[attr-defined]
    en = plane.enu(tracks["lat"].to_numpy(), tracks["lon"].to_numpy())
    err = en - truth[["true_east_m", "true_north_m"]].to_numpy()
    # the reported fix is the truth plus the recorded error
    assert np.allclose(err, truth[["error_e_m", "error_n_m"]].to_numpy(), atol=1e-3)
    # the true positions are the vehicles' own
    v = vehicles.set_index(["vehicle_id", "timestamp"])
    key = list(zip(truth["vehicle_id"], truth["timestamp"].round(6), strict=True))
    v.index = pd.MultiIndex.from_arrays(
        [v.index.get_level_values(0), v.index.get_level_values(1).round(6)]
    )
    assert np.allclose(v.loc[key, "east_m"].to_numpy(), truth["true_east_m"].to_numpy())
    # 40 passes: the error's level per axis about sigma_m (bias and white together)
    assert err.std(axis=0) == pytest.approx([2.0, 2.0], rel=0.25)
    # the bias is slow: within a pass, fixes 10 s apart share most of it
    white = (
        truth[["error_e_m", "error_n_m"]].to_numpy() - truth[["bias_e_m", "bias_n_m"]].to_numpy()
    )
    assert white.std(axis=0) == pytest.approx([2.0 * np.sqrt(0.2)] * 2, rel=0.1)
    pairs = []
    for _, g in truth.groupby("track_id"):
        b = g.set_index(g["timestamp"].round(1))[["bias_e_m", "bias_n_m"]]
        later = b.reindex(b.index + 10.0)
        ok = later.notna().all(axis=1).to_numpy()
        pairs.append(np.hstack([b.to_numpy()[ok], later.to_numpy()[ok]]))
    p = np.vstack(pairs)
    assert np.corrcoef(p[:, 0], p[:, 2])[0, 1] > 0.7


def test_dropout_and_heading(traffic: tuple[pd.DataFrame, object]) -> None:
    tracks, _, truth = _probes(traffic, passes=5, dropouts=1, dropout_s=8.0, epoch_drop_prob=0)
    gaps = tracks.groupby("track_id")["timestamp"].apply(lambda t: np.diff(t.to_numpy()).max())
    assert (gaps >= 8.0 - 1.0).sum() == 1  # one pass lost its fix for 8 s
    vehicles, _ = traffic
    v = vehicles.set_index(["vehicle_id", "timestamp"])
    true = v.loc[list(zip(truth["vehicle_id"], truth["timestamp"], strict=True))]
    fast = true["speed_mps"].to_numpy() > 5.0
    dh = (tracks["heading_deg"].to_numpy() - true["heading_deg"].to_numpy() + 180) % 360 - 180
    assert np.abs(dh[fast]).max() < 5.0  # the receiver's Doppler heading at speed


def test_preset_writes_a_gnss_reference(tmp_path: Path) -> None:
    assert "gnss-probes" in PRESETS
    config = replace(gnss_probes(1), duration_s=60.0)
    site_file = write_site(simulate(replace(config, cameras=config.cameras[:1])), tmp_path)
    raw = yaml.safe_load(site_file.read_text())
    assert raw["reference"] == [
        {"id": "probes-1", "tracks": "probes-1.csv", "kind": "gnss", "sigma_m": 2.0}
    ]
    site = load_site(site_file)
    ref = read_reference_tracks(site.path(site.reference[0].tracks))
    assert ref["track_id"].nunique() == 5
    assert (tmp_path / "truth" / "probes.csv").exists()
    lidar_ids = pd.read_csv(tmp_path / "truth" / "lidar_ids.csv")
    assert len(lidar_ids) == 5


def test_a_slower_receiver_reports_a_subset_of_a_faster_ones_fixes(
    traffic: tuple[pd.DataFrame, object],
) -> None:
    """The same scene at 1 and 10 Hz differs by the rate alone: every 1 Hz fix is one of
    the 10 Hz fixes, with the same error (bias and white noise) and the same Doppler."""
    slow, slow_ids, slow_truth = _probes(traffic, passes=5, rate_hz=1.0)
    fast, fast_ids, fast_truth = _probes(traffic, passes=5, rate_hz=10.0)
    assert slow_ids.equals(fast_ids)
    assert 8 * len(slow) < len(fast) < 12 * len(slow)
    key = ["track_id", "timestamp"]
    both = slow.round({"timestamp": 3}).merge(
        fast.round({"timestamp": 3}), on=key, how="left", suffixes=("", "_fast"), indicator=True
    )
    assert (both["_merge"] == "both").all()  # no 1 Hz fix that the 10 Hz receiver lacks
    for c in ("lat", "lon", "heading_deg", "speed_mps"):
        assert np.allclose(both[c], both[f"{c}_fast"], atol=1e-9), c
    err = slow_truth.round({"timestamp": 3}).merge(
        fast_truth.round({"timestamp": 3}), on=key, suffixes=("", "_fast")
    )
    assert len(err) == len(slow)
    for c in ("bias_e_m", "error_e_m", "error_n_m"):
        assert np.allclose(err[c], err[f"{c}_fast"]), c
