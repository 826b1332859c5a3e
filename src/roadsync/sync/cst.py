"""CST, the cascaded baseline: cameras calibrated one after another down a chain.

Only the chain's root is registered to WGS84 against the reference (LiDAR) tracks, as
PST registers every camera. Each further camera is synchronised, with the same solver
(``sync_camera``), against a pseudo-LiDAR: its parent's own camera tracks localised with
the parent's calibration (``localize_tracks``), in the reference-track contract
(timestamp on the site clock, track_id, lat, lon, heading_deg, speed_mps, sizes, class).
The parent's error is thus inherited and grows with the depth in the chain.

The chain (``chain=None``), chosen from a first PST pass over the site (every camera
against the reference, in parallel, exactly as ``sync_site``):

* root: the camera with the most tracks matched to the reference (ties: site order);
  its outcome is PST's, unchanged;
* then greedily, each next camera is the one not yet chained that shares the most
  reference vehicles (matched track ids of the first pass) with the chain's current
  tail; it is calibrated to that tail (its parent). Each link thus uses the pair of
  cameras that see the most vehicles in common, the cascade's best case; ties go by
  the site file's order.

The first pass is used only to pick the order; the other cameras' PST calibrations are
discarded. Its time is part of CST's ``seconds`` (``extra["cst"]`` splits it). With an
explicit ``chain`` (camera ids, root first) only the root is synchronised against the
reference. A camera whose parent failed is calibrated to the nearest calibrated camera
above it in the chain; with none left it fails.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from roadsync.errors import RoadsyncError
from roadsync.io.cameras_json import CalibratedCamera
from roadsync.io.site import CameraEntry, Site
from roadsync.io.tracks import BOUNDS, REFERENCE_COLUMNS, validate_reference_tracks
from roadsync.localize import localize_tracks
from roadsync.sync.common import CameraOutcome, StartEstimate
from roadsync.sync.config import SyncConfig
from roadsync.sync.pipeline import (
    SiteSync,
    geometric_starts,
    load_camera_tracks,
    network_starts,
    sync_camera,
    sync_site,
)

__all__ = ["default_chain", "pseudo_reference", "sync_child", "sync_site_cst"]

MAX_RANGE_M = 100.0
MAX_SPEED_MPS = BOUNDS["speed_mps"][1]  # the contract's bound on a reference speed
# the reference format's columns a localised camera track fills
PSEUDO_COLUMNS = (*REFERENCE_COLUMNS, "length_m", "width_m", "height_m")


def _matched_ids(outcome: CameraOutcome) -> set[str]:
    pairs = outcome.diagnostics.get("pairs", {})
    if isinstance(pairs, dict) and "ref_id" in pairs:  # the paper's method: matched rows
        return {str(x) for x in pairs["ref_id"]}
    return {str(v) for v in dict(pairs).values()}


def default_chain(site: Site, pst: SiteSync) -> list[str]:
    """The chain (root first) from a PST pass: see the module's docstring."""
    ids = [e.id for e in site.cameras]
    ok = [c for c in ids if pst.outcomes[c].status != "failed"]
    if not ok:
        return ids
    matched = {c: _matched_ids(pst.outcomes[c]) for c in ids}
    root = max(
        ok, key=lambda c: (int(pst.outcomes[c].fit.get("matched_tracks") or 0), -ids.index(c))
    )
    chain, left = [root], [c for c in ids if c != root]
    while left:
        tail = matched[chain[-1]]
        nxt = max(left, key=lambda c: (len(tail & matched[c]), -ids.index(c)))
        chain.append(nxt)
        left.remove(nxt)
    return chain


