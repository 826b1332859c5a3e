"""A simulated city: many generated sites, apart on a grid of geo origins, and a manifest.

``simulate_city(out_dir, sites=N)`` writes ``DIR/site-000/`` ... (each a site folder of
the built-in generator, ``write_site``: preset and seed vary from site to site) and
``DIR/city.yaml`` listing them. Sites stand ``spacing_deg`` apart in latitude and
longitude (about 2 km at the default), row by row.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path

import yaml

from roadsync.sim.generate import simulate
from roadsync.sim.presets import PRESETS, preset
from roadsync.sim.scenario import ScenarioConfig
from roadsync.sim.write import _atomic, write_site

__all__ = ["CITY_PRESETS", "simulate_city"]

# four-camera intersections whose cameras the method synchronises as on single sites
CITY_PRESETS = ("default", "rotated", "clock-offset", "real-tracker")


def _preset(kind: str, seed: int, tries: int = 5) -> ScenarioConfig:
    """The preset at ``seed``, or at the next of ``seed + 100000 i`` that it accepts (a
    preset may draw a lens it then refuses as not a lens, e.g. real-tracker at seed 19)."""
    for i in range(tries):
        try:
            return preset(kind, seed + 100_000 * i)
        except ValueError:
            if i == tries - 1:
                raise
    raise AssertionError("unreachable")


def simulate_city(
    out_dir: str | os.PathLike[str],
    sites: int = 4,
    seed: int = 0,
    *,
    duration_s: float | None = 30.0,
    presets: tuple[str, ...] = CITY_PRESETS,
    name: str = "city",
    origin_lat_deg: float = 30.2741,
    origin_lon_deg: float = 120.1551,
    spacing_deg: float = 0.02,
) -> Path:
    """Generate ``sites`` sites (preset ``presets[k % len]``, seed ``1000 * seed + k``,
    or a later one where the preset refuses that seed) and the manifest; returns the
    manifest's path."""
    if sites < 1:
        raise ValueError(f"sites: expected >= 1, got {sites}")
    unknown = [p for p in presets if p not in PRESETS]
    if not presets or unknown:
        raise ValueError(f"presets: expected names of {sorted(PRESETS)}, got {list(presets)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = math.ceil(math.sqrt(sites))
    files = []
    for k in range(sites):
        kind = presets[k % len(presets)]
        config = replace(
            _preset(kind, 1000 * seed + k),
            name=f"{name}-{k:03d}-{kind}",
            origin_lat_deg=origin_lat_deg + spacing_deg * (k // cols),
            origin_lon_deg=origin_lon_deg + spacing_deg * (k % cols),
        )
        if duration_s is not None:
            config = replace(config, duration_s=duration_s)
        folder = f"site-{k:03d}"
        write_site(simulate(config), out / folder)
        files.append(f"{folder}/site.yaml")
    manifest = out / "city.yaml"
    text = yaml.safe_dump({"name": name, "sites": files}, sort_keys=False)
    _atomic(manifest, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return manifest
