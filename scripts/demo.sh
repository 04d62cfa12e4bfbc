#!/usr/bin/env bash
# Set up gazewoz on a fresh machine and run the main job.
# First the data path end to end: record a thesis study (box choice, JA condition) in the synthetic
# world, inspect and verify the session; then, if a real RGB-D recording is at hand, import it as a
# session too. Then the main job: the WoZ console (`gazewoz demo`) at http://127.0.0.1:8080 with the
# simulated robot and the box-choice participant; Ctrl-C stops it and leaves a complete session in
# ./sessions. DEMO_SECONDS=N stops the console by itself after N seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
sim="out/demo-box-choice.mcap"
rm -f "$sim"
.venv/bin/gazewoz sim record box-choice --condition JA --seconds 40 --seed 1 --out "$sim"
.venv/bin/gazewoz session info "$sim" --verify
bag="${1:-../shared/data/ros1-person-2m/2019-05-03-12-42-18.bag}"
if [ -e "$bag" ]; then
  real="out/$(basename "${bag%.bag}").mcap"
  rm -f "$real"
  .venv/bin/gazewoz session import "$bag" --out "$real"
  .venv/bin/gazewoz session info "$real" --verify
fi
exec .venv/bin/gazewoz demo ${DEMO_SECONDS:+--seconds "$DEMO_SECONDS"}
