#!/usr/bin/env bash
# Set up (idempotent) and run the main job: build a terrain map from the demo scout cloud.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$ROOT"
mkdir -p data
"$VENV/bin/harp" demo-cloud data/field_course.ply
"$VENV/bin/harp" map data/field_course.ply -o data/field_course.npz "$@"
