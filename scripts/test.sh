#!/usr/bin/env bash
# Set up everything the test suite needs on a fresh Debian machine with Python 3.11, then run it.
# Usage: bash scripts/test.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
# The browser tests drive Debian's chromium headless (never Playwright's own download); the coding
# workstation's test runs a headless native Rerun viewer, which needs Vulkan (Mesa's lavapipe); the
# simulated robot speaks through espeak-ng, and a test times a line it synthesises.
need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
command -v espeak-ng >/dev/null 2>&1 || need+=(espeak-ng)
ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1 || need+=(mesa-vulkan-drivers)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "scripts/test.sh: ${need[*]} missing and this is not root: apt-get install ${need[*]}" >&2
  fi
fi
bash scripts/setup.sh test
exec .venv/bin/python -m pytest "$@"
