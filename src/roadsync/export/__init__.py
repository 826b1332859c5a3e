"""Exports of a synchronised site to the formats of the roadside ecosystem.

``roadsync export DIR --format openlabel|ros|dair-v2x|opencv-yaml|geojson --out PATH``
writes every camera (and every sensor of an optional ``sensors.json``) in one map frame
(``--frame enu``: a WGS84-anchored ENU frame, exact; ``--frame utm``: the origin's UTM
zone through pyproj), reads the export back and checks it against roadsync's cameras
(:mod:`roadsync.export.roundtrip`).
"""

from __future__ import annotations

from roadsync.export.command import FORMATS, export_site, read_export
from roadsync.export.frames import ExportSite, MapFrame, load_export_site

__all__ = ["FORMATS", "ExportSite", "MapFrame", "export_site", "load_export_site", "read_export"]
