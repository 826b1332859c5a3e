"""The ``roadsync`` command: thin shells that parse arguments, call the library, print.

Sub-commands register themselves below; each imports its heavy modules inside the
function so that ``roadsync --help`` stays fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import typer

if TYPE_CHECKING:
    from roadsync.io.outputs import OutputFolder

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
    init: str = typer.Option("", help="Model file to fine-tune from; default: random weights."),
    roll_weight: float = typer.Option(1.0, help="Weight of the roll term (paper: 1)."),
) -> None:
    """Train the single-image calibration network on synthetic road scenes (calib extra)."""
    import logging

    _need_calib_extra()

    from roadsync.calib.train import TrainConfig, train

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    cfg = TrainConfig(
        backbone=backbone,
        short_side=short_side,
        max_long_side=max_long_side,
        batch_size=batch_size,
        minutes=minutes,
        pool_size=pool_size,
        lr=lr,
        threads=threads,
        seed=seed,
        out=out,
        init=init,
        loss_weights=(1.0, roll_weight, 1.0),
    )
    meta = train(cfg)
    typer.echo(f"wrote {out} after {meta['steps']} steps in {meta['train_s']} s")


@app.command("calibrate-image")
def calibrate_image(
    image: str = typer.Argument(..., help="One frame of the camera (jpg, png)."),
    model: str | None = typer.Option(
        None, help="Model file or SPEC CamCalib checkpoint; default: the shipped model."
    ),
    out: str | None = typer.Option(
        None, help="Image to write with the horizon drawn; default IMAGE.horizon.jpg"
    ),
) -> None:
    """Estimate pitch, roll, vfov and focal length from one image (calib extra)."""
    from pathlib import Path

    _need_calib_extra()

    import cv2
    import numpy as np

    from roadsync.calib.infer import draw_horizon, estimate_from_image

    bgr = cv2.imread(image, cv2.IMREAD_COLOR)
    if bgr is None:
        typer.echo(f"error: {image}: cannot be read as an image", err=True)
        raise typer.Exit(2)
    rgb = np.ascontiguousarray(bgr[..., ::-1], dtype=np.uint8)
    est = estimate_from_image(rgb, model)
    typer.echo(
        f"pitch_deg: {est.pitch_deg:.2f}\nroll_deg: {est.roll_deg:.2f}\n"
        f"vfov_deg: {est.vfov_deg:.2f}\nfocal_px: {est.focal_px:.1f}"
    )
    (_, left), (_, right) = est.horizon_px()
    typer.echo(f"horizon_row_px: left {left:.1f}, right {right:.1f}")
    target = Path(out) if out else Path(image).with_suffix(".horizon.jpg")
    cv2.imwrite(str(target), draw_horizon(rgb, est)[..., ::-1])
    typer.echo(f"horizon drawn in {target}")


@app.command()
def simulate(
    out: str = typer.Option(..., "--out", help="Folder to write the site into."),
    seed: int = typer.Option(0, "--seed", help="Random seed; the same seed, the same scene."),
    preset: str = typer.Option(
        "default", "--preset", help="one of roadsync.sim.PRESETS, e.g. default, real-tracker"
    ),
    duration: float | None = typer.Option(None, "--duration", help="Scene length in seconds."),
) -> None:
    """Generate a scene with known ground truth and write it as a site folder."""
    from pathlib import Path

    from roadsync.sim import PRESETS, simulate_to

    if preset not in PRESETS:
        raise typer.BadParameter(
            f"expected one of {', '.join(sorted(PRESETS))}, got {preset!r}", param_hint="--preset"
        )
    site = simulate_to(out, preset=preset, seed=seed, duration_s=duration)
    for path in sorted(p for p in Path(site).parent.rglob("*") if p.is_file()):
        typer.echo(str(path))


def _need_calib_extra() -> None:
    import importlib.util

    missing = [m for m in ("torch", "torchvision", "cv2") if importlib.util.find_spec(m) is None]
    if missing:
        typer.echo(
            f"error: needs {', '.join(missing)}: pip install 'roadsync[calib]' "
            "opencv-python-headless",
            err=True,
        )
        raise typer.Exit(2)


def _fail(exc: Exception) -> None:
    from rich.console import Console

    # soft_wrap: a long path is printed whole (not folded or cut with an ellipsis)
    Console(stderr=True, soft_wrap=True).print(f"[bold red]error:[/] {exc}", highlight=False)
    raise typer.Exit(2)


def _os_error(exc: OSError, default: str) -> Exception:
    """An operating-system error (a path that is a file, a folder not writable, ...) as an
    input error naming the path."""
    from roadsync.errors import InputError

    return InputError(
        f"cannot use this path ({exc.strerror or exc})", file=str(exc.filename or default)
    )


def _fmt(x: object, nd: int = 2) -> str:
    return "-" if not isinstance(x, int | float) or x != x else f"{x:.{nd}f}"


EXIT_OK, EXIT_BAD_INPUT, EXIT_NONE_SYNCHRONISED, EXIT_SOME_FAILED = 0, 2, 3, 4

SYNC_HELP = """Synchronise every camera of a site in parallel; write DIR/cameras.json.

