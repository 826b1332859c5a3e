"""``roadsync monitor``: watch calibrated cameras against the reference as the tracks
grow, detect a moved or re-zoomed camera, and re-synchronise it.

The site file names the reference and camera track files (each a CSV file that grows, or
a folder of chunk files); ``cameras.json`` the calibrations. Every ``step_s`` of site
time, the camera tracks that ended (no row for ``settle_s``) are localised with the
camera's current calibration and matched with the reference (:mod:`.resync`); each
matched track is one sample of the camera's normalised residual (along and across the
line of sight). The first ``learn`` samples after a calibration learn their in-control
centre and spread; then a CUSUM (:mod:`.detect`) with the threshold of the stated
false-alarm rate watches them; a second test (:class:`.detect.ShareTest`) watches the
share of the camera's ended tracks that the reference matches, so that a camera knocked
so far that its tracks no longer match (no samples at all) raises an alarm too
(``statistic`` ``matched-``); the camera's stated false-alarm rate is shared by the five
one-sided tests. On an alarm the change time is estimated, and once
``refit_s`` seconds of data after it are in the window the camera is re-fitted on them,
started from the old calibration (:func:`.resync.refit`: the rotation and, where it
changed, the focal length; the pole, the lens and the clock kept). Where the camera still
moved while those data were taken (a drift), it is re-fitted again, at most
``refit_retries`` times, on the data from where it was last seen moving. Once twice
``refit_s`` of data after the change are in, the camera is fitted once more, from the
first re-fit, on all of them (``refit_again``: the calibration keeps its ``valid_from``;
the alert ``refined``), and learns its residuals anew. Outputs, in ``--out DIR``:

- ``cameras.json``: the current calibrations (a re-fitted camera with ``valid_from``, the
  change time) and ``history`` (the calibrations replaced, with ``valid_from`` /
  ``valid_to``, and ``replaced_because``: the alert), written atomically;
- ``alerts.jsonl``: one JSON object a line (camera, time, change_time, statistic, what
  changed, by how much, status ``detected`` then ``resynchronised`` (then ``refined``)
  or ``refit_failed``; ``refit_from`` / ``refit_to``: the re-fit's data), the file
  rewritten atomically at each alert;
- ``residuals.csv``: every sample (camera, t_end, along, across, the CUSUM, the state),
  appended as they come (for the report);
- ``monitor.json``: the test's settings (ARL0, threshold, the rate claimed) per camera.

Only the window (``window_s`` seconds of rows per stream) is kept in memory.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from roadsync.io.atomic import atomic_write
from roadsync.io.cameras_json import (
    CalibratedCamera,
    read_cameras_file,
    write_cameras_json,
    write_json_atomic,
)
from roadsync.io.site import load_site
from roadsync.monitor.detect import (
    Baseline,
    Cusum,
    ShareTest,
    change_point,
    cusum_threshold,
    cusum_threshold_empirical,
)
from roadsync.monitor.resync import COMPONENTS, full_refit, refit, vehicle_residuals
from roadsync.monitor.window import GrowingTable, SlidingWindow
from roadsync.sync.reference_kind import surface_tracks_to_centres

__all__ = ["CameraWatch", "MonitorConfig", "camera_test", "run_monitor", "track_matches"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MonitorConfig:
    """The monitor's settings (defaults commented)."""

    window_s: float = 600.0  # seconds of rows kept per stream (the refit's data among them)
    step_s: float = 10.0  # site time between evaluations
    settle_s: float = 5.0  # a camera track without a row for this long has ended
    min_rows: int = 10  # rows of a matched track for it to be a sample
    learn: int = 200  # samples that learn the in-control centre, spread and tails
    k: float = 1.0  # CUSUM reference value: designed for a shift of 2 spreads
    # the matched-share test (detect.ShareTest): designed for the share of the camera's
    # tracks that the reference matches falling to this times its learnt value
    share_ratio: float = 0.5
    clip: float = 3.0  # standardised samples clipped at +-clip
    false_alarm_days: float = 365.0  # the stated mean time between false alarms, per camera
    refit_s: float = 180.0  # seconds of data after a change for the re-fit
    refine_s: float = 120.0  # rows before an alarm searched for the change time
    # the re-fit: "rotation" (pan, tilt, roll and, where it changed, the focal length;
    # the rest kept: resync.refit) or "full" (the whole sync_camera: resync.full_refit)
    refit: str = "rotation"
    refit_retries: int = 3  # re-fits again, later, of a camera that still moved
    # once twice refit_s of data after the change are in (and the window holds them), the
    # re-fitted camera is fitted once more on all of them: the first re-fit puts the
    # camera right within refit_s, the second halves the variance of what it solved
    refit_again: bool = True
    poll_s: float = 2.0  # --follow: seconds between polls
    read_bytes: int = 1 << 20  # at most this much of a growing file per poll (~15,000 rows)
    # h for the learning samples' own distribution ("empirical"), or as if they were
    # normal ("normal", Siegmund: claims too few false alarms, kept for the benchmark)
    threshold: str = "empirical"


