#!/usr/bin/env bash
# Idempotent set-up shared by run.sh and test.sh: Debian packages, then .venv with the project.
# Sourced, not run: it leaves VENV set for the caller.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${HARP_VENV:-$ROOT/.venv}"
PYTHON="${PYTHON:-python3}"

# Debian packages the project needs at run time (open3d needs libusb to import; proj-data holds the EGM96
# geoid grid that ties map heights to the AMSL altitudes PX4 flies by: pyproj's wheel ships no grids).
SYSTEM_PACKAGES=(libusb-1.0-0 libgomp1 proj-data)

missing=()
for pkg in "${SYSTEM_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "setup: installing Debian packages: ${missing[*]}" >&2
    apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >&2
  else
    echo "setup: missing Debian packages: ${missing[*]}" >&2
    echo "setup: run as root, or: sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
    exit 1
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating virtual environment $VENV" >&2
  "$PYTHON" -m venv "$VENV"
fi

# Reinstall only when pyproject.toml, the lock or the field tools changed since the last successful install. The lock
# (requirements.lock, refreshed by scripts/lock.sh) pins every dependency, so every fresh install is the
# tested one; the project itself is installed editable on top, without resolving anything again.
stamp="$VENV/.harp-installed"
want="$(cat "$ROOT/pyproject.toml" "$ROOT/requirements.lock" "$ROOT/requirements-field-tools.txt" | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup: installing the locked dependencies and the project into $VENV" >&2
  "$VENV/bin/python" -m pip install -q --upgrade pip >&2
  "$VENV/bin/python" -m pip install -q -r "$ROOT/requirements.lock" >&2
  "$VENV/bin/python" -m pip install -q --no-deps -r "$ROOT/requirements-field-tools.txt" >&2
  "$VENV/bin/python" -m pip install -q --no-deps -e "$ROOT" >&2
  echo "$want" > "$stamp"
fi

# The planner's search compiled ahead of time (harp compile), so `harp plan` starts without numba; rebuilt
# when the search's source changed. Without a C compiler the commands run on numba's JIT, as before.
if ! "$VENV/bin/python" -c "from planner import compiled; raise SystemExit(compiled.load() is None)" 2>/dev/null; then
  "$VENV/bin/harp" compile >/dev/null || echo "setup: harp plan will use numba's JIT (slower to start)" >&2
fi
