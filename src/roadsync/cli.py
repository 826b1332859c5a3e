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
    """Detect and track the vehicles of a video; write camera tracks (needs the video extra)."""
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


@app.command("calib-train")
def calib_train(
    out: str = typer.Option("calib_model.pt", help="Model file to write (.pt, plus a .json)."),
    backbone: str = typer.Option("resnet18", help="resnet18, resnet34, resnet50 or resnet101."),
    minutes: float = typer.Option(40.0, help="Wall-clock budget of the training loop."),
    short_side: int = typer.Option(112, help="Input short side in pixels (a model attribute)."),
    max_long_side: int = typer.Option(200, help="Input long side at most, pixels."),
    batch_size: int = typer.Option(16),
    pool_size: int = typer.Option(2000, help="Rendered synthetic scenes kept in memory."),
    lr: float = typer.Option(1e-3),
    threads: int = typer.Option(1, help="CPU threads for torch."),
    seed: int = typer.Option(0),
) -> None:
    """Train the single-image calibration network on synthetic road scenes (calib extra)."""
    import logging

    _need_calib_extra()

    from roadsync.calib.train import TrainConfig, train

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    cfg = TrainConfig(backbone=backbone, short_side=short_side, max_long_side=max_long_side,
                      batch_size=batch_size, minutes=minutes, pool_size=pool_size, lr=lr,
                      threads=threads, seed=seed, out=out)
    meta = train(cfg)
    typer.echo(f"wrote {out} after {meta['steps']} steps in {meta['train_s']} s")


@app.command("calibrate-image")
def calibrate_image(
    image: str = typer.Argument(..., help="One frame of the camera (jpg, png)."),
    model: str | None = typer.Option(
        None, help="Model file or SPEC CamCalib checkpoint; default: the shipped model."),
    out: str | None = typer.Option(
        None, help="Image to write with the horizon drawn; default IMAGE.horizon.jpg"),
) -> None:
    """Estimate pitch, roll, vfov and focal length from one image (calib extra)."""
    from pathlib import Path

    _need_calib_extra()

    import cv2

    from roadsync.calib.infer import draw_horizon, estimate_from_image

    est = estimate_from_image(image, model)
    typer.echo(f"pitch_deg: {est.pitch_deg:.2f}\nroll_deg: {est.roll_deg:.2f}\n"
               f"vfov_deg: {est.vfov_deg:.2f}\nfocal_px: {est.focal_px:.1f}")
    target = Path(out) if out else Path(image).with_suffix(".horizon.jpg")
    bgr = cv2.imread(image, cv2.IMREAD_COLOR)
    cv2.imwrite(str(target), draw_horizon(bgr[..., ::-1], est)[..., ::-1])
    typer.echo(f"horizon drawn in {target}")


@app.command()
def simulate(
    out: str = typer.Option(..., "--out", help="Folder to write the site into."),
    seed: int = typer.Option(0, "--seed", help="Random seed; the same seed, the same scene."),
    preset: str = typer.Option(
        "default", "--preset", help="default | rotated | clock-offset | highway | long-focus"),
    duration: float | None = typer.Option(None, "--duration", help="Scene length in seconds."),
) -> None:
    """Generate a scene with known ground truth and write it as a site folder."""
    from pathlib import Path

    from roadsync.sim import PRESETS, simulate_to

    if preset not in PRESETS:
        raise typer.BadParameter(f"expected one of {', '.join(sorted(PRESETS))}, got {preset!r}",
                                 param_hint="--preset")
    site = simulate_to(out, preset=preset, seed=seed, duration_s=duration)
    for path in sorted(p for p in Path(site).parent.rglob("*") if p.is_file()):
        typer.echo(str(path))


def _need_calib_extra() -> None:
    import importlib.util

    missing = [m for m in ("torch", "torchvision", "cv2") if importlib.util.find_spec(m) is None]
    if missing:
        typer.echo(f"error: needs {', '.join(missing)}: pip install 'roadsync[calib]' "
                   "opencv-python-headless", err=True)
        raise typer.Exit(2)
