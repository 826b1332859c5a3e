"""What a real sensor's data do that the ``radar`` preset's defaults do not: a radar
that reports object centres (``reports``), an installer's position far off, a clock
seconds off (and beyond the fit's bounds), a flipped range-rate sign, no reference rows;
the covariance without the artefact of replaced rows; the overlap-in-time checks of
sensors and cameras at their exact bounds."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from roadsync.errors import InputError
from roadsync.io.site import Site, load_site
from roadsync.sensors import SensorConfig, SensorOutcome, sync_sensor
from roadsync.sensors.command import truth_errors
from roadsync.sim.generate import simulate
from roadsync.sim.presets import preset
from roadsync.sim.write import write_site
from roadsync.sync.pipeline import load_reference

pytestmark = pytest.mark.slow


def _load(site_file: Path) -> dict[str, Any]:
    site = load_site(site_file)
    truth = json.loads((site.root / "truth" / "truth.json").read_text())["sensors"]
    return {"site": site, "ref": load_reference(site), "truth": truth}


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The ``radar`` preset's radar-1 alone, 40 s, plus the same radar reporting object
    centres (the fit's default model is the nearest face)."""
    cfg = replace(preset("radar", 0), duration_s=40.0)
    base = {s.id: s for s in cfg.sensors}
    sensors = (
        base["radar-1"],
        replace(base["radar-1"], id="radar-centre", reflection="centre", first_track_id=50001),
    )
    folder = tmp_path_factory.mktemp("realities") / "site"
    write_site(simulate(replace(cfg, sensors=sensors)), folder)
    return _load(folder / "site.yaml")


def _run(scene: dict[str, Any], sid: str, tracks: pd.DataFrame | None = None,
         tmp: Path | None = None, cfg: SensorConfig | None = None, **changes: Any
         ) -> tuple[SensorOutcome, dict[str, Any]]:  # fmt: skip
    site: Site = scene["site"]
    entry = next(e for e in site.sensors if e.id == sid)
    if tracks is not None:
        assert tmp is not None
        tracks.to_csv(tmp / "changed.csv", index=False)
        site = site.model_copy(update={"root": tmp})
        changes["tracks"] = "changed.csv"
    out = sync_sensor(site, entry.model_copy(update=changes), scene["ref"], cfg)
    return out, truth_errors({sid: out}, scene["truth"])[sid]


def _raw(scene: dict[str, Any], sid: str) -> pd.DataFrame:
    return pd.read_csv(scene["site"].root / f"{sid}.csv", dtype={"track_id": str})


def test_centre_reporting_radar_found_by_auto(scene: dict[str, Any]) -> None:
    out, err = _run(scene, "radar-centre")  # reports: auto (the default)
    assert out.fit["reports"] == "centre", out.fit["robust_sigma_by_reports"]
    assert out.status == "ok", out.fit["reasons"]
    assert err["position_m"] < 0.3 and err["heading_deg"] < 0.3, err
    # forced to the wrong model: the residuals show it, and the error is large
    wrong, werr = _run(scene, "radar-centre", reports="surface")
    assert werr["position_m"] > 1.0
    assert wrong.fit["robust_sigma"] > 1.5 * out.fit["robust_sigma"]


def test_installer_40_m_off_found_by_the_wide_search(scene: dict[str, Any]) -> None:
    e = next(x for x in scene["site"].sensors if x.id == "radar-1")
    surface = SensorConfig(reports="surface")
    out, err = _run(scene, "radar-1", cfg=surface, lat=e.lat + 40.0 / 111_000)
    assert err["position_m"] < 0.3 and err["time_offset_s"] < 0.02, (err, out.fit["reasons"])
    assert any("second search" in n for n in out.fit["notes"])
    # without the wide search the first search's wrong pose is not published as ok
    narrow, nerr = _run(scene, "radar-1", cfg=replace(surface, wide_search_radius_m=0.0),
                        lat=e.lat + 40.0 / 111_000)  # fmt: skip
    assert nerr.get("position_m", math.inf) > 1.0
    assert narrow.status != "ok"
    assert any("passing through the sensor's view" in r or "search radius" in r
               for r in narrow.fit["reasons"]), narrow.fit["reasons"]  # fmt: skip


def test_clock_seconds_off_and_beyond_the_bound(scene: dict[str, Any], tmp_path: Path) -> None:
    t = _raw(scene, "radar-1")
    t["timestamp"] += 2.5
    out, err = _run(scene, "radar-1", t, tmp_path)
    assert out.status == "ok" and err["position_m"] < 0.3, out.fit["reasons"]
    truth = scene["truth"]["radar-1"]["time_offset_s"] + 2.5
    assert abs(out.fit["after"]["time_offset_s"] - truth) < 0.02
    narrow = SensorConfig(time_offset_s=(-2.0, 2.0), reports="surface")
    out, _ = _run(scene, "radar-1", t, tmp_path, cfg=narrow)
    assert out.status == "failed" and out.entry is None
    assert "at the bound of the fit (-2 to 2 s)" in out.fit["reason"]


