"""File names derived from camera ids (ids are free text in the site file)."""

from __future__ import annotations

import hashlib

__all__ = ["file_stem"]

_MAX = 80


def file_stem(camera_id: str) -> str:
    """A name safe to use as one path component for ``camera_id``: letters, digits, ``-``,
    ``_`` and ``.`` kept (no leading dot), others replaced by ``_``, at most 80 characters;
    a short hash of the id is appended whenever anything was changed, so that distinct ids
    keep distinct files."""
    kept = "".join(
        ch if (ch.isascii() and ch.isalnum()) or ch in "-_." else "_" for ch in camera_id
    )
    kept = kept.lstrip(".")[:_MAX]
    if kept == camera_id and kept:
        return kept
    digest = hashlib.sha1(camera_id.encode("utf-8")).hexdigest()[:8]
    return f"{kept}-{digest}" if kept else f"camera-{digest}"
