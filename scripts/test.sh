#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite: lint, then pytest.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$ROOT"
# A throwaway PostgreSQL server so the storage and API tests run on it too (HARP_TEST_POSTGRES=0 skips it).
[ "${HARP_TEST_POSTGRES:-1}" = 0 ] || source "$ROOT/scripts/postgres.sh"
# Debian's Chromium for the browser tests (Playwright drives it; no browser is downloaded).
"$ROOT/scripts/chromium.sh"
"$VENV/bin/ruff" check .
"$VENV/bin/ruff" format --check .
"$VENV/bin/mypy"  # strict on planner/ and fleet/ (pyproject.toml)
"$VENV/bin/python" -m pytest "$@"
