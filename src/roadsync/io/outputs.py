"""An output folder (``roadsync sync --out DIR``) whose runs are published as one step.

Layout::

    DIR/.roadsync.lock          held (a POSIX lock) by the run that is writing DIR
    DIR/runs/<run id>/          complete runs, never changed once there
    DIR/runs/.staging-<run id>/ the run being built (removed by the next run if killed)
    DIR/current  -> runs/<id>   the published run, switched by one atomic rename
    DIR/previous -> runs/<id>   the run before it, kept until the next run is published
    DIR/rejected -> runs/<id>   a run that synchronised no camera (not published)
    DIR/cameras.json -> current/cameras.json     and so on for every output of a run
                                (metrics.json, diagnostics, report.html, report)

A run is built in its staging folder, renamed into ``runs/`` when complete, and published
by replacing the ``current`` link (``rename(2)`` of a new link over the old one): a
reader of ``DIR/cameras.json``, or a kill at any moment, sees the whole old run or the
whole new run, never a mix. (A reader who wants several files of one run opens them
through ``os.path.realpath(DIR/current)``.) A second run into the same folder is refused
while the first holds the lock; the lock is the kernel's, so a run that was killed holds
it no longer and its lock file is taken over. Whatever a killed run left (its staging
folder, a run it never published, temporary links) is removed by the next run. A folder
written by an older roadsync (plain files) is moved into ``runs/legacy`` by the first
run into it.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import secrets
import shutil
import socket
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from roadsync.errors import OutputError
from roadsync.io.atomic import write_error
from roadsync.io.cameras_json import write_json_atomic

__all__ = ["LAYOUT_NAMES", "OutputFolder", "is_managed"]

log = logging.getLogger(__name__)

LOCK = ".roadsync.lock"
RUNS = "runs"
CURRENT, PREVIOUS, REJECTED = "current", "previous", "rejected"
STAGING = ".staging-"
LEGACY = "legacy"
LAYOUT_NAMES = (LOCK, RUNS, CURRENT, PREVIOUS, REJECTED)
# what an older roadsync wrote straight into DIR, and of which kind
_LEGACY_OUTPUTS = {
    "cameras.json": "file",
    "metrics.json": "file",
    "report.html": "file",
    "diagnostics": "dir",
    "report": "dir",
}
_HELD: set[str] = set()  # output folders this process holds (POSIX locks are per process)


def is_managed(path: str | Path) -> bool:
    """Whether ``path`` is an output folder in this module's layout."""
    return (Path(path) / CURRENT).is_symlink()


def _run_id() -> str:
    now = datetime.now(UTC)
    return f"{now:%Y%m%dT%H%M%S}.{now:%f}Z-{os.getpid()}"


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _link(target: str, at: Path) -> None:
    """Point the symbolic link ``at`` to ``target`` in one atomic step."""
    tmp = at.parent / f".{at.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    os.symlink(target, tmp)
    try:
        os.replace(tmp, at)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


