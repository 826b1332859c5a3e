"""A sensor's track rows and the reference, in the arrays the search and the fit use."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.geodesy import TangentPlane
from roadsync.sensors.config import SensorConfig
from roadsync.sensors.model import measured_point, sensor_xy

__all__ = [
    "SensorData",
    "apparent",
    "apparent_table",
    "reference_enu",
    "sensor_data",
    "thinned",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorData:
    """Parallel arrays of a sensor's rows: sensor-clock time, track id, sensor-frame
    point, range, the expected noise along and across the line of sight (1 sigma, the
    reference's included), and the range rate (NaN where not reported)."""

    kind: str
    t_s: FloatArray
    track_id: NDArray[np.str_]
    xy: FloatArray
    range_m: FloatArray
    sigma_along_m: FloatArray
    sigma_across_m: FloatArray
    radial_mps: FloatArray

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name in ("track_id", "xy", "range_m", "sigma_along_m", "sigma_across_m"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: expected {n} rows, got {len(getattr(self, name))}")

    @property
    def has_radial(self) -> bool:
        return bool(np.isfinite(self.radial_mps).any())

    def subset(self, rows: NDArray[np.int64]) -> SensorData:
        return SensorData(
            self.kind,
            self.t_s[rows],
            self.track_id[rows],
            self.xy[rows],
            self.range_m[rows],
            self.sigma_along_m[rows],
            self.sigma_across_m[rows],
            self.radial_mps[rows],
        )


def _noise(kind: str, r: FloatArray, cfg: SensorConfig) -> tuple[FloatArray, FloatArray]:
    if kind == "radar":
        along = cfg.radar_range_sigma_m + cfg.radar_range_sigma_per_100m * r / 100.0
        az = cfg.radar_azimuth_sigma_deg + cfg.radar_azimuth_sigma_per_100m * r / 100.0
        across = r * np.radians(az)
    else:
        along = cfg.lidar_sigma_m + cfg.lidar_sigma_per_100m * r / 100.0
        across = along
    ref = cfg.reference_sigma_m
    return np.hypot(along, ref), np.hypot(across, ref)


def sensor_data(tracks: pd.DataFrame, kind: str, cfg: SensorConfig) -> SensorData:
    """A validated track table (:mod:`roadsync.io.sensor_tracks`) as :class:`SensorData`."""
    xy = sensor_xy(tracks, kind)
    r = np.hypot(xy[:, 0], xy[:, 1])
    along, across = _noise(kind, r, cfg)
    radial = (
        tracks["radial_speed_mps"].to_numpy(float)
        if "radial_speed_mps" in tracks.columns
        else np.full(len(tracks), np.nan)
    )
    return SensorData(
        kind,
        tracks["timestamp"].to_numpy(float),
        tracks["track_id"].to_numpy().astype(str),
        xy,
        r,
        along,
        across,
        radial,
    )


def thinned(data: SensorData, rate_hz: float) -> SensorData:
    """At most ``rate_hz`` rows per second of each track (the first of each interval):
    neighbouring rows of a 20 Hz radar carry nearly the same information."""
    if len(data.t_s) == 0:
        return data
    slot = np.floor(data.t_s * rate_hz).astype(np.int64)
    keep = ~pd.DataFrame({"k": data.track_id, "s": slot}).duplicated().to_numpy()
    return data.subset(np.flatnonzero(keep))


def _size(ref: pd.DataFrame, column: str, typical: float) -> FloatArray:
    if column not in ref.columns:
        return np.full(len(ref), typical)
    v = ref[column].to_numpy(float)
    return np.where(np.isfinite(v) & (v > 0), v, typical)


def reference_enu(
    ref: pd.DataFrame, plane: TangentPlane, cfg: SensorConfig | None = None
) -> pd.DataFrame:
    """The reference tracks (lat/lon) with east_m, north_m in ``plane``, the velocity
    ve_mps, vn_mps from their heading and speed, and the footprint: the unit vector
    fwd_e, fwd_n of the heading and length_m, width_m (a typical car's where absent),
    each track smoothed in time (``cfg.reference_smooth_samples``)."""
    cfg = cfg or SensorConfig()
    en = plane.enu(ref["lat"].to_numpy(), ref["lon"].to_numpy())
    h = np.radians(ref["heading_deg"].to_numpy(float))
    v = ref["speed_mps"].to_numpy(float)
    out = pd.DataFrame(
        {
            "timestamp": ref["timestamp"].to_numpy(float),
            "track_id": ref["track_id"].astype(str).to_numpy(),
            "east_m": en[:, 0],
            "north_m": en[:, 1],
            "ve_mps": v * np.sin(h),
            "vn_mps": v * np.cos(h),
            "fwd_e": np.sin(h),
            "fwd_n": np.cos(h),
            "length_m": _size(ref, "length_m", cfg.typical_length_m),
            "width_m": _size(ref, "width_m", cfg.typical_width_m),
        }
    )
    return _smoothed(out, cfg.reference_smooth_samples)


def _smoothed(ref: pd.DataFrame, window: int) -> pd.DataFrame:
    """Each reference track smoothed in time (Savitzky-Golay, ``window`` samples,
    quadratic: a straight or gently curving path is kept; the first and last half
    window of a track as they are) and its box size set to the track's median.
    Interpolating between independently noisy samples halves their noise midway, so an
    unsmoothed reference pulls the clock offset towards the instants midway between its
    samples (about 10 ms on the ``radar`` preset's 10 Hz reference)."""
    if window < 3 or ref.empty:
        return ref
    from scipy.signal import savgol_filter

    order = np.lexsort((ref["timestamp"].to_numpy(), ref["track_id"].to_numpy()))
    df = ref.iloc[order].reset_index(drop=True)
    codes = pd.factorize(df["track_id"])[0]
    window += 1 - window % 2  # odd
    half = window // 2
    # one filter over all tracks end to end; the rows whose window reaches into the
    # next track (the first and last ``half`` of each) keep their values
    first = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
    size = np.diff(np.r_[first, len(codes)])
    pos = np.arange(len(codes)) - np.repeat(first, size)
    inner = (pos >= half) & (np.repeat(size, size) - pos - 1 >= half)
    values: dict[str, FloatArray] = {}
    for c in ("east_m", "north_m", "fwd_e", "fwd_n"):
        v = df[c].to_numpy(float)
        values[c] = np.where(inner, savgol_filter(v, window, 2), v) if len(v) >= window else v
    for c in ("length_m", "width_m"):
        df[c] = df.groupby(codes)[c].transform("median").to_numpy()
    return df.assign(**values)


def apparent(
    ref: pd.DataFrame | Mapping[str, FloatArray],
    kind: str,
    sensor_en: tuple[float, float],
    cfg: SensorConfig,
) -> FloatArray:
    """(n, 2) where a sensor at ``sensor_en`` would report the reference's vehicles
    (rows of :func:`reference_enu`, or its interpolated columns): the footprint centre
    moved onto the box as :func:`roadsync.sensors.model.measured_point` says, or the
    centre itself without ``cfg.reflection_model``."""

    def col(name: str) -> FloatArray:
        return np.asarray(ref[name], dtype=float)

    centre = np.stack([col("east_m"), col("north_m")], -1)
    if not cfg.reflection_model:
        return centre
    fwd = np.stack([col("fwd_e"), col("fwd_n")], -1)
    fwd = fwd / np.maximum(np.hypot(fwd[:, :1], fwd[:, 1:]), 1e-9)
    length, width = col("length_m"), col("width_m")
    return measured_point(kind, centre, fwd, length, width, sensor_en, cfg.lidar_full_view,
                          cfg.radar_surface_spread_m)  # fmt: skip


def apparent_table(
    ref: pd.DataFrame, kind: str, sensor_en: tuple[float, float], cfg: SensorConfig
) -> pd.DataFrame:
    """:func:`reference_enu`'s table with east_m, north_m replaced by :func:`apparent`."""
    if not cfg.reflection_model:
        return ref
    en = apparent(ref, kind, sensor_en, cfg)
    return ref.assign(east_m=en[:, 0], north_m=en[:, 1])
