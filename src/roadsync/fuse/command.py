"""The ``roadsync fuse`` shell: parse ``CAMERA=FILE`` pairs, fuse, write, print.

Writes ``--out`` (GeoParquet), the GeoJSON beside it (``--geojson``, default the same
name with ``.geojson``) and the map page (``--map``, default ``.html``); with
``--evaluate SCENE`` (a ``roadsync simulate`` folder) also MOTA, IDF1 and position RMSE
against its truth (``.metrics.json`` beside ``--out``: the vehicles in a true camera's
view within 60 m of it, and under ``detected_only`` those some camera detected). The
files are staged beside their targets and moved into place only once all of them are
written, so a failure leaves none of them changed; nothing is written when an input is
bad (exit code 2).
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any

from roadsync.errors import InputError
from roadsync.io.atomic import remove_stale_temporaries, write_error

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
    gj = Path(geojson) if geojson else target.with_suffix(".geojson")
    page = Path(map_page) if map_page else target.with_suffix(".html")
    writers: dict[Path, Callable[[Path], object]] = {
        target: lambda p: write_geoparquet(res.fused, p),
        gj: lambda p: write_geojson(res.fused, p),
        page: lambda p: write_map(p, res.fused, res.cameras, res.plane),
    }
    if evaluate is not None:
        metrics = summary["metrics"]
        writers[target.with_suffix(".metrics.json")] = lambda p: write_json_atomic(p, metrics)
    if len(writers) < (4 if evaluate is not None else 3):
        raise InputError("--out, --geojson and --map must be different files")
    _write_together(writers)
    summary["outputs"] = [str(p) for p in writers]
    return summary


def _write_together(writers: dict[Path, Callable[[Path], object]]) -> None:
    """Each ``writer(tmp)`` to a temporary file beside its target; once all are written,
    each renamed onto its target. On a failure every temporary file is removed and no
    target has changed."""
    staged: dict[Path, Path] = {}
    try:
        for target, write in writers.items():
            if target.is_dir():
                raise InputError(f"{target} is a folder; expected a file")
            target.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_temporaries(target)
            tmp = target.parent / f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
            staged[target] = tmp
            write(tmp)
        for target, tmp in staged.items():
            os.replace(tmp, target)
    except OSError as exc:
        for tmp in staged.values():
            with contextlib.suppress(OSError):
                tmp.unlink()
        raise write_error(exc, next(iter(writers))) from None
    except BaseException:
        for tmp in staged.values():
            with contextlib.suppress(OSError):
                tmp.unlink()
        raise


def _evaluate(fused: Any, scene: str, step_s: float) -> dict[str, Any]:
    from roadsync.fuse.metrics import MotConfig, mot_metrics
    from roadsync.sim.truth_eval import Truth

    if not (Path(scene) / "truth" / "truth.json").is_file():
        raise InputError("no truth/truth.json: not a roadsync simulate folder", file=scene)
    truth, hyp = Truth(scene), fused.rename(columns={"global_id": "track"})
    out: dict[str, Any] = mot_metrics(hyp, truth, MotConfig(step_s=step_s))
    out["truth"] = "in_view"
    out["detected_only"] = mot_metrics(hyp, truth, MotConfig(step_s=step_s, truth="detected"))
    return out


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
            f"against the vehicles in a true camera's view within {m['max_dist_m']:.0f} m "
            f"of it (gate {m['gate_m']:.1f} m): MOTA {m['mota']:.3f}, IDF1 {m['idf1']:.3f}, "
            f"position RMSE {m['rmse_m']:.2f} m ({m['rmse_wide_m']:.2f} m within "
            f"{m['wide_gate_m']:.0f} m), {int(m['num_switches'])} id switches"
        )
        d = m["detected_only"]
        lines.append(
            f"against the vehicles a camera detected: MOTA {d['mota']:.3f}, IDF1 "
            f"{d['idf1']:.3f}, position RMSE {d['rmse_m']:.2f} m"
        )
    lines.append("wrote " + ", ".join(summary["outputs"]))
    return "\n".join(lines)
