"""Many sites in one run: a city manifest (``city.yaml``), synchronised on Dask.

``sync_city(manifest, out_dir)`` runs one Dask task per camera (a LocalCluster of worker
processes, or an existing scheduler), publishes each site into ``DIR/<site>/`` as a
single-site run does and writes ``DIR/city.json``; per-camera results are cached by a
hash of their inputs and settings. Dask is the optional extra ``roadsync[city]`` and is
imported only when a cluster is opened: importing this package does not import it.
"""

from roadsync.city.manifest import City, SiteLoad, is_manifest, load_city, load_sites
from roadsync.city.runner import CityRun, SiteRun, sync_city

__all__ = [
    "City",
    "CityRun",
    "SiteLoad",
    "SiteRun",
    "is_manifest",
    "load_city",
    "load_sites",
    "sync_city",
]
