"""The data contract (shared/spec/data-format.md): readers, writers and validation."""

from roadsync.io.cameras_json import (
    CalibratedCamera,
    read_cameras_json,
    write_cameras_json,
    write_json_atomic,
)
from roadsync.io.site import CameraEntry, InitialValues, ReferenceEntry, Site, load_site
from roadsync.io.tracks import read_camera_tracks, read_reference_tracks

__all__ = [
    "CalibratedCamera",
    "CameraEntry",
    "InitialValues",
    "ReferenceEntry",
    "Site",
    "load_site",
    "read_camera_tracks",
    "read_cameras_json",
    "read_reference_tracks",
    "write_cameras_json",
    "write_json_atomic",
]
