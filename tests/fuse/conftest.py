"""One short generated scene (30 s, default intersection), synchronised once per session."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(scene folder with truth/, sync output folder)."""
    from roadsync.io.site import load_site
    from roadsync.sim import simulate_to
    from roadsync.sync import SyncConfig, sync_site, write_outputs

    root = tmp_path_factory.mktemp("fuse")
    site_file = simulate_to(root / "scene", preset="default", seed=1, duration_s=30.0)
    out = root / "out"
    write_outputs(sync_site(load_site(site_file), SyncConfig(method="roadsync"), jobs=1), out)
    return site_file.parent, out
