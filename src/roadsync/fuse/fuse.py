"""Fuse associated tracklets into one track per vehicle (inverse-variance weighting).

At each time step of the grid a global vehicle's position is the mean of its sources'
positions weighted by ``1 / sigma_m**2`` (the sources' errors taken as independent: each
camera has its own calibration), its ``sigma_m`` that of the weighted mean; speed, sizes
and heading (a weighted mean of directions) are weighted the same way.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.fuse.associate import AssociationConfig, Tracklets

__all__ = ["FUSED_COLUMNS", "fuse_tracklets"]

FUSED_COLUMNS = (
    "global_id",
    "timestamp",
    "east_m",
    "north_m",
    "sigma_m",
    "speed_mps",
    "heading_deg",
    "length_m",
    "width_m",
    "height_m",
    "n_sources",
    "sources",
)


def _weighted(df: pd.DataFrame, col: str, by: list[str]) -> NDArray[np.float64]:
    """Weighted mean of ``col`` per group, ignoring missing values (NaN where none)."""
    v = df[col].to_numpy(float)
    ok = np.isfinite(v)
    tmp = pd.DataFrame(
        {"a": np.where(ok, v, 0.0) * df["w"].to_numpy() * ok, "b": df["w"].to_numpy() * ok}
    )
    for c in by:
        tmp[c] = df[c].to_numpy()
    g = tmp.groupby(by, sort=True)[["a", "b"]].sum()
    with np.errstate(invalid="ignore", divide="ignore"):
        return (g["a"] / g["b"]).to_numpy(float)


def _joined(df: pd.DataFrame, by: list[str]) -> NDArray[np.object_]:
    """The sorted ``src`` names of each group joined by ';' (groups in sorted order)."""
    d = df[[*by, "src"]].sort_values([*by, "src"], kind="stable")
    d["j"] = d.groupby(by, sort=False).cumcount()
    wide = d.pivot(index=by, columns="j", values="src").sort_index()
    out = wide[0].astype(object)
    for j in wide.columns[1:]:
        col = wide[j]
        has = col.notna()
        out = out.where(~has, out + ";" + col.astype(object))
    return out.to_numpy(dtype=object)


def fuse_tracklets(
    tr: Tracklets, labels: NDArray[np.int64], cfg: AssociationConfig
) -> pd.DataFrame:
    """One row per global vehicle and time step (``FUSED_COLUMNS``, site ENU), sorted by
    time then global id; ``global_id`` 1, 2, ... in order of first appearance."""
    lengths = tr.k1 - tr.k0 + 1
    rep = np.repeat(np.arange(len(tr)), lengths)
    k = tr.k0[rep] + (np.arange(len(rep)) - tr.start[rep])
    w = 1.0 / tr.sigma_m**2
    h = np.radians(tr.extra["heading_deg"])
    df = pd.DataFrame(
        {
            "gid": labels[rep],
            "k": k,
            "w": w,
            "we": w * tr.en[:, 0],
            "wn": w * tr.en[:, 1],
            "sin": np.sin(h),
            "cos": np.cos(h),
            "src": tr.source[rep].astype(object) + ":" + tr.track_id[rep].astype(str),
            **{c: tr.extra[c] for c in ("speed_mps", "length_m", "width_m", "height_m")},
        }
    )
    by = ["gid", "k"]
    g = df.groupby(by, sort=True)
    sums = g[["w", "we", "wn"]].sum()
    out = pd.DataFrame(
        {
            "gid": sums.index.get_level_values(0).to_numpy(),
            "k": sums.index.get_level_values(1).to_numpy(),
            "east_m": (sums["we"] / sums["w"]).to_numpy(),
            "north_m": (sums["wn"] / sums["w"]).to_numpy(),
            "sigma_m": np.sqrt(1.0 / sums["w"].to_numpy()),
        }
    )
    for col in ("speed_mps", "length_m", "width_m", "height_m"):
        out[col] = _weighted(df, col, by)
    sin, cos = _weighted(df, "sin", by), _weighted(df, "cos", by)
    out["heading_deg"] = np.degrees(np.arctan2(sin, cos)) % 360.0
    out["n_sources"] = g.size().to_numpy()
    out["sources"] = _joined(df, by)
    first = out.groupby("gid")["k"].min().sort_values(kind="stable")
    number = pd.Series(np.arange(1, len(first) + 1), index=first.index)
    out["global_id"] = number.loc[out["gid"].to_numpy()].to_numpy()
    out["timestamp"] = np.round(out["k"].to_numpy() * cfg.step_s, 6)
    out = out.sort_values(["timestamp", "global_id"], kind="stable").reset_index(drop=True)
    return out[list(FUSED_COLUMNS)]