Each run is built apart and published in one step (DIR/current, with DIR/cameras.json,
metrics.json, diagnostics/, report.html and report/ links into it); the run before is
kept as DIR/previous; a second run into DIR is refused while one is running.

Exit codes: 0 every camera synchronised (ok or degraded); 4 some cameras failed (the
others published; a failed camera's earlier calibration kept under cameras.json's
'history'); 3 no camera synchronised (the previous outputs kept, this run in
DIR/rejected); 2 bad input, an unusable output folder (a full disk, another run
writing it): nothing changed.
"""


@app.command("sync", help=SYNC_HELP)
def sync_cmd(
    site_file: str = typer.Argument(..., help="The site file (site.yaml)."),
    out: str = typer.Option(..., "--out", help="Folder for cameras.json, metrics.json, ..."),
    method: str = typer.Option("roadsync", "--method", help="roadsync (default) | paper"),
    jobs: int | None = typer.Option(None, "--jobs", help="Worker processes (default: cores)."),
    detector: str | None = typer.Option(
        None, "--detector", help="YOLOX ONNX model, for cameras given as video."
    ),
    report: bool = typer.Option(True, "--report/--no-report", help="Write DIR/report.html."),
    strict: bool = typer.Option(
        False, "--strict", help="Refuse any degenerate camera row (default: up to 1 % dropped)."
    ),
    allow_outside_paths: bool = typer.Option(
        False,
        "--allow-outside-paths",
        help="Allow relative paths of the site file that lead out of its folder ('..').",
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log the inputs' paths, ..."),
) -> None:
    from rich.console import Console

    from roadsync.errors import RoadsyncError
    from roadsync.io.outputs import OutputFolder

    if method not in ("roadsync", "paper"):
        raise typer.BadParameter("expected roadsync or paper", param_hint="--method")
    _logging(verbose)
    folder = OutputFolder(out)
    try:
        folder.acquire()  # a second run into the same folder is refused at once
        try:
            result, paths = _sync_into(
                folder, site_file, method, jobs, detector, report, strict, allow_outside_paths
            )
        finally:
            folder.release()
    except RoadsyncError as exc:
        _fail(exc)
    except OSError as exc:
        _fail(_os_error(exc, out))
    console = Console()
    console.print(_sync_table(result, method))
    synced = [o for o in result.outcomes.values() if o.status != "failed"]
    if not synced:
        kept = "the previous outputs are kept" if "rejected" in paths else "nothing earlier"
        console.print(
            f"[bold red]no camera was synchronised[/]: {kept}; this run's outputs are in "
            f"{paths['run']}",
            highlight=False,
        )
        raise typer.Exit(EXIT_NONE_SYNCHRONISED)
    console.print(
        f"wrote {paths['cameras']} and {paths['metrics']}"
        + (f", report {paths['report']}" if "report" in paths else "")
        + f" (run {paths['run'].name})"
    )
    if len(synced) < len(result.outcomes):
        console.print(
            f"{len(result.outcomes) - len(synced)} of {len(result.outcomes)} cameras failed "
            "(see 'failed' in cameras.json)"
        )
        raise typer.Exit(EXIT_SOME_FAILED)


def _logging(verbose: bool) -> None:
    import logging

    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(message)s"
    )


def _sync_into(
    folder: OutputFolder,
    site_file: str,
    method: str,
    jobs: int | None,
    detector: str | None,
    report: bool,
    strict: bool,
    allow_outside_paths: bool,
) -> tuple[Any, dict[str, Any]]:
    """Load, synchronise and publish one run into the (locked) output folder."""
    from pathlib import Path

    from rich.progress import Progress

    from roadsync.io.site import load_site
    from roadsync.sync import SyncConfig, sync_site, write_outputs

    site = load_site(site_file, allow_outside_paths=allow_outside_paths)
    with Progress(transient=True) as bar:
        task = bar.add_task("synchronising cameras", total=len(site.cameras))
        result = sync_site(
            site,
            SyncConfig(method=method),
            jobs=jobs,
            detector=detector,
            on_done=lambda _o: bar.advance(task),
            strict=strict,
        )
    result.extra["site_file"] = str(Path(site_file).resolve())
    result.extra["inputs"] = {k: str(v) for k, v in site.input_paths().items()}
    if allow_outside_paths:
        result.extra["allow_outside_paths"] = True
    paths = write_outputs(result, folder, report=report, site_file=site_file, progress=True)
    return result, paths


def _sync_table(result: object, method: str) -> object:
    """The per-camera result table of a sync."""
    from rich.table import Table

    r: Any = result
    table = Table(title=f"{r.site}: {method} method, {r.seconds:.1f} s, {r.jobs} jobs")
    for col in ("camera", "status", "tracks", "RMSE-D m", "RMSE-A deg", "RMSE-L m", "note"):
        table.add_column(col)
    for cid, o in r.outcomes.items():
        f = o.fit
        a, b = f.get("after", {}), f.get("before", {})
        table.add_row(
            cid,
            f.get("status", "?"),
            str(f.get("matched_tracks", "-")),
            f"{_fmt(b.get('rmse_d_m'))} -> {_fmt(a.get('rmse_d_m'))}",
            f"{_fmt(b.get('rmse_a_deg'))} -> {_fmt(a.get('rmse_a_deg'))}",
            f"{_fmt(b.get('rmse_l_m'))} -> {_fmt(a.get('rmse_l_m'))}",
            f.get("reason") or "; ".join(f.get("reasons", [])),
        )
    return table


def _no_camera(cams_file: object, camera: str, path: str) -> Exception:
    """Why ``camera`` of a cameras.json cannot localise: it failed (its stored reason,
    and whether an earlier calibration is kept), or there is no such camera."""
    from roadsync.errors import InputError

    f: Any = cams_file
    if camera in f.failed:
        fit = f.failed[camera]
        reason = fit.get("reason") or "; ".join(fit.get("reasons") or []) or "no reason stored"
        msg = f"camera {camera!r} failed in the run that wrote this file: {reason}"
        earlier = [h.get("from_run") for h in f.history.get(camera, []) if h.get("from_run")]
        if earlier:
            msg += f" (its earlier calibration, from run {earlier[0]}, is kept under 'history')"
        return InputError(msg, file=path, column="failed")
    usable = ", ".join(f.cameras) or "none"
    failed = f"; failed: {', '.join(f.failed)}" if f.failed else ""
    return InputError(
        f"no camera {camera!r} (usable cameras: {usable}{failed})", file=path, column="cameras"
    )


_LOCALIZE_TEXT = """Localise new detections of one calibrated camera (lat/lon of footprint centres).

