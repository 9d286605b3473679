"""Running `harp` for the CLI tests: as a real process (what a user runs), or in this process through Click's
runner (the same code, exit code and streams, without a new interpreter's start-up) for long tables of bad
input, each table keeping a case that runs as a process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from backend.cli import app

ROOT = Path(__file__).resolve().parents[1]
HARP = [sys.executable, "-m", "backend.cli"]


def harp(*args: str) -> subprocess.CompletedProcess[str]:
    """``harp ARGS`` as a process, from the checkout."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([*HARP, *args], capture_output=True, text=True, env=env, timeout=120, cwd=ROOT)


def harp_here(*args: str) -> subprocess.CompletedProcess[str]:
    """``harp ARGS`` in this process; an exception the command did not turn into an exit fails the caller."""
    result = CliRunner().invoke(app, list(args))
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise AssertionError(f"harp {' '.join(args)} raised {result.exception!r}") from result.exception
    return subprocess.CompletedProcess(list(args), result.exit_code, result.stdout, result.stderr)
