"""The pose fit: trajectory association iterated with a robust least-squares fit.

Round by round (``SensorConfig.rounds``) the sensor's rows are placed with the current
pose, associated with the reference tracks over whole trajectories
(:func:`roadsync.sync.association.associate_trajectories`, gated; a radar's range rate,
where reported, adds the mismatch of the reference vehicle's own range rate to the
cost), and the pose (east, north, heading, clock offset) is solved with
``scipy.optimize.least_squares`` and a robust loss on every matched row, its residual
split along and across the line of sight and divided by the expected noise there. Then
matches whose median residual is far beyond the noise are dropped and the pose is solved
once more. The covariance is the cluster-robust (sandwich) one with one cluster per
sensor track, so that the many rows of one vehicle do not count as independent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roadsync.sensors.config import SensorConfig
from roadsync.sensors.data import SensorData, apparent
from roadsync.sensors.model import SensorPose, enu_from_sensor
from roadsync.sync.association import (
    Association,
    ReferenceTable,
    _bucket_grid,
    associate_trajectories,
    bucket_values,
)

__all__ = [
    "PoseFit",
    "RefGrid",
    "RefLookup",
    "associate",
    "fit_pose",
    "raw_residuals",
    "residuals",
]

FloatArray = NDArray[np.float64]
_X_SCALE = np.array([1.0, 1.0, 0.01, 0.05, 0.1, 0.001])  # m, m, rad, s, m, 1
_RANGE_TERMS = ("range_offset", "range_scale")
_REF_COLUMNS = ("east_m", "north_m", "fwd_e", "fwd_n", "length_m", "width_m")


@dataclass
class PoseFit:
    """A solved pose with what it rests on."""

    pose: SensorPose
    pairs: dict[str, str]  # sensor track -> reference track
    rows: NDArray[np.int64]  # rows of the sensor data in the solve
    whitened: FloatArray  # (rows, 2) residuals along/across in units of the noise
    cov: FloatArray  # 4x4: east m, north m, heading rad, offset s
    cost: float  # robust cost per row of the final solve
    start_cost: float  # the same at the round's start pose
    rounds: list[dict[str, Any]] = field(default_factory=list)
    at_bound: list[str] = field(default_factory=list)
    replaced: int = 0  # rows of the solve with no reference at the solution's time
    # a radar's range terms (:func:`range_terms`): value, 1-sigma, determined by the data
    range_bias: dict[str, Any] = field(default_factory=dict)


def _ground(data: SensorData, pose: SensorPose) -> pd.DataFrame:
    en = enu_from_sensor(data.xy, pose)
    return pd.DataFrame(
        {
            "timestamp": data.t_s - pose.time_offset_s,
            "track_id": data.track_id,
            "east_m": en[:, 0],
            "north_m": en[:, 1],
        }
    )


class RefGrid:
    """The reference in the (time bucket x slot) layout of the association, laid out
    once per sensor: only the positions change with the pose (where the sensor would
    see each vehicle, :func:`apparent`), the slots, ids and velocities do not."""

    def __init__(self, ref_local: pd.DataFrame) -> None:
        self.ref_local = ref_local
        self.grid = _bucket_grid(ref_local)
        rows = ref_local.assign(_row=np.arange(len(ref_local), dtype=float))
        cell = bucket_values(rows, "_row")
        self.filled = np.isfinite(cell)
        self.row = cell[self.filled].astype(np.int64)
        self.ve, self.vn = bucket_values(ref_local, "ve_mps"), bucket_values(ref_local, "vn_mps")

    def positions(self, kind: str, pose: SensorPose, cfg: SensorConfig) -> tuple[FloatArray, ...]:
        """(east, north) grids of the reference's vehicles as seen from ``pose``."""
        en = apparent(self.ref_local, kind, (pose.east_m, pose.north_m), cfg)
        pe, pn = np.full(self.filled.shape, np.nan), np.full(self.filled.shape, np.nan)
        pe[self.filled], pn[self.filled] = en[self.row, 0], en[self.row, 1]
        return pe, pn


