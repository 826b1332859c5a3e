"""The city manifest: what is accepted and refused, sites read one by one, the simulator."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from roadsync.city import is_manifest, load_city, load_sites
from roadsync.errors import InputError
from roadsync.sim.city import simulate_city


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_manifest_is_told_from_a_site_file(city: Path) -> None:
    assert is_manifest(city)
    assert not is_manifest(city.parent / "site-000" / "site.yaml")
    assert not is_manifest(city.parent / "missing.yaml")


@pytest.mark.parametrize(
    ("text", "column"),
    [
        ("sites: []\n", "sites"),
        ("sites: a.yaml\n", "sites"),
        ("name: c\nsites: [a.yaml]\nroot: x\n", "root"),
        ("name: ''\nsites: [a.yaml]\n", "name"),
        ("sites: [3]\n", "sites[0]"),
    ],
)
def test_bad_manifest_is_refused_naming_the_key(tmp_path: Path, text: str, column: str) -> None:
    path = _write(tmp_path / "city.yaml", text)
    with pytest.raises(InputError) as err:
        load_city(path)
    assert err.value.column == column and err.value.file == str(path)


def test_not_a_mapping_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="YAML mapping"):
        load_city(_write(tmp_path / "city.yaml", "- a\n- b\n"))


def test_sites_are_read_one_by_one(city: Path) -> None:
    c = load_city(city)
    assert c.name == "city" and len(c.sites) == 3
    loads = load_sites(c)
    assert [s.site is not None for s in loads] == [True, True, False]
    assert loads[0].key == "city-000-default" and loads[2].key == "sites[2]"
    assert "broken" in (loads[2].error or "")


def test_a_site_name_used_twice_fails_the_second(tmp_path: Path, city: Path) -> None:
    first = city.parent / "site-000" / "site.yaml"
    path = _write(tmp_path / "c.yaml", yaml.safe_dump({"name": "d", "sites": [str(first)] * 2}))
    loads = load_sites(load_city(path))
    assert loads[0].site is not None and loads[1].site is None
    assert "already used by sites[0]" in (loads[1].error or "")


def test_simulated_city_sites_stand_apart(tmp_path: Path) -> None:
    manifest = simulate_city(tmp_path, sites=3, seed=1, duration_s=5.0, spacing_deg=0.05)
    c = load_city(manifest)
    sites = [s.site for s in load_sites(c)]
    assert all(s is not None for s in sites)
    lats = [s.cameras[0].lat for s in sites if s is not None]
    lons = [s.cameras[0].lon for s in sites if s is not None]
    assert len({s.name for s in sites if s is not None}) == 3
    assert abs(lons[1] - lons[0] - 0.05) < 0.01 and abs(lats[2] - lats[0] - 0.05) < 0.01
    with pytest.raises(ValueError, match="sites"):
        simulate_city(tmp_path / "x", sites=0)
