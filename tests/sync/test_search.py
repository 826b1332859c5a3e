"""The coarse search's scores: all grid points in one pass equal camera by camera."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from roadsync.geometry.geodesy import TangentPlane
from roadsync.io.site import load_site
from roadsync.io.tracks import read_camera_tracks
from roadsync.sim import simulate_to
from roadsync.sync.config import SyncConfig
from roadsync.sync.pipeline import load_reference
from roadsync.sync.prepare import reference_local
from roadsync.sync.sampling import sample_in_time
from roadsync.sync.search import _Scorer, search_rows


def test_scores_in_one_pass_equal_the_scores_camera_by_camera(tmp_path: Path) -> None:
    site = load_site(simulate_to(tmp_path, preset="default", seed=1, duration_s=30.0))
    entry = site.cameras[0]
    ref = reference_local(
        load_reference(site), entry.lat, entry.lon, TangentPlane(entry.lat, entry.lon)
    )
    rows = search_rows(
        sample_in_time(read_camera_tracks(site.path(entry.tracks)), 2.0, max_per_track=8),
        entry.height,
    )
    cfg = SyncConfig()
    sc = _Scorer(entry, rows, ref, 8.0, cfg.range_scale_m, cfg.max_range_scale)
    rng = np.random.default_rng(0)
    cams = [
        sc.camera(
            float(rng.uniform(0, 360)),
            float(rng.uniform(2, 40)),
            float(rng.uniform(10, 70)),
            float(rng.uniform(4, 16)),
            0.0,
        )
        for _ in range(40)
    ]
    one = [sc.score(c) for c in cams]
    together = sc.scores(cams)
    assert np.allclose(together, one, rtol=1e-12, atol=0)
    assert len(set(np.round(one, 6))) > 20 and min(one) < 4.0  # the cameras differ
    # more cameras than one pass takes are scored in several
    import roadsync.sync.search as search

    small = search.BATCH_ROWS
    try:
        search.BATCH_ROWS = 3 * len(sc.boxes)
        assert np.allclose(sc.scores(cams), one, rtol=1e-12, atol=0)
    finally:
        search.BATCH_ROWS = small
