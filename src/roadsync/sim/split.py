"""Split a generated site folder in time: fit on an early window, evaluate on a later one."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import yaml

__all__ = ["truncate_site"]


def truncate_site(site_dir: str | Path, out_dir: str | Path, t_end_s: float) -> Path:
    """Copy a site folder keeping only rows with timestamp < ``t_end_s`` (each file's own
    clock); ``truth/`` is copied whole. Returns the new site file."""
    src, dst = Path(site_dir), Path(out_dir)
    dst.mkdir(parents=True, exist_ok=True)
    site = yaml.safe_load((src / "site.yaml").read_text())
    files = [r["tracks"] for r in site["reference"]] + [
        c["tracks"] for c in site["cameras"] if c.get("tracks")
    ]
    for name in files:
        df = pd.read_csv(src / name, dtype={"track_id": str, "class": str})
        df[df["timestamp"] < t_end_s].to_csv(dst / name, index=False)
    shutil.copy(src / "site.yaml", dst / "site.yaml")
    if (src / "truth").is_dir():
        shutil.copytree(src / "truth", dst / "truth", dirs_exist_ok=True)
    return dst / "site.yaml"
