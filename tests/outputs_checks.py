"""Shared pieces of the output-folder tests: a small site, what a complete run is, and a
process that forks `roadsync` commands (so that many runs can be killed quickly)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

from roadsync.io.names import file_stem

OUTPUT_NAMES = ("cameras.json", "metrics.json", "diagnostics", "report.html", "report")
LAYOUT = {".roadsync.lock", "runs", "current", "previous", "rejected"}
ZYGOTE = Path(__file__).with_name("zygote.py")


def small_site(scene_dir: Path, dst: Path, cameras: tuple[str, ...], edit: Any = None) -> Path:
    """A copy of a generated scene's site with only ``cameras`` (``edit(site, dst)``
    may change it); returns the new site file."""
    dst.mkdir(parents=True, exist_ok=True)
    for f in scene_dir.iterdir():
        if f.is_file() and not (dst / f.name).exists():
            (dst / f.name).write_bytes(f.read_bytes())
    site = yaml.safe_load((scene_dir / "site.yaml").read_text())
    site["cameras"] = [c for c in site["cameras"] if c["id"] in cameras]
    if edit is not None:
        edit(site, dst)
    (dst / "site.yaml").write_text(yaml.safe_dump(site, sort_keys=False))
    return dst / "site.yaml"


def _digest(path: Path) -> str:
    return hashlib.sha1(path.read_bytes()).hexdigest()


def tree(root: Path, names: tuple[str, ...] = OUTPUT_NAMES) -> dict[str, str]:
    """{relative path: content digest} of the outputs under ``root`` as a reader sees
    them (following links)."""
    out = {}
    for name in names:
        p = root / name
        if p.is_file():
            out[name] = _digest(p)
        elif p.is_dir():
            for f in sorted(p.rglob("*")):
                if f.is_file():
                    out[str(f.relative_to(root))] = _digest(f)
    return out


def image_sources(page: Path) -> list[str]:
    return re.findall(r'<img[^>]*\ssrc="([^"]+)"', page.read_text(encoding="utf-8"))


def assert_complete_run(run: Path, report: bool = True) -> None:
    """Every output of one run is there and belongs to that run."""
    metrics = json.loads((run / "metrics.json").read_text())
    cams = json.loads((run / "cameras.json").read_text())
    assert metrics["run"] == run.name, (metrics["run"], run)
    assert set(cams["cameras"]) | set(cams.get("failed", {})) == set(metrics["cameras"])
    for cid in metrics["cameras"]:
        diag = json.loads((run / "diagnostics" / f"{file_stem(cid)}.json").read_text())
        assert diag["camera"] == cid
    assert len(list((run / "diagnostics").iterdir())) == len(metrics["cameras"])
    if report:
        srcs = image_sources(run / "report.html")
        assert srcs
        for src in srcs:
            assert (run / src).stat().st_size > 1000, src
        assert {f"report/{p.name}" for p in (run / "report").iterdir()} == set(srcs)


def published(out: Path, report: bool = True) -> tuple[str, dict[str, str]]:
    """(run id, what a reader sees) of an output folder, checking that what a reader
    sees through DIR/cameras.json etc. is exactly the one complete run DIR/current is."""
    current = out / "current"
    assert current.is_symlink(), sorted(p.name for p in out.iterdir())
    run = Path(os.path.realpath(current))
    assert run.parent == (out / "runs").resolve()
    assert_complete_run(run, report)
    seen = tree(out)
    assert seen == tree(run), "the top-level outputs are not those of DIR/current"
    extra = {p.name for p in out.iterdir()} - LAYOUT - set(OUTPUT_NAMES)
    assert not {x for x in extra if not x.endswith(".tmp")}, extra
    return run.name, seen


class Zygote:
    """A process that imported roadsync once and forks a child per command: `start`
    returns the child's pid at once, `wait` its wait status (the child's stdout and
    stderr go to ``log``; ``fsize`` limits the size of any file it writes)."""

    def __init__(self) -> None:
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
        self.proc = subprocess.Popen(
            [sys.executable, str(ZYGOTE)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert self._read() == {"ready": True}

    def _send(self, msg: dict[str, Any]) -> dict[str, Any]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(msg) + "\n")
        self.proc.stdin.flush()
        return self._read()

    def _read(self) -> dict[str, Any]:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        assert line, "the zygote died"
        return json.loads(line)

    def start(self, args: list[str], log: Path, fsize: int | None = None) -> int:
        return int(
            self._send({"cmd": "start", "args": args, "log": str(log), "fsize": fsize})["pid"]
        )

    def wait(self, pid: int) -> int:
        return int(self._send({"cmd": "wait", "pid": pid})["status"])

    def run(self, args: list[str], log: Path, fsize: int | None = None) -> int:
        """The exit code of a whole command."""
        return os.waitstatus_to_exitcode(self.wait(self.start(args, log, fsize)))

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=30)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
