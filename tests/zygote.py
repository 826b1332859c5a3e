"""Fork `roadsync` commands from one process that has imported everything once.

The fault-injection tests kill many runs of `roadsync sync`; starting a fresh Python
for each would spend most of the test in imports. Each child here is a complete
`roadsync` process from the moment it forks: it parses its arguments, runs the command
and exits with its exit code, or is killed. Protocol (one JSON object a line):
``{"cmd": "start", "args": [...], "log": PATH, "fsize": BYTES|null}`` -> ``{"pid": N}``;
``{"cmd": "wait", "pid": N}`` -> ``{"status": WAIT_STATUS}``.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import traceback

import matplotlib

matplotlib.use("Agg")

import roadsync.report.build
import roadsync.report.figures
import roadsync.report.html
import roadsync.sync.paper_method
import roadsync.sync.roadsync_method  # noqa: F401
from roadsync.cli import app


def _child(args: list[str], log: str, fsize: int | None) -> None:
    code = 1
    try:
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        if fsize:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
        try:
            app(args, prog_name="roadsync")
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    except BaseException:
        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def main() -> None:
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        msg = json.loads(line)
        if msg["cmd"] == "start":
            pid = os.fork()
            if pid == 0:
                _child(msg["args"], msg["log"], msg.get("fsize"))
            print(json.dumps({"pid": pid}), flush=True)
        else:
            _, status = os.waitpid(msg["pid"], 0)
            print(json.dumps({"status": status}), flush=True)


if __name__ == "__main__":
    main()
