#!/usr/bin/env bash
# Reproduce the head-yaw model that ships with gazewoz (pipelines/models/hye_gp.joblib):
# the thesis' training acquisition (hye-training) simulated for the train identities only.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p out
rm -f out/hye-train.npz
.venv/bin/gazewoz hye collect --simulate hye-training --seconds 120 --seeds 0 1 2 --population train \
  --out out/hye-train.npz
.venv/bin/gazewoz hye train out/hye-train.npz --max-samples 1000 --out pipelines/models/hye_gp.joblib
