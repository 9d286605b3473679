#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite: lint, then pytest.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$ROOT"
# A throwaway PostgreSQL server so the storage and API tests run on it too (HARP_TEST_POSTGRES=0 skips it).
if [ "${HARP_TEST_POSTGRES:-1}" != 0 ]; then
  source "$ROOT/scripts/postgres.sh"
  # A server this run started is stopped when the suite ends (HARP_TEST_KEEP_POSTGRES=1 keeps it for the
  # next run); one that was already running is left as it was.
  if [ "${HARP_PG_STARTED:-0}" = 1 ] && [ "${HARP_TEST_KEEP_POSTGRES:-0}" != 1 ]; then
    trap harp_pg_stop EXIT
  fi
fi
# Debian's Chromium for the browser tests (Playwright drives it; no browser is downloaded).
"$ROOT/scripts/chromium.sh"
"$VENV/bin/ruff" check .
"$VENV/bin/ruff" format --check .
"$VENV/bin/mypy"  # strict on planner/ and fleet/ (pyproject.toml)
# On every core (HARP_TEST_WORKERS=N, or -n N among the arguments, picks another count; 0 runs in-process);
# tests of one xdist_group (the PX4 ones) share a worker.
"$VENV/bin/python" -m pytest -n "${HARP_TEST_WORKERS:-auto}" --dist loadgroup "$@"
