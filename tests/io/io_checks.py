"""Shared assertion for the I/O tests: an InputError names the file, row and column."""

from __future__ import annotations

from pathlib import Path

import pytest

from roadsync.errors import InputError


def assert_names_place(
    exc: pytest.ExceptionInfo[InputError], path: Path, row: int | None, column: str | None
) -> None:
    """The error's attributes and its message name the file, the row and the column."""
    err = exc.value
    assert err.file == str(path)
    assert err.row == row
    assert err.column == column
    msg = str(err)
    assert str(path) in msg
    if row is not None:
        assert f"row {row}" in msg
    if column is not None:
        assert repr(column) in msg
