"""What every ``harp`` sub-command shares: the Typer app, one-line errors with exit code 2, JSON output."""

from __future__ import annotations

import json
import sys
from typing import Any, NoReturn

import typer


class _Harp(typer.Typer):
    """The Typer app, with the errors of the machine rather than of the input (a database that cannot be
    used, a full disk) said in one line with exit code 2, whichever command met them."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().__call__(*args, **kwargs)
        except OSError as exc:
            where = f" ({exc.filename})" if exc.filename else ""
            typer.echo(f"harp: error: {exc.strerror or exc}{where}", err=True)
        except Exception as exc:
            database = sys.modules.get("sqlalchemy.exc")  # not imported here: harp map and plan never load it
            if database is None or not isinstance(exc, database.SQLAlchemyError):
                raise
            typer.echo(f"harp: error: the database cannot be used: {getattr(exc, 'orig', None) or exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)


app = _Harp(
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
