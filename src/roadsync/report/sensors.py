"""The report's section on radars and LiDARs (``sensors.json``): each sensor before (the
site file's rough pose) and after (the fitted pose), with its figures and status, and a
bird's-eye figure per sensor: its tracks placed with the start pose and with the fitted
pose over the reference's tracks (matplotlib imported only when a figure is drawn)."""

from __future__ import annotations

import json
import math
from html import escape
from pathlib import Path
from typing import Any

__all__ = ["sensor_birdseye", "sensors_section"]

MAX_POINTS = 30_000  # drawn per layer (sensor rows, reference rows), spread over time


def _f(value: Any, digits: int) -> str:
    if not isinstance(value, int | float) or not math.isfinite(value):
        return "–"
    return f"{value:.{digits}f}"


def _row(sid: str, kind: str, fit: dict[str, Any]) -> str:
    start, after = fit.get("start") or {}, fit.get("after") or {}
    sig = fit.get("sigma") or {}
    reasons = "; ".join(fit.get("reasons") or []) or fit.get("reason") or ""
    cells = [
        sid, kind, fit.get("status", "?"),
        f"{_f(start.get('lat'), 7)}, {_f(start.get('lon'), 7)}",
        _f(start.get("heading_deg"), 1),
        f"{_f(after.get('lat'), 7)}, {_f(after.get('lon'), 7)}",
        _f(after.get("heading_deg"), 2), _f(after.get("time_offset_s"), 3),
        _f(fit.get("shift_m"), 2), str(fit.get("matched_vehicles", "–")),
        f"{_f(sig.get('position_m'), 3)} m, {_f(sig.get('heading_deg'), 3)}°, "
        f"{_f(sig.get('time_offset_s'), 3)} s",
        reasons,
    ]  # fmt: skip
    return "<tr>" + "".join(f"<td>{escape(str(c))}</td>" for c in cells) + "</tr>"


def _spread(df: Any, cap: int) -> Any:
    if len(df) <= cap:
        return df
    import numpy as np

    return df.iloc[np.linspace(0, len(df) - 1, cap).round().astype(int)]


def _placed(xy: Any, plane: Any, lat: float, lon: float, heading_deg: float) -> Any:
    """Sensor-frame points (n, 2) in the report's site frame for a pose in WGS84."""
    import numpy as np

    from roadsync.sensors.model import SensorPose, enu_from_sensor

    e, n = (float(v) for v in np.asarray(plane.enu(lat, lon), dtype=float)[:2])
    return enu_from_sensor(xy, SensorPose(e, n, heading_deg)), (e, n)