def associate(
    data: SensorData, ref: RefGrid, pose: SensorPose, gate_m: float, cfg: SensorConfig
) -> Association:
    """Sensor tracks matched with reference tracks for ``pose`` (gate in metres), the
    reference's vehicles where this sensor would see them (:meth:`RefGrid.positions`)."""
    ground = _ground(data, pose)
    pe, pn = ref.positions(data.kind, pose, cfg)
    t0, step, _, _, pid, rids, first, last = ref.grid
    pair_distance = None
    if data.has_radial:
        ve, vn = ref.ve, ref.vn
        e, n = ground["east_m"].to_numpy(), ground["north_m"].to_numpy()
        w = cfg.radial_speed_weight_s

        def pair_distance(rows: NDArray, buckets: NDArray) -> NDArray:
            de, dn = pe[buckets] - pose.east_m, pn[buckets] - pose.north_m
            with np.errstate(invalid="ignore", divide="ignore"):
                rate = (ve[buckets] * de + vn[buckets] * dn) / np.hypot(de, dn)
            miss = np.nan_to_num(data.radial_mps[rows, None] - rate, nan=0.0)
            d = np.hypot(pe[buckets] - e[rows, None], pn[buckets] - n[rows, None])
            return np.hypot(d, w * miss)

    return associate_trajectories(
        ground,
        ref.ref_local,
        gate_m=gate_m,
        min_common=cfg.min_common,
        grid=(t0, step, pe, pn, pid, rids, first, last),
        pair_distance=pair_distance,
        strict_min_common=True,
    )


def _matched_rows(data: SensorData, pairs: dict[str, str]) -> NDArray[np.int64]:
    return np.flatnonzero(pd.Series(data.track_id).isin(list(pairs)).to_numpy())


class RefLookup:
    """The reference's footprint of fixed tracks ``ref_ids[k]`` at times that change
    with the clock offset only: the track codes resolved once (the solver asks for the
    same rows hundreds of times), linear interpolation in numpy as
    :meth:`ReferenceTable.at` does, NaN where absent or across gaps over ``max_gap_s``."""

    def __init__(self, table: ReferenceTable, ref_ids: NDArray, max_gap_s: float) -> None:
        self.q = table.index.get_indexer(np.asarray(ref_ids).astype(str))
        self.base = np.where(self.q >= 0, self.q, 0) * table.span - table.t_lo
        self.table, self.max_gap_s = table, max_gap_s
        self.columns = {c: table.values[c] for c in _REF_COLUMNS}
        self._last: tuple[FloatArray, dict[str, FloatArray]] | None = None

    def at(self, times: FloatArray) -> dict[str, FloatArray]:
        # the solver's finite differences move east, north and heading at one time
        # offset: the same times as the call before, answered from it
        if self._last is not None and np.array_equal(self._last[0], times):
            return self._last[1]
        out = self._interpolate(times)
        self._last = (times, out)
        return out

    def _interpolate(self, times: FloatArray) -> dict[str, FloatArray]:
        tb, q = self.table, self.q
        codes, t, n = tb.codes, tb.t, len(tb.key)
        k = np.clip(np.searchsorted(tb.key, self.base + times, side="right"), 1, max(1, n - 1))
        a = k - 1
        same = (codes[a] == q) & (codes[k] == q) & (q >= 0)
        span = t[k] - t[a]
        exact = (codes[a] == q) & (np.abs(t[a] - times) < 1e-9)
        ok = (same & (t[a] <= times) & (times <= t[k]) & (span <= self.max_gap_s + 1e-9)) | exact
        w = np.clip(np.where(same, (times - t[a]) / np.where(span > 0, span, 1.0), 0.0), 0, 1)
        return {c: np.where(ok, v[a] + w * (v[k] - v[a]), np.nan) for c, v in self.columns.items()}


def corrected_xy(data: SensorData, x: FloatArray) -> FloatArray:
    """The sensor-frame points with a radar's range terms of ``x`` (``x[4]`` offset m,
    ``x[5]`` scale - 1, where present) taken out: true range = (range - offset) /
    (1 + scale), the bearing unchanged."""
    if len(x) <= 4 or (x[4] == 0.0 and x[5] == 0.0):
        return data.xy
    r = np.maximum(data.range_m, 1e-6)
    return data.xy * (((r - x[4]) / (1.0 + x[5])) / r)[:, None]