def pseudo_reference(
    site: Site,
    entry: CameraEntry,
    camera: CalibratedCamera,
    detector: str | None = None,
    max_range_m: float = MAX_RANGE_M,
) -> pd.DataFrame:
    """The camera's own tracks localised with its calibration, as reference tracks (the
    contract's columns; validated as a reference file is). Dropped: rows that cannot be
    localised, rows farther than ``max_range_m`` from the pole (a LiDAR's range: far
    out a camera's positions are metres off) and rows whose speed is outside the
    contract's bounds (a track's jumps far out)."""
    tracks = load_camera_tracks(site, entry, detector).tracks
    loc = localize_tracks(camera, tracks)
    out = pd.DataFrame({c: loc[c] for c in PSEUDO_COLUMNS if c in loc})
    out["track_id"] = entry.id + ":" + tracks["track_id"].astype(str).to_numpy()
    if "class" in tracks:
        out["class"] = tracks["class"].to_numpy()
    keep = np.isfinite(out[["timestamp", "lat", "lon"]].to_numpy(float)).all(axis=1)
    with np.errstate(invalid="ignore"):  # east_m, north_m: from the ground under the pole
        keep &= np.hypot(loc["east_m"], loc["north_m"]).to_numpy(float) <= max_range_m
        keep &= ~(out["speed_mps"].to_numpy(float) > MAX_SPEED_MPS)
    for c in ("heading_deg", "speed_mps"):  # required by the contract: a still car is 0 m/s
        out[c] = out[c].fillna(0.0)
    for c in ("length_m", "width_m", "height_m"):
        if c in out and out[c].isna().all():
            out = out.drop(columns=c)
    return validate_reference_tracks(out[keep].reset_index(drop=True), f"<pseudo-LiDAR {entry.id}>")


def sync_child(
    site: Site,
    entry: CameraEntry,
    parent: CameraEntry,
    parent_camera: CalibratedCamera,
    cfg: SyncConfig,
    detector: str | None = None,
    network: dict[str, float] | RoadsyncError | None = None,
    geometric: StartEstimate | RoadsyncError | None = None,
    strict: bool = False,
) -> CameraOutcome:
    """One cascade link: ``entry`` synchronised against ``parent``'s pseudo-LiDAR."""
    try:
        ref = pseudo_reference(site, parent, parent_camera, detector)
    except RoadsyncError as exc:
        return CameraOutcome(
            entry.id,
            None,
            {"status": "failed", "reason": f"parent {parent.id}: {exc}", "method": cfg.method},
        )
    return sync_camera(site, entry, ref, cfg, detector, network, strict, geometric)


def _mark(out: CameraOutcome, depth: int, parent: str | None) -> None:
    """``fit.cst`` on the outcome and on its camera (cameras.json's fit)."""
    out.fit["cst"] = {"depth": depth, "parent": parent}
    if out.camera is not None:
        out.camera.fit["cst"] = {"depth": depth, "parent": parent}


def sync_site_cst(
    site: Site,
    cfg: SyncConfig | None = None,
    chain: Sequence[str] | None = None,
    *,
    jobs: int | None = None,
    detector: str | None = None,
    strict: bool = False,
) -> SiteSync:
    """Synchronise ``site`` by the cascade (see the module's docstring). Each outcome's
    ``fit["cst"]`` is ``{"depth": d, "parent": id or None}`` (0 and None at the root)."""
    cfg = cfg or SyncConfig()
    t0 = time.perf_counter()
    entries = {e.id: e for e in site.cameras}
    if chain is None:
        pst = sync_site(site, cfg, jobs=jobs, detector=detector, strict=strict)
        order = default_chain(site, pst)
        root_out = pst.outcomes[order[0]]
    else:
        order = list(chain)
        if sorted(order) != sorted(entries):
            raise ValueError(f"chain {order} must list every camera of the site once")
        one = site.model_copy(update={"cameras": [entries[order[0]]]})
        root_out = sync_site(one, cfg, jobs=1, detector=detector, strict=strict).outcomes[order[0]]
    t_root = time.perf_counter() - t0
    nets = network_starts(site) if "network" in cfg.start_sources else {}
    geos = geometric_starts(site, cfg)
    outcomes = {order[0]: root_out}
    _mark(root_out, 0, None)
    depth = {order[0]: 0}
    for k, cid in enumerate(order[1:], start=1):
        parents = [p for p in reversed(order[:k]) if outcomes[p].camera is not None]
        if not parents:
            out = CameraOutcome(
                cid,
                None,
                {"status": "failed", "reason": "no calibrated camera above it in the chain"},
            )
            _mark(out, k, None)
            outcomes[cid] = out
            continue
        p = parents[0]
        cam = outcomes[p].camera
        assert cam is not None
        out = sync_child(
            site, entries[cid], entries[p], cam, cfg, detector, nets.get(cid), geos.get(cid), strict
        )
        depth[cid] = depth[p] + 1
        _mark(out, depth[cid], p)
        outcomes[cid] = out
    seconds = time.perf_counter() - t0
    extra: dict[str, Any] = {
        "cst": {"chain": order, "root_seconds": t_root, "chain_seconds": seconds - t_root}
    }
    ordered = {e.id: outcomes[e.id] for e in site.cameras}
    return SiteSync(site.name, "cst", ordered, seconds, jobs or 1, extra)
