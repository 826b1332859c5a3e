"""The report page: one HTML file with inline CSS and no scripts or network resources;
its images are PNGs referenced by relative paths (``report/...png``)."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from html import escape
from typing import Any

import numpy as np

from roadsync import __version__
from roadsync.report.data import CameraView, SiteView
from roadsync.report.monitor import monitor_section
from roadsync.report.sensors import sensors_section

__all__ = ["parameter_rows", "render_html"]

CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 24px;
       color: #222; max-width: 1500px; }
h1 { margin-bottom: 4px; } h2 { border-bottom: 2px solid #ddd; padding-bottom: 4px; }
.summary { display: flex; gap: 14px; flex-wrap: wrap; margin: 12px 0 18px; }
.card { border: 1px solid #ddd; border-radius: 6px; padding: 8px 14px; background: #fafafa; }
.card b { display: block; font-size: 22px; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 4px 7px; text-align: right; vertical-align: top;
         white-space: nowrap; }
th { white-space: normal; min-width: 48px; } .scroll { overflow-x: auto; }
th { background: #f0f0f0; } td.l, th.l { text-align: left; }
.ok { background: #d9f2d9; } .degraded { background: #fff1c2; } .failed { background: #f8d0d0; }
.swatch { display: inline-block; width: 12px; height: 12px; border-radius: 2px;
          margin-right: 5px; vertical-align: middle; }
figure { margin: 10px 0 22px; } figcaption { font-size: 13px; color: #555; max-width: 1100px; }
img.fig { max-width: 100%; border: 1px solid #eee; }
img.thumb { height: 34px; border: 1px solid #ddd; margin: 1px; }
.notes { color: #8a5a00; }
"""


