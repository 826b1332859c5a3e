"""Shared helpers for the tests that drive the roadsync command."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from roadsync.cli import app


def flat(text: str) -> str:
    """Output without whitespace (rich folds long paths over lines)."""
    return "".join(text.split())


def output(res) -> str:  # type: ignore[no-untyped-def]
    """stdout and, where the runner keeps it apart, stderr."""
    out = res.output
    try:
        out += res.stderr
    except (ValueError, AttributeError):
        pass
    return out


def localize(cams: Path, camera: str, tracks: Path, out: Path):  # type: ignore[no-untyped-def]
    """`roadsync localize` run in-process."""
    return CliRunner().invoke(
        app,
        [
            "localize",
            "--cameras",
            str(cams),
            "--camera",
            camera,
            "--tracks",
            str(tracks),
            "--out",
            str(out),
        ],
    )
