"""The data contract (shared/spec/data-format.md): readers, writers and validation, the
output folder whose runs are published in one step (``outputs``), and ``localize`` as a
stream of chunks (``stream``)."""

from roadsync.io.cameras_json import (
    CalibratedCamera,
    CamerasFile,
    read_cameras_file,
    read_cameras_json,
    write_cameras_json,
    write_json_atomic,
)
from roadsync.io.outputs import OutputFolder
from roadsync.io.site import CameraEntry, InitialValues, ReferenceEntry, Site, load_site
from roadsync.io.stream import StreamSummary, localize_stream, read_camera_chunks
from roadsync.io.tracks import (
    CameraTracks,
    read_camera_track_file,
    read_camera_tracks,
    read_reference_tracks,
)

__all__ = [
    "CalibratedCamera",
    "CameraEntry",
    "CameraTracks",
    "CamerasFile",
    "InitialValues",
    "OutputFolder",
    "ReferenceEntry",
    "Site",
    "StreamSummary",
    "load_site",
    "localize_stream",
    "read_camera_chunks",
    "read_camera_track_file",
    "read_camera_tracks",
    "read_cameras_file",
    "read_cameras_json",
    "read_reference_tracks",
    "write_cameras_json",
    "write_json_atomic",
]
