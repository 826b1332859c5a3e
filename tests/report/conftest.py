"""One short generated scene, synchronised once per session; cam-east gets an image."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from roadsync.geometry.camera import PinholeCamera
from roadsync.geometry.geodesy import TangentPlane


def _render_frame(site_dir: Path, cam_id: str, scale: int = 4) -> Path:
    """A frame of the true camera: sky above the true horizon, a 10 m checkerboard of the
    report's site frame (metres east/north of the mean reported camera position) below."""
    import json

    from matplotlib.image import imsave

    truth = json.loads((site_dir / "truth" / "truth.json").read_text())["cameras"][cam_id]
    site = yaml.safe_load((site_dir / "site.yaml").read_text())
    lat0 = float(np.mean([c["lat"] for c in site["cameras"]]))
    lon0 = float(np.mean([c["lon"] for c in site["cameras"]]))
    cam = PinholeCamera(
        truth["width"],
        truth["height"],
        truth["focal_px"],
        truth["heading_deg"],
        truth["pitch_deg"],
        truth["roll_deg"],
        truth["height_m"],
    )
    w, h = truth["width"] // scale, truth["height"] // scale
    u, v = np.meshgrid((np.arange(w) + 0.5) * scale, (np.arange(h) + 0.5) * scale)
    ground = cam.ground_from_pixel(np.stack([u, v], -1))
    lat, lon = TangentPlane(truth["lat"], truth["lon"]).geodetic(ground[..., 0], ground[..., 1])
    en = TangentPlane(lat0, lon0).enu(lat, lon)
    checker = (np.floor(en[..., 0] / 10.0) + np.floor(en[..., 1] / 10.0)) % 2
    img = np.empty((h, w, 3))
    img[...] = np.where(checker[..., None] > 0, 0.55, 0.35)
    sky = ~np.isfinite(ground[..., 0])
    img[sky] = (0.55, 0.7, 0.95)
    path = site_dir / f"{cam_id}.png"
    imsave(path, img)
    return path


@pytest.fixture(scope="session")
def synced(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(site.yaml, outputs folder) of a 30 s default scene, synchronised."""
    from roadsync.io.site import load_site
    from roadsync.sim import simulate_to
    from roadsync.sync import SyncConfig, sync_site, write_outputs

    root = tmp_path_factory.mktemp("report")
    site_file = simulate_to(root / "site", preset="default", seed=1, duration_s=30.0)
    image = _render_frame(site_file.parent, "cam-east")
    data = yaml.safe_load(site_file.read_text())
    for cam in data["cameras"]:
        if cam["id"] == "cam-east":
            cam["image"] = image.name
    site_file.write_text(yaml.safe_dump(data, sort_keys=False))
    result = sync_site(load_site(site_file), SyncConfig(), jobs=1)
    write_outputs(result, root / "out")
    return site_file, root / "out"


@pytest.fixture(scope="session")
def report(synced: tuple[Path, Path]) -> Path:
    """report.html of the synchronised scene, built with the site file."""
    from roadsync.report import build_report

    site_file, out = synced
    return build_report(out, site_file, progress=False)
