"""The ``roadsync`` command: thin shells that parse arguments, call the library, print.

Sub-commands register themselves below; each imports its heavy modules inside the
function so that ``roadsync --help`` stays fast.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="roadsync",
    help="Put every roadside camera of a site into one global (WGS84) frame.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """roadsync: parallel spatial synchronisation of roadside cameras."""


def main() -> None:
    """Entry point of the console script."""
    app()


# --- sub-commands -----------------------------------------------------------------------


@app.command("track")
def track(
    video: str = typer.Argument(..., help="Video file (mp4, avi, ...) or a folder of frames."),
    detector: str = typer.Option(
        ..., "--detector", help="YOLOX ONNX model (.onnx), or 'package.module:factory'."
    ),
    out: str = typer.Option(..., "--out", help="Camera tracks to write (.csv or .parquet)."),
    fps: float | None = typer.Option(
        None, "--fps", help="Frames per second; default: the container's timestamps."
    ),
    start_time: float = typer.Option(
        0.0, "--start-time", help="Timestamp of the first frame, seconds."
    ),
) -> None:
    """Detect and track the vehicles of a video; write camera tracks (needs roadsync[video])."""
    from roadsync.errors import RoadsyncError

    try:
        from roadsync.video import track_video, write_tracks

        tracks = track_video(video, detector, fps=fps, start_time=start_time, progress=True)
        path = write_tracks(tracks, out)
    except RoadsyncError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    except ImportError as exc:
        typer.echo(f"error: {exc}; pip install 'roadsync[video]'", err=True)
        raise typer.Exit(code=2) from exc
    n_tracks = tracks["track_id"].nunique()
    typer.echo(f"{len(tracks)} boxes in {n_tracks} tracks written to {path}")
