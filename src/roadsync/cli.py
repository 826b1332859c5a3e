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


CALIBRATE_IMAGE_HELP = """Estimate pitch, roll, vfov and focal length of a camera from one image.

--method geometric (the default; needs OpenCV): from the vanishing points of the image's
line segments (posts and building edges: the vertical; road markings, kerbs, gantries: the
horizon), principal point at the image centre unless --principal-point, square pixels, no
lens distortion. --method network: the single-image calibration network (the shipped model,
or --model: a roadsync model file or a SPEC CamCalib checkpoint; calib extra).

Prints pitch_deg, roll_deg, vfov_deg, focal_px and their 1-sigma pitch_sigma_deg,
roll_sigma_deg, vfov_sigma_deg, focal_sigma_px (--json: one JSON object with these keys and
method, focal_status, status, reason, width, height, principal_point_px, horizon_px and,
geometric only, vanishing_points). Where the image does not determine the focal length (a
level camera, lines parallel to the image plane) focal_px, vfov_deg and their sigmas are
null, focal_status is 'undetermined' and reason says why; pitch is then given at a nominal
50-degree vfov with a sigma that covers every vfov from 10 to 130 degrees. The network gives
no sigmas (null). Conventions: pitch positive looking down, roll positive when the image
appears rotated clockwise, vfov from the image height.

Writes nothing unless --draw OUT.jpg (segments coloured by vanishing point, the vanishing
points inside the image, the horizon). Exit codes: 0 estimated, 2 bad input (an unreadable
image, a bad option, a drawing that cannot be written), 3 no estimate (no vertical vanishing
point found; the JSON says so).
"""


# paragraphs as one line each: the terminal wraps them
CALIBRATE_IMAGE_HELP = "\n\n".join(
    " ".join(par.split()) for par in CALIBRATE_IMAGE_HELP.split("\n\n")
)


@app.command("calibrate-image", help=CALIBRATE_IMAGE_HELP)
def calibrate_image(
    image: str = typer.Argument(..., help="One frame of the camera (jpg, png)."),
    method: str = typer.Option("geometric", "--method", help="geometric or network."),
    model: str | None = typer.Option(
        None, help="--method network: model file or SPEC CamCalib checkpoint (default: shipped)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    draw: str | None = typer.Option(
        None, "--draw", help="Image to write with the estimate drawn (nothing written without)."
    ),
    principal_point: str | None = typer.Option(
        None, "--principal-point", help="CX,CY in pixels (geometric; default: image centre)."
    ),
    focal_px: float | None = typer.Option(
        None, "--focal-px", help="A known focal length in pixels to hold fixed (geometric)."
    ),
    lens: str = typer.Option(
        "none",
        "--lens",
        help="geometric: none (a pinhole) or estimate (one radial lens parameter from the "
        "segments first; reported under 'lens').",
    ),
) -> None:
    import json

    from roadsync.errors import RoadsyncError

    if method not in ("geometric", "network"):
        raise typer.BadParameter(
            f"expected geometric or network, got {method!r}", param_hint="--method"
        )
    if method == "geometric" and model is not None:
        raise typer.BadParameter("--model needs --method network", param_hint="--model")
    if lens not in ("none", "estimate"):
        raise typer.BadParameter(f"expected none or estimate, got {lens!r}", param_hint="--lens")
    if method == "network" and (
        principal_point is not None or focal_px is not None or lens != "none"
    ):
        raise typer.BadParameter(
            "--principal-point, --focal-px and --lens are for --method geometric",
            param_hint="--method",
        )
    pp = _principal_point(principal_point)
    _need_calib_extra(("cv2",) if method == "geometric" else ("torch", "torchvision", "cv2"))
    try:
        rgb = _read_calib_image(image)
        if method == "geometric":
            result, drawn = _calibrate_geometric(rgb, pp, focal_px, draw is not None, lens)
        else:
            result, drawn = _calibrate_network(rgb, model, draw is not None)
        if draw is not None and drawn is not None:
            _write_drawing(draw, drawn)
    except RoadsyncError as exc:
        _fail(exc)
    if as_json:
        typer.echo(json.dumps(result))
    else:
        _print_calibration(result)
        if draw is not None:
            typer.echo(f"drawn in {draw}")
    if result.get("status") != "ok":
        raise typer.Exit(3)


