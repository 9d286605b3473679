#!/usr/bin/env bash
# Set up (idempotent) and run the main job: the mission-control server with the demo field-course map and
# the simulated team, on http://127.0.0.1:8000/ (extra arguments go to `harp serve`, e.g. --port 8080).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$ROOT"
exec "$VENV/bin/harp" serve "$@"
