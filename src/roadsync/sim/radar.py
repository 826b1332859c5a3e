"""Radars and LiDARs that are not georeferenced, observing a generated scene.

A :class:`SensorSpec` is a sensor's true pose, clock and what its tracker does. What it
reports follows the contract's ``sensors:`` columns (``shared/spec/data-format.md``),
in its own frame and on its own clock (sensor time = site time + ``clock_offset_s``),
with what real roadside sensors do:

* the point on the vehicle a sensor reports (``reflection``): a radar's reflection on the
  face of the box nearest to it (scattered along the visible faces), a LiDAR tracker's
  centre of the visible L-shape (towards the sensor where a face is seen edge-on), not
  the footprint centre the reference reports;
* range and azimuth noise (radar) or position noise (LiDAR) growing with range;
* a detection probability falling to zero over the last ``edge_share`` of the range
  (targets at the range edge flicker and come back under new ids);
* radar: ghost targets (multipath: the same azimuth at ``ghost_range_factor`` times the
  range, or mirrored in a wall beside the boresight at ``wall_m``), long vehicles split
  into two targets (front and rear reflections), targets in one resolution cell
  (``cell_range_m`` x ``cell_azimuth_deg``) merged into one, optional range rate;
* a tracker's id switches (``id_switch_rate_hz`` per track) and new ids after a gap.

The site file gets the installer's rough position (``position_error_m`` off) and heading
(``heading_error_deg`` off; None: no heading). Truth: ``truth.json``'s ``sensors`` and
``truth/<id>_ids.csv`` (per row: the vehicle and whether it is real, a ghost, a split
or a merged target).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from roadsync.geometry.geodesy import geodetic_from_enu

__all__ = [
    "SensorSpec",
    "observe_radar_reference",
    "observe_sensor",
    "reference_radars",
    "sensor_site_entry",
    "sensor_truth",
    "simulate_sensors",
    "write_sensors",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorSpec:
    """One radar or LiDAR: true pose (site ENU, compass heading of its x axis or
    boresight), clock, coverage, noise, tracker effects and the installer's errors."""

    id: str
    kind: Literal["radar", "lidar"]
    east_m: float
    north_m: float
    heading_deg: float
    clock_offset_s: float = 0.0  # sensor clock minus site clock
    rate_hz: float = 20.0
    phase_s: float = 0.013  # first frame after a whole second (not on the reference's)
    range_m: float = 160.0
    min_range_m: float = 2.0
    fov_deg: float = 100.0  # horizontal field of view (360: all around)
    edge_share: float = 0.15
    miss_prob: float = 0.03
    sigma_m: float = 0.2  # radar: range; LiDAR: position; at the sensor ...
    sigma_per_100m: float = 0.2  # ... growing by this per 100 m
    azimuth_sigma_deg: float = 0.25  # radar only, growing by ...
    azimuth_sigma_per_100m: float = 0.1
    radial_sigma_mps: float = 0.1
    report_radial_speed: bool = True
    ghost_rate_hz: float = 0.0  # new ghost targets per second
    ghost_s: tuple[float, float] = (1.0, 4.0)
    ghost_range_factor: float = 2.0
    wall_m: float = 12.0  # a wall this far to the right of the boresight (mirror ghosts)
    split_share: float = 0.0  # of vehicles longer than 7 m, reported as two targets
    cell_range_m: float = 0.0  # resolution cell: targets in one cell merge (0: never)
    cell_azimuth_deg: float = 1.5
    id_switch_rate_hz: float = 0.02
    gap_s: float = 1.0  # a target lost longer than this comes back with a new id
    first_track_id: int = 1
    position_error_m: float = 2.0
    position_bearing_deg: float = 0.0
    heading_error_deg: float | None = 3.0  # None: the site file gives no heading
    # where on the vehicle the reported point lies: "surface" (radar: the reflection on
    # the box face nearest the sensor, scattered along the visible faces by
    # ``surface_jitter_m``; LiDAR: its tracker's centre of the visible L-shape, biased
    # towards the sensor where a face is seen at a grazing angle) or "centre"
    reflection: Literal["surface", "centre"] = "surface"
    surface_jitter_m: float = 0.5
    lidar_full_view: float = 0.5  # a face seen at |cos| below this shows part of its extent
    # radar only: reported range = range_scale x true range + range_bias_m (+ noise)
    range_bias_m: float = 0.0
    range_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("radar", "lidar"):
            raise ValueError(f"kind: expected 'radar' or 'lidar', got {self.kind!r}")
        if not (self.rate_hz > 0 and self.range_m > self.min_range_m >= 0):
            raise ValueError(f"{self.id}: expected rate_hz > 0, range_m > min_range_m >= 0")
        for name in ("miss_prob", "edge_share", "split_share"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name}: expected in [0, 1), got {getattr(self, name)}")
        if self.reflection not in ("surface", "centre"):
            raise ValueError(f"reflection: expected 'surface' or 'centre', got {self.reflection!r}")
        if not (self.surface_jitter_m >= 0 and 0 < self.lidar_full_view <= 1):
            raise ValueError(f"{self.id}: expected surface_jitter_m >= 0, 0 < lidar_full_view <= 1")

    def reported_enu(self) -> tuple[float, float]:
        b = math.radians(self.position_bearing_deg)
        e = self.position_error_m
        return self.east_m + e * math.sin(b), self.north_m + e * math.cos(b)

    def reported_heading(self) -> float | None:
        if self.heading_error_deg is None:
            return None
        return round((self.heading_deg + self.heading_error_deg) % 360.0, 3)


