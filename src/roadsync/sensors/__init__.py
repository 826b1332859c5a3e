"""Radars and LiDARs that are not georeferenced, put into the global frame.

Each sensor's pose in WGS84 (position and heading on the road plane) and its clock
offset are estimated from its tracks against the site's reference tracks: a coarse
search over heading and position, then trajectory-level association iterated with a
robust least-squares fit of the pose, a covariance, and a status with its reasons
(:func:`sync_sensor`). ``sensors.json`` (the contract's) is written by
:func:`write_sensors_json`.
"""

from roadsync.sensors.config import SensorConfig
from roadsync.sensors.model import SensorPose
from roadsync.sensors.pipeline import SensorOutcome, sync_sensor, sync_sensors, write_sensors_json

__all__ = [
    "SensorConfig",
    "SensorOutcome",
    "SensorPose",
    "sync_sensor",
    "sync_sensors",
    "write_sensors_json",
]
