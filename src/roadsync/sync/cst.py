"""CST, the cascaded baseline: cameras calibrated one after another down a chain.

Only the chain's root is registered to WGS84 against the reference (LiDAR) tracks, as
PST registers every camera. Each further camera is synchronised, with the same solver
(``sync_camera``), against a pseudo-LiDAR: its parent's own camera tracks localised with
the parent's calibration (``localize_tracks``), in the reference-track contract
(timestamp on the site clock, track_id, lat, lon, heading_deg, speed_mps, sizes, class).
The parent's error is thus inherited and grows with the depth in the chain.

The chain (``chain=None``, ``order="footprint"``, the default) comes only from what a
cascade knows before it calibrates anything: the site file (each pole's position and its
``initial:`` height, pitch, field of view and heading; a lab calibration's focal length)
and where the reference sees vehicles (its tracks, already in WGS84). Each camera's
ground footprint is the sector that its initial values put on the road (``footprint``:
between the ground distances of the image's bottom and top rows, capped at
``MAX_RANGE_M``, within its horizontal field of view; the solver's default start values
where a key is absent; a camera without a heading is given the whole ring, weighted by
its field of view's share of 360 degrees, the expected overlap of a heading drawn at
random). Weighted by the reference's vehicle positions, the footprints give the vehicles
each camera should see and share with each other camera (``footprint_plan``). The
cascade grows as a tree, each new camera joined to the camera already in it with which
it shares the most vehicles (the paper's CST "gradually integrates new sensors with
previous ones"; a camera is never forced to link to one it barely overlaps):

* root: the camera expected to see the most reference positions (ties: site order),
  synchronised against the reference as PST synchronises it;
* then greedily (Prim's order of a maximum spanning tree), each next camera is the one
  not yet chained that is expected to share the most positions with some camera already
  chained; it is calibrated to that camera (its parent: among the chained, calibrated
  cameras the one it is expected to share the most with; ties: the shallower, then the
  earlier in the chain). Ties between next cameras go by the site file's order.

``order="pst"`` grows the same tree from a first PST pass instead (root: the camera with
the most tracks matched to the reference; shared: the matched reference vehicles two
cameras have in common; ``pst_plan``): the cascade's best case, which a pure cascade
would not know; that pass's time is part of CST's ``seconds``, and the root's outcome
is PST's. With an explicit ``chain`` (camera ids, root first) only the root is
synchronised against the reference and the chain is a path: each camera calibrated to
the nearest calibrated camera before it. ``extra["cst"]`` gives the chain, the order
and the time of the root (or of the PST pass) and of the chain. A camera whose parent
failed (a failed fit, even one that carries a camera) is calibrated to the next best
calibrated camera already chained; with none left it fails.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from roadsync.errors import RoadsyncError
from roadsync.geometry.camera import vfov_from_focal
from roadsync.geometry.geodesy import TangentPlane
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
    load_reference,
    network_starts,
    sync_camera,
    sync_site,
)

__all__ = [
    "ChainPlan",
    "footprint",
    "footprint_chain",
    "footprint_plan",
    "pseudo_reference",
    "pst_chain",
    "pst_plan",
    "sync_child",
    "sync_site_cst",
]

MAX_RANGE_M = 100.0
MAX_SPEED_MPS = BOUNDS["speed_mps"][1]  # the contract's bound on a reference speed
FOOTPRINT_POINTS = 20_000  # reference positions (evenly subsampled) weighing the footprints
# the reference format's columns a localised camera track fills
PSEUDO_COLUMNS = (*REFERENCE_COLUMNS, "length_m", "width_m", "height_m")


def _matched_ids(outcome: CameraOutcome) -> set[str]:
    pairs = outcome.diagnostics.get("pairs", {})
    if isinstance(pairs, dict) and "ref_id" in pairs:  # the paper's method: matched rows
        return {str(x) for x in pairs["ref_id"]}
    return {str(v) for v in dict(pairs).values()}


@dataclass(frozen=True)
class ChainPlan:
    """A cascade's order (``order``: root first) and what two cameras are expected to
    share (``shared[a][b]``, symmetric; None: a given chain, a path)."""

    order: list[str]
    shared: dict[str, dict[str, float]] | None = None

    def parent(self, cid: str, chained: Sequence[str], depth: dict[str, int]) -> str | None:
        """The parent of ``cid`` among ``chained`` (the calibrated cameras before it, in
        chain order; ``depth``: theirs): see the module's docstring."""
        if not chained:
            return None
        if self.shared is None:
            return chained[-1]
        shared = self.shared[cid]
        return max(chained, key=lambda p: (shared[p], -depth[p], -chained.index(p)))


