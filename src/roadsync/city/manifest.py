"""The city manifest (``city.yaml``): a name and the site files of one run.

``load_city`` reads the manifest itself and refuses a bad one (the whole run needs it);
``load_sites`` then reads every site file on its own, so that a bad site file becomes that
site's failure with its reason and the other sites go on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from roadsync.errors import InputError, RoadsyncError, read_text_file
from roadsync.io.names import file_stem
from roadsync.io.site import Site, load_site

__all__ = ["City", "SiteLoad", "is_manifest", "load_city", "load_sites"]

MAX_MANIFEST_BYTES = 1_000_000


@dataclass(frozen=True)
class City:
    """A read manifest: ``sites`` are the site files' resolved paths, in manifest order."""

    name: str
    path: Path
    sites: tuple[Path, ...]


@dataclass(frozen=True)
class SiteLoad:
    """One manifest entry: its site (None when the file was refused) and why not."""

    index: int
    file: Path
    site: Site | None
    key: str  # city.json key and, for a site read, its output folder DIR/<key>/
    error: str | None = None


def _yaml_mapping(path: Path) -> dict[str, Any] | None:
    """The file's YAML mapping, or None when it is not a mapping (or not YAML)."""
    text = read_text_file(str(path), "manifest")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    return data if isinstance(data, dict) else None


def is_manifest(path: str | Path) -> bool:
    """Whether ``path`` is a city manifest (a YAML mapping with a ``sites:`` key) rather
    than a site file; False for anything that cannot be read (the site reader says why)."""
    p = Path(path)
    try:
        if not p.is_file() or p.stat().st_size > MAX_MANIFEST_BYTES:
            return False
        data = _yaml_mapping(p)
    except (OSError, RoadsyncError):
        return False
    return data is not None and "sites" in data


def load_city(path: str | Path) -> City:
    """Read and check a manifest: ``name`` (text) and ``sites`` (a non-empty list of site
    file paths, relative to the manifest's folder); any other key is refused."""
    p = Path(path)
    data = _yaml_mapping(p)
    if data is None:
        raise InputError("expected a YAML mapping with 'name' and 'sites'", file=str(p))
    unknown = sorted(str(k) for k in data if k not in ("name", "sites"))
    if unknown:
        raise InputError(f"unknown key {unknown[0]!r}", file=str(p), column=unknown[0])
    name = data.get("name", p.stem)
    if not isinstance(name, str) or not name.strip():
        raise InputError(f"expected a non-empty text, got {name!r}", file=str(p), column="name")
    sites = data.get("sites")
    if not isinstance(sites, list) or not sites:
        raise InputError(
            f"expected a non-empty list of site files, got {sites!r}", file=str(p), column="sites"
        )
    root = p.resolve().parent
    paths = []
    for k, entry in enumerate(sites):
        if not isinstance(entry, str) or not entry.strip():
            raise InputError(
                f"expected the path of a site file, got {entry!r}",
                file=str(p),
                column=f"sites[{k}]",
            )
        paths.append((root / entry).resolve())
    return City(name, p.resolve(), tuple(paths))


def load_sites(city: City, *, allow_outside_paths: bool = False) -> list[SiteLoad]:
    """Every site file of ``city``, each read on its own: a file that is refused, or a site
    whose name (its output folder) an earlier site already has, is kept with its reason."""
    out: list[SiteLoad] = []
    taken: dict[str, int] = {}
    for k, file in enumerate(city.sites):
        try:
            site = load_site(file, allow_outside_paths=allow_outside_paths)
        except RoadsyncError as exc:
            out.append(SiteLoad(k, file, None, f"sites[{k}]", str(exc)))
            continue
        folder = file_stem(site.name)
        if folder in taken:
            reason = (
                f"site name {site.name!r} (output folder {folder!r}) is already used by "
                f"sites[{taken[folder]}]"
            )
            out.append(SiteLoad(k, file, None, f"sites[{k}]", f"file {file}: {reason}"))
            continue
        taken[folder] = k
        out.append(SiteLoad(k, file, site, folder))
    return out