def _tests() -> int:
    return 2 * len(COMPONENTS) + 1  # up and down per component, and the matched share


def track_matches(
    cam_rows: pd.DataFrame, vehicles: pd.DataFrame, offset_s: float, min_rows: int
) -> pd.DataFrame:
    """The camera tracks of ``cam_rows`` (camera clock) with at least ``min_rows`` rows:
    track_id, t_start, t_end (site time) and ``matched`` (a sample of ``vehicles``, the
    residuals' matched tracks, with at least ``min_rows`` matched rows), sorted by t_end."""
    if cam_rows.empty:
        return pd.DataFrame({"track_id": [], "t_start": [], "t_end": [], "matched": []})
    t = cam_rows["timestamp"].to_numpy(float) - offset_s
    g = pd.Series(t).groupby(cam_rows["track_id"].astype(str).to_numpy())
    out = pd.DataFrame({"t_start": g.min(), "t_end": g.max(), "rows": g.size()})
    out = out[out["rows"] >= min_rows].rename_axis("track_id").reset_index()
    ok = set()
    if not vehicles.empty:
        ok = set(vehicles.loc[vehicles["rows"] >= min_rows, "track_id"].astype(str))
    out["matched"] = out["track_id"].isin(ok)
    return out.sort_values("t_end", kind="stable").reset_index(drop=True)


