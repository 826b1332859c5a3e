"""The ``roadsync sync city.yaml`` shell: run the city, print a table per site, exit code.

Exit codes as for one site: 0 every camera synchronised (ok or degraded), 4 some cameras
(or whole sites) failed, 3 none synchronised, 2 a manifest that cannot be used, Dask not
installed, an unreachable or lost scheduler (city.json then lists what finished), 130
interrupted by the user (Ctrl-C: city.json too).
"""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.table import Table

from roadsync.city.runner import CityRun, sync_city
from roadsync.errors import RoadsyncError
from roadsync.sync.config import SyncConfig

__all__ = ["run_city"]

EXIT_OK, EXIT_BAD_INPUT, EXIT_NONE_SYNCHRONISED, EXIT_SOME_FAILED = 0, 2, 3, 4
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a process stopped by Ctrl-C


def _table(run: CityRun, summary: dict[str, Any]) -> Table:
    table = Table(
        title=f"{run.city.name}: {summary['summary']['cameras']} cameras in "
        f"{len(run.sites)} sites, "
        f"{run.seconds:.1f} s, {run.workers} workers ({run.computed} computed, "
        f"{run.cached} cached)"
    )
    for col in ("site", "status", "ok", "degraded", "failed", "note"):
        table.add_column(col)
    for key, site in summary["sites"].items():
        c = site["cameras"]
        note = site["reason"] or ""
        table.add_row(key, site["status"], str(c["ok"]), str(c["degraded"]), str(c["failed"]), note)
    return table


def _quiet_dask(level: int) -> None:
    """Dask's loggers (each has its own level, set when distributed is imported) at
    ``level``; nothing when Dask is not installed (``sync_city`` says so)."""
    import logging

    try:
        import distributed  # noqa: F401
    except ImportError:
        return
    for name in list(logging.root.manager.loggerDict):
        if name == "distributed" or name.startswith("distributed."):
            logging.getLogger(name).setLevel(level)


def run_city(
    manifest: str,
    out: str,
    method: str,
    workers: int | None,
    scheduler: str | None,
    **opts: Any,
) -> int:
    """Run a city manifest into ``out``; print the result; return the exit code."""
    import logging

    from roadsync.city.summary import city_summary

    if not opts.pop("verbose", False):  # the scheduler's INFO lines would bury the bar
        _quiet_dask(logging.ERROR)

    console = Console(stderr=False, soft_wrap=True)
    sources = opts.pop("start_sources", SyncConfig().start_sources)
    try:
        run = sync_city(
            manifest,
            out,
            SyncConfig(method=method, start_sources=tuple(sources)),
            workers=workers,
            scheduler=scheduler,
            progress=True,
            **opts,
        )
    except KeyboardInterrupt:
        city_json = f"{out}/city.json"
        Console(stderr=True, soft_wrap=True).print(
            f"interrupted: {city_json} lists what finished; run it again to do the rest",
            highlight=False,
            markup=False,
        )
        return EXIT_INTERRUPTED  # not re-raised: click would turn it into "Aborted!", exit 1
    except RoadsyncError as exc:
        Console(stderr=True, soft_wrap=True).print(f"[bold red]error:[/] {exc}", highlight=False)
        return EXIT_BAD_INPUT
    except OSError as exc:
        Console(stderr=True, soft_wrap=True).print(
            f"[bold red]error:[/] {exc.strerror or exc}: {exc.filename or out}", highlight=False
        )
        return EXIT_BAD_INPUT
    content = city_summary(run)
    summary = content["summary"]
    console.print(_table(run, content))
    console.print(f"wrote {run.paths['city']}", highlight=False)
    synced = summary["ok"] + summary["degraded"]
    if synced == 0:
        return EXIT_NONE_SYNCHRONISED
    if synced < summary["cameras"] or summary["sites_by_status"]["failed"]:
        return EXIT_SOME_FAILED
    return EXIT_OK
