"""``roadsync export DIR --format F --out PATH``: write, read back, check, report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from roadsync.errors import RoadsyncError
from roadsync.export.common import Readback
from roadsync.export.frames import ExportSite, load_export_site

__all__ = ["FORMATS", "export_site", "read_export", "run_export"]

FORMATS = ("openlabel", "ros", "dair-v2x", "opencv-yaml", "geojson")


def read_export(fmt: str, path: str | Path) -> Readback:
    """An export of ``fmt`` read back (not for geojson: see ``read_geojson``)."""
    if fmt == "openlabel":
        from roadsync.export.openlabel import read_openlabel

        return read_openlabel(path)
    if fmt == "ros":
        from roadsync.export.ros import read_ros

        return read_ros(path)
    if fmt == "dair-v2x":
        from roadsync.export.dair_v2x import read_dair_v2x

        return read_dair_v2x(path)
    if fmt == "opencv-yaml":
        from roadsync.export.opencv_yaml import read_opencv_yaml

        return read_opencv_yaml(path)
    raise RoadsyncError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")


def export_site(
    site: ExportSite,
    fmt: str,
    out: str | Path,
    tracks: str | Path | None = None,
    max_range_m: float = 200.0,
    convention: str = "tumtraf",
) -> dict[str, Any]:
    """Write ``site`` as ``fmt`` to ``out``, read it back and check it
    (:mod:`roadsync.export.roundtrip`); the check's figures. ``convention``: the
    OpenLABEL poses' (``tumtraf`` or ``standard``, :mod:`roadsync.export.openlabel`)."""
    from roadsync.export import roundtrip

    if tracks is not None and fmt != "geojson":
        raise RoadsyncError("--tracks goes with --format geojson")
    if fmt == "geojson":
        from roadsync.export.geojson import read_geojson, write_geojson

        write_geojson(site, out, tracks, max_range_m)
        return roundtrip.check_geojson(site, read_geojson(out))
    if fmt == "openlabel":
        from roadsync.export.openlabel import write_openlabel

        write_openlabel(site, out, convention=convention)
    elif fmt == "ros":
        from roadsync.export.ros import write_ros

        write_ros(site, out)
    elif fmt == "dair-v2x":
        from roadsync.export.dair_v2x import write_dair_v2x

        write_dair_v2x(site, out)
    elif fmt == "opencv-yaml":
        from roadsync.export.opencv_yaml import write_opencv_yaml

        write_opencv_yaml(site, out)
    else:
        raise RoadsyncError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    return roundtrip.check_readback(site, read_export(fmt, out))


def parse_origin(origin: str | None) -> tuple[float, float] | None:
    if not origin:
        return None
    try:
        lat, lon = (float(x) for x in origin.split(","))
    except ValueError:
        raise RoadsyncError(f"--origin: expected LAT,LON, got {origin!r}") from None
    return lat, lon


def run_export(
    folder: str,
    fmt: str,
    out: str,
    frame: str,
    origin: str | None,
    alt_m: float,
    tracks: str | None,
    max_range_m: float,
    convention: str = "tumtraf",
) -> tuple[Path, dict[str, Any]]:
    if fmt not in FORMATS:
        raise RoadsyncError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if convention not in ("tumtraf", "standard"):
        raise RoadsyncError(
            f"--openlabel-convention: expected tumtraf or standard, got {convention!r}"
        )
    site = load_export_site(folder, frame, parse_origin(origin), alt_m)
    return Path(out), export_site(site, fmt, out, tracks, max_range_m, convention)


EXPORT_HELP = """Write a synchronised site (DIR: a roadsync sync output, cameras.json and an
optional sensors.json) in another tool's format, read it back and check it.

Formats: openlabel (ASAM OpenLABEL 1.0 coordinate_systems and streams, one JSON file;
--openlabel-convention tumtraf, the default, writes a camera's pose_wrt_parent as the
dataset does, parent -> camera, standard as the camera's pose in its parent),
ros (a folder: CameraInfo YAML per camera, tf_static.yaml), dair-v2x (a folder:
calib/camera_intrinsic, virtuallidar_to_camera, virtuallidar_to_world), opencv-yaml
(cv2.FileStorage YAML), geojson (positions, headings, view footprints; --tracks adds the
vehicles of a roadsync localize output). --frame enu: a WGS84-anchored ENU frame at
--origin (default: the cameras' mean position), exact; --frame utm: the origin's UTM zone
(pyproj). Exit code 2 on bad input or an output that cannot be written."""
EXPORT_HELP = "\n\n".join(" ".join(p.split()) for p in EXPORT_HELP.split("\n\n"))


def export_command(
    folder: str,
    fmt: str,
    out: str,
    frame: str = "enu",
    origin: str | None = None,
    alt_m: float = 0.0,
    tracks: str | None = None,
    max_range_m: float = 200.0,
    convention: str = "tumtraf",
) -> None:
    """The body of ``roadsync export`` (registered in ``roadsync.cli``)."""
    import typer

    try:
        path, check = run_export(
            folder, fmt, out, frame, origin, alt_m, tracks, max_range_m, convention
        )
    except RoadsyncError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    except OSError as exc:
        typer.echo(f"error: cannot use {exc.filename or out} ({exc.strerror or exc})", err=True)
        raise typer.Exit(code=2) from exc
    if fmt == "geojson":
        typer.echo(
            f"wrote {path}: positions within {check['max_position_deg']:.1e} deg, footprints "
            f"within {check['max_footprint_reprojection_px']:.1e} px of roadsync's cameras"
        )
    else:
        rp = check["max_reprojection_px"]
        typer.echo(
            f"wrote {path} ({frame}): read back, max |R^T R - I| {check['max_RtR_minus_I']:.1e}, "
            f"|det - 1| {check['max_det_error']:.1e}, reprojection within "
            f"{'-' if rp is None else f'{rp:.2e}'} px of roadsync"
            + (" (UTM: the map projection's scale over the view)" if frame == "utm" else "")
        )
