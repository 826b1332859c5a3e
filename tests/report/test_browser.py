"""A real browser (headless Chromium) renders report.html into a non-blank screenshot."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

CHROMIUM = next(
    (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)),
    None,
)


@pytest.mark.skipif(
    CHROMIUM is None,
    reason="headless Chromium not installed "
    "(apt-get install -y chromium) - the browser rendering check is skipped",
)
def test_chromium_renders_the_report(report: Path, tmp_path: Path) -> None:
    from matplotlib.image import imread

    shot = tmp_path / "shot.png"
    assert CHROMIUM is not None
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--no-first-run",
        "--hide-scrollbars",
        f"--user-data-dir={tmp_path / 'profile'}",
        f"--screenshot={shot}",
        "--window-size=1400,2000",
        report.resolve().as_uri(),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert shot.is_file(), f"no screenshot; chromium said:\n{res.stderr[-2000:]}"
    img = imread(str(shot))[..., :3]
    assert img.shape[0] >= 1000 and img.shape[1] >= 1000
    not_white = (img < 0.9).any(axis=-1).mean()
    assert not_white > 0.05, f"the screenshot is (nearly) blank: {not_white:.1%} not white"
    assert img.std() > 0.05
    # the site figure is drawn: some pixels carry the cameras' colours (not only grey)
    sat = img.max(axis=-1) - img.min(axis=-1)
    assert (sat > 0.3).mean() > 0.002
