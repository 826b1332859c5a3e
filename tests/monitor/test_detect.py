"""The sequential test: threshold from the false-alarm rate, CUSUM, change point."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import norm

from roadsync.monitor.detect import (
    Baseline,
    Cusum,
    ShareTest,
    _log_arl0_empirical,
    change_point,
    cusum_arl0,
    cusum_threshold,
    cusum_threshold_empirical,
)


@pytest.mark.parametrize("k", [0.5, 1.0])
@pytest.mark.parametrize("arl0", [50.0, 1e4, 1e9])
def test_threshold_round_trip(k: float, arl0: float) -> None:
    h = cusum_threshold(arl0, k)
    assert cusum_arl0(h, k) == pytest.approx(arl0, rel=1e-6)


def test_siegmund_against_monte_carlo() -> None:
    """The run length the threshold claims is the run length N(0, 1) samples give."""
    rng = np.random.default_rng(0)
    k, arl0 = 1.0, 150.0
    h = cusum_threshold(arl0, k)
    runs, s = 4000, np.zeros(4000)
    length = np.zeros(runs)
    alive = np.ones(runs, bool)
    n = 0
    while alive.any() and n < 20000:
        n += 1
        s = np.where(alive, np.maximum(0.0, s + rng.normal(size=runs) - k), s)
        hit = alive & (s > h)
        length[hit] = n
        alive &= ~hit
    assert np.mean(length) == pytest.approx(arl0, rel=0.12)


def test_cusum_finds_a_shift_and_its_time() -> None:
    rng = np.random.default_rng(1)
    z = rng.normal(size=(400, 2))
    z[300:, 1] -= 2.0  # the second component moves down at sample 300
    c = Cusum(("along", "across"), k=1.0, h=cusum_threshold(1e6, 1.0))
    first = None
    for i, x in enumerate(z):
        got = c.push(x)
        if got is not None:
            first = (i, got)
            break
    assert first is not None and first[1] == ("across", -1)
    assert 300 <= first[0] < 330
    t = np.arange(first[0] + 1, dtype=float)
    assert abs(change_point(t, -z[: first[0] + 1, 1], 1.0) - 300) <= 5


def test_no_alarm_without_a_change() -> None:
    rng = np.random.default_rng(2)
    c = Cusum(("along", "across"), k=1.0, h=cusum_threshold(4e7, 1.0))
    assert all(c.push(x) is None for x in rng.normal(size=(20000, 2)))


def test_baseline_standardises_heavy_tails_to_unit_variance() -> None:
    rng = np.random.default_rng(3)
    x = rng.standard_t(3, size=(2000, 2)) * [0.5, 0.05] + [0.1, -0.01]
    b = Baseline(learn=len(x), clip=3.0)
    for i, row in enumerate(x):
        b.add(row, float(i))
    assert b.ready
    z = b.standardise(x, 3.0)
    assert np.abs(z.mean(axis=0)).max() < 0.05
    assert np.abs(z.std(axis=0) - 1.0).max() < 0.05
    assert b.rate_per_hour() == pytest.approx(3600.0)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="arl0"):
        cusum_threshold(0.5, 1.0)
    with pytest.raises(ValueError, match="k"):
        cusum_arl0(3.0, 0.0)


def test_empirical_threshold_matches_the_normal_one_on_normal_samples() -> None:
    z = norm.ppf((np.arange(3000) + 0.5) / 3000)  # the normal distribution, evenly
    for arl0 in (100.0, 1e5, 1e8):
        assert cusum_threshold_empirical(z, 1.0, arl0) == pytest.approx(
            cusum_threshold(arl0, 1.0), abs=0.1
        )


def test_empirical_threshold_against_monte_carlo_on_heavy_tails() -> None:
    rng = np.random.default_rng(5)
    learn = np.clip(rng.standard_t(3, size=4000) / np.sqrt(3.0), -3, 3)
    learn = (learn - learn.mean()) / learn.std()
    k, arl0 = 1.0, 200.0
    h = cusum_threshold_empirical(learn, k, arl0)
    assert h > cusum_threshold(arl0, k)  # heavier tails: a higher threshold
    runs = 3000
    s, length, alive, n = np.zeros(runs), np.zeros(runs), np.ones(runs, bool), 0
    while alive.any() and n < 50000:
        n += 1
        s = np.where(alive, np.maximum(0.0, s + rng.choice(learn, runs) - k), s)
        hit = alive & (s > h)
        length[hit], alive = n, alive & ~hit
    # at least the run length asked for (the clipped samples' point mass at +3 makes
    # it jump with h), and the one the chain computes for that threshold
    chain = np.exp(_log_arl0_empirical(h, k, learn, 150))
    assert chain >= arl0 and np.mean(length) == pytest.approx(chain, rel=0.15)


@pytest.mark.parametrize("p0", [0.6, 0.95])
def test_matched_share_threshold_against_monte_carlo(p0: float) -> None:
    """The Bernoulli CUSUM's threshold gives at least the run length asked for on
    tracks matched with the learnt share (simulated), and not far more."""
    rng = np.random.default_rng(6)
    arl0 = 300.0
    test = ShareTest.learned(round(p0 * 1000) - 1, 998, arl0)
    assert test.p0 == pytest.approx(p0)
    runs = 3000
    s, length, alive, n = np.zeros(runs), np.zeros(runs), np.ones(runs, bool), 0
    up, down = test.llr(False), test.llr(True)
    while alive.any() and n < 50000:
        n += 1
        matched = rng.random(runs) < p0
        s = np.where(alive, np.maximum(0.0, s + np.where(matched, down, up)), s)
        hit = alive & (s > test.h)
        length[hit], alive = n, alive & ~hit
    assert arl0 * 0.9 <= np.mean(length) <= arl0 * 1.6


def test_matched_share_alarms_when_matches_vanish() -> None:
    """In control (80 % of tracks matched) no alarm over 20,000 tracks at a run length
    of 1e7; after the share falls to 10 % an alarm within 40 tracks."""
    rng = np.random.default_rng(7)
    test = ShareTest.learned(160, 200, 1e7)
    assert not any(test.push(bool(m)) for m in rng.random(20000) < 0.8)
    test.s = 0.0
    after = [test.push(bool(m)) for m in rng.random(200) < 0.1]
    assert any(after) and after.index(True) < 40
    with pytest.raises(ValueError, match="matched"):
        ShareTest.learned(20, 5, 100.0)


def test_the_empirical_threshold_past_the_chains_precision(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A busy camera's stated rate asks for a run length whose threshold lies between two
    doublings of the bracket, the upper one beyond what the chain computes in float64
    (a run length of e^28 and more comes out as garbage, a log run length of 0): the
    threshold is still found (a monitor's learning raised ValueError from brentq there)
    and holds the rate. The chain is stood in for by a monotone log run length that
    turns to garbage above h = 15, so the case arises whatever the BLAS."""
    import roadsync.monitor.detect as detect

    def chain(h: float, k: float, z: np.ndarray, cells: int, weights: object = None) -> float:
        return 0.0 if h > 15.0 else 2.0 * h

    monkeypatch.setattr(detect, "_log_arl0_empirical", chain)
    z = np.clip(np.random.default_rng(7).standard_normal(200), -3.0, 3.0)
    h = cusum_threshold_empirical(z, 1.0, math.exp(19.0))  # log run length 19 at h = 9.5
    assert h == pytest.approx(9.5, abs=0.01)
    with pytest.raises(ValueError, match=r"largest computed: 30\.0"):
        cusum_threshold_empirical(z, 1.0, math.exp(40.0))  # beyond what the chain computes