def _at_frames(vehicles: pd.DataFrame, spec: SensorSpec, dt_s: float) -> pd.DataFrame:
    """Vehicle states interpolated at the sensor's frame times (site clock)."""
    v = vehicles.sort_values(["timestamp", "vehicle_id"], kind="stable")
    t = v["timestamp"].to_numpy(float)
    t0 = float(t.min())
    step = np.rint((t - t0) / dt_s).astype(np.int64)
    vid = v["vehicle_id"].to_numpy(np.int64)
    frames = np.arange(spec.phase_s + math.ceil(t0), float(t.max()), 1.0 / spec.rate_hz)
    a = np.floor((frames - t0) / dt_s + 1e-9).astype(np.int64)
    lo, hi = np.searchsorted(step, a, "left"), np.searchsorted(step, a, "right")
    spans = [np.arange(p, q) for p, q in zip(lo, hi, strict=True)]
    rows = np.concatenate(spans) if spans else np.zeros(0, np.int64)
    frame = np.repeat(frames, hi - lo)
    rows = rows.astype(np.int64)
    key = pd.Index(vid * 10_000_000 + step)
    nxt = key.get_indexer(vid[rows] * 10_000_000 + step[rows] + 1)
    ok = nxt >= 0
    rows, nxt, frame = rows[ok], nxt[ok], frame[ok]
    w = (frame - t[rows]) / dt_s
    out = v.iloc[rows].reset_index(drop=True)
    for col in ("east_m", "north_m", "speed_mps"):
        x = v[col].to_numpy(float)
        out[col] = x[rows] + w * (x[nxt] - x[rows])
    hd = v["heading_deg"].to_numpy(float)  # the box turns with the vehicle
    out["heading_deg"] = (hd[rows] + w * ((hd[nxt] - hd[rows] + 180.0) % 360.0 - 180.0)) % 360.0
    out["timestamp"] = frame
    return out


def _box_frame(obs: pd.DataFrame, spec: SensorSpec) -> tuple[FloatArray, ...]:
    """The sensor's position in each vehicle's box frame (along its length, to its
    right), the half length and half width, and the box axes in ENU."""
    h = np.radians(obs["heading_deg"].to_numpy(float))
    fwd = np.stack([np.sin(h), np.cos(h)], -1)
    right = np.stack([np.cos(h), -np.sin(h)], -1)
    p = np.stack([spec.east_m - obs["east_m"].to_numpy(float),
                  spec.north_m - obs["north_m"].to_numpy(float)], -1)  # fmt: skip
    half_l = obs["box_length_m"].to_numpy(float) / 2.0
    half_w = obs["width_m"].to_numpy(float) / 2.0
    return (p * fwd).sum(-1), (p * right).sum(-1), half_l, half_w, fwd, right


