"""A sparse, noisy reference (probe vehicles' GNSS, ``kind: gnss``): its preparation,
the configuration scaled to it, and one camera synchronised against it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from roadsync.io.site import load_site
from roadsync.sim import simulate, write_site
from roadsync.sim.presets import gnss_probes
from roadsync.sim.truth_eval import Truth, localisation_errors
from roadsync.sync import SyncConfig
from roadsync.sync.pipeline import load_reference, sync_camera
from roadsync.sync.reference_kind import (
    GRID_S,
    fix_rate_hz,
    for_reference,
    resample_reference,
    sample_noise_m,
    white_noise_m,
)


def _track(times: list[float], tid: str = "7") -> pd.DataFrame:
    t = np.asarray(times, float)
    return pd.DataFrame(
        {
            "timestamp": t,
            "track_id": tid,
            "lat": 30.0 + 1e-5 * t,
            "lon": 120.0 + 0.0 * t,
            "heading_deg": np.where(t < 3.0, 350.0, 10.0),
            "speed_mps": np.where(t == 2.0, 0.2, 5.0),  # standing at t = 2
        }
    )


def test_resample_onto_the_grid_without_bridging_a_dropout() -> None:
    ref = _track([0.0, 1.0, 2.0, 3.0, 4.0, 12.0, 13.0])  # an 8 s dropout after t = 4
    out = resample_reference(ref, fix_rate_hz(ref))
    t = out["timestamp"].to_numpy()
    assert np.allclose(np.diff(t[t <= 4.0]), GRID_S)
    assert not ((t > 4.0 + 1e-9) & (t < 12.0 - 1e-9)).any()  # no fixes made up in the gap
    assert np.allclose(np.interp([0.5, 12.5], t, out["lat"]), 30.0 + 1e-5 * np.array([0.5, 12.5]))
    # the standing fix's heading is the nearest fix's at speed; 350 -> 10 across north
    at = out.set_index(out["timestamp"].round(3))["heading_deg"]
    assert at[2.0] == pytest.approx(350.0)
    assert (at[3.5] - 10.0) % 360.0 == pytest.approx(0.0, abs=1e-6)
    assert (out["track_id"] == "7").all()


def test_white_noise_measured_on_the_tracks() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(300.0)
    noisy = _track(list(t))
    noisy["lat"] = 30.0 + (10.0 * t + rng.normal(0.0, 0.7, len(t))) / 110_850.0
    noisy["lon"] = 120.0 + rng.normal(0.0, 0.7, len(t)) / 96_300.0  # metres per degree
    assert white_noise_m(noisy, 2.0) == pytest.approx(0.7, rel=0.15)
    assert white_noise_m(noisy, 0.3) == 0.3  # never above the declared noise


def _site_of(tmp: Path, kind: str) -> Path:
    p = tmp / f"site-{kind}.yaml"
    p.write_text(
        f"reference:\n  - id: r\n    tracks: r.csv\n    kind: {kind}\n"
        "cameras:\n  - id: c\n    lat: 30.0\n    lon: 120.0\n    width: 100\n    height: 100\n"
        "    tracks: c.csv\n",
        encoding="utf-8",
    )
    return p


def test_a_lidar_reference_is_used_as_it_is(tmp_path: Path) -> None:
    ref, cfg = _track([0.0, 0.1, 0.2]), SyncConfig()
    out, out_cfg, prof = for_reference(load_site(_site_of(tmp_path, "lidar")), ref, cfg)
    assert out is ref and out_cfg is cfg and prof is None


def test_the_configuration_scales_with_the_reference(tmp_path: Path) -> None:
    ref, cfg = _track([float(k) for k in range(30)]), SyncConfig()
    out, gnss, prof = for_reference(load_site(_site_of(tmp_path, "gnss")), ref, cfg)
    assert prof is not None and prof.kind == "gnss" and prof.rate_hz == pytest.approx(1.0)
    assert prof.sigma_m == 2.0  # the kind's default, the site giving none
    assert len(out) > 5 * len(ref)  # on the 0.1 s grid
    assert gnss.reference_bias_sigma_m == 2.0 and cfg.reference_bias_sigma_m == 0.0
    assert gnss.gate_m > cfg.gate_m and gnss.search_tau_m > cfg.search_tau_m
    assert gnss.min_matched_tracks == 2 and gnss.min_ok_tracks == 3


def test_each_independent_error_counted_once_however_often_sampled() -> None:
    cfg = SyncConfig()
    seg, tau = 5.0, 30.0
    # no bias left within a piece: the white part alone, sqrt(samples per fix) times
    assert sample_noise_m(0.9, 0.0, 1.0, seg, tau, cfg) == pytest.approx(
        0.9 * np.sqrt(1.0 / cfg.fit_step_s)
    )
    assert sample_noise_m(0.9, 0.0, 10.0, seg, tau, cfg) == pytest.approx(0.9)

    def info_per_piece(rate: float, step: float) -> float:
        c = cfg.with_(fit_step_s=step)
        return (seg / step) / sample_noise_m(0.9, 2.0, rate, seg, tau, c) ** 2

    # the information a piece of a pass carries does not grow with the sampling ...
    drift_var = 2.0**2 * seg / (3.0 * tau)
    for rate in (1.0, 10.0):
        assert info_per_piece(rate, 0.05) <= 1.0 / drift_var
        assert info_per_piece(rate, 0.05) == pytest.approx(info_per_piece(rate, 0.25), rel=0.25)
    # ... and ten times the fixes of one slow bias are far less than ten times the data
    assert info_per_piece(10.0, 0.25) < 2.0 * info_per_piece(1.0, 0.25)


@pytest.fixture(scope="module")
def probe_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """10 probe passes at 1 Hz, 1 m per axis, one camera (heading from the installer)."""
    config = gnss_probes(0, passes=10, rate_hz=1.0, sigma_m=1.0)
    config = replace(config, cameras=tuple(c for c in config.cameras if c.id == "cam-north"))
    return write_site(simulate(config), tmp_path_factory.mktemp("probes"))


@pytest.mark.slow
def test_camera_against_probes_within_its_bound(probe_site: Path) -> None:
    site = load_site(probe_site)
    out = sync_camera(site, site.cameras[0], load_reference(site), SyncConfig())
    assert out.camera is not None and out.status != "failed"
    truth = Truth(probe_site.parent)
    e = localisation_errors(truth, out.camera, max_dist_m=60.0)
    assert e["n"] > 1000
    assert e["rmse_m"] < 2.0  # the oracle camera's is 0.3 m, the site's pole alone 1.1 m
    unc = out.fit["uncertainty"]
    bound = np.interp(e["distance_m"], unc["distance_m"], unc["p90_m"])
    assert np.mean(e["errors_m"] <= bound) >= 0.8  # the predicted 90 % bound covers
    assert out.fit["matched_tracks"] >= 3
    # ... and is not the probes' noise taken for the detector's (their 1 m per axis fills
    # the fit's pixel residuals; the predicted error was 1.45x the actual while it was): the
    # localiser's pixel noise is the configured detector's
    assert unc["pixel_sigma"] == SyncConfig().detector_sigma_px
    assert out.fit["rms_px"] > 3.0 * unc["pixel_sigma"], (out.fit["rms_px"], unc["pixel_sigma"])


@pytest.mark.slow
def test_one_pass_cannot_vouch_for_a_camera(tmp_path: Path) -> None:
    config = gnss_probes(0, passes=1, rate_hz=1.0, sigma_m=1.0)
    config = replace(config, cameras=tuple(c for c in config.cameras if c.id == "cam-north"))
    site = load_site(write_site(simulate(config), tmp_path))
    out = sync_camera(site, site.cameras[0], load_reference(site), SyncConfig())
    assert out.status == "failed"  # one pass's bias cannot be told from the camera's pose


@pytest.mark.slow
def test_exact_probes_give_the_camera_a_lidar_would(tmp_path: Path) -> None:
    """Probes with (almost) no error fit the camera as well as their dense-path fit: the
    nuisance the sparse path adds (offsets, sizes) must not make it worse. Solving each
    probe's size with the camera took 1.99 m here (sizes held at the prior: 0.45 m;
    the same fixes as a LiDAR: 0.50 m; the true camera: 0.25 m), on the simulator's
    earlier draws. It failed (3.05 m, 4 of 5 pairs right: a start that matched a
    neighbour's long track in place of a probe's explained more traffic) until the
    coarse search scored a sparse reference by how well a camera track follows each
    reference vehicle instead of by every box's nearest reference vehicle."""
    config = gnss_probes(0, passes=5, rate_hz=10.0, sigma_m=0.05)
    config = replace(config, cameras=tuple(c for c in config.cameras if c.id == "cam-west"))
    site = load_site(write_site(simulate(config), tmp_path))
    out = sync_camera(site, site.cameras[0], load_reference(site), SyncConfig())
    assert out.camera is not None and out.status != "failed"
    e = localisation_errors(Truth(tmp_path), out.camera, max_dist_m=60.0)
    assert e["n"] > 1000
    assert e["rmse_m"] < 1.0