def raw_residuals(x: FloatArray, data: SensorData, ref: RefLookup, cfg: SensorConfig) -> FloatArray:
    """(rows, 2) residuals along and across the line of sight, in units of each row's
    expected noise, of the packed pose ``x`` (and a radar's range terms, ``x[4:6]``,
    where given; against where the sensor would see the reference's vehicle,
    :func:`apparent`); NaN where the reference is not there at the shifted time."""
    en = enu_from_sensor(corrected_xy(data, x), x)
    at = ref.at(data.t_s - x[3])
    d = en - apparent(at, data.kind, (float(x[0]), float(x[1])), cfg)
    los = en - x[:2]
    u = los / np.maximum(np.hypot(los[:, :1], los[:, 1:]), 1e-6)
    along = (d[:, 0] * u[:, 0] + d[:, 1] * u[:, 1]) / data.sigma_along_m
    across = (d[:, 0] * u[:, 1] - d[:, 1] * u[:, 0]) / data.sigma_across_m
    return np.stack([along, across], axis=-1)


def residuals(x: FloatArray, data: SensorData, ref: RefLookup, cfg: SensorConfig) -> FloatArray:
    """:func:`raw_residuals` with the rows whose reference is not there at the shifted
    time replaced by the search radius (not NaN: the loss caps it)."""
    out = raw_residuals(x, data, ref, cfg)
    return np.where(np.isfinite(out), out, cfg.search_radius_m)


def _cost(z: FloatArray, loss: str, scale: float) -> float:
    s = (z / scale) ** 2
    rho = 2.0 * (np.sqrt(1.0 + s) - 1.0) if loss == "soft_l1" else np.log1p(s)
    return float(scale**2 * np.sum(rho) / max(len(z), 1))


def _sandwich(
    x: FloatArray, data: SensorData, ref: RefLookup, cfg: SensorConfig,
    step: FloatArray | None = None,
) -> FloatArray:  # fmt: skip
    """Cluster-robust covariance (one cluster per sensor track) of the soft-L1 solution,
    the Jacobian by central differences (``step``). Rows whose reference is missing at
    ``x`` or at either side of any step are left out: their replaced residual is a
    constant that jumps where the shifted time crosses a gap of the reference, a
    derivative of the step's size and no information."""
    p = len(x)
    default = np.array([1e-3, 1e-3, 1e-5, 1e-4, 1e-3, 1e-5])[:p]
    step = default if step is None else np.asarray(step, float)
    z = raw_residuals(x, data, ref, cfg)
    gone = ~np.isfinite(z).all(axis=1)
    jac = np.empty((len(z), 2, p))
    for k in range(p):
        dx = np.zeros(p)
        dx[k] = step[k]
        up = raw_residuals(x + dx, data, ref, cfg)
        down = raw_residuals(x - dx, data, ref, cfg)
        gone |= ~(np.isfinite(up).all(axis=1) & np.isfinite(down).all(axis=1))
        jac[:, :, k] = (up - down) / (2 * step[k])
    keep = ~gone
    if keep.sum() < p:
        return np.full((p, p), np.inf)
    zk, jk = z[keep].ravel(), jac[keep].reshape(-1, p)
    w = 1.0 / np.sqrt(1.0 + (zk / cfg.robust_scale) ** 2)
    a = jk.T @ (w[:, None] * jk)
    codes = np.repeat(pd.factorize(data.track_id[keep])[0], 2)
    g = np.zeros((codes.max() + 1, p))
    np.add.at(g, codes, (w * zk)[:, None] * jk)
    n = len(g)
    meat = (g.T @ g) * (n / max(n - 4, 1))
    prior = np.zeros(p)
    prior[4:] = 1.0 / np.array([cfg.range_offset_prior_m, cfg.range_scale_prior])[: p - 4] ** 2
    a, meat = a + np.diag(prior), meat + np.diag(prior)  # the range terms' priors
    try:
        inv = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return np.full((p, p), np.inf)
    cov = np.asarray(inv @ meat @ inv)
    floor = cfg.systematic_position_m**2 / 2.0  # per axis: the position's floor in quadrature
    cov[0, 0] += floor
    cov[1, 1] += floor
    return cov


