"""Shared generated scenes: simulated and synchronised once per test session."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from roadsync.demo import run_demo


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The default intersection (seed 0), synchronised with both methods."""
    out = tmp_path_factory.mktemp("demo")
    summary = run_demo(out, seed=0, jobs=2, compare_paper=True)
    summary["out"] = Path(out)
    return summary
