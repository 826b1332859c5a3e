"""Shared helpers of the benchmarks: machine facts and result files."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict[str, Any]:
    try:
        model = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if "model name" in line
        )
    except (OSError, StopIteration):
        model = platform.processor()
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def coverage_p90(fit: dict[str, Any], e: dict[str, Any]) -> tuple[float, int]:
    """Share (and number) of the errors ``e`` (``truth_eval.localisation_errors``) within
    the fit's predicted 90 % bound at their distance (NaN, 0 without a bound or errors)."""
    import numpy as np

    unc = fit.get("uncertainty") or {}
    if not unc.get("distance_m") or e["n"] == 0:
        return float("nan"), 0
    bound = np.interp(e["distance_m"], unc["distance_m"], unc["p90_m"])
    inside = e["errors_m"] <= bound
    return float(np.mean(inside)), int(np.sum(inside))


def write_result(name: str, data: dict[str, Any]) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / f"{name}.json"
    payload = {
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "machine": machine(),
        **data,
    }
    out.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    return out
