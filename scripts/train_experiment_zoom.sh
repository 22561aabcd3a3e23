#!/usr/bin/env bash
# Session 9's training experiment (NOT the shipped supernet): run 4's thin-structure world
# (scripts/train_experiment_thin.sh) seen at two scales. Run 4 trained at Scene Flow's half scale only (288x576
# scenes, disparities to 96 px) and got better at 270x480 but worse at 540x960, where the real pair's disparities
# (to 153 px) and thin bars are twice as large as anything it had seen. Here every other scene is the same world
# zoomed 1.875x (540x1080, disparities to 180 px).
# Result (BENCHMARKS.md, "Session 9 training experiment"): after run 9, EASNet-L gained at every resolution (3.47 px
# at 540x960), but 12 of 16 sampled sub-networks lost at 270x480. After run 10, 12 of 16 gained; it is the next
# supernet to ship (bench/candidates/run10_fp16.safetensors) once the accuracy dataset is re-measured on it.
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
# 9. the full-space stage again, 40 steps at 1e-4 (halved every 16) with the full sandwich rule: every step trains
#    EASNet-L, EASNet-S (the space's smallest) and 4 sampled sub-networks, because run 8 left S behind (9.93 px
#    at 270x480 against the shipped 9.27) while L gained.
run "$out/9-sandwich" "${world[@]}" --stages scale --stage-steps 40 --lr-stage 1e-4 --seed 9 \
  --sandwich --sandwich-smallest --init "$out/8-shrink/supernet.safetensors"
# 10. more of run 9's stage: 240 full-space steps at 1e-4 (halved every 96) with the full sandwich rule, to see
#     whether the mid-size and sampled sub-networks follow L with more steps (session 9, not evaluated for shipping).
run "$out/10-sandwich" "${world[@]}" --stages scale --stage-steps 240 --lr-stage 1e-4 --seed 10 \
  --sandwich --sandwich-smallest --init "$out/9-sandwich/supernet.safetensors"
