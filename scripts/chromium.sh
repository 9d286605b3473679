#!/usr/bin/env bash
# Debian's Chromium for the browser tests (tests/test_browser*.py), idempotent: installs the `chromium`
# package when /usr/bin/chromium is missing (as root, after apt-get update). Never downloads a browser
# from anywhere else. Run as a command or source it; a non-root user without Chromium gets the command to run.
set -euo pipefail

if [ -x /usr/bin/chromium ]; then
  exit 0 2>/dev/null || return 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "chromium.sh: /usr/bin/chromium is missing; the browser tests will be skipped. As root run:" >&2
  echo "  apt-get update && apt-get install -y chromium" >&2
  exit 0 2>/dev/null || return 0
fi
echo "chromium.sh: installing Debian's chromium for the browser tests" >&2
apt-get update -qq >&2
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core >&2
/usr/bin/chromium --version >&2
