"""Common preparation: reference tracks in a camera's local frame, per-track segments."""

from __future__ import annotations

import pandas as pd

from roadsync.geometry.geodesy import TangentPlane, bearing_distance_from_enu
from roadsync.localize.motion import segments

__all__ = ["reference_local", "segments"]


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
