"""The real TUMTraf-I site (real vehicles, real camera geometry) with no ``initial:``
values at all: Algorithm 1's heading is 100 and 140 degrees off on its two cameras, so a
search that trusts it fails both; searching every heading when that solve is not
clearly good finds them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from roadsync.geometry.geodesy import wrap_deg
from roadsync.io.site import load_site
from roadsync.sync import SyncConfig, sync_site

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real" / "tumtraf-s110-1653330"
pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason="shared/data/real is absent")


@pytest.fixture(scope="module")
def bare(tmp_path_factory: pytest.TempPathFactory) -> Path:
    site = yaml.safe_load((REAL / "site" / "site.yaml").read_text())
    for ref in site["reference"]:
        ref["tracks"] = str(REAL / "site" / ref["tracks"])
    for cam in site["cameras"]:
        cam["tracks"] = str(REAL / "site" / cam["tracks"])
        cam.pop("initial", None)
    out = tmp_path_factory.mktemp("real") / "site.yaml"
    out.write_text(yaml.safe_dump(site, sort_keys=False))
    return out


def _truth() -> dict[str, Any]:
    return json.loads((REAL / "truth" / "truth.json").read_text())["cameras"]


def test_every_heading_is_searched_when_algorithm_1_misleads(bare: Path) -> None:
    res = sync_site(load_site(bare), SyncConfig(), jobs=1)
    truth = _truth()
    for cid, out in res.outcomes.items():
        assert out.status != "failed", (cid, out.fit.get("reasons"))
        search = out.fit["search"]
        names = [s["search"] for s in search["searches"]]
        assert names == ["whole", "every heading"]
        assert search["searches"][1].get("kept") and out.fit["heading_source"] == "search"
        # Algorithm 1's heading, far off, and the fitted one at the truth
        a1 = out.fit["heading_algorithm1_deg"]
        assert abs(float(wrap_deg(a1 - truth[cid]["heading_deg"]))) > 60
        assert abs(float(wrap_deg(out.camera.heading_deg - truth[cid]["heading_deg"]))) < 2.0
        assert abs(out.camera.pitch_deg - truth[cid]["pitch_deg"]) < 2.0
    assert res.outcomes["cam-south2"].status == "ok"


def test_without_the_fallback_algorithm_1_heading_fails_both(bare: Path) -> None:
    res = sync_site(load_site(bare), SyncConfig(narrow_search=False), jobs=1)
    for out in res.outcomes.values():
        assert out.status == "failed"
        assert [s["search"] for s in out.fit["search"]["searches"]] == ["whole"]