@dataclass
class CameraWatch:
    """One camera's test: its calibration, the learning, the CUSUM and the change."""

    calibration: CalibratedCamera
    cfg: MonitorConfig
    state: str = "learning"  # learning, watching, changed
    learn_after: float = -math.inf
    baseline: Baseline = field(init=False)
    cusum: Cusum | None = None
    arl0_samples: float = math.nan
    change: dict[str, Any] | None = None
    rows: pd.DataFrame = field(default_factory=pd.DataFrame)  # recent residual rows
    samples: int = 0
    max_cusum: float = 0.0  # the largest statistic seen while watching
    h_gaussian: float = math.nan  # the threshold were the samples normal (Siegmund)
    share: ShareTest | None = None  # the matched-share test, once learnt
    share_learnt: list[int] = field(default_factory=lambda: [0, 0])  # matched, tracks
    share_recent: deque[tuple[float, float]] = field(default_factory=deque)  # (t_end, llr)
    max_share: float = 0.0  # the largest matched-share statistic seen
    # after a re-fit: (its data's start, the calibration before the change, the change)
    # for the second re-fit on twice the data (MonitorConfig.refit_again)
    again: tuple[float, CalibratedCamera, dict[str, Any]] | None = None

    def __post_init__(self) -> None:
        self.baseline = Baseline(self.cfg.learn, self.cfg.clip)

    def restart(self, calibration: CalibratedCamera, learn_after: float) -> None:
        self.calibration, self.learn_after = calibration, learn_after
        self.state, self.cusum, self.change = "learning", None, None
        self.baseline = Baseline(self.cfg.learn, self.cfg.clip)
        self.rows = pd.DataFrame()
        self.share, self.share_learnt, self.share_recent = None, [0, 0], deque()

    def settings(self) -> dict[str, Any]:
        rate = self.baseline.rate_per_hour() if self.baseline.ready else math.nan
        return {
            "state": self.state,
            "samples_per_hour": rate,
            "arl0_samples_per_test": self.arl0_samples,
            "tests": _tests(),
            "k": self.cfg.k,
            "h": None if self.cusum is None else self.cusum.h,
            "h_if_normal": self.h_gaussian,
            "max_cusum": self.max_cusum,
            "false_alarms_per_year_claimed": 365.0 / self.cfg.false_alarm_days,
            "matched_share": None if self.share is None else self.share.p0,
            "matched_share_h": None if self.share is None else self.share.h,
            "max_matched_share_statistic": self.max_share,
            "centre": None if self.baseline.centre is None else self.baseline.centre.tolist(),
            "spread": None if self.baseline.spread is None else self.baseline.spread.tolist(),
        }

    def add(self, vehicles: pd.DataFrame, rows: pd.DataFrame) -> list[dict[str, Any]]:
        """Add samples (sorted by t_end) and their rows; the alarms raised."""
        alarms: list[dict[str, Any]] = []
        if not rows.empty:
            keep = pd.concat([self.rows, rows], ignore_index=True) if len(self.rows) else rows
            t = keep["timestamp"].to_numpy(float)
            self.rows = keep[t >= t.max() - self.cfg.refine_s].reset_index(drop=True)
        if vehicles.empty:
            return alarms
        x = vehicles[list(COMPONENTS)].to_numpy(float)
        t_start, t_end = (vehicles[c].to_numpy(float) for c in ("t_start", "t_end"))
        return self.add_samples(t_start, t_end, x)

    def add_samples(
        self, t_start: np.ndarray, t_end: np.ndarray, x: np.ndarray
    ) -> list[dict[str, Any]]:
        """``add`` on arrays: each sample's start and end (sorted by end) and components
        (one row each, in COMPONENTS' order)."""
        alarms: list[dict[str, Any]] = []
        for t0, t1, xi in zip(t_start, t_end, x, strict=True):
            if self.state == "changed":
                break
            self.samples += 1
            if self.state == "learning":
                if t0 >= self.learn_after:
                    self._learn(xi, float(t1))
                continue
            assert self.cusum is not None
            z = self.baseline.standardise(xi, self.cfg.clip)
            hit = self.cusum.push(z)
            self.max_cusum = max(self.max_cusum, float(self.cusum.s.max()))
            if hit is not None:
                alarms.append(self._alarm(hit, float(t1)))
        return alarms

    def add_tracks(self, tracks: pd.DataFrame) -> list[dict[str, Any]]:
        """Add ended camera tracks (``track_matches``: t_start, t_end, matched; sorted by
        t_end) to the matched-share test; the alarms raised. Its learning counts the
        tracks that end while the residuals learn; it starts with the residuals' test."""
        cols = [tracks[c].to_numpy() for c in ("t_start", "t_end", "matched")]
        return self.add_track_arrays(*cols)

    def add_track_arrays(
        self, t_start: np.ndarray, t_end: np.ndarray, matched: np.ndarray
    ) -> list[dict[str, Any]]:
        """``add_tracks`` on arrays."""
        alarms: list[dict[str, Any]] = []
        for t0, t1, ok in zip(t_start, t_end, matched, strict=True):
            if self.state == "changed":
                break
            if self.state == "learning":
                if t0 >= self.learn_after:
                    self.share_learnt[0] += int(bool(ok))
                    self.share_learnt[1] += 1
                continue
            if self.share is None:
                self.share = self._share_test()
                if self.share is None:
                    continue
            llr = self.share.llr(bool(ok))
            self.share_recent.append((float(t1), llr))
            horizon = float(t1) - self.cfg.refine_s
            while self.share_recent and self.share_recent[0][0] < horizon:
                self.share_recent.popleft()
            hit = self.share.push(bool(ok))
            self.max_share = max(self.max_share, self.share.s)
            if hit:
                alarms.append(self._share_alarm(float(t1)))
        return alarms

    def _share_test(self) -> ShareTest | None:
        """The matched-share test from the learning's counts: its run length in tracks
        is the stated time between false alarms times the tracks per hour (the matched
        ones per hour while learning over the share), times the camera's tests."""
        matched, tracks = self.share_learnt
        rate = self.baseline.rate_per_hour()
        if tracks < 10 or matched < 1 or not math.isfinite(rate):
            return None
        per_test = self.cfg.false_alarm_days * 24.0 * rate * tracks / matched * _tests()
        return ShareTest.learned(matched, tracks, per_test, self.cfg.share_ratio)

    def _share_alarm(self, t: float) -> dict[str, Any]:
        assert self.share is not None
        times = np.array([r[0] for r in self.share_recent])
        llr = np.array([r[1] for r in self.share_recent])
        t_change = change_point(times, llr, 0.0)
        self.state = "changed"
        self.change = {
            "camera": self.calibration.id,
            "time": t,
            "change_time": t_change if math.isfinite(t_change) else t,
            "statistic": "matched-",
            "cusum": self.share.s,
            "threshold": self.share.h,
            "matched_share_learnt": self.share.p0,
            "matched_share_recent": float(np.mean(llr == self.share.llr(True))),
            "status": "detected",
        }
        return dict(self.change)

    def _learn(self, x: np.ndarray, t: float) -> None:
        self.baseline.add(x, t)
        if not self.baseline.ready:
            return
        rate = self.baseline.rate_per_hour()
        per_test = self.cfg.false_alarm_days * 24.0 * rate * _tests()
        self.arl0_samples = per_test
        z = self.baseline.standardise(np.stack(self.baseline.samples), self.cfg.clip)
        h = max(
            cusum_threshold_empirical(sign * z[:, i], self.cfg.k, per_test)
            for i in range(len(COMPONENTS))
            for sign in (1.0, -1.0)
        )
        self.h_gaussian = cusum_threshold(per_test, self.cfg.k)
        if self.cfg.threshold == "normal":
            h = self.h_gaussian
        self.cusum = Cusum(COMPONENTS, self.cfg.k, h)
        self.state = "watching"

    def _alarm(self, hit: tuple[str, int], t: float) -> dict[str, Any]:
        name, sign = hit
        assert self.cusum is not None and self.baseline.centre is not None
        i = COMPONENTS.index(name)
        rows = self.rows if len(self.rows) else pd.DataFrame({"timestamp": [], name: []})
        rows = rows.sort_values("timestamp")
        rows = rows[rows["timestamp"] <= t]
        z = sign * (rows[name].to_numpy(float) - self.baseline.centre[i]) / self.baseline.spread[i]  # type: ignore[index]
        t_change = change_point(rows["timestamp"].to_numpy(float), np.clip(z, -10, 10), self.cfg.k)
        if not math.isfinite(t_change):
            t_change = t
        self.state = "changed"
        self.change = {
            "camera": self.calibration.id,
            "time": t,
            "change_time": t_change,
            "statistic": f"{name}{'+' if sign > 0 else '-'}",
            "cusum": float(self.cusum.s.max()),
            "threshold": self.cusum.h,
            "status": "detected",
        }
        return dict(self.change)


