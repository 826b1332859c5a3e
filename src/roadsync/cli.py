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
