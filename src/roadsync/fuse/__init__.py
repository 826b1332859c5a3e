"""Fusion of all cameras' localised vehicles into one set of vehicle tracks.

``associate``: track-to-track association across cameras on the ground; ``fuse``:
inverse-variance fusion per time step; ``sources``: the inputs (raw or localised camera
tracks, the reference); ``pipeline``: ``fuse_folder`` / ``fuse_rows``; ``write``:
GeoParquet and GeoJSON; ``metrics``: MOTA, IDF1 and position RMSE against a generated
scene's truth (motmetrics, extra ``[fuse]``); ``map``: the map page (folium, extra
``[fuse]``).
"""

from roadsync.fuse.associate import AssociationConfig, Tracklets, associate, make_tracklets
from roadsync.fuse.fuse import FUSED_COLUMNS, fuse_tracklets
from roadsync.fuse.pipeline import FusionResult, fuse_folder, fuse_rows

__all__ = [
    "FUSED_COLUMNS",
    "AssociationConfig",
    "FusionResult",
    "Tracklets",
    "associate",
    "fuse_folder",
    "fuse_rows",
    "fuse_tracklets",
    "make_tracklets",
]