@pytest.mark.slow
def test_search_scores_a_sparse_reference_by_the_vehicles_it_reports(tmp_path: Path) -> None:
    """Against 5 probes among unreported traffic, the site's start (heading 4, pitch 1.2
    degrees and height 0.9 m off: the probes' own tracks 10-17 m from them) matched
    nothing right, and the box-side search score (every box to its nearest probe) chose
    a start further off (heading 14 degrees, vfov 6.5 degrees): the camera ended
    `failed`, 36 m off, 6 parameters at their bounds. Scored by how well a camera track
    follows each probe, the search's best start is near the truth and the fit follows."""
    from roadsync.sim.truth_eval import oracle_camera

    site = load_site(write_site(simulate(gnss_probes(3)), tmp_path))  # the scene's own draws
    truth = Truth(tmp_path)
    true_cam = oracle_camera(truth, "cam-south")
    entry = next(c for c in site.cameras if c.id == "cam-south")
    out = sync_camera(site, entry, load_reference(site), SyncConfig())
    search = out.fit["search"]
    dh = (search["heading_deg"] - true_cam.heading_deg + 180.0) % 360.0 - 180.0
    assert abs(dh) < 3.0 and abs(search["pitch_deg"] - true_cam.pitch_deg) < 1.0
    assert out.camera is not None and out.status != "failed"
    assert localisation_errors(truth, out.camera, max_dist_m=60.0)["rmse_m"] < 1.5
    assert out.fit["matched_tracks"] >= 3


@pytest.mark.slow
def test_search_falls_back_to_the_boxes_where_no_track_follows_a_probe(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where no camera track follows any probe over enough samples (a probe crossing the
    view in a few seconds), every camera scored the cap and the search's best was the
    grid's first point (the site's heading - 8 degrees, pitch - 3 steps): the box-side
    mean then orders the cameras."""
    import roadsync.sync.search as search

    monkeypatch.setattr(search, "SPARSE_MIN_COMMON", 10**6)  # no pair has enough samples
    site = load_site(write_site(simulate(gnss_probes(0)), tmp_path))
    entry = next(c for c in site.cameras if c.id == "cam-south")
    ref = load_reference(site)
    out = sync_camera(site, entry, ref, SyncConfig())
    s = out.fit["search"]
    _, cfg, _ = for_reference(site, ref, SyncConfig())
    assert s["score_m"] > cfg.search_tau_m  # the cap, plus the box-side mean
    assert entry.initial is not None and entry.initial.heading_deg is not None
    first = (entry.initial.heading_deg - 8.0) % 360.0, entry.initial.pitch_deg - 3.0
    assert (round(s["heading_deg"], 2), round(s["pitch_deg"], 2)) != tuple(
        round(v, 2) for v in first
    )
