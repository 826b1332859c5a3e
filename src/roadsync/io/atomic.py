"""Atomic file writes: a temporary file beside the target, then one rename.

A reader sees the old file or the new one, never half of one. The temporary file is
named ``.<name>.<pid>.<token>.tmp``; one left behind by a process that was killed is
removed by the next write to the same target (its process no longer runs). A write that
fails (disk full, folder not writable, the target a folder) raises
:class:`~roadsync.errors.OutputError` naming the target, never the temporary file.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import time
from collections.abc import Callable
from pathlib import Path

from roadsync.errors import OutputError

__all__ = ["atomic_write", "pid_alive", "remove_stale_temporaries", "write_error"]

_OLD_TEMP_S = 3600.0  # a temporary file of an older roadsync (no pid in its name)


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this machine."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, and belongs to someone else
        return True
    return True


def remove_stale_temporaries(target: Path) -> None:
    """Remove the temporary files of earlier writes to ``target`` whose process died."""
    try:
        candidates = list(target.parent.glob(f".{target.name}.*.tmp"))
    except OSError:
        return
    for tmp in candidates:
        middle = tmp.name[len(target.name) + 2 : -len(".tmp")].split(".")
        if len(middle) == 2 and middle[0].isdigit():
            stale = not pid_alive(int(middle[0]))
        else:  # mkstemp's random names, from before the pid was part of the name
            try:
                stale = time.time() - tmp.lstat().st_mtime > _OLD_TEMP_S
            except OSError:
                continue
        if stale:
            with contextlib.suppress(OSError):
                tmp.unlink()


def write_error(exc: OSError, target: Path, kept: str = "nothing of it was changed") -> OutputError:
    """An operating-system error of a write as an OutputError naming ``target``."""
    why = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        why += ": the disk is full"
    return OutputError(f"cannot write {target} ({why}); {kept}")


def atomic_write(path: str | Path, write: Callable[[Path], object], mode: int = 0o644) -> Path:
    """Write ``path`` through ``write(tmp)`` and a rename (``mode``: outputs are for
    others to read)."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"cannot write {p}: it is a folder")
    tmp = p.parent / f".{p.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(p)
        write(tmp)
        os.chmod(tmp, mode)
        os.replace(tmp, p)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise write_error(exc, p) from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return p