def _solve(
    data: SensorData, pairs: dict[str, str], table: ReferenceTable, start: SensorPose,
    loss: str, cfg: SensorConfig, free_range: tuple[bool, bool] | None = None,
) -> tuple[SensorPose, NDArray[np.int64], float, float, list[str], FloatArray]:  # fmt: skip
    """(pose, rows, cost, start cost, parameters at a bound, solution vector) of one
    robust solve; ``free_range``: which of a radar's range terms (offset, scale) are
    solved too, each with its prior as one more residual (None: neither, a 4-vector)."""
    rows = _matched_rows(data, pairs)
    sub = data.subset(rows)
    lookup = RefLookup(table, np.array([pairs[t] for t in sub.track_id]), cfg.max_time_gap_s)
    lo, hi = cfg.time_offset_s
    r = cfg.search_radius_m * 2
    full = np.r_[start.pack(), 0.0, 0.0] if free_range is not None else start.pack()
    full[3] = float(np.clip(full[3], lo + 1e-6, hi - 1e-6))
    free = np.array([True] * 4 + list(free_range or ()), dtype=bool)
    lo_b = np.array([full[0] - r, full[1] - r, -np.inf, lo, -5.0, -0.2])[: len(full)]
    hi_b = np.array([full[0] + r, full[1] + r, np.inf, hi, 5.0, 0.2])[: len(full)]
    prior = np.array([cfg.range_offset_prior_m, cfg.range_scale_prior])[free[4:]]

    def fun(xf: FloatArray) -> FloatArray:
        x = full.copy()
        x[free] = xf
        return np.r_[residuals(x, sub, lookup, cfg).ravel(), xf[4:] / prior]

    x0 = full[free]
    start_cost = _cost(fun(x0), loss, cfg.robust_scale)
    res = least_squares(
        fun, x0, loss=loss, f_scale=cfg.robust_scale, x_scale=_X_SCALE[: len(full)][free],
        bounds=(lo_b[free], hi_b[free]), method="trf", max_nfev=200,
    )  # fmt: skip
    names = np.array(("east", "north", "heading", "time_offset", *_RANGE_TERMS)[: len(full)])
    at = [str(n) for n, v, a, b in zip(names[free], res.x, lo_b[free], hi_b[free], strict=True)
          if min(v - a, b - v) < 1e-4]  # fmt: skip
    cost = _cost(res.fun, loss, cfg.robust_scale)
    x = full.copy()
    x[free] = res.x
    return SensorPose.unpack(x[:4]), rows, cost, start_cost, at, x


def _drop_outliers(
    data: SensorData, pairs: dict[str, str], rows: NDArray, z: FloatArray, cfg: SensorConfig
) -> dict[str, str]:
    norm = pd.Series(np.hypot(z[:, 0], z[:, 1]) / np.sqrt(2.0))
    med = norm.groupby(data.track_id[rows]).median()
    bad = set(med.index[med > cfg.outlier_track_sigma])
    return {s: r for s, r in pairs.items() if s not in bad}


def fit_pose(
    data: SensorData,
    grid: RefGrid,
    table: ReferenceTable,
    start: SensorPose,
    cfg: SensorConfig,
) -> PoseFit | None:
    """The iterated fit from ``start``; None when no round matches enough vehicles."""
    pose, pairs = start, {}
    log: list[dict[str, Any]] = []
    at: list[str] = []
    rows, cost, start_cost = np.zeros(0, np.int64), np.inf, np.inf
    for gate, loss in cfg.rounds:
        assoc = associate(data, grid, pose, gate, cfg)
        n_ref = len(set(assoc.pairs.values()))
        log.append({"gate_m": gate, "loss": loss, "matched_vehicles": n_ref})
        if n_ref < cfg.min_matched_vehicles:
            break
        pairs = assoc.pairs
        pose, rows, cost, start_cost, at, _ = _solve(data, pairs, table, pose, loss, cfg)
    if not pairs:
        return None
    lookup = RefLookup(table, _refs(data, rows, pairs), cfg.max_time_gap_s)
    z = residuals(pose.pack(), data.subset(rows), lookup, cfg)
    kept = _drop_outliers(data, pairs, rows, z, cfg)
    if kept != pairs and len(set(kept.values())) >= cfg.min_matched_vehicles:
        pairs = kept
        pose, rows, cost, start_cost, at, _ = _solve(data, pairs, table, pose, "soft_l1", cfg)
    return _finish(data, pairs, rows, table, pose.pack(), cfg, (cost, start_cost, log, at))