def camera_test(
    vehicles: pd.DataFrame, cfg: MonitorConfig, tracks: pd.DataFrame | None = None
) -> dict[str, Any]:
    """The monitor's test over a table of samples of one unchanged camera (sorted by
    t_end) and, where given, its ended tracks (``track_matches``: the matched-share
    test), fed as the monitor does (every ``step_s``), restarting after each alarm as a
    re-fit would: the alarms raised and the rate the test claims (for the false-alarm
    benchmark)."""
    cal = CalibratedCamera("x", 0, 0, 1, 1, 1.0, 0.0, 10.0, 0.0, 1.0, 0.5, 0.5)
    watch = CameraWatch(cal, cfg)
    v = vehicles[vehicles["rows"] >= cfg.min_rows].sort_values("t_end", kind="stable")
    tr = tracks if tracks is not None else track_matches(pd.DataFrame(), v, 0.0, 1)
    tr = tr.sort_values("t_end", kind="stable")
    tv, tt = v["t_end"].to_numpy(float), tr["t_end"].to_numpy(float)
    v_start, v_x = v["t_start"].to_numpy(float), v[list(COMPONENTS)].to_numpy(float)
    t_start, t_ok = tr["t_start"].to_numpy(float), tr["matched"].to_numpy(bool)
    alarms: list[dict[str, Any]] = []
    kinds: dict[str, int] = {}
    if len(tv):
        first = min(tv.min(), tt.min() if len(tt) else math.inf)
        last = max(tv.max(), tt.max() if len(tt) else -math.inf)
        after = -math.inf  # samples up to the last alarm are spent
        for a in np.arange(math.floor(first / cfg.step_s) * cfg.step_s, last + cfg.step_s,
                           cfg.step_s):  # fmt: skip
            b = a + cfg.step_s
            iv, it = (
                slice(
                    max(np.searchsorted(x, a, "left"), np.searchsorted(x, after, "right")),
                    np.searchsorted(x, b, "left"),
                )
                for x in (tv, tt)
            )
            got = watch.add_samples(v_start[iv], tv[iv], v_x[iv]) or watch.add_track_arrays(
                t_start[it], tt[it], t_ok[it]
            )
            if got:
                alarms.append(got[0])
                kinds[got[0]["statistic"]] = kinds.get(got[0]["statistic"], 0) + 1
                after = float(got[0]["time"])
                watch.restart(cal, after)
    span_h = (float(tv.max()) - float(tv.min())) / 3600.0 if len(tv) else 0.0
    return {
        "samples": len(v),
        "tracks": len(tr),
        "hours": span_h,
        "false_alarms": len(alarms),
        "false_alarms_by_statistic": kinds,
        "alarm_times_s": [a["time"] for a in alarms],
        "change_times_s": [a["change_time"] for a in alarms],
        **watch.settings(),
    }


