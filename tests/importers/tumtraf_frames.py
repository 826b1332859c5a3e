"""TUMTraf-format label frames of the real TUMTraf-I site (shared/data/real/tumtraf-s110-1653330).

Only one labelled frame of the dataset is on disk (shared/data/tumtraf/
s110_lidar_ouster_south_labels.json); the real-geometry site holds 42 s of the dataset's
3D labels (footprint centres, sizes, headings in WGS84). This writes them back as the
dataset ships them: one OpenLABEL file per LiDAR frame, cuboids in the south LiDAR's
frame (through the same georeference the importer uses, inverted; heights from the road
plane of the site's truth), the real file's coordinate_systems and streams, UNIX
timestamps. So the importer and the sync run on the dataset's format with real motion.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pymap3d
from scipy.spatial.transform import Rotation

from roadsync.importers.tumtraf import PUBLISHED_ANCHORS, _chain, _georef

SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"
TUMTRAF = SHARED / "tumtraf"
REAL = SHARED / "real" / "tumtraf-s110-1653330"
LABELS = TUMTRAF / "s110_lidar_ouster_south_labels.json"
EPOCH = 1653330000.0


def base_boxes(t_max: float = 42.0) -> tuple[pd.DataFrame, np.ndarray, float]:
    """The real site's reference tracks up to ``t_max`` s as boxes in s110_base: the
    tracks with ``x``, ``y``, ``z`` (the box's centre) and ``yaw`` (radians,
    counter-clockwise from x); the base's georeference (its origin's lat, lon and the
    heading of its x axis)."""
    real = json.loads(LABELS.read_text())["openlabel"]
    geo = _georef(real["coordinate_systems"], "s110_base", None, str(LABELS))
    plane = json.loads((REAL / "truth" / "truth.json").read_text())["road_plane_base"]
    ref = pd.read_csv(REAL / "site" / "lidar-1.csv")
    ref = ref[ref["timestamp"] <= t_max].reset_index(drop=True)
    e, n, _ = pymap3d.geodetic2enu(ref["lat"], ref["lon"], 0.0, geo.lat0, geo.lon0, 0.0)
    h = np.radians(geo.heading_deg)
    ref["x"] = e * np.sin(h) + n * np.cos(h)
    ref["y"] = -e * np.cos(h) + n * np.sin(h)
    ref["z"] = plane["a"] * ref["x"] + plane["b"] * ref["y"] + plane["c"] + ref["height_m"] / 2
    ref["yaw"] = np.radians(geo.heading_deg - ref["heading_deg"])
    return ref, np.array([geo.lat0, geo.lon0]), geo.heading_deg


def write_frames(out: Path, t_max: float = 42.0, step: int = 1, classes: bool = True) -> list[Path]:
    """Write the real site's reference tracks up to ``t_max`` s (every ``step``-th frame)
    as TUMTraf OpenLABEL frame files into ``out``; the files."""
    real = json.loads(LABELS.read_text())["openlabel"]
    css = real["coordinate_systems"]
    lidar = "s110_lidar_ouster_south"
    to_base = _chain(css, lidar, "s110_base", str(LABELS))
    from_base = np.linalg.inv(to_base)
    geo = _georef(css, "s110_base", None, str(LABELS))
    plane = json.loads((REAL / "truth" / "truth.json").read_text())["road_plane_base"]
    ref = pd.read_csv(REAL / "site" / "lidar-1.csv")
    ref = ref[ref["timestamp"] <= t_max]
    e, n, _ = pymap3d.geodetic2enu(ref["lat"], ref["lon"], 0.0, geo.lat0, geo.lon0, 0.0)
    h = np.radians(geo.heading_deg)
    # ENU -> base: x along heading h, y 90 degrees to its left
    x = e * np.sin(h) + n * np.cos(h)
    y = -e * np.cos(h) + n * np.sin(h)
    z = plane["a"] * x + plane["b"] * y + plane["c"]
    hgt = ref["height_m"].to_numpy(float)
    centre_base = np.stack([x, y, z + hgt / 2], -1)
    centre = centre_base @ from_base[:3, :3].T + from_base[:3, 3]
    # a compass heading H is the angle h0 - H counter-clockwise from the base's x axis
    yaw_base = np.radians(geo.heading_deg - ref["heading_deg"].to_numpy(float))
    yaw = Rotation.from_rotvec(np.stack([0 * yaw_base, 0 * yaw_base, yaw_base], -1)).as_matrix()
    rot = Rotation.from_matrix(from_base[:3, :3] @ yaw)
    q = rot.as_quat()
    out.mkdir(parents=True, exist_ok=True)
    files = []
    ts = np.sort(ref["timestamp"].unique())[::step]
    cols = ref.reset_index(drop=True)
    for k, t in enumerate(ts):
        idx = np.flatnonzero(cols["timestamp"].to_numpy() == t)
        objects = {}
        for i in idx:
            val = [
                *centre[i].tolist(),
                *q[i].tolist(),
                float(cols.at[i, "length_m"]),
                float(cols.at[i, "width_m"]),
                float(hgt[i]),
            ]
            kind = str(cols.at[i, "class"]).upper() if classes else "CAR"
            objects[f"obj-{cols.at[i, 'track_id']}"] = {
                "object_data": {
                    "name": f"{kind}_{cols.at[i, 'track_id']}",
                    "type": kind,
                    "cuboid": {
                        "name": "shape3D",
                        "val": val,
                        "attributes": {"text": [{"name": "sensor_id", "val": lidar}]},
                    },
                }
            }
        doc = {
            "openlabel": {
                "metadata": {"schema_version": "1.0.0"},
                "coordinate_systems": css,
                "streams": real["streams"],
                "frames": {
                    str(k): {
                        "frame_properties": {"timestamp": EPOCH + float(t)},
                        "objects": objects,
                    }
                },
            }
        }
        p = out / f"{int(EPOCH + t)}_{round((t % 1) * 1e9):09d}_{lidar}.json"
        p.write_text(json.dumps(doc))
        files.append(p)
    return files


def offset_start(site_dir: Path, heading_deg: float = 20.0, height_m: float = 1.0) -> None:
    """Give each camera of an imported site a deliberately wrong ``initial:`` (the truth's
    heading turned by ``heading_deg``, its height off by ``height_m``, its pitch), as an
    installer who knows the camera only roughly would."""
    import yaml

    from roadsync.io import read_cameras_json

    truth = read_cameras_json(site_dir / "truth" / "cameras.json")
    site = yaml.safe_load((site_dir / "site.yaml").read_text())
    for c in site["cameras"]:
        t = truth[c["id"]]
        c["initial"] = {
            "heading_deg": (t.heading_deg + heading_deg) % 360.0,
            "height_m": t.height_m + height_m,
            "pitch_deg": t.pitch_deg,
        }
    (site_dir / "site.yaml").write_text(yaml.safe_dump(site, sort_keys=False))


__all__ = [
    "LABELS",
    "PUBLISHED_ANCHORS",
    "REAL",
    "TUMTRAF",
    "base_boxes",
    "offset_start",
    "write_frames",
]
