#!/usr/bin/env bash
# Reproduce the head-yaw model that ships with gazewoz (pipelines/read/models/hye.joblib), on the
# train identities only (the test identities stay unseen for `hye evaluate`):
#  1. depth patches of the thesis' training acquisition (hye-training) -> the fine forest;
#  2. with that forest, the 25-D features of standing and walking people -> the fusion.
# The seated acquisition is left out of step 2: seen from a camera at 1.25 m a seated head shows
# FPYE' a bias the standing participants of the WoZ studies do not have (docs/read.md).
# 2000 samples per GP (fitting O(N³) once, a few minutes; the mean stays O(N) per query).
set -euo pipefail
cd "$(dirname "$0")/.."
G=.venv/bin/gazewoz
mkdir -p out
$G hye collect --simulate hye-training --seconds 120 --seeds 0 1 --population train --no-fine --out out/hye-patches.npz
$G hye train-fine out/hye-patches.npz --out out/hye-fine.joblib
$G hye collect --simulate hye-training-standing --seconds 150 --seeds 4 5 --population train \
  --fine out/hye-fine.joblib --out out/hye-train-standing.npz
$G hye collect --simulate hye-eval-walk --seconds 60 --seeds 5 --population train --fine out/hye-fine.joblib \
  --out out/hye-train-walk.npz
$G hye train out/hye-train-standing.npz out/hye-train-walk.npz --max-samples 2000 --out pipelines/read/models/hye.joblib