def _grow(ids: list[str], root: str, shared: dict[str, dict[str, float]]) -> ChainPlan:
    """Prim's order from ``root``: each next camera shares the most with a chained one."""
    chain, left = [root], [c for c in ids if c != root]
    while left:
        nxt = max(left, key=lambda c: (max(shared[c][p] for p in chain), -ids.index(c)))
        chain.append(nxt)
        left.remove(nxt)
    return ChainPlan(chain, shared)


def pst_plan(site: Site, pst: SiteSync) -> ChainPlan:
    """The cascade from a PST pass: see the module's docstring."""
    ids = [e.id for e in site.cameras]
    ok = [c for c in ids if pst.outcomes[c].status != "failed"] or ids
    matched = {c: _matched_ids(pst.outcomes[c]) for c in ids}
    root = max(
        ok, key=lambda c: (int(pst.outcomes[c].fit.get("matched_tracks") or 0), -ids.index(c))
    )
    shared = {a: {b: float(len(matched[a] & matched[b])) for b in ids} for a in ids}
    return _grow(ids, root, shared)


def pst_chain(site: Site, pst: SiteSync) -> list[str]:
    """The order (root first) of ``pst_plan``."""
    return pst_plan(site, pst).order


def footprint(entry: CameraEntry, en: np.ndarray, cfg: SyncConfig | None = None) -> np.ndarray:
    """Per point (east, north: metres in a plane whose origin is the camera's pole), the
    weight in [0, 1] of its lying in the camera's ground footprint by its ``initial:``
    values (see the module's docstring)."""
    cfg = cfg or SyncConfig()
    ini = entry.initial
    h = ini.height_m or cfg.default_height_m
    pitch = ini.pitch_deg if ini.pitch_deg is not None else cfg.default_pitch_deg
    if entry.intrinsics is not None:  # a lab calibration, as the solver holds it
        vfov = float(vfov_from_focal(entry.intrinsics.fy, entry.height))
    elif ini.vfov_deg is not None:
        vfov = ini.vfov_deg
    elif ini.focal_px is not None:
        vfov = float(vfov_from_focal(ini.focal_px, entry.height))
    else:
        vfov = cfg.default_vfov_deg
    hfov = float(
        np.degrees(2 * np.arctan(np.tan(np.radians(vfov) / 2) * entry.width / entry.height))
    )
    low, high = pitch + vfov / 2, pitch - vfov / 2  # the image's bottom and top rows
    near = h / np.tan(np.radians(low)) if low < 90 else 0.0
    far = min(h / np.tan(np.radians(high)), MAX_RANGE_M) if high > 0 else MAX_RANGE_M
    d = np.hypot(en[:, 0], en[:, 1])
    ring = ((d >= near) & (d <= far)).astype(float)
    if ini.heading_deg is None:
        return ring * min(hfov / 360.0, 1.0)
    bearing = np.degrees(np.arctan2(en[:, 0], en[:, 1]))
    off = (bearing - ini.heading_deg + 180.0) % 360.0 - 180.0
    return ring * (np.abs(off) <= hfov / 2)


