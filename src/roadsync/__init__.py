"""roadsync: every roadside camera of a site in one global (WGS84) frame.

The public API is listed in ``__all__``; everything else is internal. Heavy parts (video,
calibration network, report) are imported from their own subpackages.
"""

from __future__ import annotations

__version__ = "0.1.0"

from roadsync.errors import CameraFitError, InputError, RoadsyncError
from roadsync.geometry.camera import PinholeCamera
from roadsync.io.cameras_json import (
    CalibratedCamera,
    read_cameras_json,
    write_cameras_json,
)
from roadsync.io.site import Site, load_site
from roadsync.io.tracks import read_camera_tracks, read_reference_tracks
from roadsync.localize import localize_tracks
from roadsync.sync.config import SyncConfig
from roadsync.sync.pipeline import SiteSync, sync_site, write_outputs

__all__ = [
    "CalibratedCamera",
    "CameraFitError",
    "InputError",
    "PinholeCamera",
    "RoadsyncError",
    "Site",
    "SiteSync",
    "SyncConfig",
    "__version__",
    "load_site",
    "localize_tracks",
    "read_camera_tracks",
    "read_cameras_json",
    "read_reference_tracks",
    "sync_site",
    "write_cameras_json",
    "write_outputs",
]
