"""``roadsync import tumtraf|dair-v2x INPUT... --out SITE``: a dataset as a site folder."""

from __future__ import annotations

from pathlib import Path

from roadsync.errors import RoadsyncError

__all__ = ["DATASETS", "IMPORT_HELP", "import_command"]

DATASETS = ("tumtraf", "dair-v2x")

IMPORT_HELP = """Turn a dataset's labels and calibration into a site folder of the data
contract (site.yaml, lidar-1.csv: reference tracks from the 3D labels, <camera>.csv:
camera tracks from the 2D labels or the 3D labels projected through the calibration,
truth/cameras.json: the dataset's calibration, import.json), to run roadsync sync on it.

tumtraf LABELS...: OpenLABEL label files or folders of them (one frame a file, as the
dataset ships them); cameras from --calib (the dev-kit's camera JSON) or the labels'
streams. Site s110 is georeferenced by its published position; other frames need --origin.
dair-v2x FOLDER: an infrastructure-side folder with data_info.json (V2X-Seq: labels with
track_id); --origin is required. --origin LAT,LON[,HEADING]: the labels' anchor frame's
origin and the heading of its x axis (clockwise from north, default 90). Exit code 2 on
bad input (the file and the key or row named); nothing is written then."""
IMPORT_HELP = "\n\n".join(" ".join(p.split()) for p in IMPORT_HELP.split("\n\n"))


def import_command(
    dataset: str,
    inputs: list[str],
    out: str,
    calib: list[str] | None = None,
    lidar: str | None = None,
    anchor: str | None = None,
    origin: str | None = None,
    boxes: str = "auto",
    intrinsics: bool = True,
    initial: str = "none",
    all_classes: bool = False,
    camera_id: str = "cam-1",
    name: str | None = None,
) -> None:
    """The body of ``roadsync import`` (registered in ``roadsync.cli``)."""
    import typer

    from roadsync.importers.common import parse_origin

    try:
        if dataset == "tumtraf":
            from roadsync.importers.tumtraf import import_tumtraf

            path = import_tumtraf(
                inputs,
                out,
                calib,
                lidar,
                anchor,
                parse_origin(origin),
                boxes,
                intrinsics,
                all_classes,
                name,
                initial,
            )
        elif dataset == "dair-v2x":
            from roadsync.importers.dair_v2x import import_dair_v2x

            if len(inputs) != 1:
                raise RoadsyncError("dair-v2x takes one folder (with data_info.json)")
            path = import_dair_v2x(
                inputs[0],
                out,
                parse_origin(origin),
                camera_id,
                boxes,
                intrinsics,
                all_classes,
                name,
                initial,
            )
        else:
            raise RoadsyncError(f"expected a dataset of {', '.join(DATASETS)}, got {dataset!r}")
    except RoadsyncError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    except OSError as exc:
        typer.echo(f"error: cannot use {exc.filename or out} ({exc.strerror or exc})", err=True)
        raise typer.Exit(code=2) from exc
    typer.echo(f"wrote the site {Path(path) / 'site.yaml'} (truth: {Path(path) / 'truth'})")
