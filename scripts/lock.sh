#!/usr/bin/env bash
# Refresh requirements.lock from pyproject.toml: the newest versions its ranges allow, for Python 3.11 on
# x86_64 Linux (the targets of CI and the Docker image). Run after changing a dependency, then run the
# tests (./scripts/test.sh installs from the new lock) and commit both files.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
"$VENV/bin/python" -m pip install -q "uv>=0.4,<1"
cd "$ROOT"
"$VENV/bin/uv" pip compile pyproject.toml --extra dev --upgrade --python-version 3.11 \
  --python-platform x86_64-manylinux_2_35 --no-header --annotation-style line -o requirements.lock.new
{
  echo "# The project's dependencies (with the dev extra) as tested: exact versions for Python 3.11 on x86_64 Linux."
  echo "# scripts/setup.sh installs from this file; refresh it with scripts/lock.sh after changing pyproject.toml."
  cat requirements.lock.new
} > requirements.lock
rm requirements.lock.new
echo "lock: requirements.lock refreshed; run ./scripts/test.sh, then commit pyproject.toml and requirements.lock" >&2
