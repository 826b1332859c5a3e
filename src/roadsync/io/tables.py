"""Atomic table writers (CSV, Parquet) for outputs."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from roadsync.io.atomic import atomic_write

__all__ = ["write_csv_atomic"]


def write_csv_atomic(df: pd.DataFrame, path: str | Path) -> Path:
    """Write a CSV (or Parquet for .parquet) through a temporary file and a rename; an
    error names ``path`` (see :mod:`roadsync.io.atomic`)."""
    p = Path(path)

    def write(tmp: Path) -> None:
        if p.suffix.lower() == ".parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)

    return atomic_write(p, write)
