"""The fusion as plain functions: sources' rows -> one set of vehicle tracks.

``fuse_rows(rows, plane, cfg)`` on rows of :mod:`roadsync.fuse.sources` (site ENU);
``fuse_folder(out_dir, tracks, reference)`` reads a ``roadsync sync`` output folder's
cameras.json, localises or reads each camera's file and fuses them.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from roadsync.errors import InputError
from roadsync.fuse.associate import AssociationConfig, associate, make_tracklets
from roadsync.fuse.fuse import fuse_tracklets
from roadsync.fuse.sources import camera_rows, reference_rows, site_plane
from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.cameras_json import CalibratedCamera, read_cameras_file

__all__ = ["FusionResult", "fuse_folder", "fuse_rows"]

log = logging.getLogger(__name__)


@dataclass
class FusionResult:
    """The fused tracks (``FUSED_COLUMNS`` plus ``lat``, ``lon``), the site frame, the
    cameras and the sources' rows that went in."""

    fused: pd.DataFrame
    plane: TangentPlane
    cameras: dict[str, CalibratedCamera]
    rows: pd.DataFrame
    summary: dict[str, object] = field(default_factory=dict)


def fuse_rows(rows: pd.DataFrame, plane: TangentPlane, cfg: AssociationConfig) -> pd.DataFrame:
    """Associate and fuse; adds ``lat``/``lon`` (WGS84) to the fused rows."""
    tr = make_tracklets(rows, cfg)
    if len(tr) == 0:
        raise InputError("no localised position in any source: nothing to fuse")
    labels = associate(tr, cfg)
    fused = fuse_tracklets(tr, labels, cfg)
    lat, lon = plane.geodetic(fused["east_m"].to_numpy(), fused["north_m"].to_numpy())
    fused.insert(2, "lat", np.asarray(lat, float))
    fused.insert(3, "lon", np.asarray(lon, float))
    log.info("%d tracklets -> %d vehicles", len(tr), fused["global_id"].nunique())
    return fused


def fuse_folder(
    out_dir: str | Path,
    tracks: Mapping[str, str | Path],
    reference: Mapping[str, str | Path] | None = None,
    *,
    cfg: AssociationConfig | None = None,
    reference_sigma_m: float = 0.15,
) -> FusionResult:
    """Fuse the cameras' files ``tracks`` (camera id -> file: raw boxes or localised
    positions) and the ``reference`` files (id -> reference-track file) with the cameras
    of ``out_dir/cameras.json`` (a ``roadsync sync`` output folder, or the file)."""
    cfg = cfg or AssociationConfig()
    p = Path(out_dir)
    cams_path = p / "cameras.json" if p.is_dir() else p
    cams = read_cameras_file(cams_path)
    if not tracks:
        raise InputError("no camera tracks given (--tracks CAMERA=FILE)")
    for cid in tracks:
        if cid not in cams.cameras:
            usable = ", ".join(cams.cameras) or "none"
            why = " (it failed in that run)" if cid in cams.failed else ""
            raise InputError(
                f"no calibrated camera {cid!r}{why}; usable cameras: {usable}",
                file=str(cams_path),
                column="cameras",
            )
    plane = site_plane(cams.cameras)
    parts = [camera_rows(f, cams.cameras[cid], plane, cid) for cid, f in tracks.items()]
    for rid, f in (reference or {}).items():
        if rid in tracks:
            raise InputError(f"reference id {rid!r} is also a camera id")
        parts.append(reference_rows(f, rid, plane, reference_sigma_m))
    rows = pd.concat(parts, ignore_index=True)
    fused = fuse_rows(rows, plane, cfg)
    summary: dict[str, object] = {
        "sources": {str(s): int(n) for s, n in rows.groupby("source").size().items()},
        "source_tracks": int(rows.groupby(["source", "track_id"]).ngroups),
        "vehicles": int(fused["global_id"].nunique()),
        "rows": len(fused),
        "multi_source_share": float((fused["n_sources"] > 1).mean()) if len(fused) else 0.0,
    }
    return FusionResult(fused, plane, cams.cameras, rows, summary)
