"""Localising with a camera's calibrations in time (a camera that was moved or re-zoomed).

cameras.json holds a camera's current calibration under ``cameras`` and, for a camera
that ``roadsync monitor`` re-synchronised, the calibrations it replaced under
``history``, each valid over ``[valid_from, valid_to)`` of site time
(:func:`roadsync.io.cameras_json.calibrations_of`). **The rule at a boundary**: a row's
site time is its camera timestamp minus the ``time_offset_s`` *of the calibration
asked*, so a calibration covers a row when ``valid_from <= t - offset < valid_to``
(``None``: unbounded); of the calibrations that cover it the row takes the latest (the
last by ``valid_from``; the current one wins an overlap), and a row that none covers is
not placed (empty lat/lon, ``flag`` ``no_calibration``). Each calibration localises its
own rows as one table, so a track that spans a change is split at the boundary (its
smoothing never mixes two calibrations). ``east_m``/``north_m`` stay in each
calibration's own ENU frame (anchored at its ``lat``/``lon``); ``lat``/``lon`` are
comparable across the boundary.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from roadsync.io.cameras_json import CalibratedCamera

__all__ = ["calibration_index", "localize_timeline", "timeline_localizer"]

NO_CALIBRATION = "no_calibration"


def calibration_index(
    calibrations: Sequence[CalibratedCamera], camera_time_s: np.ndarray
) -> np.ndarray:
    """Per row (camera timestamps), the index of the calibration valid for it (see the
    module's rule), -1 where none is."""
    out = np.full(len(camera_time_s), -1, dtype=np.int64)
    for k, cal in enumerate(calibrations):
        s = np.asarray(camera_time_s, dtype=float) - cal.time_offset_s
        ok = np.ones(len(s), dtype=bool)
        if cal.valid_from is not None:
            ok &= s >= cal.valid_from
        if cal.valid_to is not None:
            ok &= s < cal.valid_to
        out[ok] = k  # a later calibration wins
    return out


def localize_timeline(
    calibrations: Sequence[CalibratedCamera],
    tracks: pd.DataFrame,
    *,
    localizer: Callable[..., pd.DataFrame] | None = None,
    **options: Any,
) -> pd.DataFrame:
    """``localize_tracks`` with, for each row, the calibration valid at its time (the
    module's rule); rows in the input's order. ``calibrations`` in time order, the
    current one last (:func:`roadsync.io.cameras_json.calibrations_of`)."""
    if not calibrations:
        raise ValueError("calibrations: expected at least one calibration")
    if localizer is None:
        from roadsync.localize.vehicles import localize_tracks

        localizer = localize_tracks
    if len(calibrations) == 1 and calibrations[0].valid_from is None:
        return localizer(calibrations[0], tracks, **options)
    which = calibration_index(calibrations, tracks["timestamp"].to_numpy(float))
    parts, rows = [], []
    for k in np.unique(which[which >= 0]):
        sel = np.flatnonzero(which == k)
        parts.append(localizer(calibrations[int(k)], tracks.iloc[sel], **options))
        rows.append(sel)
    none = np.flatnonzero(which < 0)
    if len(none):
        parts.append(_unplaced(tracks.iloc[none], calibrations[-1], parts))
        rows.append(none)
    out = pd.concat([p.reset_index(drop=True) for p in parts], ignore_index=True)
    order = np.empty(len(tracks), dtype=np.int64)
    order[np.concatenate(rows)] = np.arange(len(tracks))
    return out.iloc[order].reset_index(drop=True)


def _unplaced(
    tracks: pd.DataFrame, current: CalibratedCamera, others: list[pd.DataFrame]
) -> pd.DataFrame:
    """Rows no calibration covers: the localiser's columns, empty, flagged."""
    columns = list(others[0].columns) if others else ["timestamp", "track_id", "lat", "lon"]
    out = pd.DataFrame({c: np.full(len(tracks), np.nan) for c in columns})
    out["timestamp"] = tracks["timestamp"].to_numpy(float) - current.time_offset_s
    out["track_id"] = tracks["track_id"].to_numpy()
    out["flag"] = NO_CALIBRATION
    return out


def timeline_localizer(
    calibrations: Sequence[CalibratedCamera],
) -> Callable[..., pd.DataFrame] | None:
    """A localiser for :func:`roadsync.io.stream.localize_stream` that picks each row's
    calibration (its ``camera`` argument is ignored); None for a camera with one
    calibration valid at every time (the plain localiser does)."""
    cals = list(calibrations)
    if len(cals) <= 1 and (not cals or cals[0].valid_from is None):
        return None

    def locate(_camera: CalibratedCamera, frame: pd.DataFrame, **options: Any) -> pd.DataFrame:
        return localize_timeline(cals, frame, **options)

    return locate
