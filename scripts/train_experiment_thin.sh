#!/usr/bin/env bash
# Session 6's training experiment (NOT the shipped supernet): scripts/train_shipped.sh's result continued in a
# Scene Flow-like synthetic world. Measured worse on the real pair for EASNet-L and -M (BENCHMARKS.md, "Session 6
# training experiment"), so easnet_search/assets/ keeps run 3's supernet. Resumable like train_shipped.sh.
# Usage: scripts/train_experiment_thin.sh [OUT_DIR]   (needs OUT_DIR/3-shrink from scripts/train_shipped.sh)
set -euo pipefail
out=${1:-runs/shipped}
. "$(dirname "$0")/train_common.sh"

# 4-5. session 6 (2026-12-16): a Scene Flow-like world (thin structures: poles, wires, fences, 30 % of the layers,
#    nearer than the rest; textureless surfaces, 10 %), 1600 more full-network steps at 5e-4 from run 3's result,
#    then the four shrinking stages again, 40 steps each at 2e-4. (Session 6 started run 4 from the shipped fp16
#    copy of run 3, whose fp32 file had not been kept.)
world=(--synthetic-size 288x576 --synthetic-max-disp 96 --synthetic-layers 10-28 --synthetic-thin 0.3
  --synthetic-plain 0.1)
run "$out/4-large" "${world[@]}" --stages large --large-steps 1600 --lr-large 5e-4 --seed 3 \
  --init "$out/3-shrink/supernet.safetensors"
run "$out/5-shrink" "${world[@]}" --stages kernel,depth,width,scale --stage-steps 40 --lr-stage 2e-4 --seed 4 \
  --init "$out/4-large/supernet.safetensors"
# 6. session 7 (2026-12-16): run 4's result shrunk again with the sandwich rule (every shrinking step also trains
#    EASNet-L), same world, stages and rate as run 5.
run "$out/6-sandwich" "${world[@]}" --stages kernel,depth,width,scale --stage-steps 40 --lr-stage 2e-4 --seed 5 \
  --sandwich --init "$out/4-large/supernet.safetensors"
