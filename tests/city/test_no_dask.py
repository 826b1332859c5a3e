"""Dask is the optional extra of the city runner only: `import roadsync`, the single-site
commands and the demo's code never import it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

CHECK = """
import sys
from typer.testing import CliRunner
from roadsync.cli import app
import roadsync, roadsync.city, roadsync.demo
r = CliRunner()
res = r.invoke(app, ["simulate", "--out", sys.argv[1] + "/s", "--duration", "10"])
assert res.exit_code == 0, res.output
res = r.invoke(app, ["sync", sys.argv[1] + "/s/site.yaml", "--out", sys.argv[1] + "/o",
                     "--jobs", "1", "--no-report"])
assert res.exit_code in (0, 4), res.output
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("dask", "distributed"))
assert not bad, bad
print("clean")
"""


def test_single_site_commands_do_not_import_dask(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-c", CHECK, str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0 and "clean" in res.stdout, res.stdout + res.stderr
