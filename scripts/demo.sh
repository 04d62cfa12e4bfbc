#!/usr/bin/env bash
# Set up gazewoz on a fresh machine and run the main job.
# Until the WoZ console (`gazewoz demo`) lands, the main job is the session layer end to end:
# import a real RGB-D recording (ROS 1 bag) into a session, inspect it, verify every message.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bag="${1:-../shared/data/ros1-person-2m/2019-05-03-12-42-18.bag}"
if [ ! -e "$bag" ]; then
  echo "demo: no recording at $bag; pass a ROS 1 .bag or rosbag2 directory: bash scripts/demo.sh PATH" >&2
  exit 2
fi
mkdir -p out
out="out/$(basename "${bag%.bag}").mcap"
rm -f "$out"
.venv/bin/gazewoz session import "$bag" --out "$out"
.venv/bin/gazewoz session info "$out" --verify
