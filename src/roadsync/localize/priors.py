"""Vehicle size priors by class, and the columns the localiser keeps on its tracks.

The length, width and height of typical vehicles per class and how much vehicles of a
class differ (standard deviations), for the closed form (``footprint``) and the weighing
of the two depths of a box cut at the bottom; unknown classes are taken as cars.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from roadsync.geometry.camera import PinholeCamera, ideal_boxes

__all__ = [
    "DEFAULT_SIZE_SD",
    "IDEAL_COLUMNS",
    "PRIOR_COLUMNS",
    "PRIOR_SD_COLUMNS",
    "SIZE_PRIORS",
    "SIZE_PRIOR_SD",
    "size_prior",
    "with_ideal_boxes",
    "with_size_prior",
]

FloatArray = NDArray[np.float64]

# length, width, height in metres of typical vehicles per class
SIZE_PRIORS: dict[str, tuple[float, float, float]] = {
    "car": (4.6, 1.85, 1.55),
    "bus": (12.0, 2.55, 3.2),
    "truck": (9.0, 2.5, 3.3),
    "motorcycle": (2.1, 0.8, 1.4),
    "bicycle": (1.8, 0.6, 1.5),
    "van": (5.5, 2.05, 2.2),
    "trailer": (10.0, 2.55, 3.6),  # a semi-trailer labelled apart from its tractor
}

# how much vehicles of a class differ in length, width and height (standard deviations,
# metres): widths are held to a narrow band (lanes, legal limits), heights and the lengths
# of trucks and buses are not
SIZE_PRIOR_SD: dict[str, tuple[float, float, float]] = {
    "car": (0.4, 0.1, 0.15),
    "bus": (1.5, 0.05, 0.15),
    "truck": (2.0, 0.08, 0.4),
    "motorcycle": (0.2, 0.1, 0.1),
    "bicycle": (0.15, 0.1, 0.1),
    "van": (0.5, 0.1, 0.2),
    "trailer": (3.0, 0.1, 0.4),
}

DEFAULT_SIZE_SD = (0.1, 0.05, 0.1)  # relative, where nothing better is known

PRIOR_COLUMNS = ("prior_length_m", "prior_width_m", "prior_height_m")

PRIOR_SD_COLUMNS = ("prior_length_sd_m", "prior_width_sd_m", "prior_height_sd_m")

IDEAL_COLUMNS = ("ideal_x1", "ideal_y1", "ideal_x2", "ideal_y2")


def with_ideal_boxes(cam: PinholeCamera, tracks: pd.DataFrame) -> pd.DataFrame:
    """The tracks with their boxes in ideal pixels (the camera's lens distortion taken
    out) as columns, for callers that localise the same rows many times; a no-op for a
    camera without distortion."""
    if not cam.dist:
        return tracks
    ideal = ideal_boxes(cam, tracks[["x1", "y1", "x2", "y2"]].to_numpy(float))
    return tracks.assign(**{c: ideal[:, k] for k, c in enumerate(IDEAL_COLUMNS)})


def with_size_prior(tracks: pd.DataFrame) -> pd.DataFrame:
    """The tracks with the class size prior and its spread as columns (computed once,
    reused)."""
    if all(c in tracks.columns for c in (*PRIOR_COLUMNS, *PRIOR_SD_COLUMNS)):
        return tracks
    classes = tracks["class"].to_numpy() if "class" in tracks.columns else None
    size = size_prior(classes, len(tracks))
    spread = size_prior(classes, len(tracks), SIZE_PRIOR_SD)
    return tracks.assign(
        **dict(zip(PRIOR_COLUMNS, size, strict=True)),
        **dict(zip(PRIOR_SD_COLUMNS, spread, strict=True)),
    )


def size_prior(
    classes: ArrayLike | None, n: int, table: dict[str, tuple[float, float, float]] | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Length, width, height arrays from class names (unknown classes: car), from
    ``table`` (default ``SIZE_PRIORS``; ``SIZE_PRIOR_SD`` gives their spreads)."""
    table = SIZE_PRIORS if table is None else table
    car = table["car"]
    if classes is None:
        return np.full(n, car[0]), np.full(n, car[1]), np.full(n, car[2])
    # factorize (hashing) rather than np.unique (sorting object strings): the same
    # table, a fraction of the time on millions of rows; a missing class is a car
    names_in = pd.Series(np.asarray(classes, dtype=object)).fillna("").astype(str)
    inv, names = pd.factorize(names_in)
    per_name = np.array([table.get(str(name).lower(), car) for name in names], dtype=float)
    rows = per_name.reshape(-1, 3)[inv.reshape(-1)]
    return rows[:, 0].copy(), rows[:, 1].copy(), rows[:, 2].copy()
