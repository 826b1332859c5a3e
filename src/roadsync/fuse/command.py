"""The ``roadsync fuse`` shell: parse ``CAMERA=FILE`` pairs, fuse, write, print.

Writes ``--out`` (GeoParquet), the GeoJSON beside it (``--geojson``, default the same
name with ``.geojson``) and the map page (``--map``, default ``.html``); with
``--evaluate SCENE`` (a ``roadsync simulate`` folder) also MOTA, IDF1 and position RMSE
against its truth (``.metrics.json`` beside ``--out``). Every file is written whole or
not at all; nothing is written when an input is bad (exit code 2).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from roadsync.errors import InputError

__all__ = ["parse_pairs", "run_fuse"]


def parse_pairs(values: list[str], option: str) -> dict[str, str]:
    """``ID=FILE`` pairs (an id given once); a bare FILE takes its file stem as id."""
    out: dict[str, str] = {}
    for v in values:
        key, sep, path = v.partition("=")
        if not sep:
            key, path = Path(v).stem, v
        key, path = key.strip(), path.strip()
        if not key or not path:
            raise InputError(f"{option}: expected ID=FILE, got {v!r}")
        if key in out:
            raise InputError(f"{option}: {key!r} given twice")
        out[key] = path
    return out


def run_fuse(
    out_dir: str,
    tracks: list[str],
    reference: list[str],
    out: str,
    *,
    geojson: str | None = None,
    map_page: str | None = None,
    evaluate: str | None = None,
    step_s: float = 0.1,
    reference_sigma_m: float = 0.15,
) -> dict[str, Any]:
    """Fuse and write; returns a summary (with ``metrics`` when evaluated)."""
    from roadsync.fuse.associate import AssociationConfig
    from roadsync.fuse.map import write_map
    from roadsync.fuse.pipeline import fuse_folder
    from roadsync.fuse.write import write_geojson, write_geoparquet
    from roadsync.io.cameras_json import write_json_atomic

    target = Path(out)
    if target.is_dir():
        raise InputError(f"--out {out} is a folder; expected a file (.parquet)")
    cfg = AssociationConfig(step_s=step_s)
    res = fuse_folder(
        out_dir,
        parse_pairs(tracks, "--tracks"),
        parse_pairs(reference, "--reference"),
        cfg=cfg,
        reference_sigma_m=reference_sigma_m,
    )
    summary: dict[str, Any] = dict(res.summary)
    if evaluate is not None:
        summary["metrics"] = _evaluate(res.fused, evaluate, step_s)
    write_geoparquet(res.fused, target)
    gj = Path(geojson) if geojson else target.with_suffix(".geojson")
    page = Path(map_page) if map_page else target.with_suffix(".html")
    write_geojson(res.fused, gj)
    write_map(page, res.fused, res.cameras, res.plane)
    summary["outputs"] = [str(target), str(gj), str(page)]
    if evaluate is not None:
        mpath = target.with_suffix(".metrics.json")
        write_json_atomic(mpath, summary["metrics"])
        summary["outputs"].append(str(mpath))
    return summary


def _evaluate(fused: Any, scene: str, step_s: float) -> dict[str, float]:
    from roadsync.fuse.metrics import MotConfig, mot_metrics
    from roadsync.sim.truth_eval import Truth

    if not (Path(scene) / "truth" / "truth.json").is_file():
        raise InputError("no truth/truth.json: not a roadsync simulate folder", file=scene)
    return mot_metrics(
        fused.rename(columns={"global_id": "track"}), Truth(scene), MotConfig(step_s=step_s)
    )


def print_summary(summary: dict[str, Any]) -> str:
    """The lines the command prints."""
    lines = [
        f"{summary['source_tracks']} tracks of {len(summary['sources'])} sources -> "
        f"{summary['vehicles']} vehicles ({summary['rows']} rows, "
        f"{summary['multi_source_share']:.0%} of them seen by 2 or more sources)"
    ]
    m = summary.get("metrics")
    if m:
        lines.append(
            f"against the truth within {m['max_dist_m']:.0f} m of a camera (gate "
            f"{m['gate_m']:.1f} m): MOTA {m['mota']:.3f}, IDF1 {m['idf1']:.3f}, "
            f"position RMSE {m['rmse_m']:.2f} m, {int(m['num_switches'])} id switches"
        )
    lines.append("wrote " + ", ".join(summary["outputs"]))
    return "\n".join(lines)
