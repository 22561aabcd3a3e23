#!/usr/bin/env bash
# Session 9's training experiment: run 4's thin-structure world (scripts/train_experiment_thin.sh) seen at two
# scales. Run 4 trained at Scene Flow's half scale only (288x576 scenes, disparities to 96 px) and got better at
# 270x480 but worse at 540x960, where the real pair's disparities (to 153 px) and thin bars are twice as large as
# anything it had seen. Here every other scene is the same world zoomed 1.875x (540x1080, disparities to 180 px).
# Resumable like train_shipped.sh.
# Usage: scripts/train_experiment_zoom.sh [OUT_DIR]   (needs OUT_DIR/4-large from scripts/train_experiment_thin.sh)
set -euo pipefail
out=${1:-runs/shipped}
. "$(dirname "$0")/train_common.sh"

world=(--synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 --synthetic-thin 0.3
  --synthetic-plain 0.1 --synthetic-scales 1,1.875)
# 7. 900 full-network steps at 2.5e-4 (halved at 360 and 720) from run 4's result, in both scales.
run "$out/7-zoom" "${world[@]}" --stages large --large-steps 900 --lr-large 2.5e-4 --seed 7 \
  --init "$out/4-large/supernet.safetensors"
# 8. the four shrinking stages with the sandwich rule, 30 steps each at 1e-4 (halved every 12), below the rate
#    the large stage ended at, so that shrinking does not undo it (runs 5 and 6 shrank at 2e-4 and lost L).
run "$out/8-shrink" "${world[@]}" --stages kernel,depth,width,scale --stage-steps 30 --lr-stage 1e-4 --seed 8 \
  --sandwich --init "$out/7-zoom/supernet.safetensors"
