"""The one small exception hierarchy of roadsync.

Every refusal of user input is a :class:`RoadsyncError`; data-contract violations are
:class:`InputError` and carry the file, row and column so that a user can act on them.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CameraFitError", "InputError", "RoadsyncError", "read_text_file"]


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


class CameraFitError(RoadsyncError):
    """One camera could not be synchronised; the others go on."""


def read_text_file(path: str, what: str) -> str:
    """The UTF-8 text of a file, or an InputError naming it (unreadable, not UTF-8)."""
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"the {what} is not UTF-8 text (byte {exc.start}: {exc.reason})", file=str(path)
        ) from None
    except OSError as exc:
        raise InputError(f"cannot read the {what} ({exc.strerror})", file=str(path)) from None