def _reflection(obs: pd.DataFrame, spec: SensorSpec, rng: np.random.Generator) -> pd.DataFrame:
    """Each row's reported point (east_m, north_m) on the vehicle's box instead of its
    footprint centre (``spec.reflection``; the generator's own geometry, independent of
    the fit's model in :mod:`roadsync.sensors.model`)."""
    if spec.reflection == "centre" or obs.empty:
        return obs
    pl, pw, hl, hw, fwd, right = _box_frame(obs, spec)
    sl, sw = np.where(pl >= 0, 1.0, -1.0), np.where(pw >= 0, 1.0, -1.0)
    if spec.kind == "radar":
        # the visible outline as a path: front/rear face (length 2 hw) then the side
        # (length 2 hl) from their shared corner; the nearest point walks along it
        front, side = np.abs(pl) > hl, np.abs(pw) > hw
        ql, qw = np.clip(pl, -hl, hl), np.clip(pw, -hw, hw)
        u = np.where(front, qw * sw + hw, 2 * hw + hl - ql * sl)
        lo = np.where(front, 0.0, 2 * hw)
        hi = np.where(side, 2 * hw + 2 * hl, 2 * hw)
        u = np.clip(u + rng.normal(0.0, spec.surface_jitter_m, len(u)), lo, hi)
        on_front = u <= 2 * hw
        ql = np.where(on_front, sl * hl, sl * (hl - (u - 2 * hw)))
        qw = np.where(on_front, (u - hw) * sw, sw * hw)
    else:
        # a tracker's box around the visible points: a face seen at a grazing angle
        # shows only part of the extent behind it, so the centre moves to the sensor
        r = np.maximum(np.hypot(pl, pw), 1e-6)
        seen_l = np.minimum(np.abs(pw) / r / spec.lidar_full_view, 1.0)
        seen_w = np.minimum(np.abs(pl) / r / spec.lidar_full_view, 1.0)
        ql, qw = sl * hl * (1.0 - seen_l), sw * hw * (1.0 - seen_w)
    point = ql[:, None] * fwd + qw[:, None] * right
    out = obs.copy()
    out["east_m"] = obs["east_m"].to_numpy(float) + point[:, 0]
    out["north_m"] = obs["north_m"].to_numpy(float) + point[:, 1]
    return out


def _sensor_frame(obs: pd.DataFrame, spec: SensorSpec) -> tuple[FloatArray, FloatArray]:
    """(x forward, y left) of the rows' reported points in the sensor's frame."""
    h = math.radians(spec.heading_deg)
    de = obs["east_m"].to_numpy(float) - spec.east_m
    dn = obs["north_m"].to_numpy(float) - spec.north_m
    return de * math.sin(h) + dn * math.cos(h), -de * math.cos(h) + dn * math.sin(h)


def _visible(x: FloatArray, y: FloatArray, spec: SensorSpec, rng: np.random.Generator) -> NDArray:
    r = np.hypot(x, y)
    az = np.degrees(np.arctan2(-y, x))
    edge = spec.range_m * (1.0 - spec.edge_share)
    p = np.clip((spec.range_m - r) / max(spec.range_m - edge, 1e-6), 0.0, 1.0)
    inside = (r >= spec.min_range_m) & (np.abs(az) <= spec.fov_deg / 2.0)
    return inside & (rng.random(len(r)) < p) & (rng.random(len(r)) >= spec.miss_prob)


def _velocity_in_sensor(obs: pd.DataFrame, spec: SensorSpec) -> tuple[FloatArray, FloatArray]:
    rel = np.radians(obs["heading_deg"].to_numpy(float) - spec.heading_deg)
    v = obs["speed_mps"].to_numpy(float)
    return v * np.cos(rel), -v * np.sin(rel)


