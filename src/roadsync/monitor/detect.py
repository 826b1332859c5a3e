"""The sequential test: CUSUM on the matched vehicles' normalised residuals.

Each matched vehicle gives one sample per component of its residual against the
reference (the mean, over its rows, of the residual along and across the camera's line
of sight, each divided by the fit's predicted error of that row: see
:mod:`roadsync.monitor.resync`). A pan or roll shows across the line of sight, a tilt
or a zoom along it, each with one sign for the whole image. The first ``learn``
vehicles after a calibration (``Baseline``) give each component's in-control centre and
spread (those of the samples clipped at +-``clip`` MADs about their median: a wrong match
counts, but at most that much); later samples are standardised with them and clipped
at +-``clip`` (a wrong match moves the sum by at most that much).

Two one-sided CUSUMs per component (up and down), S = max(0, S + z - k), alarm at
S > h. The threshold comes from the stated false-alarm rate, not from a scene: the
in-control average run length of each one-sided CUSUM is computed for the standardised
learning samples' own distribution (:func:`cusum_threshold_empirical`, the Markov chain
of Brook and Evans: the residuals' tails are heavier than a normal distribution's, and
Siegmund's approximation for N(0, 1) samples, ARL0(h, k) = (exp(2 k b) - 1 - 2 k b) /
(2 k^2), b = h + 1.166, :func:`cusum_threshold`, then claims too few false alarms:
measured in benchmarks/bench_monitor.py); with ``m`` one-sided tests on a camera, each
is given ARL0 = m x the camera's (the union's alarm rate is at most the sum of theirs)
and the CUSUM alarms at the largest of their thresholds. The camera's ARL0 in vehicles
is the stated time between false alarms times the matched vehicles per hour measured
while learning. The change time is
the maximum-likelihood change point of the alarming CUSUM: the time after which the sum
of (z - k) over the samples is largest (:func:`change_point`).

A camera knocked so far that its tracks no longer match the reference gives no samples
at all, so the residuals' CUSUM cannot see it. :class:`ShareTest` watches the share of
the camera's ended tracks that the reference matches: a Bernoulli CUSUM (the
log-likelihood ratio of each track, matched or not, for a share fallen to ``ratio``
times the learnt one), its threshold from the stated false-alarm rate with the same
Markov chain, on the two values its increments take.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

__all__ = [
    "Baseline",
    "Cusum",
    "ShareTest",
    "change_point",
    "cusum_arl0",
    "cusum_threshold",
    "cusum_threshold_empirical",
]

SIEGMUND_B = 1.166  # the overshoot correction of Siegmund's approximation


def _log_arl0(h: float, k: float) -> float:
    b = 2.0 * k * (h + SIEGMUND_B)
    return b + math.log1p(-(1.0 + b) * math.exp(-b)) - math.log(2.0 * k * k)


def cusum_arl0(h: float, k: float) -> float:
    """In-control average run length of a one-sided CUSUM with threshold ``h`` and
    reference value ``k`` on N(0, 1) samples (Siegmund's approximation)."""
    if k <= 0:
        raise ValueError(f"k: expected > 0, got {k}")
    return math.exp(_log_arl0(h, k))


def cusum_threshold(arl0: float, k: float) -> float:
    """The threshold ``h`` whose in-control run length is ``arl0`` samples."""
    if not arl0 > 1:
        raise ValueError(f"arl0: expected > 1 sample, got {arl0}")
    if k <= 0:
        raise ValueError(f"k: expected > 0, got {k}")
    target = math.log(arl0)
    if _log_arl0(0.0, k) >= target:
        return 0.0
    return float(brentq(lambda h: _log_arl0(h, k) - target, 0.0, 1e4))


def _log_arl0_empirical(
    h: float, k: float, z: np.ndarray, cells: int, weights: np.ndarray | None = None
) -> float:
    """log ARL0 of a one-sided CUSUM on i.i.d. samples distributed as ``z`` (the
    Markov chain of Brook and Evans: S on ``cells`` cells of [0, h], 0 its own state);
    ``weights``: the probability of each value of ``z`` (equal by default)."""
    w = h / (cells - 0.5)  # states S = j w, each the centre of its cell
    s = np.arange(cells) * w
    nxt = np.maximum(0.0, s[:, None] + (np.asarray(z, dtype=float) - k)[None, :])
    cell = np.minimum(np.rint(nxt / w).astype(np.int64), cells - 1)
    inside = nxt <= h
    rows = np.broadcast_to(np.arange(cells)[:, None], cell.shape)
    flat = (rows * cells + cell)[inside]
    if weights is None:
        weights = np.full(z.shape[0], 1.0 / z.shape[0])
    w_all = np.broadcast_to(np.asarray(weights, dtype=float)[None, :], cell.shape)[inside]
    p = np.bincount(flat, weights=w_all, minlength=cells * cells).reshape(cells, cells)
    arl = np.linalg.solve(np.eye(cells) - p, np.ones(cells))
    return float(np.log(max(arl[0], 1.0)))


def cusum_threshold_empirical(
    z: np.ndarray,
    k: float,
    arl0: float,
    cells: int = 150,
    weights: np.ndarray | None = None,
) -> float:
    """The threshold ``h`` whose in-control run length is ``arl0`` samples (at least:
    the run length jumps where h passes a point mass) when the standardised samples are
    distributed as ``z`` (their empirical distribution, i.i.d.;
    heavier tails than a normal distribution's give a higher threshold than
    :func:`cusum_threshold`); ``weights``: the probability of each value of ``z``
    (then ``z`` may be a few distinct values)."""
    z = np.asarray(z, dtype=float)
    if weights is not None:
        weights = np.asarray(weights, dtype=float)
        if weights.shape != z.shape or not np.isclose(weights.sum(), 1.0):
            raise ValueError("weights: expected one probability per value of z, summing to 1")
    elif z.ndim != 1 or len(z) < 10:
        raise ValueError(f"z: expected at least 10 samples, got shape {z.shape}")
    if not arl0 > 1:
        raise ValueError(f"arl0: expected > 1 sample, got {arl0}")
    target = math.log(arl0)
    if (z - k).max() <= 0:
        return 0.0  # the sum never grows: any threshold holds
    lo, hi = 1e-3, 1.0
    value = _log_arl0_empirical(hi, k, z, cells, weights)
    best = (value, hi)
    while value < target and hi < 1e4:
        step = hi * 2.0
        got = _log_arl0_empirical(step, k, z, cells, weights)
        # beyond a run length of about e^28 the chain's linear solve loses float64's
        # precision and answers garbage (a log run length of 0 where h grew): a shorter
        # step, so that the bracket's top is a value the chain computes
        while not got >= value and step - hi > 1e-2:
            step = 0.5 * (hi + step)
            got = _log_arl0_empirical(step, k, z, cells, weights)
        hi, value = step, got
        best = max(best, (value, hi)) if value == value else best
    if not value >= target:
        raise ValueError(
            f"no CUSUM threshold found for a run length of {arl0:.3g} samples (log "
            f"{target:.1f}; the largest computed: {best[0]:.1f} at h = {best[1]:.3g})"
        )
    # the run length jumps where h passes a point mass of z - k (clipped samples): the
    # root may lie in a jump; a step above it keeps the run length at least arl0
    root = brentq(
        lambda h: _log_arl0_empirical(h, k, z, cells, weights) - target, lo, hi, xtol=1e-3
    )
    return float(root) + 2e-3


@dataclass
class Baseline:
    """Each component's in-control centre and spread, from the first ``learn`` samples."""

    learn: int
    clip: float = 3.0
    samples: list[np.ndarray] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    centre: np.ndarray | None = None
    spread: np.ndarray | None = None

    @property
    def ready(self) -> bool:
        return self.centre is not None

    def add(self, x: np.ndarray, t: float) -> None:
        self.samples.append(np.asarray(x, dtype=float))
        self.times.append(float(t))
        if len(self.samples) >= self.learn:
            a = np.stack(self.samples)
            centre = np.median(a, axis=0)
            mad = np.maximum(1.4826 * np.median(np.abs(a - centre), axis=0), 1e-6)
            # the clipped samples' own mean and spread: heavy tails (a cut box, a wrong
            # match) widen it, so that the clipped, standardised samples have mean 0 and
            # variance 1, as the threshold assumes
            centre_, spread = centre, mad
            for _ in range(10):  # the fixed point of clip-then-standardise
                z = np.clip((a - centre_) / spread, -self.clip, self.clip)
                centre_ = centre_ + spread * z.mean(axis=0)
                spread = spread * np.maximum(z.std(axis=0), 1e-3)
            self.centre, self.spread = centre_, spread

    def rate_per_hour(self) -> float:
        """Samples per hour while learning."""
        span = max(self.times) - min(self.times) if len(self.times) > 1 else 0.0
        return (len(self.times) - 1) / span * 3600.0 if span > 0 else math.nan

    def standardise(self, x: np.ndarray, clip: float) -> np.ndarray:
        assert self.centre is not None and self.spread is not None
        return np.clip((np.asarray(x, dtype=float) - self.centre) / self.spread, -clip, clip)


@dataclass
class Cusum:
    """Two one-sided CUSUMs per component, on standardised samples; ``names`` label the
    components (``along``, ``across``)."""

    names: tuple[str, ...]
    k: float
    h: float
    s: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.s = np.zeros((len(self.names), 2))  # [component, up/down]

    def push(self, z: np.ndarray) -> tuple[str, int] | None:
        """Add one standardised sample; the (component, sign) that crossed h, if any."""
        z = np.asarray(z, dtype=float)
        self.s = np.maximum(0.0, self.s + np.stack([z, -z], axis=1) - self.k)
        i, j = np.unravel_index(int(np.argmax(self.s)), self.s.shape)
        if self.s[i, j] > self.h:
            return self.names[int(i)], 1 if j == 0 else -1
        return None

    def reset(self) -> None:
        self.s[:] = 0.0


def change_point(times: np.ndarray, z: np.ndarray, k: float) -> float:
    """The time after which the sum of (z - k) is largest (z signed so that the change
    is upwards): the CUSUM's maximum-likelihood change point; ``times`` sorted."""
    if len(times) == 0:
        return math.nan
    tail = np.cumsum((np.asarray(z, dtype=float) - k)[::-1])[::-1]  # sum from i to the end
    return float(np.asarray(times, dtype=float)[int(np.argmax(tail))])


@dataclass
class ShareTest:
    """A one-sided Bernoulli CUSUM on whether each ended camera track was matched:
    ``p0`` the in-control matched share, designed for a fall to ``ratio`` x ``p0``;
    S = max(0, S + llr), llr = log((1 - p1) / (1 - p0)) for an unmatched track and
    log(p1 / p0) for a matched one; alarm at S > h."""

    p0: float
    h: float
    ratio: float = 0.5
    s: float = 0.0

    @classmethod
    def learned(
        cls, matched: int, tracks: int, arl0: float, ratio: float = 0.5, cells: int = 150
    ) -> ShareTest:
        """From ``matched`` of ``tracks`` learning tracks (the share's estimate shrunk
        by one of each, so that a learnt share of 1 still allows a miss) and the
        in-control run length ``arl0`` in tracks."""
        if tracks < 10 or not 0 <= matched <= tracks:
            raise ValueError(f"expected 0 <= matched <= tracks, tracks >= 10: {matched}, {tracks}")
        if not 0.0 < ratio < 1.0:
            raise ValueError(f"ratio: expected in (0, 1), got {ratio}")
        p0 = (matched + 1.0) / (tracks + 2.0)
        test = cls(p0, 0.0, ratio)
        z = np.array([test.llr(True), test.llr(False)])  # in control: p0 and 1 - p0
        weights = np.array([p0, 1.0 - p0])
        test.h = cusum_threshold_empirical(z, 0.0, arl0, cells=cells, weights=weights)
        return test

    def llr(self, matched: bool) -> float:
        p1 = self.ratio * self.p0
        if matched:
            return math.log(p1 / self.p0)
        return math.log((1.0 - p1) / (1.0 - self.p0))

    def push(self, matched: bool) -> bool:
        """Add one track; whether S crossed h."""
        self.s = max(0.0, self.s + self.llr(matched))
        return self.s > self.h
