#!/usr/bin/env bash
# The 2026-12-16 shrinking experiments (runs 5 and 6, NOT the shipped supernet): run 4 of scripts/train_shipped.sh (the Scene
# Flow-like world, large only) shrunk at 2e-4, without and with the sandwich rule. Both lost EASNet-L on the real
# pair (BENCHMARKS.md, "The shipped supernet"), so the shipped recipe goes on from run 4
# with two scales and a lower shrinking rate instead. Resumable like train_shipped.sh.
# Usage: scripts/train_experiment_thin.sh [OUT_DIR]   (needs OUT_DIR/4-large from scripts/train_shipped.sh)
set -euo pipefail
out=${1:-runs/shipped}
. "$(dirname "$0")/train_common.sh"

world=(--synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 --synthetic-thin 0.3
  --synthetic-plain 0.1)
# 5. 2026-12-16: the four shrinking stages, 40 steps each at 2e-4.
run "$out/5-shrink" "${world[@]}" --stages kernel,depth,width,scale --stage-steps 40 --lr-stage 2e-4 --seed 4 \
  --init "$out/4-large/supernet.safetensors"
# 6. 2026-12-16: the same with the sandwich rule (every shrinking step also trains EASNet-L).
run "$out/6-sandwich" "${world[@]}" --stages kernel,depth,width,scale --stage-steps 40 --lr-stage 2e-4 --seed 5 \
  --sandwich --init "$out/4-large/supernet.safetensors"
