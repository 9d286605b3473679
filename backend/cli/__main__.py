"""`python -m backend.cli` runs the `harp` command."""

from backend.cli import app

app()
