"""Smoothed trajectories: each track's footprint centre, velocity and uncertainty.

The motion model is a vehicle of constant velocity driven by white acceleration (the
nearly-constant-velocity model; a turn is a steady lateral acceleration it follows with
a lag of a fraction of a second at ``accel_mps2``). Positions are measured with an
error that is larger along the camera's line of sight than across it (``noise_m``
along ``axis_deg``, ``lateral_m`` across).

* Smoothed (the default, every row seen): the penalised least squares

      sum_i |x_i - y_i|^2 / s_i^2  +  sum_j |a_j|^2 / var(a_j)

  with ``a_j`` the second divided difference of the positions at row ``j`` (its mean
  acceleration over the two neighbouring steps, whose variance a white acceleration of
  ``accel_mps2`` per second gives it): the discrete cubic smoothing spline, i.e. the
  forward-backward smoother of the same motion model. Every track and both coordinates
  are one banded system that LAPACK solves (``scipy.linalg.solveh_banded``); the weights
  ``s_i`` are the along-sight noise, the larger one. The posterior variance of each
  position (the diagonal of the system's inverse) comes from the same factorisation
  solved with spaced unit probes, exact to the correlation of rows ``_PROBES`` apart.
* Causal (``causal=True``, no look-ahead, for live use): the Kalman filter of the same
  model with each row's full 2 x 2 noise, vectorised over tracks with ``simdkalman``'s
  primitives (tracks sorted by length, so each step updates the tracks still running).

A track is split where its motion is impossible (an id switch: a jump faster than
``max_speed_mps``) or where it is lost longer than ``max_gap_s``.

``Smoothed.z2`` is each row's squared along-sight residual over its expected variance
(1 on average when the noise given is right): ``noise_scale`` turns it into the factor
by which the noise given was off.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_solve_banded, cholesky_banded

from roadsync.localize.motion import _in_track_order, factorize_ids, finite_rows, sort_by_track

__all__ = ["Smoothed", "noise_scale", "smooth_tracks"]

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)

JERK = 1.4  # m / s^2.5: the white jerk of an urban vehicle (see the module)
ORDER = 3  # the smoothed derivative: 3, jerk (the constant-acceleration model)
MAX_SEGMENT_ROWS = 4096  # longer segments are smoothed in pieces (bounded loops)
# a row whose 1-sigma is beyond this (a box at the horizon placed kilometres away) tells
# nothing of a vehicle's path; its weight (1/sigma^2, ~1e-20) would leave the banded
# system numerically singular where a whole segment is made of such rows: not smoothed
MAX_NOISE_M = 1000.0
_CHI2_1_MEDIAN = 0.454936  # the median of a chi-square of one degree of freedom


@dataclass(frozen=True)
class Smoothed:
    """Per row, in the input's order (NaN / -1 where the row had no position): the
    smoothed position (n, 2) and velocity (n, 2, m/s), the posterior standard deviations
    of both along each axis of the noise (n, 2: along ``axis_deg``, across), that axis
    (n, 2: a unit vector east, north), the squared normalised along-sight residual
    ``z2`` (n,) and the segment (n,)."""

    position_en: FloatArray
    velocity_en: FloatArray
    sd_m: FloatArray
    velocity_sd_mps: FloatArray
    axis_en: FloatArray
    z2: FloatArray
    segment: NDArray[np.int64]

    @property
    def sigma_m(self) -> FloatArray:
        """The RMS of the 2D position error: sqrt(sd_along^2 + sd_across^2)."""
        return np.asarray(np.hypot(self.sd_m[:, 0], self.sd_m[:, 1]))

    @property
    def speed_mps(self) -> FloatArray:
        return np.asarray(np.hypot(self.velocity_en[:, 0], self.velocity_en[:, 1]))

    def heading_sd_deg(self) -> FloatArray:
        """The standard deviation of the velocity's direction (degrees): its error
        across the direction of travel over the speed (infinite standing)."""
        v = self.velocity_en
        speed = np.hypot(v[:, 0], v[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            normal = np.stack([-v[:, 1], v[:, 0]], axis=1) / speed[:, None]
            a = self.axis_en
            on_axis = np.abs(normal[:, 0] * a[:, 0] + normal[:, 1] * a[:, 1])
            across = np.sqrt(1.0 - np.clip(on_axis, 0.0, 1.0) ** 2)
            sd = np.hypot(on_axis * self.velocity_sd_mps[:, 0], across * self.velocity_sd_mps[:, 1])
            out = np.degrees(np.arctan2(sd, speed))
        return np.where(speed > 0, out, np.inf)


def noise_scale(z2: ArrayLike) -> float:
    """The factor by which the noise given to ``smooth_tracks`` was off, from its rows'
    ``z2`` (robust: the median against a chi-square's; 1.0 without rows)."""
    z = np.asarray(z2, dtype=float)
    z = z[np.isfinite(z)]
    if len(z) < 10:
        return 1.0
    return float(np.sqrt(np.median(z) / _CHI2_1_MEDIAN))


def _segments(
    codes: NDArray,
    t: FloatArray,
    p: FloatArray,
    s: FloatArray,
    max_gap_s: float,
    max_speed_mps: float,
) -> NDArray[np.int64]:
    """Segment ids of rows sorted by (track, time): a new one at each new track, gap or
    jump no vehicle makes (beyond four sigma of both rows' noise), and every
    ``MAX_SEGMENT_ROWS`` rows."""
    n = len(t)
    new = np.ones(n, bool)
    if n > 1:
        dt = np.diff(t)
        step = np.hypot(*np.diff(p, axis=0).T)
        slack = 1.0 + 4.0 * np.hypot(s[1:], s[:-1])
        fast = step > max_speed_mps * np.maximum(dt, 0.05) + slack
        new[1:] = (codes[1:] != codes[:-1]) | (dt > max_gap_s) | fast
    seg = np.cumsum(new) - 1
    # position inside the segment; a new piece every MAX_SEGMENT_ROWS
    first = np.flatnonzero(new)
    pos = np.arange(n) - first[seg]
    new |= (pos > 0) & (pos % MAX_SEGMENT_ROWS == 0)
    return np.cumsum(new) - 1


def _bspline_centre(order: int) -> float:
    """The centred cardinal B-spline of ``order`` at its centre (2/3 for order 4)."""
    x = order / 2.0
    total = sum(
        (-1) ** k * math.comb(order, k) * max(x - k, 0.0) ** (order - 1) for k in range(order + 1)
    )
    return total / math.factorial(order - 1)


def _band(t: FloatArray, seg: NDArray, w: FloatArray, q: float) -> FloatArray:
    """The upper banded form (ORDER + 1, n) of W + D^T K D: D the ORDER-th divided
    differences (times ORDER!) of the positions inside each segment, each the mean of
    the ORDER-th derivative over its rows weighted by a B-spline, and K their inverse
    variances under white noise of spectral density ``q`` on that derivative."""
    d = ORDER
    n = len(t)
    ab = np.zeros((d + 1, n))
    ab[d] = w
    if n <= d:
        return ab
    m_rows = n - d  # windows of rows j..j+d, j = 0..n-d-1
    tt = [t[m : m_rows + m] for m in range(d + 1)]
    valid = np.ones(m_rows, bool)
    for m in range(1, d + 1):
        valid &= (seg[m : m_rows + m] == seg[:m_rows]) & (tt[m] - tt[m - 1] > 1e-6)
    c = []
    for a in range(d + 1):
        den = np.ones(m_rows)
        for m in range(d + 1):
            if m != a:
                den *= np.where(valid, tt[a] - tt[m], 1.0)
        c.append(math.factorial(d) / den)
    # a B-spline of unit mass over the span (its knots evenly spread): the derivative's
    # white noise q gives its weighted mean the variance q * B_2d(d) * d / span
    span = np.where(valid, tt[d] - tt[0], 1.0)
    k = np.where(valid, span / (q * _bspline_centre(2 * d) * d), 0.0)
    for a in range(d + 1):
        ka = k * c[a]
        for b in range(a, d + 1):
            # A[j + a, j + b] for window j: row j + a, stored at column j + b
            ab[d - (b - a), b : m_rows + b] += ka * c[b]
    return ab


def _inverse_band(u: FloatArray, seg: NDArray) -> tuple[FloatArray, FloatArray]:
    """diag(A^-1) (n,) and the band above it (n, b: A^-1[i, i + m], m = 1..b) of the
    block-diagonal (one block a segment) banded SPD matrix A,
    exactly, from its Cholesky factor A = U^T U (upper banded, ``u[b + i - j, j] =
    U[i, j]``): Takahashi's recurrence for the band of the inverse, row by row from each
    segment's end, vectorised over the segments (sorted by length: step j updates those
    longer than j)."""
    b = u.shape[0] - 1
    n = u.shape[1]
    starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    lengths = np.diff(np.r_[starts, n])
    lanes = np.argsort(-lengths, kind="stable")
    last, lane_len = starts[lanes] + lengths[lanes] - 1, lengths[lanes]
    # the lanes still running at step j: those longer than j (lengths descending)
    running = np.searchsorted(-lane_len, -np.arange(int(lane_len.max())), side="left")
    # window[k] = Sigma over the b rows after the current one (zero past the segment);
    # two buffers, each step's written from the other's
    window = np.zeros((len(lanes), b, b))
    spare = np.empty_like(window)
    diag = np.empty(n)
    band = np.zeros((n, b))
    cols = np.arange(1, b + 1)
    flat = u.reshape(-1)
    # U[i, i + m] = u[b - m, i + m], m = 1..b: at i * 1 + m * (1 - n) + b * n, flat
    step_m = cols * (1 - n) + b * n
    for j in range(len(running)):
        k = int(running[j])
        i = last[:k] - j
        window = window[:k]
        uii = u[b, i]
        # U[i, i + m], m = 1..b (zero past the segment: rows beyond its end are in the
        # window as zeros, and U is block diagonal)
        if j >= b:  # every m inside the segment
            uim = flat[i[:, None] + step_m[None, :]]
        else:
            jj = i[:, None] + cols[None, :]
            inside = cols[None, :] <= j
            uim = np.where(inside, u[b - cols[None, :], np.minimum(jj, n - 1)], 0.0)
        row = -np.einsum("km,kmc->kc", uim, window) / uii[:, None]
        sii = 1.0 / (uii * uii) - np.einsum("km,km->k", uim, row) / uii
        diag[i] = sii
        band[i] = row
        shifted = spare[:k]
        shifted[:, 0, 0] = sii
        shifted[:, 0, 1:] = row[:, :-1]
        shifted[:, 1:, 0] = row[:, :-1]
        shifted[:, 1:, 1:] = window[:, :-1, :-1]
        spare, window = window, shifted
    return np.clip(diag, 0.0, None), band


def _velocity(
    t: FloatArray, p: FloatArray, seg: NDArray, var: FloatArray, band: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Central differences inside each segment (one-sided at its ends; zero alone), and
    their variance from the positions' (diagonal ``var`` and ``band`` of the inverse)."""
    n = len(t)
    if n < 2:
        return np.zeros((n, 2)), np.full(n, np.inf)
    idx = np.arange(n)
    same = seg[1:] == seg[:-1]  # row i + 1 in row i's segment
    prev = idx.copy()
    prev[1:] -= same
    nxt = idx.copy()
    nxt[:-1] += same
    dt = t[nxt] - t[prev]
    lag = nxt - prev  # 0, 1 or 2
    b = band.shape[1]
    at = prev * b + np.clip(lag - 1, 0, b - 1)
    cov = np.where(lag > 0, band.reshape(-1)[at], var[prev])
    with np.errstate(divide="ignore", invalid="ignore"):
        v = (np.take(p, nxt, axis=0) - np.take(p, prev, axis=0)) / dt[:, None]
        v_var = np.clip(var[prev] + var[nxt] - 2.0 * cov, 0.0, None) / (dt * dt)
    moved = dt > 1e-9
    return np.where(moved[:, None], v, 0.0), np.where(moved, v_var, np.inf)


def _along(axis_rad: FloatArray) -> FloatArray:
    """Unit vectors (n, 2: east, north) of bearings."""
    return np.stack([np.sin(axis_rad), np.cos(axis_rad)], axis=1)


def smooth_tracks(
    track_ids: ArrayLike,
    times: ArrayLike,
    points_en: ArrayLike,
    noise_m: ArrayLike,
    *,
    lateral_m: ArrayLike | None = None,
    axis_deg: ArrayLike | None = None,
    jerk: float = JERK,
    causal: bool = False,
    max_gap_s: float = 2.0,
    max_speed_mps: float = 70.0,
) -> Smoothed:
    """Smooth every track's positions (n, 2) (see the module). ``noise_m`` (n,): the
    1-sigma error along ``axis_deg`` (n,, a bearing; default the bearing of the point
    from the origin, i.e. the line of sight of a sensor there); ``lateral_m``: across
    it (default ``noise_m``); ``jerk``: the white jerk's spectral density is jerk^2
    (m^2 / s^5)."""
    ids = np.asarray(track_ids)
    t_all = np.asarray(times, dtype=float)
    p_all = np.asarray(points_en, dtype=float).reshape(-1, 2)
    n = len(t_all)
    s_all = np.broadcast_to(np.asarray(noise_m, dtype=float), (n,))
    lat_all = s_all if lateral_m is None else np.broadcast_to(np.asarray(lateral_m, float), (n,))
    if axis_deg is None:
        ax_all = np.arctan2(p_all[:, 0], p_all[:, 1])
    else:
        ax_all = np.radians(np.broadcast_to(np.asarray(axis_deg, float), (n,)))
    ok = (
        finite_rows(p_all)
        & np.isfinite(t_all)
        & np.isfinite(s_all)
        & np.isfinite(lat_all)
        & np.isfinite(ax_all)
        & (s_all <= MAX_NOISE_M)
    )
    if not ok.any():
        return _unsmoothed(n)
    every = bool(ok.all())
    if every and _in_track_order(codes := factorize_ids(ids), t_all):
        # every row, in (track, time) order already (the localiser's): no copies
        r = None
        t, p, s, lat, ax = t_all, p_all, s_all, lat_all, ax_all
    else:
        rows = np.arange(n) if every else np.flatnonzero(ok)
        codes = factorize_ids(ids[rows])
        order = sort_by_track(codes, t_all[rows])
        r = rows[order]
        codes = codes[order]
        t, p, s, lat, ax = t_all[r], p_all[r], s_all[r], lat_all[r], ax_all[r]
    s = np.maximum(s, 1e-3)
    lat = np.clip(lat, 1e-3, None)
    u = _along(ax)
    seg = _segments(codes, t, p, s, max_gap_s, max_speed_mps)
    if causal:
        sp, v, sd, v_sd, z2 = _filter(t, p, s, lat, u, seg, jerk * jerk)
    else:
        try:
            sp, v, sd, v_sd, z2 = _smooth(t, p, s, lat, u, seg, jerk * jerk)
        except np.linalg.LinAlgError as exc:  # ill-conditioned: the filter does not factor
            log.warning("track smoother: %s; the Kalman filter's estimates instead", exc)
            sp, v, sd, v_sd, z2 = _filter(t, p, s, lat, u, seg, jerk * jerk)
    if r is None:
        return Smoothed(sp, v, sd, v_sd, u, z2, seg)
    out = _unsmoothed(n)
    out.position_en[r], out.velocity_en[r], out.sd_m[r] = sp, v, sd
    out.velocity_sd_mps[r], out.z2[r], out.segment[r], out.axis_en[r] = v_sd, z2, seg, u
    return out


def _unsmoothed(n: int) -> Smoothed:
    """``n`` rows without a position (NaN, segment -1)."""

    def nan2() -> FloatArray:
        return np.full((n, 2), np.nan)

    return Smoothed(nan2(), nan2(), nan2(), nan2(), nan2(), np.full(n, np.nan), np.full(n, -1))


def _smooth(
    t: FloatArray,
    p: FloatArray,
    s: FloatArray,
    lat: FloatArray,
    u: FloatArray,
    seg: NDArray,
    q: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The banded smoother (rows sorted by segment and time)."""
    w = 1.0 / (s * s)
    factor = cholesky_banded(_band(t, seg, w, q), lower=False, check_finite=False)
    sp = cho_solve_banded((factor, False), p * w[:, None], check_finite=False)
    var, band = _inverse_band(factor, seg)
    # the same linear smoother applied to the across-sight noise, smaller by lat / s
    # on every row: its variance scales alike (rows nearby have nearly the same ratio)
    ratio = np.stack([np.ones(len(s)), np.minimum(lat / s, 1.0)], axis=1)
    sd = np.sqrt(var)[:, None] * ratio
    # residuals along the sight line against their variance s^2 (1 - leverage)
    res = np.einsum("ij,ij->i", p - sp, u)
    free = 1.0 - var * w
    with np.errstate(divide="ignore", invalid="ignore"):
        z2 = np.where(free > 0.1, res * res * w / free, np.nan)  # not a row alone
    v, v_var = _velocity(t, sp, seg, var, band)
    return sp, v, sd, np.sqrt(v_var)[:, None] * ratio, z2


def _transition(dt: FloatArray, q: float) -> tuple[FloatArray, FloatArray]:
    """State transition and process noise (k, 6, 6) of the constant-acceleration model
    over steps dt (k,), state (e, n, ve, vn, ae, an), white jerk of density q."""
    k = len(dt)
    f = np.tile(np.eye(6), (k, 1, 1))
    qq = np.zeros((k, 6, 6))
    # per axis: [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2], [dt^3/6, dt^2/2, dt]]
    powers = {(0, 0): (5, 20.0), (0, 1): (4, 8.0), (0, 2): (3, 6.0), (1, 1): (3, 3.0)}
    powers |= {(1, 2): (2, 2.0), (2, 2): (1, 1.0)}
    for axis in (0, 1):
        pos, vel, acc = axis, 2 + axis, 4 + axis
        f[:, pos, vel] = f[:, vel, acc] = dt
        f[:, pos, acc] = 0.5 * dt * dt
        idx = (pos, vel, acc)
        for (a, b), (power, div) in powers.items():
            qq[:, idx[a], idx[b]] = qq[:, idx[b], idx[a]] = q * dt**power / div
    return f, qq


def _filter(
    t: FloatArray,
    p: FloatArray,
    s: FloatArray,
    lat: FloatArray,
    u: FloatArray,
    seg: NDArray,
    q: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The Kalman filter of the constant-acceleration model over all segments at once
    (rows sorted by segment and time)."""
    from simdkalman.primitives import predict, predict_observation, update

    n = len(t)
    starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    lengths = np.diff(np.r_[starts, n])
    lanes = np.argsort(-lengths, kind="stable")  # longest first: step j runs a prefix
    lane_start, lane_len = starts[lanes], lengths[lanes]
    # each row's 2 x 2 noise: s^2 along u, lat^2 across
    across = np.stack([-u[:, 1], u[:, 0]], axis=1)
    cov = (s * s)[:, None, None] * np.einsum("ni,nj->nij", u, u)
    cov += (lat * lat)[:, None, None] * np.einsum("ni,nj->nij", across, across)
    h = np.zeros((2, 6))
    h[0, 0] = h[1, 1] = 1.0
    first = lane_start
    m = np.zeros((len(lanes), 6, 1))
    m[:, :2, 0] = p[first]
    pc = np.zeros((len(lanes), 6, 6))
    pc[:, :2, :2] = cov[first]
    pc[:, 2, 2] = pc[:, 3, 3] = 15.0**2  # a vehicle's speed before it is seen
    pc[:, 4, 4] = pc[:, 5, 5] = 3.0**2  # and its acceleration
    sp, v, sd, v_sd = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    z2 = np.empty(n)
    for j in range(int(lane_len.max())):
        k = int(np.count_nonzero(lane_len > j))  # the lanes still running
        idx = lane_start[:k] + j
        m, pc = m[:k], pc[:k]
        if j > 0:
            m, pc = predict(m, pc, *_transition(t[idx] - t[idx - 1], q))
        y = p[idx][:, :, None]
        r_j = cov[idx]
        along, side = u[idx], across[idx]
        if j > 0:
            obs_m, obs_c = predict_observation(m, pc, h, r_j)
            innov = np.einsum("ki,ki->k", y[:, :, 0] - obs_m[:, :, 0], along)
            z2[idx] = innov**2 / np.einsum("ki,kij,kj->k", along, obs_c, along)
        else:
            z2[idx] = np.nan  # the first row is its own prediction
        m, pc = update(m, pc, h, r_j, y)
        sp[idx] = m[:, :2, 0]
        v[idx] = m[:, 2:4, 0]
        pos = pc[:, :2, :2]
        sd[idx, 0] = np.sqrt(np.einsum("ki,kij,kj->k", along, pos, along))
        sd[idx, 1] = np.sqrt(np.einsum("ki,kij,kj->k", side, pos, side))
        vel = pc[:, 2:4, 2:4]
        v_sd[idx, 0] = np.sqrt(np.einsum("ki,kij,kj->k", along, vel, along))
        v_sd[idx, 1] = np.sqrt(np.einsum("ki,kij,kj->k", side, vel, side))
    return sp, v, sd, v_sd, z2
