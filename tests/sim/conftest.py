"""Scenes shared by the sim tests: generated once per session (a few seconds each)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from roadsync.sim import (
    Scenario,
    highway,
    long_focus_highway,
    preset,
    real_tracker,
    simulate,
    sparse_long_focus,
    write_site,
)


@pytest.fixture(scope="session")
def default_scene() -> Scenario:
    return simulate(preset("default", 0))


@pytest.fixture(scope="session")
def default_site(default_scene: Scenario, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_site(default_scene, tmp_path_factory.mktemp("default"))


@pytest.fixture(scope="session")
def highway_scene() -> Scenario:
    return simulate(replace(highway(0), duration_s=60.0))


@pytest.fixture(scope="session")
def long_focus_scene() -> Scenario:
    return simulate(replace(long_focus_highway(0), duration_s=60.0))


@pytest.fixture(scope="session")
def real_scene() -> Scenario:
    """The real-tracker preset, 60 s (every adversarial option on)."""
    return simulate(replace(real_tracker(0), duration_s=60.0))


@pytest.fixture(scope="session")
def real_site(real_scene: Scenario, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_site(real_scene, tmp_path_factory.mktemp("real"))


@pytest.fixture(scope="session")
def sparse_scene() -> Scenario:
    """The sparse-long-focus preset, its whole 180 s."""
    return simulate(sparse_long_focus(0))
