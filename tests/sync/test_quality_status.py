"""The status of a fit is not ``ok`` when the data cannot vouch for it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from roadsync.io.site import load_site
from roadsync.sim import simulate_to
from roadsync.sim.split import truncate_site
from roadsync.sync import SyncConfig, sync_site
from roadsync.sync.quality import residual_coverage


def _fit_dir(tmp: Path, fit_s: float) -> tuple[Path, dict]:
    full = simulate_to(tmp / "full", preset="default", seed=3, duration_s=90.0).parent
    fit = truncate_site(full, tmp / "fit", fit_s).parent
    return fit, yaml.safe_load((fit / "site.yaml").read_text())


def _only(fit: Path, site: dict, camera: str) -> None:
    site["cameras"] = [c for c in site["cameras"] if c["id"] == camera]
    (fit / "site.yaml").write_text(yaml.safe_dump(site, sort_keys=False))


def _keep_longest(tmp: Path, n: int) -> object:
    fit, site = _fit_dir(tmp, 20.0)
    _only(fit, site, "cam-south")
    path = fit / "cam-south.csv"
    df = pd.read_csv(path, dtype={"track_id": str, "class": str})
    longest = df["track_id"].value_counts().index[:n]
    df[df["track_id"].isin(longest)].to_csv(path, index=False)
    return sync_site(load_site(fit / "site.yaml"), SyncConfig(), jobs=1).outcomes["cam-south"]


def test_few_matched_vehicles_are_degraded(tmp_path: Path) -> None:
    o = _keep_longest(tmp_path, 9)
    assert 5 <= o.fit["matched_tracks"] < 10
    assert o.status == "degraded"
    assert any("one wrong match would go unnoticed" in r for r in o.fit["reasons"])


def test_fewer_than_five_matched_vehicles_fail(tmp_path: Path) -> None:
    o = _keep_longest(tmp_path, 4)
    assert o.status == "failed"
    assert o.camera is None or o.fit["matched_tracks"] < 5
    text = " ".join(o.fit.get("reasons") or [o.fit.get("reason", "")])
    assert "too few" in text or "associated" in text


def test_tracks_of_another_camera_are_not_reported_good(tmp_path: Path) -> None:
    fit, site = _fit_dir(tmp_path, 60.0)
    cams = {c["id"]: c for c in site["cameras"]}
    cams["cam-north"]["tracks"], cams["cam-south"]["tracks"] = (
        cams["cam-south"]["tracks"],
        cams["cam-north"]["tracks"],
    )
    (fit / "site.yaml").write_text(yaml.safe_dump(site, sort_keys=False))
    res = sync_site(load_site(fit / "site.yaml"), SyncConfig(), jobs=1)
    for cid in ("cam-north", "cam-south"):
        assert res.outcomes[cid].status in ("degraded", "failed"), cid
    assert res.outcomes["cam-east"].status == "ok"  # the others are untouched


def test_residual_coverage() -> None:
    model = {"distance_m": [10.0, 60.0], "p90_m": [1.0, 2.0]}
    d = np.array([10.0, 35.0, 60.0, 60.0, np.nan])
    r = np.array([0.5, 1.6, 1.9, 5.0, 0.0])
    # bounds 1.0, 1.5, 2.0, 2.0: rows 1 and 3 pass, row 2 and 4 do not, NaN is left out
    assert residual_coverage(model, d, r) == 0.5
    assert np.isnan(residual_coverage(model, d[:0], r[:0]))


def test_detector_noise_is_not_the_references_noise() -> None:
    """Against a LiDAR the detector's pixel noise is the fit's residual scale; against
    probes, whose own error fills those residuals (tens of pixels) and cannot be told
    from the detector's, it is the configured detector noise, whatever the residuals."""
    from roadsync.sync.lsq_fit import LsqFit
    from roadsync.sync.quality import detector_px

    rng = np.random.default_rng(0)
    for px_scale, sigma_scale in ((30.0, 0.08), (30.0, 3.0), (1.0, 1.0)):
        res_px = rng.normal(0.0, px_scale, (4000, 4))
        fit = LsqFit(
            camera=None,  # type: ignore[arg-type]  # detector_px reads the residuals only
            time_offset_s=0.0,
            cost=0.0,
            rms_px=0.0,
            nfev=0,
            success=True,
            covariance=np.eye(1),
            jacobian_rank=1,
            residuals_px=res_px,
            residuals_sigma=res_px / px_scale * sigma_scale,
            free_names=(),
            bounds={},
        )
        lidar = SyncConfig()
        assert abs(detector_px(fit, lidar) - px_scale) < 0.05 * px_scale
        for kind in ("gnss", "radar"):
            probes = SyncConfig().with_(reference_kind=kind)
            assert detector_px(fit, probes) == probes.detector_sigma_px