def _split(obs: pd.DataFrame, spec: SensorSpec, rng: np.random.Generator) -> pd.DataFrame:
    """Long vehicles (a ``split_share`` of those over 7 m) as front and rear targets."""
    long_ids = obs.loc[obs["length_m"] > 7.0, "vehicle_id"].unique()
    chosen = long_ids[rng.random(len(long_ids)) < spec.split_share]
    obs = obs.assign(box_length_m=obs["length_m"])
    if len(chosen) == 0:
        return obs.assign(target="real")
    mask = obs["vehicle_id"].isin(chosen).to_numpy()
    parts = [obs[~mask].assign(target="real")]
    h = np.radians(obs.loc[mask, "heading_deg"].to_numpy(float))
    quarter = obs.loc[mask, "length_m"].to_numpy(float) / 4.0
    for sign, tag in ((1.0, "split_front"), (-1.0, "split_rear")):
        part = obs[mask].copy()
        part["east_m"] += sign * quarter * np.sin(h)
        part["north_m"] += sign * quarter * np.cos(h)
        part["target"] = tag
        part["box_length_m"] = 2.0 * quarter  # each part reflects from its half
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def _merge(df: pd.DataFrame, spec: SensorSpec) -> pd.DataFrame:
    """Targets of one frame in one resolution cell reported as one, at their mean."""
    if spec.cell_range_m <= 0 or df.empty:
        return df
    cell_r = np.floor(df["range_m"].to_numpy() / spec.cell_range_m).astype(np.int64)
    cell_a = np.floor(df["azimuth_deg"].to_numpy() / spec.cell_azimuth_deg).astype(np.int64)
    key = pd.MultiIndex.from_arrays([df["timestamp"].round(6), cell_r, cell_a])
    size = pd.Series(1, index=key).groupby(level=[0, 1, 2]).transform("size").to_numpy()
    single = df[size == 1]
    multi = df[size > 1].assign(_k=pd.factorize(key[size > 1])[0])
    if multi.empty:
        return df
    agg = {c: "mean" for c in ("x_true", "y_true", "vx", "vy")}
    agg.update({c: "first" for c in df.columns if c not in agg and c != "_k"})
    merged = multi.sort_values("range_m").groupby("_k", sort=False).agg(agg)
    merged["target"] = "merged"
    merged["range_m"] = np.hypot(merged["x_true"], merged["y_true"])
    merged["azimuth_deg"] = np.degrees(np.arctan2(-merged["y_true"], merged["x_true"]))
    return pd.concat([single, merged.reset_index(drop=True)], ignore_index=True)


def _ghosts(df: pd.DataFrame, spec: SensorSpec, duration_s: float, rng: np.random.Generator
            ) -> pd.DataFrame:  # fmt: skip
    """Multipath ghosts of real targets: a stretch of a target's track at a multiple of
    its range (same azimuth) or mirrored in a wall beside the boresight."""
    n = rng.poisson(spec.ghost_rate_hz * duration_s) if spec.ghost_rate_hz > 0 else 0
    real = df[df["target"] == "real"]
    if n == 0 or real.empty:
        return df.iloc[:0]
    picks = real.iloc[rng.integers(0, len(real), n)]
    parts = []
    for k, (_, row) in enumerate(picks.iterrows()):
        t0 = float(row["timestamp"])
        length = rng.uniform(*spec.ghost_s)
        src = real[(real["vehicle_id"] == row["vehicle_id"])
                   & real["timestamp"].between(t0, t0 + length)].copy()  # fmt: skip
        if rng.random() < 0.5:
            f = spec.ghost_range_factor
            src[["x_true", "y_true", "vx", "vy"]] *= f
        else:
            src["y_true"] = -2.0 * spec.wall_m - src["y_true"]
            src["vy"] = -src["vy"]
        src["target"] = "ghost"
        src["vehicle_id"] = -1 - k
        parts.append(src)
    out = pd.concat(parts, ignore_index=True)
    out["range_m"] = np.hypot(out["x_true"], out["y_true"])
    out["azimuth_deg"] = np.degrees(np.arctan2(-out["y_true"], out["x_true"]))
    return out[out["range_m"] <= spec.range_m]


def _noisy(df: pd.DataFrame, spec: SensorSpec, rng: np.random.Generator) -> pd.DataFrame:
    n = len(df)
    r = df["range_m"].to_numpy(float)
    sig = spec.sigma_m + spec.sigma_per_100m * r / 100.0
    out = pd.DataFrame({"timestamp": df["timestamp"].to_numpy() + spec.clock_offset_s})
    x, y = df["x_true"].to_numpy(float), df["y_true"].to_numpy(float)
    if spec.kind == "radar":
        az_sig = spec.azimuth_sigma_deg + spec.azimuth_sigma_per_100m * r / 100.0
        biased = spec.range_scale * r + spec.range_bias_m
        out["range_m"] = np.maximum(biased + rng.normal(0.0, 1.0, n) * sig, 0.1)
        out["azimuth_deg"] = df["azimuth_deg"].to_numpy() + rng.normal(0.0, 1.0, n) * az_sig
        if spec.report_radial_speed:
            u = np.stack([x, y], -1) / np.maximum(r, 1e-6)[:, None]
            rate = df["vx"].to_numpy() * u[:, 0] + df["vy"].to_numpy() * u[:, 1]
            out["radial_speed_mps"] = rate + rng.normal(0.0, spec.radial_sigma_mps, n)
        rcs = np.where(df["length_m"].to_numpy(float) > 7.0, 20.0, 10.0)
        out["rcs_dbsm"] = rcs + rng.normal(0.0, 3.0, n)
    else:
        out["x_m"] = x + rng.normal(0.0, 1.0, n) * sig
        out["y_m"] = y + rng.normal(0.0, 1.0, n) * sig
        yaw = (spec.heading_deg - df["heading_deg"].to_numpy(float) + 180.0) % 360.0 - 180.0
        out["yaw_deg"] = yaw + rng.normal(0.0, 1.0, n)
        for col in ("length_m", "width_m", "height_m"):
            out[col] = np.maximum(df[col].to_numpy(float) + rng.normal(0.0, 0.1, n), 0.3)
        out["class"] = df["class"].to_numpy()
    return out


