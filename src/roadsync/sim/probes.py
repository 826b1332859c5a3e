"""Probe vehicles as the reference: a few of the simulated vehicles report their own GNSS.

A probe pass is one vehicle of the traffic that crosses the site (comes within
``ProbeSpec.cross_m`` of the origin), reported while within ``ProbeSpec.radius_m`` of
it, at ``rate_hz`` on the receiver's own epochs (a phase of its own on the traffic's
time grid). Its position error is a slow bias (a first-order Gauss-Markov process per
axis, time constant ``bias_tau_s``: it does not average away within a pass) plus white
noise; ``sigma_m`` is the per-axis standard deviation of the sum, the bias carrying
``bias_share`` of the variance. Heading and speed come from the receiver's Doppler
velocity (noise ``velocity_sigma_mps`` per axis: at a standstill the heading is
noise, as a real receiver's), or with ``heading_from="trace"`` from the reported
positions' differences. Every error is drawn on the traffic's time grid and the fixes
taken from it: a receiver at the grid's own rate (10 Hz on the default 0.1 s grid) has
every epoch, so a slower one's fixes are a subset of its fixes with the same errors (a
scene's 1 Hz and 10 Hz differ by the rate alone; two slower rates, 5 Hz and 1 Hz, draw
their phases apart and need not nest). As real probes are: one pass
(``dropouts``) loses its fix for ``dropout_s`` seconds near the site, and single epochs
drop out (``epoch_drop_prob``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from roadsync.geometry.geodesy import geodetic_from_enu

if TYPE_CHECKING:
    from roadsync.sim.scenario import ScenarioConfig

__all__ = ["PROBE_COLUMNS", "ProbeSpec", "gauss_markov", "observe_probes"]

PROBE_COLUMNS = ["timestamp", "track_id", "lat", "lon", "heading_deg", "speed_mps"]


@dataclass(frozen=True)
class ProbeSpec:
    """A fleet of probe vehicles reporting GNSS fixes (see the module)."""

    id: str = "probes-1"
    passes: int = 5
    rate_hz: float = 1.0
    sigma_m: float = 2.0  # per axis, bias and white noise together
    bias_share: float = 0.8  # of the variance
    bias_tau_s: float = 60.0
    velocity_sigma_mps: float = 0.15  # Doppler velocity, per axis
    heading_from: str = "receiver"  # "receiver" or "trace"
    radius_m: float = 150.0  # reported while this close to the origin
    cross_m: float = 25.0  # a pass comes this close to the origin
    min_pass_s: float = 15.0  # a pass is reported this long at least
    dropouts: int = 1  # passes that lose their fix once ...
    dropout_s: float = 8.0  # ... for this long, near the site
    epoch_drop_prob: float = 0.03
    first_track_id: int = 1

    def __post_init__(self) -> None:
        if not 1 <= self.passes <= 1000:
            raise ValueError(f"passes: expected 1 to 1000, got {self.passes}")
        if not 0.0 < self.rate_hz <= 100.0:
            raise ValueError(f"rate_hz: expected in (0, 100], got {self.rate_hz}")
        if self.sigma_m < 0 or not 0.0 <= self.bias_share <= 1.0 or self.bias_tau_s <= 0:
            raise ValueError(
                "sigma_m >= 0, bias_share in [0, 1], bias_tau_s > 0 expected, got "
                f"{self.sigma_m}, {self.bias_share}, {self.bias_tau_s}"
            )
        if self.heading_from not in ("receiver", "trace"):
            raise ValueError(f"heading_from: expected receiver or trace, got {self.heading_from!r}")
        if not 0.0 <= self.epoch_drop_prob < 1.0:
            raise ValueError(f"epoch_drop_prob: expected in [0, 1), got {self.epoch_drop_prob}")

    @property
    def bias_sigma_m(self) -> float:
        return self.sigma_m * float(np.sqrt(self.bias_share))

    @property
    def white_sigma_m(self) -> float:
        return self.sigma_m * float(np.sqrt(1.0 - self.bias_share))


def gauss_markov(
    t_s: np.ndarray, sigma: float, tau_s: float, rng: np.random.Generator, dims: int = 2
) -> np.ndarray:
    """A stationary first-order Gauss-Markov process (``dims`` independent axes) at the
    increasing times ``t_s``: standard deviation ``sigma``, correlation exp(-dt / tau)."""
    n = len(t_s)
    out = np.zeros((n, dims))
    if n == 0 or sigma == 0:
        return out
    out[0] = rng.normal(0.0, sigma, dims)
    a = np.exp(-np.diff(t_s) / tau_s)
    kick = rng.normal(0.0, 1.0, (n - 1, dims)) * (sigma * np.sqrt(1.0 - a * a))[:, None]
    for k in range(1, n):
        out[k] = a[k - 1] * out[k - 1] + kick[k - 1]
    return out


def _candidates(moving: pd.DataFrame, spec: ProbeSpec, config: ScenarioConfig) -> list[int]:
    """Vehicles that cross the site inside the scene's time: within ``cross_m`` of the
    origin at some time and reported (within ``radius_m``) ``min_pass_s`` at least."""
    r = np.hypot(moving["east_m"].to_numpy(), moving["north_m"].to_numpy())
    g = pd.DataFrame({"vid": moving["vehicle_id"].to_numpy(), "r": r})
    near = g[g["r"] <= spec.radius_m].groupby("vid").size() * config.dt_s
    closest = g.groupby("vid")["r"].min()
    ok = closest[(closest <= spec.cross_m)].index.intersection(near[near >= spec.min_pass_s].index)
    return sorted(int(v) for v in ok)


def observe_probes(
    truth: pd.DataFrame, spec: ProbeSpec, config: ScenarioConfig, rng: np.random.Generator
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Probe fixes in the contract's reference columns, (track_id, vehicle_id) and the
    probes' truth row by row: timestamp, track_id, vehicle_id, true_east_m,
    true_north_m, bias_e_m, bias_n_m, error_e_m, error_n_m (reported minus true)."""
    moving = truth[truth["kind"] == "moving"]
    cands = _candidates(moving, spec, config)
    if len(cands) < spec.passes:
        raise ValueError(
            f"probes: {spec.passes} passes asked for, only {len(cands)} vehicles cross the site"
        )
    chosen = sorted(int(v) for v in rng.choice(cands, spec.passes, replace=False))
    dropped = set(rng.choice(chosen, min(spec.dropouts, len(chosen)), replace=False).tolist())
    step = max(1, round(1.0 / (spec.rate_hz * config.dt_s)))
    out, ids, true_rows = [], [], []
    for k, vid in enumerate(chosen):
        g = moving[moving["vehicle_id"] == vid].sort_values("timestamp")
        e, n = g["east_m"].to_numpy(float), g["north_m"].to_numpy(float)
        inside = np.flatnonzero(np.hypot(e, n) <= spec.radius_m)
        # every random draw is made on the traffic's whole time grid inside the radius,
        # whatever the rate: a slower receiver's fixes are a subset of a faster one's,
        # with the same errors (rates compared on the same scene differ by rate alone)
        t_all = g["timestamp"].to_numpy(float)[inside]
        u_phase, u_mid = rng.random(), rng.uniform(-0.5, 0.5)
        kept_all = rng.random(len(inside)) >= spec.epoch_drop_prob
        bias_all = gauss_markov(t_all, spec.bias_sigma_m, spec.bias_tau_s, rng)
        white_all = rng.normal(0.0, spec.white_sigma_m, (len(inside), 2))
        vel_all = rng.normal(0.0, spec.velocity_sigma_mps, (len(inside), 2))
        phase = min(int(u_phase * step), step - 1)
        on_epoch = (inside - inside[0] + phase) % step == 0
        keep = on_epoch & kept_all
        if vid in dropped:  # the fix lost for dropout_s near the site's centre
            t_mid = t_all[int(np.argmin(np.hypot(e[inside], n[inside])))] + u_mid * spec.dropout_s
            keep &= np.abs(t_all - t_mid) > spec.dropout_s / 2
        idx, t = inside[keep], t_all[keep]
        bias = bias_all[keep]
        err = bias + white_all[keep]
        te, tn = e[idx], n[idx]
        re, rn = te + err[:, 0], tn + err[:, 1]
        if spec.heading_from == "receiver":
            psi = np.radians(g["heading_deg"].to_numpy(float)[idx])
            v = g["speed_mps"].to_numpy(float)[idx]
            ve = v * np.sin(psi) + vel_all[keep, 0]
            vn = v * np.cos(psi) + vel_all[keep, 1]
        else:  # differences of the reported positions (central, one-sided at the ends)
            ve = np.gradient(re, t) if len(t) > 1 else np.zeros(len(t))
            vn = np.gradient(rn, t) if len(t) > 1 else np.zeros(len(t))
        track = spec.first_track_id + k
        geo = geodetic_from_enu(
            np.stack([re, rn], -1), config.origin_lat_deg, config.origin_lon_deg
        )
        out.append(
            pd.DataFrame(
                {
                    "timestamp": t,
                    "track_id": track,
                    "lat": geo[:, 0],
                    "lon": geo[:, 1],
                    "heading_deg": np.degrees(np.arctan2(ve, vn)) % 360.0,
                    "speed_mps": np.hypot(ve, vn),
                }
            )
        )
        ids.append({"track_id": track, "vehicle_id": vid})
        true_rows.append(
            pd.DataFrame(
                {
                    "timestamp": t,
                    "track_id": track,
                    "vehicle_id": vid,
                    "true_east_m": te,
                    "true_north_m": tn,
                    "bias_e_m": bias[:, 0],
                    "bias_n_m": bias[:, 1],
                    "error_e_m": err[:, 0],
                    "error_n_m": err[:, 1],
                }
            )
        )
    tracks = pd.concat(out, ignore_index=True)
    order = np.lexsort((tracks["track_id"].to_numpy(), tracks["timestamp"].to_numpy()))
    tracks = tracks.iloc[order].reset_index(drop=True)
    probe_truth = pd.concat(true_rows, ignore_index=True).iloc[order].reset_index(drop=True)
    return tracks[PROBE_COLUMNS], pd.DataFrame(ids), probe_truth