def sensor_birdseye(view: Any, sensor_id: str, kind: str, fit: dict[str, Any], path: Path
                    ) -> Path | None:  # fmt: skip
    """The sensor's tracks placed with its start pose (left; the coarse search's best
    heading where the site file gives none) and with its fitted pose (right), with the
    reference's tracks (black), on the same limits; None where it cannot be drawn (no
    site file, no fitted pose, no reference)."""
    import numpy as np

    from roadsync.io.sensor_tracks import read_sensor_tracks
    from roadsync.io.site import load_site
    from roadsync.sensors.model import sensor_xy

    start, after = fit.get("start") or {}, fit.get("after") or {}
    if view.site_file is None or view.reference is None or not after:
        return None
    site = load_site(view.site_file, allow_outside_paths=True)
    entry = next((e for e in site.sensors if e.id == sensor_id), None)
    if entry is None:
        return None
    tracks = _spread(read_sensor_tracks(site.path(entry.tracks), kind), MAX_POINTS)
    xy = sensor_xy(tracks, kind)
    heading, label = start.get("heading_deg"), "site file's heading"
    if heading is None and fit.get("search"):
        heading, label = fit["search"][0]["heading_deg"], "search's best heading"
    panels = []
    if heading is not None and start.get("lat") is not None:
        panels.append(
            (
                f"start: site file's position, {label} {heading:.1f}°",
                *_placed(xy, view.plane, start["lat"], start["lon"], heading),
                heading,
            )
        )
    panels.append((f"fitted: heading {after['heading_deg']:.2f}°, "
                   f"clock offset {after['time_offset_s']:+.3f} s",
                   *_placed(xy, view.plane, after["lat"], after["lon"], after["heading_deg"]),
                   after["heading_deg"]))  # fmt: skip
    ref = _spread(view.reference, MAX_POINTS)
    en_after = panels[-1][1]
    where = np.array([p[2] for p in panels])  # the sensor in every panel
    lo = np.minimum(np.nanpercentile(en_after, 1, axis=0), where.min(0)) - 10.0
    hi = np.maximum(np.nanpercentile(en_after, 99, axis=0), where.max(0)) + 10.0

    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2 * len(panels), 5.0))
    for k, (title, en, (se, sn), h) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        ax.scatter(en[:, 0], en[:, 1], s=2.0, c="#d62728", alpha=0.25, lw=0,
                   label=f"{sensor_id} ({kind})")  # fmt: skip
        ax.scatter(ref["east_m"], ref["north_m"], s=0.3, c="#303030", lw=0, label="reference")
        ax.plot([se], [sn], marker="^", c="k", ms=8, ls="none")
        r = 0.08 * float(max(hi - lo))
        ax.annotate("", (se + r * math.sin(math.radians(h)), sn + r * math.cos(math.radians(h))),
                    (se, sn), arrowprops={"arrowstyle": "->", "color": "k"})  # fmt: skip
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("east m")
        if k == 0:
            ax.set_ylabel("north m")
            ax.legend(loc="upper right", fontsize=8, markerscale=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    return path


def _figures(view: Any, out: Path, entries: dict[str, Any]) -> str:
    """The figures of the fitted sensors as HTML (a sensor that cannot be drawn: a note)."""
    from roadsync.io.names import file_stem

    parts = []
    for sid, e in entries.items():
        name = f"sensor-{file_stem(sid)}.png"
        try:
            drawn = sensor_birdseye(view, sid, e.get("kind", "?"), e.get("fit") or {},
                                    out / "report" / name)  # fmt: skip
        except Exception as exc:  # one broken figure must not lose the report
            parts.append(f"<p>{escape(sid)}: figure not drawn ({escape(type(exc).__name__)}: "
                         f"{escape(str(exc))}).</p>")  # fmt: skip
            continue
        if drawn is not None:
            parts.append(
                f'<figure><img class="fig" src="report/{escape(name)}" alt="{escape(sid)}">'
                f"<figcaption>{escape(sid)}: its tracks (red) placed with the start pose and "
                "with the fitted pose, under the reference's tracks (black); triangle and "
                "arrow: the sensor and its heading.</figcaption></figure>"
            )
    return "".join(parts)


def sensors_section(out_dir: str | Path, view: Any = None) -> str:
    """An HTML section for ``out_dir/sensors.json``; empty when the run has none. With
    the report's ``view`` (:class:`roadsync.report.data.SiteView`), a bird's-eye figure
    per fitted sensor too (:func:`sensor_birdseye`, into ``out_dir/report/``)."""
    path = Path(out_dir) / "sensors.json"
    if not path.is_file():
        return ""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return "<h2>Sensors</h2><p>sensors.json could not be read.</p>"
    rows = [_row(sid, e.get("kind", "?"), e.get("fit") or {})
            for sid, e in (data.get("sensors") or {}).items()]  # fmt: skip
    rows += [_row(sid, f.get("kind", "?"), f) for sid, f in (data.get("failed") or {}).items()]
    head = ["sensor", "kind", "status", "before: lat, lon", "before: heading °",
            "after: lat, lon", "after: heading °", "clock offset s", "moved m",
            "vehicles", "1σ position, heading, offset", "reasons"]  # fmt: skip
    return (
        "<h2>Sensors (radar, LiDAR)</h2><p>Before: the site file's rough position and "
        "heading (– where it gives none: the heading was searched). After: the fitted "
        "pose (sensors.json).</p><table><tr>"
        + "".join(f"<th>{escape(h)}</th>" for h in head)
        + "</tr>"
        + "".join(rows)
        + "</table>"
        + (_figures(view, Path(out_dir), data.get("sensors") or {}) if view is not None else "")
    )
