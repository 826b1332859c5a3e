"""Pure numpy maths: camera models and geodesy. No I/O, no logging set-up, no plotting."""

from roadsync.geometry.camera import (
    PinholeCamera,
    focal_from_vfov,
    hfov_from_vfov,
    rotation_enu_to_cam,
    vfov_from_focal,
)
from roadsync.geometry.geodesy import (
    TangentPlane,
    bearing_distance_from_enu,
    enu_from_geodetic,
    geodetic_from_enu,
)

__all__ = [
    "PinholeCamera",
    "TangentPlane",
    "bearing_distance_from_enu",
    "enu_from_geodetic",
    "focal_from_vfov",
    "geodetic_from_enu",
    "hfov_from_vfov",
    "rotation_enu_to_cam",
    "vfov_from_focal",
]