def _num(v: Any, fmt: str = ".2f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(float(v), fmt)


def _pm(value: Any, sigma: Any, fmt: str = ".2f") -> str:
    if value is None:
        return "—"
    s = _num(value, fmt)
    return s + (f" ± {_num(sigma, fmt)}" if sigma is not None else "")


def _at(unc: dict[str, Any], distance_m: float) -> float | None:
    d = np.array([np.nan if x is None else x for x in unc.get("distance_m") or []], float)
    r = np.array([np.nan if x is None else x for x in unc.get("rms_m") or []], float)
    ok = np.isfinite(d) & np.isfinite(r) if len(d) == len(r) else np.zeros(0, bool)
    if not ok.any() or distance_m > d[ok].max():
        return None
    return float(np.interp(distance_m, d[ok], r[ok]))


def parameter_rows(cam: CameraView) -> dict[str, str]:
    """The table's cells of one camera (text, already formatted)."""
    c, fit = cam.calibrated, cam.fit
    sig = fit.get("sigma") or {}
    unc = cam.metrics.get("uncertainty") or fit.get("uncertainty") or {}
    before, after = fit.get("before") or {}, fit.get("after") or {}
    row = {
        k: "—"
        for k in (
            "lat",
            "lon",
            "heading",
            "pitch",
            "roll",
            "height",
            "focal",
            "vfov",
            "offset",
            "clock",
        )
    }
    if c is not None:
        sig_vfov = None
        if sig.get("focal_px") is not None:
            h, f = c.height, c.focal_px
            sig_vfov = math.degrees(2.0 * h / (4.0 * f * f + h * h)) * sig["focal_px"]
        off = fit.get("position_offset_m")
        row.update(
            {
                "lat": f"{c.lat:.7f}",
                "lon": f"{c.lon:.7f}",
                "heading": _pm(c.heading_deg, sig.get("heading_deg")),
                "pitch": _pm(c.pitch_deg, sig.get("pitch_deg")),
                "roll": _pm(c.roll_deg, sig.get("roll_deg")),
                "height": _pm(c.height_m, sig.get("height_m")),
                "focal": _pm(c.focal_px, sig.get("focal_px"), ".0f"),
                "vfov": _pm(c.vfov_deg, sig_vfov),
                "offset": (
                    f"{off[0]:+.2f} ± {_num(sig.get('east_m'))} E, "
                    f"{off[1]:+.2f} ± {_num(sig.get('north_m'))} N"
                )
                if off
                else "—",
                "clock": _pm(c.time_offset_s, sig.get("time_offset_s"), ".3f"),
            }
        )
    row.update(
        {
            "tracks": str(fit.get("matched_tracks", "—")),
            "points": str(fit.get("points", "—")),
            "rmse": f"{_num(before.get('rmse_l_m'))} → {_num(after.get('rmse_l_m'))}",
            "rmse_da": (f"{_num(after.get('rmse_d_m'))} m / {_num(after.get('rmse_a_deg'))}°"),
            "u50": _num(_at(unc, 50.0)),
            "u100": _num(_at(unc, 100.0)),
            "seconds": _num(fit.get("seconds"), ".1f"),
        }
    )
    return row


COLUMNS = (
    ("camera", "camera"),
    ("status", "status"),
    ("lat", "lat (°)"),
    ("lon", "lon (°)"),
    ("heading", "heading (°)"),
    ("pitch", "pitch (°)"),
    ("roll", "roll (°)"),
    ("height", "height (m)"),
    ("focal", "focal (px)"),
    ("vfov", "vfov (°)"),
    ("offset", "pole offset (m)"),
    ("clock", "clock offset (s)"),
    ("tracks", "matched tracks"),
    ("points", "points"),
    ("rmse", "RMSE before → after (m)"),
    ("rmse_da", "after: RMSE-D / RMSE-A"),
    ("u50", "predicted error at 50 m (m)"),
    ("u100", "at 100 m (m)"),
    ("seconds", "time (s)"),
    ("figures", "figures"),
)


def _img(src: str, alt: str, cls: str = "fig") -> str:
    return f'<img class="{cls}" src="{escape(src)}" alt="{escape(alt)}">'


def _table(view: SiteView, figs: dict[str, dict[str, str]]) -> str:
    head = "".join(
        f'<th class="l">{escape(t)}</th>'
        if k in ("camera", "status", "figures")
        else f"<th>{escape(t)}</th>"
        for k, t in COLUMNS
    )
    body = []
    for cam in view.cameras:
        cells = parameter_rows(cam)
        reasons = cam.fit.get("reasons") or ([cam.fit["reason"]] if cam.fit.get("reason") else [])
        status = escape(cam.status) + "".join(
            f"<br><small>{escape(str(r))}</small>" for r in reasons
        )
        thumbs = "".join(
            f'<a href="#{escape(cam.id)}">{_img(src, name, "thumb")}</a>'
            for name, src in figs.get(cam.id, {}).items()
        )
        tds = [
            f'<td class="l"><span class="swatch" style="background:{cam.colour}"></span>'
            f'<a href="#{escape(cam.id)}">{escape(cam.id)}</a></td>',
            f'<td class="l {escape(cam.status)}">{status}</td>',
        ]
        tds += [f"<td>{escape(cells[k])}</td>" for k, _ in COLUMNS[2:-1]]
        tds.append(f'<td class="l">{thumbs}</td>')
        body.append("<tr>" + "".join(tds) + "</tr>")
    return f'<div class="scroll"><table><tr>{head}</tr>{"".join(body)}</table></div>'


CAPTIONS = {
    "birdseye": "Bird's-eye view: LiDAR trajectories in grey (darker: the ones matched to this "
    "camera), the camera's localised trajectories in its colour; left with the "
    "start values at the reported pole position, right with the calibrated camera. "
    "The dashed outline is the field of view on the ground up to 80 m; the arrow "
    "is the heading.",
    "errors": "Ground error of every matched camera position against its LiDAR position, by "
    "distance from the camera (log scale; same scale for every camera). The dotted "
    "line is the error the fit predicts from its covariance.",
    "heading": "Algorithm 1: LiDAR vehicles that stood still near the camera and drove "
    "straight (its colour), the histogram of their headings and its mode (the "
    "start heading).",
    "association": "Association: each matched camera track (thin) and its LiDAR track (wide, "
    "same colour); right, the cost of every candidate pair, matched pairs "
    "circled.",
    "frame": "The camera's image with the estimated horizon (yellow) and a 10 m ground grid of "
    "the site frame projected through the calibrated camera (cyan).",
}


def _summary(view: SiteView) -> str:
    s = view.metrics.get("summary") or {}
    n = len(view.cameras)
    seconds = _num(view.metrics.get("seconds"), ".1f")
    cards = [
        ("cameras", str(n)),
        ("ok", str(s.get("ok", "—"))),
        ("degraded", str(s.get("degraded", "—"))),
        ("failed", str(s.get("failed", "—"))),
        ("method", view.method),
        ("sync time", f"{seconds} s"),
    ]
    after = [c.fit.get("after", {}).get("rmse_l_m") for c in view.cameras]
    after = [a for a in after if a is not None]
    if after:
        cards.append(("median RMSE after", f"{np.median(after):.2f} m"))
    html = "".join(f'<div class="card">{escape(k)}<b>{escape(v)}</b></div>' for k, v in cards)
    return f'<div class="summary">{html}</div>'


def render_html(
    view: SiteView,
    site_fig: str | None,
    figs: dict[str, dict[str, str]],
    fused: dict[str, str] | None = None,
) -> str:
    """The page; ``figs`` maps camera id -> {figure kind: relative PNG path}; ``fused``
    the fused tracks' figure (``birdseye``) and map page (``map``)."""
    lat0, lon0 = view.plane.lat0_deg, view.plane.lon0_deg
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>roadsync report: {escape(view.name)}</title><style>{CSS}</style></head><body>",
        f"<h1>{escape(view.name)}: synchronisation report</h1>",
        f"<p>roadsync {escape(__version__)}, written {now}. Site frame: metres east/north of "
        f"the mean camera position ({lat0:.7f}°, {lon0:.7f}°). Outputs: "
        f"{escape(str(view.out_dir))}"
        + (f"; site file: {escape(str(view.site_file))}" if view.site_file else "")
        + ".</p>",
        _summary(view),
        sensors_section(view.out_dir, view),  # radars and LiDARs (sensors.json), if any
        monitor_section(view.out_dir),  # roadsync monitor's outputs (DIR/monitor/), if any
    ]
    if view.notes:
        parts.append(
            '<ul class="notes">' + "".join(f"<li>{escape(n)}</li>" for n in view.notes) + "</ul>"
        )
    if site_fig:
        parts.append(
            f"<figure>{_img(site_fig, 'site overview')}<figcaption>The whole site, "
            "before and after: LiDAR trajectories (grey) and each camera's localised "
            "trajectories, positions, headings and fields of view.</figcaption></figure>"
        )
    if fused:
        parts.append(
            f"<h2>Fused tracks</h2><figure>{_img(fused['birdseye'], 'fused tracks')}"
            "<figcaption>Every camera's vehicles associated on the ground into one track "
            "per vehicle (roadsync fuse), one colour per vehicle. "
            f'<a href="{escape(fused["map"])}">Map page</a> (base map online, a plain grid '
            "offline).</figcaption></figure>"
        )
    parts += [
        "<h2>Cameras</h2>",
        _table(view, figs),
        "<p><small>± one standard deviation from the fit's covariance. Predicted error: "
        "RMS ground error of a localised vehicle at that distance.</small></p>",
    ]
    for cam in view.cameras:
        parts.append(
            f'<h2 id="{escape(cam.id)}"><span class="swatch" '
            f'style="background:{cam.colour}"></span>{escape(cam.id)} '
            f'<small class="{escape(cam.status)}">{escape(cam.status)}</small></h2>'
        )
        for kind, src in figs.get(cam.id, {}).items():
            parts.append(
                f"<figure>{_img(src, f'{cam.id} {kind}')}"
                f"<figcaption>{escape(CAPTIONS.get(kind, ''))}</figcaption></figure>"
            )
        if not figs.get(cam.id):
            parts.append("<p>No figures: nothing to draw for this camera.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)
