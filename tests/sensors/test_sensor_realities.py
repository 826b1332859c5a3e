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
from roadsync.geometry.geodesy import enu_from_geodetic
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


@pytest.fixture(scope="module")
def as_is(scene: dict[str, Any]) -> tuple[SensorOutcome, dict[str, Any]]:
    """radar-1 as the site file gives it, its reflections modelled (shared)."""
    return _run(scene, "radar-1", cfg=SensorConfig(reports="surface"))


def _raw(scene: dict[str, Any], sid: str) -> pd.DataFrame:
    return pd.read_csv(scene["site"].root / f"{sid}.csv", dtype={"track_id": str})


def test_centre_reporting_radar_found_by_auto(scene: dict[str, Any]) -> None:
    out, err = _run(scene, "radar-centre")  # reports: auto (the default)
    assert out.fit["reports"] == "centre", out.fit["robust_sigma_by_reports"]
    assert out.status == "ok", out.fit["reasons"]
    assert err["position_m"] < 0.3 and err["heading_deg"] < 0.3, err
    # the wrong model (auto fitted both): the residuals show it, and its pose is out of
    # the bands (less so than without the range terms, which absorb part of the bias)
    wrong = out.fit["after_by_reports"]["surface"]
    t = scene["truth"]["radar-centre"]
    d = enu_from_geodetic(wrong["lat"], wrong["lon"], t["lat"], t["lon"])
    assert math.hypot(d[0], d[1]) > 0.3
    sigmas = out.fit["robust_sigma_by_reports"]
    assert sigmas["surface"] > 1.5 * sigmas["centre"]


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
    out, err = _run(scene, "radar-1", t, tmp_path, cfg=SensorConfig(reports="surface"))
    assert out.status == "ok" and err["position_m"] < 0.3, out.fit["reasons"]
    truth = scene["truth"]["radar-1"]["time_offset_s"] + 2.5
    assert abs(out.fit["after"]["time_offset_s"] - truth) < 0.02
    narrow = SensorConfig(time_offset_s=(-2.0, 2.0), reports="surface")
    out, _ = _run(scene, "radar-1", t, tmp_path, cfg=narrow)
    assert out.status == "failed" and out.entry is None
    assert "at the bound of the fit (-2 to 2 s)" in out.fit["reason"]


def test_flipped_radial_speed_detected_and_ignored(
    scene: dict[str, Any], as_is: tuple[SensorOutcome, dict[str, Any]], tmp_path: Path
) -> None:
    t = _raw(scene, "radar-1")
    t["radial_speed_mps"] *= -1.0
    out, err = _run(scene, "radar-1", t, tmp_path, cfg=SensorConfig(reports="surface"))
    assert out.status == "degraded"
    assert any("opposite sign" in r for r in out.fit["reasons"]), out.fit["reasons"]
    assert (
        err["position_m"] < 0.3
        and out.fit["matched_vehicles"] >= 0.8 * (out.fit["reference_vehicles_in_view"])
    )
    good = as_is[0]
    assert good.status == "ok" and not any("opposite sign" in r for r in good.fit["reasons"])


def test_empty_reference_says_so(scene: dict[str, Any]) -> None:
    site: Site = scene["site"]
    out = sync_sensor(site, site.sensors[0], scene["ref"].iloc[:0])
    assert out.status == "failed" and "have no rows" in out.fit["reason"]
    assert "internal error" not in out.fit["reason"]


@pytest.fixture(scope="module")
def internals(scene: dict[str, Any]) -> dict[str, Any]:
    """radar-1's fit through the pipeline's parts (search and fit, reflections
    modelled, range terms on), with what it was computed from."""
    from roadsync.geometry.geodesy import TangentPlane
    from roadsync.io.sensor_tracks import read_sensor_tracks
    from roadsync.sensors.data import reference_enu, sensor_data, thinned
    from roadsync.sensors.fit import RefGrid
    from roadsync.sensors.pipeline import _attempt
    from roadsync.sync.association import ReferenceTable

    site: Site = scene["site"]
    e = next(x for x in site.sensors if x.id == "radar-1")
    cfg = SensorConfig()
    data = thinned(sensor_data(read_sensor_tracks(site.path(e.tracks), "radar"), "radar", cfg),
                   cfg.fit_rate_hz)  # fmt: skip
    ref_local = reference_enu(scene["ref"], TangentPlane(e.lat, e.lon), cfg)
    table, grid = ReferenceTable(ref_local), RefGrid(ref_local)
    fit = _attempt(e, data, ref_local, table, grid, cfg).best
    assert fit is not None
    return {"entry": e, "cfg": cfg, "data": data, "ref_local": ref_local, "table": table,
            "grid": grid, "fit": fit}  # fmt: skip


