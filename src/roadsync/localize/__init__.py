"""The localiser: tracked camera boxes -> vehicles on the map (a product of its own).

``footprint``: the closed form (box -> footprint centre), exact for real camera
geometry; ``motion``: headings of travel and bridging along a track; ``priors``: vehicle
sizes by class; ``size``: per-track size from a track's own boxes; ``vehicles``:
``track_footprints`` and ``localize_tracks``.
"""

from roadsync.localize.footprint import (
    BORDER_MARGIN_PX,
    bottom_centres,
    footprint_centres,
    remove_box_bias,
)
from roadsync.localize.motion import bridge_weak_rows, track_headings
from roadsync.localize.priors import (
    IDEAL_COLUMNS,
    PRIOR_COLUMNS,
    PRIOR_SD_COLUMNS,
    SIZE_PRIOR_SD,
    SIZE_PRIORS,
    size_prior,
    with_ideal_boxes,
    with_size_prior,
)
from roadsync.localize.vehicles import estimate_vehicles, localize_tracks, track_footprints

__all__ = [
    "BORDER_MARGIN_PX",
    "IDEAL_COLUMNS",
    "PRIOR_COLUMNS",
    "PRIOR_SD_COLUMNS",
    "SIZE_PRIORS",
    "SIZE_PRIOR_SD",
    "bottom_centres",
    "bridge_weak_rows",
    "estimate_vehicles",
    "footprint_centres",
    "localize_tracks",
    "remove_box_bias",
    "size_prior",
    "track_footprints",
    "track_headings",
    "with_ideal_boxes",
    "with_size_prior",
]
