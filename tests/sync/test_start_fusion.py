"""Start values fused from their sources by uncertainty: the site file wins, then traffic
and geometric estimates weighed by their sigmas (and then priors of the fit), then the
network, then defaults; the whole record in ``fit.start``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from roadsync.io.site import CameraEntry, load_site
from roadsync.sync import SyncConfig, sync_site
from roadsync.sync.common import StartEstimate, start_values
from roadsync.sync.pipeline import _geometric_estimate
from roadsync.sync.roadsync_method import _focal_sd, _space

CFG = SyncConfig()


def _entry(**initial: float) -> CameraEntry:
    return CameraEntry(
        id="c",
        lat=0.0,
        lon=0.0,
        width=1920,
        height=1080,
        tracks="c.csv",
        initial=initial,
        tolerance={"pitch_deg": 2.0, "height_m": 0.5},
    )


TRAFFIC = StartEstimate(
    "traffic",
    {"pitch_deg": 14.0, "roll_deg": 0.5, "vfov_deg": 44.0, "height_m": 7.0},
    {"pitch_deg": 1.0, "roll_deg": 0.6, "vfov_deg": 4.0, "height_m": 0.8},
)
GEOMETRIC = StartEstimate("geometric", {"pitch_deg": 12.0}, {"pitch_deg": 1.0})


def test_site_values_win_with_their_tolerance_as_sigma() -> None:
    sv = start_values(_entry(pitch_deg=10.0, height_m=6.0), CFG, None, [TRAFFIC])
    assert sv.pitch_deg == 10.0 and sv.source["pitch_deg"] == "site"
    assert sv.sigma["pitch_deg"] == 2.0 and sv.sigma["height_m"] == 0.5
    assert sv.height_m == 6.0 and "pitch_deg" not in sv.priors
    # what the site does not give comes from the traffic, with its sigma, as a prior
    assert sv.vfov_deg == 44.0 and sv.source["vfov_deg"] == "traffic"
    assert sv.priors == {"vfov_deg", "roll_deg"} and sv.sigma["vfov_deg"] == 4.0
    assert sv.estimates["traffic"]["values"]["pitch_deg"] == 14.0


def test_sources_with_sigmas_are_fused_by_inverse_variance() -> None:
    sv = start_values(_entry(), CFG, {"pitch_deg": 30.0, "vfov_deg": 60.0}, [TRAFFIC, GEOMETRIC])
    assert sv.pitch_deg == pytest.approx(13.0) and sv.sigma["pitch_deg"] == pytest.approx(
        1 / math.sqrt(2)
    )
    assert sv.source["pitch_deg"] == "traffic+geometric"
    assert sv.vfov_deg == 44.0  # the network only where nothing with a sigma says
    only_net = start_values(_entry(), CFG, {"pitch_deg": 30.0}, [])
    assert only_net.pitch_deg == 30.0 and only_net.source["pitch_deg"] == "network"
    assert not only_net.priors and "pitch_deg" not in only_net.sigma
    nothing = start_values(_entry(), CFG)
    assert nothing.source["pitch_deg"] == "default" and nothing.pitch_deg == CFG.default_pitch_deg


def test_a_value_without_a_finite_sigma_is_not_fused() -> None:
    bad = StartEstimate("traffic", {"pitch_deg": 5.0, "height_m": 3.0}, {"pitch_deg": math.nan})
    sv = start_values(_entry(), CFG, None, [bad])
    assert sv.source["pitch_deg"] == "default" and sv.source["height_m"] == "default"


def test_fused_values_become_priors_and_site_values_keep_theirs() -> None:
    entry = _entry()
    sv = start_values(entry, CFG, None, [TRAFFIC])
    space = _space(entry, CFG, 0.0, sv, False, None)
    f = space.prior_mean[0]
    assert np.isfinite(f) and space.prior_sd[0] == pytest.approx(_focal_sd(f, 44.0, 4.0))
    assert space.prior_mean[1] == pytest.approx(14.0) and space.prior_sd[1] == 1.0
    assert space.prior_mean[2] == pytest.approx(0.5) and space.prior_sd[2] == 0.6
    assert space.prior_mean[3] == 7.0 and space.prior_sd[3] == 0.8
    # no estimates: no prior but the roll's (as before)
    plain = _space(entry, CFG, 0.0, start_values(entry, CFG), False, None)
    assert all(math.isnan(plain.prior_mean[i]) for i in (0, 1, 3))
    # a site that gives every value: the same space whatever else is known
    full = _entry(pitch_deg=10.0, height_m=6.0, vfov_deg=40.0, roll_deg=0.2)
    a = _space(full, CFG, 0.0, start_values(full, CFG), False, None)
    b = _space(full, CFG, 0.0, start_values(full, CFG, None, [TRAFFIC, GEOMETRIC]), False, None)
    for name in ("free", "lower", "upper", "prior_mean", "prior_sd"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


def test_focal_sd_matches_a_finite_difference() -> None:
    from roadsync.geometry.camera import focal_from_vfov

    f = float(focal_from_vfov(44.0, 1080))
    df = float(focal_from_vfov(43.9, 1080) - focal_from_vfov(44.1, 1080)) / 0.2
    assert _focal_sd(f, 44.0, 1.0) == pytest.approx(df, rel=1e-3)


def test_geometric_estimate_hook() -> None:
    class Fake:
        status = "ok"
        focal_status = "undetermined"
        pitch_deg, pitch_sigma_deg = 11.0, 0.8
        roll_deg, roll_sigma_deg = 0.3, 0.4
        vfov_deg, vfov_sigma_deg = 50.0, 2.0

    est = _geometric_estimate(Fake())
    assert est is not None and est.values == {"pitch_deg": 11.0, "roll_deg": 0.3}
    Fake.focal_status = "estimated"
    assert _geometric_estimate(Fake()).values["vfov_deg"] == 50.0  # type: ignore[union-attr]
    Fake.status = "failed"
    assert _geometric_estimate(Fake()) is None


def test_geometric_module_is_callable_as_the_hook_expects() -> None:
    geometric = pytest.importorskip("roadsync.calib.geometric")
    import inspect

    params = inspect.signature(geometric.estimate_geometric).parameters
    assert {"principal_point_px", "focal_px"} <= set(params)


def test_sync_without_initial_starts_from_traffic(demo_run: dict[str, Any], tmp_path: Path) -> None:
    src = Path(demo_run["site_file"])
    site = yaml.safe_load(src.read_text())
    cam = next(c for c in site["cameras"] if c["id"] == "cam-north")
    cam.pop("initial")
    cam["tracks"] = str(src.parent / cam["tracks"])
    site["cameras"] = [cam]
    site["reference"][0]["tracks"] = str(src.parent / site["reference"][0]["tracks"])
    (tmp_path / "site.yaml").write_text(yaml.safe_dump(site))
    traffic = SyncConfig(start_sources=("traffic", "geometric", "network"))  # opt-in
    res = sync_site(load_site(tmp_path / "site.yaml"), traffic, jobs=1)
    out = res.outcomes["cam-north"]
    start = out.fit["start"]
    assert out.status == "ok"
    plain = sync_site(load_site(tmp_path / "site.yaml"), SyncConfig(), jobs=1)  # the default
    assert plain.outcomes["cam-north"].fit["start"]["source"]["pitch_deg"] == "default"
    assert start["source"]["pitch_deg"] == "traffic" and "pitch_deg" in start["priors"]
    assert start["estimates"]["traffic"]["detail"]["focal_source"] == "traffic"
    assert 0 < start["sigma"]["pitch_deg"] < 5
    truth = yaml.safe_load((src.parent / "truth" / "truth.json").read_text())["cameras"]
    assert (
        abs(start["pitch_deg"] - truth["cam-north"]["pitch_deg"]) < 3 * start["sigma"]["pitch_deg"]
    )