def observe_sensor(
    vehicles: pd.DataFrame,
    spec: SensorSpec,
    dt_s: float,
    rng: np.random.Generator,
    with_state: bool = False,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(tracks in the contract's columns, per-row truth: track_id, vehicle_id, target;
    ``with_state``: also the target's true ``heading_deg`` and ``speed_mps``)."""
    from roadsync.sim.sensors import _track_ids  # (sim.sensors imports the scenario)

    obs = _at_frames(vehicles, spec, dt_s)
    if spec.kind == "radar":
        obs = _split(obs, spec, rng)
    else:
        obs = obs.assign(target="real", box_length_m=obs["length_m"])
    obs = _reflection(obs, spec, rng)
    x, y = _sensor_frame(obs, spec)
    obs["x_true"], obs["y_true"] = x, y
    obs["vx"], obs["vy"] = _velocity_in_sensor(obs, spec)
    obs["range_m"] = np.hypot(x, y)
    obs["azimuth_deg"] = np.degrees(np.arctan2(-y, x))
    obs = obs[_visible(x, y, spec, rng)].reset_index(drop=True)
    if spec.kind == "radar":
        obs = _merge(obs, spec)
        duration = float(obs["timestamp"].max() - obs["timestamp"].min()) if len(obs) else 0.0
        obs = pd.concat([obs, _ghosts(obs, spec, duration, rng)], ignore_index=True)
    # one tracker id per (vehicle, target) stretch: split parts and ghosts their own
    code = pd.factorize(obs["vehicle_id"].astype(str) + "/" + obs["target"].astype(str))[0]
    t = obs["timestamp"].to_numpy(float)
    switch = spec.id_switch_rate_hz / spec.rate_hz
    track = _track_ids(code, t, spec.gap_s, switch, spec.first_track_id, rng)
    out = _noisy(obs, spec, rng)
    out.insert(1, "track_id", track)
    once = ~pd.DataFrame({"t": t, "k": track}).duplicated().to_numpy()  # two merged parts
    out, obs, track = out[once], obs[once], track[once]
    truth = pd.DataFrame(
        {"track_id": track, "vehicle_id": obs["vehicle_id"].to_numpy(), "target": obs["target"]}
    )
    if with_state:
        truth["heading_deg"] = obs["heading_deg"].to_numpy(float)
        truth["speed_mps"] = obs["speed_mps"].to_numpy(float)
    order = np.lexsort((track, out["timestamp"].to_numpy()))
    return out.iloc[order].reset_index(drop=True), truth.iloc[order].reset_index(drop=True)


def _latlon(origin: tuple[float, float], east_m: float, north_m: float) -> tuple[float, float]:
    lat, lon, _ = geodetic_from_enu([east_m, north_m], *origin)
    return round(float(lat), 9), round(float(lon), 9)


def sensor_site_entry(spec: SensorSpec, origin: tuple[float, float]) -> dict[str, Any]:
    """The site file's ``sensors:`` entry: the installer's rough pose."""
    lat, lon = _latlon(origin, *spec.reported_enu())
    entry: dict[str, Any] = {"id": spec.id, "kind": spec.kind, "lat": lat, "lon": lon}
    if spec.reported_heading() is not None:
        entry["heading_deg"] = spec.reported_heading()
    entry["tracks"] = f"{spec.id}.csv"
    return entry


def sensor_truth(spec: SensorSpec, origin: tuple[float, float]) -> dict[str, Any]:
    """truth.json's entry of a sensor: what roadsync has to recover."""
    lat, lon = _latlon(origin, spec.east_m, spec.north_m)
    rep_lat, rep_lon = _latlon(origin, *spec.reported_enu())
    return {
        "kind": spec.kind,
        "lat": lat,
        "lon": lon,
        "east_m": spec.east_m,
        "north_m": spec.north_m,
        "heading_deg": spec.heading_deg % 360.0,
        "time_offset_s": spec.clock_offset_s,
        "reported_lat": rep_lat,
        "reported_lon": rep_lon,
        "reported_heading_deg": spec.reported_heading(),
        "range_m": spec.range_m,
        "fov_deg": spec.fov_deg,
        **(
            {"range_bias_m": spec.range_bias_m, "range_scale": spec.range_scale}
            if spec.kind == "radar"
            else {}
        ),
    }


def simulate_sensors(scenario: Any) -> dict[str, tuple[pd.DataFrame, pd.DataFrame]]:
    """Every sensor of ``scenario.config.sensors``: (tracks, per-row truth) by id."""
    config = scenario.config
    return {
        spec.id: observe_sensor(
            scenario.vehicles, spec, config.dt_s, np.random.default_rng([config.seed, 21, i])
        )
        for i, spec in enumerate(config.sensors)
    }


def write_sensors(
    scenario: Any, out: Any, write_csv: Any
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Write each sensor's track file and ``truth/<id>_ids.csv`` into the site folder
    ``out`` (with ``write_csv(df, path)``); returns the site file's ``sensors:`` entries
    and truth.json's ``sensors``."""
    config = scenario.config
    origin = (config.origin_lat_deg, config.origin_lon_deg)
    for sid, (tracks, truth) in simulate_sensors(scenario).items():
        write_csv(tracks, out / f"{sid}.csv")
        write_csv(truth, out / "truth" / f"{sid}_ids.csv")
    entries = [sensor_site_entry(s, origin) for s in config.sensors]
    return entries, {s.id: sensor_truth(s, origin) for s in config.sensors}


def intersection_sensors(seed: int) -> tuple[SensorSpec, ...]:
    """The ``radar`` preset's sensors on the default intersection (arms along the axes,
    the reference LiDAR at the centre seeing 120 m): a radar on the south arm looking
    north at the centre, one on the east arm looking west whose site entry gives no
    heading, a LiDAR that is not georeferenced at the south-west corner, and a radar at
    the far end of the north arm looking away (it sees nothing the reference sees)."""
    rng = np.random.default_rng([seed, 20])

    def errors() -> dict[str, Any]:
        return {
            "clock_offset_s": round(float(rng.uniform(-0.5, 0.5)), 3),
            "position_error_m": round(float(rng.uniform(1.0, 3.0)), 3),
            "position_bearing_deg": round(float(rng.uniform(0.0, 360.0)), 2),
            "heading_error_deg": round(float(rng.uniform(-5.0, 5.0)), 3),
        }

    radar: dict[str, Any] = {"ghost_rate_hz": 0.3, "split_share": 0.5, "cell_range_m": 2.0,
                             "cell_azimuth_deg": 3.5}  # fmt: skip
    jitter = [round(float(x), 3) for x in rng.uniform(-3.0, 3.0, 4)]
    return (
        SensorSpec("radar-1", "radar", 9.0, -60.0, jitter[0] % 360.0, **radar, **errors()),
        SensorSpec(
            "radar-2",
            "radar",
            70.0,
            9.0,
            270.0 + jitter[1],
            **radar,
            **{**errors(), "heading_error_deg": None},
        ),
        SensorSpec(
            "lidar-2",
            "lidar",
            -22.0,
            -22.0,
            45.0 + jitter[2],
            rate_hz=10.0,
            phase_s=0.05,
            range_m=80.0,
            fov_deg=360.0,
            sigma_m=0.05,
            sigma_per_100m=0.08,
            id_switch_rate_hz=0.05,
            report_radial_speed=False,
            first_track_id=5001,
            **errors(),
        ),
        SensorSpec(
            "radar-blind",
            "radar",
            9.0,
            190.0,
            jitter[3] % 360.0,
            range_m=120.0,
            **radar,
            first_track_id=9001,
            **errors(),
        ),
    )


# ---------------------------------------------------------------- radars as the reference

REFERENCE_VELOCITY_SIGMA_MPS = 0.2  # a radar tracker's velocity estimate, per axis


def observe_radar_reference(
    vehicles: pd.DataFrame, specs: tuple[SensorSpec, ...], dt_s: float, rng: np.random.Generator
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Georeferenced radars as the site's reference (``kind: radar``): what each radar
    of ``specs`` reports (:func:`observe_sensor`: the reflection on the nearest face, not
    the footprint centre; noise growing with range; ghosts, split and merged targets; id
    switches), placed on the map with its TRUE pose and clock (a radar that is
    georeferenced already), in one table of the reference columns (``timestamp``,
    ``track_id``, ``lat``, ``lon``, ``heading_deg``, ``speed_mps``: its tracker's
    velocity, the target's own plus ``REFERENCE_VELOCITY_SIGMA_MPS`` per axis; ``sensor``:
    the radar's id; track ids unique over the radars). A radar
    filters what does not move, so parked vehicles are never reported (vehicles that stop
    in a queue are: their tracks go on). Returns the table and its truth, a row per
    track (``track_id``, ``vehicle_id``: -1 for a ghost, and ``target``)."""
    moving = vehicles[vehicles["kind"] != "parked"]
    tables, truths = [], []
    first = 1
    for spec in specs:
        spec = replace(spec, clock_offset_s=0.0, first_track_id=first)
        obs, truth = observe_sensor(moving, spec, dt_s, rng, with_state=True)
        if obs.empty:
            continue
        az = np.radians(obs["azimuth_deg"].to_numpy(float))
        r = obs["range_m"].to_numpy(float)
        x, y = r * np.cos(az), -r * np.sin(az)  # forward, left
        h = math.radians(spec.heading_deg)
        east = spec.east_m + x * math.sin(h) - y * math.cos(h)
        north = spec.north_m + x * math.cos(h) + y * math.sin(h)
        state = truth[["heading_deg", "speed_mps"]].to_numpy(float)
        hd = np.radians(state[:, 0])
        ve = state[:, 1] * np.sin(hd) + rng.normal(0.0, REFERENCE_VELOCITY_SIGMA_MPS, len(r))
        vn = state[:, 1] * np.cos(hd) + rng.normal(0.0, REFERENCE_VELOCITY_SIGMA_MPS, len(r))
        tables.append(
            pd.DataFrame(
                {
                    "timestamp": np.round(obs["timestamp"].to_numpy(float), 3),
                    "track_id": obs["track_id"].to_numpy(),
                    "sensor": spec.id,
                    "east_m": east,
                    "north_m": north,
                    "heading_deg": np.degrees(np.arctan2(ve, vn)) % 360.0,
                    "speed_mps": np.hypot(ve, vn),
                }
            )
        )
        vid = np.where(truth["target"].to_numpy() == "ghost", -1, truth["vehicle_id"].to_numpy())
        truths.append(
            pd.DataFrame(
                {"track_id": truth["track_id"], "vehicle_id": vid, "target": truth["target"]}
            )
        )
        first = int(obs["track_id"].max()) + 1
    cols = ["timestamp", "track_id", "sensor", "east_m", "north_m", "heading_deg", "speed_mps"]
    if not tables:
        return pd.DataFrame(columns=cols), pd.DataFrame(columns=["track_id", "vehicle_id"])
    df = pd.concat(tables, ignore_index=True)
    truth = pd.concat(truths, ignore_index=True)
    order = np.lexsort((df["track_id"].to_numpy(), df["timestamp"].to_numpy()))
    truth = truth.iloc[order].drop_duplicates("track_id").reset_index(drop=True)
    return df.iloc[order].reset_index(drop=True), truth


def reference_radars(seed: int, cameras: tuple[Any, ...]) -> tuple[SensorSpec, ...]:
    """The ``radar-reference`` preset's radars: one on each camera's pole, looking where
    the camera looks (the usual roadside unit), 160 m range, 100 degrees wide, with the
    ``radar`` preset's ghosts, split and merged targets."""
    rng = np.random.default_rng([seed, 22])
    return tuple(
        SensorSpec(
            f"radar-{c.id.removeprefix('cam-')}",
            "radar",
            c.east_m,
            c.north_m,
            (c.heading_deg + float(rng.uniform(-2.0, 2.0))) % 360.0,
            phase_s=round(float(rng.uniform(0.0, 0.05)), 3),
            ghost_rate_hz=0.3,
            split_share=0.5,
            cell_range_m=2.0,
            cell_azimuth_deg=3.5,
        )
        for c in cameras
    )