One output row per input row, in the input's order: timestamp, track_id, lat, lon,
then the localiser's other columns (east_m, north_m, flag, ...); a row that cannot be
placed (a box wholly outside the image, of zero size, or above the horizon) has empty
lat/lon and says why in the column 'flag'. The output is CSV, or Parquet for --out
*.parquet, written whole or not at all.

The file streams through in chunks (--chunk-rows), each localised with the rows of
--context-s seconds before it and --lookahead-s after it (and the first --context-s
seconds of each track that goes on), so that every row has its track's neighbours on
both sides; this needs the rows roughly in time order, as trackers write them. A file
with a row more than --context-s earlier than a row above it (a file sorted by track) is
localised as one whole table instead (memory grows with the file; a note says so).

Exit code 2: bad input, a failed camera.
"""
# paragraphs as one line each: the terminal wraps them
LOCALIZE_HELP = "\n\n".join(" ".join(par.split()) for par in _LOCALIZE_TEXT.split("\n\n"))


@app.command(help=LOCALIZE_HELP)
def localize(
    cameras: str = typer.Option(..., "--cameras", help="cameras.json from roadsync sync."),
    camera: str = typer.Option(..., "--camera", help="Camera id in cameras.json."),
    tracks: str = typer.Option(..., "--tracks", help="Camera tracks (CSV, Parquet, MOT .txt)."),
    out: str = typer.Option(
        ..., "--out", help="Output (.csv, or .parquet): timestamp, track_id, lat, lon, ..."
    ),
    fps: float | None = typer.Option(None, "--fps", help="Frame rate, for MOT text files."),
    start_time: float | None = typer.Option(None, "--start-time", help="Time of MOT frame 1."),
    chunk_rows: int = typer.Option(
        500_000, "--chunk-rows", min=1, help="Rows read and localised at a time."
    ),
    context_s: float = typer.Option(
        60.0, "--context-s", min=0.0, help="Seconds of earlier rows localised with each chunk."
    ),
    lookahead_s: float | None = typer.Option(
        None,
        "--lookahead-s",
        min=0.0,
        help="Seconds of rows held back for the next chunk (default 60; 0 with --causal).",
    ),
    causal: bool = typer.Option(
        False, "--causal", help="No look-ahead: each row from the rows before it (live use)."
    ),
    per_box: bool = typer.Option(
        False, "--per-box", help="Each box on its own, not smoothed along its track."
    ),
    sizes: str = typer.Option(
        "kind",
        "--sizes",
        help="A track without a known class: 'kind' (the typical size of the likeliest of "
        "car, van, truck, bus), 'fitted' (the size fitted to its boxes) or 'none' (a car's).",
    ),
) -> None:
    from pathlib import Path

    from roadsync.errors import InputError, OutputError, RoadsyncError
    from roadsync.io.cameras_json import read_cameras_file
    from roadsync.io.stream import LOOKAHEAD_S, localize_stream

    try:
        if Path(out).is_dir():
            raise OutputError(f"--out {out} is a folder; expected a file to write (.csv)")
        cams = read_cameras_file(cameras)
        if camera not in cams.cameras:
            raise _no_camera(cams, camera, cameras)
        options: dict[str, Any] = {}
        if sizes not in ("kind", "fitted", "none"):
            raise InputError(f"--sizes: expected kind, fitted or none, got {sizes!r}")
        if causal and per_box:
            raise InputError("--causal and --per-box: choose one (per box has no look-ahead)")
        if per_box:
            options["smooth"] = False
        if sizes != "kind":
            options["sizes"] = sizes
        if causal:
            options["causal"] = True
            if not _accepts("causal"):
                raise InputError("this roadsync's localiser has no causal mode (--causal)")
        ahead = lookahead_s if lookahead_s is not None else 0.0 if causal else LOOKAHEAD_S
        summary = localize_stream(
            cams.cameras[camera],
            tracks,
            out,
            fps=fps,
            start_time=start_time,
            chunk_rows=chunk_rows,
            context_s=context_s,
            lookahead_s=ahead,
            **options,
        )
    except RoadsyncError as exc:
        _fail(exc)
    except OSError as exc:
        _fail(_os_error(exc, out))
    if summary.whole_file:
        typer.echo(f"note: {tracks}: {summary.whole_file}", err=True)
    typer.echo(f"wrote {out}: {summary.rows} rows, {summary.localised} localised")


def _accepts(keyword: str) -> bool:
    """Whether the localiser takes the keyword option."""
    import inspect

    from roadsync.sync import localize_tracks

    params = inspect.signature(localize_tracks).parameters
    return keyword in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def _demo_table(method: str, res: dict) -> object:
    """One method's demo results: a column per camera, a row per figure."""
    from rich.table import Table

    fit, truth = res["fit"], res["truth"]
    cams = list(fit)
    table = Table(title=f"{method} method ({res['seconds']:.1f} s): before → after")
    table.add_column("")
    for cid in cams:
        table.add_column(cid, no_wrap=True)
    for label, key in (
        ("RMSE-D m", "rmse_d_m"),
        ("RMSE-A °", "rmse_a_deg"),
        ("RMSE-L m", "rmse_l_m"),
    ):
        table.add_row(
            label,
            *[
                f"{_fmt(fit[c].get('before', {}).get(key), 1)}→"
                f"{_fmt(fit[c].get('after', {}).get(key))}"
                for c in cams
            ],
        )
    table.add_row(
        "truth m",
        *[
            f"{_fmt(truth[c].get('truth_before_rmse_m'), 1)}→{_fmt(truth[c].get('truth_rmse_m'))}"
            for c in cams
        ],
    )
    table.add_row("oracle m", *[_fmt(truth[c].get("oracle_rmse_m")) for c in cams])
    table.add_row(
        "assoc.", *[_fmt(truth[c].get("association", {}).get("precision"), 3) for c in cams]
    )
    table.add_row("status", *[str(fit[c].get("status", "?")) for c in cams])
    return table


