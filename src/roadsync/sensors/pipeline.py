"""One sensor from its track file to its pose, and ``sensors.json``.

:func:`sync_sensor` never raises for a sensor's own trouble: bad files, no overlap in
time with the reference, nothing the reference sees, a fit the data do not vouch for all
end in an outcome with ``status`` and its reasons, so that one sensor never stops the
cameras or the other sensors.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from roadsync import __version__
from roadsync.errors import InputError, RoadsyncError
from roadsync.geometry.geodesy import TangentPlane, geodetic_from_enu, wrap_deg
from roadsync.io.cameras_json import write_json_atomic
from roadsync.io.sensor_tracks import read_sensor_tracks
from roadsync.io.site import SensorEntry, Site
from roadsync.sensors.config import SensorConfig
from roadsync.sensors.data import SensorData, reference_enu, sensor_data, thinned
from roadsync.sensors.fit import PoseFit, RefGrid, fit_pose, with_range_terms
from roadsync.sensors.model import SensorPose, rotation_enu_to_sensor, sensor_from_enu
from roadsync.sensors.search import coarse_search
from roadsync.sync.association import ReferenceTable

__all__ = [
    "SensorOutcome",
    "assess",
    "sync_sensor",
    "sync_sensors",
    "vehicles_in_view",
    "write_sensors_json",
]

log = logging.getLogger(__name__)


@dataclass
class SensorOutcome:
    """What synchronising one sensor produced: its sensors.json entry (None when it
    failed) and its fit (status, reasons, figures)."""

    sensor_id: str
    kind: str
    entry: dict[str, Any] | None
    fit: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return str(self.fit.get("status", "failed"))


def _check_overlap(entry: SensorEntry, data: SensorData, ref: pd.DataFrame, cfg: SensorConfig,
                   site: Site) -> None:  # fmt: skip
    lo, hi = cfg.time_offset_s
    t_ref = ref["timestamp"].to_numpy(float)
    c0, c1, r0, r1 = data.t_s.min(), data.t_s.max(), t_ref.min(), t_ref.max()
    # site time = sensor time - offset: some offset in [lo, hi] overlaps the reference
    # as long as c1 - lo >= r0 and c0 - hi <= r1
    if c1 - lo < r0 or c0 - hi > r1:
        refs = ", ".join(str(r.tracks) for r in site.reference)
        raise InputError(
            f"no overlap in time with the reference tracks ({refs}: {r0:.3f} to {r1:.3f} s; "
            f"this sensor: {c0:.3f} to {c1:.3f} s, clock offset allowed {lo:g} to {hi:g} s)",
            file=str(site.path(entry.tracks)),
            column="timestamp",
        )


def _inliers(fit: PoseFit) -> int:
    return int((np.hypot(fit.whitened[:, 0], fit.whitened[:, 1]) < 3.0).sum())


def _candidates(
    entry: SensorEntry, data: SensorData, ref_local: pd.DataFrame, cfg: SensorConfig
) -> tuple[list[tuple[str, SensorPose]], list[dict[str, Any]]]:
    """Starts of the fit: the installer's pose (where a heading is given) and the coarse
    search's peaks; with the search's figures for the fit record."""
    starts: list[tuple[str, SensorPose]] = []
    if entry.heading_deg is not None:
        starts.append(("installer", SensorPose(0.0, 0.0, entry.heading_deg, 0.0)))
    peaks = coarse_search(data, ref_local, (0.0, 0.0), cfg)
    starts += [("search", p.pose) for p in peaks]
    record = [
        {"heading_deg": p.pose.heading_deg, "east_m": p.pose.east_m,
         "north_m": p.pose.north_m, "time_offset_s": p.pose.time_offset_s, "votes": p.votes}
        for p in peaks
    ]  # fmt: skip
    return starts, record


def _distinct(a: SensorPose, b: SensorPose) -> bool:
    far = math.hypot(a.east_m - b.east_m, a.north_m - b.north_m) > 1.0
    return far or abs(float(wrap_deg(a.heading_deg - b.heading_deg))) > 1.0


def _best_fit(
    starts: list[tuple[str, SensorPose]],
    data: SensorData,
    grid: RefGrid,
    table: ReferenceTable,
    cfg: SensorConfig,
) -> tuple[PoseFit | None, str, PoseFit | None]:
    """(best fit, its start's source, the best fit of a distinct pose) of every start."""
    fits: list[tuple[PoseFit, str]] = []
    for source, start in starts:
        if any(not _distinct(start, f.pose) for f, _ in fits):
            continue  # a search peak where an earlier start already ended
        fit = fit_pose(data, grid, table, start, cfg)
        if fit is not None:
            fits.append((fit, source))
    if not fits:
        return None, "", None
    fits.sort(key=lambda fs: -_inliers(fs[0]))
    best, source = fits[0]
    rival = next((f for f, _ in fits[1:] if _distinct(f.pose, best.pose)), None)
    return best, source, rival


def _sigmas(cov: np.ndarray) -> dict[str, float | None]:
    d = np.diag(cov)
    if not np.isfinite(d).all() or (d < 0).any():
        return {"east_m": None, "north_m": None, "position_m": None,
                "heading_deg": None, "time_offset_s": None}  # fmt: skip
    s = np.sqrt(d)
    return {
        "east_m": float(s[0]),
        "north_m": float(s[1]),
        "position_m": float(math.hypot(s[0], s[1])),
        "heading_deg": float(math.degrees(s[2])),
        "time_offset_s": float(s[3]),
    }


def assess(
    fit: PoseFit,
    rival: PoseFit | None,
    data: SensorData,
    cfg: SensorConfig,
    *,
    in_view: int | None = None,
    notes: tuple[str, ...] = (),
) -> tuple[str, list[str], dict[str, Any]]:
    """(status, reasons, figures) of a fit: ``failed`` where the data contradict it,
    ``degraded`` where they cannot vouch for it (and for each of ``notes``), else
    ``ok``. ``in_view``: the reference's vehicles that pass through the sensor's view at
    the fitted pose (:func:`vehicles_in_view`)."""
    refs = pd.Series(fit.pairs).reindex(data.track_id[fit.rows]).to_numpy()
    per_vehicle = pd.Series(refs).value_counts()
    vehicles = int((per_vehicle >= cfg.min_rows_per_vehicle).sum())
    norm = np.abs(fit.whitened).ravel()
    robust = float(1.4826 * np.median(norm)) if len(norm) else math.inf
    sig = _sigmas(fit.cov)
    figures = {
        "matched_vehicles": vehicles,
        "matched_sensor_tracks": len({str(s) for s in data.track_id[fit.rows]}),
        "rows": len(fit.rows),
        "robust_sigma": robust,
        "sigma": sig,
    }
    failed, degraded = [], []
    if vehicles < cfg.min_matched_vehicles:
        failed.append(f"{vehicles} matched vehicles, fewer than {cfg.min_matched_vehicles}")
    elif vehicles < cfg.min_ok_vehicles:
        degraded.append(f"{vehicles} matched vehicles, fewer than {cfg.min_ok_vehicles}")
    if robust > cfg.failed_robust_sigma:
        failed.append(f"residuals {robust:.1f} x the expected noise (the pose does not fit)")
    elif robust > cfg.good_robust_sigma:
        degraded.append(f"residuals {robust:.1f} x the expected noise")
    if fit.cost > fit.start_cost + 1e-9:
        failed.append("the fit ended with a higher cost than it started with")
    if "time_offset" in fit.at_bound:
        lo, hi = cfg.time_offset_s
        failed.append(
            f"clock offset {fit.pose.time_offset_s:.3f} s at the bound of the fit "
            f"({lo:g} to {hi:g} s): the true offset is probably beyond it"
        )
    if set(fit.at_bound) - {"time_offset"}:
        degraded.append(f"at the bound of its search: {', '.join(fit.at_bound)}")
    shift = math.hypot(fit.pose.east_m, fit.pose.north_m)
    if shift > cfg.search_radius_m:
        degraded.append(
            f"fitted position {shift:.1f} m from the site file's, beyond the search "
            f"radius of {cfg.search_radius_m:g} m"
        )
    if len(fit.rows) and fit.replaced > cfg.max_replaced_share * len(fit.rows):
        degraded.append(
            f"{fit.replaced} of {len(fit.rows)} rows have no reference at the fitted clock offset"
        )
    figures["reference_vehicles_in_view"] = in_view
    if in_view is not None and vehicles < cfg.min_view_share * in_view:
        degraded.append(
            f"{vehicles} matched vehicles of {in_view} of the reference's passing through "
            "the sensor's view at the fitted pose (a wrong pose explains a few by chance)"
        )
    degraded += list(notes)
    limits = (("position_m", cfg.max_sigma_position_m, "m"),
              ("heading_deg", cfg.max_sigma_heading_deg, "deg"),
              ("time_offset_s", cfg.max_sigma_time_s, "s"))  # fmt: skip
    for name, limit, unit in limits:
        value = sig[name]
        if value is None or value > limit:
            shown = "undetermined" if value is None else f"{value:.3g} {unit}"
            degraded.append(f"1-sigma of {name} {shown}, more than {limit:g} {unit}")
    if rival is not None and _inliers(rival) >= cfg.ambiguous_ratio * _inliers(fit):
        degraded.append(
            f"ambiguous: another pose (heading {rival.pose.heading_deg:.1f} deg) fits "
            f"{_inliers(rival)} rows against {_inliers(fit)}"
        )
    status = "failed" if failed else "degraded" if degraded else "ok"
    return status, failed + degraded, figures


def _entry(site_entry: SensorEntry, fit: PoseFit, plane: TangentPlane) -> dict[str, Any]:
    """The sensors.json entry: WGS84 pose and the ENU transform anchored at it."""
    lat, lon, _ = geodetic_from_enu([fit.pose.east_m, fit.pose.north_m], plane.lat0_deg,
                                    plane.lon0_deg)  # fmt: skip
    # the heading in the ENU frame anchored at the sensor (meridians converge: tiny)
    return {
        "kind": site_entry.kind,
        "lat": float(lat),
        "lon": float(lon),
        "heading_deg": fit.pose.heading_deg % 360.0,
        "time_offset_s": fit.pose.time_offset_s,
        "R_enu_to_sensor": rotation_enu_to_sensor(fit.pose.heading_deg).tolist(),
        "t_enu_to_sensor": [0.0, 0.0, 0.0],
        # roadsync extension (radars): true range = (range_m - offset) / scale
        **(
            {
                "range_offset_m": fit.range_bias["offset_m"],
                "range_scale": 1.0 + fit.range_bias["scale"],
            }
            if fit.range_bias
            else {}
        ),
    }


def _failed(entry: SensorEntry, reason: str, t0: float, **extra: Any) -> SensorOutcome:
    fit = {"status": "failed", "reason": reason, "reasons": [reason],
           "seconds": time.perf_counter() - t0, **extra}  # fmt: skip
    return SensorOutcome(entry.id, entry.kind, None, fit)


def _pose_record(pose: SensorPose, plane: TangentPlane) -> dict[str, float]:
    lat, lon, _ = geodetic_from_enu([pose.east_m, pose.north_m], plane.lat0_deg, plane.lon0_deg)
    return {"lat": float(lat), "lon": float(lon), "east_m": pose.east_m,
            "north_m": pose.north_m, "heading_deg": pose.heading_deg,
            "time_offset_s": pose.time_offset_s}  # fmt: skip


def vehicles_in_view(
    fit: PoseFit, data: SensorData, ref_local: pd.DataFrame, cfg: SensorConfig
) -> int:
    """The reference's vehicles that spend at least ``min_common`` fit samples (at
    ``fit_rate_hz``) inside the sensor's view at the fitted pose while it records: the
    view taken from its own rows (their 99th-percentile range, their 1st to 99th
    percentile bearing), the reference's box centres seen from the pose."""
    if len(data.t_s) == 0 or ref_local.empty:
        return 0
    bearing = np.degrees(np.arctan2(data.xy[:, 1], data.xy[:, 0]))
    b_lo, b_hi = np.quantile(bearing, [0.01, 0.99])
    r_hi = float(np.quantile(data.range_m, 0.99))
    off = fit.pose.time_offset_s
    t = ref_local["timestamp"].to_numpy(float)
    during = (t >= data.t_s.min() - off) & (t <= data.t_s.max() - off)
    ref = ref_local[during]
    xy = sensor_from_enu(ref[["east_m", "north_m"]].to_numpy(float), fit.pose)
    b = np.degrees(np.arctan2(xy[:, 1], xy[:, 0]))
    inside = (np.hypot(xy[:, 0], xy[:, 1]) <= r_hi) & (b >= b_lo) & (b <= b_hi)
    seen = ref[inside]
    if seen.empty:
        return 0
    slots = np.floor(seen["timestamp"].to_numpy(float) * cfg.fit_rate_hz)
    per = pd.DataFrame({"k": seen["track_id"].to_numpy(), "s": slots}).drop_duplicates()
    return int((per["k"].value_counts() >= cfg.min_common).sum())


@dataclass
class _Attempt:
    """One way of fitting a sensor (a reflection mode, a search radius) and its result."""

    cfg: SensorConfig
    data: SensorData
    best: PoseFit | None
    source: str
    rival: PoseFit | None
    search: list[dict[str, Any]]
    in_view: int | None = None
    notes: list[str] = field(default_factory=list)  # reasons to degrade
    info: list[str] = field(default_factory=list)  # worth saying, not against the fit

    @property
    def robust(self) -> float:
        if self.best is None or not len(self.best.whitened):
            return math.inf
        return float(1.4826 * np.median(np.abs(self.best.whitened)))


def _attempt(entry: SensorEntry, data: SensorData, ref_local: pd.DataFrame, table: ReferenceTable,
             grid: RefGrid, cfg: SensorConfig) -> _Attempt:  # fmt: skip
    starts, search = _candidates(entry, data, ref_local, cfg)
    best, source, rival = _best_fit(starts, data, grid, table, cfg)
    if best is not None:
        best = with_range_terms(best, data, table, cfg)
    out = _Attempt(cfg, data, best, source, rival, search)
    if best is not None:
        out.in_view = vehicles_in_view(best, data, ref_local, cfg)
    return out


def _explains_few(a: _Attempt) -> bool:
    if a.best is None:
        return True
    matched = len(set(a.best.pairs.values()))
    return a.in_view is not None and matched < a.cfg.min_view_share * a.in_view


def _radial_flipped(a: _Attempt, table: ReferenceTable) -> bool:
    """Whether the sensor's range rates, negated, match the reference vehicles' own
    range rates (at the fitted pose, on the matched rows) clearly better than as given
    (the contract: positive = moving away)."""
    fit, data = a.best, a.data
    if fit is None or not data.has_radial:
        return False
    sub = data.subset(fit.rows)
    refs = pd.Series(fit.pairs).reindex(sub.track_id).to_numpy().astype(str)
    at = table.at(refs, sub.t_s - fit.pose.time_offset_s, a.cfg.max_time_gap_s,
                  ("east_m", "north_m", "ve_mps", "vn_mps"))  # fmt: skip
    de = at["east_m"].to_numpy() - fit.pose.east_m
    dn = at["north_m"].to_numpy() - fit.pose.north_m
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = (at["ve_mps"].to_numpy() * de + at["vn_mps"].to_numpy() * dn) / np.hypot(de, dn)
    ok = np.isfinite(rate) & np.isfinite(sub.radial_mps) & (np.abs(rate) > 1.0)
    if ok.sum() < 20:
        return False
    as_given = float(np.median(np.abs(sub.radial_mps[ok] - rate[ok])))
    flipped = float(np.median(np.abs(-sub.radial_mps[ok] - rate[ok])))
    return flipped < 0.5 * as_given


def _fit_mode(entry: SensorEntry, data: SensorData, ref_local: pd.DataFrame, table: ReferenceTable,
              grid: RefGrid, cfg: SensorConfig) -> _Attempt:  # fmt: skip
    """One reflection mode: the search and fit; a wider search where the fit explains
    few of the reference's vehicles in view; the range rate checked for its sign."""
    a = _attempt(entry, data, ref_local, table, grid, cfg)
    if _explains_few(a) and cfg.wide_search_radius_m > cfg.search_radius_m:
        wide = replace(cfg, search_radius_m=cfg.wide_search_radius_m)
        b = _attempt(entry, data, ref_local, table, grid, wide)
        b.search = a.search + b.search
        if b.best is not None and (a.best is None or _inliers(b.best) > _inliers(a.best)):
            b.info.append(
                f"found by a second search within {wide.search_radius_m:g} m (the first, "
                f"within {cfg.search_radius_m:g} m, explained few of the vehicles in view)"
            )
            a = b
    if _radial_flipped(a, table):
        blind = replace(data, radial_mps=np.full(len(data.t_s), np.nan))
        b = _fit_mode(entry, blind, ref_local, table, grid, cfg)
        b.notes.append(
            "radial_speed_mps has the opposite sign of the contract's (positive = moving "
            "away): the column was ignored"
        )
        return b
    return a


def _modes(entry: SensorEntry, cfg: SensorConfig) -> list[str]:
    mode = cfg.reports or entry.reports
    return ["surface", "centre"] if mode == "auto" else [mode]


def _choose(attempts: dict[str, _Attempt]) -> tuple[str, _Attempt]:
    """The reflection mode whose fit has the lowest robust sigma; with ``auto``, a note
    where the other fits about as well at a clearly different pose."""
    mode, a = min(attempts.items(), key=lambda kv: kv[1].robust)
    other = next((o for m, o in attempts.items() if m != mode and o.best is not None), None)
    if a.best is None or other is None or other.best is None:
        return mode, a
    cfg = a.cfg
    sig = _sigmas(a.best.cov)
    d = math.hypot(a.best.pose.east_m - other.best.pose.east_m,
                   a.best.pose.north_m - other.best.pose.north_m)  # fmt: skip
    dh = abs(float(wrap_deg(a.best.pose.heading_deg - other.best.pose.heading_deg)))
    sp, sh = sig["position_m"] or math.inf, sig["heading_deg"] or math.inf
    differ = d > cfg.auto_differ_sigma * sp or dh > cfg.auto_differ_sigma * sh
    if other.robust <= cfg.auto_close_ratio * a.robust and differ:
        a.notes.append(
            f"reports: 'surface' and 'centre' fit about equally (robust sigma "
            f"{attempts['surface'].robust:.2f} and {attempts['centre'].robust:.2f}) but "
            f"their poses differ by {d:.2f} m and {dh:.2f} deg: set 'reports' in the site file"
        )
    return mode, a


def _run(site: Site, entry: SensorEntry, ref: pd.DataFrame, cfg: SensorConfig, t0: float,
         tracks: pd.DataFrame) -> SensorOutcome:  # fmt: skip
    if ref.empty:
        refs = ", ".join(str(r.tracks) for r in site.reference)
        raise InputError(f"the reference tracks ({refs}) have no rows: nothing to fit against",
                         file=str(site.path(entry.tracks)))  # fmt: skip
    data = thinned(sensor_data(tracks, entry.kind, cfg), cfg.fit_rate_hz)
    _check_overlap(entry, data, ref, cfg, site)
    plane = TangentPlane(entry.lat, entry.lon)
    ref_local = reference_enu(ref, plane, cfg)
    table = ReferenceTable(ref_local)
    grid = RefGrid(ref_local)
    attempts = {
        m: _fit_mode(entry, data, ref_local, table, grid,
                     replace(cfg, reflection_model=m == "surface"))
        for m in _modes(entry, cfg)
    }  # fmt: skip
    mode, att = _choose(attempts)
    best, source, rival, search = att.best, att.source, att.rival, att.search
    start = {"lat": entry.lat, "lon": entry.lon, "heading_deg": entry.heading_deg}
    if best is None:
        reason = (
            f"fewer than {cfg.min_matched_vehicles} of the reference's vehicles match this "
            f"sensor's tracks from any start (the installer's and {len(search)} of the "
            f"heading search within {att.cfg.search_radius_m:g} m): it sees nothing the "
            "reference sees, or it is farther from its site-file position"
        )
        return _failed(entry, reason, t0, start=start, search=search)
    status, reasons, figures = assess(best, rival, att.data, att.cfg, in_view=att.in_view,
                                      notes=tuple(att.notes))  # fmt: skip
    fit = {"status": status, "reasons": reasons, **figures, "start": start,
           "start_source": source, "search": search, "rounds": best.rounds,
           "notes": att.info, "reports": mode,
           "robust_sigma_by_reports": {m: a.robust for m, a in attempts.items()},
           "after": _pose_record(best.pose, plane), "range_bias": best.range_bias or None,
           "after_by_reports": {m: _pose_record(a.best.pose, plane)
                                for m, a in attempts.items() if a.best is not None},
           "shift_m": math.hypot(best.pose.east_m, best.pose.north_m),
           "seconds": time.perf_counter() - t0}  # fmt: skip
    if status == "failed":
        fit["reason"] = "; ".join(reasons)
        return SensorOutcome(entry.id, entry.kind, None, fit)
    return SensorOutcome(entry.id, entry.kind, {**_entry(entry, best, plane), "fit": fit}, fit)


def sync_sensor(
    site: Site, entry: SensorEntry, ref: pd.DataFrame, cfg: SensorConfig | None = None
) -> SensorOutcome:
    """Synchronise one radar or LiDAR against the site's reference tracks (``ref`` as
    :func:`roadsync.sync.pipeline.load_reference` reads them); never raises for the
    sensor's own trouble."""
    cfg = cfg or SensorConfig()
    t0 = time.perf_counter()
    rows: dict[str, Any] = {}
    try:
        tracks = read_sensor_tracks(site.path(entry.tracks), entry.kind)
        rows = {"read": len(tracks)}
        out = _run(site, entry, ref, cfg, t0, tracks)
    except RoadsyncError as exc:
        log.warning("sensor %s failed: %s", entry.id, exc)
        return _failed(entry, str(exc), t0, **({"input_rows": rows} if rows else {}))
    except Exception as exc:  # one sensor's bug or odd input must not stop the others
        log.exception("sensor %s failed", entry.id)
        reason = f"internal error while synchronising ({type(exc).__name__}: {exc})"
        return _failed(entry, reason, t0)
    out.fit["input_rows"] = rows
    return out


def sync_sensors(
    site: Site, ref: pd.DataFrame, cfg: SensorConfig | None = None
) -> dict[str, SensorOutcome]:
    """Every sensor of the site (``sensors:``), in the site file's order."""
    return {e.id: sync_sensor(site, e, ref, cfg) for e in site.sensors}


def write_sensors_json(
    path: str | Path, site_name: str, outcomes: dict[str, SensorOutcome]
) -> Path:
    """``sensors.json``: usable sensors under ``sensors``, failed ones (status and reason)
    under ``failed``, as cameras.json does."""
    data = {
        "roadsync": __version__,
        "site": site_name,
        "sensors": {k: o.entry for k, o in outcomes.items() if o.entry is not None},
        "failed": {k: {"kind": o.kind, **o.fit} for k, o in outcomes.items() if o.entry is None},
    }
    return write_json_atomic(path, data)
