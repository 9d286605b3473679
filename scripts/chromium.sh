#!/usr/bin/env bash
# Debian's Chromium for the browser tests (tests/test_browser*.py), idempotent: installs the `chromium`
# package when /usr/bin/chromium is missing (as root, after apt-get update). Nothing else is downloaded:
# Playwright is told to use this browser (executable_path), never its own. Without root and without Chromium it
# says what to run and exits 0: the browser tests then skip with that reason.
#
#   scripts/chromium.sh
set -euo pipefail

if [ -x /usr/bin/chromium ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "chromium.sh: /usr/bin/chromium is missing, so the browser tests will be skipped. As root run:" >&2
  echo "  apt-get update && apt-get install -y --no-install-recommends chromium fonts-dejavu-core" >&2
  exit 0
fi
echo "chromium.sh: installing Debian's chromium for the browser tests" >&2
apt-get update -qq >&2
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core >&2
/usr/bin/chromium --version >&2
