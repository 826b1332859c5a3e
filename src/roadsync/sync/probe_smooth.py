"""Probe vehicles' fixes smoothed along each pass before the camera fit uses them.

A probe's receiver reports its position with metres of noise: a slow bias (that the fit
solves as offsets per piece of a pass, ``reference_kind``) and a white part, fresh at
every fix. The camera fit compares each box with the box the reference vehicle would
make where the reference says it is, so the white part is noise in the fit's *input*,
not in what it predicts, and it biases the fit (errors in variables: measured on the
``gnss-probes`` preset, white noise alone of 2 m per axis left the fitted vertical field
of view 3 degrees too wide on average, with pitch and height up; with the same bias and
no white part the median camera RMSE within 60 m went 1.50 -> 1.28 m). Along a pass the
white part is independent from fix to fix while the vehicle moves smoothly, and most
receivers report their Doppler velocity, a tenth as noisy as the position in metres per
second: a smoother of the nearly-constant-velocity model with both (``simdkalman``,
every pass and axis one series) takes most of the white part out and leaves the slow
bias as it was.

The smoother is given the white part's level as measured on the fixes
(``reference_kind.white_noise_m``), ``VELOCITY_SIGMA_MPS`` for the Doppler velocity and
``ACCEL_DENSITY`` for the vehicle's motion. A track is cut where its fixes are more than
``MAX_GAP_PERIODS`` of its own fix period apart (a dropout, or the same id back hours
later: no motion is made up across it), and each piece is smoothed on its own epoch grid
(its median fix interval); a piece whose fixes are not on that grid (two in one period,
or jitter beyond a quarter period) or shorter than ``MIN_FIXES`` is left as it was.
Pieces are smoothed in batches of similar length (``simdkalman`` steps through the
longest series of a batch). Only the positions change: the reported heading and speed
are kept.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from simdkalman import KalmanFilter

from roadsync.geometry.geodesy import TangentPlane

__all__ = ["ACCEL_DENSITY", "VELOCITY_SIGMA_MPS", "smooth_probe_fixes"]

# a receiver's Doppler velocity noise per axis (m/s): survey and fleet receivers report
# 0.05-0.2 m/s; the larger end, as the site file does not say
VELOCITY_SIGMA_MPS = 0.3
# spectral density of the white acceleration (m^2 / s^3): an urban vehicle's speed and
# direction change by 1-2 m/s over a second at a junction
ACCEL_DENSITY = 2.0
MIN_FIXES = 3
MAX_GAP_PERIODS = 2.5  # as the method's resampling: a longer gap cuts the track


def _filter(dt: float, with_velocity: bool, white_m: float) -> KalmanFilter:
    f = np.array([[1.0, dt], [0.0, 1.0]])
    q = ACCEL_DENSITY * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    if with_velocity:
        h = np.eye(2)
        r = np.diag([white_m**2, VELOCITY_SIGMA_MPS**2])
    else:
        h = np.array([[1.0, 0.0]])
        r = np.array([[white_m**2]])
    return KalmanFilter(
        state_transition=f, process_noise=q, observation_model=h, observation_noise=r
    )


def _pieces(
    ids: NDArray, t: NDArray[np.float64]
) -> list[tuple[int, int, float, NDArray[np.int64]]]:
    """(first row, past-last row, fix period, epoch of each fix) of every piece of the
    tracks (rows sorted by track and time) that can be smoothed (see the module)."""
    out: list[tuple[int, int, float, NDArray[np.int64]]] = []
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    ends = np.r_[starts[1:], len(ids)]
    for lo, hi in zip(starts.tolist(), ends.tolist(), strict=True):
        if hi - lo < MIN_FIXES:
            continue
        step = np.diff(t[lo:hi])
        period = float(np.median(step))
        if not period > 1e-6:
            continue
        cuts = lo + 1 + np.flatnonzero(step > MAX_GAP_PERIODS * period)
        for a, b in zip([lo, *cuts.tolist()], [*cuts.tolist(), hi], strict=True):
            if b - a < MIN_FIXES:
                continue
            steps = np.diff(t[a:b])
            dt = float(np.median(steps))
            if not dt > 1e-6:
                continue
            # epochs step by step (a clock's jitter does not add up over a long pass),
            # the period then fitted to them all
            k = np.r_[0, np.cumsum(np.rint(steps / dt))].astype(np.int64)
            if (np.diff(k) < 1).any():
                continue
            dt = float(np.polyfit(k, t[a:b], 1)[0]) if k[-1] > 0 else dt
            fit = t[a] + k * dt
            fit += np.median(t[a:b] - fit)
            if (np.abs(t[a:b] - fit) <= 0.25 * dt).all():
                out.append((a, b, dt, k))
    return out


def _smooth_batch(
    runs: list[tuple[int, int, float, NDArray[np.int64]]],
    en: NDArray[np.float64],
    vel: NDArray[np.float64] | None,
    dt: float,
    white_m: float,
    out_en: NDArray[np.float64],
) -> None:
    """Smooth the pieces ``runs`` (all of fix period ``dt``; ``vel``: their measured
    velocities, None for positions alone), every piece and axis one ``simdkalman``
    series; the positions written into ``out_en``."""
    length = max(int(k[-1]) + 1 for *_, k in runs)
    with_velocity = vel is not None
    data = np.full((2 * len(runs), length, 2 if with_velocity else 1), np.nan)
    for j, (lo, hi, _, k) in enumerate(runs):
        for axis in range(2):
            data[2 * j + axis, k, 0] = en[lo:hi, axis]
            if vel is not None:
                data[2 * j + axis, k, 1] = vel[lo:hi, axis]
    # each series starts at its first fix; without a measured velocity, a wide prior on it
    init = np.zeros((len(data), 2, 1))
    init[:, 0, 0] = data[:, 0, 0]
    if with_velocity:
        init[:, 1, 0] = data[:, 0, 1]
    cov = np.diag([white_m**2, VELOCITY_SIGMA_MPS**2 if with_velocity else 25.0])
    kf = _filter(dt, with_velocity, white_m)
    smoothed = kf.smooth(
        data if with_velocity else data[..., 0],
        initial_value=init,
        initial_covariance=cov,
        observations=False,
        covariances=False,
    )
    mean = smoothed.states.mean[..., 0]  # (series, time): the positions
    for j, (lo, hi, _, k) in enumerate(runs):
        out_en[lo:hi, 0] = mean[2 * j, k]
        out_en[lo:hi, 1] = mean[2 * j + 1, k]


def smooth_probe_fixes(
    ref: pd.DataFrame, white_m: float, measured_velocity: NDArray[np.bool_] | bool | None = None
) -> pd.DataFrame:
    """``ref`` (probe fixes: ``timestamp``, ``track_id``, ``lat``, ``lon``, optionally
    ``heading_deg`` and ``speed_mps``) with each pass's positions smoothed (see the
    module); rows and other columns as they are, the rows not smoothed to the bit.
    ``white_m``: the fix-to-fix position noise per axis (m); ``measured_velocity`` (per
    row, or one for all): where heading and speed are the receiver's own (Doppler), not
    derived from the positions (``io.trace``: they would count the positions twice);
    default: wherever the columns are there. A piece is smoothed with its velocity where
    its first row's is measured and every one of its rows has one."""
    if ref.empty or not (white_m > 0):
        return ref
    has_motion = "heading_deg" in ref.columns and "speed_mps" in ref.columns
    if measured_velocity is None:
        measured_velocity = has_motion
    measured_all = np.broadcast_to(np.asarray(measured_velocity, bool), (len(ref),)) & has_motion
    order = np.lexsort((ref["timestamp"].to_numpy(float), ref["track_id"].astype(str)))
    ids = ref["track_id"].astype(str).to_numpy()[order]
    t = ref["timestamp"].to_numpy(float)[order]
    plane = TangentPlane(float(ref["lat"].iloc[0]), float(ref["lon"].iloc[0]))
    en = np.asarray(plane.enu(ref["lat"].to_numpy(float), ref["lon"].to_numpy(float)), float)
    en = en.reshape(len(ref), -1)[order, :2]
    vel = np.full((len(t), 2), np.nan)
    if has_motion:
        h = np.radians(ref["heading_deg"].to_numpy(float)[order])
        s = ref["speed_mps"].to_numpy(float)[order]
        vel = np.column_stack([s * np.sin(h), s * np.cos(h)])
    measured = measured_all[order]
    # batches: one fix period and kind of observation, lengths within a factor of two
    batches: dict[tuple[float, bool, int], list[tuple[int, int, float, NDArray[np.int64]]]] = {}
    for piece in _pieces(ids, t):
        lo, hi, dt, k = piece
        if not np.isfinite(en[lo:hi]).all():
            continue
        with_velocity = bool(measured[lo]) and bool(np.isfinite(vel[lo:hi]).all())
        size = int(np.ceil(np.log2(int(k[-1]) + 1)))
        batches.setdefault((round(dt, 6), with_velocity, size), []).append(piece)
    if not batches:
        return ref
    out_en = en.copy()
    done = np.zeros(len(ref), bool)  # rows smoothed (the others keep their own lat/lon)
    for (dt, with_velocity, _), runs in batches.items():
        _smooth_batch(runs, en, vel if with_velocity else None, dt, white_m, out_en)
        for lo, hi, _, _ in runs:
            done[order[lo:hi]] = True
    back = np.empty(len(order), np.int64)
    back[order] = np.arange(len(order))
    lat, lon = plane.geodetic(out_en[back, 0], out_en[back, 1])
    out = ref.copy()
    out["lat"] = np.where(done, lat, ref["lat"].to_numpy(float))
    out["lon"] = np.where(done, lon, ref["lon"].to_numpy(float))
    return out
