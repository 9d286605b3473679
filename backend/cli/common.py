"""What every ``harp`` sub-command shares: the Typer app, one-line errors with exit code 2, JSON output."""

from __future__ import annotations

import json
import sys
from typing import Any, NoReturn

import typer

app = typer.Typer(
    name="harp",
    help=(
        "HARP mission control: build terrain maps from scout LiDAR, plan energy-aware air-ground routes, "
        "run missions on the simulated or real team. Each command's --help says more; --json output is "
        "stable for scripts. Errors print one line on stderr and exit with code 2."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

EXIT_BAD_INPUT = 2


def fail(message: str) -> NoReturn:
    """Print one clear line on stderr and exit 2: the user gave something we cannot use."""
    typer.echo(f"harp: error: {message}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def print_json(data: Any) -> None:
    """One JSON object on stdout, nothing else (progress and messages go to stderr)."""
    sys.stdout.write(json.dumps(data, indent=2, allow_nan=False) + "\n")


@app.callback()
def _main() -> None:
    """HARP mission control (see `harp COMMAND --help`)."""
