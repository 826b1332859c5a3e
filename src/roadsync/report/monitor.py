"""The report's section on ``roadsync monitor``: each camera's residual over time, with
the detected changes marked.

The monitor's outputs (``residuals.csv``, ``alerts.jsonl``, ``monitor.json``) are looked
for in a folder (``roadsync monitor --out DIR``: its own page ``DIR/monitor.html``) or
in its ``monitor/`` subfolder (a sync output folder's report then shows the section).
matplotlib is imported only to draw.
"""

from __future__ import annotations

import json
import logging
from html import escape
from pathlib import Path
from typing import Any

import pandas as pd

from roadsync.io.atomic import atomic_write
from roadsync.io.names import file_stem

__all__ = ["monitor_section", "write_monitor_page"]

log = logging.getLogger(__name__)


def _folder(out_dir: Path) -> Path | None:
    for d in (out_dir, out_dir / "monitor"):
        if (d / "residuals.csv").is_file():
            return d
    return None


def _alerts(d: Path) -> list[dict[str, Any]]:
    path = d / "alerts.jsonl"
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue
    return out


def _draw(cam: str, rows: pd.DataFrame, alerts: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 4.6), sharex=True)
    t = rows["t_end"].to_numpy(float)
    axes[0].plot(t, rows["metres_rms"], ".", ms=2, color="0.35")
    axes[0].set_ylabel("RMS residual, m")
    axes[0].set_yscale("log")
    for name, colour in (("along", "tab:blue"), ("across", "tab:orange")):
        axes[1].plot(t, rows[name], ".", ms=2, color=colour, label=f"{name} / predicted")
    axes[1].set_ylabel("normalised residual")
    axes[1].set_xlabel("site time, s")
    axes[1].set_yscale("symlog", linthresh=1.0)
    axes[1].legend(loc="upper left", fontsize=8)
    for a in alerts:
        if a.get("camera") != cam:
            continue
        for ax in axes:
            if a.get("status") == "detected":
                ax.axvline(a["change_time"], color="tab:red", lw=1.2)
                ax.axvline(a["time"], color="tab:red", lw=0.8, ls="--")
            else:
                ax.axvline(a["time"], color="tab:green", lw=0.8, ls=":")
    axes[0].set_title(
        f"{cam}: residuals of matched vehicles (red: change time, dashed: alarm, "
        "dotted: re-synchronised)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def monitor_section(out_dir: str | Path, fig_dir: str | Path | None = None) -> str:
    """An HTML section for the monitor's outputs in ``out_dir`` (or ``out_dir/monitor``),
    its figures drawn into ``fig_dir`` (default ``out_dir/report``) and referred to
    relative to ``out_dir``; empty when there are none."""
    base = Path(out_dir)
    d = _folder(base)
    if d is None:
        return ""
    figs = Path(fig_dir) if fig_dir is not None else base / "report"
    figs.mkdir(parents=True, exist_ok=True)
    try:
        rows = pd.read_csv(d / "residuals.csv")
    except (OSError, ValueError) as exc:
        why = escape(str(exc))
        return f"<h2>Camera monitor</h2><p>residuals.csv could not be read ({why}).</p>"
    alerts = _alerts(d)
    parts = [
        "<h2>Camera monitor</h2><p>Each matched vehicle's residual against the reference "
        "(its RMS in metres; along and across the line of sight, divided by the fit's "
        "predicted error) over time; detected changes marked. Alerts: "
        f"{len(alerts)}.</p>"
    ]
    if alerts:
        head = ["camera", "status", "alarm s", "change s", "statistic", "what", "change"]
        parts.append("<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>")
        for a in alerts:
            ch = a.get("changed") or {}
            size = ", ".join(
                f"{k} {ch[k]:+.3g}"
                for k in ("pan_deg", "tilt_deg", "roll_deg", "zoom_pct")
                if k in ch
            )
            cells = [a.get("camera"), a.get("status"), f"{a.get('time', 0):.1f}",
                     f"{a.get('change_time', 0):.1f}", a.get("statistic"), ch.get("what", ""),
                     size or a.get("reason", "")]  # fmt: skip
            parts.append("<tr>" + "".join(f"<td>{escape(str(c))}</td>" for c in cells) + "</tr>")
        parts.append("</table>")
    for cam, g in rows.groupby("camera", sort=True):
        name = f"monitor-{file_stem(str(cam))}.png"
        try:
            _draw(str(cam), g, alerts, figs / name)
        except (ImportError, ValueError) as exc:
            log.warning("monitor figure of %s not drawn: %s", cam, exc)
            continue
        rel = (figs / name).relative_to(base) if (figs / name).is_relative_to(base) else name
        parts.append(f'<figure><img src="{escape(str(rel))}" alt="{escape(str(cam))}"></figure>')
    return "\n".join(parts)


def write_monitor_page(out_dir: str | Path) -> Path:
    """``out_dir/monitor.html``: the monitor's section as a page of its own."""
    out = Path(out_dir)
    body = monitor_section(out)
    text = (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        "<title>roadsync monitor</title></head><body>" + body + "</body></html>\n"
    )
    return atomic_write(out / "monitor.html", lambda tmp: tmp.write_text(text, encoding="utf-8"))