def test_flipped_radial_speed_detected_and_ignored(scene: dict[str, Any], tmp_path: Path) -> None:
    t = _raw(scene, "radar-1")
    t["radial_speed_mps"] *= -1.0
    out, err = _run(scene, "radar-1", t, tmp_path, cfg=SensorConfig(reports="surface"))
    assert out.status == "degraded"
    assert any("opposite sign" in r for r in out.fit["reasons"]), out.fit["reasons"]
    assert (
        err["position_m"] < 0.3
        and out.fit["matched_vehicles"] >= 0.8 * (out.fit["reference_vehicles_in_view"])
    )
    good, _ = _run(scene, "radar-1", cfg=SensorConfig(reports="surface"))
    assert good.status == "ok" and not any("opposite sign" in r for r in good.fit["reasons"])


def test_empty_reference_says_so(scene: dict[str, Any]) -> None:
    site: Site = scene["site"]
    out = sync_sensor(site, site.sensors[0], scene["ref"].iloc[:0])
    assert out.status == "failed" and "have no rows" in out.fit["reason"]
    assert "internal error" not in out.fit["reason"]


def test_covariance_does_not_depend_on_the_difference_step(scene: dict[str, Any]) -> None:
    """A row whose shifted time lies within the finite-difference step of its
    reference track's end has a replaced residual on one side only: it must be left
    out, not make the clock's 1-sigma a function of the step."""
    from roadsync.geometry.geodesy import TangentPlane
    from roadsync.io.sensor_tracks import read_sensor_tracks
    from roadsync.sensors.data import reference_enu, sensor_data, thinned
    from roadsync.sensors.fit import RefGrid, RefLookup, _refs, _sandwich
    from roadsync.sensors.pipeline import _attempt
    from roadsync.sync.association import ReferenceTable

    site: Site = scene["site"]
    e = next(x for x in site.sensors if x.id == "radar-1")
    cfg = SensorConfig()
    data = thinned(sensor_data(read_sensor_tracks(site.path(e.tracks), "radar"), "radar", cfg),
                   cfg.fit_rate_hz)  # fmt: skip
    ref_local = reference_enu(scene["ref"], TangentPlane(e.lat, e.lon), cfg)
    table = ReferenceTable(ref_local)
    fit = _attempt(e, data, ref_local, table, RefGrid(ref_local), cfg).best
    assert fit is not None
    sub = data.subset(fit.rows)
    refs = _refs(data, fit.rows, fit.pairs)
    lookup = RefLookup(table, refs, cfg.max_time_gap_s)
    ends = ref_local.groupby("track_id")["timestamp"].max()
    x = fit.pose.pack()
    gap = sub.t_s - x[3] - ends.reindex(refs).to_numpy()
    k = int(np.argmin(np.abs(gap)))  # the row nearest its reference's end: put it there
    x[3] = sub.t_s[k] - ends[refs[k]] + 0.5e-4
    sig = []
    for step_t in (1e-4, 1e-3, 1e-2):
        cov = _sandwich(x, sub, lookup, cfg, step=np.array([1e-3, 1e-3, 1e-5, step_t]))
        sig.append(math.sqrt(cov[3, 3]))
    assert max(sig) < 1.3 * min(sig), sig


def test_overlap_checks_at_their_bounds(scene: dict[str, Any]) -> None:
    """A sensor (or camera) clock 4 s ahead of the site's, its tracks starting after
    the reference ends, still overlaps with an offset of up to 5 s: accepted; 7 s
    later: refused."""
    from roadsync.sensors.data import SensorData
    from roadsync.sensors.pipeline import _check_overlap
    from roadsync.sync.config import Bounds, SyncConfig
    from roadsync.sync.pipeline import _check_time_overlap

    site: Site = scene["site"]
    ref = pd.DataFrame({"timestamp": np.linspace(0.0, 10.0, 11)})
    cfg = SensorConfig(time_offset_s=(-5.0, 5.0))
    scfg = SyncConfig(bounds=Bounds(time_offset_s=(-5.0, 5.0)))

    def data(t0: float) -> SensorData:
        t = np.linspace(t0, t0 + 8.0, 9)
        z = np.zeros(len(t))
        return SensorData("radar", t, np.full(len(t), "1"), np.zeros((len(t), 2)), z, z + 1,
                          z + 1, z * np.nan)  # fmt: skip

    _check_overlap(site.sensors[0], data(12.0), ref, cfg, site)  # offset 5: 7 to 15 s
    _check_time_overlap(site, site.cameras[0], pd.DataFrame({"timestamp": data(12.0).t_s}),
                        ref, scfg)  # fmt: skip
    with pytest.raises(InputError, match="no overlap in time"):
        _check_overlap(site.sensors[0], data(17.0), ref, cfg, site)
    with pytest.raises(InputError, match="no overlap in time"):
        _check_time_overlap(site, site.cameras[0], pd.DataFrame({"timestamp": data(17.0).t_s}),
                            ref, scfg)  # fmt: skip
    _check_overlap(site.sensors[0], data(-12.0), ref, cfg, site)  # offset -5: -7 to 1 s
    with pytest.raises(InputError, match="no overlap in time"):
        _check_overlap(site.sensors[0], data(-14.0), ref, cfg, site)
