"""What the CLI prints of the sensors: the result table of ``sync`` and of ``demo
--sensors`` (with the error of each sensor against the generator's truth)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from roadsync.geometry.geodesy import enu_from_geodetic, wrap_deg

__all__ = ["run_sensor_demo", "sensors_table", "truth_errors"]


def _f(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def sensors_table(outcomes: dict[str, Any], errors: dict[str, dict[str, Any]] | None = None
                  ) -> Any:  # fmt: skip
    """A rich table: per sensor its status, pose before (site file) and after (fit),
    its 1-sigma and, with ``errors``, its error against the truth."""
    from rich.table import Table

    table = Table(title="sensors (radar, LiDAR)")
    cols = ["sensor", "kind", "status", "vehicles", "heading before→after", "shift m",
            "offset s", "1σ pos m / deg / s"]  # fmt: skip
    if errors is not None:
        cols += ["err pos m", "err heading deg", "err offset s"]
    for c in cols:
        table.add_column(c)
    for sid, o in outcomes.items():
        f = o.fit
        after = f.get("after") or {}
        sig = f.get("sigma") or {}
        before = (f.get("start") or {}).get("heading_deg")
        row = [
            sid, o.kind, o.status, str(f.get("matched_vehicles", "-")),
            f"{_f(before, 1)}→{_f(after.get('heading_deg'), 2)}", _f(f.get("shift_m"), 2),
            _f(after.get("time_offset_s")),
            f"{_f(sig.get('position_m'))} / {_f(sig.get('heading_deg'))} / "
            f"{_f(sig.get('time_offset_s'))}",
        ]  # fmt: skip
        if errors is not None:
            e = errors.get(sid, {})
            row += [_f(e.get("position_m")), _f(e.get("heading_deg")), _f(e.get("time_offset_s"))]
        table.add_row(*row)
    return table


def truth_errors(outcomes: dict[str, Any], truth: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per sensor: position (m), heading (deg) and clock offset (s) errors of its fit
    against truth.json's ``sensors``; the status alone for a failed sensor."""
    out: dict[str, dict[str, Any]] = {}
    for sid, o in outcomes.items():
        row: dict[str, Any] = {"status": o.status}
        t = truth.get(sid)
        if o.entry is not None and t is not None:
            d = enu_from_geodetic(o.entry["lat"], o.entry["lon"], t["lat"], t["lon"])
            row["position_m"] = float(math.hypot(d[0], d[1]))
            row["heading_deg"] = float(abs(wrap_deg(o.entry["heading_deg"] - t["heading_deg"])))
            row["time_offset_s"] = float(abs(o.entry["time_offset_s"] - t["time_offset_s"]))
        out[sid] = row
    return out


def run_sensor_demo(out_dir: str | Path, seed: int = 0, duration_s: float | None = None,
                    report: bool = False) -> tuple[Any, dict[str, dict[str, Any]]]:  # fmt: skip
    """Simulate the ``radar`` preset into DIR/site, synchronise it (cameras and sensors)
    into DIR/roadsync; returns the result and each sensor's error against the truth."""
    import json

    from roadsync.io.site import load_site
    from roadsync.sim import simulate_to
    from roadsync.sync.pipeline import sync_site, write_outputs

    out = Path(out_dir)
    site_file = simulate_to(out / "site", preset="radar", seed=seed, duration_s=duration_s)
    site = load_site(site_file)
    result = sync_site(site)
    result.extra["site_file"] = str(Path(site_file).resolve())
    write_outputs(result, out / "roadsync", report=report, site_file=site_file)
    truth = json.loads((Path(site_file).parent / "truth" / "truth.json").read_text())
    return result, truth_errors(result.sensors, truth.get("sensors") or {})
