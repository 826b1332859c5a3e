"""Wall time of ``roadsync demo`` (simulate, both methods, both reports) and its figures.

python benchmarks/bench_demo.py
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import write_result


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "demo"
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "roadsync", "demo", "--out", str(out)],
            check=True,
            capture_output=True,
        )
        wall = time.perf_counter() - t0
        demo = json.loads((out / "demo.json").read_text())
    rows = {}
    for method, res in demo["methods"].items():
        rows[method] = {
            "seconds": res["seconds"],
            "cameras": {
                cid: {
                    "status": f["status"],
                    "before": f["before"],
                    "after": f["after"],
                    "truth_rmse_m": res["truth"][cid].get("truth_rmse_m"),
                    "oracle_rmse_m": res["truth"][cid].get("oracle_rmse_m"),
                    "association": res["truth"][cid].get("association"),
                }
                for cid, f in res["fit"].items()
            },
        }
    result = {"wall_s": wall, "simulate_s": demo["simulate_s"], "methods": rows}
    print(f"demo: {wall:.1f} s")
    print(f"wrote {write_result('demo', result)}")


if __name__ == "__main__":
    main()
