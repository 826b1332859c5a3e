"""Datasets as site folders of the data contract (``roadsync import tumtraf|dair-v2x``):
reference tracks from the 3D labels, camera tracks from 2D labels or projected 3D labels,
the dataset's calibration as the truth (``truth/cameras.json``)."""

from __future__ import annotations

__all__: list[str] = []
