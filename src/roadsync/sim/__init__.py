"""Scenario generation with known ground truth: signalised traffic, a LiDAR, cameras.

``simulate(config)`` builds a :class:`Scenario` in memory; ``write_site`` writes it as a
site folder in the data contract plus ``truth/``; ``simulate_to(out_dir, preset, seed)``
does both for a named preset (``PRESETS``). Clean presets (``class-free``: heavy
vehicles queued under the cameras, no class column), and ``real-tracker`` and
``sparse-long-focus``: scenes as a real detector, tracker and camera make them.
"""

from roadsync.sim.generate import Scenario, simulate
from roadsync.sim.presets import (
    PRESETS,
    class_free_intersection,
    clock_offset_intersection,
    default_intersection,
    highway,
    long_focus_highway,
    preset,
    real_tracker,
    rotated_intersection,
    sparse_long_focus,
)
from roadsync.sim.scenario import (
    CameraSpec,
    FarRoad,
    LidarSpec,
    ParkingSpec,
    ScenarioConfig,
    SignalPlan,
    TrackerSpec,
    VehicleClass,
)
from roadsync.sim.write import simulate_to, write_site

__all__ = [
    "PRESETS",
    "CameraSpec",
    "FarRoad",
    "LidarSpec",
    "ParkingSpec",
    "Scenario",
    "ScenarioConfig",
    "SignalPlan",
    "TrackerSpec",
    "VehicleClass",
    "class_free_intersection",
    "clock_offset_intersection",
    "default_intersection",
    "highway",
    "long_focus_highway",
    "preset",
    "real_tracker",
    "rotated_intersection",
    "simulate",
    "simulate_to",
    "sparse_long_focus",
    "write_site",
]
