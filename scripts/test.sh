#!/usr/bin/env bash
# Set up everything the test suite needs on a fresh Debian machine with Python 3.11, then run it.
# Usage: bash scripts/test.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
# The console's browser test drives Debian's chromium headless (never Playwright's own download).
if ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq chromium >/dev/null
  else
    echo "scripts/test.sh: chromium is missing and this is not root: apt-get install chromium" >&2
  fi
fi
bash scripts/setup.sh test
exec .venv/bin/python -m pytest "$@"