def _principal_point(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        cx, cy = (float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"expected CX,CY in pixels, got {text!r}", param_hint="--principal-point"
        ) from None
    return cx, cy


def _read_calib_image(image: str) -> Any:
    from pathlib import Path

    import cv2
    import numpy as np

    from roadsync.errors import InputError

    if not Path(image).is_file():
        raise InputError("no such image file", file=image)
    bgr = cv2.imread(image, cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(
            "cannot be read as an image (missing, unreadable or not an image)", file=image
        )
    return np.ascontiguousarray(bgr[..., ::-1], dtype=np.uint8)


def _calibrate_geometric(
    rgb: Any,
    pp: tuple[float, float] | None,
    focal_px: float | None,
    want_drawing: bool,
    lens: str = "none",
) -> tuple[dict[str, Any], Any]:
    from roadsync.calib.geometric import GeometricConfig, draw_geometric, estimate_geometric
    from roadsync.errors import InputError

    h, w = rgb.shape[:2]
    if pp is not None and not (0 <= pp[0] <= w and 0 <= pp[1] <= h):
        raise InputError(
            f"expected a point inside the {w}x{h} image, got {pp}", column="--principal-point"
        )
    try:
        est = estimate_geometric(
            rgb, principal_point_px=pp, focal_px=focal_px, config=GeometricConfig(lens=lens)
        )
    except ValueError as exc:  # the arguments' checks (the image's are read_rgb's)
        text = str(exc)
        column = "--focal-px" if "focal_px" in text else "--lens" if "lens" in text else None
        raise InputError(text, column=column) from None
    return est.to_dict(), draw_geometric(rgb, est) if want_drawing else None


def _calibrate_network(
    rgb: Any, model: str | None, want_drawing: bool
) -> tuple[dict[str, Any], Any]:
    from roadsync.calib.infer import draw_horizon, estimate_from_image
    from roadsync.errors import InputError

    try:
        est = estimate_from_image(rgb, model)
    except (FileNotFoundError, ValueError) as exc:
        raise InputError(str(exc), file=model) from None
    (_, left), (_, right) = est.horizon_px()
    result = {
        "method": "network",
        "model": est.model,
        "status": "ok",
        "reason": "",
        "width": est.width,
        "height": est.height,
        "principal_point_px": [est.width / 2.0, est.height / 2.0],
        "pitch_deg": round(est.pitch_deg, 3),
        "roll_deg": round(est.roll_deg, 3),
        "vfov_deg": round(est.vfov_deg, 3),
        "focal_px": round(est.focal_px, 3),
        "pitch_sigma_deg": None,
        "roll_sigma_deg": None,
        "vfov_sigma_deg": None,
        "focal_sigma_px": None,
        "focal_status": "estimated",
        "horizon_px": [[0.0, round(left, 2)], [float(est.width), round(right, 2)]],
    }
    return result, draw_horizon(rgb, est) if want_drawing else None


def _write_drawing(path: str, rgb: Any) -> None:
    import cv2

    from roadsync.errors import InputError

    try:
        ok = cv2.imwrite(path, rgb[..., ::-1])
    except cv2.error as exc:
        raise InputError(
            f"cannot write the drawing ({str(exc).strip()[-80:]})", file=path
        ) from None
    if not ok:
        raise InputError("cannot write the drawing (folder missing or not writable?)", file=path)


def _print_calibration(result: dict[str, Any]) -> None:
    def value(key: str, sigma: str, nd: int) -> str:
        v, s = result.get(key), result.get(sigma)
        if v is None:
            return "undetermined" if result.get("status") == "ok" else "-"
        return f"{v:.{nd}f}" + ("" if s is None else f" (sigma {s:.{nd}f})")

    typer.echo(f"method: {result['method']}")
    for key, sigma, nd in (
        ("pitch_deg", "pitch_sigma_deg", 2),
        ("roll_deg", "roll_sigma_deg", 2),
        ("vfov_deg", "vfov_sigma_deg", 2),
        ("focal_px", "focal_sigma_px", 1),
    ):
        typer.echo(f"{key}: {value(key, sigma, nd)}")
    if result.get("reason"):
        typer.echo(f"note: {result['reason']}")
    if result.get("horizon_px"):
        (_, left), (_, right) = result["horizon_px"]
        typer.echo(f"horizon_row_px: left {left:.1f}, right {right:.1f}")


@app.command()
def simulate(
    out: str = typer.Option(..., "--out", help="Folder to write the site into."),
    seed: int = typer.Option(0, "--seed", help="Random seed; the same seed, the same scene."),
    preset: str = typer.Option(
        "default", "--preset", help="one of roadsync.sim.PRESETS, e.g. default, real-tracker"
    ),
    duration: float | None = typer.Option(None, "--duration", help="Scene length in seconds."),
    sites: int = typer.Option(4, "--sites", min=1, help="--preset city: how many sites."),
    traffic: str = typer.Option(
        "builtin",
        "--traffic",
        help="--preset city: builtin (the presets' sites) or sumo (SUMO's traffic on a grid "
        "of signalised junctions, 2-8 cameras a site; needs roadsync[city]).",
    ),
) -> None:
    """Generate a scene with known ground truth and write it as a site folder (--preset
    city: --sites site folders, apart on a grid, and DIR/city.yaml)."""
    from pathlib import Path

    from roadsync.sim import PRESETS, simulate_to

    if traffic not in ("builtin", "sumo") or (traffic == "sumo" and preset != "city"):
        raise typer.BadParameter(
            f"expected builtin, or sumo with --preset city; got {traffic!r}",
            param_hint="--traffic",
        )
    if traffic == "sumo":  # roadsync.sim.sumo: SUMO imported there, only now
        from roadsync.sim.sumo import SumoMissingError, simulate_sumo_city

        try:
            typer.echo(str(simulate_sumo_city(out, sites, seed, duration_s=duration or 60.0)))
        except (SumoMissingError, RuntimeError, ValueError) as exc:
            typer.echo(f"error: {exc}", err=True)  # plain: rich would take [city] for markup
            raise typer.Exit(2) from exc
        return
    if preset == "city":  # many sites of the built-in presets, and their manifest
        from roadsync.sim.city import simulate_city

        typer.echo(str(simulate_city(out, sites, seed, duration_s=duration or 30.0)))
        return
    if preset not in PRESETS:
        raise typer.BadParameter(
            f"expected city or one of {', '.join(sorted(PRESETS))}, got {preset!r}",
            param_hint="--preset",
        )
    site = simulate_to(out, preset=preset, seed=seed, duration_s=duration)
    for path in sorted(p for p in Path(site).parent.rglob("*") if p.is_file()):
        typer.echo(str(path))


def _need_calib_extra(modules: tuple[str, ...] = ("torch", "torchvision", "cv2")) -> None:
    import importlib.util

    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        typer.echo(
            f"error: needs {', '.join(missing)}: pip install 'roadsync[calib]' "
            "opencv-python-headless",
            err=True,
        )
        raise typer.Exit(2)


def _fail(exc: Exception) -> None:
    from rich.console import Console
    from rich.markup import escape

    # soft_wrap: a long path is printed whole (not folded or cut with an ellipsis); the
    # message escaped: "roadsync[city]" or a column "[x1]" is text, not rich markup
    Console(stderr=True, soft_wrap=True).print(
        f"[bold red]error:[/] {escape(str(exc))}", highlight=False
    )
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

Given a city manifest (city.yaml: name, sites), every camera of every site runs as one
task on Dask distributed (roadsync[city]): DIR/<site>/ per site and DIR/city.json.

Each run is built apart and published in one step (DIR/current, with DIR/cameras.json,
metrics.json, diagnostics/, report.html and report/ links into it); the run before is
kept as DIR/previous; a second run into DIR is refused while one is running.

Exit codes: 0 every camera synchronised (ok or degraded); 4 some cameras failed (the
others published; a failed camera's earlier calibration kept under cameras.json's
'history'); 3 no camera synchronised (the previous outputs kept, this run in
DIR/rejected); 2 bad input, an unusable output folder (a full disk, another run
writing it): nothing changed. A site's radars and LiDARs (sensors:, written to
sensors.json) count as cameras do here.
"""


@app.command("sync", help=SYNC_HELP)
def sync_cmd(
    site_file: str = typer.Argument(..., help="The site file (site.yaml)."),
    out: str = typer.Option(..., "--out", help="Folder for cameras.json, metrics.json, ..."),
    method: str = typer.Option(
        "roadsync", "--method", help="roadsync (default) | paper | cst (the cascaded baseline)"
    ),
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
    workers: int | None = typer.Option(
        None, "--workers", help="City manifest: Dask worker processes (default: --jobs or cores)."
    ),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="City manifest: a running Dask scheduler, tcp://HOST:PORT."
    ),
    cache: bool = typer.Option(
        True, "--cache/--no-cache", help="City manifest: reuse per-camera results (DIR/.cache)."
    ),
    start_from: str = typer.Option(
        "geometric,network",
        "--start-from",
        help="Where start values the site file leaves open come from, comma-separated: "
        "traffic (the camera's own tracks: about 1 s a camera, no gain measured on the "
        "generated scenes), geometric (an image: frame), network; 'none' for the defaults.",
    ),
) -> None:
    from rich.console import Console

    from roadsync.city.manifest import is_manifest
    from roadsync.errors import RoadsyncError
    from roadsync.io.outputs import OutputFolder

    if method not in ("roadsync", "paper", "cst"):
        raise typer.BadParameter("expected roadsync, paper or cst", param_hint="--method")
    sources = tuple(x.strip() for x in start_from.split(",") if x.strip() and x.strip() != "none")
    if not set(sources) <= {"traffic", "geometric", "network"}:
        raise typer.BadParameter(
            f"expected traffic, geometric, network or none, got {start_from!r}",
            param_hint="--start-from",
        )
    _logging(verbose)
    if is_manifest(site_file):  # a city (a 'sites:' key): roadsync.city runs it on Dask
        if method == "cst":
            raise typer.BadParameter("--method cst is for one site file", param_hint="--method")
        from roadsync.city.command import run_city

        city_opts: dict[str, Any] = dict(
            detector=detector, report=report, strict=strict, cache=cache, start_sources=sources
        )
        city_opts.update(allow_outside_paths=allow_outside_paths, verbose=verbose)
        code = run_city(site_file, out, method, workers or jobs, scheduler, **city_opts)
        raise typer.Exit(code)
    if workers is not None or scheduler is not None:
        raise typer.BadParameter("--workers and --scheduler are for a city manifest (sites:)")
    folder = OutputFolder(out)
    try:
        folder.acquire()  # a second run into the same folder is refused at once
        try:
            result, paths = _sync_into(
                folder, site_file, method, jobs, detector, report, strict, allow_outside_paths,
                sources,
            )  # fmt: skip
        finally:
            folder.release()
    except RoadsyncError as exc:
        _fail(exc)
    except OSError as exc:
        _fail(_os_error(exc, out))
    console = Console()
    console.print(_sync_table(result, method))
    if result.sensors:  # radars and LiDARs of sensors: (roadsync.sensors)
        from roadsync.sensors.command import sensors_table

        console.print(sensors_table(result.sensors))
    everyone = [*result.outcomes.values(), *result.sensors.values()]
    synced = [o for o in everyone if o.status != "failed"]
    what = "camera or sensor" if result.sensors else "camera"
    if not synced:
        kept = "the previous outputs are kept" if "rejected" in paths else "nothing earlier"
        console.print(
            f"[bold red]no {what} was synchronised[/]: {kept}; this run's outputs are in "
            f"{paths['run']}",
            highlight=False,
        )
        raise typer.Exit(EXIT_NONE_SYNCHRONISED)
    console.print(
        f"wrote {paths['cameras']} and {paths['metrics']}"
        + (f", {paths['sensors']}" if "sensors" in paths else "")
        + (f", report {paths['report']}" if "report" in paths else "")
        + f" (run {paths['run'].name})"
    )
    if len(synced) < len(everyone):
        where = "cameras.json" + (" or sensors.json" if result.sensors else "")
        console.print(
            f"{len(everyone) - len(synced)} of {len(everyone)} {what.replace(' or ', 's or ')}s "
            f"failed (see 'failed' in {where})"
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
    start_sources: tuple[str, ...] = ("geometric", "network"),
) -> tuple[Any, dict[str, Any]]:
    """Load, synchronise and publish one run into the (locked) output folder."""
    from pathlib import Path

    from roadsync.io.site import load_site
    from roadsync.sync import SyncConfig, write_outputs

    site = load_site(site_file, allow_outside_paths=allow_outside_paths)
    if method == "cst":  # the cascaded baseline (roadsync.sync.cst), roadsync's solver
        from roadsync.sync.cst import sync_site_cst

        cfg = SyncConfig(method="roadsync", start_sources=start_sources)
        result = sync_site_cst(site, cfg, jobs=jobs, detector=detector, strict=strict)
    else:
        result = _sync_progress(site, method, jobs, detector, strict, start_sources)
    result.extra["site_file"] = str(Path(site_file).resolve())
    result.extra["inputs"] = {k: str(v) for k, v in site.input_paths().items()}
    if allow_outside_paths:
        result.extra["allow_outside_paths"] = True
    paths = write_outputs(result, folder, report=report, site_file=site_file, progress=True)
    return result, paths


def _sync_progress(
    site: Any,
    method: str,
    jobs: int | None,
    detector: str | None,
    strict: bool,
    start_sources: tuple[str, ...],
) -> Any:
    """PST (roadsync's or the paper's method) with a progress bar."""
    from rich.progress import Progress

    from roadsync.sync import SyncConfig, sync_site

    with Progress(transient=True) as bar:
        task = bar.add_task("synchronising cameras", total=len(site.cameras))
        return sync_site(
            site,
            SyncConfig(method=method, start_sources=start_sources),
            jobs=jobs,
            detector=detector,
            on_done=lambda _o: bar.advance(task),
            strict=strict,
        )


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
    from roadsync.io.cameras_json import calibrations_of, read_cameras_file
    from roadsync.io.stream import LOOKAHEAD_S, localize_stream
    from roadsync.localize.timeline import timeline_localizer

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
            localizer=timeline_localizer(calibrations_of(cams, camera, cameras)),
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
    sensors: bool = typer.Option(
        False, "--sensors", help="The 'radar' preset: radars and a LiDAR, errors against truth."
    ),
) -> None:
    """Simulate the default intersection, synchronise it, print the result table."""
    from rich.console import Console

    if sensors:  # roadsync.sensors: radars and LiDARs that are not georeferenced
        from roadsync.sensors.command import run_sensor_demo, sensors_table

        with Console().status("simulating and synchronising the 'radar' preset ..."):
            result, errors = run_sensor_demo(out, seed=seed, report=report)
        Console().print(sensors_table(result.sensors, errors))
        typer.echo(f"outputs in {out}/roadsync (sensors.json); the scene in {out}/site")
        return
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
    fused: str | None = typer.Option(
        None, "--fused", help="Fused tracks (roadsync fuse): a bird's-eye view and a map page."
    ),
) -> None:
    """Rebuild DIR/report.html (and its PNGs in DIR/report/) from the outputs of a sync."""
    from roadsync.errors import RoadsyncError
    from roadsync.report import build_report

    try:
        page = build_report(out_dir, site, fused=fused)
    except RoadsyncError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from exc
    except OSError as exc:
        typer.echo(f"error: {_os_error(exc, out_dir)}", err=True)
        raise typer.Exit(code=2) from exc
    typer.echo(f"report written to {page}")


# --- export (roadsync.export) ---------------------------------------------------------
from roadsync.export.command import EXPORT_HELP as _EXPORT_HELP  # noqa: E402


@app.command("export", help=_EXPORT_HELP)
def export(
    folder: str = typer.Argument(..., help="A roadsync sync output folder (cameras.json)."),
    fmt: str = typer.Option(
        ..., "--format", help="openlabel | ros | dair-v2x | opencv-yaml | geojson."
    ),
    out: str = typer.Option(..., "--out", help="Output file (folder for ros and dair-v2x)."),
    frame: str = typer.Option("enu", "--frame", help="Map frame: enu (WGS84-anchored) or utm."),
    origin: str | None = typer.Option(
        None, "--origin", help="LAT,LON of the ENU frame (default: the cameras' mean)."
    ),
    alt_m: float = typer.Option(
        0.0, "--alt-m", help="Ellipsoidal height of the road (the cameras' anchors)."
    ),
    tracks: str | None = typer.Option(
        None, "--tracks", help="geojson: a roadsync localize output to add as vehicles."
    ),
    max_range_m: float = typer.Option(
        200.0, "--max-range", help="geojson: footprints cut at this distance (m)."
    ),
    convention: str = typer.Option(
        "tumtraf",
        "--openlabel-convention",
        help="openlabel: tumtraf (camera poses parent -> camera, as TUMTraf) or standard.",
    ),
) -> None:
    from roadsync.export.command import export_command

    export_command(folder, fmt, out, frame, origin, alt_m, tracks, max_range_m, convention)


_FUSE_TRACKS = typer.Option(
    ..., "--tracks", help="CAMERA=FILE: its camera tracks (boxes) or localised tracks."
)
_FUSE_REFERENCE = typer.Option(
    [], "--reference", help="ID=FILE: reference tracks to fuse as well (e.g. a LiDAR's)."
)


@app.command("fuse")
def fuse_cmd(
    out_dir: str = typer.Argument(..., help="Folder that roadsync sync wrote (cameras.json)."),
    tracks: list[str] = _FUSE_TRACKS,
    out: str = typer.Option(..., "--out", help="Fused tracks, GeoParquet (.parquet)."),
    reference: list[str] = _FUSE_REFERENCE,
    geojson: str | None = typer.Option(None, "--geojson", help="Default: --out as .geojson."),
    map_page: str | None = typer.Option(None, "--map", help="Map page; default --out as .html."),
    evaluate: str | None = typer.Option(
        None, "--evaluate", help="A roadsync simulate folder: MOTA, IDF1, RMSE against its truth."
    ),
    step_s: float = typer.Option(0.1, "--step-s", min=0.01, help="Time step of the fused tracks."),
) -> None:
    """Fuse every camera's localised vehicles into one set of tracks with global ids."""
    from roadsync.errors import RoadsyncError
    from roadsync.fuse.command import print_summary, run_fuse

    try:
        summary = run_fuse(
            out_dir,
            tracks,
            reference,
            out,
            geojson=geojson,
            map_page=map_page,
            evaluate=evaluate,
            step_s=step_s,
        )
    except RoadsyncError as exc:
        _fail(exc)
    except OSError as exc:
        _fail(_os_error(exc, out))
    typer.echo(print_summary(summary))


@app.command()
def monitor(
    site_file: str = typer.Argument(..., help="site.yaml naming the growing track files."),
    cameras: str = typer.Option(..., "--cameras", help="cameras.json to watch."),
    out: str = typer.Option(..., "--out", help="Folder: cameras.json, alerts.jsonl, ..."),
    follow: bool = typer.Option(False, "--follow", help="Keep reading as the files grow."),
    false_alarm_days: float = typer.Option(
        365.0, "--false-alarm-days", min=0.01, help="Mean days between false alarms, per camera."
    ),
    refit_s: float = typer.Option(180.0, "--refit-s", min=30.0, help="Seconds of re-fit data."),
    window_s: float = typer.Option(
        600.0, "--window-s", min=60.0, help="Seconds of rows kept (more than --refit-s)."
    ),
    learn: int = typer.Option(
        200, "--learn", min=30, help="Vehicles that learn a calibration's in-control residuals."
    ),
) -> None:
    """Watch calibrated cameras against the reference; detect a moved or re-zoomed camera
    (CUSUM on its residuals) and re-synchronise it (roadsync.monitor)."""
    from roadsync.errors import InputError, RoadsyncError
    from roadsync.monitor.command import MonitorConfig, print_summary, run_monitor

    try:
        if window_s <= refit_s:
            raise InputError(f"--window-s ({window_s:g}) must exceed --refit-s ({refit_s:g})")
        cfg = MonitorConfig(
            false_alarm_days=false_alarm_days, refit_s=refit_s, window_s=window_s, learn=learn
        )
        summary = run_monitor(site_file, cameras, out, cfg, follow=follow)
    except RoadsyncError as exc:
        _fail(exc)
    except OSError as exc:
        _fail(_os_error(exc, out))
    except KeyboardInterrupt:
        raise typer.Exit(130) from None
    typer.echo(print_summary(summary, out))


# --- import (roadsync.importers) ------------------------------------------------------
from roadsync.importers.command import IMPORT_HELP as _IMPORT_HELP  # noqa: E402


@app.command("import", help=_IMPORT_HELP)
def import_(
    dataset: str = typer.Argument(..., help="tumtraf | dair-v2x."),
    inputs: list[str] = typer.Argument(  # noqa: B008
        ..., help="Label files/folders (tumtraf), a folder (dair-v2x)."
    ),
    out: str = typer.Option(..., "--out", help="The site folder to write."),
    calib: list[str] | None = typer.Option(  # noqa: B008
        None, "--calib", help="tumtraf: a camera calibration JSON (repeat)."
    ),
    lidar: str | None = typer.Option(None, "--lidar", help="tumtraf: the labels' LiDAR frame."),
    anchor: str | None = typer.Option(None, "--anchor", help="tumtraf: the frame to georeference."),
    origin: str | None = typer.Option(
        None, "--origin", help="LAT,LON[,HEADING] of the anchor frame."
    ),
    boxes: str = typer.Option("auto", "--boxes", help="auto | labels (2D) | projected (3D)."),
    intrinsics: bool = typer.Option(
        True, "--intrinsics/--no-intrinsics", help="Write the dataset's K into site.yaml."
    ),
    initial: str = typer.Option(
        "none", "--initial", help="none | rounded (the truth rounded, as an installer knows it)."
    ),
    all_classes: bool = typer.Option(
        False, "--all-classes", help="Keep pedestrians, cyclists, ... too."
    ),
    camera_id: str = typer.Option("cam-1", "--camera-id", help="dair-v2x: the camera's id."),
    name: str | None = typer.Option(None, "--name", help="The site's name."),
) -> None:
    from roadsync.importers.command import import_command

    opts = (lidar, anchor, origin, boxes, intrinsics, initial, all_classes, camera_id, name)
    import_command(dataset, inputs, out, calib, *opts)