def footprint_plan(
    site: Site, ref: pd.DataFrame | None = None, cfg: SyncConfig | None = None
) -> ChainPlan:
    """The cascade from the cameras' footprints weighted by the reference's vehicle
    positions (``ref``: the site's reference tracks, read when None): see the module's
    docstring. Nothing is calibrated for it."""
    ids = [e.id for e in site.cameras]
    ref = load_reference(site) if ref is None else ref
    step = max(1, len(ref) // FOOTPRINT_POINTS)
    lat = ref["lat"].to_numpy(float)[::step]
    lon = ref["lon"].to_numpy(float)[::step]
    w = {}
    for e in site.cameras:
        en = np.asarray(TangentPlane(e.lat, e.lon, radius_m=500.0).enu(lat, lon))
        w[e.id] = footprint(e, en, cfg)
    root = max(ids, key=lambda c: (float(w[c].sum()), -ids.index(c)))
    shared = {a: {b: float(w[a] @ w[b]) for b in ids} for a in ids}
    return _grow(ids, root, shared)


def footprint_chain(
    site: Site, ref: pd.DataFrame | None = None, cfg: SyncConfig | None = None
) -> list[str]:
    """The order (root first) of ``footprint_plan``."""
    return footprint_plan(site, ref, cfg).order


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
    # the parent's pseudo-LiDAR is no probe's fixes, whatever the site's reference is: its
    # headings are its positions' (not a receiver's velocity) and it is not smoothed again
    # (it is still taken with the site's reference kind: not measured against probes)
    cfg = cfg.with_(smooth_probes=False)
    return sync_camera(site, entry, ref, cfg, detector, network, strict, geometric)


def _calibrated(out: CameraOutcome) -> bool:
    """A calibration a child may be chained to: published (a failed fit may carry its
    camera for diagnostics, never a parent)."""
    return out.camera is not None and out.status != "failed"


def _mark(out: CameraOutcome, depth: int | None, parent: str | None) -> None:
    """``fit.cst`` on the outcome and on its camera (cameras.json's fit); depth None: a
    camera left out of the chain (no calibrated camera to link it to)."""
    out.fit["cst"] = {"depth": depth, "parent": parent}
    if out.camera is not None:
        out.camera.fit["cst"] = {"depth": depth, "parent": parent}


def sync_site_cst(
    site: Site,
    cfg: SyncConfig | None = None,
    chain: Sequence[str] | None = None,
    *,
    order: str = "footprint",
    jobs: int | None = None,
    detector: str | None = None,
    strict: bool = False,
) -> SiteSync:
    """Synchronise ``site`` by the cascade (see the module's docstring; ``order``:
    ``footprint`` or ``pst``, for ``chain=None``). Each outcome's
    ``fit["cst"]`` is ``{"depth": d, "parent": id or None}`` (0 and None at the root; None
    and None for a camera that no calibrated camera was left to link to)."""
    cfg = cfg or SyncConfig()
    t0 = time.perf_counter()
    if not site.cameras:  # a site of radars and LiDARs only: nothing to cascade
        raise RoadsyncError("--method cst cascades cameras, and the site file lists none")
    entries = {e.id: e for e in site.cameras}
    if chain is None and order == "pst":
        pst = sync_site(site, cfg, jobs=jobs, detector=detector, strict=strict)
        plan = pst_plan(site, pst)
        root_out = pst.outcomes[plan.order[0]]
    else:
        if chain is not None:
            plan = ChainPlan(list(chain))
            if sorted(plan.order) != sorted(entries):
                raise ValueError(f"chain {plan.order} must list every camera of the site once")
        elif order == "footprint":
            plan = footprint_plan(site, load_reference(site), cfg)
        else:
            raise ValueError(f"order: expected footprint or pst, got {order!r}")
        root = plan.order[0]
        one = site.model_copy(update={"cameras": [entries[root]]})
        root_out = sync_site(one, cfg, jobs=1, detector=detector, strict=strict).outcomes[root]
    t_root = time.perf_counter() - t0
    nets = network_starts(site) if "network" in cfg.start_sources else {}
    geos = geometric_starts(site, cfg)
    order_ids = plan.order
    outcomes = {order_ids[0]: root_out}
    _mark(root_out, 0, None)
    depth = {order_ids[0]: 0}
    for k, cid in enumerate(order_ids[1:], start=1):
        chained = [p for p in order_ids[:k] if _calibrated(outcomes[p])]
        p = plan.parent(cid, chained, depth)
        if p is None:
            out = CameraOutcome(
                cid,
                None,
                {"status": "failed", "reason": "no calibrated camera above it in the chain"},
            )
            _mark(out, None, None)
            outcomes[cid] = out
            continue
        cam = outcomes[p].camera
        assert cam is not None  # _calibrated
        out = sync_child(
            site, entries[cid], entries[p], cam, cfg, detector, nets.get(cid), geos.get(cid), strict
        )
        depth[cid] = depth[p] + 1
        _mark(out, depth[cid], p)
        outcomes[cid] = out
    seconds = time.perf_counter() - t0
    extra: dict[str, Any] = {
        "cst": {
            "chain": order_ids,
            "order": "given" if chain is not None else order,
            "root_seconds": t_root,
            "chain_seconds": seconds - t_root,
        }
    }
    ordered = {e.id: outcomes[e.id] for e in site.cameras}
    return SiteSync(site.name, "cst", ordered, seconds, jobs or 1, extra)