def test_covariance_does_not_depend_on_the_difference_step(internals: dict[str, Any]) -> None:
    """A row whose shifted time lies within the finite-difference step of its
    reference track's end has a replaced residual on one side only: it must be left
    out, not make the clock's 1-sigma a function of the step."""
    from roadsync.sensors.fit import RefLookup, _refs, _sandwich

    cfg, data, fit = internals["cfg"], internals["data"], internals["fit"]
    table, ref_local = internals["table"], internals["ref_local"]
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


def test_range_bias_recovered_and_an_unbiased_radar_not_made_worse(
    scene: dict[str, Any], as_is: tuple[SensorOutcome, dict[str, Any]],
    internals: dict[str, Any], tmp_path: Path,
) -> None:  # fmt: skip
    """Ranges read 0.5 m long and 1 % long: the offset and scale estimated within their
    3-sigma, the pose within its bands; the radar as simulated (no bias): terms
    consistent with 0 and its pose no worse than the fit without them."""
    t = _raw(scene, "radar-1")
    t["range_m"] = 1.01 * t["range_m"] + 0.5
    out, err = _run(scene, "radar-1", t, tmp_path, cfg=SensorConfig(reports="surface"))
    rb = out.fit["range_bias"]
    assert out.status == "ok", out.fit["reasons"]
    assert rb["offset_determined"] and rb["scale_determined"], rb
    assert abs(rb["offset_m"] - 0.5) < 3 * rb["offset_sigma_m"], rb
    assert abs(rb["scale"] - 0.01) < 3 * rb["scale_sigma"], rb
    assert err["position_m"] < 0.3 and err["heading_deg"] < 0.3, err
    good, gerr = as_is
    rb = good.fit["range_bias"]
    assert abs(rb["offset_m"]) < 3 * rb["offset_sigma_m"], rb
    assert abs(rb["scale"]) * 100.0 < 0.2, rb  # under 0.2 m at 100 m
    assert gerr["position_m"] < 0.3 and good.entry is not None
    assert good.entry["range_offset_m"] == rb["offset_m"]
    # the same matches and start without the terms: the terms do not make it worse
    from roadsync.sensors.fit import fit_pose, with_range_terms

    fit, e, t = internals["fit"], internals["entry"], scene["truth"]["radar-1"]
    plain = fit_pose(internals["data"], internals["grid"], internals["table"], fit.pose,
                     internals["cfg"])  # fmt: skip
    assert plain is not None and not plain.range_bias and fit.range_bias
    te, tn, _ = enu_from_geodetic(t["lat"], t["lon"], e.lat, e.lon)
    err = {k: math.hypot(f.pose.east_m - te, f.pose.north_m - tn)
           for k, f in (("terms", fit), ("plain", plain))}  # fmt: skip
    sigma = math.sqrt(fit.cov[0, 0] + fit.cov[1, 1])
    assert err["terms"] <= err["plain"] + sigma, (err, sigma)
    # and started at the truth, it never ends worse than the truth's cost
    truth_start = replace(fit.pose, east_m=float(te), north_m=float(tn),
                          heading_deg=t["heading_deg"],
                          time_offset_s=t["time_offset_s"])  # fmt: skip
    at_truth = fit_pose(internals["data"], internals["grid"], internals["table"], truth_start,
                        internals["cfg"])  # fmt: skip
    assert at_truth is not None
    refit = with_range_terms(at_truth, internals["data"], internals["table"], internals["cfg"])
    assert refit.cost <= refit.start_cost + 1e-9
    assert math.hypot(refit.pose.east_m - te, refit.pose.north_m - tn) < 0.3