class OutputFolder:
    """``with OutputFolder(DIR) as out:`` holds DIR's lock; ``out.stage()`` gives a new
    staging folder, ``out.publish(stage)`` makes it the current run in one step."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        self._key = ""

    # ------------------------------------------------------------------ lock

    def __enter__(self) -> OutputFolder:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> None:
        """Take DIR's lock (creating DIR), or raise OutputError naming who holds it."""
        self._preflight()
        key = os.path.realpath(self.path)
        if key in _HELD:  # before opening: closing any descriptor of it drops our lock
            raise OutputError(f"this process is already writing into {self.path}")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path / LOCK, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise OutputError(
                f"cannot use the output folder {self.path} ({exc.strerror})"
            ) from None
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _holder(fd)
            os.close(fd)
            if exc.errno not in (errno.EACCES, errno.EAGAIN):
                raise OutputError(f"cannot lock {self.path / LOCK} ({exc.strerror})") from None
            raise OutputError(
                f"another roadsync run ({holder}) is writing into {self.path}: wait for it "
                f"to finish, or choose another --out (nothing was changed)"
            ) from None
        previous = _holder(fd)
        if previous != "pid unknown":
            log.info(
                "%s: took over the lock of a run that no longer runs (%s)", self.path, previous
            )
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since": datetime.now(UTC).isoformat(timespec="seconds"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        self._fd, self._key = fd, key
        _HELD.add(key)
        self._clean()
        self._migrate_legacy()

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.ftruncate(self._fd, 0)
        os.close(self._fd)  # closing the file releases the POSIX lock
        _HELD.discard(self._key)
        self._fd = None

    def _preflight(self) -> None:
        """Refuse, before anything is written, a folder whose output names are taken."""
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"the output folder {self.path} is a file")
        for name, kind in _LEGACY_OUTPUTS.items():
            p = self.path / name
            if p.is_symlink() or not p.exists():
                continue
            if (kind == "file") != p.is_file():
                what = "a folder" if p.is_dir() else "not a regular file"
                raise OutputError(
                    f"{p} is {what}, where roadsync writes its {name}: move it away "
                    "(nothing was changed)"
                )
        for name in (CURRENT, PREVIOUS, REJECTED, RUNS):
            p = self.path / name
            if name != RUNS and p.exists() and not p.is_symlink():
                raise OutputError(
                    f"{p} is not roadsync's link to a run: move it away (nothing was changed)"
                )

    # ------------------------------------------------------------------ runs

    @property
    def runs(self) -> Path:
        return self.path / RUNS

    def _target(self, name: str) -> Path | None:
        link = self.path / name
        if not link.is_symlink():
            return None
        run = self.path / os.readlink(link)
        return run if run.is_dir() else None

    def current_run(self) -> Path | None:
        """The published run's folder, or None."""
        return self._target(CURRENT)

    def _need_lock(self) -> None:
        if self._fd is None:
            raise RuntimeError("OutputFolder used without its lock (use it in a with block)")

    def stage(self) -> Path:
        """A new, empty staging folder for a run."""
        self._need_lock()
        stage = self.runs / f"{STAGING}{_run_id()}"
        try:
            stage.mkdir(parents=True)
        except OSError as exc:
            raise write_error(exc, stage) from None
        return stage

    def discard(self, stage: Path) -> None:
        shutil.rmtree(stage, ignore_errors=True)

    def publish(self, stage: Path, *, make_current: bool = True) -> Path:
        """Move a complete staging folder into ``runs/`` and switch ``current`` to it
        (or, with ``make_current=False``, point ``rejected`` to it). Returns the run."""
        self._need_lock()
        run = self.runs / stage.name.removeprefix(STAGING)
        try:
            for f in stage.rglob("*"):
                if f.is_file():
                    _fsync(f)
            os.rename(stage, run)
            _fsync(self.runs)
            if make_current:
                self._switch(run)
            else:
                _link(f"{RUNS}/{run.name}", self.path / REJECTED)
            _fsync(self.path)
        except OSError as exc:
            raise write_error(exc, self.path / CURRENT) from None
        finally:
            if stage.exists():
                self.discard(stage)
        self._prune()
        return run

    def _switch(self, run: Path) -> None:
        names = sorted(p.name for p in run.iterdir() if not p.name.startswith("."))
        for name in names:  # links through `current`: valid once it points to the run
            link, target = self.path / name, f"{CURRENT}/{name}"
            if link.is_symlink() and os.readlink(link) == target:
                continue
            if link.exists() and not link.is_symlink():
                raise OutputError(f"{link} is in the way of the run's {name}: move it away")
            _link(target, link)
        old = self.current_run()
        if old is not None:
            _link(f"{RUNS}/{old.name}", self.path / PREVIOUS)
        _link(f"{RUNS}/{run.name}", self.path / CURRENT)  # the atomic step
        for link in self.path.iterdir():  # outputs the new run does not have
            if link.is_symlink() and os.readlink(link).startswith(f"{CURRENT}/"):
                if link.name not in names:
                    link.unlink()
        rejected = self.path / REJECTED
        if rejected.is_symlink():  # superseded by a published run
            rejected.unlink()

    def rebuild(self, build: Callable[[Path], Any], keep: Callable[[str], bool]) -> Path:
        """Publish a new run made of the current run's entries that ``keep(name)`` and
        whatever ``build(stage)`` adds (``roadsync report`` on a published folder)."""
        current = self.current_run()
        if current is None:
            raise OutputError(f"{self.path} has no published run")
        stage = self.stage()
        try:
            for p in current.iterdir():
                if keep(p.name):
                    (shutil.copytree if p.is_dir() else shutil.copy2)(p, stage / p.name)
            _renumber(stage / "metrics.json", stage.name.removeprefix(STAGING), current.name)
            build(stage)
        except OSError as exc:
            self.discard(stage)
            raise write_error(exc, self.path) from None
        except BaseException:
            self.discard(stage)
            raise
        return self.publish(stage)

    # ------------------------------------------------------------------ housekeeping

    def _referenced(self) -> set[str]:
        return {run.name for name in (CURRENT, PREVIOUS, REJECTED) if (run := self._target(name))}

    def _prune(self) -> None:
        """Remove runs no link points to (older ones, and what killed runs left)."""
        if not self.runs.is_dir():
            return
        keep = self._referenced()
        for run in self.runs.iterdir():
            if run.name not in keep and not run.name.startswith(STAGING):
                shutil.rmtree(run, ignore_errors=True)

    def _clean(self) -> None:
        """What killed runs left: staging folders, temporary links, unpublished runs."""
        for stage in _glob(self.runs, f"{STAGING}*"):
            shutil.rmtree(stage, ignore_errors=True)
        for old in _glob(self.path, ".roadsync-*"):  # an older roadsync's staging folder
            if old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
        for tmp in _glob(self.path, ".*.tmp"):  # this module's temporary links
            if tmp.is_symlink():
                with contextlib.suppress(OSError):
                    tmp.unlink()
        self._prune()

    def _migrate_legacy(self) -> None:
        """Plain outputs of an older roadsync become the run ``runs/legacy``."""
        items = [
            n
            for n in _LEGACY_OUTPUTS
            if (self.path / n).exists() and not (self.path / n).is_symlink()
        ]
        if not items or self.current_run() is not None:
            return
        legacy = self.runs / LEGACY
        try:
            legacy.mkdir(parents=True, exist_ok=True)
            for name in items:
                os.rename(self.path / name, legacy / name)
            self._switch(legacy)
        except OSError as exc:
            raise write_error(exc, self.path) from None
        log.info("%s: the outputs of an older roadsync moved into %s", self.path, legacy)


def _renumber(metrics: Path, run_id: str, source: str) -> None:
    """A rebuilt run's metrics.json names its own run, and the run it was rebuilt from."""
    if not metrics.is_file():
        return
    try:
        data = json.loads(metrics.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    if isinstance(data, dict):
        data.update(run=run_id, previous_run=source, rebuilt_from=source)
        write_json_atomic(metrics, data)


def _glob(folder: Path, pattern: str) -> Iterator[Path]:
    try:
        return iter(list(folder.glob(pattern)))
    except OSError:
        return iter(())


def _holder(fd: int) -> str:
    """Who wrote the lock file: 'pid N on HOST since T', or 'pid unknown'."""
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
        return f"pid {int(info['pid'])} on {info['host']} since {info['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "pid unknown"
