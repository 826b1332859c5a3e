"""The one small exception hierarchy of roadsync.

Every refusal of user input is a :class:`RoadsyncError`; data-contract violations are
:class:`InputError` and carry the file, row and column so that a user can act on them;
an output folder that cannot be written (or that another run is writing) is an
:class:`OutputError`.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

__all__ = [
    "CameraFitError",
    "InputError",
    "OutputError",
    "RoadsyncError",
    "check_input_file",
    "read_text_file",
]


class RoadsyncError(Exception):
    """Base class of every error roadsync raises on purpose."""


class InputError(RoadsyncError, ValueError):
    """A file or argument that breaks the data contract.

    ``file``, ``row`` (1-based data row, header excluded; ``None`` when the whole file is
    at fault) and ``column`` are kept as attributes and written into the message.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        self.file = file
        self.row = row
        self.column = column
        self.reason = message
        where = []
        if file is not None:
            where.append(f"file {file}")
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


class OutputError(RoadsyncError):
    """The output folder cannot be used: not writable, full, or locked by another run.
    Nothing of the previous run has been changed."""


class CameraFitError(RoadsyncError):
    """One camera could not be synchronised; the others go on."""


def check_input_file(path: str | Path, what: str = "file") -> None:
    """Refuse, naming ``path``, anything but an existing readable regular file: a missing
    file, a broken symbolic link (naming its target), a symbolic-link loop, a folder, a
    FIFO or device (reading one could block for ever), a file that cannot be read."""
    p = str(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise InputError(f"the {what} is a symbolic link loop", file=p) from None
        if exc.errno in (errno.ENOENT, errno.ENOTDIR):
            if os.path.islink(p):
                raise InputError(
                    f"the {what} is a broken symbolic link (to {os.readlink(p)})", file=p
                ) from None
            raise InputError(f"the {what} does not exist", file=p) from None
        raise InputError(f"cannot read the {what} ({exc.strerror})", file=p) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"the {what} is a folder, not a file", file=p)
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"the {what} is not a regular file (a pipe or a device?)", file=p)
    if not os.access(p, os.R_OK):
        raise InputError(f"cannot read the {what} (permission denied)", file=p)


def read_text_file(path: str, what: str) -> str:
    """The UTF-8 text of a file, or an InputError naming it (missing, unreadable, not
    UTF-8)."""
    check_input_file(path, what)
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"the {what} is not UTF-8 text (byte {exc.start}: {exc.reason})", file=str(path)
        ) from None
    except OSError as exc:
        raise InputError(f"cannot read the {what} ({exc.strerror})", file=str(path)) from None
