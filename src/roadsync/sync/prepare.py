"""Common preparation: reference tracks in a camera's local frame, per-track segments."""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.geodesy import TangentPlane, bearing_distance_from_enu

__all__ = ["reference_local", "segments"]


def segments(sorted_ids: NDArray | pd.Series) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Start and stop indices of runs of equal ids in an id array sorted by id."""
    ids = np.asarray(sorted_ids)
    if len(ids) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    starts = np.concatenate([[0], change]).astype(np.int64)
    stops = np.concatenate([change, [len(ids)]]).astype(np.int64)
    return starts, stops


def reference_local(
    ref: pd.DataFrame, lat0_deg: float, lon0_deg: float, plane: TangentPlane | None = None
) -> pd.DataFrame:
    """Add east_m, north_m, distance_m, bearing_deg relative to (lat0, lon0)."""
    plane = plane or TangentPlane(lat0_deg, lon0_deg)
    en = plane.enu(ref["lat"].to_numpy(), ref["lon"].to_numpy())
    out = ref.copy()
    out["east_m"] = en[:, 0]
    out["north_m"] = en[:, 1]
    bearing, dist = bearing_distance_from_enu(en)
    out["distance_m"] = dist
    out["bearing_deg"] = bearing
    return out