def _finish(
    data: SensorData, pairs: dict[str, str], rows: NDArray[np.int64], table: ReferenceTable,
    x: FloatArray, cfg: SensorConfig, solved: tuple[float, float, list[dict[str, Any]], list[str]],
    bias: dict[str, Any] | None = None,
) -> PoseFit:  # fmt: skip
    """The fit at the packed solution ``x`` (with a radar's range terms where it has 6
    entries): whitened residuals and covariance."""
    sub = data.subset(rows)
    lookup = RefLookup(table, _refs(data, rows, pairs), cfg.max_time_gap_s)
    raw = raw_residuals(x, sub, lookup, cfg)
    replaced = int((~np.isfinite(raw).all(axis=1)).sum())
    z = np.where(np.isfinite(raw), raw, cfg.search_radius_m)
    cov = _sandwich(x, sub, lookup, cfg)
    bias = dict(bias or {})
    if len(x) > 4:
        s = np.sqrt(np.maximum(np.diag(cov)[4:], 0.0))
        bias |= {"offset_sigma_m": float(s[0]), "scale_sigma": float(s[1])}
    cost, start_cost, log, at = solved
    pose = SensorPose.unpack(x[:4])
    return PoseFit(pose, pairs, rows, z, cov[:4, :4], cost, start_cost, log, at, replaced, bias)


def with_range_terms(fit: PoseFit, data: SensorData, table: ReferenceTable,
                     cfg: SensorConfig) -> PoseFit:  # fmt: skip
    """A radar's fit with its range terms (:func:`range_terms`) solved from its pose and
    matches (the chosen fit only: the starts are ranked without them); other sensors, or
    with ``cfg.range_terms`` off, the fit as it is."""
    if data.kind != "radar" or not cfg.range_terms:
        return fit
    x, bias, cost, start_cost, at = range_terms(data, fit.pairs, table, fit.pose, cfg,
                                                (fit.cost, fit.at_bound))  # fmt: skip
    return _finish(data, fit.pairs, fit.rows, table, x, cfg, (cost, start_cost, fit.rounds, at),
                   bias)  # fmt: skip


def range_terms(
    data: SensorData, pairs: dict[str, str], table: ReferenceTable, pose: SensorPose,
    cfg: SensorConfig, before: tuple[float, list[str]],
) -> tuple[FloatArray, dict[str, Any], float, float, list[str]]:  # fmt: skip
    """A radar's range offset and scale solved with the pose (each with its prior); a
    term whose 1-sigma stays above ``range_determined_ratio`` x its prior's is held at 0
    and the rest solved again. Returns (6-vector, record, cost, start cost, at bound)."""
    free = (True, True)
    rows = _matched_rows(data, pairs)
    lookup = RefLookup(table, _refs(data, rows, pairs), cfg.max_time_gap_s)
    prior = np.array([cfg.range_offset_prior_m, cfg.range_scale_prior])
    x, cost, start_cost, at = np.r_[pose.pack(), 0.0, 0.0], before[0], before[0], before[1]
    for _ in range(3):
        if not any(free):
            x, cost, start_cost, at = np.r_[pose.pack(), 0.0, 0.0], before[0], before[0], before[1]
            break
        _, _, cost, start_cost, at, x = _solve(data, pairs, table, pose, "soft_l1", cfg, free)
        cov = _sandwich(x, data.subset(rows), lookup, cfg)
        sig = np.sqrt(np.maximum(np.diag(cov)[4:], 0.0))
        determined = tuple(bool(f and s < cfg.range_determined_ratio * q)
                           for f, s, q in zip(free, sig, prior, strict=True))  # fmt: skip
        if determined == free:
            break
        free = (determined[0], determined[1])
    x[4:] = np.where(free, x[4:], 0.0)
    record = {"offset_m": float(x[4]), "offset_determined": free[0],
              "scale": float(x[5]), "scale_determined": free[1]}  # fmt: skip
    return x, record, cost, start_cost, at


def _refs(data: SensorData, rows: NDArray, pairs: dict[str, str]) -> NDArray:
    return np.array([pairs[t] for t in data.track_id[rows]])