# ------------------------------------------------------------------------ the stream


@dataclass
class _Stream:
    reader: GrowingTable
    window: SlidingWindow
    offset_s: float = 0.0  # camera clock minus site clock (cameras)
    done: bool = False

    @property
    def latest_site(self) -> float:
        return self.window.latest - self.offset_s


class Monitor:
    """The state of one ``roadsync monitor`` run (see the module's description)."""

    def __init__(
        self, site_file: str | Path, cameras_file: str | Path, out: str | Path, cfg: MonitorConfig
    ) -> None:
        self.cfg, self.out = cfg, Path(out)
        site = load_site(site_file)
        self.site_name = site.name
        cams = read_cameras_file(cameras_file)
        self.out.mkdir(parents=True, exist_ok=True)  # only once the inputs are read
        self.failed, self.history = dict(cams.failed), {k: list(v) for k, v in cams.history.items()}
        self.cameras = dict(cams.cameras)
        self.refs = [
            _Stream(GrowingTable(site.path(r.tracks), "reference"), SlidingWindow(cfg.window_s))
            for r in site.reference
        ]
        self.ref_entries = list(site.reference)
        self.streams: dict[str, _Stream] = {}
        self.watch: dict[str, CameraWatch] = {}
        for entry in site.cameras:
            cal = self.cameras.get(entry.id)
            if cal is None or entry.tracks is None:
                continue
            self.streams[entry.id] = _Stream(
                GrowingTable(site.path(entry.tracks), "camera"),
                SlidingWindow(cfg.window_s),
                cal.time_offset_s,
            )
            self.watch[entry.id] = CameraWatch(cal, cfg)
        self.scored: dict[str, dict[str, float]] = {c: {} for c in self.streams}
        self.alerts: list[dict[str, Any]] = []
        self.next_eval = -math.inf
        self.samples_written = 0
        self._residuals = self.out / "residuals.csv"
        self._residuals.unlink(missing_ok=True)
        write_cameras_json(
            self.out / "cameras.json", self.site_name, self.cameras, self.failed, self.history
        )

    # -- reading
    def poll(self) -> bool:
        """Read what is new, the streams furthest behind first; whether anything was."""
        got = False
        everyone = [*self.refs, *self.streams.values()]
        known = [s.latest_site for s in everyone if math.isfinite(s.latest_site)]
        lead = min(known) + 30.0 if len(known) == len(everyone) else math.inf
        for s in everyone:
            if s.latest_site > lead:
                continue
            df = s.reader.poll(self.cfg.read_bytes)
            if df is not None and len(df):
                if s in self.refs:  # a radar's reflections, moved to the centres (per part)
                    r = self.ref_entries[self.refs.index(s)]
                    if r.reports == "surface" and r.lat is not None and r.lon is not None:
                        df = surface_tracks_to_centres(df, r.lat, r.lon)
                if len(self.refs) > 1 and s in self.refs:
                    df = df.assign(track_id=f"{self.refs.index(s)}:" + df["track_id"].astype(str))
                s.window.push(df)
                got = True
        return got

    def site_now(self) -> float:
        """The site time up to which every stream has data."""
        times = [s.latest_site for s in [*self.refs, *self.streams.values()]]
        return min(times) if times else -math.inf

    def reference(self, t0: float, t1: float) -> pd.DataFrame:
        parts = [s.window.between(t0, t1) for s in self.refs]
        parts = [p for p in parts if len(p)]
        return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()

    # -- evaluating
    def evaluate_until(self, t: float) -> None:
        if not math.isfinite(self.next_eval):
            self.next_eval = math.floor(t / self.cfg.step_s) * self.cfg.step_s
        while self.next_eval <= t:
            for cid in list(self.streams):  # a camera whose re-fit failed leaves
                if cid in self.streams:
                    self._evaluate(cid, self.next_eval)
            self.next_eval += self.cfg.step_s

    def _ended(self, cid: str, now: float) -> pd.DataFrame:
        """The window's rows of the camera's tracks that ended before ``now`` and were
        not scored yet."""
        s, scored = self.streams[cid], self.scored[cid]
        rows = s.window.rows
        if rows.empty:
            return rows
        t = rows["timestamp"].to_numpy(float) - self.watch[cid].calibration.time_offset_s
        last = pd.Series(t).groupby(rows["track_id"].to_numpy()).max()
        ended = last[(last < now - self.cfg.settle_s)].index
        ended = [i for i in ended if i not in scored]
        for i in ended:
            scored[i] = float(last[i])
        horizon = s.window.latest - s.offset_s - self.cfg.window_s
        for i in [i for i, v in scored.items() if v < horizon]:
            del scored[i]
        return rows[rows["track_id"].isin(ended)]

    def _evaluate(self, cid: str, now: float) -> None:
        watch = self.watch[cid]
        if watch.state == "changed":
            watch.again = None  # changed again before the second re-fit: that one is off
        elif watch.again is not None and now >= watch.again[0] + 2.0 * self.cfg.refit_s:
            self._refit_again(cid, now)
        if watch.state == "changed":  # tracks that end now are the re-fit's, not samples
            assert watch.change is not None
            self._ended(cid, now)
            if (
                now
                >= watch.change.get("refit_from", watch.change["change_time"]) + self.cfg.refit_s
            ):
                self._resync(cid)
            return
        rows = self._ended(cid, now)
        if rows.empty:
            return
        cal = watch.calibration
        t = rows["timestamp"].to_numpy(float) - cal.time_offset_s
        ref = self.reference(float(t.min()) - 1.0, float(t.max()) + 1.0)
        res = vehicle_residuals(cal, rows.reset_index(drop=True), ref)
        v = res.vehicles
        if len(v):
            v = v[v["rows"] >= self.cfg.min_rows].sort_values("t_end")
        # a camera whose tracks no longer match gives no samples: the matched share
        tracks = track_matches(rows, v, cal.time_offset_s, self.cfg.min_rows)
        alarms = watch.add(v, res.rows) if len(v) else []
        alarms += watch.add_tracks(tracks)
        if len(v):
            self._write_samples(cid, v, watch)
        for a in alarms:
            log.warning("camera %s changed at %.1f s (%s)", cid, a["change_time"], a["statistic"])
            self._alert(a)

    def _resync(self, cid: str) -> None:
        watch = self.watch[cid]
        assert watch.change is not None
        t0 = float(watch.change["change_time"])
        t_data = float(watch.change.get("refit_from", t0))
        old = watch.calibration
        s = self.streams[cid]
        cam = s.window.between(t_data + 1.0, math.inf, old.time_offset_s)
        ref = self.reference(t_data + 1.0, math.inf)
        how = full_refit if self.cfg.refit == "full" else refit
        new, fit = how(old, cam, ref) if len(cam) and len(ref) else (None, {})
        moving = new.fit.get("still_moving") if new is not None else None
        retries = int(watch.change.get("retries", 0))
        if isinstance(moving, dict) and moving.get("moving") and retries < self.cfg.refit_retries:
            # the camera still moved while the data were taken (a drift): once more on
            # the data from where it was last seen moving
            watch.change.update(refit_from=float(moving["later_from_s"]), retries=retries + 1)
            log.info("camera %s still moving; re-fit from %.1f s", cid, moving["later_from_s"])
            return
        alert = {**watch.change, "time": self.site_now()}
        alert_id = f"{cid}@{watch.change['time']:.1f}"
        entry = {**old.to_dict(), "valid_from": old.valid_from, "valid_to": t0}
        entry["replaced_because"] = f"alert {alert_id}: {watch.change['statistic']}"
        self.history.setdefault(cid, []).append(entry)
        if new is None:
            reason = fit.get("reason") or "; ".join(fit.get("reasons", [])) or "no data"
            alert.update(status="refit_failed", reason=reason, refit_from=t_data)
            self.cameras.pop(cid, None)
            self.failed[cid] = {**fit, "status": "failed", "reason": f"moved: {reason}"}
            del self.streams[cid], self.watch[cid]
        else:
            new = replace(new, valid_from=t0)
            self.cameras[cid] = new
            alert.update(
                status="resynchronised",
                changed=_changes(old, new, str(watch.change["statistic"])),
                fit_status=new.status,
            )
            change = dict(watch.change)
            watch.restart(new, t_data + self.cfg.refit_s)
            self.streams[cid].offset_s = new.time_offset_s
            alert.update(refit_from=t_data, refit_to=t_data + self.cfg.refit_s)
            # the window must still hold the first re-fit's data when twice them are in
            if self.cfg.refit_again and 2.0 * self.cfg.refit_s < self.cfg.window_s - 10.0:
                watch.again = (t_data, old, change)
        write_cameras_json(
            self.out / "cameras.json", self.site_name, self.cameras, self.failed, self.history
        )
        self._alert(alert)

    def _refit_again(self, cid: str, now: float) -> None:
        """The second re-fit after a change: on all the data since the change (twice
        the first's), started from the first re-fit, what changed tested against (and
        what did not held at) the calibration before the change, as the first re-fit
        did; kept where it succeeds and the camera no longer moved, else the first
        re-fit stays. The camera then learns its residuals anew (about 200 vehicles:
        some minutes in which it is not watched)."""
        watch = self.watch[cid]
        assert watch.again is not None
        t_data, old, change = watch.again
        watch.again = None
        first = watch.calibration
        cam = self.streams[cid].window.between(t_data + 1.0, math.inf, first.time_offset_s)
        ref = self.reference(t_data + 1.0, math.inf)
        if not (len(cam) and len(ref)):
            new, fit = None, {}
        elif self.cfg.refit == "full":
            new, fit = full_refit(first, cam, ref)
        else:  # measured against the camera before the change, started from the first
            new, fit = refit(old, cam, ref, start=first)
        moving = new.fit.get("still_moving") if new is not None else None
        if new is None or (isinstance(moving, dict) and moving.get("moving")):
            why = fit.get("reason") or ("still moving" if new is not None else "no data")
            log.info("camera %s: second re-fit not kept (%s)", cid, why)
            return
        new = replace(new, valid_from=first.valid_from)
        self.cameras[cid] = new
        watch.restart(new, now)
        self.streams[cid].offset_s = new.time_offset_s
        write_cameras_json(
            self.out / "cameras.json", self.site_name, self.cameras, self.failed, self.history
        )
        self._alert(
            {
                **change,
                "time": self.site_now(),
                "status": "refined",
                "changed": _changes(old, new, str(change["statistic"])),
                "fit_status": new.status,
                "refit_from": t_data,
                "refit_to": now,
            }
        )

    # -- writing
    def _alert(self, alert: dict[str, Any]) -> None:
        self.alerts.append(alert)
        text = "".join(json.dumps(a, default=float) + "\n" for a in self.alerts)
        atomic_write(self.out / "alerts.jsonl", lambda tmp: tmp.write_text(text, encoding="utf-8"))
        self.write_summary()

    def _write_samples(self, cid: str, v: pd.DataFrame, watch: CameraWatch) -> None:
        new = not self._residuals.exists()
        cusum = math.nan if watch.cusum is None else float(watch.cusum.s.max())
        with open(self._residuals, "a", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            if new:
                w.writerow(["camera", "t_end", "along", "across", "metres_rms", "cusum", "state"])
            for r in v.itertuples(index=False):
                w.writerow([cid, r.t_end, r.along, r.across, r.metres_rms, cusum, watch.state])
        self.samples_written += len(v)

    def write_summary(self) -> dict[str, Any]:
        summary = {
            "site": self.site_name,
            "settings": asdict(self.cfg),
            "cameras": {cid: w.settings() for cid, w in self.watch.items()},
            "alerts": len(self.alerts),
            "samples": self.samples_written,
            "max_rows_held": max(
                [s.window.max_rows for s in [*self.refs, *self.streams.values()]] or [0]
            ),
        }
        write_json_atomic(self.out / "monitor.json", summary)
        return summary


# the smallest change of each kind the monitor is specified for: the yardstick that
# makes an angle and a zoom comparable
_NOMINAL = {"pan_deg": 0.3, "tilt_deg": 0.3, "roll_deg": 0.3, "zoom_pct": 5.0}
# which changes move which residual: across the line of sight a pan, a roll or a zoom
# (off the image centre), along it a tilt or a zoom
_SHOWS = {"across": ("pan_deg", "roll_deg", "zoom_pct"), "along": ("tilt_deg", "zoom_pct")}


def _changes(old: CalibratedCamera, new: CalibratedCamera, statistic: str) -> dict[str, Any]:
    """What the re-fit changed: pan, tilt, roll (deg), zoom (%), and ``what``: of the
    changes that the alarming residual shows, those beyond 2 sigma of the re-fit (all of
    them where none is), the largest against the smallest change of its kind that the
    monitor is specified for (0.3 deg, 5 %)."""
    d = {
        "pan_deg": (new.heading_deg - old.heading_deg + 180.0) % 360.0 - 180.0,
        "tilt_deg": new.pitch_deg - old.pitch_deg,
        "roll_deg": new.roll_deg - old.roll_deg,
        "zoom_pct": 100.0 * (new.focal_px / old.focal_px - 1.0),
    }
    raw = new.fit.get("sigma")
    sig: dict[str, Any] = raw if isinstance(raw, dict) else {}
    focal_sd = sig.get("focal_px")
    sd: dict[str, Any] = {
        "pan_deg": sig.get("heading_deg"),
        "tilt_deg": sig.get("pitch_deg"),
        "roll_deg": sig.get("roll_deg"),
        "zoom_pct": None if focal_sd is None else 100.0 * float(focal_sd) / old.focal_px,
    }
    shown = _SHOWS.get(statistic.rstrip("+-"), tuple(d))
    sure = [k for k in shown if not isinstance(sd[k], int | float) or abs(d[k]) > 2.0 * sd[k]]
    what = max(sure or shown, key=lambda k: abs(d[k]) / _NOMINAL[k])
    return {**d, "what": what.split("_")[0], "sigma": sd}


def run_monitor(
    site_file: str | Path,
    cameras_file: str | Path,
    out: str | Path,
    cfg: MonitorConfig | None = None,
    *,
    follow: bool = False,
    stop: Callable[[], bool] | None = None,
) -> dict[str, Any]:
    """Run the monitor over the site's streams (to their end, or with ``follow`` until
    ``stop()`` says so); returns monitor.json's summary."""
    cfg = cfg or MonitorConfig()
    mon = Monitor(site_file, cameras_file, out, cfg)
    while True:
        got = mon.poll()
        mon.evaluate_until(mon.site_now())
        if got:
            continue
        if not follow or (stop is not None and stop()):
            break
        time.sleep(cfg.poll_s)
    if not follow:  # the streams ended: every track has ended
        mon.evaluate_until(mon.site_now() + cfg.settle_s + cfg.step_s)
    summary = mon.write_summary()
    from roadsync.report.monitor import write_monitor_page

    write_monitor_page(mon.out)
    return summary


def print_summary(summary: dict[str, Any], out: str | Path) -> str:
    """The lines ``roadsync monitor`` prints at the end."""
    lines = [f"{summary['alerts']} alert(s), {summary['samples']} samples; wrote {out}"]
    for cid, c in summary["cameras"].items():
        rate = c.get("samples_per_hour")
        rate_s = f"{rate:.0f} vehicles/h" if isinstance(rate, float) and rate == rate else "-"
        lines.append(
            f"  {cid}: {c['state']}, {rate_s}, claimed false alarms "
            f"{c['false_alarms_per_year_claimed']:g}/year"
        )
    return "\n".join(lines)