@app.command()
def demo(
    out: str = typer.Option("roadsync-demo", "--out", help="Folder for the scene and outputs."),
    seed: int = typer.Option(0, "--seed", help="Scene seed."),
    jobs: int | None = typer.Option(None, "--jobs", help="Worker processes (default: cores)."),
    paper: bool = typer.Option(True, "--paper/--no-paper", help="Also run the paper's method."),
    report: bool = typer.Option(True, "--report/--no-report", help="Write report.html files."),
) -> None:
    """Simulate the default intersection, synchronise it, print the result table."""
    from rich.console import Console

    from roadsync.demo import run_demo

    console = Console()
    with console.status("simulating and synchronising the default intersection ..."):
        summary = run_demo(out, seed=seed, jobs=jobs, compare_paper=paper, report=report)
    for method, res in summary["methods"].items():
        console.print(_demo_table(method, res))
    console.print(
        f"RMSE-D/A/L: against the matched LiDAR positions. truth: RMSE of "
        f"footprint centres within 60 m of the camera against the generator's truth; "
        f"oracle: the same localiser given the true camera; assoc.: share of "
        f"camera-LiDAR pairs that are the same vehicle.\n"
        f"outputs in {out}/roadsync and {out}/paper"
        f"{' (report.html in each)' if report else ''}; "
        f"total {summary['seconds']:.1f} s"
    )


@app.command("report")
def report(
    out_dir: str = typer.Argument(..., help="Folder that roadsync sync wrote (cameras.json, ...)."),
    site: str | None = typer.Option(
        None, "--site", help="The site file, for trajectories; default: metrics.json's site_file."
    ),
) -> None:
    """Rebuild DIR/report.html (and its PNGs in DIR/report/) from the outputs of a sync."""
    from roadsync.errors import RoadsyncError
    from roadsync.report import build_report

    try:
        page = build_report(out_dir, site)
    except RoadsyncError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    except OSError as exc:
        typer.echo(f"error: {_os_error(exc, out_dir)}", err=True)
        raise typer.Exit(code=2) from exc
    typer.echo(f"report written to {page}")
