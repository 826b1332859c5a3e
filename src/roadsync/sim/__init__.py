"""Scenario generation with known ground truth: signalised traffic, a LiDAR, cameras.

``simulate(config)`` builds a :class:`Scenario` in memory; ``write_site`` writes it as a
site folder in the data contract plus ``truth/``; ``simulate_to(out_dir, preset, seed)``
does both for a named preset (``PRESETS``).
"""

from roadsync.sim.generate import Scenario, simulate
from roadsync.sim.scenario import (
    PRESETS,
    CameraSpec,
    LidarSpec,
    ScenarioConfig,
    SignalPlan,
    VehicleClass,
    clock_offset_intersection,
    default_intersection,
    highway,
    long_focus_highway,
    preset,
    rotated_intersection,
)
from roadsync.sim.write import simulate_to, write_site

__all__ = [
    "PRESETS",
    "CameraSpec",
    "LidarSpec",
    "Scenario",
    "ScenarioConfig",
    "SignalPlan",
    "VehicleClass",
    "clock_offset_intersection",
    "default_intersection",
    "highway",
    "long_focus_highway",
    "preset",
    "rotated_intersection",
    "simulate",
    "simulate_to",
    "write_site",
]
