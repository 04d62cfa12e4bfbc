#!/usr/bin/env bash
# Create or refresh .venv and install gazewoz into it (editable), with the given extras.
# Usage: bash scripts/setup.sh [EXTRAS]   (e.g. "test")
set -euo pipefail
extras="${1:-}"
python="${PYTHON:-python3}"
if ! .venv/bin/python -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null; then
  rm -rf .venv
  "$python" -m venv .venv
fi
# pip's status is kept; only its noise about this machine's missing local mirrors is filtered.
pip_install() {
  .venv/bin/python -m pip install --quiet --disable-pip-version-check "$@" 2> >(grep -v '^WARNING: Location' >&2)
}
pip_install --upgrade pip
pip_install -e ".${extras:+[$extras]}"
