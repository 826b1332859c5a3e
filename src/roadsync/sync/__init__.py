"""The pipeline steps of the method, one module per step, each a plain function."""

from roadsync.localize import localize_tracks
from roadsync.sync.config import Bounds, SyncConfig
from roadsync.sync.pipeline import SiteSync, sync_site, write_outputs

__all__ = ["Bounds", "SiteSync", "SyncConfig", "localize_tracks", "sync_site", "write_outputs"]
