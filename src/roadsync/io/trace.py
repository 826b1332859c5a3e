"""Heading and speed of a GNSS trace from its positions (probe logs without Doppler).

A probe vehicle's receiver usually reports its own heading and speed (from its Doppler
velocity); a phone or a plain position logger does not. For a ``kind: gnss`` reference
whose file has no ``heading_deg`` or no ``speed_mps`` column, :func:`motion_from_trace`
derives them: per track, the trace is cut where a gap is longer than ``max_gap_s`` (a
dropout: no motion is made up across it), east and north (on a tangent plane at the
track's first fix) are each smoothed by a cubic smoothing spline whose smoothness is
chosen by generalised cross-validation (``scipy.interpolate.make_smoothing_spline``), and
the velocity is its derivative. A piece of 2-4 fixes gets its velocity from central
differences; a single fix a speed of 0 (the reference's preparation then gives it the
heading of the nearest fix at speed, as it does for a receiver's noisy heading at a
standstill). The slow part of a probe's error (its bias) moves the positions, hardly
their differences, so the derived heading is as good as the fix-to-fix noise allows.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.interpolate import make_smoothing_spline

from roadsync.geometry.geodesy import TangentPlane

__all__ = ["MOTION_COLUMNS", "motion_from_trace"]

MOTION_COLUMNS = ("heading_deg", "speed_mps")
MIN_SPLINE_FIXES = 5  # the spline's cross-validation needs a few fixes


def _velocity(t: NDArray, e: NDArray, n: NDArray) -> tuple[NDArray, NDArray]:
    if len(t) >= MIN_SPLINE_FIXES:
        ve = make_smoothing_spline(t, e).derivative()(t)
        vn = make_smoothing_spline(t, n).derivative()(t)
        return np.asarray(ve, float), np.asarray(vn, float)
    if len(t) >= 2:
        return np.gradient(e, t), np.gradient(n, t)
    return np.zeros(1), np.zeros(1)


def motion_from_trace(df: pd.DataFrame, max_gap_s: float = 5.0) -> pd.DataFrame:
    """``df`` (timestamp, track_id, lat, lon; sorted by track and time, no repeated
    timestamp within a track) with ``heading_deg`` (clockwise from north, [0, 360)) and
    ``speed_mps`` derived from the positions where the columns are absent (a column that
    is there is kept as it is). A copy is returned."""
    missing = [c for c in MOTION_COLUMNS if c not in df.columns]
    out = df.copy()
    if not missing:
        return out
    ve = np.zeros(len(df))
    vn = np.zeros(len(df))
    t_all = df["timestamp"].to_numpy(float)
    lat, lon = df["lat"].to_numpy(float), df["lon"].to_numpy(float)
    codes = pd.factorize(df["track_id"].to_numpy())[0]
    order = np.lexsort((t_all, codes))
    bounds = np.flatnonzero(np.diff(codes[order])) + 1
    for rows in np.split(order, bounds):
        if len(rows) == 0:
            continue
        t = t_all[rows]
        en = TangentPlane(float(lat[rows[0]]), float(lon[rows[0]])).enu(lat[rows], lon[rows])
        cuts = np.flatnonzero(np.diff(t) > max_gap_s) + 1
        for piece in np.split(np.arange(len(rows)), cuts):
            a, b = _velocity(t[piece], en[piece, 0], en[piece, 1])
            ve[rows[piece]], vn[rows[piece]] = a, b
    if "speed_mps" in missing:
        out["speed_mps"] = np.minimum(np.hypot(ve, vn), 120.0)
    if "heading_deg" in missing:
        out["heading_deg"] = np.degrees(np.arctan2(ve, vn)) % 360.0
    return out
